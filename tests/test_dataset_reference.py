"""The generated dataset is byte-identical to the one the code before the speed work wrote.

``tests/data/dataset_reference.json`` holds the sha256 of every file that main's code at
commit 87baff2 wrote for three small datasets (MuJoCo bin, MuJoCo mixed with table scenes,
PyBullet bin), hashed by ``tests/data/hash_dataset.py`` (hashlib and OpenCV only, no
gentlegrasp code). Reusing the renderer's context, rewriting the noise model or changing how a
sample is written must not change a single byte. The hashes pin one set of simulator and
library versions and MuJoCo's default EGL platform; with other versions or ``MUJOCO_GL`` the
simulators and rasterisers may round differently, so the test says so and skips rather than
fail for a reason that is not the code's. (A different CPU or GL driver can also move a last
bit; a change meant to alter the data regenerates the hashes: ``gentlegrasp generate`` with the
``command`` of each case, then ``python tests/data/hash_dataset.py``.)
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import sys
from pathlib import Path

import pytest

from gentlegrasp.dataset import GenerateArgs, generate

DATA = Path(__file__).parent / "data"
REFERENCE = json.loads((DATA / "dataset_reference.json").read_text())


def _hash_dataset(root: Path) -> dict:
    sys.path.insert(0, str(DATA))
    try:
        from hash_dataset import hash_dataset
    finally:
        sys.path.remove(str(DATA))
    return hash_dataset(root)


def _same_versions() -> str | None:
    """None if the installed versions are the reference's, else what differs."""
    diff = []
    for pkg, want in REFERENCE["versions"].items():
        have = md.version(pkg)
        if have != want:
            diff.append(f"{pkg} {have} (reference {want})")
    return ", ".join(diff) or None


@pytest.mark.parametrize("case", sorted(REFERENCE["cases"]))
def test_generated_files_match_reference(case: str, tmp_path: Path) -> None:
    why = _same_versions()
    if why:
        pytest.skip(f"reference hashes were made with other library versions: {why}")
    ref = REFERENCE["cases"][case]
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if ref["args"]["backend"] == "mujoco" and gl not in ("", "egl"):
        pytest.skip(f"reference renders were made with EGL, MUJOCO_GL is {gl!r}")
    out = tmp_path / "ds"
    generate(GenerateArgs(**ref["args"]), out, workers=1, progress=False)
    got = _hash_dataset(out)
    want = ref["files"]
    assert sorted(got) == sorted(want), "different files written"
    arrays = [f for f in want if "array_sha256" in want[f]]
    diff_pixels = [f for f in arrays if got[f]["array_sha256"] != want[f]["array_sha256"]]
    assert not diff_pixels, f"{case}: pixels differ from the reference in {diff_pixels}"
    diff_bytes = [f for f in want if got[f]["sha256"] != want[f]["sha256"]]
    assert not diff_bytes, f"{case}: bytes differ from the reference in {diff_bytes}"
