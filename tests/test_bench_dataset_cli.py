"""The dataset benchmarks (compare_profiles.py, bench_dataset.py --per-core,
profile_generate.py): a bad value of a new option (``--size``, ``--backend-option``,
``--variant``, ``--profile``) is one line on stderr with exit status 2 and no result file (each
was a traceback, exit 1; bench_dataset's after a minute of warm-up in a child process)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE = ["core", *(f"plugins/{p}" for p in ("backend_mujoco", "backend_pybullet"))]


@pytest.mark.parametrize(
    ("script", "args", "words"),
    [
        ("compare_profiles.py", ("--size", "3"), "--size: expected 16-2048"),
        ("compare_profiles.py", ("--backend-option", "settle_rest_checks=0"), "settle_rest_che"),
        ("bench_dataset.py", ("--per-core", "--variant", "profile=FAST"), "--profile: expected"),
        ("bench_dataset.py", ("--per-core", "--variant", "settle_rest_checks=0"), "backend.se"),
        (
            "bench_dataset.py",
            ("--per-core", "--backends", "pybullet", "--variant", "profile=fast"),
            "mujoco only",
        ),  # fmt: skip
        ("profile_generate.py", ("--backend", "pybullet", "--profile", "fast"), "mujoco only"),
    ],
)
def test_bad_values_fail_in_one_line(tmp_path, script, args, words):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    out = tmp_path / "x.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / script), "--scenes", "1", *args]
    if script != "profile_generate.py":
        cmd += ["--out", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert not out.exists()


def test_per_core_child_leaves_mesa_threads_to_the_generator(monkeypatch):
    """The per-core child runs with every thread pool at 1 but without ``LP_NUM_THREADS`` (a
    user's value, or the old forced 1, would measure a rasteriser thread sharing the one core
    instead of what ``generate`` does by itself)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import _core_rate

    monkeypatch.setenv("LP_NUM_THREADS", "1")
    env = _core_rate._env(ROOT)
    assert "LP_NUM_THREADS" not in env
    assert env["OMP_NUM_THREADS"] == env["OPENBLAS_NUM_THREADS"] == "1"
    assert env["PYTHONPATH"].split(os.pathsep)[0] == str(ROOT / "core")
