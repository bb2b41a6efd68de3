"""Exact and fast evaluation of the FGE / stiffness-FGE maps (paper eqs 4-10, 13-14).

Per orientation the image is resampled once onto the orientation's lattice (see
:mod:`._lattice`); on the lattice the templates are axis-aligned rectangles, so eqs (4), (5) and
(7) are rectangle sums (integral images, O(1) per pixel) instead of convolutions with rotated
kernels, and the finger test is a maximum filter. All sums are of integers (0/1 images,
stiffness quantised to 1/65535) and therefore exact, and FGE's smoothing uses integer kernels
(:func:`._templates.smoothing_kernel`: a sampled Gaussian or three box filters), so the fast path
returns bit-identical results to a brute-force evaluation of the same definition.

Only lattice points whose contact template can touch a contact pixel are evaluated (a crop that
changes nothing). The top-k evaluation then runs in two phases (:func:`evaluate`): every map's
valid points and an upper bound of its scores, then exact scores map by map in decreasing order
of the bounds, only where the bound reaches the candidate pool's top-k bound (a packing
argument, :class:`_Pool`), stopping once no map left can change the NMS picks.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._lattice import (
    image_to_lattice,
    lattice_source_pixel,
    orientation_angles,
    quantized_rotation,
    warp_to_lattice,
)
from ._templates import HandTemplates, box3_widths, gaussian_weights, smoothing_kernel

__all__ = [
    "Q_STIFFNESS",
    "FGEMaps",
    "LevelSpec",
    "MapData",
    "Peak",
    "ScoreKind",
    "encode_levels",
    "evaluate",
    "fge_maps",
    "hand_cells",
    "inside_bit",
    "quantize_stiffness",
    "template_cells",
]

Q_STIFFNESS = 65535  # stiffness is quantised to multiples of 1 / Q_STIFFNESS
# the candidate pool bounds itself (and the evaluation stops early) only once it holds more
# candidates than this (tests raise it to score every map in full)
_BOUND_MIN_SIZE = 0
ScoreKind = Literal["graspability", "g_st", "mean_stiffness"]


@dataclass(frozen=True)
class LevelSpec:
    """One grasp height: its templates, minimum contact (cells) and Gaussian sigma (pixels)."""

    templates: HandTemplates
    min_contact_px: int = 1
    sigma_px: float = 3.0
    tip_depth: float | None = None
    smoothing: Literal["gaussian", "box3"] = "gaussian"


@dataclass(frozen=True)
class Peak:
    """One grasp on the lattice of orientation ``angle_index`` at height ``level``.

    ``y, x`` is the exact image position (pixels, row/column coordinates) of lattice point
    ``(li, lj)``; ``row, col`` the pixel it samples.
    """

    level: int
    angle_index: int
    angle: float
    li: int
    lj: int
    y: float
    x: float
    score: float
    row: int
    col: int


@dataclass
class MapData:
    """Full maps of one (level, orientation) on lattice rows ``li0..`` and columns ``lj0..``.

    ``score``: float64, -1 where the grasp is not possible (no contact, collision, outside the
    image, slippage); ``contact`` = A_t (eq 4), ``collision`` = A_c (eq 5), ``stiffness_sum`` =
    ``Q_STIFFNESS * (T_t conv I_st)`` (eq 7, integers), ``stiffness_count`` = R (eq 13).
    """

    level: int
    angle_index: int
    li0: int
    lj0: int
    score: np.ndarray
    contact: np.ndarray
    collision: np.ndarray
    stiffness_sum: np.ndarray | None = None
    stiffness_count: np.ndarray | None = None


def _and(a: np.ndarray, v: int) -> np.ndarray:
    """``cv2.bitwise_and(a, v)`` for an int ``v``, also for one-column arrays: OpenCV's Python
    binding takes a 1 x 1 or 4 x 1 array for the scalar (4 x 1 result, or ``a & (v, 0, 0, 0)``),
    so those go through NumPy (degenerate templates and tiny images make such crops)."""
    import cv2

    if a.shape[1] == 1:
        return np.bitwise_and(a, v)
    return cv2.bitwise_and(a, v)


def _cmp(a: np.ndarray, v, op: int) -> np.ndarray:
    """``cv2.compare(a, v, op)`` (0 / 255 uint8) for a scalar ``v``, also for one-column arrays
    (see :func:`_and`)."""
    import cv2

    if a.shape[1] == 1:
        return _NP_CMP[op](a, v).view(np.uint8) * np.uint8(255)
    return cv2.compare(a, v, op)


# cv2.CMP_EQ, CMP_GT, CMP_GE, CMP_NE
_NP_CMP = {0: np.equal, 1: np.greater, 2: np.greater_equal, 5: np.not_equal}


def quantize_stiffness(stiffness: np.ndarray) -> np.ndarray:
    """(H, W) float in [0, 1] -> uint16 ``round(s * 65535)``; raises for NaN or out-of-range."""
    s = np.asarray(stiffness)
    if s.ndim != 2 or s.dtype.kind not in "fui":
        raise ValueError(
            f"stiffness: expected an (H, W) array of values in [0, 1], got {s.dtype} {s.shape}"
        )
    s = s.astype(np.float64)
    if not np.all(np.isfinite(s)) or s.min() < 0 or s.max() > 1:
        raise ValueError("stiffness: values must be finite and in [0, 1]")
    return np.rint(s * Q_STIFFNESS).astype(np.uint16)


#: the graspability's block path (:func:`_block_bound`, :func:`_block_points`) for maps of at
#: most this many lattice points; larger maps find their points in phase 1 (:func:`_count_bound`).
#: On the 640 x 480 bins (maps of 150 000-210 000 points, sparse valid points, 96 maps each
#: kept until phase 2) the block path was 1.06-1.2x slower; on the 256 x 256 frames faster.
BLOCK_PATH_MAX_POINTS = 65_536
#: code planes one ``cv2.warpAffine`` call samples (OpenCV's channel limit); an evaluation with
#: more planes (more than 28 levels) warps them in groups of this many
WARP_PLANES = 4


def encode_levels(contacts: Sequence[np.ndarray], collisions: Sequence[np.ndarray]) -> np.ndarray:
    """Pack per-level I_t / I_c (each (H, W) bool) into one code image.

    Bit ``2l`` = contact at level ``l``, bit ``2l + 1`` = collision at level ``l``, the top bit
    (:func:`inside_bit`) = inside the image. (H, W) uint8 for up to 3 levels, uint16 for up to 7;
    for 8 or more levels (any number) (H, W, P) uint16 with ``P = ceil(levels / 7)`` planes,
    plane ``p`` holding levels ``7p .. 7p + 6`` (level ``l`` at bits ``2 (l - 7p)`` and
    ``2 (l - 7p) + 1``) and the inside bit.
    """
    L = len(contacts)
    if len(collisions) != L or L < 1:
        raise ValueError(
            f"expected 1 or more levels of (contact, collision) images, got {L}/{len(collisions)}"
        )
    shape = contacts[0].shape
    dtype = np.uint8 if L <= 3 else np.uint16
    planes = [np.full(shape, inside_bit(dtype), dtype) for _ in range(-(-L // 7))]
    for level, (it, ic) in enumerate(zip(contacts, collisions, strict=True)):
        if it.shape != shape or ic.shape != shape:
            raise ValueError(
                f"contact/collision images: expected shape {shape} at every level, got {it.shape}/{ic.shape}"
            )
        codes = planes[level // 7]
        b = 2 * (level % 7)
        codes |= np.asarray(it, bool).astype(dtype) << dtype(b)
        codes |= np.asarray(ic, bool).astype(dtype) << dtype(b + 1)
    return planes[0] if len(planes) == 1 else np.ascontiguousarray(np.stack(planes, axis=-1))


def inside_bit(dtype) -> int:
    """The code bit that marks pixels inside the image: 0x80 (uint8 codes) or 0x8000 (uint16)."""
    return 0x80 if np.dtype(dtype) == np.uint8 else 0x8000


def hand_cells(
    templates: HandTemplates, angle: float, li: int, lj: int, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Image pixels ``(rows, cols)``, each (2g + 1, 2(h + t) + 1), sampled by the whole hand
    template (contact cells and both fingers) at lattice point ``(li, lj)`` of orientation
    ``angle`` (rad): lattice rows ``li - g .. li + g`` by columns ``lj - h - t .. lj + h + t``;
    columns ``t .. t + 2h`` are the contact cells, the others the fingers. Entries may lie
    outside the image."""
    h, g, t = templates.half_opening, templates.half_width, templates.thickness
    cq, sq = quantized_rotation(float(angle))
    return lattice_source_pixel(
        np.arange(li - g, li + g + 1)[:, None],
        np.arange(lj - h - t, lj + h + t + 1)[None, :],
        cq,
        sq,
        shape,
    )


def template_cells(
    templates: HandTemplates,
    angle_index: int,
    li: int,
    lj: int,
    shape: tuple[int, int],
    part: Literal["contact", "collision"] = "contact",
) -> tuple[np.ndarray, np.ndarray]:
    """Image pixels ``(rows, cols)`` sampled by the template cells at lattice point ``(li, lj)``.

    One entry per cell (a pixel can appear twice, as in the box sums); entries may lie outside
    the image.
    """
    h, t = templates.half_opening, templates.thickness
    if part == "contact":
        sel = np.arange(t, t + 2 * h + 1)
    elif part == "collision":
        sel = np.r_[0:t, t + 2 * h + 1 : 2 * (h + t) + 1]
    else:
        raise ValueError(f"part: expected 'contact' or 'collision', got {part!r}")
    r, c = hand_cells(templates, float(templates.angles[angle_index]), li, lj, shape)
    return r[:, sel].ravel(), c[:, sel].ravel()


# ---------------------------------------------------------------------------------- the engine
def _lattice_box(y0, y1, x0, x1, cq, sq, shape):
    """Integer lattice box [I0, I1) x [J0, J1) covering the image rectangle [y0, y1] x [x0, x1]."""
    H, W = shape
    c, s = cq / 512.0, sq / 512.0
    n2 = c * c + s * s
    ox, oy = (W // 2) + 2.0**-10, (H // 2) + 2.0**-10
    lis, ljs = [], []
    for y in (y0, y1):
        for x in (x0, x1):
            X, Y = x - ox, y - oy
            lis.append((-s * X + c * Y) / n2)
            ljs.append((c * X + s * Y) / n2)
    return (
        math.floor(min(lis)) - 1,
        math.ceil(max(lis)) + 2,
        math.floor(min(ljs)) - 1,
        math.ceil(max(ljs)) + 2,
    )


def _box_inside(I0, I1, J0, J1, cq, sq, shape) -> bool:
    """True when every lattice point of the box samples a pixel inside the image."""
    H, W = shape
    for li in (I0, I1 - 1):
        for lj in (J0, J1 - 1):
            X = ((W // 2) << 10) + 2 * (lj * cq - li * sq) + 1 + 512
            Y = ((H // 2) << 10) + 2 * (lj * sq + li * cq) + 1 + 512
            if not (0 <= (X >> 10) < W and 0 <= (Y >> 10) < H):
                return False
    return True  # the image and the lattice box are convex


def _box(src: np.ndarray, kw: int, kh: int, anchor: tuple[int, int], max_sum: int) -> np.ndarray:
    import cv2

    if src.dtype == np.uint8:
        ddepth = cv2.CV_16U if max_sum <= 65535 else cv2.CV_32S
    else:
        ddepth = cv2.CV_32S if max_sum < 2**31 else cv2.CV_64F
    return cv2.boxFilter(
        src, ddepth, (kw, kh), anchor=anchor, normalize=False, borderType=cv2.BORDER_CONSTANT
    )


def _gather(a: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """``a[ys, xs]`` of a C-contiguous 2-D array by one flat gather (cheaper than 2-D fancy
    indexing)."""
    return a.reshape(-1)[ys * a.shape[1] + xs]


def _nested_collisions(codes: np.ndarray, L: int) -> bool:
    """Whether every pixel colliding at a level collides at every later one (the collision
    images of increasing fingertip depths of one depth map are nested): no pixel has the
    collision bit ``2l + 1`` of a level ``l < L - 1`` without the next level's bit ``2l + 3``."""
    import cv2

    below = sum(1 << (2 * lv + 1) for lv in range(L - 1))  # levels 0 .. L-2
    # a pixel's collision bits of levels 0..L-2, moved onto those of levels 1..L-1, less its
    # own bits there: nonzero where a level collides and the next does not (no bit leaves the
    # dtype: bit 2 (L - 2) + 3 <= 13 for uint16 codes of <= 7 levels, <= 5 for uint8 of <= 3)
    up = _and(codes, below) << codes.dtype.type(2)
    return cv2.countNonZero(cv2.bitwise_and(up, cv2.bitwise_not(codes))) == 0


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    import cv2

    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    if w == 0 or h == 0:
        return None
    return y, y + h, x, x + w


def _smoother(lv: LevelSpec):
    """(how, radius, 2-D normaliser, count-bound kernel, block) of a level's graspability
    smoothing (exact integers); see :func:`_count_bound` for the last two. Read-only arrays,
    shared by the levels and calls of one sigma."""
    return _smoother_of(float(lv.sigma_px), lv.smoothing)


@functools.lru_cache(maxsize=256)
def _smoother_of(sigma_px: float, smoothing: str):
    """:func:`_smoother` of one sigma (pixels) and smoothing."""
    if smoothing == "box3":
        widths = box3_widths(sigma_px)
        prod = 1
        for w in widths:
            prod *= w
        spec = ("box3", widths, prod * prod < 2**31)
        R, norm = sum((w - 1) // 2 for w in widths), prod * prod
    elif smoothing == "gaussian":
        w, norm = gaussian_weights(sigma_px)
        spec, R = ("gaussian", w, True), len(w) // 2
    else:
        raise ValueError(f"smoothing: expected 'gaussian' or 'box3', got {smoothing!r}")
    k, _ = smoothing_kernel(sigma_px, smoothing)
    s = min(16, max(2, R // 7))  # about 15 taps for the coarse kernel
    V = _coarse_kernel(k, s)
    for a in (V, spec[1]):
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return spec, R, norm, V, s


def _coarse_kernel(k: np.ndarray, s: int) -> np.ndarray:
    """``V[d + D] = max k(o)`` over the offsets ``o`` between a pixel of one block of ``s``
    pixels and a pixel of the block ``d`` blocks away (``|o - d s| < s``), float64,
    ``D = ceil(R / s)`` for the 1-D kernel ``k`` of radius ``R``."""
    k = np.asarray(k, np.float64)
    R = len(k) // 2
    D = -(-R // s)
    V = np.zeros(2 * D + 1)
    for d in range(-D, D + 1):
        o = np.arange(d * s - s + 1, d * s + s)
        o = o[np.abs(o) <= R]
        if o.size:
            V[d + D] = k[o + R].max()
    return V


def _count_bound(ys: np.ndarray, xs: np.ndarray, V: np.ndarray, s: int) -> np.ndarray:
    """Upper bound (float64, exact integers) on the smoothing ``sum_x K(x - p) C(x)`` of the
    0 / 1 map C with ones at ``(ys, xs)``, at each of those points.

    With blocks of ``s`` x ``s`` points and ``n(b)`` the points in block ``b``: for ``p`` in
    block ``a``, ``K(x - p) <= V(b_y - a_y) V(b_x - a_x)`` for every ``x`` in ``b`` (the kernel is
    separable and non-negative), so the smoothing is at most ``sum_b n(b) V V``: one small
    separable filter of the block counts. Clipping the smoothing anywhere only lowers it.
    """
    y0, x0 = int(ys.min()), int(xs.min())
    by, bx = (ys - y0) // s, (xs - x0) // s
    nby, nbx = int(by.max()) + 1, int(bx.max()) + 1
    flat = by * nbx + bx
    cnt = np.bincount(flat, minlength=nby * nbx).astype(np.float64).reshape(nby, nbx)
    import cv2

    ub = cv2.sepFilter2D(cnt, cv2.CV_64F, V, V, borderType=cv2.BORDER_CONSTANT)
    return ub.ravel()[flat]


def _block_bound(C8: np.ndarray, V: np.ndarray, s: int):
    """:func:`_count_bound` from the image ``C8`` (0 / 255) of a map's valid points, with
    blocks of ``s`` x ``s`` points from the image's origin: ``(ub, max)``, ``ub`` the (nby,
    nbx) float64 bound of each block's points (raw, exact integers), ``max`` the largest over
    the blocks holding a point; None when C is empty."""
    import cv2

    # block sums of C (times 255): an s x s box sum anchored at each block's first point
    sums = cv2.boxFilter(
        C8,
        cv2.CV_16U if s * s * 255 <= 65535 else cv2.CV_32S,
        (s, s),
        anchor=(0, 0),
        normalize=False,
        borderType=cv2.BORDER_CONSTANT,
    )
    cnt = sums[::s, ::s] / 255.0  # exact: whole multiples of 255
    occupied = cnt > 0
    if not occupied.any():
        return None
    ub = cv2.sepFilter2D(cnt, cv2.CV_64F, V, V, borderType=cv2.BORDER_CONSTANT)
    return ub, float(ub[occupied].max())


def _block_points(C8: np.ndarray, ubb: np.ndarray, sm_spec, thr: float):
    """Phase 2 of a block-path map: the exact smoothing at the points of ``C8`` (0 / 255) in
    the bounding box of the points of the blocks whose bound ``ubb`` reaches ``thr`` (raw):
    ``(ys, xs, raw values)``, or None when no block reaches ``thr``."""
    import cv2

    R, s = sm_spec[1], sm_spec[4]
    ni, nj = C8.shape
    reach = ubb >= thr
    rows, cols = np.flatnonzero(reach.any(axis=1)), np.flatnonzero(reach.any(axis=0))
    if rows.size == 0:
        return None
    # the reaching blocks' bounding box, shrunk to its points' (a box holding every point of
    # a reaching block: exact scores of more points than needed change nothing)
    q0, p0 = int(rows[0]) * s, int(cols[0]) * s
    q1, p1 = min(ni, (int(rows[-1]) + 1) * s), min(nj, (int(cols[-1]) + 1) * s)
    x, y, w, h = cv2.boundingRect(C8[q0:q1, p0:p1])
    if w == 0:
        return None
    r0, r1, c0, c1 = q0 + y, q0 + y + h, p0 + x, p0 + x + w
    # C on rows r0 - R .. r1 + R, columns c0 - R .. c1 + R (zero outside the region)
    a0, a1, b0, b1 = max(0, r0 - R), min(ni, r1 + R), max(0, c0 - R), min(nj, c1 + R)
    src = cv2.copyMakeBorder(
        _and(C8[a0:a1, b0:b1], 1),
        a0 - (r0 - R),
        r1 + R - a1,
        b0 - (c0 - R),
        c1 + R - b1,
        cv2.BORDER_CONSTANT,
        value=0,
    )
    G = _smooth(src, sm_spec)
    pts = cv2.findNonZero(C8[r0:r1, c0:c1]).reshape(-1, 2)
    sy, sx = pts[:, 1].astype(np.int64), pts[:, 0].astype(np.int64)
    return sy + r0, sx + c0, G[sy, sx]


def _smooth(src: np.ndarray, sm_spec) -> np.ndarray:
    """The level's smoothing of the 0 / 1 uint8 map in ``src`` on its centre, ``src`` without
    its ``R``-wide border (``R`` the smoothing radius): exact wherever ``src`` holds the map
    within ``R`` of the centre (values beyond ``src`` are not needed). Each box pass is computed
    only where the remaining passes need it."""
    import cv2

    (how, param, small), R = sm_spec[0], sm_spec[1]
    n_i, n_j = src.shape[0] - 2 * R, src.shape[1] - 2 * R
    if how == "gaussian":
        G = cv2.sepFilter2D(
            src.astype(np.float32), cv2.CV_32F, param, param, borderType=cv2.BORDER_CONSTANT
        )
        return G[R : R + n_i, R : R + n_j]
    G = src
    for n, w in enumerate(param):
        wide = cv2.CV_32S if small else cv2.CV_64F
        ddepth = cv2.CV_16U if n == 0 and w * w <= 65535 else wide  # 0/1 sums: exact in 16 bits
        G = cv2.boxFilter(G, ddepth, (w, w), normalize=False, borderType=cv2.BORDER_CONSTANT)
        r = (w - 1) // 2  # the outer r rows / columns saw the border: drop them
        G = G[r : G.shape[0] - r, r : G.shape[1] - r]
    return G


def _smooth_points(ys, xs, sm_spec, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """The smoothing of the 0 / 1 map with ones at ``(ys, xs)`` on rows ``r0..r1-1`` and
    columns ``c0..c1-1``."""
    R = sm_spec[1]
    p0, q0 = r0 - R, c0 - R
    src = np.zeros((r1 - r0 + 2 * R, c1 - c0 + 2 * R), np.uint8)
    m = (ys >= p0) & (ys < r1 + R) & (xs >= q0) & (xs < c1 + R)
    src[ys[m] - p0, xs[m] - q0] = 1
    return _smooth(src, sm_spec)


def _min_raw(bound: float, norm: float, integer: bool) -> float:
    """Smallest raw value r (integer if ``integer``) with ``r / norm >= bound``."""
    if bound <= 0:
        return 0
    if not integer:
        return bound if norm == 1.0 else bound * norm
    r = max(0, math.floor(bound * norm) - 2)
    while r / norm < bound:
        r += 1
    return r


class _Pool:
    """Candidates that may still make the top-k, as arrays: normalised score, level,
    orientation, lattice point and image position (exact, as :func:`_greedy_nms` computes it).

    ``bound``: candidates scoring below it can never be returned. After each map the pool
    chooses, greedily by score among the last representatives and the map's candidates,
    representatives at least ``2 * r_px`` apart; with ``top_k`` of them, every candidate scoring below the last is preceded by ``top_k`` picks of the global
    greedy NMS (each representative is picked or suppressed by a different earlier pick: a
    suppression disk of radius ``r_px`` holds at most one of them), so that score becomes the
    bound and lower candidates are dropped. ``add`` holds a lock (threads share one pool).
    """

    _FIELDS = ("score", "level", "angle", "li", "lj", "y", "x")

    def __init__(self, rot, shape: tuple[int, int], top_k: int, r_px: float) -> None:
        self.rot = np.array(rot, np.int64).reshape(-1, 2)
        self.shape = shape
        self.top_k = top_k
        self.r2 = float(r_px) * float(r_px)
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self._arrays: tuple[np.ndarray, ...] | None = None
        self.size = 0
        self.bound = 0.0
        self._reps = (np.empty(0), np.empty(0), np.empty(0))  # score, y, x
        self._lock = threading.Lock()

    def arrays(self) -> dict[str, np.ndarray]:
        """The candidates, one array per field (score, level, angle, li, lj, y, x)."""
        if self._arrays is None:
            if self._chunks:
                self._arrays = tuple(np.concatenate(c) for c in zip(*self._chunks, strict=True))
            else:
                self._arrays = (np.empty(0),) + (np.empty(0, np.int64),) * 4 + (np.empty(0),) * 2
            self._chunks = [self._arrays]
        return dict(zip(self._FIELDS, self._arrays, strict=True))

    def add(self, vals, li, lj, norm: float, integer: bool, level: int, k: int) -> None:
        """Add one map's candidates: raw scores ``vals`` (N,) at lattice points ``li, lj``
        (N,) int64 of orientation ``k`` and height ``level``; ``score = raw / norm``."""
        with self._lock:
            sel = vals >= _min_raw(self.bound, norm, integer)
            n = int(np.count_nonzero(sel))
            if n == 0:
                return
            li, lj = li[sel], lj[sel]
            cq, sq = (int(v) for v in self.rot[k])
            H, W = self.shape
            self._chunks.append(
                (
                    vals[sel].astype(np.float64) / norm,
                    np.full(n, level, np.int64),
                    np.full(n, k, np.int64),
                    li,
                    lj,
                    (H // 2) + (lj * sq + li * cq) / 512.0 + 2.0**-10,
                    (W // 2) + (lj * cq - li * sq) / 512.0 + 2.0**-10,
                )
            )
            self._arrays = None
            self.size += n
            self._raise_bound(*(self._chunks[-1][i] for i in (0, 5, 6)))

    def _packing(self, score, y, x) -> list[int]:
        """Indices of up to ``top_k`` representatives, greedily by score, pairwise at least
        ``2 * r_px`` apart."""
        s = score.copy()
        four_r2 = 4.0 * self.r2  # exact: squared distances of the positions are exact too
        chosen: list[int] = []
        for _ in range(min(self.top_k, s.size)):
            i = int(np.argmax(s))
            if s[i] == -np.inf:
                break
            chosen.append(i)
            s[(y - y[i]) ** 2 + (x - x[i]) ** 2 < four_r2] = -np.inf
            s[i] = -np.inf
        return chosen

    def _raise_bound(self, score, y, x) -> None:
        """Representatives among the last ones and the new candidates ``score, y, x``; with
        ``top_k`` of them the last one's score bounds the pool."""
        if self.size < self.top_k or self.size <= _BOUND_MIN_SIZE:
            return
        score = np.concatenate([self._reps[0], score])
        y = np.concatenate([self._reps[1], y])
        x = np.concatenate([self._reps[2], x])
        if self.bound > 0:
            # only candidates above the bound can raise it: the greedy choice takes them
            # first, and a raise needs top_k of them
            above = score > self.bound
            score, y, x = score[above], y[above], x[above]
        chosen = self._packing(score, y, x)
        self._reps = (score[chosen], y[chosen], x[chosen])
        if len(chosen) == self.top_k and score[chosen[-1]] > self.bound:
            self.bound = float(score[chosen[-1]])
            a = self.arrays()
            keep = a["score"] >= self.bound
            self._arrays = tuple(v[keep] for v in self._arrays)
            self._chunks = [self._arrays]
            self.size = int(np.count_nonzero(keep))

    def kth_score(self) -> float:
        """The ``top_k``-th largest score in the pool (-inf with fewer candidates): no NMS
        pick of the pool scores more than it as its ``top_k``-th."""
        if self.size < self.top_k:
            return -math.inf
        score = self.arrays()["score"]
        return float(np.partition(score, score.size - self.top_k)[-self.top_k])


@dataclass
class _MapPoints:
    """The valid points of one (level, orientation) map, found by phase 1 of :func:`evaluate`.

    ``ys, xs``: (N,) int64 positions on the level's region, whose lattice origin is
    ``(li0, lj0)``; ``cand``: (N,) bool, which of them may be a grasp centre (None: all);
    ``at``: A_t at the points (the G_st bound); ``ubp``: the graspability's upper bound at the
    points (raw, :func:`_count_bound`); ``ub``: normalised upper bound of the map's scores.
    ``pending``: a placeholder whose phase 1 is deferred to phase 2 (the mean of stiffness,
    whose bound does not depend on the map's points); only ``level``, ``k`` and ``ub`` are set.
    """

    level: int
    k: int
    li0: int
    lj0: int
    ys: np.ndarray | None
    xs: np.ndarray | None
    cand: np.ndarray | None
    at: np.ndarray | None
    ubp: np.ndarray | None
    ub: float
    pending: bool = False  # phase 1 has not run yet (``ub`` is the level's bound)
    cmap: np.ndarray | None = None  # the valid points C (0 / 255) on the region (block path)
    ubb: np.ndarray | None = None  # the block path's per-block bound (raw, :func:`_block_bound`)


def evaluate(
    codes: np.ndarray,
    levels: Sequence[LevelSpec],
    *,
    kind: ScoreKind = "graspability",
    stiffness_q: np.ndarray | None = None,
    slip_max_ratio: float | None = None,
    outside_collision: bool = True,
    top_k: int = 5,
    nms_radius_px: float = 0.0,
    keep_maps: bool = False,
    threads: int = 1,
    centres: np.ndarray | None = None,
    stats: dict | None = None,
) -> tuple[list[Peak], list[MapData] | None]:
    """Evaluate all orientations and levels and return the top-k peaks after NMS.

    Args:
        codes: (H, W) uint8 / uint16 or (H, W, P) uint16 code image from :func:`encode_levels`.
        levels: one :class:`LevelSpec` per encoded level (same orientation count).
        kind: ``"graspability"`` (FGE: integer-kernel smoothing of the collision-free contact
            region, divided by the kernel sum), ``"g_st"`` (eq 8: A_st / |T_t| on collision-free
            contact points), ``"mean_stiffness"`` (eqs 13-14: sum of I_st / R over the grasp region).
        stiffness_q: (H, W) uint16 from :func:`quantize_stiffness`, needed by the stiffness kinds.
        slip_max_ratio: reject grasps with ``n_c - A_t > ratio * n_c`` where ``n_c`` counts
            collision-image cells inside the contact template (§5.2 slippage filter).
        outside_collision: lattice cells sampling outside the image collide (else free).
        top_k: number of peaks returned.
        nms_radius_px: peaks are at least this far apart (image pixels).
        keep_maps: also return every (level, orientation) map over its whole evaluated region.
        threads: orientations (then maps) are split over this many threads (OpenCV and numpy
            release the GIL); the result is the same for any number (ties are broken by the
            documented order, not by the order of evaluation).
        centres: optional (H, W) bool mask of the pixels a grasp centre may sample (a region
            of interest, a border margin): every map is computed as without it, then lattice
            points sampling other pixels are dropped.
        stats: optional dict, filled with ``maps`` (maps with a valid point; for the mean of
            stiffness, whose phase 1 is deferred, maps with contact at their height),
            ``exact`` (maps whose scores were computed), ``exact_points`` (points scored
            exactly) and ``stopped_early`` (maps were left because the picks could not change).

    Without ``keep_maps`` the evaluation has two phases: phase 1 finds every map's valid points
    (A_t, A_c, thresholds) and an upper bound of its scores (:func:`_count_bound` for the
    graspability, the largest stiffness under contact times A_t for G_st, that stiffness for the
    mean, which needs no points: its phase 1 runs in phase 2, only for the maps reached); phase
    2 scores the maps in decreasing order of their bound, and only the points whose bound
    reaches the pool's top-k bound (:class:`_Pool`), so most maps are never smoothed, and it
    stops once the pool's NMS picks beat the bound of every map left. Every step is exact: the
    result is the same as scoring every point. Phase 1 looks only where a contact template can
    touch contact: per orientation the contact's extent on its lattice plus the template's
    reach, per map its height's contact bounding box there.

    Returns:
        ``(peaks, maps)``: peaks best first (ties: lower level, orientation, lattice row, column
        first); ``maps`` is None unless ``keep_maps``.
    """
    import cv2

    planar = codes.ndim == 3 and codes.dtype == np.uint16 and codes.shape[2] >= 2
    if not (planar or (codes.ndim == 2 and codes.dtype in (np.uint8, np.uint16))):
        raise ValueError(
            f"codes: expected an (H, W) uint8/uint16 or (H, W, P >= 2) uint16 code image, got "
            f"{codes.dtype} {codes.shape}"
        )
    if not levels:
        raise ValueError("levels: expected at least one level")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: expected a whole number >= 1, got {threads!r}")
    L = len(levels)
    cap = 7 * codes.shape[2] if planar else 3 if codes.dtype == np.uint8 else 7
    if cap < L:
        raise ValueError(f"codes: {codes.dtype} codes hold at most {cap} levels, got {L}")
    K = levels[0].templates.orientations
    if any(lv.templates.orientations != K for lv in levels):
        raise ValueError("levels: every level must use the same number of orientations")
    if kind not in ("graspability", "g_st", "mean_stiffness"):
        raise ValueError(f"kind: expected 'graspability', 'g_st' or 'mean_stiffness', got {kind!r}")
    if kind != "graspability" and stiffness_q is None:
        raise ValueError(f"kind {kind!r} needs a stiffness map")
    if stiffness_q is not None and stiffness_q.shape != codes.shape[:2]:
        raise ValueError(f"stiffness: expected shape {codes.shape[:2]}, got {stiffness_q.shape}")
    H, W = codes.shape[:2]
    INS = inside_bit(codes.dtype)
    if centres is not None:
        centres = np.asarray(centres)
        if centres.shape != (H, W) or centres.dtype != bool:
            raise ValueError(
                f"centres: expected an ({H}, {W}) bool mask, got {centres.dtype} {centres.shape}"
            )
        # the bit below the inside bit (free in plane 0) marks the allowed grasp centres
        codes = codes.copy()
        first = codes[..., 0] if planar else codes
        first[centres] |= codes.dtype.type(INS >> 1)
    n_planes = codes.shape[2] if planar else 1
    # level l lives in plane l // 7 at bits 2 (l % 7) (contact) and 2 (l % 7) + 1 (collision)
    in_plane = [range(7 * p, min(L, 7 * p + 7)) for p in range(n_planes)]
    contact_masks = [sum(1 << (2 * (lv % 7)) for lv in in_plane[p]) for p in range(n_planes)]
    if planar:
        any_contact = np.zeros((H, W), bool)
        for p in range(n_planes):
            any_contact |= (codes[..., p] & contact_masks[p]) != 0
    elif codes.dtype == np.uint8:
        any_contact = _and(codes, contact_masks[0])
    else:
        any_contact = (codes & contact_masks[0]) != 0
    bb = _bbox(any_contact)
    maps: list[MapData] | None = [] if keep_maps else None
    if stats is not None:
        stats.update(maps=0, exact=0, exact_points=0, stopped_early=False)
    if bb is None:
        return [], maps
    y0, y1, x0, x1 = bb[0], bb[1] - 1, bb[2], bb[3] - 1
    # the first and last contact pixel of every row: the convex hull of the contact is theirs,
    # so they give the extent of the contact along any direction (each orientation's box)
    crop = any_contact[bb[0] : bb[1], bb[2] : bb[3]].view(np.uint8) != 0
    first_col = crop.argmax(axis=1)
    last_col = crop.shape[1] - 1 - crop[:, ::-1].argmax(axis=1)
    ext_y = np.concatenate([np.arange(y0, y1 + 1)] * 2).astype(np.float64)
    ext_x = np.concatenate([first_col, last_col]).astype(np.float64) + x0
    ext_y, ext_x = ext_y - (H // 2) - 2.0**-10, ext_x - (W // 2) - 2.0**-10
    outside_codes = [
        sum(1 << (2 * (lv % 7) + 1) for lv in in_plane[p]) if outside_collision else 0
        for p in range(n_planes)
    ]
    # the planes warped together (at most WARP_PLANES per cv2.warpAffine) and their border codes
    if planar:
        warp_groups = [(p, min(n_planes, p + WARP_PLANES)) for p in range(0, n_planes, WARP_PLANES)]
        warp_sources = [
            codes if (a, b) == (0, n_planes) else np.ascontiguousarray(codes[..., a:b])
            for a, b in warp_groups
        ]
        warp_borders: list = [
            tuple(float(v) for v in outside_codes[a:b]) + (0.0,) * (WARP_PLANES - (b - a))
            for a, b in warp_groups
        ]
    else:
        warp_sources, warp_borders = [codes], [outside_codes[0]]
    mg = max(lv.templates.half_width for lv in levels)
    mc = max(lv.templates.half_opening + lv.templates.thickness for lv in levels)
    reach = max(lv.templates.reach for lv in levels)
    hg_max = (mg, max(lv.templates.half_opening for lv in levels))  # contact reach: rows, columns
    # a template without a half opening or half width (an opening or a finger of one lattice
    # cell) keeps the whole reachable box per orientation and map: the contact-cropped boxes
    # below are derived (and tested) for h, g >= 1 only
    degenerate = any(
        lv.templates.half_opening == 0 or lv.templates.half_width == 0 for lv in levels
    )
    smoothers = [_smoother(lv) if kind == "graspability" else None for lv in levels]
    norms: list[float] = []
    for level, lv in enumerate(levels):
        if kind == "graspability":
            norms.append(float(smoothers[level][2]))
        elif kind == "g_st":
            norms.append(float(Q_STIFFNESS * lv.templates.contact_area))
        else:
            norms.append(1.0)
    integer = kind != "mean_stiffness"
    slip_need = []
    if (
        slip_max_ratio is not None
    ):  # need[n] = n - floor(ratio * n): the least A_t allowed for n_c = n
        for lv in levels:
            n = np.arange(lv.templates.contact_area + 1, dtype=np.float64)
            slip_need.append((n - np.floor(float(slip_max_ratio) * n)).astype(np.int32))
    # per level: the contact's bounding box (image rows / columns, inclusive) and, for the
    # stiffness scores, the largest quantised stiffness under its contact (no A_st of the level
    # exceeds it times A_t)
    level_box: list[tuple[int, int, int, int] | None] = []
    level_smax: list[int] = []
    for level in range(L):
        plane = codes[..., level // 7] if planar else codes
        it = (plane & (1 << (2 * (level % 7)))) != 0
        b = _bbox(it)
        level_box.append(None if b is None else (b[0], b[1] - 1, b[2], b[3] - 1))
        s_max = 0
        if b is not None and kind != "graspability":
            s_max = int(stiffness_q[b[0] : b[1], b[2] : b[3]][it[b[0] : b[1], b[2] : b[3]]].max())
        level_smax.append(s_max)
    code_planes = (
        [np.ascontiguousarray(codes[..., p]) for p in range(n_planes)] if planar else [codes]
    )
    finger_kernels = [
        np.ones((2 * lv.templates.half_width + 1, lv.templates.thickness), np.uint8)
        for lv in levels
    ]
    finger_groups = {
        (lv.templates.half_width, lv.templates.thickness): finger_kernels[i]
        for i, lv in enumerate(levels)
    }
    first_luts = None
    if not planar and not keep_maps and L > 1 and _nested_collisions(codes, L):
        # per code byte: L - (collision bits in byte 0), (collision bits in byte 1)
        cmask = sum(1 << (2 * lv + 1) for lv in range(L))
        pop = [
            np.array([bin(v & ((cmask >> (8 * i)) & 255)).count("1") for v in range(256)])
            for i in (0, 1)
        ]
        first_luts = [(L - pop[0]).astype(np.uint8), pop[1].astype(np.uint8)]
    # graspability without slippage filter or centre mask: phase 1 bounds a small map from the
    # block counts of its image C and finds its points only if phase 2 scores it
    block_path = kind == "graspability" and slip_max_ratio is None and centres is None
    r_px = float(nms_radius_px)
    angles = orientation_angles(K)
    rot = [quantized_rotation(float(a)) for a in angles]

    def lattice(k: int):
        """Orientation k's lattice box over the reachable region, its warped code planes,
        the inside-the-image and allowed-centre masks (0 / 255, None: everywhere)."""
        cq, sq = rot[k]
        dn = math.hypot(cq, sq) / 512.0
        if keep_maps or degenerate:
            R1 = reach * dn + 0.75
            I0, I1, J0, J1 = _lattice_box(y0 - R1, y1 + R1, x0 - R1, x1 + R1, cq, sq, (H, W))
        else:
            # lattice points whose contact template can hold a contact cell: a cell samples a
            # pixel within 0.71 / dn lattice units of its own position, and the template
            # reaches g rows and h columns (the lattice coordinates of the pixel centres
            # ``(-s X + c Y, c X + s Y) / (c^2 + s^2)``, extremes at the rows' end pixels)
            c, s = cq / 512.0, sq / 512.0
            n2 = c * c + s * s
            u = (-s * ext_x + c * ext_y) / n2
            v = (c * ext_x + s * ext_y) / n2
            e = 0.75 / dn
            I0 = math.floor(float(u.min()) - e) - hg_max[0] - 1
            I1 = math.ceil(float(u.max()) + e) + hg_max[0] + 2
            J0 = math.floor(float(v.min()) - e) - hg_max[1] - 1
            J1 = math.ceil(float(v.max()) + e) + hg_max[1] + 2
        A0, A1, B0, B1 = _lattice_box(-1.0, H, -1.0, W, cq, sq, (H, W))
        I0, I1, J0, J1 = max(I0, A0), min(I1, A1), max(J0, B0), min(J1, B1)
        nI, nJ = I1 - I0, J1 - J0
        if nI <= 0 or nJ <= 0:
            return None
        # the code bytes: one uint8 image per byte of each code plane (byte 2p + b // 8 holds
        # bit b of plane p), so each level's bits are one bitwise_and away
        planes = []
        for src, border in zip(warp_sources, warp_borders, strict=True):
            warped = warp_to_lattice(
                src, cq, sq, I0 - mg, J0 - mc, nI + 2 * mg, nJ + 2 * mc, border
            )
            if warped.dtype == np.uint8:
                planes.append(warped)
            else:
                planes.extend(cv2.split(warped.view(np.uint8).reshape(*warped.shape[:2], -1)))
        top = planes[-1 if codes.dtype == np.uint8 else 1][mg : mg + nI, mc : mc + nJ]
        ins8 = INS if codes.dtype == np.uint8 else INS >> 8  # the inside and centre bits
        centre_ok = None
        if centres is not None:
            centre_ok = _cmp(_and(top, ins8 >> 1), 0, cv2.CMP_NE)
        if _box_inside(I0, I1, J0, J1, cq, sq, (H, W)):
            inside = None  # every evaluated lattice point samples the image
        else:
            inside = _cmp(_and(top, ins8), 0, cv2.CMP_NE)
        first_min = None
        if first_luts is not None:
            # first(x): the first level at which lattice cell x collides (L: none); with nested
            # collision images, a finger collides at level l iff the minimum of first over its
            # cells is <= l, for every level at once
            first = cv2.LUT(planes[0], first_luts[0])
            if len(planes) > 1:
                first = cv2.subtract(first, cv2.LUT(planes[1], first_luts[1]))
            first_min = {
                gt: cv2.erode(
                    first, ker, anchor=(0, gt[0]), borderType=cv2.BORDER_CONSTANT, borderValue=255
                )
                for gt, ker in finger_groups.items()
            }
        return k, cq, sq, dn, I0, I1, J0, J1, planes, inside, centre_ok, first_min

    def valid(lat, level: int, full: bool, points: bool = True):
        """A_t, A_c and the valid points C of one (level, orientation) map, on the level's
        region ``oi.., oj..`` of the orientation's box (the whole box if ``full``). Without
        ``points`` (no slippage filter), on a region of at most :data:`BLOCK_PATH_MAX_POINTS`
        points, ``ys`` is None and ``xs`` the image C (0 / 255)."""
        k, cq, sq, dn, I0, I1, J0, J1, planes, inside, centre_ok, first_min = lat
        nI, nJ = I1 - I0, J1 - J0
        lv = levels[level]
        T = lv.templates
        h, g, t = T.half_opening, T.half_width, T.thickness
        # level l: contact bit b = 2 (l % 7) and collision bit b + 1 of code plane l // 7
        b = 2 * (level % 7)
        nb = 1 if codes.dtype == np.uint8 else 2
        tplane, cplane = (
            planes[nb * (level // 7) + b // 8],
            planes[nb * (level // 7) + (b + 1) // 8],
        )
        cshift, dshift = b % 8, (b + 1) % 8
        if full:
            oi, oj, ni, nj = 0, 0, nI, nJ
        else:
            # only lattice points whose contact template can touch this level's contact
            ly0, ly1, lx0, lx1 = level_box[level]
            r1 = T.reach * dn + 0.75
            a0, a1, b0, b1 = _lattice_box(ly0 - r1, ly1 + r1, lx0 - r1, lx1 + r1, cq, sq, (H, W))
            oi, oj = max(a0, I0) - I0, max(b0, J0) - J0
            ni, nj = min(a1, I1) - I0 - oi, min(b1, J1) - J0 - oj
            if ni <= 0 or nj <= 0:
                return None
        # this level's view: its region plus its own template margins
        rs, cs = mg - g + oi, mc - h - t + oj
        view = (slice(rs, rs + ni + 2 * g), slice(cs, cs + nj + 2 * (h + t)))
        # 0 / bit images: box sums are bit x the counts
        ct = _and(tplane[view], 1 << cshift)
        if not full and not degenerate:
            # only points whose contact template holds a contact cell (A_t > 0): region row i
            # sums view rows i..i+2g and columns j+t..j+t+2h, so the region shrinks to the
            # contact's bounding box in the view, less its margins (the lattice box of the
            # image box above keeps a whole template reach on every side)
            x, y, w, hh = cv2.boundingRect(ct)
            if w == 0:
                return None
            i0, i1 = max(0, y - 2 * g), min(ni, y + hh)
            j0, j1 = max(0, x - t - 2 * h), min(nj, x + w - t)
            if i1 <= i0 or j1 <= j0:
                return None
            ct = ct[i0 : i1 + 2 * g, j0 : j1 + 2 * (h + t)]
            oi, oj, ni, nj = oi + i0, oj + j0, i1 - i0, j1 - j0
            rs, cs = mg - g + oi, mc - h - t + oj
            view = (slice(rs, rs + ni + 2 * g), slice(cs, cs + nj + 2 * (h + t)))
        cc = None
        if full or first_min is None or slip_max_ratio is not None:
            cc = _and(cplane[view], 1 << dshift)
        # A_t (times the bit) from the integral image: rows y..y+2g, columns x+t..x+t+2h of sub
        wide = ct.size << cshift >= 2**31  # int32 sums would overflow (huge images)
        It = cv2.integral(ct, sdepth=cv2.CV_64F if wide else cv2.CV_32S)
        # column sums over rows y..y+2g, then their difference over columns x+t..x+t+2h
        Vs = cv2.subtract(It[2 * g + 1 : 2 * g + 1 + ni, t:], It[0:ni, t:])
        At = cv2.subtract(Vs[:, 2 * h + 1 : 2 * h + 1 + nj], Vs[:, 0:nj])
        left = right = None
        if first_min is not None and not full:
            E = first_min[(g, t)]
            rows = slice(mg + oi, mg + oi + ni)
            c0 = mc + oj
            El, Er = E[rows, c0 - h - t : c0 - h - t + nj], E[rows, c0 + h + 1 : c0 + h + 1 + nj]
            free = _cmp(cv2.min(El, Er), level, cv2.CMP_GT)
        else:
            if full:  # the finger sums themselves (A_c)
                F = _box(cc, t, 2 * g + 1, (0, g), (t * (2 * g + 1)) << dshift)
            else:  # only whether a finger collides: a maximum filter is cheaper than sums
                F = cv2.dilate(
                    cc,
                    finger_kernels[level],
                    anchor=(0, g),
                    borderType=cv2.BORDER_CONSTANT,
                    borderValue=0,
                )
            right = F[g : g + ni, 2 * h + t + 1 : 2 * h + t + 1 + nj]
            left = F[g : g + ni, 0:nj]
            free = _cmp(cv2.bitwise_or(right, left), 0, cv2.CMP_EQ)
        # C = enough contact, no finger collision, inside the image (0 / 255)
        C8 = cv2.bitwise_and(_cmp(At, max(1, lv.min_contact_px) << cshift, cv2.CMP_GE), free)
        if inside is not None:
            C8 = cv2.bitwise_and(C8, inside[oi : oi + ni, oj : oj + nj])
        if not points and ni * nj <= BLOCK_PATH_MAX_POINTS:
            return oi, oj, ni, nj, None, C8, None, At, None, None, cshift, dshift
        pts = cv2.findNonZero(C8)
        if pts is None:
            ys = xs = np.empty(0, np.int64)
        else:
            pts = pts.reshape(-1, 2)
            ys, xs = pts[:, 1].astype(np.int64), pts[:, 0].astype(np.int64)
        if slip_max_ratio is not None and ys.size:
            # slippage (§5.2): keep n_c - A_t <= ratio * n_c, i.e. A_t >= need[n_c]; n_c is the
            # box sum over rows y..y+2g, columns x+t..x+2h+t of cc (flat gathers of its integral)
            Ic = cv2.integral(cc, sdepth=cv2.CV_32S).reshape(-1)
            st = cc.shape[1] + 1
            p0 = ys * st + (xs + t)
            p1 = p0 + (2 * g + 1) * st
            w = 2 * h + 1
            n_c = (Ic[p1 + w] - Ic[p0 + w] - Ic[p1] + Ic[p0]) >> dshift
            ok = (_gather(At, ys, xs).astype(np.int64) >> cshift) >= slip_need[level][n_c]
            ys, xs = ys[ok], xs[ok]
        cand = None
        if centre_ok is not None and ys.size:
            cand = centre_ok[oi + ys, oj + xs] != 0
        return oi, oj, ni, nj, ys, xs, cand, At, left, right, cshift, dshift

    def stiffness_sums(k: int, li0: int, lj0: int, level: int, ys, xs, need_count: bool, lat=None):
        """A_st (eq 7, integers) and R (eq 13) at the points ``(ys, xs)`` of the level's
        region with lattice origin ``(li0, lj0)``: the stiffness (and, without the
        orientation's :func:`lattice` ``lat``, the codes) is warped onto the points' box plus
        the contact template margins, summed by integral images."""
        cq, sq = rot[k]
        T = levels[level].templates
        h, g = T.half_opening, T.half_width
        r0, r1, c0, c1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
        args = (cq, sq, li0 + r0 - g, lj0 + c0 - h, r1 - r0 + 2 * g, c1 - c0 + 2 * h)
        b = 2 * (level % 7)
        if lat is None:
            cw = warp_to_lattice(code_planes[level // 7], *args, 0)
            ct = _cmp(_and(cw, 1 << b), 0, cv2.CMP_NE)
        else:
            # the same cells of the orientation's warped codes (their border, outside the
            # image, has no contact bit either): a slice of its byte plane
            I0, J0, planes = lat[4], lat[6], lat[8]
            nb = 1 if codes.dtype == np.uint8 else 2
            a0, b0 = args[2] - (I0 - mg), args[3] - (J0 - mc)
            byte = planes[nb * (level // 7) + b // 8][a0 : a0 + args[4], b0 : b0 + args[5]]
            ct = _cmp(_and(byte, 1 << (b % 8)), 0, cv2.CMP_NE)
        sw = warp_to_lattice(stiffness_q, *args, 0)
        ist = cv2.bitwise_and(sw, sw, mask=ct)
        # box sums over rows a..a+2g, columns c..c+2h by flat gathers of the integral images
        st = ist.shape[1] + 1
        p0 = (ys - r0) * st + (xs - c0)
        p1 = p0 + (2 * g + 1) * st
        w = 2 * h + 1
        Is = cv2.integral(ist, sdepth=cv2.CV_64F).reshape(-1)
        st_sum = (Is[p1 + w] - Is[p0 + w] - Is[p1] + Is[p0]).astype(np.int64)
        st_cnt = None
        if need_count:
            Ip = cv2.integral(_and(_cmp(ist, 0, cv2.CMP_GT), 1), sdepth=cv2.CV_32S).reshape(-1)
            st_cnt = (Ip[p1 + w] - Ip[p0 + w] - Ip[p1] + Ip[p0]).astype(np.int64)
        return st_sum, st_cnt

    # ------------------------------------------------------------------ keep_maps: full maps
    if keep_maps:
        for k in range(K):
            lat = lattice(k)
            if lat is None:
                continue
            I0, J0 = lat[4], lat[6]
            for level in range(L):
                if level_box[level] is None:
                    continue  # no contact at this height
                v = valid(lat, level, True)
                oi, oj, ni, nj, ys, xs, cand, At, left, right, cshift, dshift = v
                score = np.full((ni, nj), -1.0)
                st_sum = st_cnt = None
                if kind == "graspability":
                    R = smoothers[level][1]
                    src = np.zeros((ni + 2 * R, nj + 2 * R), np.uint8)
                    src[ys + R, xs + R] = 1
                    G = _smooth(src, smoothers[level])
                    vals = G[ys, xs].astype(np.float64)
                else:
                    yy, xx = np.mgrid[0:ni, 0:nj]
                    s_all, c_all = stiffness_sums(
                        k, I0, J0, level, yy.ravel(), xx.ravel(), True, lat
                    )
                    st_sum, st_cnt = s_all.reshape(ni, nj), c_all.reshape(ni, nj)
                    if kind == "g_st":
                        vals = st_sum[ys, xs].astype(np.float64)
                    else:
                        q = Q_STIFFNESS * st_cnt[ys, xs].astype(np.float64)
                        vals = np.divide(
                            st_sum[ys, xs].astype(np.float64), q, out=np.zeros(q.shape), where=q > 0
                        )
                if cand is not None:
                    ys, xs, vals = ys[cand], xs[cand], vals[cand]
                score[ys, xs] = vals / norms[level]
                maps.append(
                    MapData(
                        level,
                        k,
                        I0,
                        J0,
                        score,
                        At.astype(np.int64) >> cshift,
                        (left.astype(np.int64) + right) >> dshift,
                        st_sum,
                        st_cnt,
                    )
                )
        peaks = FGEMaps._peaks_of(maps, rot, angles, (H, W), top_k, r_px)
        return peaks, maps

    # ------------------------------------------------------------------ phase 1: valid points
    lat_cache: dict[int, tuple | None] = {}
    lat_locks = [threading.Lock() for _ in range(K)]
    lat_users = [sum(b is not None for b in level_box)] * K  # pending maps per orientation

    def lattice_once(k: int):
        """:func:`lattice` of orientation k for one pending map: computed once (threads may
        ask together), dropped after its last pending map."""
        with lat_locks[k]:
            lat = lat_cache[k] if k in lat_cache else lattice(k)
            lat_users[k] -= 1
            if lat_users[k] > 0:
                lat_cache[k] = lat
            else:
                lat_cache.pop(k, None)
            return lat

    def phase1(k: int) -> list[_MapPoints]:
        lat = lattice(k)
        if lat is None:
            return []
        out = []
        for level in range(L):
            m = map_points(lat, level)
            if m is not None:
                out.append(m)
        return out

    def map_points(lat, level: int) -> _MapPoints | None:
        """Phase 1 of one map: its valid points and bound (None: no valid point)."""
        k, I0, J0 = lat[0], lat[4], lat[6]
        if level_box[level] is None:
            return None  # no contact at this height
        v = valid(lat, level, False, not block_path)
        if v is None:
            return None
        oi, oj, _, _, ys, xs, cand, At, _, _, cshift, _ = v
        if ys is None:  # the block path: the bound from C's block counts, no points yet
            _, _, norm, V, s = smoothers[level]
            got = _block_bound(xs, V, s)
            if got is None:
                return None
            ubb, ubmax = got
            return _MapPoints(
                level,
                k,
                I0 + oi,
                J0 + oj,
                None,
                None,
                None,
                None,
                None,
                ubmax / norm,
                cmap=xs,
                ubb=ubb,
            )
        if ys.size == 0 or (cand is not None and not cand.any()):
            return None
        at = ub = None
        if kind == "graspability":
            _, _, norm, V, s = smoothers[level]
            ub = _count_bound(ys, xs, V, s)
            ubmax = float(ub.max() if cand is None else ub[cand].max()) / norm
        else:
            at = _gather(At, ys, xs).astype(np.int64) >> cshift
            if kind == "g_st":
                top = int(at.max() if cand is None else at[cand].max())
                ubmax = top * level_smax[level] / norms[level]
            else:
                ubmax = level_smax[level] / Q_STIFFNESS
        return _MapPoints(level, k, I0 + oi, J0 + oj, ys, xs, cand, at, ub, ubmax)

    # ------------------------------------------------------------------ phase 2: exact scores
    pool = _Pool(rot, (H, W), top_k, r_px)

    def phase2(m: _MapPoints) -> int:
        """Score map ``m`` where it can still reach the pool; the number of points scored."""
        level, k = m.level, m.k
        lat = None
        if m.pending:  # its phase 1 now
            lat = lattice_once(k)
            got = None if lat is None else map_points(lat, level)
            if got is None:
                return 0
            m = got
        norm = norms[level]
        thr = _min_raw(pool.bound, norm, integer)
        ys, xs, cand = m.ys, m.xs, m.cand
        if m.cmap is not None:
            got = _block_points(m.cmap, m.ubb, smoothers[level], thr)
            if got is None:
                return 0
            sy, sx, vals = got
        elif kind == "graspability":
            sm = smoothers[level]
            sel = m.ubp >= thr
            if cand is not None:
                sel &= cand
            if not sel.any():
                return 0
            r0, r1 = int(ys[sel].min()), int(ys[sel].max()) + 1
            c0, c1 = int(xs[sel].min()), int(xs[sel].max()) + 1
            G = _smooth_points(ys, xs, sm, r0, r1, c0, c1)
            inr = (ys >= r0) & (ys < r1) & (xs >= c0) & (xs < c1)
            if cand is not None:
                inr &= cand
            sy, sx = ys[inr], xs[inr]
            vals = G[sy - r0, sx - c0]
        else:
            sel = cand if cand is not None else np.ones(ys.shape, bool)
            if kind == "g_st":
                sel = sel & (m.at * level_smax[level] >= thr)
            if not sel.any():
                return 0
            sy, sx = ys[sel], xs[sel]
            st_sum, st_cnt = stiffness_sums(
                k, m.li0, m.lj0, level, sy, sx, kind == "mean_stiffness", lat
            )
            if kind == "g_st":
                vals = st_sum
            else:
                q = Q_STIFFNESS * st_cnt.astype(np.float64)
                vals = np.divide(st_sum.astype(np.float64), q, out=np.zeros(q.shape), where=q > 0)
        pool.add(vals, m.li0 + sy, m.lj0 + sx, norm, integer, level, k)
        return int(vals.size)

    ex = _executor(threads - 1) if threads > 1 else None
    try:
        if kind == "mean_stiffness":
            # the bound of a map is its level's largest stiffness whatever its points: phase 1
            # runs only for the maps phase 2 reaches (those the early stop skips never run it)
            records = [
                _MapPoints(level, k, 0, 0, None, None, None, None, None, smax / Q_STIFFNESS, True)
                for k in range(K)
                for level, smax in enumerate(level_smax)
                if level_box[level] is not None
            ]
        else:
            # one chunk of orientations per thread (every threads-th one: the diagonal
            # lattices are the larger), the calling thread runs the first
            chunks = [range(c, K, threads) for c in range(min(threads, K))]
            parts = _in_parallel(ex, lambda ks: [m for k in ks for m in phase1(k)], chunks)
            records = [m for ms in parts for m in ms]
        # the most promising maps first, so the pool's bound rises early; in waves of
        # `threads` maps
        records.sort(key=lambda m: (-m.ub, m.level, m.k))
        scored: list[int] = []
        picks: list[Peak] | None = None
        i = 0
        while i < len(records) and records[i].ub >= pool.bound:
            wave = records[i : i + threads]
            i += len(wave)
            scored += _in_parallel(ex, phase2, wave)
            nxt = records[i].ub if i < len(records) else -math.inf
            # every map left bounds below the pool's top-k picks: they are the answer
            if nxt < pool.bound or pool.kth_score() < nxt or pool.size <= _BOUND_MIN_SIZE:
                continue
            picks = _greedy_nms(pool, angles, top_k, r_px, floor=nxt)
            # a map left can tie with the last pick only after every pick scoring as much
            first = (records[i].level, records[i].k) if i < len(records) else None
            if len(picks) == top_k and all(
                p.score > nxt or (p.score == nxt and (p.level, p.angle_index) < first)
                for p in picks
            ):
                break
        else:
            picks = None
    finally:
        if ex is not None:
            ex.release()
    if stats is not None:
        stats.update(
            maps=len(records),
            exact=sum(1 for n in scored if n > 0),
            exact_points=sum(scored),
            stopped_early=picks is not None and i < len(records),
        )
    if picks is None:
        picks = _greedy_nms(pool, angles, top_k, r_px)
    return picks, None


class _Workers:
    """Worker threads lent to one :func:`evaluate` call (see :func:`_executor`)."""

    def __init__(self, ex, key) -> None:
        self.ex, self.key = ex, key

    def release(self) -> None:
        with _EXECUTORS_LOCK:
            shelve = self.key is not None and self.key not in _EXECUTORS
            if shelve:
                _EXECUTORS[self.key] = self.ex  # back on the shelf, its threads kept warm
        if not shelve:
            self.ex.shutdown()  # a private pool, or one that lost its slot (outside the lock)


_EXECUTORS: dict[tuple[int, int], object] = {}
_EXECUTORS_LOCK = threading.Lock()
_WORKER_PREFIX = "gentlegrasp-fge-worker"


def _after_fork_in_child() -> None:
    """A forked child starts with a fresh lock (the parent's may have been held by another
    thread at the fork, and would stay locked here for ever) and no inherited pools (their
    threads did not survive the fork)."""
    global _EXECUTORS_LOCK
    _EXECUTORS_LOCK = threading.Lock()
    _EXECUTORS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _executor(n: int) -> _Workers:
    """``n`` worker threads for one evaluation. Kept between calls (per process and size:
    starting threads each call cost more than a 256 x 256 frame's work, and a warm thread
    keeps its malloc arena); a call that finds the pool in use (another thread evaluating at
    the same time), a call from a worker itself, and a forked child each get their own."""
    from concurrent.futures import ThreadPoolExecutor

    key = (os.getpid(), n)
    nested = threading.current_thread().name.startswith(_WORKER_PREFIX)
    with _EXECUTORS_LOCK:
        ex = None if nested else _EXECUTORS.pop(key, None)
        if ex is None and not nested:
            for k in [k for k in _EXECUTORS if k[0] != key[0]]:
                del _EXECUTORS[k]  # inherited from the parent process: its threads are gone
    if ex is not None:
        return _Workers(ex, key)
    ex = ThreadPoolExecutor(n, thread_name_prefix=_WORKER_PREFIX)
    return _Workers(ex, None if nested else key)


def _in_parallel(workers: _Workers | None, fn, items) -> list:
    """``[fn(x) for x in items]``, the first in the calling thread and the others on the
    workers at the same time; every call has finished when it returns (or raises)."""
    if workers is None or len(items) < 2:
        return [fn(x) for x in items]
    from concurrent.futures import wait

    futures = [workers.ex.submit(fn, x) for x in items[1:]]
    try:
        first = fn(items[0])
    finally:
        wait(futures)
    return [first] + [f.result() for f in futures]


def _ranking(score, level, ang, li, lj) -> np.ndarray:
    """``np.lexsort((lj, li, ang, level, -score))``, the documented ranking (score first, then
    lower level, orientation, lattice row, column, then the candidates' order), with fewer
    sorts: one stable sort by score when no two scores are equal (the other keys then never
    decide), else one stable sort of the other keys packed into one integer under the score
    (the same order, when they fit in 62 bits; the five-key sort otherwise)."""
    order = np.argsort(-score, kind="stable")
    ranked = score[order]
    if not (ranked[1:] == ranked[:-1]).any() and not (ranked.size and np.isnan(ranked[-1])):
        return order
    if score.size:
        parts = []
        for v in (level, ang, li, lj):
            lo = int(v.min())
            parts.append((v - lo, int(v.max()) - lo + 1))
        if math.prod(n for _, n in parts) < 1 << 62:
            key = parts[0][0]
            for v, n in parts[1:]:
                key = key * n + v
            return np.lexsort((key, -score))
    return np.lexsort((lj, li, ang, level, -score))


def _greedy_nms(
    pool: _Pool, angles, top_k: int, r_px: float, floor: float = -math.inf
) -> list[Peak]:
    """Greedy NMS: repeatedly take the best remaining candidate (ties: lower level, orientation,
    lattice row, column) and drop every candidate closer than ``r_px`` to it.

    Only candidates scoring at least ``floor`` take part: the picks scoring at least ``floor``
    are the same as without it (they only depend on the candidates ranked before them).
    """
    a = pool.arrays()
    keep = a["score"] >= max(pool.bound, floor)
    score, level, ang = a["score"][keep], a["level"][keep], a["angle"][keep]
    li, lj, y, x = a["li"][keep], a["lj"][keep], a["y"][keep], a["x"][keep]
    H, W = pool.shape
    order = _ranking(score, level, ang, li, lj)
    sy, sx = y[order], x[order]
    alive = np.ones(order.size, bool)
    r2 = r_px * r_px
    out: list[Peak] = []
    j = 0
    while len(out) < top_k and j < order.size:
        j += int(np.argmax(alive[j:]))
        if not alive[j]:
            break
        i = int(order[j])
        alive[j] = False
        if r_px > 0:
            alive &= (sy - sy[j]) ** 2 + (sx - sx[j]) ** 2 >= r2
        j += 1
        yy, xx = float(y[i]), float(x[i])
        out.append(
            Peak(
                level=int(level[i]),
                angle_index=int(ang[i]),
                angle=float(angles[ang[i]]),
                li=int(li[i]),
                lj=int(lj[i]),
                y=yy,
                x=xx,
                score=float(score[i]),
                row=int(min(H - 1, max(0, math.floor(yy + 0.5)))),
                col=int(min(W - 1, max(0, math.floor(xx + 0.5)))),
            )
        )
    return out


# ------------------------------------------------------------------------------ public maps API
@dataclass
class FGEMaps:
    """Result of :func:`fge_maps`: per-orientation maps on the rotated lattices."""

    templates: HandTemplates
    shape: tuple[int, int]
    kind: ScoreKind
    maps: list[MapData]
    peaks_all: list[Peak]

    def map(self, angle_index: int) -> MapData | None:
        """The maps of orientation ``angle_index`` (None: no contact anywhere)."""
        for m in self.maps:
            if m.angle_index == angle_index:
                return m
        return None

    def best(self) -> Peak | None:
        """The argmax over position and orientation (eq 10), or None."""
        return self.peaks_all[0] if self.peaks_all else None

    def peaks(self, top_k: int = 5, nms_radius_px: float = 0.0) -> list[Peak]:
        """Top-k distinct peaks (greedy NMS, at least ``nms_radius_px`` apart)."""
        rot = [quantized_rotation(float(a)) for a in self.templates.angles]
        return self._peaks_of(
            self.maps, rot, self.templates.angles, self.shape, top_k, nms_radius_px
        )

    @staticmethod
    def _peaks_of(maps: list[MapData], rot, angles, shape, top_k: int, r_px: float) -> list[Peak]:
        """Greedy NMS over every valid point of full ``maps``."""
        pool = _Pool(rot, shape, top_k, r_px)
        for m in maps:
            ii, jj = np.nonzero(m.score >= 0)
            pool.add(m.score[ii, jj], m.li0 + ii, m.lj0 + jj, 1.0, False, m.level, m.angle_index)
        return _greedy_nms(pool, angles, top_k, r_px)

    def to_image(self, angle_index: int, what: str = "score") -> np.ndarray:
        """(H, W) float64 view of one map in the image grid (nearest lattice point; -1 / 0 outside)."""
        H, W = self.shape
        m = self.map(angle_index)
        fill = -1.0 if what == "score" else 0.0
        out = np.full((H, W), fill)
        if m is None:
            return out
        if what not in ("score", "contact", "collision", "stiffness_sum", "stiffness_count"):
            raise ValueError(
                f"what: expected score, contact, collision, stiffness_sum or stiffness_count, got {what!r}"
            )
        arr = getattr(m, what)
        if arr is None:
            raise ValueError(f"what: map {what!r} was not computed for kind {self.kind!r}")
        cq, sq = quantized_rotation(float(self.templates.angles[angle_index]))
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
        li, lj = image_to_lattice(yy, xx, cq, sq, (H, W))
        ii = np.rint(li).astype(np.int64) - m.li0
        jj = np.rint(lj).astype(np.int64) - m.lj0
        ok = (ii >= 0) & (ii < arr.shape[0]) & (jj >= 0) & (jj < arr.shape[1])
        out[ok] = arr[ii[ok], jj[ok]]
        return out


def fge_maps(
    contact: np.ndarray,
    collision: np.ndarray,
    templates: HandTemplates,
    *,
    stiffness: np.ndarray | None = None,
    score: ScoreKind = "graspability",
    sigma_px: float = 3.0,
    min_contact_px: int = 1,
    slip_max_ratio: float | None = None,
    outside: Literal["collision", "free"] = "collision",
    smoothing: Literal["gaussian", "box3"] = "gaussian",
) -> FGEMaps:
    """FGE / stiffness-FGE maps of one grasp height for every orientation (pure numpy).

    Args:
        contact: (H, W) bool contact image I_t (e.g. from :func:`contact_collision_images`, or
            an object mask for the paper's §4.2 evaluation).
        collision: (H, W) bool collision image I_c.
        templates: from :func:`make_templates`.
        stiffness: (H, W) float stiffness S_pre in [0, 1] (quantised to 1/65535); needed by the
            stiffness scores.
        score: ``"graspability"`` (FGE), ``"g_st"`` (eqs 6-9) or ``"mean_stiffness"`` (eqs 13-14).
        sigma_px: Gaussian sigma of FGE's graspability, pixels.
        smoothing: ``"gaussian"`` (sampled integer Gaussian) or ``"box3"`` (three box filters,
            the O(1)-per-pixel Gaussian approximation with the same sigma).
        min_contact_px: least contact cells (A_t) of a grasp.
        slip_max_ratio: optional §5.2 slippage filter (see :func:`evaluate`).
        outside: template cells outside the image are ``"collision"`` or ``"free"``.

    Returns:
        :class:`FGEMaps` with, per orientation, the score / A_t / A_c (/ A_st, R) maps on its
        lattice; ``.best()`` is eq (10)'s argmax, ``.peaks(k, r)`` the top-k after NMS.
    """
    c = np.asarray(contact)
    d = np.asarray(collision)
    if c.ndim != 2 or c.shape != d.shape:
        raise ValueError(
            f"contact/collision: expected two (H, W) images of one shape, got {c.shape} and {d.shape}"
        )
    sq = None
    if stiffness is not None:
        if np.shape(stiffness) != c.shape:
            raise ValueError(
                f"stiffness: expected shape {c.shape} (the contact image), got {np.shape(stiffness)}"
            )
        sq = quantize_stiffness(stiffness)
    if outside not in ("collision", "free"):
        raise ValueError(f"outside: expected 'collision' or 'free', got {outside!r}")
    codes = encode_levels([c.astype(bool)], [d.astype(bool)])
    level = LevelSpec(
        templates, min_contact_px=min_contact_px, sigma_px=sigma_px, smoothing=smoothing
    )
    peaks, maps = evaluate(
        codes,
        [level],
        kind=score,
        stiffness_q=sq,
        slip_max_ratio=slip_max_ratio,
        outside_collision=outside == "collision",
        top_k=1,
        keep_maps=True,
    )
    return FGEMaps(templates, c.shape, score, maps or [], peaks)
