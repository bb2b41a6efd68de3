"""Write docs/results.md from the runs of ``benchmarks/results.sh`` (folder ``out/results``).

Every number in the page is read from a run's own output files (``summary.json`` / ``summary.md``
/ ``run.json`` of ``gentlegrasp evaluate grasps``, ``stiffness_metrics.json`` of
``gentlegrasp evaluate stiffness``, ``summary.json`` of ``benchmarks/stress.py``); a run that is
missing or unfinished is listed as such, unless the page being replaced (``--previous``, by
default ``--out`` itself) has that run's section: then the section is carried over unchanged,
marked "carried over" with the commit it was run at (and the machine; its at-a-glance and stress
rows as well), so a partial rerun (``results.sh RUN ...``) refreshes its own runs without
dropping the others. The paper's numbers are quoted from its Tables 1-4.

Usage: python benchmarks/make_results.py [--results out/results] [--out docs/results.md]
           [--previous PAGE | --no-previous]
"""

from __future__ import annotations

import functools
import json
import platform
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _machine import cpu_model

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
    "stability_pybullet": (
        "Issue 10: the stiffness_stability scorer vs FGE, single item, PyBullet",
        "gentlegrasp evaluate grasps --backend pybullet --mode single --scenes 49 --seed 0 "
        "--scorer fge --scorer stability --estimator pix2stiffness --workers 2 "
        "--out out/results/stability_pybullet",
    ),
    "stability_mujoco": (
        "Issue 10: the stiffness_stability scorer vs FGE, single item, MuJoCo",
        "gentlegrasp evaluate grasps --backend mujoco --mode single --scenes 49 --seed 0 "
        "--scorer fge --scorer stability --estimator pix2stiffness --workers 2 "
        "--out out/results/stability_mujoco",
    ),
    "stability_clutter_pybullet": (
        "Issue 10: the stiffness_stability scorer vs FGE, clutter, PyBullet",
        "gentlegrasp evaluate grasps --backend pybullet --mode clutter --scenes 10 --bin-items 8 "
        "--seed 0 --scorer fge --scorer stability --estimator pix2stiffness --workers 2 "
        "--out out/results/stability_clutter_pybullet",
    ),
    "stability_clutter_mujoco": (
        "Issue 10: the stiffness_stability scorer vs FGE, clutter, MuJoCo",
        "gentlegrasp evaluate grasps --backend mujoco --mode clutter --scenes 10 --bin-items 8 "
        "--seed 0 --scorer fge --scorer stability --estimator pix2stiffness --workers 2 "
        "--out out/results/stability_clutter_mujoco",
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


#: Shown above the clutter runs: how this reproduction runs §5.2 and what limits it.
CLUTTER_NOTES = """\
**How clutter runs here** (docs/evaluation.md, "Clutter"). Every preset gets the same clutter
options (`gentlegrasp.evaluation.CLUTTER_PRESET_OPTIONS`):
- `targets: segmentation`: only segmented items are targets. Otherwise the bin rim, the highest
  surface of a half-empty bin, starts the 6-level height search 60 mm above the low items.
- `clutter_margin: 0.02`: the fingertips go 20 mm below the pads' lower edge at each contact
  level. With the paper's search (margin 0) the pads met sloping faces 0-4 mm above their tips
  and wedged the item out in the lift: 1 pick in 48 attempts before this change.
- `top_k: 20`: a grasp that failed is retried only after the other candidates, and at most twice
  on an unchanged scene; after that the attempt is `no_grasp` (nothing executed).

FGE ignores the map (`ignores_stiffness`), so its episode is run once and shown under every
estimator.

**What limits clutter success.** The bins are dense: 8 unknown items, often several 150 x 100 x
80 mm gift boxes, in a 300 x 400 mm bin. The initial bins of these 10 seeds hold boxes tilted
more than 20 degrees from lying on a face in 50 % (PyBullet) / 38 % (MuJoCo) of cases
(`python benchmarks/bin_tilt.py --backend pybullet`). On a tilted box two of the four side faces
slope. FGE's contact and collision images cannot tell a sloping face from a vertical one, so
many grasps close on a slope and slip (`slipped`) or never get two-pad contact
(`no_contact`). The outcome table under each run counts every reason apart."""


#: Shown above the stiffness_stability runs.
STABILITY_NOTES = """\
`stiffness_stability` (docs/fge.md §11, preset `stability`) re-scores FGE's candidates by their
expected outcome. It uses the mean of the estimated stiffness under each pad, the predicted
closure 2F/k against the item's width, how square the pad faces are (depth gradients), the torque
arm from the item's centroid and the contact ratio inside the hand. Issue 10's targets:
- success not below FGE;
- slip-free deformation <= 50 % of FGE's;
- mean of stiffness >= 1.19 x FGE's;
- fewer failed attempts than FGE in clutter.

Read them off the paired rows below. In clutter, the paired `failed attempts` per bin (this -
FGE over the 10 bins) are PyBullet +1.20 [-1.30, +4.30] (16.8 vs 15.6: more as a point estimate)
and MuJoCo -0.60 [-5.30, +3.50] (16.2 vs 16.8: fewer); both intervals include 0, so the clutter
target is neither shown met nor shown missed. The clutter runs are at `f022a0c` (PyBullet) and
`3b48bdb` (MuJoCo; rerun at `f6754ca` with every number the same), after review 38's fixes
(`a074d35`). Their episodes changed because of the
start-pose fix: a start pose that already cut into an item used to push the pile before the guard
fired; now the attempt is `unreachable` and nothing moves, so later attempts see another bin
(`unreachable`, FGE / stability: PyBullet 11 / 17 -> 17 / 34, MuJoCo 23 / 8 -> 26 / 9). The
stability scorer now picks 49 vs FGE's 59 of 80 items (PyBullet) and 58 vs 60 (MuJoCo); before
the fixes it failed 14.4 vs 16.2 attempts per bin and picked 62 vs 52 (PyBullet), 16.3 vs 16.9
and 57 vs 59 (MuJoCo).

Deformation here is eq 15, the closure l_c - l_g divided by the contact width l_c. This scorer
grasps wider (its ranking divides the predicted closure by the width), so most of its lower eq 15
is the larger l_c, and the closure in mm (`closure mm`, the same records) is FGE's within its
paired interval in single mode: PyBullet -0.28 mm [-0.90, +0.42], MuJoCo +0.05 mm [-0.52, +0.73]
(n 37 each, with l_c 86 vs 61 / 88 vs 60 mm; docs/fge.md §11, review 36 D2). docs/eq8.md
explains why eq 8 itself gives no gain here."""


#: The note put under a carried-over section's heading (and searched for, so that a section
#: carried over twice is not marked twice).
CARRIED = "*Not rerun for this page: carried over unchanged from the previous page.*"
#: The note instead when ``--results`` holds the run unfinished (a rerun interrupted or running).
UNFINISHED = (
    "*A rerun of this run is not finished in the results folder ({progress}); the previous "
    "page's result is carried over unchanged.*"
)


def _is_note(line: str) -> bool:
    return line == CARRIED or line.startswith(UNFINISHED.split("(")[0])


def _note(progress: str | None) -> str:
    """The note of a carried-over section: :data:`CARRIED`, or :data:`UNFINISHED` with how far
    the rerun in the results folder got (:func:`_progress`)."""
    return CARRIED if progress is None else UNFINISHED.format(progress=progress)


def _progress(run: Path) -> str | None:
    """How far an unfinished run in the results folder got (None: no such folder)."""
    if not run.is_dir():
        return None
    if (run / "scenes").is_dir():
        return f"{len(list((run / 'scenes').glob('*.json')))} scenes done"
    if (run / "attempts.jsonl").is_file():
        with (run / "attempts.jsonl").open() as f:
            return f"{sum(1 for _ in f)} attempts logged"
    return "started, nothing finished"


class Previous:
    """The sections of the page being replaced, by run: what :func:`main` carries over for runs
    that ``--results`` does not hold (finished). Parsed from the page's markdown as this script
    writes it: ``### title`` sections of the grasp runs (up to the next heading, the clutter
    notes excluded), the at-a-glance rows (``| run |``), Table 1's ``**backend**`` blocks and the
    stress table's rows."""

    def __init__(self, text: str = "") -> None:
        self.lines = text.splitlines()
        #: the machine the page names in its header (``machine: CPU, ARCH``), if any
        self.machine = next(
            (
                x.split("; machine: ", 1)[1].split(",")[0].strip() or None
                for x in self.lines[:10]
                if "; machine: " in x
            ),
            None,
        )

    def _with_machine(self, body: list[str], at: int) -> list[str]:
        """``body`` with a ``Run on MACHINE.`` line at ``at`` (the previous page's machine), unless
        it has one (carried over twice: the machine it really ran on stays)."""
        if self.machine is None or any(x.startswith("Run on ") for x in body):
            return body
        return [*body[:at], f"Run on {self.machine}.", *body[at:]]

    def grasp(self, title: str, note: str = CARRIED) -> list[str] | None:
        head = f"### {title}"
        if head not in self.lines:
            return None
        i = self.lines.index(head) + 1
        out: list[str] = []
        stop = "**" + CLUTTER_NOTES.split("**")[1] + "**"  # the clutter notes' bold opening
        for line in self.lines[i:]:
            if line.startswith(("## ", "### ", stop)):
                break
            out.append(line)
        while out and not out[-1].strip():
            out.pop()
        body = [x for x in out if not _is_note(x)]
        while body and not body[0].strip():
            body.pop(0)
        if any(x.startswith("*Not finished in this session") for x in body):
            return None  # nothing to carry: the old page had no result either
        at = next((i + 1 for i, x in enumerate(body) if x.startswith("Run at commit")), 0)
        return [head, "", note, "", *self._with_machine(body, at), ""]

    def origin(self, lines: list[str]) -> str:
        """Where a carried result came from, for a table row: ``commit `C`, run on MACHINE``,
        read off its section's (or row's) ``lines``: the commit they name (``commit not
        recorded`` where none), the machine they name, else the previous page's (none where it
        names none either)."""
        commit = next(
            (x.split("commit `", 1)[1].split("`")[0] for x in lines if "commit `" in x), ""
        )
        machine = next(
            (
                x[len("Run on ") :].removesuffix(".") if x.startswith("Run on ") else
                x.split(", run on ", 1)[1]
                for x in lines
                if x.startswith("Run on ") or ", run on " in x
            ),
            self.machine,
        )  # fmt: skip
        return (f"commit `{commit}`" if commit else "commit not recorded") + (
            f", run on {machine}" if machine else ""
        )

    def glance(self, name: str, progress: str | None = None) -> list[str]:
        """The at-a-glance rows of run ``name``, marked carried over with where they came from
        (:meth:`origin` of its section) and, where ``progress`` says how far a rerun in the
        results folder got, that it is not finished."""
        title = RUNS[name][0]
        mark = f"carried over: {self.origin(self.grasp(title) or [])}" + (
            "" if progress is None else f"; a rerun is not finished: {progress}"
        )
        rows = []
        for line in self.lines:
            if line.startswith("## Table 1"):
                break
            cells = line.split("|")
            if len(cells) > 2 and (
                cells[1].strip() == name or cells[1].startswith(f" {name} (carried over")
            ):
                cells[1] = f" {name} ({mark}) "  # any older mark replaced
                rows.append("|".join(cells))
        return rows

    def table1(self, backend: str, note: str = CARRIED) -> list[str] | None:
        start = next(
            (i for i, x in enumerate(self.lines) if x.startswith(f"**{backend}** (")), None
        )
        if start is None:
            return None
        out: list[str] = []
        for line in self.lines[start + 1 :]:
            if line.startswith(("**", "## ")):
                break
            out.append(line)
        body = [x for x in out if x.strip() and not _is_note(x)]
        if not body or body[0].startswith("*") and "not run" in body[0]:
            return None
        body = self._with_machine(body, 0)
        head = self.lines[start]
        if "carried over" not in head:
            head = head[:-1] + ", carried over)" if head.endswith(")") else head
        return [head, "", note, "", *body, ""]

    def stress(self, backend: str, progress: str | None = None) -> str | None:
        """The stress row of ``backend``, marked carried over (and not finished, where
        ``progress`` says how far a rerun got), its ``run at`` cell naming the commit and the
        machine (:meth:`origin`; a row of a page from before that column names no commit, and
        no machine either where it was carried over there already). A row the previous page
        carried itself keeps its cell as it is (``commit and machine not recorded`` stays so),
        so a page made again from the page it wrote is the same."""
        mark = "carried over" + (
            "" if progress is None else f"; a rerun is not finished: {progress}"
        )
        on = False
        for line in self.lines:
            if line.startswith("## Stress"):
                on = True
            elif on and line.startswith(f"| {backend} ") and "not finished (" not in line:
                cells = line.split("|")
                if len(cells) >= 9 and "(carried over" in cells[1]:  # where it came from, kept
                    at = cells[7].strip()  # (its machine unknown stays so, not this page's)
                elif len(cells) >= 9:  # the previous page's own run: that page's machine
                    at = self.origin([cells[7].strip()])
                elif "(carried over" in cells[1]:  # from a page before that, which is unknown
                    at = "commit and machine not recorded"
                else:  # the previous page's own run, written before the run-at column
                    at = self.origin([])
                cells[1] = f" {backend} ({mark}) "  # any older mark replaced
                cells[7:] = [f" {at} ", ""]
                return "|".join(cells)
        return None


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
    """Which commit ran ``run`` (``results.sh`` writes ``out/results/RUN.commit`` once the run
    exited 0: the commit, and for a resumed run a second line saying so)."""
    p = run.parent / f"{run.name}.commit"
    c, *more = (p.read_text().strip() if p.is_file() else "").splitlines() or [""]
    also = (
        f" ({' '.join(x.strip() for x in more if x.strip())})" if any(map(str.strip, more)) else ""
    )
    return (
        f"Run at commit `{c.strip()}`{also}." if c.strip() else "Commit of this run not recorded."
    )


def _revision_error(
    p: Path, units: str, missing: str, *, edit: str = "", carried: str = "section"
) -> str | None:
    """Why the finished run whose JSON file ``p`` records its ``world_revision`` cannot be
    published on today's page: the key is missing (``missing`` says which code wrote such
    files; ``edit`` a way out beside rerunning) or not
    :data:`gentlegrasp.world.outcome.WORLD_REVISION`; None where it is today's. Refused rather
    than marked: the page compares runs with each other (FGE's rows are the reference of every
    ratio) and a ``carried`` part of the page keeps no such mark."""
    from gentlegrasp.world.outcome import WORLD_REVISION

    run = p.parent
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as e:
        return (
            f"{p}: cannot be read ({type(e).__name__}), so the world revision of its {units} "
            "is unknown"
        )
    have = doc.get("world_revision") if isinstance(doc, dict) else None
    if type(have) is int and have == WORLD_REVISION:
        return None
    if isinstance(doc, dict) and "world_revision" in doc:
        was, edit = f"records world revision {json.dumps(have)[:20]}", ""
    else:
        was = f"does not record the world revision ({missing})"
    return (
        f"{p} {was}, this gentlegrasp is at world revision {WORLD_REVISION}, so its numbers are "
        f"not today's: rerun it (bash benchmarks/results.sh {run.name}, into an empty {run})"
        f"{edit}, or move it out of the results folder to carry its previous {carried} over"
    )


def _world_revision_error(run: Path) -> str | None:
    """:func:`_revision_error` of finished evaluation ``run`` (its manifest, review 42 D2)."""
    return _revision_error(
        run / "manifest.json",
        "scenes",
        "gentlegrasp up to 2ca9cd4; revision 1 if the run began before a074d35, 2 after",
        edit=', or, if it began after a074d35, add "world_revision": 2 to its manifest.json',
    )


def _stress_revision_error(run: Path) -> str | None:
    """:func:`_revision_error` of finished stress ``run`` (its summary.json, review 43 D2)."""
    return _revision_error(
        run / "summary.json",
        "attempts",
        "benchmarks/stress.py before review 42 D3, or a folder made before its run.json",
        carried="row",
    )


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
        f"{runs[-1]['workers']} worker{'' if runs[-1]['workers'] == 1 else 's'}"
        + (f", {parts} sessions (resumed)" if parts > 1 else "")
        + ")"
    )


@functools.cache
def _summary(run: Path) -> tuple[dict[str, Any], str]:
    """The run's summary and its markdown, recomputed from the run's scene files with this
    checkout's ``gentlegrasp.evaluation.summarise`` (the same records; a summary written by an
    older checkout may lack newer columns, such as the paired difference intervals). Cached:
    the at-a-glance table and the run's section read the same summary."""
    from gentlegrasp.evaluation import summarise, summary_markdown

    old = json.loads((run / "summary.json").read_text())
    a = old["args"]
    scenes = [
        json.loads((run / "scenes" / f"{i:06d}.json").read_text()) for i in range(a["scenes"])
    ]
    s = summarise(
        [r for sc in scenes for r in sc["attempts"]],
        [e for sc in scenes for e in sc["episodes"]],
        scenes=list(range(a["scenes"])),
        scorers=[x["label"] for x in a["scorers"]],
        estimators=[x["label"] for x in a["estimators"]],
        items=[it for sc in scenes for it in sc["items"]],
        mode=a["mode"],
        seed=a["seed"],
    )
    s["args"] = a
    return s, summary_markdown(s)


def _num(v: float | None, spec: str) -> str:
    """``v`` formatted, ``n/a`` where the summary has no value (e.g. every grasp slipped: no
    deformation; no executed grasp: no mean of stiffness), as summary.md writes it."""
    return "n/a" if v is None else format(v, spec)


def _times(v: float | None, ref: float | None) -> str:
    """`` (xR)``, this over FGE's value; `` (x n/a)`` where either is missing or FGE's is 0."""
    if v is None or ref is None or ref == 0:
        return " (x n/a)"
    return f" (x{v / ref:.2f})"


def _glance(results: Path, previous: Previous) -> list[str]:
    """One row per finished run and scorer (estimated map): the three headline numbers next to
    FGE's on the same scenes, with the paired success difference and, in clutter, picks; a run
    that is not finished in ``results`` keeps its rows of the previous page, marked."""
    rows = [
        "| run | scorer | mean of stiffness (x FGE) | deformation % (x FGE) | success "
        "(paired difference to FGE) | clutter: picked / failed attempts per bin |",
        "|---|---|---|---|---|---|",
    ]
    for name in RUNS:
        run = results / name
        if not (run / "summary.json").is_file():
            rows += previous.glance(name, _progress(run))
            continue
        s, _ = _summary(run)
        cfg = {(c["scorer"], c["estimator"]): c for c in s["configs"]}
        fge = cfg.get(("fge", "pix2stiffness"))
        if fge is None:
            continue
        f = fge["overall"]
        for (sc, est), c in cfg.items():
            if est != "pix2stiffness":
                continue
            o = c["overall"]
            ms, dr, ok = (
                o[k]["value"] for k in ("mean_of_stiffness", "deformation_rate_pct", "success_rate")
            )
            fms, fdr = f["mean_of_stiffness"]["value"], f["deformation_rate_pct"]["value"]
            cells = [_num(ms, ".3f") + ("" if sc == "fge" else _times(ms, fms))]
            cells.append(_num(dr, ".1f") + ("" if sc == "fge" else _times(dr, fdr)))
            d = c.get("vs_first", {}).get("difference", {}).get("success_rate")
            if d and d.get("lo") is not None:
                diff = f" ({d['value']:+.0%} [{d['lo']:+.0%}, {d['hi']:+.0%}])"
            else:  # fewer than 2 paired scenes: no interval (docs/evaluation.md)
                diff = (
                    f" ({d['value']:+.0%}, no interval)" if d and d.get("value") is not None else ""
                )
            cells.append(_num(ok, ".0%") + diff)
            cl = c.get("clutter")
            cells.append(
                f"{cl['items_picked']} / {_num(cl['failed_attempts']['value'], '.1f')}"
                if cl
                else ""
            )
            rows.append(f"| {name} | {sc} | " + " | ".join(cells) + " |")
    return rows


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
    s, text = _summary(run)
    lines.append(
        f"{s['mode']} mode, {s['scenes']} scenes, {s['attempts']} attempts; {_wall(run)}; "
        "values with bootstrap 95 % intervals over scenes."
    )
    lines += ["", _section(text, "Overall"), ""]
    if s["mode"] == "clutter":
        lines += ["Clutter episodes:", "", _section(text, "Clutter episodes"), ""]
    lines += ["Attempts by outcome (reason):", "", *_reasons(run), ""]
    for sec in (
        "Per item: mean of stiffness, all grasps",
        "Per item: mean of stiffness, held grasps",
        "Per item: deformation %",
        "Per item: closure mm",
    ):
        lines += [f"{sec[10:].capitalize()} per item:", "", _section(text, sec), ""]
    lines += ["Paired per scene against FGE (win / tie / loss):", ""]
    lines += [_section(text, "Paired per scene"), ""]
    lines += [
        "Paired difference against FGE (this - FGE over the n scenes both define; bootstrap "
        "95 % interval over those scenes):"
    ]
    lines += ["", _section(text, "Paired difference"), ""]
    return lines


def _reasons(run: Path) -> list[str]:
    """Counts of each attempt outcome (``reason``) per scorer / estimator, from attempts.jsonl
    (outcomes reused from an identical grasp or episode are counted again, as in the summary)."""
    p = run / "attempts.jsonl"
    if not p.is_file():
        return []
    counts: dict[tuple[str, str], dict[str, int]] = {}
    reasons: list[str] = []
    for line in p.open():
        r = json.loads(line)
        k = (r["scorer"], r["estimator"])
        why = str(r.get("reason"))
        counts.setdefault(k, {})
        counts[k][why] = counts[k].get(why, 0) + 1
        if why not in reasons:
            reasons.append(why)
    order = [x for x in ("ok", "slipped", "dropped", "no_contact", "unreachable") if x in reasons]
    order += sorted(x for x in reasons if x not in order)
    out = [
        "| scorer | estimator | " + " | ".join(order) + " |",
        "|---|---|" + "---|" * len(order),
    ]
    for (sc, es), c in counts.items():
        out.append(f"| {sc} | {es} | " + " | ".join(str(c.get(x, 0)) for x in order) + " |")
    return out


def _stress(name: str, run: Path) -> str:
    """The stress table's row of ``run``, its last cell the commit that ran it (this page's
    machine, which the header names)."""
    at = _commit_line(run).removeprefix("Run at ").removesuffix(".")
    at = "commit not recorded" if at.startswith("Commit of this run not") else at
    p = run / "summary.json"
    if not p.is_file():
        n = (
            sum(1 for _ in (run / "attempts.jsonl").open())
            if (run / "attempts.jsonl").is_file()
            else 0
        )
        return f"| {name[7:]} | not finished ({n} attempts logged) | | | | | {at} |"
    s = json.loads(p.read_text())
    c = s["categories"]
    other = {k: v for k, v in c.items() if k not in ("clean", "sim_unstable")}
    return (
        f"| {s['backend']} | {s['attempts']} | {c.get('clean', 0)} | {c.get('sim_unstable', 0)} | "
        f"{', '.join(f'{k} {v}' for k, v in other.items())} | "
        f"{', '.join(f'{k} {v}' for k, v in s['reasons'].items())} | {at} |"
    )


def _table1(run: Path, backend: str) -> list[str]:
    p = run / "stiffness_metrics.json"
    if not p.is_file():
        return [f"*{backend}: not run in this session.*", ""]
    from gentlegrasp_pix2pix._evaluate import METRIC_COLUMNS, metric_cells

    d = json.loads(p.read_text())
    head = ["rows", *(f"{name} [95 %]" for name, *_ in METRIC_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(label: str, m: dict[str, Any]) -> str:
        # every column's bootstrap interval over the images, as `evaluate stiffness` prints
        # it (a run before review 29 recorded RMSE items' alone: the others show the value)
        return "| " + " | ".join([label, *metric_cells(m)]) + " |"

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
    from _args import ArgumentParser, check_out_file

    ap = ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "out" / "results")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    ap.add_argument(
        "--previous",
        type=Path,
        default=None,
        help="the page whose sections are carried over for runs that --results does not hold "
        "finished [--out, if it exists]",
    )
    ap.add_argument(
        "--no-previous", action="store_true", help="carry nothing over: list such runs as not run"
    )
    a = ap.parse_args(argv)
    if a.previous is not None and a.no_previous:
        ap.error("--previous and --no-previous exclude each other")
    if a.previous is not None and not a.previous.is_file():
        ap.error(f"--previous {a.previous}: no such file (expected an earlier docs/results.md)")
    # a typo in --results must not overwrite the published page with "not run" tables
    if not a.results.is_dir():
        ap.error(f"--results {a.results}: no such folder (expected the runs of results.sh)")
    runs = [*RUNS, "table1_pybullet", "table1_mujoco", *STRESS]
    if not any((a.results / n).is_dir() for n in runs):
        ap.error(
            f"--results {a.results}: holds none of the runs of results.sh "
            f"({', '.join(runs[:3])}, ...); nothing to write"
        )
    check_out_file(ap, a.out)
    for name in RUNS:  # a finished run at another world revision is refused (review 42 D2)
        if (a.results / name / "summary.json").is_file():
            err = _world_revision_error(a.results / name)
            if err is not None:
                ap.error(err)
    for name in STRESS:  # and a stress run's (review 43 D2); none there: its row is carried
        if (a.results / name / "summary.json").is_file():
            err = _stress_revision_error(a.results / name)
            if err is not None:
                ap.error(err)
    try:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    cpu = cpu_model()
    prev_path = None if a.no_previous else (a.previous or (a.out if a.out.is_file() else None))
    try:
        previous = Previous(prev_path.read_text(encoding="utf-8") if prev_path else "")
    except (OSError, UnicodeDecodeError) as e:
        ap.error(f"--previous {prev_path}: cannot be read ({e})")
    carried: list[str] = []
    unfinished: list[str] = []  # of those, the runs whose rerun is not finished

    def carry(run: Path, done: str, section: Callable[[str | None], Any]) -> Any:
        """The previous page's section of ``run`` (``section(progress)``, None where it has
        none) when ``run`` lacks its ``done`` file, the run then listed as carried over (and as
        unfinished where the results folder holds part of a rerun); else None."""
        if (run / done).is_file():
            return None
        progress = _progress(run)
        kept = section(progress)
        if kept is not None:
            carried.append(run.name)
            if progress is not None:
                unfinished.append(run.name)
        return kept

    L = [
        "# Results in simulation: Tables 1-4",
        "",
        "Produced by `bash benchmarks/results.sh` (all runs, resumable) and then "
        "`python benchmarks/make_results.py`, which writes this page from the runs' own output "
        f"files; each run names the commit it ran at (this page was written at `{commit}`); "
        f"machine: {cpu}, "
        f"{platform.machine()}, 2 cores, no GPU. Wall times are for this shared 2-core machine.",
        "",
        "How to read it: *mean of stiffness, all grasps* is eqs 13-14 on the ground-truth map "
        "under the executed grasp (Table 2's metric, whatever happened to the grasp), *held "
        "grasps* the same over the successful grasps only; *grasp rate* is the share of attempts "
        "in which the scorer returned a grasp; every value shows its n, and the paired "
        "differences are over the n scenes both define; *deformation %* is eq 15 over every grasp "
        "with two-pad "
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
        "## At a glance (the estimated map, pix2stiffness; FGE on the same scenes)",
        "",
        *_glance(a.results, previous),
        "",
        "Clutter: 10 bins of 8 unknown items, at most 24 attempts each, so 80 items per run. "
        "Details, intervals, oracle and blind rows below.",
        "",
        "## Table 1: stiffness estimation (unknown split)",
        "",
        "```",
        "bash benchmarks/results.sh table1_pybullet table1_mujoco",
        "```",
        "",
    ]
    for b in ("pybullet", "mujoco"):
        run = a.results / f"table1_{b}"
        kept = carry(run, "stiffness_metrics.json", lambda p, b=b: previous.table1(b, _note(p)))
        if kept is not None:
            L += kept
        else:
            L += [f"**{b}** ({_commit_line(run)[:-1].lower()})", ""] + _table1(run, b)
    L += ["## Tables 2-4: grasping", ""]
    for name in RUNS:
        if name == "clutter_pybullet":
            L += [CLUTTER_NOTES, ""]
        if name == "stability_pybullet":
            L += ["## Issue 10: a stiffness-and-stability scorer", "", STABILITY_NOTES, ""]
        run = a.results / name
        title = RUNS[name][0]
        kept = carry(run, "summary.json", lambda p, t=title: previous.grasp(t, _note(p)))
        if kept is not None:
            L += kept
        elif run.is_dir() or not name.startswith("stability"):
            L += _grasp_run(name, run)
    L += [
        "## Stress: random scenes, one FGE grasp each, every outcome checked",
        "",
        "```",
        *STRESS.values(),
        "```",
        "",
        "| backend | attempts | clean | sim_unstable (detected, not reported as results) | "
        "explosion / NaN / out of bounds / error | reasons | run at |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in STRESS:
        backend = n[len("stress_") :]
        kept = carry(a.results / n, "summary.json", lambda p, b=backend: previous.stress(b, p))
        L.append(kept or _stress(n, a.results / n))
    L.append("")
    if carried:
        at = L.index(PAPER)
        L[at:at] = [
            f"*Carried over: {', '.join(carried)}. None of these has a finished rerun in the "
            "results folder; their sections (and at-a-glance rows) are copied unchanged from the "
            "previous page and "
            "name the commit (and machine) they ran at. Where such a section marks a paired column "
            '"pre-fix", it predates the paired rule of docs/evaluation.md ("Statistics"). '
            "Rerun them with `bash benchmarks/results.sh RUN ...`, then this script.*"
            + (
                f" *Of these, a rerun is in the results folder but not finished: "
                f"{', '.join(unfinished)} (its section says how far it got).*"
                if unfinished
                else ""
            ),
            "",
        ]
    from gentlegrasp.io import atomic_write_text

    atomic_write_text(a.out, "\n".join(L))
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
