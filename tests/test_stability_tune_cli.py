"""benchmarks/stability_tune.py: a missing or foreign collect file, a bad ``--options`` value
and bad ``collect`` counts are one line on stderr with exit status 2 (each was a traceback,
exit 1; ``collect --scenes 0`` wrote an empty file and exited 0)."""

from __future__ import annotations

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
        (("collect", "--scenes", "0", "--out", "{out}"), "--scenes 0"),
        (("collect", "--per-scene", "0", "--out", "{out}"), "--per-scene 0"),
    ],
)
def test_bad_input_fails_in_one_line(tmp_path, args, words):
    (tmp_path / "garbage.jsonl").write_text("garbage\n")
    (tmp_path / "foreign.jsonl").write_text("\n" + '{"x": 1}\n')
    names = {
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
