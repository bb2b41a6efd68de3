"""Benchmark of the fge / stiffness_fge scorers against the fair float32 OpenCV baseline.

    python benchmarks/bench_fge.py [--out benchmarks/results/fge.json] [--repeats 20]
                                   [--baseline-repeats 3] [--quick] [--lattice-reference]
                                   [--threads N]

Scenes: 256 x 256 and 640 x 480 tables (single height), 256 x 256 and 640 x 480 bins with 6
clutter heights, and a 640 x 480 bin of 12 items with 11 heights (the setting of public FGE
baselines); all with SR305-like intrinsics, 1 mm depth noise and 0.2 % missing pixels.

Single thread (``cv2.setNumThreads(1)``, BLAS threads 1). For every scene and scorer it times
``scorer.score(frame, stiffness, gripper)`` end to end (heights, contact/collision images, all
orientations and heights, NMS, candidate poses) and, in the same run, two baselines that get the
scorer's own heights and contact / collision images (:meth:`FGEScorer.prepare`, timed with
them):

* **fair baseline** (:func:`fair_best`, the ratio quoted in the README): FGE the way a competent
  OpenCV user writes it -- per height and orientation the templates are rotated on the pixel
  grid, the unrotated float32 images are filtered by ``cv2.filter2D`` with a zero border
  (OpenCV picks direct or DFT filtering; outside-the-image-is-collision as
  ``sum(K) - filter2D(1 - collision, K)``, no padded canvas), thresholded, smoothed as ours is
  (``box3``, the default: three float32 ``cv2.boxFilter`` passes; ``gaussian``: one float32
  ``cv2.sepFilter2D`` with the same integer kernel) and arg-maxed. Same candidates (heights,
  orientations, template sizes, thresholds, smoothing, score); its template cells are rounded
  around each pixel rather than sampled from our rotated lattice, so the check is that our best
  grasp is a best grasp of it (same height and orientation, within one pixel, its score there
  within 5 % of its maximum and within 30 % of ours: :func:`agrees`; the difference at our
  point is stored as ``fair_rel_diff_at_ours``). Until review 26 this baseline smoothed box3 by
  one long ``sepFilter2D`` (101-253 taps) and filtered collisions on a canvas padded by the
  kernel radius: 1.1-2.5x slower, same maps.
* **lattice reference** (``--lattice-reference``, opt-in; the stored fge.json has it; the old
  baseline, handicapped: thin upright kernels by ``filter2D`` on the full rotated canvas, about
  1.5x the image, and float64 smoothing): exactly our definition, so its best grasp must be
  bit-identical (orientation, lattice point, height, score within 1e-6): ``lattice_identical``.

Ratios are CPU-time minima (ours: ``--repeats`` runs, default 20; the baseline:
``--baseline-repeats``, default 3), with the ratio of medians beside them
(``speedup_fair_cpu_median``). The JSON's ``command`` names every option's value.

With ``--threads N`` (N > 1) our scorer runs on N threads, and the same scorer on one thread is
timed just before it in the same process (``ours_1_thread``, ``speedup_threads_wall_min``); the
two must return identical candidates (``threads_identical``).

Peak memory is the tracemalloc peak of one call (numpy and OpenCV output arrays; OpenCV's
internal scratch buffers are not traced) plus the process's maximum RSS at the end. Prints a
table (with the CPU model and load average) and writes JSON; exits 1 if a check fails.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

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
from _machine import SPEED_PROBE_NOTE, cpu_model, speed_probe  # noqa: E402

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec, StiffnessMap  # noqa: E402
from gentlegrasp.io import atomic_write_text  # noqa: E402
from gentlegrasp_fge import (  # noqa: E402
    Q_STIFFNESS,
    FGEOptions,
    FGEScorer,
    StiffnessFGEOptions,
    StiffnessFGEScorer,
    box3_widths,
    quantize_stiffness,
    quantized_rotation,
    smoothing_kernel,
    warp_to_lattice,
)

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


# --------------------------------------------------------------------------- the fair baseline
def rotated_kernels(T, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """The contact template T_t and the two finger footprints T_c rotated onto the *pixel grid*: every template cell ``(a, b)`` (``a``
    across the fingers, ``b`` along the closing direction) lands on the pixel offset
    ``round(b d + a n)`` with ``d = (cos, sin)``, ``n = (-sin, cos)``; cells falling on the same
    pixel add up, so each kernel sums to its template's cell count. float32, odd square size."""
    h, g, t = T.half_opening, T.half_width, T.thickness
    R = int(math.ceil(math.hypot(h + t, g))) + 1
    c, s = math.cos(angle), math.sin(angle)
    a = np.arange(-g, g + 1, dtype=np.float64)[:, None]

    def kernel(b: np.ndarray) -> np.ndarray:
        dx = np.rint(b[None, :] * c - a * s).astype(np.int64) + R
        dy = np.rint(b[None, :] * s + a * c).astype(np.int64) + R
        k = np.zeros((2 * R + 1, 2 * R + 1), np.float32)
        np.add.at(k, (dy.ravel(), dx.ravel()), 1.0)
        return k

    contact = kernel(np.arange(-h, h + 1, dtype=np.float64))
    fingers = kernel(
        np.concatenate([np.arange(-h - t, -h), np.arange(h + 1, h + t + 1)]).astype(np.float64)
    )
    return contact, fingers


def _filter(img: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """float32 correlation with a zero border (OpenCV picks direct or DFT filtering)."""
    return cv2.filter2D(img, cv2.CV_32F, kernel, borderType=cv2.BORDER_CONSTANT)


def _box3(C: np.ndarray, widths) -> np.ndarray:
    """``C`` (zero outside the image) convolved with three all-ones boxes of ``widths``, in
    float32 by ``cv2.boxFilter``. Each pass's zero border would cut off what the earlier passes
    spread beyond the image (near the border that is up to 7 % of the score at 640 x 480), so
    the image gets a zero margin of the smoothing radius and each pass drops the outer rows /
    columns that saw its border."""
    R = sum((w - 1) // 2 for w in widths)
    G = cv2.copyMakeBorder(C, R, R, R, R, cv2.BORDER_CONSTANT, value=0.0)
    for w in widths:
        G = cv2.boxFilter(G, cv2.CV_32F, (w, w), normalize=False, borderType=cv2.BORDER_CONSTANT)
        r = (w - 1) // 2
        G = G[r : G.shape[0] - r, r : G.shape[1] - r]
    return G


def fair_maps(prep, kind: str, *, outside_collision: bool, slip: float | None):
    """The fair baseline's score maps: yields ``(level, angle_index, score)`` per height and
    orientation, ``score`` a float32 image of the candidates centred on every pixel (-1: not
    graspable). See :func:`fair_best`."""
    stiff = prep.stiffness.astype(np.float32) if prep.stiffness is not None else None
    for level, lv in enumerate(prep.levels):
        T = lv.templates
        it = prep.contacts[level].astype(np.float32)
        ic = prep.collisions[level].astype(np.float32)
        area = T.contact_area
        minc = max(1, lv.min_contact_px) - 0.5
        if kind == "graspability":
            w, norm = smoothing_kernel(lv.sigma_px, lv.smoothing)
            w32 = w.astype(np.float32)
            widths = box3_widths(lv.sigma_px) if lv.smoothing == "box3" else None
        else:
            sst = stiff * it
            pos = (sst > 0).astype(np.float32)
        # outside the image is collision: Kc * ic_padded = sum(Kc) - Kc * (1 - ic), zero border
        free = 1.0 - ic if outside_collision else None
        for k in range(T.orientations):
            Kt, Kc = rotated_kernels(T, float(T.angles[k]))
            At = _filter(it, Kt)
            Ac = np.float32(Kc.sum()) - _filter(free, Kc) if outside_collision else _filter(ic, Kc)
            C = (At > minc) & (Ac < 0.5)
            if slip is not None:
                nc = (
                    np.float32(Kt.sum()) - _filter(free, Kt)
                    if outside_collision
                    else _filter(ic, Kt)
                )
                C &= (nc - At) <= slip * nc + 1e-3
            if kind == "graspability":
                G = C.astype(np.float32)
                if widths is not None:  # box3: three box passes, O(1) per pixel
                    G = _box3(G, widths)
                else:  # gaussian: one separable pass with the integer kernel
                    G = cv2.sepFilter2D(G, cv2.CV_32F, w32, w32, borderType=cv2.BORDER_CONSTANT)
                score = np.where(C, G / np.float32(norm), np.float32(-1))
            else:
                Ast = _filter(sst, Kt)
                if kind == "g_st":
                    score = np.where(C, Ast / np.float32(area), np.float32(-1))
                else:
                    n = _filter(pos, Kt)
                    mean = np.divide(Ast, n, out=np.zeros_like(Ast), where=n > 0.5)
                    score = np.where(C, mean, np.float32(-1))
            yield level, k, score


def fair_best(prep, kind: str, *, outside_collision: bool, slip: float | None, probe=None):
    """The straightforward float32 implementation, the way one writes FGE with OpenCV.

    For every height and orientation (:func:`fair_maps`): rotate the templates on the pixel
    grid (:func:`rotated_kernels`), correlate the *unrotated* float32 contact / collision images
    with them by ``cv2.filter2D`` (OpenCV picks direct or DFT filtering by kernel size), with a
    zero border; where outside the image counts as collision (``outside_collision``), A_c is
    ``sum(K_c) - filter2D(1 - collision, K_c)`` (and the slippage count likewise with K_t), so
    nothing is padded. Threshold (A_t >= min contact, A_c == 0, optional slippage), smooth the
    collision-free contact map as ours does -- ``"box3"`` (the default) by three float32
    ``cv2.boxFilter`` passes of :func:`box3_widths`, ``"gaussian"`` by one float32
    ``cv2.sepFilter2D`` with the same integer kernel (:func:`smoothing_kernel`) -- or take the
    stiffness sums (eqs 6-9, 13-14) by one more ``filter2D``, and arg-max.

    The candidates are the same (heights, orientations, templates, thresholds, smoothing,
    score) but the template cells are rounded to the pixel grid around each pixel instead of
    sampled from the rotated lattice, so map values can differ by a rasterisation: the check is
    that our best grasp is also a best grasp of this baseline (:func:`agrees`).

    Returns ``(score, level, angle_index, row, col)`` (None: nothing graspable) and, with
    ``probe = (level, angle_index, row, col)``, this baseline's best score within one pixel of
    there (-1: not graspable).
    """
    best = None
    probed = None
    for level, k, score in fair_maps(prep, kind, outside_collision=outside_collision, slip=slip):
        if probe is not None and probe[:2] == (level, k):
            r, c = probe[2], probe[3]
            probed = float(score[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2].max())
        idx = int(np.argmax(score))
        m = float(score.flat[idx])
        if m < 0:
            continue
        cand = (-m, level, k) + divmod(idx, score.shape[1])
        if best is None or cand < best:
            best = cand
    out = None if best is None else (-best[0],) + best[1:]
    return out, probed


MAX_REL_DIFF_AT_OURS = 0.30
"""Bound on ``|our score - the baseline's score at our point| / our score`` in :func:`agrees`.
The two rasterisations of a rotated template differ by up to a pixel per cell, which moves a
score by up to 22 % on the stored rows (640 x 480 bin, ``fge``: 0.241 against 0.188); a scorer
whose values are off by more than 30 % (a wrong normaliser, a scale bug) fails."""


def rel_diff_at_ours(ours, probed) -> float | None:
    """``|our best's score - the fair baseline's score within one pixel of it| / our score``
    (None when either is missing)."""
    if ours is None or probed is None or probed < 0:
        return None
    return abs(ours[0] - probed) / max(abs(ours[0]), 1e-9)


def agrees(ours, fair, probed, tol: float = 0.05, rel_tol: float = MAX_REL_DIFF_AT_OURS) -> bool:
    """Our best grasp is a best grasp of the fair baseline: at our best's height and
    orientation, within one pixel of our best's centre (the two rasterisations of a rotated
    template differ by up to a pixel per cell), the baseline scores within ``tol`` (relative) of
    its own maximum, and within ``rel_tol`` of our score there (:data:`MAX_REL_DIFF_AT_OURS`).
    Both None when nothing is graspable.

    What it catches: a scorer that ranks by another map (a skipped or extra stiffness term), a
    best grasp the baseline finds infeasible or far below its maximum, and score values off by
    more than ``rel_tol``. What it cannot: a smaller scale error, or a wrong pick among
    near-equal candidates on a plateau (the 5 % band and the 3 x 3 window admit, on the
    256 x 256 rows, our 2nd / 3rd NMS candidates and our best turned by one orientation). The
    exact check is the lattice reference (``--lattice-reference``: bit-identical best) and
    tests/test_fge_reference.py against a brute-force reference."""
    if ours is None or fair is None:
        return ours is None and fair is None
    d = rel_diff_at_ours(ours, probed)
    return (
        probed is not None
        and probed >= fair[0] - tol * max(abs(fair[0]), 1e-9)
        and d is not None
        and d <= rel_tol
    )


def fair_for(scorer, frame, stiffness, gripper, probe=None):
    """The scorer's own heights and images (:meth:`FGEScorer.prepare`), evaluated by
    :func:`fair_best`."""
    o = scorer.options
    prep = scorer.prepare(frame, stiffness, gripper)
    if prep is None:
        return None, None
    slip = o.slip_max_ratio if o.mode == "clutter" else None
    return fair_best(
        prep,
        scorer.score_kind(),
        outside_collision=o.missing == "collision",
        slip=slip,
        probe=probe,
    )


# ------------------------------------------- the exact lattice reference (handicapped, opt-in)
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
    kind = scorer.score_kind()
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
def _time(fn, repeats: int, *, warmup: bool = True) -> dict[str, float]:
    if warmup:
        fn()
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


def _ours_best(cands):
    if not cands:
        return None
    c = cands[0]
    return (
        c.score,
        c.info["level"],
        c.info["angle_index"],
        c.info["region"]["li"],
        c.info["region"]["lj"],
    )


def _same_candidates(a, b) -> bool:
    """Bit-identical candidate lists (every field, poses and info included)."""

    def key(c):
        return (
            c.row,
            c.col,
            c.angle,
            c.opening,
            c.depth,
            c.score,
            c.pose_cam.tobytes(),
            c.pose_world.tobytes(),
            json.dumps(c.info, sort_keys=True),
        )

    return [key(c) for c in a] == [key(c) for c in b]


def run(
    repeats: int,
    baseline_repeats: int,
    quick: bool,
    lattice: bool,
    threads: int = 1,
    command: str = "python benchmarks/bench_fge.py",
) -> dict:
    cv2.setNumThreads(1)
    gripper = GripperSpec()
    # name, H, W, items, bin walls, mode, seed, clutter heights; all with SR305-like intrinsics
    # (69 x 54 degree field of view), 1 mm depth noise and 0.2 % missing pixels
    scenes = [
        ("256x256 table, 1 item", 256, 256, 1, False, "single", 1, 6),
        ("256x256 table, 3 items", 256, 256, 3, False, "single", 2, 6),
        ("640x480 table, 3 items", 480, 640, 3, False, "single", 3, 6),
        ("256x256 bin, 8 items (clutter, 6 heights)", 256, 256, 8, True, "clutter", 4, 6),
        ("640x480 bin, 8 items (clutter, 6 heights)", 480, 640, 8, True, "clutter", 5, 6),
        ("640x480 bin, 12 items (clutter, 11 heights)", 480, 640, 12, True, "clutter", 6, 11),
    ]
    if quick:
        scenes = scenes[:2] + scenes[3:4]
    rows = []
    for name, H, W, n, walls, mode, seed, n_levels in scenes:
        frame, stiff = make_frame(H, W, n, seed=seed, bin_walls=walls)
        common = {
            "mode": mode,
            # bin scenes: only the items are targets, the bin walls (label 0) stay obstacles
            "targets": "segmentation" if walls else "all",
            "clutter_levels": n_levels,
            "threads": threads,
        }
        for sname, scorer in (
            ("fge", FGEScorer(FGEOptions(**common))),
            ("stiffness_fge", StiffnessFGEScorer(StiffnessFGEOptions(**common))),
        ):
            cands = scorer.score(frame, stiff, gripper)
            one = None
            if threads > 1:  # the same scorer on one thread, timed just before, same process
                one = type(scorer)(scorer.options.model_copy(update={"threads": 1}))
                one_cands = one.score(frame, stiff, gripper)
                ours_1 = _time(lambda s=one, f=frame, st=stiff: s.score(f, st, gripper), repeats)
            ours = _time(lambda s=scorer, f=frame, st=stiff: s.score(f, st, gripper), repeats)
            ours_best = _ours_best(cands)
            probe = None if not cands else (ours_best[1], ours_best[2], cands[0].row, cands[0].col)
            fair_b, probed = fair_for(scorer, frame, stiff, gripper, probe)
            fair = _time(
                lambda s=scorer, f=frame, st=stiff: fair_for(s, f, st, gripper), baseline_repeats
            )
            row = {
                "scene": name,
                "image": f"{W}x{H}",
                "mode": mode,
                "scorer": sname,
                "orientations": scorer.options.orientations,
                "heights": len({cc.info["tip_depth_m"] for cc in cands})
                if mode == "single"
                else scorer.options.clutter_levels,
                "ours": ours,
                "fair_baseline": fair,
                "speedup_fair_cpu_min": fair["cpu_min_ms"] / ours["cpu_min_ms"],
                "speedup_fair_wall_min": fair["wall_min_ms"] / ours["wall_min_ms"],
                "speedup_fair_cpu_median": fair["cpu_median_ms"] / ours["cpu_median_ms"],
                "fair_agrees": agrees(ours_best, fair_b, probed),
                "fair_same_height_orientation": bool(
                    (ours_best is None and fair_b is None)
                    or (
                        ours_best is not None
                        and fair_b is not None
                        and tuple(ours_best[1:3]) == tuple(fair_b[1:3])
                    )
                ),
                "ours_best": None if ours_best is None else list(ours_best),
                "ours_best_pixel": None if not cands else [cands[0].row, cands[0].col],
                "fair_best": None if fair_b is None else list(fair_b),
                "fair_score_at_ours": probed,
                "fair_rel_diff_at_ours": rel_diff_at_ours(ours_best, probed),
                "n_candidates": len(cands),
                "peak_mib_ours": _peak_mib(
                    lambda s=scorer, f=frame, st=stiff: s.score(f, st, gripper)
                ),
                "peak_mib_fair": _peak_mib(
                    lambda s=scorer, f=frame, st=stiff: fair_for(s, f, st, gripper)
                ),
            }
            if one is not None:
                row["ours_1_thread"] = ours_1
                row["speedup_threads_wall_min"] = ours_1["wall_min_ms"] / ours["wall_min_ms"]
                row["threads_identical"] = _same_candidates(cands, one_cands)
            if lattice:
                lat_b = baseline_for(scorer, frame, stiff, gripper)  # also its warm-up
                lat = _time(
                    lambda s=scorer, f=frame, st=stiff: baseline_for(s, f, st, gripper),
                    max(1, baseline_repeats // 3),
                    warmup=False,
                )
                row["lattice_reference"] = lat
                row["speedup_lattice_cpu_min"] = lat["cpu_min_ms"] / ours["cpu_min_ms"]
                row["lattice_identical"] = bool(
                    (ours_best is None and lat_b is None)
                    or (
                        ours_best is not None
                        and lat_b is not None
                        and ours_best[1:] == tuple(lat_b[1:])
                        and abs(ours_best[0] - lat_b[0]) < 1e-6
                    )
                )
            rows.append(row)
            print(
                f"  {name:44s} {sname:14s} ours {ours['cpu_min_ms']:8.2f} ms  "
                f"fair baseline {fair['cpu_min_ms']:9.1f} ms  agrees {row['fair_agrees']}"
                + (
                    ""
                    if row["fair_rel_diff_at_ours"] is None
                    else f" (score at ours differs by {100 * row['fair_rel_diff_at_ours']:.1f} %)"
                )
                + (f"  lattice identical {row['lattice_identical']}" if lattice else ""),
                flush=True,
            )
    return {
        "benchmark": "fge",
        "command": command,
        "threads": threads,
        "repeats": repeats,
        "baseline_repeats": baseline_repeats,
        "machine": _machine(),
        "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rows": rows,
    }


def _machine() -> dict:
    return {
        "platform": platform.platform(),
        "cpu_model": cpu_model(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "loadavg_1min": os.getloadavg()[0],
    }


def print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    thr = result["threads"]
    unit = "cpu_min_ms" if thr == 1 else "wall_min_ms"
    what = "single thread; CPU ms" if thr == 1 else f"ours on {thr} threads; wall ms"
    tab = Table(title=f"FGE benchmark ({what}, min of repeats; baselines single-threaded)")
    cols = ["scene", "scorer", "ours ms", "ours med", "fair ms", "x fair", "x fair med"]
    cols += ["agrees (same h/o)", "diff at ours"]
    lattice = any("lattice_reference" in r for r in result["rows"])
    if lattice:
        cols += ["lattice ref ms", "x lattice", "identical"]
    if thr > 1:
        cols += ["1 thread ms", "x 1 thread", "same cands"]
    cols.append("peak MiB ours / fair")
    for col in cols:
        tab.add_column(col, justify="left" if col in ("scene", "scorer") else "right")
    med = unit.replace("min", "median")
    for r in result["rows"]:
        cells = [
            r["scene"],
            r["scorer"],
            f"{r['ours'][unit]:.2f}",
            f"{r['ours'][med]:.2f}",
            f"{r['fair_baseline'][unit]:.1f}",
            f"{r['fair_baseline'][unit] / r['ours'][unit]:.1f}x",
            f"{r['fair_baseline'][med] / r['ours'][med]:.1f}x",
            ("yes" if r["fair_agrees"] else "NO")
            + (" (yes)" if r["fair_same_height_orientation"] else " (no)"),
            "-"
            if r["fair_rel_diff_at_ours"] is None
            else f"{100 * r['fair_rel_diff_at_ours']:.1f}%",
        ]
        if lattice:
            cells += [
                f"{r['lattice_reference']['cpu_min_ms']:.1f}",
                f"{r['speedup_lattice_cpu_min']:.1f}x",
                "yes" if r["lattice_identical"] else "NO",
            ]
        if thr > 1:
            cells += [
                f"{r['ours_1_thread']['wall_min_ms']:.2f}",
                f"{r['speedup_threads_wall_min']:.2f}x",
                "yes" if r["threads_identical"] else "NO",
            ]
        cells.append(f"{r['peak_mib_ours']:.1f} / {r['peak_mib_fair']:.1f}")
        tab.add_row(*cells)
    Console(width=190).print(tab)
    m = result["machine"]
    print(
        f"{m['cpu_model']}; max RSS {result['max_rss_mib']:.0f} MiB; load average at the end "
        f"{m['loadavg_1min']:.2f} on {m['cpu_count']} CPUs"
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


def _shown(path: Path) -> str:
    """``path`` relative to the working folder where it lies below it."""
    rel = os.path.relpath(path)
    return str(path) if rel.startswith("..") else rel


def main(argv: list[str] | None = None) -> int:
    from _args import ArgumentParser, check_out_file, int_range, positive

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "fge.json")
    ap.add_argument(
        "--repeats", type=positive, default=20, help="timed runs of our scorer per case"
    )
    ap.add_argument(
        "--baseline-repeats", type=positive, default=3, help="timed runs of the baseline per case"
    )
    ap.add_argument("--quick", action="store_true", help="256x256 scenes only")
    ap.add_argument(
        "--lattice-reference",
        action="store_true",
        help="also time the exact lattice reference (bit-identical check; handicapped, slow)",
    )
    ap.add_argument(
        "--threads",
        type=int_range(1, 64),  # FGEOptions.threads
        default=1,
        help="our scorer's opt-in threads (the baselines stay single-threaded)",
    )
    args = ap.parse_args(argv)
    check_out_file(ap, args.out)  # before minutes of timing
    if args.threads > 1:
        cv2.setNumThreads(1)  # our threads split orientations; OpenCV stays serial inside each
    probe_before = speed_probe()
    command = (
        f"python benchmarks/bench_fge.py --out {_shown(args.out)} --repeats {args.repeats} "
        f"--baseline-repeats {args.baseline_repeats} --threads {args.threads}"
        + (" --quick" if args.quick else "")
        + (" --lattice-reference" if args.lattice_reference else "")
    )
    result = run(
        args.repeats,
        args.baseline_repeats,
        args.quick,
        args.lattice_reference,
        args.threads,
        command,
    )
    print_table(result)
    result["stability_rows"] = stability_rows(max(1, args.repeats // 4), args.quick)
    probe = [probe_before, speed_probe()]
    result["machine"]["speed_probe_before_after"] = probe
    result["machine"]["speed_probe_note"] = SPEED_PROBE_NOTE
    print(
        f"machine speed probe (CPU ms, before / after; {result['machine']['cpu_model']}): "
        + ", ".join(f"{k[:-7]} {probe[0][k]} / {probe[1][k]}" for k in probe[0])
    )
    atomic_write_text(args.out, json.dumps(result, indent=1))
    print(f"wrote {args.out}")
    ok = all(
        r["fair_agrees"] and r.get("lattice_identical", True) and r.get("threads_identical", True)
        for r in result["rows"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
