"""Run an older commit's code on this machine, for pinned-output tests.

Several tests pin what the code wrote *before* a refactor or a speed change (hashes of datasets,
poses after settling, grasp outcomes). Those values hold for one CPU: a different one moves last
bits of the simulators' floating point (on an AMD EPYC the reference commits' own code settles
one MuJoCo pile 2e-9 m elsewhere and writes other ``meta.json`` digits than on the Intel Xeon
that made the stored values). So a pin test compares with its stored values first and, when
none match, with what the reference commit's own code gives *here*: the commit's tree comes out
of git (``git archive``, the work tree is untouched) into a temporary folder and runs in a
subprocess with that tree first on ``PYTHONPATH``. Nothing of the code under test is used to
make the reference.
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
PACKAGE_DIRS = (
    "core",
    "plugins/stiffness_pix2pix",
    "plugins/grasp_fge",
    "plugins/backend_pybullet",
    "plugins/backend_mujoco",
)
_TREES: dict[str, Path] = {}


class ReferenceUnavailable(RuntimeError):
    """The reference commit's tree cannot be had here (no git, or a shallow clone)."""


def export_tree(commit: str) -> Path:
    """``commit``'s tree in a temporary folder (one per commit and process, removed at exit)."""
    if commit in _TREES:
        return _TREES[commit]
    if shutil.which("git") is None:
        raise ReferenceUnavailable("git is not installed")
    dest = Path(tempfile.mkdtemp(prefix=f"gg-ref-{commit[:8]}-"))
    atexit.register(shutil.rmtree, dest, ignore_errors=True)
    tar = dest / "tree.tar"
    proc = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", "-o", str(tar), commit],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise ReferenceUnavailable(
            f"git cannot export commit {commit[:12]} (a shallow clone?): {proc.stderr.strip()}"
        )
    with tarfile.open(tar) as t:
        t.extractall(dest / "tree", filter="data")
    tar.unlink()
    _TREES[commit] = dest / "tree"
    return _TREES[commit]


def run_python(
    commit: str,
    args: list[str],
    *,
    cwd: Path | None = None,
    env: dict[str, str | None] | None = None,
) -> str:
    """stdout of ``python ARGS`` with ``commit``'s packages first on the import path
    (``env``: variables to set, or with None to unset)."""
    tree = export_tree(commit)
    full = dict(os.environ)
    for k, v in (env or {}).items():
        if v is None:
            full.pop(k, None)
        else:
            full[k] = v
    full["PYTHONPATH"] = os.pathsep.join(str(tree / p) for p in PACKAGE_DIRS)
    full["OMP_NUM_THREADS"] = "1"
    proc = subprocess.run(
        [sys.executable, *args], cwd=cwd or tree, env=full, capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"the reference commit {commit[:12]}'s code failed (rc {proc.returncode}) on "
            f"{args}: {proc.stderr.strip()[-2000:]}"
        )
    return proc.stdout
