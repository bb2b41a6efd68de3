"""benchmarks/stability_tune.py: a missing or foreign collect file, a bad ``--options`` value
and bad ``collect`` counts are one line on stderr with exit status 2 (each was a traceback,
exit 1; ``collect --scenes 0`` wrote an empty file and exited 0)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE = ["core", *(f"plugins/{p}" for p in ("grasp_fge", "backend_pybullet"))]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("simulate", "{missing}"), "cannot read a collect file"),
        (("simulate", "{garbage}"), ":1: not a JSON record"),
        (("simulate", "{foreign}"), ":2: not a record of `stability_tune.py collect`"),
        (("simulate", "{foreign}", "--options", "notjson"), "--options 'notjson': not JSON"),
        (("simulate", "{foreign}", "--options", "[1]"), "expected a JSON object"),
        (("simulate", "{foreign}", "--options", '{"w_nope": 1}'), "w_nope: unknown option"),
        (("simulate", "{foreign}", "--options", '{"max_deformation": -1}'), "max_deformation"),
        (("collect", "--scenes", "0", "--out", "{out}"), "--scenes: 0: expected an integer >= 1"),
        (("collect", "--per-scene", "0", "--out", "{out}"), "--per-scene: 0: expected an"),
        (("oracle", "{nofge}"), "no scene has FGE's choice executed"),
        (("oracle", "{noatt}"), "an executed record without its attempt"),
    ],
)
def test_bad_input_fails_in_one_line(tmp_path, args, words):
    (tmp_path / "garbage.jsonl").write_text("garbage\n")
    (tmp_path / "foreign.jsonl").write_text("\n" + '{"x": 1}\n')
    (tmp_path / "nofge.jsonl").write_text(json.dumps(_rec(0, 1)) + "\n")
    noatt = [_rec(0, 1, fge=True), _rec(0, 2)]
    del noatt[1]["attempt"]
    (tmp_path / "noatt.jsonl").write_text("".join(json.dumps(r) + "\n" for r in noatt))
    names = {
        "nofge": tmp_path / "nofge.jsonl",
        "noatt": tmp_path / "noatt.jsonl",
        "missing": tmp_path / "none.jsonl",
        "garbage": tmp_path / "garbage.jsonl",
        "foreign": tmp_path / "foreign.jsonl",
        "out": tmp_path / "out.jsonl",
    }
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_tune.py")]
    cmd += [str(names[a[1:-1]]) if a[1:-1] in names else a for a in args]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert not (tmp_path / "out.jsonl").exists()


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("nocolon", "expected FILE:SCORER"),
        ("{missing}:fge", "cannot read"),
        ("{garbage}:fge", ":1: not an attempt record"),
        ("{foreign}:fge", ":1: not an attempt record"),
    ],
)
def test_stability_compare_bad_input_fails_in_one_line(tmp_path, spec, words):
    """benchmarks/stability_compare.py: a bad FILE:SCORER, a missing or foreign file is one
    line, exit 2 (were tracebacks, exit 1)."""
    (tmp_path / "garbage.jsonl").write_text("garbage\n")
    (tmp_path / "foreign.jsonl").write_text('{"x": 1}\n')
    names = {
        "{missing}": str(tmp_path / "none.jsonl"),
        "{garbage}": str(tmp_path / "garbage.jsonl"),
        "{foreign}": str(tmp_path / "foreign.jsonl"),
    }
    for k, v in names.items():
        spec = spec.replace(k, v)
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_compare.py"), spec, spec]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr


def _rec(scene, grasp, *, fge=False, executed=True, success=False, mos=0.5, dfm=None, g=0.5):
    st = {
        "width": 0.06, "pad_contact": [1.0, 1.0], "pad_score": [0.5, 0.5],
        "pad_k": [1e4, 1e4], "closure": 0.01, "deformation": 0.1, "alignment": [1.0, 1.0],
        "torque_arm": 0.0, "contact_ratio": 1.0, "region_stiffness": 0.5,
        "gated": [], "value": 0.0,
    }  # fmt: skip
    r = {
        "scene": scene, "item": "x", "is_fge": fge, "in_pool": True, "pool_score": g,
        "stability": st, "gt_mos": mos, "grasp": [10, grasp, 0.0], "opening": 0.14,
        "executed": executed,
    }  # fmt: skip
    if executed:
        r["attempt"] = {"success": success, "deformation_rate_pct": dfm}
    return r


def test_oracle_bounds_and_fill_merge(tmp_path):
    """``oracle`` picks per scene the stiffest executed grasp that held (else the stiffest one),
    and "in total" trades a scene's success back only as far as FGE's success count needs, the
    cheapest scene first; a ``fill`` record (executed) replaces its unexecuted first record.
    Scene 0: FGE fails at 0.9, A holds at 0.5 (5 %), B holds at 0.7 (8 %), C is unexecuted at
    first (0.95) and filled later as a success. Scene 1: FGE holds at 0.6 (10 %), D fails at 1.0."""
    rows = [
        _rec(0, 1, fge=True, mos=0.9),
        _rec(0, 2, success=True, mos=0.5, dfm=5.0),
        _rec(0, 3, success=True, mos=0.7, dfm=8.0),
        _rec(0, 4, executed=False, mos=0.95, g=0.9),
        _rec(1, 1, fge=True, success=True, mos=0.6, dfm=10.0),
        _rec(1, 2, mos=1.0, dfm=3.0),
    ]
    f = tmp_path / "c.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_tune.py")]

    def run() -> dict[str, str]:
        p = subprocess.run(
            [*cmd, "oracle", str(f)], env=env, capture_output=True, text=True, timeout=120,
            check=True,
        )  # fmt: skip
        return {ln[2:36].strip(): ln for ln in p.stdout.splitlines() if ln.startswith("  ")}

    def simulate() -> str:
        p = subprocess.run(
            [*cmd, "simulate", str(f)], env=env, capture_output=True, text=True, timeout=120,
            check=True,
        )  # fmt: skip
        return p.stdout.splitlines()[1]

    out = run()
    # per scene: B (0.7) and FGE (0.6) -> 0.65 against FGE's 0.75; success 0.5 -> 1.0
    assert "success 0.50 -> 1.00" in out["stiffest, success kept per scene"]
    assert "mean of stiffness 0.750 -> 0.650 (x0.87)" in out["stiffest, success kept per scene"]
    # in total (1 success needed): scene 0 swaps FGE (0.9) for B (0.7, cost 0.2), scene 1 keeps
    # D (1.0, swap cost 0.4) -> 0.85
    assert "success 0.50 -> 0.50" in out["stiffest, success kept in total"]
    assert "mean of stiffness 0.750 -> 0.850 (x1.13)" in out["stiffest, success kept in total"]
    # least deformation among successful: A (5 %) and FGE (10 %) -> 7.5 % against 10 %
    assert "deformation 10.00 -> 7.50 % (x0.75)" in out["least deformation, successful"]
    # the default setting chooses C (highest graspability) in scene 0, FGE in scene 1 (a tie)
    assert "2 scenes (1 not executed)" not in simulate()
    assert "1 scenes (1 not executed)" in simulate()
    # fill: C executed as a success at 0.95 replaces its unexecuted record (also for simulate,
    # whose ties go to the first record)
    with f.open("a") as fh:
        fh.write(json.dumps(_rec(0, 4, success=True, mos=0.95, dfm=6.0, g=0.9)) + "\n")
    out = run()
    assert "mean of stiffness 0.750 -> 0.775 (x1.03)" in out["stiffest, success kept per scene"]
    sim = simulate()
    assert "2 scenes (0 not executed) | success 0.50 -> 1.00" in sim, sim


def test_oracle_takes_fge_choices_outside_the_pool(tmp_path):
    """collect writes FGE's choice with ``stability: null`` when it is outside the pool; the
    oracle falls back to it where nothing held, and must count it as ungated, not crash."""
    fge = _rec(0, 1, fge=True, mos=0.9)
    fge.update(in_pool=False, stability=None)
    f = tmp_path / "c.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in (fge, _rec(0, 2, mos=0.5))))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_tune.py"), "oracle", str(f)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "1 scenes with FGE's choice executed, 2 executed grasps" in proc.stdout


def _world() -> dict:
    """Today's world revision and train item hashes, as collect records them (review 43 D2)."""
    from gentlegrasp.world.catalog import item_hashes, item_names
    from gentlegrasp.world.outcome import WORLD_REVISION

    return {"world_revision": WORLD_REVISION, "item_hashes": item_hashes(item_names("train"))}


def _meta(r: dict, **kw) -> dict:
    return {"backend": "pybullet", "split": "train", "seed": 0, **_world(), **kw, **r}


def _run_tune(tmp_path, *args, timeout=120):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_tune.py"), *map(str, args)]
    return subprocess.run(
        cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("collect", "--seed", "-1", "--out", "x.jsonl"), "--seed: -1: expected an integer"),
        (("fill", "c.jsonl", "--seed", "-1"), "--seed: -1: expected an integer"),
        (("collect", "--scenes", "3", "--first", "5", "--out", "x.jsonl"), "no scene to run"),
        (("collect", "--first", "4", "--last", "4", "--out", "x.jsonl"), "no scene to run"),
        (("collect", "--out", "."), "--out .: is a folder"),
        (("collect", "--out", "afile/x.jsonl"), "afile: exists and is not a folder"),
        (("collect", "--backend", "bogus", "--out", "x.jsonl"), "unknown backend 'bogus'"),
        (("fill", "c.jsonl", "--scenes", "0"), "--scenes: 0: expected an integer >= 1"),
        (("fill", "c.jsonl", "--backend", "mujoco"), "collected with --backend pybullet"),
        (("fill", "c.jsonl", "--seed", "7", "--split", "unknown"), "--split train, --seed 0"),
        (("fill", "old.jsonl"), "record 1 has no 'backend'"),
        (("fill", "mixed.jsonl"), "record 2 has seed 3, earlier records 0"),
        (("fill", "empty.jsonl"), "no records"),
        (("simulate", "empty.jsonl"), "no scene has FGE's choice executed"),
        (("simulate", "stnull.jsonl"), "stnull.jsonl:2: stability is null in a pool record"),
        (("simulate", "ststr.jsonl"), "ststr.jsonl:2: stability is str"),
        (("oracle", "ststr.jsonl"), "ststr.jsonl:2: stability is str"),
        (("simulate", "nosucc.jsonl"), "nosucc.jsonl:1: the attempt has no success"),
        (("oracle", "mosstr.jsonl"), "mosstr.jsonl:1: gt_mos 'high' is not a number"),
        (("collect", "--out", "c.jsonl", "--seed", "1"), "collected with --seed 0"),
        (("collect", "--out", "old.jsonl"), "record 1 has no 'backend'"),
        (("collect", "--out", "middle.jsonl"), "scenes [0] are incomplete in the middle"),
        # review 43 D2: another world revision or items, or none recorded
        (("fill", "noworld.jsonl"), "record 1 has no 'world_revision' (collected before"),
        (("collect", "--out", "noworld.jsonl"), "scenes are today's; collect anew into another"),
        (("fill", "rev.jsonl"), "collected at world revision 999, this gentlegrasp is at"),
        (("collect", "--out", "rev.jsonl"), "or collect into another --out"),
        (("fill", "revstr.jsonl"), 'collected at world revision "1", this gentlegrasp'),
        (("fill", "mixrev.jsonl"), "record 2 has world_revision 999, earlier records"),
        (("fill", "changed.jsonl"), "would mix two items of one name in one collect file"),
        (("collect", "--out", "changed.jsonl"), "changed since its scenes were made"),
        (("collect", "--out", "added.jsonl"), "now drawn from --split train too (added?)"),
        (("fill", "added.jsonl"), ", or collect anew into another file (--out)"),
    ],
)
def test_bad_arguments_and_records_fail_in_one_line(tmp_path, args, words):
    """Each was a traceback (exit 1), a silent exit 0 (``--first`` past ``--scenes``, ``simulate``
    of an empty file) or, for ``fill`` of another backend / seed / split, records of a different
    scene appended to the file (MuJoCo executions in a PyBullet file)."""
    good = [_meta(_rec(0, 1, fge=True)), _meta(_rec(0, 2, executed=False))]
    files = {
        "c.jsonl": good,
        "old.jsonl": [_rec(0, 1, fge=True)],
        "mixed.jsonl": [good[0], {**good[1], "seed": 3}],
        "empty.jsonl": [],
        "stnull.jsonl": [good[0], {**good[1], "stability": None}],
        "ststr.jsonl": [good[0], {**good[1], "stability": "high"}],
        "nosucc.jsonl": [{**good[0], "attempt": {"deformation_rate_pct": None}}],
        "mosstr.jsonl": [{**good[0], "gt_mos": "high"}],
        "middle.jsonl": [
            {**good[0], "scene_records": 2},
            {**good[1], "scene": 1, "scene_records": 1},
        ],
    }
    hashes = _world()["item_hashes"]
    first = next(iter(hashes))
    files["noworld.jsonl"] = [
        {k: v for k, v in r.items() if k not in ("world_revision", "item_hashes")} for r in good
    ]
    files["rev.jsonl"] = [{**r, "world_revision": 999} for r in good]
    files["revstr.jsonl"] = [{**r, "world_revision": "1"} for r in good]
    files["mixrev.jsonl"] = [good[0], {**good[1], "world_revision": 999}]
    files["changed.jsonl"] = [{**r, "item_hashes": {**hashes, first: "0" * 16}} for r in good]
    rest = {n: h for n, h in hashes.items() if n != first}
    files["added.jsonl"] = [{**r, "item_hashes": rest} for r in good]
    for name, rows in files.items():
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "afile").write_text("")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    proc = _run_tune(tmp_path, *args)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and words in lines[0], proc.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before


def test_collect_resumes_after_an_interruption(tmp_path):
    """Ctrl-C during ``collect`` is one line (exit 130, no traceback) and the file holds whole
    scenes only; a rerun of the same command skips the complete scenes and drops a scene cut
    short, so the file ends identical to an uninterrupted run (a rerun appended everything
    again: scene 0 had 359 records instead of 237)."""
    import signal
    import time

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    args = ["collect", "--scenes", "2", "--per-scene", "1"]
    ref = tmp_path / "ref.jsonl"
    assert _run_tune(tmp_path, *args, "--out", ref).returncode == 0
    n0 = sum(json.loads(ln)["scene"] == 0 for ln in ref.read_text().splitlines())
    out = tmp_path / "int.jsonl"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_tune.py"), *args, "--out", out]
    proc = subprocess.Popen(
        cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().startswith("scene 0:")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:  # scene 1 was done before the signal came: nothing to resume
        pytest.skip("collect finished before the interrupt")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert len(out.read_text().splitlines()) == n0  # scene 0 whole, nothing of scene 1
    # a scene cut short (killed mid-write) is dropped and redone
    lines = ref.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[: n0 + 5]) + lines[n0 + 5][:20])
    time.sleep(0.01)
    again = _run_tune(tmp_path, *args, "--out", out)
    assert again.returncode == 0, again.stderr
    assert "dropped the incomplete scenes [1]" in again.stdout
    assert out.read_bytes() == ref.read_bytes()
    again = _run_tune(tmp_path, *args, "--out", out)
    assert "2 scenes already complete, 0 to collect" in again.stdout
    assert out.read_bytes() == ref.read_bytes()
