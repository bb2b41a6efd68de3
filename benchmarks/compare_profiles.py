"""How the fast dataset differs from the default one (``generate --profile fast`` vs
``--profile default``) on the same seeds, measured, and whether its piles are at rest.

    python benchmarks/compare_profiles.py --scenes 40
    python benchmarks/compare_profiles.py --scenes 40 --backend-option settle_timestep=0.004

Part 1 generates both datasets (MuJoCo, bin scenes of ``--items`` items, ``--size`` px) into a
temporary folder and compares them sample by sample, reading only the written files (OpenCV
and JSON): whether the item sets (names, in order) agree, item pose differences (mm,
degrees), the fraction of pixels whose ideal depth (``depth.png``, mm) / label / stiffness
tone differ and by how much, and the PNG file sizes. Part 2 rests each profile's settled
piles: after ``reset`` the scene is simulated on with the default physics until every item
moves slower than 3 mm/s (or 2 s) and the largest displacement is reported (how far the pile
was from rest when the picture was taken), with the deepest item penetration. Writes a table
and benchmarks/results/compare_profiles.json (``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def _rot_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _read(d: Path, name: str) -> np.ndarray:
    from gentlegrasp.io import decode_image  # never a path to OpenCV: it crashes on non-UTF-8

    try:
        img = decode_image((d / name).read_bytes())
    except OSError:
        img = None
    if img is None:
        raise RuntimeError(f"{d / name}: cannot read")
    return img


def _pct(x: list[float], q: float) -> float:
    return float(np.percentile(x, q)) if x else float("nan")


def compare_datasets(a: Path, b: Path) -> dict[str, Any]:
    """Sample-by-sample differences of dataset ``b`` from dataset ``a`` (same seeds)."""
    same_items = 0
    pos_mm: list[float] = []
    rot_deg: list[float] = []
    depth_frac, depth_diff_mm, label_frac, stiff_frac, noisy_frac = [], [], [], [], []
    bytes_a = bytes_b = 0
    item_px = {"a": [], "b": []}
    hist = {"a": np.zeros(256), "b": np.zeros(256)}
    n = 0
    for da in sorted((a / "samples").glob("[0-9]" * 6)):
        db = b / "samples" / da.name
        n += 1
        ma = json.loads((da / "meta.json").read_text())
        mb = json.loads((db / "meta.json").read_text())
        na = [it["name"] for it in ma["items"]]
        nb = [it["name"] for it in mb["items"]]
        if na == nb:
            same_items += 1
            for ia, ib in zip(ma["items"], mb["items"], strict=True):
                A, B = np.array(ia["pose"]), np.array(ib["pose"])
                pos_mm.append(1e3 * float(np.linalg.norm(A[:3, 3] - B[:3, 3])))
                rot_deg.append(_rot_deg(A, B))
        za, zb = _read(da, "depth.png").astype(np.int64), _read(db, "depth.png").astype(np.int64)
        diff = za != zb
        depth_frac.append(float(diff.mean()))
        both = diff & (za > 0) & (zb > 0)
        depth_diff_mm.extend(np.abs(za - zb)[both].astype(float).tolist())
        label_frac.append(float((_read(da, "seg.png") != _read(db, "seg.png")).mean()))
        for key, d in (("a", da), ("b", db)):
            s = _read(d, "stiffness.png")
            item_px[key].append(float((s > 0).mean()))
            hist[key] += np.bincount(s[s > 0].ravel(), minlength=256)
        stiff_frac.append(float((_read(da, "stiffness.png") != _read(db, "stiffness.png")).mean()))
        noisy_frac.append(
            float((_read(da, "depth_noisy.png") != _read(db, "depth_noisy.png")).mean())
        )
        bytes_a += sum(p.stat().st_size for p in da.iterdir())
        bytes_b += sum(p.stat().st_size for p in db.iterdir())
    return {
        "samples": n,
        "same_item_sets": same_items,
        "item_pose_mm": {"median": _pct(pos_mm, 50), "p90": _pct(pos_mm, 90), "max": max(pos_mm)},
        "item_rot_deg": {"median": _pct(rot_deg, 50), "p90": _pct(rot_deg, 90)},
        "items_within_1mm_1deg": float(
            np.mean([p < 1.0 and r < 1.0 for p, r in zip(pos_mm, rot_deg, strict=True)])
        ),
        "depth_pixels_differing": float(np.mean(depth_frac)),
        "depth_diff_mm_where_both_valid": {
            "median": _pct(depth_diff_mm, 50),
            "p90": _pct(depth_diff_mm, 90),
        },
        "label_pixels_differing": float(np.mean(label_frac)),
        "stiffness_pixels_differing": float(np.mean(stiff_frac)),
        "noisy_depth_pixels_differing": float(np.mean(noisy_frac)),
        "bytes_per_sample": {"a": bytes_a / max(n, 1), "b": bytes_b / max(n, 1)},
        # the datasets as distributions (a different pile is another draw of the same scene)
        "item_pixel_fraction": {k: float(np.mean(v)) for k, v in item_px.items()},
        "item_stiffness_mean_tone": {
            k: float((h * np.arange(256)).sum() / max(h.sum(), 1)) for k, h in hist.items()
        },
        "item_stiffness_histogram_l1": float(
            np.abs(hist["a"] / max(hist["a"].sum(), 1) - hist["b"] / max(hist["b"].sum(), 1)).sum()
        ),
    }


def rest_check(options: dict[str, Any], scenes: int, items: int, cache: str) -> dict[str, Any]:
    """Settle ``scenes`` bin scenes with backend ``options``, then simulate on with the default
    physics until at rest: the largest item displacement (mm) per scene and the deepest item
    penetration (mm) at the picture."""
    import mujoco

    from gentlegrasp.dataset import scene_seed
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.types import SceneSpec
    from gentlegrasp.world import item_in_bin

    be = get_registry().create("backends", "mujoco", {"cache_dir": cache, **options})
    moved, pen, steps, stray = [], [], [], 0
    # diagnostic hook: reads the MuJoCo backend's private state (model / data, settle steps,
    # item joints) to measure the settled scene; no public name on purpose
    try:
        for i in range(scenes):
            st = be.reset(
                SceneSpec(mode="bin", split="train", num_items=items, seed=scene_seed(0, i))
            )
            steps.append(be._settled_steps * (options.get("settle_timestep") or 0.002))
            stray += items - len(st.items)
            m, d = be._m, be._d
            pen.append(1e3 * max(0.0, -float(d.contact.dist[: d.ncon].min(initial=0.0))))
            before = [be._item_pose(k)[:3, 3].copy() for k in range(len(st.items))]
            for _ in range(40):  # 2 s at most, default physics (timestep 2 ms)
                mujoco.mj_step(m, d, nstep=25)
                v = [np.linalg.norm(d.qvel[a : a + 3]) for a in be._item_v]
                if max(v) < 0.003:
                    break
            after = [be._item_pose(k)[:3, 3] for k in range(len(st.items))]
            moved.append(
                1e3 * max(np.linalg.norm(x - y) for x, y in zip(before, after, strict=True))
            )
            assert all(item_in_bin(it.name, it.pose) for it in st.items)
    finally:
        be.close()
    return {
        "settle_sim_s": {"median": _pct(steps, 50), "max": max(steps)},
        "moved_after_mm": {"median": _pct(moved, 50), "p90": _pct(moved, 90), "max": max(moved)},
        "penetration_mm": {"median": _pct(pen, 50), "max": max(pen)},
        "items_removed_as_strays": stray,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--items", type=int, default=4)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--out", default="benchmarks/results/compare_profiles.json")
    ap.add_argument(
        "--backend-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="compare the default profile with these backend options (JSON values) instead of "
        "--profile fast; repeat for more",
    )
    a = ap.parse_args(argv)
    if a.scenes < 1 or a.items < 1:
        ap.error("--scenes and --items must be >= 1")
    extra: dict[str, Any] = {}
    for kv in a.backend_option:
        k, sep, v = kv.partition("=")
        try:
            if not sep or not k:
                raise ValueError
            extra[k] = json.loads(v)
        except ValueError:
            ap.error(f"--backend-option {kv!r}: expected KEY=VALUE (VALUE as JSON)")

    from gentlegrasp.dataset import FAST_BACKEND_OPTIONS, GenerateArgs, generate
    from gentlegrasp.io import atomic_write_text

    other = "backend options " + json.dumps(extra) if extra else "profile fast"
    with tempfile.TemporaryDirectory(prefix="gg-profiles-") as tmp:
        cache = str(Path(tmp) / "cache")
        base = {"backend": "mujoco", "split": "train", "scenes": a.scenes, "seed": 0}
        base.update(size=a.size, mode="bin", items_per_scene=a.items)
        opts = (("cache_dir", cache),)
        A = GenerateArgs(**base, backend_options=opts)
        if extra:
            B = GenerateArgs(**base, backend_options=opts + tuple(sorted(extra.items())))
        else:
            B = GenerateArgs(**base, backend_options=opts, profile="fast")
        print(f"generating {a.scenes} scenes: default, then {other} ...", flush=True)
        generate(A, Path(tmp) / "a", progress=False)
        generate(B, Path(tmp) / "b", progress=False)
        diff = compare_datasets(Path(tmp) / "a", Path(tmp) / "b")
        print("resting the piles ...", flush=True)
        rest = {
            "default": rest_check({}, a.scenes, a.items, cache),
            "other": rest_check(extra or FAST_BACKEND_OPTIONS["mujoco"], a.scenes, a.items, cache),
        }
    res = {
        "benchmark": "compare_profiles",
        "other": other,
        "args": vars(a),
        "dataset_diff": diff,
        "rest": rest,
    }
    d = diff
    print(f"default vs {other}, {d['samples']} bin scenes of {a.items} items, {a.size} px")
    print(f"  same item sets (names, order):     {d['same_item_sets']}/{d['samples']}")
    p, r = d["item_pose_mm"], d["item_rot_deg"]
    print(
        f"  item position diff (mm):           median {p['median']:.1f}, p90 {p['p90']:.1f}, "
        f"max {p['max']:.1f}"
    )
    print(f"  item rotation diff (deg):          median {r['median']:.1f}, p90 {r['p90']:.1f}")
    print(f"  items within 1 mm and 1 deg:       {100 * d['items_within_1mm_1deg']:.0f} %")
    dd = d["depth_diff_mm_where_both_valid"]
    print(
        f"  depth pixels differing:            {100 * d['depth_pixels_differing']:.1f} % "
        f"(where both valid: median {dd['median']:.0f} mm, p90 {dd['p90']:.0f} mm)"
    )
    print(f"  label pixels differing:            {100 * d['label_pixels_differing']:.1f} %")
    print(f"  stiffness pixels differing:        {100 * d['stiffness_pixels_differing']:.1f} %")
    print(f"  noisy-depth pixels differing:      {100 * d['noisy_depth_pixels_differing']:.1f} %")
    ip, mt = d["item_pixel_fraction"], d["item_stiffness_mean_tone"]
    print(
        f"  item pixels (share of the image):  {100 * ip['a']:.1f} % vs {100 * ip['b']:.1f} %; "
        f"mean stiffness tone on items {mt['a']:.1f} vs {mt['b']:.1f}; "
        f"tone histogram L1 {d['item_stiffness_histogram_l1']:.3f}"
    )
    bb = d["bytes_per_sample"]
    print(f"  bytes per sample:                  {bb['a']:.0f} vs {bb['b']:.0f}")
    for k, v in rest.items():
        mv, pe, ss = v["moved_after_mm"], v["penetration_mm"], v["settle_sim_s"]
        print(
            f"  {k:8s} rest: settled after {ss['median']:.2f} s (median, max {ss['max']:.2f}); "
            f"moved on by {mv['median']:.2f} mm median, p90 {mv['p90']:.2f}, max {mv['max']:.2f}; "
            f"penetration median {pe['median']:.2f} mm, max {pe['max']:.2f}; "
            f"strays removed {v['items_removed_as_strays']}"
        )
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(res, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    from gentlegrasp.errors import UserError

    try:
        sys.exit(main())
    except UserError as e:  # a bad --size or --backend-option: one line, no traceback
        print(f"compare_profiles.py: error: {e}", file=sys.stderr)
        sys.exit(2)
