"""The generated dataset is byte-identical to the one the code before the speed work wrote.

``tests/data/dataset_reference.json`` holds the sha256 of every file that main's code at
commit 87baff2 wrote for three small datasets (MuJoCo bin, MuJoCo mixed with table scenes,
PyBullet bin), hashed by ``tests/data/hash_dataset.py`` (hashlib and OpenCV only, no
gentlegrasp code). Reusing the renderer's context, rewriting the noise model or changing how a
sample is written must not change a single byte. The hashes pin one set of simulator and
library versions and MuJoCo's default EGL platform; with other versions or ``MUJOCO_GL`` the
simulators and rasterisers may round differently, so the test says so and skips rather than
fail for a reason that is not the code's.

A different CPU also moves last bits (the reference commit's own code wrote other ``meta.json``
digits and one other MuJoCo pile on an AMD EPYC than on the Intel Xeon of the first hashes), so
each case keeps one hash set per CPU it was made on, all by the reference commit's code
(``other_machines``), and the output must equal one of them. On a machine none of them
matches, the test runs the reference commit's own code here (``tests/data/make_reference.py``:
its tree from ``git archive``, its ``generate`` in a subprocess) and the output must equal
that; without the commit in git (a shallow clone) it skips and says why. A change meant to
alter the data regenerates the hashes with ``make_reference.py`` after moving
``made_with_commit``.
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest

from gentlegrasp.dataset import GenerateArgs, generate

DATA = Path(__file__).parent / "data"
REFERENCE = json.loads((DATA / "dataset_reference.json").read_text())
_HERE: dict[str, Any] = {}


def _hash_dataset(root: Path) -> dict:
    sys.path.insert(0, str(DATA))
    try:
        from hash_dataset import hash_dataset
    finally:
        sys.path.remove(str(DATA))
    return hash_dataset(root)


def _reference_made_here(case: str) -> dict:
    """The hashes of what the reference commit's own code writes for ``case`` on this machine."""
    if not _HERE:
        sys.path.insert(0, str(DATA))
        try:
            import make_reference
        finally:
            sys.path.remove(str(DATA))
        try:
            _HERE.update(
                make_reference.generate_reference(REFERENCE["cases"], REFERENCE["made_with_commit"])
            )
        except make_reference.ReferenceUnavailable as e:
            pytest.skip(f"no stored hash set matches and the reference code is not at hand: {e}")
    return _HERE[case]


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
    known = [ref["files"], *(m["files"] for m in ref.get("other_machines", []))]
    want = got if got in known else _reference_made_here(case)
    assert sorted(got) == sorted(want), "different files written"
    arrays = [f for f in want if "array_sha256" in want[f]]
    diff_pixels = [f for f in arrays if got[f]["array_sha256"] != want[f]["array_sha256"]]
    assert not diff_pixels, f"{case}: pixels differ from the reference in {diff_pixels}"
    diff_bytes = [f for f in want if got[f]["sha256"] != want[f]["sha256"]]
    assert not diff_bytes, f"{case}: bytes differ from the reference in {diff_bytes}"
