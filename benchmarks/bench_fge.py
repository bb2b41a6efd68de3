"""Benchmark of the fge / stiffness_fge scorers against a straightforward implementation.

    python benchmarks/bench_fge.py [--out benchmarks/results/fge.json] [--repeats 20] [--quick]

Single thread (``cv2.setNumThreads(1)``, BLAS threads 1). For every scene and scorer it times
``scorer.score(frame, stiffness, gripper)`` end to end (heights, contact/collision images, all
orientations and heights, NMS, candidate poses) and the *baseline*: the same template
definition computed the straightforward way -- for every height and orientation the contact and
collision images are resampled onto the orientation's lattice over the whole image and
convolved with the dense templates by ``cv2.filter2D`` (one pass per template per orientation),
then thresholded, smoothed with the same integer kernel and arg-maxed; no cropping, no box
filters, no pruning. The best candidate of both must be identical (orientation, lattice point,
height) with scores within 1e-6. Peak memory is the tracemalloc peak of one call (numpy and
OpenCV output arrays; OpenCV's internal scratch buffers are not traced) plus the process's
maximum RSS at the end. Prints a table and writes JSON.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec, StiffnessMap  # noqa: E402
from gentlegrasp.io import atomic_write_text  # noqa: E402
from gentlegrasp_fge import (  # noqa: E402
    FGEOptions,
    FGEScorer,
    StiffnessFGEOptions,
    StiffnessFGEScorer,
    quantize_stiffness,
    quantized_rotation,
)
from gentlegrasp_fge._engine import Q_STIFFNESS  # noqa: E402
from gentlegrasp_fge._lattice import warp_to_lattice  # noqa: E402
from gentlegrasp_fge._templates import smoothing_kernel  # noqa: E402

SR305_FX_640 = 466.0  # SR305 depth at 640 x 480: ~69 x 54 degree field of view


# --------------------------------------------------------------------------------------- scenes
def make_frame(
    H: int, W: int, n_items: int, *, seed: int, bin_walls: bool = False, table: float = 0.50
):
    """A top-down frame of boxes and lying bottles on a table (or in a bin) with 1 mm depth noise."""
    rng = np.random.default_rng(seed)
    f = SR305_FX_640 * W / 640.0
    K = CameraIntrinsics(W, H, f, f, (W - 1) / 2.0, (H - 1) / 2.0)
    ppm = f / table
    depth = np.full((H, W), table, np.float64)
    stiff = np.zeros((H, W), np.float64)
    seg = np.zeros((H, W), np.int32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    spread = 0.32 if not bin_walls else 0.30
    for i in range(n_items):
        cx = W / 2 + rng.uniform(-spread, spread) * min(H, W)
        cy = H / 2 + rng.uniform(-spread, spread) * min(H, W)
        yaw = rng.uniform(0, math.pi)
        u = ((xx - cx) * math.cos(yaw) + (yy - cy) * math.sin(yaw)) / ppm
        v = (-(xx - cx) * math.sin(yaw) + (yy - cy) * math.cos(yaw)) / ppm
        if i % 2 == 0:  # box
            a, b, top = rng.uniform(0.03, 0.07), rng.uniform(0.02, 0.035), rng.uniform(0.04, 0.09)
            m = (np.abs(u) <= a) & (np.abs(v) <= b)
            z = np.full(depth.shape, table - top)
            s = 0.3 + 0.6 * (u + a) / (2 * a)
        else:  # lying bottle: a cylinder
            r, length = rng.uniform(0.025, 0.04), rng.uniform(0.06, 0.10)
            m = (np.abs(u) <= length) & (np.abs(v) <= r)
            z = table - (r + np.sqrt(np.clip(r * r - v * v, 0, None)))
            s = np.where(u > 0.6 * length, 0.9, 0.35)
        # items stacked in a bin rest on each other
        base = depth.copy()
        z = np.where(m, np.minimum(z, base), z)
        closer = m & (z < depth)
        depth[closer] = z[closer]
        stiff[closer] = np.clip(s[closer], 0, 1)
        seg[closer] = i + 1
    if bin_walls:
        wall = max(3, int(0.015 * ppm))
        depth[:wall, :] = depth[-wall:, :] = table - 0.12
        depth[:, :wall] = depth[:, -wall:] = table - 0.12
        seg[:wall, :] = seg[-wall:, :] = seg[:, :wall] = seg[:, -wall:] = 0
    depth += rng.normal(0, 0.001, depth.shape)
    depth[rng.random(depth.shape) < 0.002] = np.nan
    stiff = np.round(stiff * 255) / 255
    frame = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=depth.astype(np.float32),
        intrinsics=K,
        T_world_cam=np.eye(4),
        segmentation=seg,
    )
    return frame, StiffnessMap(stiff.astype(np.float32), source="synthetic")


# ------------------------------------------------------------------------------------ baseline
def _lattice_range(H, W, cq, sq):
    c, s = cq / 512.0, sq / 512.0
    n2 = c * c + s * s
    lis, ljs = [], []
    for y in (-1.0, float(H)):
        for x in (-1.0, float(W)):
            X, Y = x - (W // 2) - 2**-10, y - (H // 2) - 2**-10
            lis.append((-s * X + c * Y) / n2)
            ljs.append((c * X + s * Y) / n2)
    return (
        math.floor(min(lis)) - 1,
        math.ceil(max(lis)) + 2,
        math.floor(min(ljs)) - 1,
        math.ceil(max(ljs)) + 2,
    )


def baseline_best(contacts, collisions, levels, kind, S_q, *, outside_collision, slip):
    """Arg-max of the same maps by dense cv2.filter2D per template, orientation and height.

    Template sums are integers; the filter2D output is rounded to recover them exactly.
    Returns (score, level, angle_index, li, lj) with the documented tie order.
    """
    best = None
    H, W = contacts[0].shape
    for level, lv in enumerate(levels):
        T = lv.templates
        h, g, t = T.half_opening, T.half_width, T.thickness
        Tt, Tc = (k.astype(np.float32) for k in T.kernels())
        Tt = Tt[:, t : t + 2 * h + 1]  # the contact rectangle alone
        area = T.contact_area
        if kind == "graspability":
            w, norm = smoothing_kernel(lv.sigma_px, lv.smoothing)
            w = w.astype(np.float64)
        elif kind == "g_st":
            norm = float(Q_STIFFNESS * area)
        else:
            norm = 1.0
        it = contacts[level].astype(np.uint8)
        ic = collisions[level].astype(np.uint8)
        ones = np.ones((H, W), np.uint8)
        for k in range(T.orientations):
            cq, sq = quantized_rotation(float(T.angles[k]))
            I0, I1, J0, J1 = _lattice_range(H, W, cq, sq)
            my, mx = g, h + t
            args = (cq, sq, I0 - my, J0 - mx, I1 - I0 + 2 * my, J1 - J0 + 2 * mx)
            ct = warp_to_lattice(it, *args, 0).astype(np.float32)
            cc = warp_to_lattice(ic, *args, 1 if outside_collision else 0).astype(np.float32)
            inside = warp_to_lattice(ones, *args, 0)[my : -my or None, mx:-mx]
            At = np.rint(cv2.filter2D(ct, -1, Tt, borderType=cv2.BORDER_CONSTANT))[
                my : -my or None, mx:-mx
            ]
            Ac = np.rint(cv2.filter2D(cc, -1, Tc, borderType=cv2.BORDER_CONSTANT))[
                my : -my or None, mx:-mx
            ]
            C = (inside > 0) & (At >= max(1, lv.min_contact_px)) & (Ac == 0)
            if slip is not None:
                nc = np.rint(cv2.filter2D(cc, -1, Tt, borderType=cv2.BORDER_CONSTANT))[
                    my : -my or None, mx:-mx
                ]
                C &= (nc - At) <= slip * nc
            if kind == "graspability":
                G = np.rint(
                    cv2.sepFilter2D(
                        C.astype(np.float64), cv2.CV_64F, w, w, borderType=cv2.BORDER_CONSTANT
                    )
                )
                score = np.where(C, G / norm, -1.0)
            else:
                sq_img = warp_to_lattice(S_q, *args, 0).astype(np.float64) * (ct > 0)
                A_st = np.rint(
                    cv2.filter2D(sq_img, -1, Tt.astype(np.float64), borderType=cv2.BORDER_CONSTANT)
                )
                A_st = A_st[my : -my or None, mx:-mx]
                if kind == "g_st":
                    score = np.where(C, A_st / norm, -1.0)
                else:
                    pos = (sq_img > 0).astype(np.float32)
                    R = np.rint(cv2.filter2D(pos, -1, Tt, borderType=cv2.BORDER_CONSTANT))[
                        my : -my or None, mx:-mx
                    ]
                    qr = Q_STIFFNESS * R.astype(np.float64)
                    mean = np.divide(A_st, qr, out=np.zeros(qr.shape), where=qr > 0)
                    score = np.where(C, mean, -1.0)
            idx = int(np.argmax(score))
            m = float(score.flat[idx])
            if m < 0:
                continue
            i, j = divmod(idx, score.shape[1])
            cand = (-m, level, k, I0 + i, J0 + j)
            if best is None or cand < best:
                best = cand
    if best is None:
        return None
    return (-best[0],) + best[1:]


def baseline_for(scorer, frame, stiffness, gripper):
    """The scorer's own heights and images (:meth:`FGEScorer.prepare`), evaluated by
    :func:`baseline_best`."""
    o = scorer.options
    prep = scorer.prepare(frame, stiffness, gripper)
    if prep is None:
        return None
    contacts, collisions, levels = prep.contacts, prep.collisions, prep.levels
    kind = scorer._kind()
    S_q = quantize_stiffness(prep.stiffness) if kind != "graspability" else None
    slip = o.slip_max_ratio if o.mode == "clutter" else None
    return baseline_best(
        contacts,
        collisions,
        levels,
        kind,
        S_q,
        outside_collision=o.missing == "collision",
        slip=slip,
    )


# ------------------------------------------------------------------------------------- timing
def _time(fn, repeats: int) -> dict[str, float]:
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {
        "wall_min_ms": 1e3 * min(wall),
        "wall_median_ms": 1e3 * statistics.median(wall),
        "cpu_min_ms": 1e3 * min(cpu),
        "cpu_median_ms": 1e3 * statistics.median(cpu),
    }


def _peak_mib(fn) -> float:
    tracemalloc.start()
    try:
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def run(repeats: int, baseline_repeats: int, quick: bool) -> dict:
    cv2.setNumThreads(1)
    gripper = GripperSpec()
    scenes = [
        ("256x256 table, 1 item", 256, 256, 1, False, "single", 1),
        ("256x256 table, 3 items", 256, 256, 3, False, "single", 2),
        ("640x480 table, 3 items", 480, 640, 3, False, "single", 3),
        ("256x256 bin, 8 items (clutter, 6 heights)", 256, 256, 8, True, "clutter", 4),
        ("640x480 bin, 8 items (clutter, 6 heights)", 480, 640, 8, True, "clutter", 5),
    ]
    if quick:
        scenes = scenes[:2] + scenes[3:4]
    rows = []
    for name, H, W, n, walls, mode, seed in scenes:
        frame, stiff = make_frame(H, W, n, seed=seed, bin_walls=walls)
        for sname, scorer in (
            # bin scenes: only the items are targets, the bin walls (label 0) stay obstacles
            ("fge", FGEScorer(FGEOptions(mode=mode, targets="segmentation" if walls else "all"))),
            (
                "stiffness_fge",
                StiffnessFGEScorer(
                    StiffnessFGEOptions(mode=mode, targets="segmentation" if walls else "all")
                ),
            ),
        ):
            cands = scorer.score(frame, stiff, gripper)
            ours = _time(lambda s=scorer, f=frame, st=stiff: s.score(f, st, gripper), repeats)
            nb = (
                baseline_repeats
                if H * W <= 256 * 256 or mode == "single"
                else max(1, baseline_repeats // 3)
            )
            base_best = baseline_for(scorer, frame, stiff, gripper)
            base = _time(lambda s=scorer, f=frame, st=stiff: baseline_for(s, f, st, gripper), nb)
            if cands:
                c = cands[0]
                ours_best = (
                    c.score,
                    c.info["level"],
                    c.info["angle_index"],
                    c.info["region"]["li"],
                    c.info["region"]["lj"],
                )
            else:
                ours_best = None
            identical = (ours_best is None and base_best is None) or (
                ours_best is not None
                and base_best is not None
                and ours_best[1:] == tuple(base_best[1:])
                and abs(ours_best[0] - base_best[0]) < 1e-6
            )
            rows.append(
                {
                    "scene": name,
                    "image": f"{W}x{H}",
                    "mode": mode,
                    "scorer": sname,
                    "orientations": scorer.options.orientations,
                    "heights": len({cc.info["tip_depth_m"] for cc in cands})
                    if mode == "single"
                    else scorer.options.clutter_levels,
                    "ours": ours,
                    "baseline": base,
                    "speedup_cpu_min": base["cpu_min_ms"] / ours["cpu_min_ms"],
                    "speedup_wall_min": base["wall_min_ms"] / ours["wall_min_ms"],
                    "identical_best": bool(identical),
                    "ours_best": None if ours_best is None else list(ours_best),
                    "baseline_best": None if base_best is None else list(base_best),
                    "n_candidates": len(cands),
                    "peak_mib_ours": _peak_mib(
                        lambda s=scorer, f=frame, st=stiff: s.score(f, st, gripper)
                    ),
                    "peak_mib_baseline": _peak_mib(
                        lambda s=scorer, f=frame, st=stiff: baseline_for(s, f, st, gripper)
                    ),
                }
            )
            print(
                f"  {name:44s} {sname:14s} ours {ours['cpu_min_ms']:8.2f} ms  baseline {base['cpu_min_ms']:9.1f} ms",
                flush=True,
            )
    return {
        "benchmark": "fge",
        "command": "python benchmarks/bench_fge.py",
        "threads": 1,
        "repeats": repeats,
        "baseline_repeats": baseline_repeats,
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "opencv": cv2.__version__,
            "numpy": np.__version__,
            "cpu_count": os.cpu_count(),
            "loadavg_1min": os.getloadavg()[0],
        },
        "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rows": rows,
    }


def print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    tab = Table(title="FGE benchmark (single thread; CPU ms, min of repeats)")
    for col in (
        "scene",
        "scorer",
        "ours ms",
        "ours med",
        "baseline ms",
        "speed-up",
        "identical best",
        "peak MiB ours / base",
    ):
        tab.add_column(col, justify="left" if col in ("scene", "scorer") else "right")
    for r in result["rows"]:
        tab.add_row(
            r["scene"],
            r["scorer"],
            f"{r['ours']['cpu_min_ms']:.2f}",
            f"{r['ours']['cpu_median_ms']:.2f}",
            f"{r['baseline']['cpu_min_ms']:.1f}",
            f"{r['speedup_cpu_min']:.1f}x",
            "yes" if r["identical_best"] else "NO",
            f"{r['peak_mib_ours']:.1f} / {r['peak_mib_baseline']:.1f}",
        )
    Console(width=170).print(tab)
    m = result["machine"]
    print(
        f"max RSS {result['max_rss_mib']:.0f} MiB; load average at the end {m['loadavg_1min']:.2f} on {m['cpu_count']} CPUs"
    )


# ------------------------------------------------------------- stiffness_stability (its own rows)
def stability_rows(repeats: int, quick: bool) -> list[dict]:
    """CPU ms of the ``stiffness_stability`` scorer end to end (FGE pool + features), no baseline."""
    from gentlegrasp_fge import StiffnessStabilityOptions, StiffnessStabilityScorer

    cv2.setNumThreads(1)
    gripper = GripperSpec()
    scenes = [
        ("256x256 table, 1 item", 256, 256, 1, False, "single", 1),
        ("640x480 table, 3 items", 480, 640, 3, False, "single", 3),
        ("256x256 bin, 8 items (clutter, 6 heights)", 256, 256, 8, True, "clutter", 4),
    ]
    rows = []
    for name, H, W, n, walls, mode, seed in scenes[:1] + scenes[2:] if quick else scenes:
        frame, stiff = make_frame(H, W, n, seed=seed, bin_walls=walls)
        opts = StiffnessStabilityOptions(mode=mode, targets="segmentation" if walls else "all")
        scorer = StiffnessStabilityScorer(opts)
        t = _time(lambda s=scorer, f=frame, st=stiff: s.score(f, st, gripper), repeats)
        rows.append({"scene": name, "scorer": "stiffness_stability", "ours": t})
        print(f"  {name:44s} stiffness_stability {t['cpu_min_ms']:8.2f} ms", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "fge.json")
    ap.add_argument("--repeats", type=int, default=20, help="timed runs of our scorer per case")
    ap.add_argument(
        "--baseline-repeats", type=int, default=3, help="timed runs of the baseline per case"
    )
    ap.add_argument("--quick", action="store_true", help="256x256 scenes only")
    args = ap.parse_args(argv)
    result = run(args.repeats, args.baseline_repeats, args.quick)
    print_table(result)
    result["stability_rows"] = stability_rows(max(1, args.repeats // 4), args.quick)
    atomic_write_text(args.out, json.dumps(result, indent=1))
    print(f"wrote {args.out}")
    return 0 if all(r["identical_best"] for r in result["rows"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
