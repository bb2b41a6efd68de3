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
each case keeps one hash set per CPU (``by_cpu``), all written by the reference commit's code.
On a CPU with a stored set the output must equal it; on any other the test runs the reference
commit's own code here (``tests/_reference_code.py``) and the output must equal that; without
that commit in git it fails and says why (``GENTLEGRASP_PIN_UNAVAILABLE=skip`` skips instead).
``python tests/data/make_reference.py --store`` stores this CPU's sets; a change meant to alter
the data moves ``made_with_commit`` and stores the sets afresh. One such change is excepted
instead: review 38 D4 relit MuJoCo on purpose, so its ``rgb.png`` is no longer pinned and its
``dataset.json`` is compared without the lighting revision it records since (review 40 D2);
moving the reference would drop the Intel Xeon sets, which cannot be made on this machine. For
the same reason every ``dataset.json`` is compared without its ``item_hashes`` (review 42 D4).
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest
from _reference_code import expected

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
        _HERE.update(
            make_reference.generate_reference(REFERENCE["cases"], REFERENCE["made_with_commit"])
        )
    return _HERE[case]


def _same_versions() -> str | None:
    """None if the installed versions are the reference's, else what differs."""
    diff = []
    for pkg, want in REFERENCE["versions"].items():
        have = md.version(pkg)
        if have != want:
            diff.append(f"{pkg} {have} (reference {want})")
    return ", ".join(diff) or None


def _without_the_later_records(out: Path, got: dict) -> dict:
    """``got`` with ``dataset.json``'s hash that of the file without what datasets record since
    the reference commit, written as the generator writes it (``json.dumps(indent=1)``), so
    that everything else in it is pinned: the item hashes (review 42 D4, every dataset) and
    MuJoCo's lighting revision (review 40 D2)."""
    import hashlib

    info = json.loads((out / "dataset.json").read_text())
    assert set(info.pop("item_hashes")) >= set(info["args"].get("items", ()))
    if info["args"]["backend"] == "mujoco":
        assert info["args"].pop("mjcf_lighting") == 2
    old = hashlib.sha256(json.dumps(info, indent=1).encode()).hexdigest()
    return {**got, "dataset.json": {**got["dataset.json"], "sha256": old}}


def _without_the_lighting_change(want: dict, got: dict) -> tuple[dict, dict]:
    """What of a MuJoCo dataset the reference still pins after review 38 D4 relit MuJoCo on
    purpose (its lights clipped light items to white; tests/test_cross_backend.py checks the
    new colours against PyBullet's): every file but ``rgb.png``."""
    keep = [f for f in want if not f.endswith("rgb.png")]
    assert len(keep) < len(want)  # the RGB images were there, and are left out
    return {f: want[f] for f in keep}, {f: got[f] for f in got if not f.endswith("rgb.png")}


@pytest.mark.parametrize("case", sorted(REFERENCE["cases"]))
def test_generated_files_match_reference(case: str, tmp_path: Path, monkeypatch) -> None:
    why = _same_versions()
    if why:
        pytest.skip(f"reference hashes were made with other library versions: {why}")
    ref = REFERENCE["cases"][case]
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if ref["args"]["backend"] == "mujoco" and gl not in ("", "egl"):
        pytest.skip(f"reference renders were made with EGL, MUJOCO_GL is {gl!r}")
    # a private mesh cache: mesh files are named by the item's digest, not their content, so a
    # shared cache would hand this run (or the reference run) meshes another code wrote
    monkeypatch.setenv("GENTLEGRASP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("GENTLEGRASP_ITEMS", raising=False)
    out = tmp_path / "ds"
    generate(GenerateArgs(**ref["args"]), out, workers=1, progress=False)
    got = _hash_dataset(out)
    want = expected(ref["by_cpu"], f"dataset reference {case}", lambda: _reference_made_here(case))
    got = _without_the_later_records(out, got)
    if ref["args"]["backend"] == "mujoco":
        want, got = _without_the_lighting_change(want, got)
    assert sorted(got) == sorted(want), "different files written"
    arrays = [f for f in want if "array_sha256" in want[f]]
    diff_pixels = [f for f in arrays if got[f]["array_sha256"] != want[f]["array_sha256"]]
    assert not diff_pixels, f"{case}: pixels differ from the reference in {diff_pixels}"
    diff_bytes = [f for f in want if got[f]["sha256"] != want[f]["sha256"]]
    assert not diff_bytes, f"{case}: bytes differ from the reference in {diff_bytes}"
