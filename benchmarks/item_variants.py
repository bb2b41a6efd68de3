"""Procedural variants of the catalog's *train* items, as a user catalog file.

    python benchmarks/item_variants.py --out data/train_variants.yaml [--per-item 4] [--seed 0]
        [--scale 0.8 1.25] [--hardness-jitter 8]
    GENTLEGRASP_ITEMS=data/train_variants.yaml gentlegrasp items --split train

For each of the shipped training items (``core/gentlegrasp/world/items/train.yaml``, the
only file read; the unknown items are never read) the file gets
``--per-item`` variants named ``PARENT_vNN`` (split ``train``, format ``gentlegrasp.items/1``,
docs/catalog.md):

* geometry: every length of the parent (a bottle's radius, body / shoulder / neck / cap heights,
  neck and cap radii, an oval ratio it sets; a box's three sides) times its own factor drawn
  log-uniformly in ``--scale`` (default 0.8-1.25, symmetric about 1 in log). A draw is
  redrawn (at most 1,000 times) until the schema's and the shape builder's constraints hold with
  the parent's own kind of margin: neck radius <= cap radius < the body's half-width
  (``oval x radius``), the base fillet and the bevel under half the smallest dimension, a
  resting side under 0.13 m, sides 5 mm - 0.5 m. A bottle's rib heights and label band follow
  its body height, a box's label band its height;
* hardness: one offset per variant drawn uniformly in +-``--hardness-jitter`` Shore points
  (the item's overall softness) plus an independent +-half that per reading (its parts), rounded
  to whole readings and clipped to the schema's 0-100; ``flat_soft`` (a difference) gets only the
  per-reading part. The falloff lengths are the parent's;
* mass: the parent's density times the variant's volume (the catalog's own mesh volume), so the
  density stays the parent's;
* appearance: the parent's colours (the depth input does not see them).

Deterministic: the same parent file, ``--seed`` and options give the same file byte for byte.
With ``--scale 1 1 --hardness-jitter 0`` every variant has its parent's geometry and hardness.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _args import ArgumentParser, check_out_file, int_range, seed_type  # noqa: E402

#: the shipped training catalog, the only parent file
TRAIN_CATALOG = Path(__file__).resolve().parents[1] / "core/gentlegrasp/world/items/train.yaml"
#: a resting side the gripper can span (Item.rest_rotations's check)
MAX_GRASP_SIDE = 0.13
MAX_REST_HEIGHT = 0.16
MAX_TRIES = 1000
BOTTLE_LENGTHS = (
    "radius",
    "body_height",
    "shoulder_height",
    "neck_radius",
    "neck_height",
    "cap_radius",
    "cap_height",
)
BOTTLE_READINGS = ("wall", "bottom", "shoulder", "neck", "cap")
BOX_READINGS = ("face", "top", "edge", "corner")


def _round_m(x: float) -> float:
    """Metres to 0.01 mm (exact for the catalog's own values)."""
    return round(float(x), 5)


def _bottle_ok(g: dict[str, Any]) -> bool:
    half = g["radius"] * g.get("oval", 1.0)
    fillet = g.get("base_fillet", 0.006)
    height = g["body_height"] + g["shoulder_height"] + g["neck_height"] + g["cap_height"]
    return (
        g["neck_radius"] <= g["cap_radius"] < half
        and fillet < min(half, g["body_height"]) / 2
        and 0.005 <= height <= 0.5
        and 0.005 <= 2 * g["radius"] <= 0.5
        and 2 * g["radius"] * g.get("oval", 1.0) < MAX_GRASP_SIDE
    )


def _box_ok(g: dict[str, Any]) -> bool:
    size = g["size"]
    return (
        all(0.005 <= s <= 0.5 for s in size)
        and g.get("bevel", 0.002) < min(size) / 2
        and any(  # a resting side as Item.rest_rotations accepts it (side k vertical)
            size[k] < MAX_REST_HEIGHT
            and min(s for i, s in enumerate(size) if i != k) <= MAX_GRASP_SIDE
            for k in range(3)
        )
    )


def _jitter_geometry(g: dict[str, Any], rng: np.random.Generator, lo: float, hi: float) -> dict:
    """The parent's geometry with every length scaled; redrawn until the constraints hold."""
    a, b = math.log(lo), math.log(hi)
    for _ in range(MAX_TRIES):
        out = dict(g)
        if g["type"] == "bottle":
            f = np.exp(rng.uniform(a, b, len(BOTTLE_LENGTHS) + 1))
            for k, fk in zip(BOTTLE_LENGTHS, f[:-1], strict=True):
                out[k] = _round_m(g[k] * fk)
            if "oval" in g:
                out["oval"] = round(min(1.0, g["oval"] * float(f[-1])), 4)
            ok = _bottle_ok(out)
        else:
            f = np.exp(rng.uniform(a, b, 3))
            out["size"] = [_round_m(s * fk) for s, fk in zip(g["size"], f, strict=True)]
            ok = _box_ok(out)
        if ok:
            return out
    raise ValueError(f"no variant of {g} within the constraints after {MAX_TRIES} draws")


def _reading(x: float, shift: float) -> int | float:
    v = min(100.0, max(0.0, x + shift))
    return int(round(v)) if shift else x


def _jitter_hardness(h: dict[str, Any], kind: str, rng: np.random.Generator, j: float) -> dict:
    """The parent's readings moved by one common offset plus an independent half-size part."""
    common = float(rng.uniform(-j, j)) if j else 0.0
    out = dict(h)
    for k in BOTTLE_READINGS if kind == "bottle" else BOX_READINGS:
        if k in h:
            out[k] = _reading(h[k], common + (float(rng.uniform(-j / 2, j / 2)) if j else 0.0))
    if "flat_soft" in h:
        out["flat_soft"] = _reading(h["flat_soft"], float(rng.uniform(-j / 2, j / 2)) if j else 0.0)
    if "ribs" in h:
        out["ribs"] = [
            {**r, "hardness": _reading(r["hardness"], common + float(rng.uniform(-j / 2, j / 2)))}
            if j
            else dict(r)
            for r in h["ribs"]
        ]
    return out


def _volume(entry: dict[str, Any]) -> float:
    from gentlegrasp.world.catalog import item_from_entry

    return item_from_entry(entry, base_dir=".", source="item_variants").volume


def make_variants(
    per_item: int = 4,
    *,
    seed: int = 0,
    scale: tuple[float, float] = (0.8, 1.25),
    hardness_jitter: float = 8.0,
    parents: Path = TRAIN_CATALOG,
) -> dict[str, Any]:
    """The catalog data (``{"format", "items"}``) of ``per_item`` variants of every train item
    of ``parents`` (in file order, variant numbers 01..), drawn from ``seed``."""
    lo, hi = scale
    if not 0 < lo <= 1 <= hi:
        raise ValueError(f"scale: expected 0 < lo <= 1 <= hi, got {scale}")
    if not 0 <= hardness_jitter <= 50:
        raise ValueError(f"hardness_jitter: expected 0-50 Shore points, got {hardness_jitter}")
    if not 1 <= per_item <= 99:
        raise ValueError(f"per_item: expected 1-99, got {per_item}")
    data = yaml.safe_load(parents.read_text())
    rng = np.random.default_rng(seed)
    items = []
    for parent in data["items"]:
        if parent["split"] != "train" or parent["geometry"]["type"] not in ("bottle", "box"):
            continue
        g0, h0 = parent["geometry"], parent.get("hardness", {})
        v0 = _volume(parent)
        for n in range(1, per_item + 1):
            g = _jitter_geometry(g0, rng, lo, hi)
            h = _jitter_hardness(h0, g0["type"], rng, hardness_jitter)
            ap = dict(parent["appearance"])
            if g0["type"] == "bottle":
                zf = g["body_height"] / g0["body_height"]
                if "ribs" in h:
                    h["ribs"] = [
                        {**r, "z": _round_m(r["z"] * zf), "half_width": r["half_width"]}
                        for r in h["ribs"]
                    ]
            else:
                zf = g["size"][2] / g0["size"][2]
            ap["label_band"] = [_round_m(z * zf) for z in ap["label_band"]]
            entry = {
                "name": f"{parent['name']}_v{n:02d}",
                "title": f"{parent.get('title', parent['name'])} (variant {n:02d})",
                "category": parent["category"],
                "split": "train",
                "mass": 1.0,  # replaced below: the parent's density times this volume
                "appearance": ap,
                "geometry": g,
                "hardness": h,
            }
            entry["mass"] = round(float(parent["mass"]) * _volume(entry) / v0, 4)
            items.append(entry)
    return {"format": "gentlegrasp.items/1", "items": items}


def write_variants(path: Path, data: dict[str, Any], header: str = "") -> None:
    """``data`` as a catalog YAML file (block style, keys in insertion order)."""
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=False, width=100)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(header + text)


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="item_variants.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="catalog YAML to write")
    ap.add_argument(
        "--per-item", type=int_range(1, 99), default=4, help="variants per train item [4]"
    )
    ap.add_argument("--seed", type=seed_type, default=0, help="random seed [0]")
    ap.add_argument(
        "--scale", type=float, nargs=2, default=(0.8, 1.25), metavar=("LO", "HI"),
        help="range of each length's factor (log-uniform) [0.8 1.25]",
    )  # fmt: skip
    ap.add_argument(
        "--hardness-jitter", type=float, default=8.0, help="+- Shore points of the offset [8]"
    )
    a = ap.parse_args(argv)
    check_out_file(ap, a.out)
    try:
        data = make_variants(
            a.per_item, seed=a.seed, scale=tuple(a.scale), hardness_jitter=a.hardness_jitter
        )
    except ValueError as exc:
        ap.error(str(exc))
    cmd = " ".join(
        ["python benchmarks/item_variants.py", f"--out {a.out}", f"--per-item {a.per_item}",
         f"--seed {a.seed}", f"--scale {a.scale[0]:g} {a.scale[1]:g}",
         f"--hardness-jitter {a.hardness_jitter:g}"]
    )  # fmt: skip
    header = (
        f"# {len(data['items'])} variants of the shipped train items, written by\n#   {cmd}\n"
        "# (docs/catalog.md, 'Item variants'); load with GENTLEGRASP_ITEMS=THIS_FILE.\n"
    )
    write_variants(a.out, data, header)
    print(f"{a.out}: {len(data['items'])} variants of {len(data['items']) // a.per_item} items")
    return 0


if __name__ == "__main__":
    sys.exit(main())
