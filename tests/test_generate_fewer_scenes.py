"""Review 32 D5: a rerun of `generate` with a smaller ``--scenes`` on a folder whose
dataset.json records more (an interrupted 400-scene run resumed with ``--scenes 40``) printed
"400 samples" while it held 40; now it says how many it holds and how to make the rest."""

from __future__ import annotations

import json
import subprocess
import sys

from _cli_helpers import checkout_env


def _generate(out, scenes: int) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "gentlegrasp", "generate", "--backend", "mujoco", "--split",
            "train", "--scenes", str(scenes), "--size", "32", "--seed", "1", "--out", str(out),
            "--no-progress", "--workers", "1"]  # fmt: skip
    return subprocess.run(argv, capture_output=True, text=True, env=checkout_env(), timeout=300)


def test_a_smaller_scenes_says_what_the_folder_holds(tmp_path):
    out = tmp_path / "d"
    r = _generate(out, 2)
    assert r.returncode == 0, r.stderr
    info = json.loads((out / "dataset.json").read_text())
    info["scenes"] = 5  # as an interrupted --scenes 5 run leaves it, with 2 samples done
    (out / "dataset.json").write_text(json.dumps(info, indent=1))
    r = _generate(out, 3)
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith(f"{out}: 3 of the 5 samples its dataset.json records (mujoco, "), last
    assert last.endswith("run the same command with --scenes 5 to make the other 2"), last
    r = _generate(out, 5)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1].startswith(f"{out}: 5 samples (mujoco, "), r.stdout
