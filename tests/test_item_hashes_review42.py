"""Review 42 D4: ``items add --force`` between an interrupted run and its resume mixed two items
of one name: ``evaluate`` and ``generate`` recorded item names only. The manifest and
``dataset.json`` now record each drawn item's :meth:`Item.content_hash` (its resolved
definition, mesh file bytes included) and a resume whose items changed is refused, in one line
naming the item and both ways out; with the item restored, the same folder resumes. A folder
from before (no ``item_hashes``) resumes as before."""

from __future__ import annotations

import json
import shutil

import pytest
from _catalog_helpers import EXAMPLES, isolated_catalog, reset_catalog  # noqa: F401
from _cli_helpers import error_line, run_main

pytestmark = pytest.mark.usefixtures("isolated_catalog")


def _add(capsys, stiffness: str, mass: str = "0.1") -> None:
    """``items add`` of the example ball as rv_ball (``--force``: over the last one), then
    the catalog as a new process would load it."""
    argv = ["items", "add", EXAMPLES / "soft_ball.stl", "--name", "rv_ball", "--units", "mm"]
    code, _, err = run_main([*argv, "--stiffness", stiffness, "--mass", mass, "--force"], capsys)
    assert code == 0, err
    reset_catalog()


def _source() -> str:
    """Where rv_ball is defined (``user: .../item.yaml``), as the refusal names it."""
    from gentlegrasp.world.catalog import get_item

    return get_item("rv_ball").source


EVAL = ["evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scorer", "fge"]
EVAL += ["--estimator", "ground_truth", "--item", "rv_ball", "--size", "64", "--scenes", "2"]


def test_evaluate_refuses_a_resume_after_the_item_changed(tmp_path, capsys):
    out = tmp_path / "ei"
    _add(capsys, "20")
    code, _, err = run_main([*EVAL, "--out", out], capsys)
    assert code == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    first = manifest["item_hashes"]
    assert list(first) == ["rv_ball"]
    for p in (out / "scenes").glob("000001.*"):  # interrupted after scene 0
        p.unlink()
    _add(capsys, "95", mass="0.2")
    line = error_line(*run_main([*EVAL, "--out", out], capsys))
    assert line == (
        f"error: --out {out}: the definition of item rv_ball changed since its scenes were "
        "made (item.yaml, mesh or another of its files: `items add --force`?); a resume would "
        "mix two items of one name in one summary. To finish it, restore rv_ball as it was "
        f"({_source()}), or use another --out"
    )
    assert not (out / "scenes" / "000001.json").exists()
    _add(capsys, "20")  # restored: the same folder resumes and finishes
    code, _, err = run_main([*EVAL, "--out", out], capsys)
    assert code == 0, err
    assert (out / "scenes" / "000001.json").exists()
    assert json.loads((out / "manifest.json").read_text())["item_hashes"] == first


def test_a_manifest_without_item_hashes_resumes_as_before(tmp_path, capsys):
    out = tmp_path / "old"
    _add(capsys, "20")
    assert run_main([*EVAL, "--out", out], capsys)[0] == 0
    m = json.loads((out / "manifest.json").read_text())
    del m["item_hashes"]  # as written before review 42
    (out / "manifest.json").write_text(json.dumps(m))
    for p in (out / "scenes").glob("000001.*"):
        p.unlink()
    _add(capsys, "95")
    code, _, err = run_main([*EVAL, "--out", out], capsys)
    assert code == 0, err  # nothing to compare
    m = json.loads((out / "manifest.json").read_text())
    assert set(m["item_hashes"]) == {"rv_ball"} and m["item_hashes_recorded_after_scenes"] == 1


GEN = ["generate", "--backend", "pybullet", "--items", "rv_ball", "--size", "64", "--scenes", "2"]


def test_generate_refuses_a_resume_after_the_item_changed(tmp_path, capsys):
    out = tmp_path / "ds"
    _add(capsys, "20")
    code, _, err = run_main([*GEN, "--out", out], capsys)
    assert code == 0, err
    first = json.loads((out / "dataset.json").read_text())["item_hashes"]
    assert list(first) == ["rv_ball"]
    shutil.rmtree(out / "samples" / "000001")  # interrupted after sample 0
    _add(capsys, "95", mass="0.2")
    line = error_line(*run_main([*GEN, "--out", out], capsys))
    assert line == (
        f"error: {out}: the definition of item rv_ball changed since its scenes were made "
        "(item.yaml, mesh or another of its files: `items add --force`?); a resume would mix "
        "two items of one name in one dataset. To finish it, restore rv_ball as it was "
        f"({_source()}), or use another --out"
    )
    assert not (out / "samples" / "000001").exists()
    _add(capsys, "20")
    code, _, err = run_main([*GEN, "--out", out], capsys)
    assert code == 0, err
    assert json.loads((out / "dataset.json").read_text())["item_hashes"] == first


def test_the_hash_covers_the_mesh_bytes_not_the_folder(tmp_path, capsys):
    """The same item.yaml and mesh in another folder: the same hash; one byte of the mesh
    more: another."""
    from gentlegrasp.world.catalog import get_item, load_item_file

    _add(capsys, "20")
    h = get_item("rv_ball").content_hash()
    src = next((tmp_path / "xdg").rglob("item.yaml")).parent
    moved = shutil.copytree(src, tmp_path / "moved")
    assert load_item_file(moved / "item.yaml")[0].content_hash() == h
    mesh = next(p for p in moved.iterdir() if p.suffix == ".stl")
    mesh.write_bytes(mesh.read_bytes() + b" ")
    assert load_item_file(moved / "item.yaml")[0].content_hash() != h


def test_the_drawn_items_are_the_cycled_ones_or_the_split(monkeypatch):
    from gentlegrasp.evaluation import build_args
    from gentlegrasp.world.catalog import item_names

    kw = dict(backend="pybullet", scorers=["fge"], estimators=["constant"])
    assert build_args(**kw, items=["soap_box"]).drawn_items() == (["soap_box"], "--item")
    clutter = build_args(**kw, mode="clutter", split="train")
    assert clutter.drawn_items() == (item_names("train"), "--split train")


def test_a_dataset_without_item_hashes_resumes_as_before(tmp_path, capsys):
    out = tmp_path / "old"
    _add(capsys, "20")
    assert run_main([*GEN, "--out", out], capsys)[0] == 0
    info = json.loads((out / "dataset.json").read_text())
    del info["item_hashes"]  # as written before review 42
    (out / "dataset.json").write_text(json.dumps(info, indent=1))
    shutil.rmtree(out / "samples" / "000001")
    _add(capsys, "95")
    code, _, err = run_main([*GEN, "--out", out], capsys)
    assert code == 0, err  # nothing to compare, and nothing claimed for its samples
    assert "item_hashes" not in json.loads((out / "dataset.json").read_text())
