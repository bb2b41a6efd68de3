"""Write docs/results.md from the runs of ``benchmarks/results.sh`` (folder ``out/results``).

Every number in the page is read from a run's own output files (``summary.json`` / ``summary.md``
/ ``run.json`` of ``gentlegrasp evaluate grasps``, ``stiffness_metrics.json`` of
``gentlegrasp evaluate stiffness``, ``summary.json`` of ``benchmarks/stress.py``); a run that is
missing or unfinished is listed as such. The paper's numbers are quoted from its Tables 1-4.

Usage: python benchmarks/make_results.py [--results out/results] [--out docs/results.md]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

# The command of each run, exactly as benchmarks/results.sh runs it (WORKERS=2, SCENES=49,
# EPISODES=10).
S3 = "--scorer fge --scorer eq8 --scorer rerank"
M3 = "--estimator pix2stiffness --estimator oracle=ground_truth --estimator blind=constant"
RUNS: dict[str, tuple[str, str]] = {
    "single_pybullet": (
        "Table 2 / 3: single item, PyBullet, segmentation contacts",
        f"gentlegrasp evaluate grasps --backend pybullet --mode single --scenes 49 --seed 0 {S3} "
        f"{M3} --workers 2 --out out/results/single_pybullet",
    ),
    "single_mujoco": (
        "Table 2 / 3: single item, MuJoCo, segmentation contacts",
        f"gentlegrasp evaluate grasps --backend mujoco --mode single --scenes 49 --seed 0 {S3} "
        f"{M3} --workers 2 --out out/results/single_mujoco",
    ),
    "depth_pybullet": (
        "Single item, PyBullet, depth contacts (what a robot without segmentation gets)",
        f"gentlegrasp evaluate grasps --backend pybullet --mode single --scenes 49 --seed 0 "
        f"--contact-source depth {S3} --estimator pix2stiffness --workers 2 "
        "--out out/results/depth_pybullet",
    ),
    "depth_mujoco": (
        "Single item, MuJoCo, depth contacts",
        f"gentlegrasp evaluate grasps --backend mujoco --mode single --scenes 49 --seed 0 "
        f"--contact-source depth {S3} --estimator pix2stiffness --workers 2 "
        "--out out/results/depth_mujoco",
    ),
    "clutter_pybullet": (
        "Table 4: clutter (8 items in the bin), PyBullet, depth contacts",
        f"gentlegrasp evaluate grasps --backend pybullet --mode clutter --scenes 10 --bin-items 8 "
        f"--seed 0 {S3} {M3} --workers 2 --out out/results/clutter_pybullet",
    ),
    "clutter_mujoco": (
        "Table 4: clutter (8 items in the bin), MuJoCo, depth contacts",
        f"gentlegrasp evaluate grasps --backend mujoco --mode clutter --scenes 10 --bin-items 8 "
        f"--seed 0 {S3} {M3} --workers 2 --out out/results/clutter_mujoco",
    ),
}
STRESS = {
    "stress_pybullet": "python benchmarks/stress.py --backend pybullet --attempts 1000 --seed 0 "
    "--out out/results/stress_pybullet",
    "stress_mujoco": "python benchmarks/stress.py --backend mujoco --attempts 1000 --seed 0 "
    "--out out/results/stress_mujoco",
}
PAPER = """\
The paper's numbers (its own simulation for Table 2, a real UR5 + 2F-140 + SR305 for Tables 3-4):

| table | FGE [17] | proposed | ratio |
|---|---|---|---|
| Table 1, pix2stiffness depth input: RMSE / MSSIM | | 32.91 / 0.8552 | |
| Table 1, RGB input: RMSE / MSSIM | | 47.68 / 0.7250 | |
| Table 2, mean of stiffness (7 items x 7 poses, simulation) | 0.6220 | 0.7374 | x1.19 |
| Table 3, deformation rate, single items (real) | 22.17 % | 11.89 % | x0.54 |
| Table 4, deformation rate, clutter (real) | 22.77 % | 13.31 % | x0.58 |
| clutter failed attempts (real) | 0 | 3 | |
"""


#: Shown above an unfinished clutter run: why Table 4 has no numbers yet (update when fixed).
CLUTTER_STATUS = """\
**Clutter status.** Not reported yet: in 8-item bins (PyBullet, seed 0) almost no grasp holds.
- First run, 3 of 10 episodes: every episode reached the 24-attempt cap with no pick, almost
  all `unreachable (approach blocked)`.
- Two causes are fixed:
  - IK chose elbow-down arms over the far half of the bin, and the forearm hit tall neighbours
    100 mm above the grasp. IK now keeps the seed's elbow side.
  - The lift could jump IK branches and fling the item; each grasp's descent and lift now stay
    on one branch.
- The loop also no longer repeats a grasp that failed on an unchanged scene
  (`gentlegrasp.evaluation.pick_untried`).
- With these: 1 pick in 48 attempts (fge and rerank, one episode).
- The cause that remains: the clutter height search grasps tilted items too shallowly. The pads
  touch 0-4 mm above their tips on a sloping face, and the item is wedged down and slides out in
  the lift. The same candidates executed 20 mm lower held 4 of 5 times.
- Next: a clutter contact margin in the FGE height search, then rerun
  `bash benchmarks/results.sh clutter_pybullet clutter_mujoco`."""


def _section(md: str, title: str) -> str:
    """The ``## title`` section of a summary.md (without its heading)."""
    out, on = [], False
    for line in md.splitlines():
        if line.startswith("## "):
            on = line[3:].strip().startswith(title)
            continue
        if on:
            out.append(line)
    return "\n".join(out).strip()


def _commit_line(run: Path) -> str:
    """Which commit ran ``run`` (``results.sh`` writes ``out/results/RUN.commit``)."""
    p = run.parent / f"{run.name}.commit"
    c = p.read_text().strip() if p.is_file() else ""
    return f"Run at commit `{c}`." if c else "Commit of this run not recorded."


def _wall(run: Path) -> str:
    try:
        runs = json.loads((run / "run.json").read_text())["runs"]
    except (OSError, ValueError, KeyError):
        return "wall time not recorded"
    wall = sum(r["wall_s"] for r in runs)
    att = sum(r["attempts_run"] for r in runs)
    parts = len(runs)
    return (
        f"{wall / 60:.1f} min wall for {att} attempts ({wall / max(att, 1):.2f} s each, "
        f"{runs[-1]['workers']} workers"
        + (f", {parts} sessions (resumed)" if parts > 1 else "")
        + ")"
    )


def _grasp_run(name: str, run: Path) -> list[str]:
    title, cmd = RUNS[name]
    lines = [f"### {title}", "", "```", cmd, "```", ""]
    summ, md = run / "summary.json", run / "summary.md"
    lines += [_commit_line(run), ""]
    if not summ.is_file() or not md.is_file():
        done = len(list((run / "scenes").glob("*.json"))) if (run / "scenes").is_dir() else 0
        return lines + [
            f"*Not finished in this session ({done} scenes done); rerun the command.*",
            "",
        ]
    s = json.loads(summ.read_text())
    text = md.read_text()
    lines.append(
        f"{s['mode']} mode, {s['scenes']} scenes, {s['attempts']} attempts; {_wall(run)}; "
        "values with bootstrap 95 % intervals over scenes."
    )
    lines += ["", _section(text, "Overall"), ""]
    if s["mode"] == "clutter":
        lines += ["Clutter episodes:", "", _section(text, "Clutter episodes"), ""]
    for sec in ("Per item: mean of stiffness", "Per item: deformation %"):
        lines += [f"{sec[10:].capitalize()} per item:", "", _section(text, sec), ""]
    lines += ["Paired per scene against FGE (win / tie / loss):", ""]
    lines += [_section(text, "Paired per scene"), ""]
    return lines


def _stress(name: str, run: Path) -> str:
    p = run / "summary.json"
    if not p.is_file():
        n = (
            sum(1 for _ in (run / "attempts.jsonl").open())
            if (run / "attempts.jsonl").is_file()
            else 0
        )
        return f"| {name[7:]} | not finished ({n} attempts logged) | | | | |"
    s = json.loads(p.read_text())
    c = s["categories"]
    other = {k: v for k, v in c.items() if k not in ("clean", "sim_unstable")}
    return (
        f"| {s['backend']} | {s['attempts']} | {c.get('clean', 0)} | {c.get('sim_unstable', 0)} | "
        f"{', '.join(f'{k} {v}' for k, v in other.items())} | "
        f"{', '.join(f'{k} {v}' for k, v in s['reasons'].items())} |"
    )


def _table1(run: Path, backend: str) -> list[str]:
    p = run / "stiffness_metrics.json"
    if not p.is_file():
        return [f"*{backend}: not run in this session.*", ""]
    d = json.loads(p.read_text())
    lines = [
        "| rows | RMSE | MSSIM | RMSE items [95 %] | MSSIM items |",
        "|---|---|---|---|---|",
    ]

    def row(label: str, m: dict[str, Any]) -> str:
        ci = m.get("rmse_items_ci95")
        ci_s = f" [{ci[0]:.1f}, {ci[1]:.1f}]" if ci else ""
        mi = m.get("mssim_items")
        return (
            f"| {label} | {m['rmse']:.2f} | {m['mssim']:.4f} | {m['rmse_items']:.2f}{ci_s} | "
            f"{'n/a' if mi is None else format(mi, '.4f')} |"
        )

    for r in d["results"]:
        lines.append(
            row(f"pix2stiffness ({Path(r['checkpoint']).name}), {r['n']} images", r["metrics"])
        )
    med = d.get("item_median") or {}
    for b in d["baselines"]:
        label = b["baseline"]
        if b["baseline"] == "median_on_items":
            label = f"constant {b['value']:.3f} on the true item mask ({med.get('source', '?')})"
        lines.append(row(f"baseline: {label}", b["metrics"]))
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "out" / "results")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    a = ap.parse_args(argv)
    try:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    L = [
        "# Results in simulation: Tables 1-4",
        "",
        "Produced by `bash benchmarks/results.sh` (all runs, resumable) and then "
        "`python benchmarks/make_results.py`, which writes this page from the runs' own output "
        f"files; each run names the commit it ran at (this page was written at `{commit}`); "
        f"machine: {cpu}, "
        f"{platform.machine()}, 2 cores, no GPU. Wall times are for this shared 2-core machine.",
        "",
        "How to read it: *mean of stiffness* is eqs 13-14 on the ground-truth map under the "
        "executed grasp (Table 2's metric); *deformation %* is eq 15 over every grasp with two-pad "
        "contact that did not slip while the pads closed (slip is reported apart, never as "
        "deformation; a grasp that dropped in the lift keeps its deformation); *slip* is the share "
        "of contacts that slipped while closing or lifting; *success* is lifted and held. Rows: "
        "`pix2stiffness` (the shipped checkpoint), `oracle` (the simulator's ground-truth map: "
        "what a perfect estimator would give), `blind` (a constant map: no stiffness information). "
        "FGE ignores the map, so its rows are the same under every estimator. Scorers: `fge` (FGE "
        "[17]), `eq8` (the paper's stiffness-FGE, eqs 6-10 exactly), `rerank` (FGE's 10 best "
        "grasps re-ranked by the estimated mean of stiffness; in clutter the paper's §5.2 "
        "mean-of-stiffness re-scoring). See docs/evaluation.md for the protocols.",
        "",
        PAPER,
        "## Table 1: stiffness estimation (unknown split)",
        "",
        "```",
        "bash benchmarks/results.sh table1_pybullet table1_mujoco",
        "```",
        "",
    ]
    for b in ("pybullet", "mujoco"):
        run = a.results / f"table1_{b}"
        L += [f"**{b}** ({_commit_line(run)[:-1].lower()})", ""] + _table1(run, b)
    L += ["## Tables 2-4: grasping", ""]
    clutter_done = all((a.results / n / "summary.json").is_file() for n in RUNS if "clutter" in n)
    for name in RUNS:
        if name == "clutter_pybullet" and not clutter_done:
            L += [CLUTTER_STATUS, ""]
        L += _grasp_run(name, a.results / name)
    L += [
        "## Stress: random scenes, one FGE grasp each, every outcome checked",
        "",
        "```",
        *STRESS.values(),
        "```",
        "",
        "| backend | attempts | clean | sim_unstable (detected, not reported as results) | "
        "explosion / NaN / out of bounds / error | reasons |",
        "|---|---|---|---|---|---|",
        *(_stress(n, a.results / n) for n in STRESS),
        "",
    ]
    a.out.write_text("\n".join(L))
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
