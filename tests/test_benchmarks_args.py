"""The benchmark scripts' bad arguments and inputs: one line on stderr (``PROG: error: ...``),
exit status 2, no traceback, before any work starts, and no output file written or changed
(each was a traceback, exit 1, a silent exit 0 or a run that started with the bad value)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE = [
    "core",
    *(f"plugins/{p}" for p in ("grasp_fge", "backend_pybullet", "backend_mujoco")),
    "plugins/stiffness_pix2pix",
]


def _attempt(scene: int, *, mode="single", backend="pybullet", seed=None, item="mug", **kw):
    return {
        "scene": scene, "seed": 1000 + scene if seed is None else seed, "mode": mode,
        "backend": backend, "scorer": "fge", "estimator": "pix2stiffness", "attempt": 0,
        "success": True, "deformation_rate_pct": 5.0, "mean_of_stiffness": 0.5,
        "target_item": None, "item": item, **kw,
    }  # fmt: skip


def _jsonl(path: Path, rows: list[dict]) -> str:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return str(path)


CASES = [
    # 1. a negative seed (SeedSequence traceback)
    ("bin_tilt.py", ["--seed", "-1", "--scenes", "1"], "--seed: -1: expected an integer"),
    ("stability_compare.py", ["A:fge", "B:rerank", "--seed", "-1"], "--seed: -1"),
    ("stability_probe.py", ["--seed", "-1"], "--seed: -1"),
    ("stress.py", ["--backend", "pybullet", "--seed", "-1", "--out", "st"], "--seed: -1"),
    # 4. bench_fge
    ("bench_fge.py", ["--repeats", "0"], "--repeats: 0: expected an integer >= 1"),
    ("bench_fge.py", ["--repeats", "-1"], "--repeats: -1"),
    ("bench_fge.py", ["--baseline-repeats", "0"], "--baseline-repeats: 0"),
    ("bench_fge.py", ["--threads", "0"], "--threads: 0: expected an integer from 1 to 64"),
    ("bench_fge.py", ["--out", "afile/x.json", "--quick"], "afile: exists and is not a folder"),
    ("bench_fge.py", ["--out", ".", "--quick"], "--out .: is a folder"),
    # bench_evaluate
    ("bench_evaluate.py", ["--scenes", "0"], "--scenes: 0"),
    ("bench_evaluate.py", ["--workers", "0"], "--workers: 0"),
    ("bench_evaluate.py", ["--backends", "bogus"], "unknown backend 'bogus'"),
    ("bench_evaluate.py", ["--bin-items", "-1"], "--bin-items: -1"),
    ("bench_evaluate.py", ["--bin-items", "100"], "--bin-items: expected 1-20"),  # ConfigError
    ("bench_evaluate.py", ["--out", "afile/x.json"], "afile: exists and is not a folder"),
    # bench_pix2pix
    ("bench_pix2pix.py", ["--iters", "0"], "--iters: 0"),
    ("bench_pix2pix.py", ["--preset", "bogus"], "--preset: invalid choice: 'bogus'"),
    ("bench_pix2pix.py", ["--threads", "0"], "--threads: 0"),
    ("bench_pix2pix.py", ["--mm-n", "-1"], "--mm-n: -1"),
    ("bench_pix2pix.py", ["--size", "0"], "--size 0: expected a multiple of 2**num_downs"),
    ("bench_pix2pix.py", ["--size", "100"], "--size 100: expected a multiple"),
    # bench_scaling
    ("bench_scaling.py", ["--scenes", "0"], "--scenes: 0"),
    ("bench_scaling.py", ["--size", "0"], "--size: 0: expected an integer from 16 to 2048"),
    ("bench_scaling.py", ["--backend", "bogus"], "unknown backend 'bogus'"),
    ("bench_scaling.py", ["--train-steps", "0"], "--train-steps: 0"),
    ("bench_scaling.py", ["--batch", "0"], "--batch: 0"),
    ("bench_scaling.py", ["--preset", "bogus"], "--preset: invalid choice"),
    ("bench_scaling.py", ["--scenes", "10000000"], "--scenes: expected 1-"),
    # bin_tilt
    ("bin_tilt.py", ["--bin-items", "0"], "--bin-items: 0"),
    ("bin_tilt.py", ["--backend", "bogus"], "unknown backend 'bogus'"),
    ("bin_tilt.py", ["--scenes", "0"], "--scenes: 0"),
    # stability_probe
    ("stability_probe.py", ["--analyse", "/nonexist"], "--analyse /nonexist: cannot read"),
    ("stability_probe.py", ["--analyse", "{trunc}"], "trunc.jsonl:1: not a JSON record"),
    ("stability_probe.py", ["--analyse", "{foreign}"], "foreign.jsonl:1: not a record of"),
    ("stability_probe.py", ["--scenes", "0"], "--scenes: 0"),
    ("stability_probe.py", ["--per-scene", "0"], "--per-scene: 0"),
    ("stability_probe.py", ["--out", "afile/x.jsonl"], "afile: exists and is not a folder"),
    # stress, bench_dataset
    ("stress.py", ["--backend", "pybullet", "--attempts", "1", "--out", "afile"], "not a folder"),
    ("bench_dataset.py", ["--variant", "nokey"], "apply only with --per-core"),
    ("bench_dataset.py", ["--compare", "/nonexist"], "apply only with --per-core"),
    # 5. make_results: a typo in --results must not overwrite the page
    ("make_results.py", ["--results", "/nonexist", "--out", "b/r.md"], "no such folder"),
    ("make_results.py", ["--results", "emptyres", "--out", "b/r.md"], "holds none of the runs"),
    # 6. stability_compare: single mode only, and the same runs' scenes
    ("stability_compare.py", ["{single}:fge", "{clutter}:fge"], "of a 'clutter' run"),
    ("stability_compare.py", ["{single}:fge", "{mujoco}:fge"], "backend 'pybullet' against"),
    ("stability_compare.py", ["{single}:fge", "{seed7}:fge"], "runs of another --seed"),
    ("stability_compare.py", ["{single}:fge", "{split}:fge"], "runs of another --split"),
    ("stability_compare.py", ["{mixed}:fge", "{single}:fge"], "a file that mixes runs"),
    # 8. eq8_analysis: an argument parser
    ("eq8_analysis.py", ["eg1", "--bad"], "unrecognized arguments: --bad"),
    ("eq8_analysis.py", ["eg1"], "eg1: no attempts.jsonl"),
    ("eq8_analysis.py", [], "the following arguments are required: runs"),
]


@pytest.mark.parametrize(("script", "args", "words"), CASES)
def test_bad_arguments_fail_in_one_line(tmp_path, script, args, words):
    (tmp_path / "afile").write_text("")
    (tmp_path / "emptyres").mkdir()
    (tmp_path / "eg1").mkdir()
    (tmp_path / "trunc.jsonl").write_text('{"scene": 0, "stab')
    names = {
        "trunc": str(tmp_path / "trunc.jsonl"),
        "foreign": _jsonl(tmp_path / "foreign.jsonl", [{"x": 1}]),
        "single": _jsonl(tmp_path / "single.jsonl", [_attempt(0), _attempt(1)]),
        "clutter": _jsonl(tmp_path / "clutter.jsonl", [_attempt(0, mode="clutter")]),
        "mujoco": _jsonl(tmp_path / "mujoco.jsonl", [_attempt(0, backend="mujoco")]),
        "seed7": _jsonl(tmp_path / "seed7.jsonl", [_attempt(0, seed=7)]),
        "split": _jsonl(tmp_path / "split.jsonl", [_attempt(0, item="drill")]),
        "mixed": _jsonl(tmp_path / "mixed.jsonl", [_attempt(0), _attempt(1, backend="mujoco")]),
    }
    for k, v in names.items():
        args = [a.replace("{" + k + "}", v) for a in args]
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / script), *args]
    proc = subprocess.run(
        cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"{script}: error: ") and words in lines[0], proc.stderr
    assert proc.stdout == ""  # nothing printed before the check: no table, no run started
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_stability_compare_pairs_the_same_single_runs(tmp_path):
    """The checks above do not refuse what the script is for: two single-mode runs of the same
    backend, seed and split (a short run pairs with the first scenes of a longer one)."""
    base = _jsonl(tmp_path / "b.jsonl", [_attempt(0), _attempt(1)])
    new = _jsonl(tmp_path / "n.jsonl", [_attempt(0, success=False)])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / "stability_compare.py"), f"{base}:fge"]
    proc = subprocess.run(
        [*cmd, f"{new}:fge"], env=env, capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "1 paired scenes" in proc.stdout
    assert "success: 0 scenes won, 1 lost against the base" in proc.stdout


def test_int_range_and_output_checks(tmp_path):
    """benchmarks/_args.py on its own: the bounds are inclusive, a non-integer is refused, an
    output file may lie in a folder still to be created (nothing is created by the check)."""
    import argparse

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import _args
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    r = _args.int_range(1, 3)
    assert [r("1"), r("3")] == [1, 3]
    for bad in ("0", "4", "x", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            r(bad)
    assert _args.seed_type(str(2**32 - 1)) == 2**32 - 1
    ap = _args.ArgumentParser(prog="p")
    assert _args.check_out_file(ap, tmp_path / "new" / "x.json") == tmp_path / "new" / "x.json"
    assert not (tmp_path / "new").exists()
    with pytest.raises(SystemExit) as e:
        _args.check_out_file(ap, tmp_path)
    assert e.value.code == 2


def test_eq8_analysis_reads_a_run_and_refuses_a_truncated_one(tmp_path):
    """The parser does not refuse what the script is for (a run folder: both tables, exit 0);
    a truncated attempts.jsonl is one line naming the file and line, before any table."""
    extra = {"l_c_mm": 120.0, "slipped_closing": False, "slipped": True}
    rows = [_attempt(0, **extra), {**_attempt(0, **extra), "scorer": "eq8", "success": False}]
    (tmp_path / "run").mkdir()
    _jsonl(tmp_path / "run" / "attempts.jsonl", rows)
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "attempts.jsonl").write_text('{"scorer": "fge", "estim')
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(ROOT / "benchmarks" / "eq8_analysis.py")]
    ok = subprocess.run([*cmd, "run"], env=env, cwd=tmp_path, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "| eq8 | pix2stiffness | 1 | 120.0 | 1/1 |" in ok.stdout
    assert "| mug | 120 | 120 | 0.500 | 0.500 | 0 / 1 of 1 |" in ok.stdout
    bad = subprocess.run(
        [*cmd, "run", "cut"], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert bad.returncode == 2 and bad.stdout == ""
    assert "cut/attempts.jsonl:1: not a JSON record" in bad.stderr.strip()
