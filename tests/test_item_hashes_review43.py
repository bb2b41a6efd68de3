"""Review 43 D4: the item-hash refusal's cause and way out are built from what changed (a
changed user item: restore it, naming where it is defined; a changed shipped item: finish
with the gentlegrasp that began it; an added item: remove it; a gone one: restore it). They
also take the split path (an item added to or removed from the split), which review 42's
tests left untried. Review 43 D5: a hash that sees mass, category and looks alone, and a
finished folder or dataset, which is re-summarised (re-run) without a refusal and keeps the
hashes (the dataset.json bytes) it records."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest
from _catalog_helpers import EXAMPLES, isolated_catalog, reset_catalog  # noqa: F401
from _cli_helpers import error_line, run_main

pytestmark = pytest.mark.usefixtures("isolated_catalog")


def _add(capsys, name: str, stiffness: str = "20", mass: str = "0.1") -> None:
    """``items add`` of the example ball as ``name`` (``--force``), then the catalog as a new
    process would load it."""
    argv = ["items", "add", EXAMPLES / "soft_ball.stl", "--name", name, "--units", "mm"]
    code, _, err = run_main([*argv, "--stiffness", stiffness, "--mass", mass, "--force"], capsys)
    assert code == 0, err
    reset_catalog()


def _source(name: str) -> str:
    from gentlegrasp.world.catalog import get_item

    return get_item(name).source


EVAL = ["evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scorer", "fge"]
EVAL += ["--estimator", "ground_truth", "--size", "64", "--scenes", "2"]


def _interrupt(out) -> None:
    for p in (out / "scenes").glob("000001.*"):  # interrupted after scene 0
        p.unlink()


def test_a_changed_user_item_names_where_it_is_defined(tmp_path, capsys):
    out = tmp_path / "ei"
    _add(capsys, "rv_ball")
    assert run_main([*EVAL, "--item", "rv_ball", "--out", out], capsys)[0] == 0
    _interrupt(out)
    _add(capsys, "rv_ball", stiffness="95")
    line = error_line(*run_main([*EVAL, "--item", "rv_ball", "--out", out], capsys))
    assert line == (
        f"error: --out {out}: the definition of item rv_ball changed since its scenes were "
        "made (item.yaml, mesh or another of its files: `items add --force`?); a resume would "
        "mix two items of one name in one summary. To finish it, restore rv_ball as it was "
        f"({_source('rv_ball')}), or use another --out"
    )


def test_an_item_added_to_the_split_is_to_be_removed(tmp_path, capsys):
    out = tmp_path / "ev_add"
    argv = [*EVAL, "--split", "unknown", "--out", out]
    assert run_main(argv, capsys)[0] == 0
    _interrupt(out)
    _add(capsys, "rv_new")  # split unknown
    line = error_line(*run_main(argv, capsys))
    assert line == (
        f"error: --out {out}: rv_new now drawn from --split unknown too (added?); a resume "
        "would mix scenes drawn from two sets of items in one summary. To finish it, remove "
        "rv_new from the catalog, or give it another split, or use another --out"
    )
    assert not (out / "scenes" / "000001.json").exists()


def test_an_item_gone_from_the_split_is_to_be_restored(tmp_path, capsys):
    out = tmp_path / "ev_gone"
    _add(capsys, "rv_gone")
    argv = [*EVAL, "--split", "unknown", "--out", out]
    assert run_main(argv, capsys)[0] == 0
    _interrupt(out)
    shutil.rmtree(next((tmp_path / "xdg").rglob("item.yaml")).parent)
    reset_catalog()
    line = error_line(*run_main(argv, capsys))
    assert line == (
        f"error: --out {out}: rv_gone no longer drawn from --split unknown (removed or "
        "moved?); a resume would mix scenes drawn from two sets of items in one summary. To "
        "finish it, restore rv_gone, or use another --out"
    )


def test_a_changed_shipped_item_is_finished_with_the_gentlegrasp_that_began_it(tmp_path, capsys):
    out = tmp_path / "ev_ship"
    argv = [*EVAL, "--item", "soap_box", "--out", out]
    assert run_main(argv, capsys)[0] == 0
    _interrupt(out)
    m = json.loads((out / "manifest.json").read_text())
    m["item_hashes"]["soap_box"] = "0" * 16  # as after an upgrade that changed the item
    (out / "manifest.json").write_text(json.dumps(m))
    line = error_line(*run_main(argv, capsys))
    assert line == (
        f"error: --out {out}: the shipped item soap_box changed since its scenes were made "
        "(another gentlegrasp version?); a resume would mix two items of one name in one "
        "summary. To finish it, use the gentlegrasp that began it (shipped item "
        "soap_box), or use another --out"
    )
    m["item_hashes"] = ["soap_box"]  # not a mapping: nothing to restore
    (out / "manifest.json").write_text(json.dumps(m))
    line = error_line(*run_main(argv, capsys))
    assert line == (
        f"error: --out {out}: its record of the items drawn (item_hashes) is not a mapping of "
        'names to hashes (["soap_box"]): cannot check what a resume would mix in one '
        "summary; use another --out"
    )


# review 43 D5: tests that kill mutants review 42's tests let live
def test_a_finished_folder_is_resummarised_and_keeps_its_hashes(tmp_path, capsys):
    out = tmp_path / "done"
    _add(capsys, "rv_ball")
    argv = [*EVAL, "--item", "rv_ball", "--out", out]
    assert run_main(argv, capsys)[0] == 0
    first = json.loads((out / "manifest.json").read_text())["item_hashes"]
    _add(capsys, "rv_ball", stiffness="95")
    code, _, err = run_main(argv, capsys)
    assert code == 0, err  # every scene done: nothing runs, nothing mixes
    assert json.loads((out / "manifest.json").read_text())["item_hashes"] == first


GEN = ["generate", "--backend", "pybullet", "--items", "rv_ball", "--size", "64", "--scenes", "2"]


def test_a_finished_dataset_keeps_its_dataset_json(tmp_path, capsys):
    out = tmp_path / "ds"
    _add(capsys, "rv_ball")
    assert run_main([*GEN, "--out", out], capsys)[0] == 0
    before = (out / "dataset.json").read_bytes()
    _add(capsys, "rv_ball", stiffness="95")
    code, _, err = run_main([*GEN, "--out", out], capsys)
    assert code == 0, err
    assert (out / "dataset.json").read_bytes() == before  # train's fingerprint unchanged


@pytest.mark.parametrize(
    "change",
    [{"mass": 0.2}, {"category": "other"}, {"appearance": "looks"}],
    ids=["mass", "category", "appearance"],
)
def test_the_hash_sees_mass_category_and_looks_alone(change):
    from gentlegrasp.world.catalog import get_item

    it = get_item("soap_box")
    if "appearance" in change:
        change = {"appearance": dataclasses.replace(it.appearance, body=(0.5, 0.5, 0.5, 1.0))}
    assert dataclasses.replace(it, **change).content_hash() != it.content_hash()
