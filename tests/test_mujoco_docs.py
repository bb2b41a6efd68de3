"""docs/mujoco.md as a user reads it (review 22 D8, D9): the Python snippet runs as written in a
fresh interpreter, and the options table lists every ``MuJoCoConfig`` field."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from gentlegrasp_mujoco import MuJoCoConfig

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "mujoco.md").read_text()


def test_the_python_snippet_runs_as_written(tmp_path):
    """D8: it used SceneSpec and sr305_intrinsics without importing them (NameError)."""
    code = re.search(r"```python\n(.*?)```", DOC, re.S).group(1)
    check = "\nprint(out.depth.shape, len(state.items))\n"
    paths = ["core", "plugins/grasp_fge", "plugins/backend_pybullet", "plugins/backend_mujoco"]
    paths = [str(ROOT / p) for p in ["plugins/stiffness_pix2pix", *paths]]
    env = {
        **os.environ,
        "GENTLEGRASP_CACHE": str(tmp_path / "cache"),
        "PYTHONPATH": os.pathsep.join([*paths, os.environ.get("PYTHONPATH", "")]),
    }
    r = subprocess.run(
        [sys.executable, "-c", code + check], capture_output=True, text=True, env=env, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["(256,", "256)", "4"], r.stdout


def test_the_options_table_lists_every_option():
    """D9: the table left out settle_rest_checks."""
    section = DOC.split("## Options (`MuJoCoConfig`)")[1].split("\n## ")[0]
    rows = set(re.findall(r"^\| `(\w+)` \|", section, re.M))
    assert rows == set(MuJoCoConfig.model_fields)
