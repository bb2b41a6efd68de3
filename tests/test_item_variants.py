"""``benchmarks/item_variants.py``: procedural variants of the train items, as a user catalog
that the real catalog loader accepts; deterministic; from the train items only; a zero jitter
gives back the parents."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml
from _cli_helpers import benchmark_script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from item_variants import make_variants, write_variants  # noqa: E402

from gentlegrasp.world import catalog  # noqa: E402
from gentlegrasp.world._catalog_schema import BottleGeometry  # noqa: E402

ITEMS = ROOT / "core/gentlegrasp/world/items"
#: the lengths every variant scales, from the catalog schema (not from the generator under test):
#: a bottle's fields but its type, ovality and base fillet, a box's size
GEOMETRY = {
    "bottle": tuple(
        k for k in BottleGeometry.model_fields if k not in ("type", "oval", "base_fillet")
    ),
    "box": ("size",),
}


def _parents() -> dict[str, dict]:
    return {it["name"]: it for it in yaml.safe_load((ITEMS / "train.yaml").read_text())["items"]}


def _parent_of(name: str) -> str:
    base, _, num = name.rpartition("_v")
    assert len(num) == 2 and num.isdigit(), name
    return base


@pytest.fixture(scope="module")
def variants(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[catalog.Item]]:
    path = tmp_path_factory.mktemp("variants") / "variants.yaml"
    write_variants(path, make_variants(3, seed=5))
    return path, catalog.load_item_file(path)


def test_the_file_loads_through_the_catalog_and_every_item_is_usable(variants) -> None:
    path, items = variants
    assert len(items) == 3 * 15
    for it in items:
        assert it.split == "train"
        it.check()  # meshes, collision, density 20-3000 kg/m^3, a graspable resting side
        assert it.rest_rotations()
        lo, hi = it.stiffness_range()
        assert 0.1 <= lo <= hi <= 1.0


def test_density_is_the_parents(variants) -> None:
    _, items = variants
    for it in items:
        parent = catalog.get_item(_parent_of(it.name))
        assert it.mass / it.volume == pytest.approx(parent.mass / parent.volume, rel=2e-3)


def test_variants_differ_from_their_parent_in_shape_and_hardness(variants) -> None:
    path, _ = variants
    parents = _parents()
    entries = yaml.safe_load(path.read_text())["items"]
    for e in entries:
        p = parents[_parent_of(e["name"])]
        assert e["category"] == p["category"] and e["geometry"]["type"] == p["geometry"]["type"]
        for k in GEOMETRY[p["geometry"]["type"]]:
            assert e["geometry"][k] != p["geometry"][k], (e["name"], k)
        assert e["hardness"] != p["hardness"], e["name"]
        for k, v in e["hardness"].items():
            if k in ("ribs", "falloff"):
                continue
            assert 0 <= v <= 100 and abs(v - p["hardness"][k]) <= 8 * 1.5 + 0.5, (e["name"], k)
        g, g0 = e["geometry"], p["geometry"]
        if g["type"] == "box":
            ratios = [a / b for a, b in zip(g["size"], g0["size"], strict=True)]
        else:
            ratios = [g[k] / g0[k] for k in GEOMETRY["bottle"]]
        assert all(0.8 - 1e-3 <= r <= 1.25 + 1e-3 for r in ratios), (e["name"], ratios)
    # the variants of one parent differ from each other too
    assert len({yaml.safe_dump(e["geometry"]) for e in entries}) == len(entries)


def test_same_seed_same_file_other_seed_other_file(tmp_path: Path) -> None:
    path = tmp_path / "v.yaml"  # the header names the file: the same path each time
    runs = []
    for seed in (1, 1, 2):
        r = benchmark_script("item_variants.py", ["--out", str(path), "--seed", str(seed)])
        assert r.returncode == 0, r.stderr
        runs.append(path.read_bytes())
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    a = path
    a.write_bytes(runs[0])
    names = [e["name"] for e in yaml.safe_load(a.read_text())["items"]]
    assert len(names) == 4 * 15 and names[0] == "water_bottle_v01"


def test_only_train_items_are_parents_and_no_unknown_item_is_used(variants) -> None:
    path, _ = variants
    unknown = yaml.safe_load((ITEMS / "unknown.yaml").read_text())["items"]
    unknown_names = {u["name"] for u in unknown}
    parents = _parents()
    for e in yaml.safe_load(path.read_text())["items"]:
        assert _parent_of(e["name"]) in parents
        assert not any(e["name"].startswith(u) for u in unknown_names)
        # no unknown item's geometry, copied: every variant's nearest shipped item is its parent
        for u in unknown:
            if u["geometry"]["type"] == e["geometry"]["type"] and u["geometry"]["type"] != "mesh":
                assert e["geometry"] != u["geometry"]
                assert e["hardness"] != u["hardness"]


def test_zero_jitter_gives_the_parents_geometry_and_hardness() -> None:
    parents = _parents()
    data = make_variants(2, seed=3, scale=(1.0, 1.0), hardness_jitter=0)
    for e in data["items"]:
        p = parents[_parent_of(e["name"])]
        assert e["geometry"] == p["geometry"]
        assert e["hardness"] == p["hardness"]
        assert e["appearance"] == p["appearance"]
        assert e["mass"] == pytest.approx(p["mass"], rel=1e-6)
        v = catalog.item_from_entry(e, base_dir=".", source="t")
        parent = catalog.get_item(p["name"])
        pts = parent.mesh().sample_surface(500, 0)
        assert (v.stiffness_at(pts) == parent.stiffness_at(pts)).all()


def test_bad_options_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="scale"):
        make_variants(1, scale=(1.1, 1.3))
    with pytest.raises(ValueError, match="hardness_jitter"):
        make_variants(1, hardness_jitter=-1)
    r = benchmark_script("item_variants.py", ["--out", str(tmp_path / "x.yaml"), "--per-item", "0"])
    assert r.returncode == 2 and "--per-item: 0" in r.stderr and "Traceback" not in r.stderr
    r = benchmark_script("item_variants.py", ["--out", str(tmp_path / "x.yaml"), "--seed", "-1"])
    assert r.returncode == 2 and "--seed: -1" in r.stderr and "Traceback" not in r.stderr
    r = benchmark_script("item_variants.py", ["--out", str(tmp_path)])  # a folder
    assert r.returncode == 2 and "--out" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.yaml").exists()
