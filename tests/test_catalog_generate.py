"""`generate --items` draws each scene's items from any registered item (here the example mesh
items), and a typo is a one-line error with a did-you-mean."""

from __future__ import annotations

import json

import pytest
from _catalog_helpers import EXAMPLES, example_items, isolated_catalog  # noqa: F401

from gentlegrasp.dataset import GenerateArgs, generate, scene_spec_for
from gentlegrasp.errors import UserError

pytest.importorskip("coacd")  # the optional [mesh] extra


@pytest.mark.usefixtures("example_items")
def test_generate_with_mesh_items(tmp_path):
    items = ("foam_l_block", "soft_ball")
    args = GenerateArgs(
        backend="pybullet", split="unknown", scenes=2, size=64, mode="table", items_per_scene=2,
        items=items,
    )  # fmt: skip
    info = generate(args, tmp_path / "ds", workers=1, progress=False)
    assert info["args"]["items"] == list(items)
    for k in range(2):
        meta = json.loads((tmp_path / "ds" / "samples" / f"{k:06d}" / "meta.json").read_text())
        names = [it["name"] for it in meta["items"]]
        assert sorted(names) == sorted(items)  # 2 of 2, without replacement


def test_items_draw_depends_on_the_scene_seed_only():
    a = GenerateArgs(backend="x", split="train", scenes=1, mode="mixed", items=("a", "b", "c"))
    specs = [scene_spec_for(a, s) for s in range(20)]
    assert all(set(sp.items) <= {"a", "b", "c"} and len(sp.items) >= 1 for sp in specs)
    assert [scene_spec_for(a, s).items for s in range(20)] == [sp.items for sp in specs]
    assert len({sp.items for sp in specs}) > 3
    # without --items the scene draws from its split, as before
    assert scene_spec_for(GenerateArgs(backend="x", split="train", scenes=1), 5).items == ()


@pytest.mark.usefixtures("example_items")
def test_unknown_item_is_a_one_line_error(tmp_path):
    args = GenerateArgs(backend="pybullet", split="unknown", scenes=1, items=("foam_l_blok",))
    with pytest.raises(UserError) as e:
        generate(args, tmp_path / "ds", workers=1, progress=False)
    msg = str(e.value)
    assert msg.startswith(
        "--items: unknown catalog item 'foam_l_blok'; did you mean 'foam_l_block'?"
    )
    assert not (tmp_path / "ds").exists()
    assert EXAMPLES.is_dir()
