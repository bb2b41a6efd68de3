"""What item-pixel RMSE a depth-only stiffness model could reach on a split: oracle maps.

    python benchmarks/stiffness_bounds.py --data data/data_unknown_pybullet \\
        --train-data data/train_mixed [--out bounds.json]

Each row is a stiffness map made from the ground truth of ``--data`` (0-255, as
``gentlegrasp evaluate stiffness``), scored like its ``RMSE items`` column (eq. 11 pooled over
the ground-truth item pixels, stiffness > 0, of all scenes, with a bootstrap 95 % interval over
scenes: 2,000 resamples, seed 0) and whole-image RMSE (mean over scenes). Items are told apart
by ``seg.png`` (label ``i + 1`` = ``meta.json``'s ``items[i]``); an item's class (box / bottle)
is its ``category`` in the item catalogs (``--catalog``, default the shipped train and unknown
catalogs). ``--train-data`` gives the means an honest model could know (its pixel-weighted
item means, overall and per class; folders may be symlinks, as data/train_mixed's):

* ``C on true items``: the train set's median item stiffness on every true item pixel (the
  evaluate command's baseline row);
* ``class mean (train)``: each item painted flat with its class's train mean (no structure);
* ``own mean (oracle)``: each item painted flat with its *own* true mean (knows its softness,
  no structure);
* ``structure + class mean (train)``: the true map with each item's mean replaced by its
  class's train mean: perfect within-item structure (edges, corners, bottoms, shoulders), the
  softness only as far as the class tells it. The error on an item is then one constant, its
  mean's distance from the class mean, so this is what a model that places every part exactly
  but knows of an unknown item's overall softness only its class reaches (a depth model can
  know more: the parts in view shift an item's mean; compare ``--checkpoint``'s level part);
* ``structure + global mean (train)``: the same with the train set's overall item mean;
* ``structure + class mean (this split)``: the same with the class means of ``--data`` itself
  (the best one value per class in hindsight: the floor of any map whose offsets depend on the
  class alone).

``--checkpoint RUN`` (repeatable) also splits a model's item-pixel error into each item's
level error and the within-item error (:func:`decompose`; the predictions come from the
package's estimator, as ``evaluate stiffness`` makes them, the split from the files), and gives
each later checkpoint's paired difference from the first (:func:`paired_delta`).

Maps are clipped to [0, 255] (a model's output range). The files are read with Pillow and
PyYAML, not through the package's readers, so the oracle numbers are independent of the code
under test.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _args import ArgumentParser, check_out_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CATALOGS = [
    ROOT / "core/gentlegrasp/world/items/train.yaml",
    ROOT / "core/gentlegrasp/world/items/unknown.yaml",
]
BOOTSTRAP = 2000


class BoundsError(ValueError):
    """A dataset or catalog that cannot be read (one line, exit 2)."""


def load_categories(paths: list[Path]) -> dict[str, str]:
    """Item name -> ``category`` from item catalog YAML files (``gentlegrasp.items/1``)."""
    import yaml

    out: dict[str, str] = {}
    for p in paths:
        try:
            doc = yaml.safe_load(p.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as e:
            raise BoundsError(f"--catalog {p}: cannot read ({e})") from None
        items = doc.get("items") if isinstance(doc, dict) else None
        if not isinstance(items, list):
            raise BoundsError(f"--catalog {p}: not an item catalog (no 'items' list)")
        for it in items:
            if isinstance(it, dict) and "name" in it and "category" in it:
                out[str(it["name"])] = str(it["category"])
    return out


def _png(path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (OSError, ValueError) as e:
        raise BoundsError(f"{path}: cannot read the PNG ({e})") from None


def iter_scenes(data: Path, categories: dict[str, str], option: str) -> Iterator[dict]:
    """Per scene: ``s`` (H, W) float 0-255, ``seg`` (H, W) int labels, ``cats`` label -> class
    (read one at a time: a 3,200-scene train set does not fit in memory as floats)."""
    if not (data / "dataset.json").is_file():
        raise BoundsError(f"{option} {data}: not a dataset folder (no dataset.json)")
    samples = data / "samples"
    folders = sorted(p for p in samples.iterdir() if p.is_dir()) if samples.is_dir() else []
    if not folders:
        raise BoundsError(f"{option} {data}: no samples")
    for d in folders:
        s = _png(d / "stiffness.png").astype(np.float64)
        seg = _png(d / "seg.png").astype(np.int64)
        try:
            names = [it["name"] for it in json.loads((d / "meta.json").read_text())["items"]]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise BoundsError(f"{d / 'meta.json'}: no item list ({e})") from None
        if s.shape != seg.shape or s.ndim != 2:
            raise BoundsError(f"{d}: stiffness.png {s.shape} and seg.png {seg.shape} differ")
        if int(seg.max()) > len(names):
            raise BoundsError(f"{d}: seg.png label {int(seg.max())} but {len(names)} items")
        unknown = sorted({n for n in names if n not in categories})
        if unknown:
            raise BoundsError(f"{d}: items {', '.join(unknown)} are in no --catalog")
        cats = {i + 1: categories[n] for i, n in enumerate(names)}
        yield {"s": s, "seg": seg, "cats": cats, "name": d.name}


def _hist_median(hist: np.ndarray) -> float:
    """``np.median`` of integer values given by their counts ``hist[v]``."""
    n = int(hist.sum())
    cum = np.cumsum(hist)
    lo = int(np.searchsorted(cum, (n - 1) // 2 + 1))  # the value at sorted index (n-1)//2
    hi = int(np.searchsorted(cum, n // 2 + 1))  # and at n//2
    return (lo + hi) / 2.0


def item_means(scenes: Iterable[dict]) -> tuple[float, float, dict[str, float]]:
    """(median, pixel-weighted mean, per-class pixel-weighted means) of the item pixels."""
    hist = np.zeros(256, np.int64)
    by: dict[str, list[float]] = {}
    for sc in scenes:
        s, seg = sc["s"], sc["seg"]
        item = s > 0
        hist += np.bincount(s[item].astype(np.int64), minlength=256)[:256]
        for lab, cat in sc["cats"].items():
            px = s[(seg == lab) & item]
            if px.size:
                acc = by.setdefault(cat, [0.0, 0.0])
                acc[0] += float(px.sum())
                acc[1] += px.size
    if not hist.sum():
        raise BoundsError("no item pixels")
    mean = float((hist * np.arange(256)).sum() / hist.sum())
    return _hist_median(hist), mean, {c: a[0] / a[1] for c, a in sorted(by.items())}


def _flat(sc: dict, value: dict[int, float], default: float) -> np.ndarray:
    """Each item label painted with ``value[label]``; item pixels without a label (none in
    generated data) with ``default``; the background 0."""
    out = np.where(sc["s"] > 0, default, 0.0)
    for lab, v in value.items():
        out[(sc["seg"] == lab) & (sc["s"] > 0)] = v
    return out


def _own_means(sc: dict) -> dict[int, float]:
    s, seg = sc["s"], sc["seg"]
    out = {}
    for lab in sc["cats"]:
        m = (seg == lab) & (s > 0)
        if m.any():
            out[lab] = float(s[m].mean())
    return out


def _structure(sc: dict, target: dict[int, float]) -> np.ndarray:
    """The true map with each item's mean moved to ``target[label]``, clipped to [0, 255]."""
    out = sc["s"].copy()
    own = _own_means(sc)
    for lab, m in own.items():
        px = (sc["seg"] == lab) & (sc["s"] > 0)
        out[px] += target[lab] - m
    return np.clip(out, 0.0, 255.0)


def score(scenes: list[dict], maps: list[np.ndarray]) -> dict:
    """Whole-image RMSE (mean over scenes), pooled item RMSE and its bootstrap 95 % interval."""
    sq = np.array(
        [float(((m - sc["s"])[sc["s"] > 0] ** 2).sum()) for sc, m in zip(scenes, maps, strict=True)]
    )
    px = np.array([int((sc["s"] > 0).sum()) for sc in scenes], dtype=np.float64)
    rmse = [
        math.sqrt(float(((m - sc["s"]) ** 2).mean())) for sc, m in zip(scenes, maps, strict=True)
    ]
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(scenes), size=(BOOTSTRAP, len(scenes)))
    boot = np.sqrt(sq[idx].sum(axis=1) / np.maximum(px[idx].sum(axis=1), 1))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {
        "rmse": float(np.mean(rmse)),
        "rmse_items": math.sqrt(float(sq.sum() / px.sum())),
        "rmse_items_ci95": [float(lo), float(hi)],
    }


def bounds(data_scenes: list[dict], train_scenes: Iterable[dict]) -> dict:
    med, mean, cls = item_means(train_scenes)
    _, _, cls_here = item_means(data_scenes)
    missing = sorted({c for sc in data_scenes for c in sc["cats"].values()} - set(cls))
    if missing:
        raise BoundsError(f"--train-data has no item of class {', '.join(missing)}")

    def per_label(sc: dict, table: dict[str, float]) -> dict[int, float]:
        return {lab: table[c] for lab, c in sc["cats"].items()}

    rows = {
        f"{med / 255:.3f} on true items (train median)": [
            np.where(sc["s"] > 0, med, 0.0) for sc in data_scenes
        ],
        "class mean (train)": [_flat(sc, per_label(sc, cls), mean) for sc in data_scenes],
        "own mean (oracle)": [_flat(sc, _own_means(sc), mean) for sc in data_scenes],
        "structure + class mean (train)": [
            _structure(sc, per_label(sc, cls)) for sc in data_scenes
        ],
        "structure + global mean (train)": [
            _structure(sc, dict.fromkeys(sc["cats"], mean)) for sc in data_scenes
        ],
        "structure + class mean (this split)": [
            _structure(sc, per_label(sc, cls_here)) for sc in data_scenes
        ],
    }
    return {
        "train": {"median": med, "mean": mean, "class_means": cls},
        "data": {"class_means": cls_here, "scenes": len(data_scenes)},
        "rows": {k: score(data_scenes, v) for k, v in rows.items()},
    }


def decompose(scenes: list[dict], maps: list[np.ndarray]) -> dict:
    """A map's item-pixel MSE split into each item's *level* error (its mean residual, the
    same on all its pixels) and the *within-item* error (the residual about that mean):
    ``rmse_items**2 = level**2 + within**2``, pooled over the item pixels of all scenes.
    ``level`` is also what the true map with each item's mean moved to the map's own item
    mean scores: this map's softness guesses with perfect structure."""
    lev = within = n = 0.0
    for sc, m in zip(scenes, maps, strict=True):
        r = m - sc["s"]
        for lab in sc["cats"]:
            px = (sc["seg"] == lab) & (sc["s"] > 0)
            if px.any():
                ri = r[px]
                lev += px.sum() * float(ri.mean()) ** 2
                within += float(((ri - ri.mean()) ** 2).sum())
                n += px.sum()
    return {
        "rmse_items_labelled": math.sqrt((lev + within) / n),
        "level": math.sqrt(lev / n),
        "within_item": math.sqrt(within / n),
    }


def paired_delta(scenes: list[dict], maps: list[np.ndarray], base: list[np.ndarray]) -> dict:
    """``maps`` minus ``base`` on the same scenes: pooled item RMSE and whole-image RMSE
    differences with a paired bootstrap 95 % interval (the same resamples as :func:`score`)."""

    def parts(ms: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        sq = np.array(
            [
                float(((m - sc["s"])[sc["s"] > 0] ** 2).sum())
                for sc, m in zip(scenes, ms, strict=True)
            ]
        )
        rm = np.array(
            [
                math.sqrt(float(((m - sc["s"]) ** 2).mean()))
                for sc, m in zip(scenes, ms, strict=True)
            ]
        )
        return sq, rm

    px = np.array([int((sc["s"] > 0).sum()) for sc in scenes], dtype=np.float64)
    (sq, rm), (sq0, rm0) = parts(maps), parts(base)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(scenes), size=(BOOTSTRAP, len(scenes)))
    den = np.maximum(px[idx].sum(axis=1), 1)
    d_items = np.sqrt(sq[idx].sum(axis=1) / den) - np.sqrt(sq0[idx].sum(axis=1) / den)
    d_rmse = rm[idx].mean(axis=1) - rm0[idx].mean(axis=1)
    return {
        "rmse_items": math.sqrt(sq.sum() / px.sum()) - math.sqrt(sq0.sum() / px.sum()),
        "rmse_items_ci95": [float(v) for v in np.percentile(d_items, [2.5, 97.5])],
        "rmse": float(rm.mean() - rm0.mean()),
        "rmse_ci95": [float(v) for v in np.percentile(d_rmse, [2.5, 97.5])],
    }


def predict_maps(checkpoint: Path, data: Path, scenes: list[dict]) -> list[np.ndarray]:
    """The checkpoint's maps of ``data`` (0-255, at each sample's size) as ``gentlegrasp
    evaluate stiffness`` makes them (the depth source it was trained with), in ``scenes``'
    order. Imports torch."""
    from gentlegrasp_pix2pix import (  # the package's public API, no private module
        Pix2StiffnessConfig,
        Pix2StiffnessEstimator,
        StiffnessDataset,
        resize_plane,
    )

    try:
        est = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(checkpoint)))
    except ValueError as e:
        raise BoundsError(f"--checkpoint {checkpoint}: {e}") from None
    trained = est.checkpoint_info.get("trained")
    src = trained.get("depth_source", "auto") if isinstance(trained, dict) else "auto"
    try:  # the folder was read by iter_scenes already; this names a dataset.json it refuses
        ds = StiffnessDataset(data, est.model_config, depth_source=src, cache=False)
    except ValueError as e:
        raise BoundsError(f"--data {data}: {e}") from None
    by_name = {d.name: i for i, d in enumerate(ds.dirs)}
    out = []
    for sc in scenes:
        i = by_name[sc["name"]]
        y = est.predict(ds.base(i)[0][None])[0]
        out.append(np.clip(resize_plane(y, sc["s"].shape), 0.0, 1.0).astype(np.float64) * 255)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="stiffness_bounds.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="split to score (unknown split)")
    ap.add_argument("--train-data", type=Path, required=True, help="train split (the means)")
    ap.add_argument("--catalog", type=Path, action="append", help="item catalog YAML (repeat)")
    ap.add_argument(
        "--checkpoint",
        type=Path,
        action="append",
        default=[],
        help="also split this model's item error into level and within-item parts (repeat)",
    )
    ap.add_argument("--out", type=Path, help="also write the numbers as JSON")
    a = ap.parse_args(argv)
    if a.out is not None:
        check_out_file(ap, a.out)
    try:
        cats = load_categories(a.catalog or CATALOGS)
        data = list(iter_scenes(a.data, cats, "--data"))
        res = bounds(data, iter_scenes(a.train_data, cats, "--train-data"))
        res["models"] = {}
        first: list[np.ndarray] | None = None
        for ck in a.checkpoint:
            maps = predict_maps(ck, a.data, data)
            row = {**score(data, maps), **decompose(data, maps)}
            if first is None:
                first = maps
            else:
                row["minus_first"] = paired_delta(data, maps, first)
            res["models"][str(ck)] = row
    except BoundsError as e:
        ap.error(str(e))
    res["data"]["path"], res["train"]["path"] = str(a.data), str(a.train_data)
    t = res["train"]
    print(
        f"{a.data} ({res['data']['scenes']} scenes); train {a.train_data}: item median "
        f"{t['median']:.1f}, mean {t['mean']:.1f}, "
        + ", ".join(f"{c} {v:.1f}" for c, v in t["class_means"].items())
        + " (0-255)"
    )
    print("| map | RMSE | RMSE items [95% CI] |\n| --- | --- | --- |")
    for k, r in res["rows"].items():
        lo, hi = r["rmse_items_ci95"]
        print(f"| {k} | {r['rmse']:.2f} | {r['rmse_items']:.2f} [{lo:.1f}, {hi:.1f}] |")
    if res["models"]:
        print("\n| model | RMSE items [95% CI] | level part | within-item part | minus the first |")
        print("| --- | --- | --- | --- | --- |")
        for k, r in res["models"].items():
            lo, hi = r["rmse_items_ci95"]
            d = r.get("minus_first")
            vs = "-"
            if d is not None:
                (a_lo, a_hi), (b_lo, b_hi) = d["rmse_items_ci95"], d["rmse_ci95"]
                vs = (
                    f"items {d['rmse_items']:+.2f} [{a_lo:+.2f}, {a_hi:+.2f}], "
                    f"RMSE {d['rmse']:+.2f} [{b_lo:+.2f}, {b_hi:+.2f}]"
                )
            print(
                f"| {k} | {r['rmse_items']:.2f} [{lo:.1f}, {hi:.1f}] | {r['level']:.2f} | "
                f"{r['within_item']:.2f} | {vs} |"
            )
    if a.out is not None:
        a.out.write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
