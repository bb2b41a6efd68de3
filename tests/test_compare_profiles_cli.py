"""benchmarks/compare_profiles.py: a bad ``--size`` or ``--backend-option`` value is one line on
stderr with exit status 2 (it was a traceback, exit 1), and no result file is written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "compare_profiles.py"
CODE = ["core", *(f"plugins/{p}" for p in ("backend_mujoco", "backend_pybullet"))]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--size", "3"), "--size: expected 16-2048"),
        (("--backend-option", "settle_rest_checks=0"), "settle_rest_checks"),
    ],
)
def test_bad_values_fail_in_one_line(tmp_path, args, words):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    out = tmp_path / "x.json"
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--scenes", "1", *args, "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert not out.exists()
