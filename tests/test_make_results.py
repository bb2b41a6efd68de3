"""``benchmarks/make_results.py`` on a partial rerun: runs that ``--results`` does not hold
finished keep their sections of the page being replaced, marked "carried over", instead of
being dropped as "not run"; finished runs are written from their own files. The previous page
here is written out by hand (not by the script), so a parser that loses or alters a line of it
fails."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "make_results.py"

PREVIOUS = """\
# Results in simulation: Tables 1-4

*an old hand-written note*

## At a glance (the estimated map, pix2stiffness; FGE on the same scenes)

| run | scorer | mean of stiffness (x FGE) | deformation % (x FGE) | success | clutter |
|---|---|---|---|---|---|
| single_pybullet | fge | 0.111 | 1.1 | 11% |  |
| single_pybullet | eq8 | 0.222 (x2.00) | 2.2 (x2.00) | 22% (+11% [+1%, +21%]) |  |
| depth_mujoco | fge | 0.333 | 3.3 | 33% |  |

## Table 1: stiffness estimation (unknown split)

**pybullet** (run at commit `aaaaaaa`)

| rows | RMSE | MSSIM | RMSE items [95 %] | MSSIM items |
|---|---|---|---|---|
| pix2stiffness (old.safetensors), 200 images | 12.34 | 0.5678 | 40.00 [39.0, 41.0] | 0.5000 |

**mujoco** (run at commit `aaaaaaa`)

*mujoco: not run in this session.*

## Tables 2-4: grasping

### Table 2 / 3: single item, PyBullet, segmentation contacts

```
old command
```

Run at commit `bbbbbbb`.

SENTINEL single_pybullet body line **pre-fix**

| a | b |
|---|---|
| 1 | 2 |

### Single item, MuJoCo, depth contacts

Run at commit `ccccccc`.

SENTINEL depth_mujoco body line

**How clutter runs here** (docs/evaluation.md, "Clutter"). old notes that must not be copied

### Table 4: clutter (8 items in the bin), PyBullet, depth contacts

*Not finished in this session (3 scenes done); rerun the command.*

## Stress: random scenes, one FGE grasp each, every outcome checked

| backend | attempts | clean | sim_unstable | other | reasons |
|---|---|---|---|---|---|
| pybullet | 1000 | 990 | 10 | explosion 0 | ok 500 |
| mujoco | not finished (3 attempts logged) | | | | |
"""

#: the previous page with a header that names the machine it was written on
ON_OLD_CPU = PREVIOUS.replace(
    "# Results in simulation: Tables 1-4\n",
    "# Results in simulation: Tables 1-4\n\nProduced by x (this page was written at `a`); "
    "machine: Old CPU 9000, x86_64, 2 cores, no GPU.\n",
)


def _results(tmp: Path) -> Path:
    """A results folder holding one finished run (stress_mujoco), so the script has work."""
    res = tmp / "results"
    (res / "stress_mujoco").mkdir(parents=True, exist_ok=True)
    (res / "stress_mujoco" / "summary.json").write_text(
        json.dumps(
            {
                "backend": "mujoco",
                "attempts": 7,
                "categories": {"clean": 6, "sim_unstable": 1},
                "reasons": {"ok": 5, "dropped": 2},
                "world_revision": 2,  # today's (review 43 D2)
            }
        )
    )
    return res


def _script(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def _make(tmp: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return _script("--results", str(_results(tmp)), *extra)


def _page(tmp: Path, previous: str = PREVIOUS) -> tuple[Path, str]:
    """The page (its path and text) written with ``previous`` as the page it replaces."""
    prev = tmp / "prev.md"
    prev.write_text(previous)
    out = tmp / "page.md"
    r = _make(tmp, "--out", str(out), "--previous", str(prev))
    assert r.returncode == 0, r.stderr
    return out, out.read_text()


def _section(text: str, head: str) -> list[str]:
    lines = text.splitlines()
    i = lines.index(head) + 1
    out = []
    for line in lines[i:]:
        if line.startswith(("## ", "### ")):
            break
        out.append(line)
    return out


def test_partial_rerun_carries_the_missing_runs_over(tmp_path: Path) -> None:
    out, page = _page(tmp_path)
    # the grasp sections: every line of the old body, once, under the note
    sec = _section(page, "### Table 2 / 3: single item, PyBullet, segmentation contacts")
    assert "*Not rerun for this page: carried over unchanged from the previous page.*" in sec
    for line in ("old command", "Run at commit `bbbbbbb`.", "| 1 | 2 |"):
        assert line in sec
    assert page.count("SENTINEL single_pybullet body line **pre-fix**") == 1
    sec = _section(page, "### Single item, MuJoCo, depth contacts")
    assert "SENTINEL depth_mujoco body line" in sec
    assert not any("old notes that must not be copied" in x for x in sec)
    assert "old notes that must not be copied" not in page
    # an unfinished section of the old page is not carried: the run is listed as not finished
    sec = _section(page, "### Table 4: clutter (8 items in the bin), PyBullet, depth contacts")
    assert not any("carried over" in x for x in sec)
    assert any("Not finished in this session (0 scenes done)" in x for x in sec)
    # at a glance: the old rows, marked; none invented for runs the old page did not have
    assert (
        "| single_pybullet (carried over: commit `bbbbbbb`) | eq8 | 0.222 (x2.00) | 2.2 (x2.00) |"
    ) in page
    assert "| depth_mujoco (carried over: commit `ccccccc`) | fge | 0.333 | 3.3 | 33% |  |" in page
    assert "| single_mujoco" not in page
    # Table 1: pybullet's block carried, mujoco's "not run" is not a result to carry
    assert "**pybullet** (run at commit `aaaaaaa`, carried over)" in page
    assert "| pix2stiffness (old.safetensors), 200 images | 12.34 | 0.5678 |" in page
    assert "*mujoco: not run in this session.*" in page
    # stress: pybullet's old row marked, mujoco's from its new summary.json
    assert (
        "| pybullet (carried over) | 1000 | 990 | 10 | explosion 0 | ok 500 | commit not recorded |"
    ) in page  # the old page had no run-at column (and names no machine)
    assert "| mujoco | 7 | 6 | 1 |  | ok 5, dropped 2 | commit not recorded |" in page
    # the note at the top names exactly the carried runs; the old hand-written note is gone
    note = next(x for x in page.splitlines() if x.startswith("*Carried over: "))
    named = note[len("*Carried over: ") :].split(". ")[0].split(", ")
    assert named == ["table1_pybullet", "single_pybullet", "depth_mujoco", "stress_pybullet"]
    assert "an old hand-written note" not in page

    # carried again (the new page as the previous one): still marked once, nothing doubled
    again = tmp_path / "again.md"
    r = _make(tmp_path, "--out", str(again), "--previous", str(out))
    assert r.returncode == 0, r.stderr
    text = again.read_text()
    assert text.count("SENTINEL single_pybullet body line") == 1
    assert "(carried over) (carried over)" not in text
    assert "carried over, carried over" not in text and text.count("carried over: commit") == 3
    sec = _section(text, "### Table 2 / 3: single item, PyBullet, segmentation contacts")
    assert (
        sec.count("*Not rerun for this page: carried over unchanged from the previous page.*") == 1
    )
    assert "| pybullet (carried over) | 1000 | 990 |" in text


def test_the_out_page_is_the_default_previous_and_no_previous_drops_it(tmp_path: Path) -> None:
    out = tmp_path / "page.md"
    out.write_text(PREVIOUS)
    r = _make(tmp_path, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "SENTINEL single_pybullet body line" in out.read_text()

    out.write_text(PREVIOUS)
    r = _make(tmp_path, "--out", str(out), "--no-previous")
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    assert "SENTINEL" not in page and "carried over" not in page
    assert "*pybullet: not run in this session.*" in page


def test_bad_previous_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / "page.md"
    r = _make(tmp_path, "--out", str(out), "--previous", str(tmp_path / "nope.md"))
    assert r.returncode == 2
    assert "--previous" in r.stderr and "no such file" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    r = _make(tmp_path, "--out", str(out), "--previous", str(out), "--no-previous")
    assert r.returncode == 2 and "exclude each other" in r.stderr


def test_an_unfinished_rerun_says_so_and_shows_the_previous_result(tmp_path: Path) -> None:
    """A rerun interrupted (or still running) is not "not rerun": its section says how far it
    got, the top note names it, and carrying the page over again marks it once (review 11)."""
    res = _results(tmp_path)
    (res / "single_pybullet" / "scenes").mkdir(parents=True)
    (res / "single_pybullet" / "scenes" / "000000.json").write_text("{}")
    (res / "stress_pybullet").mkdir()
    (res / "stress_pybullet" / "attempts.jsonl").write_text("{}\n{}\n{}\n")
    out, page = _page(tmp_path)
    sec = _section(page, "### Table 2 / 3: single item, PyBullet, segmentation contacts")
    assert (
        "*A rerun of this run is not finished in the results folder (1 scenes done); the "
        "previous page's result is carried over unchanged.*"
    ) in sec
    assert not any(x.startswith("*Not rerun for this page") for x in sec)
    assert "SENTINEL single_pybullet body line **pre-fix**" in sec
    # a run with no folder in the results keeps the plain note
    sec = _section(page, "### Single item, MuJoCo, depth contacts")
    assert "*Not rerun for this page: carried over unchanged from the previous page.*" in sec
    row = next(x for x in page.splitlines() if x.startswith("| pybullet ("))
    assert row.startswith(
        "| pybullet (carried over; a rerun is not finished: 3 attempts logged) | 1000 | 990 |"
    )
    note = next(x for x in page.splitlines() if x.startswith("*Carried over: "))
    assert "not finished: single_pybullet, stress_pybullet (" in note

    # carried again from that page, with nothing in the results: plain notes, one mark each
    again = tmp_path / "again.md"
    r = _script(
        "--results", str(tmp_path / "results2"), "--out", str(again), "--previous", str(out)
    )
    assert r.returncode == 2 and "no such folder" in r.stderr  # (no results at all: refused)
    res2 = tmp_path / "results2" / "stress_mujoco"
    res2.mkdir(parents=True)
    (res2 / "summary.json").write_text((res / "stress_mujoco" / "summary.json").read_text())
    r = _script(
        "--results", str(tmp_path / "results2"), "--out", str(again), "--previous", str(out)
    )
    assert r.returncode == 0, r.stderr
    text = again.read_text()
    sec = _section(text, "### Table 2 / 3: single item, PyBullet, segmentation contacts")
    notes = [x for x in sec if x.startswith("*")]
    assert notes[0] == "*Not rerun for this page: carried over unchanged from the previous page.*"
    assert not any("A rerun of this run" in x for x in sec)
    assert "| pybullet (carried over) | 1000 | 990 |" in text
    assert text.count("SENTINEL single_pybullet body line") == 1


def test_a_carried_section_names_the_machine_it_ran_on_once(tmp_path: Path) -> None:
    """The page's header names the machine of its fresh runs; a carried-over section keeps the
    machine of the page it came from (a line under its commit), also when carried again from a
    page written on another machine."""
    out, page = _page(tmp_path, ON_OLD_CPU)
    sec = _section(page, "### Table 2 / 3: single item, PyBullet, segmentation contacts")
    assert sec[sec.index("Run at commit `bbbbbbb`.") + 1] == "Run on Old CPU 9000."
    assert "*mujoco: not run in this session.*" in page  # a not-run block gets no machine
    assert page.count("Run on Old CPU 9000.") == 3  # single_pybullet, depth_mujoco, table1
    # carried again from the new page, whose header names this machine: still the old one
    again = tmp_path / "again.md"
    assert _make(tmp_path, "--out", str(again), "--previous", str(out)).returncode == 0
    text = again.read_text()
    assert text.count("Run on Old CPU 9000.") == 3 and "Run on " + "AMD" not in text


def test_stress_and_glance_rows_name_where_they_come_from(tmp_path: Path) -> None:
    """Was: a stress row named no commit or machine (fresh or carried), and the at-a-glance
    rows of a run whose rerun is unfinished said only "(carried over)", while the sections say
    which commit and machine made them and that the rerun is not finished. Now a fresh stress
    row names its commit (the page's header its machine); a carried row, and a carried
    at-a-glance row, the commit and machine of the page it came from, once, also when carried
    again; the glance rows of an unfinished rerun say how far it got, as its section does."""
    res = _results(tmp_path)
    (res / "stress_mujoco.commit").write_text("ddddddd\n")  # what results.sh writes
    (res / "single_pybullet" / "scenes").mkdir(parents=True)
    (res / "single_pybullet" / "scenes" / "000000.json").write_text("{}")
    out, page = _page(tmp_path, ON_OLD_CPU)
    rows = [x for x in page.splitlines() if x.startswith("| ")]
    pybullet = "| pybullet (carried over) | 1000 | 990 | 10 | explosion 0 | ok 500 |"
    single = "single_pybullet (carried over: commit `bbbbbbb`, run on Old CPU 9000; a rerun is "
    assert f"| {single}not finished: 1 scenes done) | eq8 | 0.222 (x2.00) |" in page
    assert sum(x.startswith(f"| {single}") for x in rows) == 2  # fge and eq8
    assert "| depth_mujoco (carried over: commit `ccccccc`, run on Old CPU 9000) | fge |" in page
    assert "| reasons | run at |" in page
    assert f"{pybullet} commit not recorded, run on Old CPU 9000 |" in rows
    assert "| mujoco | 7 | 6 | 1 |  | ok 5, dropped 2 | commit `ddddddd` |" in rows
    assert not any(
        x.startswith(("| single_pybullet (carried over) ", "| pybullet |")) for x in rows
    )

    # carried again, no rerun in the results folder: plain marks, the origin kept, not doubled
    res2 = tmp_path / "results2"
    (res2 / "table1_mujoco").mkdir(parents=True)
    again = tmp_path / "again.md"
    r = _script("--results", str(res2), "--out", str(again), "--previous", str(out))
    assert r.returncode == 0, r.stderr
    rows = [x for x in again.read_text().splitlines() if x.startswith("| ")]
    single = "| single_pybullet (carried over: commit `bbbbbbb`, run on Old CPU 9000) | eq8 |"
    assert any(x.startswith(single) for x in rows)
    assert f"{pybullet} commit not recorded, run on Old CPU 9000 |" in rows
    # the mujoco row of the page before now carried: its commit and that page's machine
    machine = page.split("; machine: ", 1)[1].split(",")[0]  # this machine's, in its header
    mujoco = "| mujoco (carried over) | 7 | 6 | 1 |  | ok 5, dropped 2 | commit `ddddddd`, run on "
    assert f"{mujoco}{machine} |" in rows

    # a row that an old page (no run-at column) had carried over itself: from a page before
    # that one, whose machine is not the old page's
    old = PREVIOUS.replace("| pybullet | 1000 |", "| pybullet (carried over) | 1000 |")
    _, page = _page(tmp_path, old.replace("## At a glance", "x; machine: Old CPU, x\n\n## At a"))
    assert f"{pybullet} commit and machine not recorded |" in page.splitlines()
    assert "| depth_mujoco (carried over: commit `ccccccc`, run on Old CPU) |" in page


def test_a_page_made_again_from_itself_is_the_same(tmp_path: Path) -> None:
    """Was (review15 D2): made again from the page it wrote (the same results folder), a
    carried stress row's `commit and machine not recorded` became `commit not recorded, run on
    MACHINE` (the previous page's machine, not the run's). Now the second page is the first,
    byte for byte."""
    old = PREVIOUS.replace("| pybullet | 1000 |", "| pybullet (carried over) | 1000 |")
    first, page = _page(
        tmp_path, old.replace("## At a glance", "x; machine: Old CPU, x\n\n## At a")
    )
    assert "commit and machine not recorded |" in page
    (tmp_path / "again").mkdir()
    _, again = _page(tmp_path / "again", page)
    assert again == page


def _glance_module(tmp_path: Path, monkeypatch):
    """make_results.py loaded as a module (its ``_machine`` sits beside it), with the first
    run's folder made in ``tmp_path`` so that ``_glance`` reads a (patched) summary for it."""
    import importlib.util

    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("make_results_mod", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    name = next(iter(mod.RUNS))
    (tmp_path / name).mkdir()
    (tmp_path / name / "summary.json").write_text("{}")
    return mod


def _overall(ms, dr, ok):
    return {
        "mean_of_stiffness": {"value": ms},
        "deformation_rate_pct": {"value": dr},
        "success_rate": {"value": ok},
    }


def test_a_paired_difference_without_interval_is_written_so(tmp_path: Path, monkeypatch) -> None:
    """A paired success difference from fewer than 2 scenes has lo / hi null (review 17 D7):
    the at-a-glance row says 'no interval' instead of failing on None."""
    mod = _glance_module(tmp_path, monkeypatch)

    diff = {"success_rate": {"value": 0.0, "lo": None, "hi": None, "n": 1}}
    summary = {
        "configs": [
            {"scorer": "fge", "estimator": "pix2stiffness", "overall": _overall(0.6, 8.0, 0.5)},
            {
                "scorer": "stability",
                "estimator": "pix2stiffness",
                "overall": _overall(0.6, 4.0, 0.5),
                "vs_first": {"difference": diff},
            },
        ]
    }
    monkeypatch.setattr(mod, "_summary", lambda run: (summary, ""))
    rows = mod._glance(tmp_path, mod.Previous())
    row = next(r for r in rows if "| stability |" in r)
    assert "50% (+0%, no interval)" in row


@pytest.mark.parametrize(
    ("fge", "stab", "want"),
    [
        # every stability grasp slipped: no deformation (review 36 D3: a TypeError traceback)
        ((0.6, 8.0, 0.5), (0.6, None, 0.0), "| 0.600 (x1.00) | n/a (x n/a) | 0% |"),
        # no executed stability grasp: no mean of stiffness
        ((0.6, 8.0, 0.5), (None, None, 0.0), "| n/a (x n/a) | n/a (x n/a) | 0% |"),
        # FGE without a value, or with a zero deformation (ZeroDivisionError before)
        ((None, 0.0, 0.5), (0.6, 4.0, 0.5), "| 0.600 (x n/a) | 4.0 (x n/a) | 50% |"),
    ],
)
def test_the_glance_row_says_n_a_for_a_missing_or_zero_value(
    tmp_path, monkeypatch, fge, stab, want
):
    """Review 36 D3: the at-a-glance cell is ``n/a`` where the summary has no value, as
    summary.md writes ``n/a (n 0)``, and the ratio to FGE ``x n/a`` where FGE's is None or 0."""
    mod = _glance_module(tmp_path, monkeypatch)

    summary = {
        "configs": [
            {"scorer": "fge", "estimator": "pix2stiffness", "overall": _overall(*fge)},
            {"scorer": "stability", "estimator": "pix2stiffness", "overall": _overall(*stab),
             "clutter": {"items_picked": 0, "failed_attempts": {"value": None}}},
        ]
    }  # fmt: skip
    monkeypatch.setattr(mod, "_summary", lambda run: (summary, ""))
    rows = mod._glance(tmp_path, mod.Previous())
    row = next(r for r in rows if "| stability |" in r)
    assert want in row and row.endswith("| 0 / n/a |")


# ------------------------------------------------- world revision and RUN.commit (review 42 D2)
@pytest.mark.parametrize(
    ("manifest", "was"),
    [
        ({"format": "gentlegrasp.evaluate/1"}, "does not record the world revision (gentlegrasp "
         "up to 2ca9cd4; revision 1 if the run began before a074d35, 2 after)"),
        ({"format": "gentlegrasp.evaluate/1", "world_revision": 1}, "records world revision 1"),
        ({"format": "gentlegrasp.evaluate/1", "world_revision": True}, "records world revision "
         "true"),
    ],
)  # fmt: skip
def test_a_finished_run_of_another_world_revision_is_refused(tmp_path, manifest, was) -> None:
    """Review 42 D2: make_results published a finished evaluation whatever world revision its
    scenes were made at. Now such a run is refused in one line, exit 2, the page not written."""
    res = _results(tmp_path)
    run = res / "clutter_mujoco"
    run.mkdir()
    (run / "summary.json").write_text("{}")
    (run / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "page.md"
    r = _script("--results", str(res), "--out", str(out), "--no-previous")
    assert r.returncode == 2 and not out.exists()
    edit = ', or, if it began after a074d35, add "world_revision": 2 to its manifest.json'
    assert r.stderr.strip().endswith(
        f"error: {run / 'manifest.json'} {was}, this gentlegrasp is at world revision 2, so its "
        "numbers are not today's: rerun it (bash benchmarks/results.sh clutter_mujoco, into an "
        f"empty {run}){edit if 'does not' in was else ''}, or move it out of the results folder "
        "to carry its previous section over (see --help)"
    )
    assert "\n" not in r.stderr.strip() and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    ("extra", "was"),
    [
        ({}, "does not record the world revision (benchmarks/stress.py before review 42 D3, or a "
         "folder made before its run.json)"),
        ({"world_revision": 1}, "records world revision 1"),
        ({"world_revision": "2"}, 'records world revision "2"'),
    ],
)  # fmt: skip
def test_a_stress_run_of_another_world_revision_is_refused(tmp_path, extra, was) -> None:
    """Review 43 D2: make_results refused evaluations of another world revision but published a
    stress run whatever its summary.json recorded. Now refused likewise; with no stress run in
    the results folder its row is still carried over (the page of today's out/results)."""
    res = _results(tmp_path)
    p = res / "stress_mujoco" / "summary.json"
    s = json.loads(p.read_text())
    del s["world_revision"]
    p.write_text(json.dumps(s | extra))
    out = tmp_path / "page.md"
    r = _script("--results", str(res), "--out", str(out), "--no-previous")
    assert r.returncode == 2 and not out.exists()
    run = res / "stress_mujoco"
    assert r.stderr.strip().endswith(
        f"error: {p} {was}, this gentlegrasp is at world revision 2, so its numbers are not "
        f"today's: rerun it (bash benchmarks/results.sh stress_mujoco, into an empty {run}), or "
        "move it out of the results folder to carry its previous row over (see --help)"
    )
    assert "\n" not in r.stderr.strip() and "Traceback" not in r.stderr
    import shutil

    shutil.rmtree(run)  # no stress run there: the previous page's rows are carried over
    (res / "clutter_mujoco").mkdir()  # (so that the folder holds a run of results.sh)
    prev = tmp_path / "prev.md"
    prev.write_text(PREVIOUS)
    r = _script("--results", str(res), "--out", str(out), "--previous", str(prev))
    assert r.returncode == 0, r.stderr
    assert "| pybullet (carried over) | 1000 | 990 | 10 | explosion 0 | ok 500 |" in (
        out.read_text()
    )


def test_a_run_of_this_world_revision_is_published(tmp_path, monkeypatch) -> None:
    mod = _glance_module(tmp_path, monkeypatch)
    run = tmp_path / "clutter_mujoco"
    run.mkdir()
    (run / "manifest.json").write_text(json.dumps({"world_revision": 2}))
    assert mod._world_revision_error(run) is None


def _fake_checkout(tmp: Path, rc: int) -> Path:
    """A git checkout holding results.sh and a ``.venv/bin/gentlegrasp`` that exits ``rc``."""
    repo = tmp / "repo"
    (repo / "benchmarks").mkdir(parents=True)
    (repo / "benchmarks" / "results.sh").write_text((ROOT / "benchmarks/results.sh").read_text())
    (repo / ".venv" / "bin").mkdir(parents=True)
    gg = repo / ".venv" / "bin" / "gentlegrasp"
    gg.write_text(f"#!/bin/sh\nmkdir -p out/results/single_pybullet\nexit {rc}\n")
    gg.chmod(0o755)
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "benchmarks"], check=True)
    subprocess.run([*git, "commit", "-qm", "x"], check=True)
    return repo


def _results_sh(repo: Path) -> tuple[int, str]:
    r = subprocess.run(
        ["bash", "benchmarks/results.sh", "single_pybullet"], cwd=repo, capture_output=True,
        text=True, timeout=60,
    )  # fmt: skip
    head = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    return r.returncode, head


def test_results_sh_stamps_the_commit_only_after_the_run_exits_0(tmp_path) -> None:
    """Review 42 D2: results.sh wrote RUN.commit before the run, so a refused run was labelled
    with today's commit. Now a failed run keeps the file it had; a run that exits 0 gets its
    commit, and a resumed one (its folder there before) says so on a second line."""
    repo = _fake_checkout(tmp_path, rc=2)
    stamp = repo / "out" / "results" / "single_pybullet.commit"
    rc, head = _results_sh(repo)
    assert rc == 2 and not stamp.exists()  # refused: no commit claimed
    stamp.write_text("d15638a\n")  # what an earlier, finished session wrote
    assert _results_sh(repo)[0] == 2 and stamp.read_text() == "d15638a\n"
    (repo / ".venv" / "bin" / "gentlegrasp").write_text("#!/bin/sh\nexit 0\n")
    assert _results_sh(repo)[0] == 0
    assert stamp.read_text() == (
        f"{head}\nresumed at {head}; the folder existed before, last finished at d15638a\n"
    )
    import shutil

    shutil.rmtree(repo / "out" / "results" / "single_pybullet")
    assert _results_sh(repo)[0] == 0 and stamp.read_text() == f"{head}\n"  # a fresh run


def test_results_sh_keeps_the_commit_of_a_run_that_ran_nothing(tmp_path) -> None:
    """Review 43 D1: a finished folder that results.sh merely re-summarised was stamped "run at
    HEAD (resumed at HEAD ...)", though every scene was made at the commit before. Now a run
    whose record files are unchanged keeps its RUN.commit; one that made a scene is stamped."""
    repo = _fake_checkout(tmp_path, rc=0)
    d = "out/results/single_pybullet/scenes"
    gg = repo / ".venv" / "bin" / "gentlegrasp"  # makes the first missing one of 2 scenes
    gg.write_text(
        f"#!/bin/sh\nmkdir -p {d}\nfor i in 0 1; do [ -f {d}/$i.json ] || "
        f"{{ echo $i > {d}/$i.json; exit 0; }}; done\nexit 0\n"
    )
    stamp = repo / "out" / "results" / "single_pybullet.commit"
    rc, first = _results_sh(repo)
    assert rc == 0 and stamp.read_text() == f"{first}\n"  # scene 0: a fresh run
    rc, _ = _results_sh(repo)  # scene 1: a resume at the same commit
    resumed = f"{first}\nresumed at {first}; the folder existed before, last finished at {first}\n"
    assert rc == 0 and stamp.read_text() == resumed
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "commit", "-q", "--allow-empty", "-m", "y"], check=True)
    r = subprocess.run(
        ["bash", "benchmarks/results.sh", "single_pybullet"], cwd=repo, capture_output=True,
        text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0 and stamp.read_text() == resumed  # nothing ran: kept as it was
    assert "single_pybullet: nothing left to run" in r.stderr
    stamp.unlink()  # a finished folder of no known commit stays so
    assert _results_sh(repo)[0] == 0 and not stamp.exists()
    (repo / d / "1.json").unlink()  # a scene redone at the new commit: stamped with it
    rc, second = _results_sh(repo)
    assert rc == 0 and second != first
    assert stamp.read_text() == (
        f"{second}\nresumed at {second}; the folder existed before, last finished at a commit "
        "not recorded\n"
    )
