"""Exact and fast evaluation of the FGE / stiffness-FGE maps (paper eqs 4-10, 13-14).

Per orientation the image is resampled once onto the orientation's lattice (see
:mod:`._lattice`); on the lattice the templates are axis-aligned rectangles, so eqs (4), (5) and
(7) are box filters (running sums, O(1) per pixel) instead of convolutions with rotated kernels.
All sums are of integers (0/1 images, stiffness quantised to 1/65535) and therefore exact, and
FGE's smoothing uses integer kernels (:func:`._templates.smoothing_kernel`: a sampled Gaussian or
three box filters), so the fast path returns bit-identical maxima to a brute-force evaluation of
the same definition.

Only lattice points whose contact template can touch a contact pixel are evaluated (a crop that
changes nothing), and per map only the candidates that can still make the global top-k after
non-maximum suppression are kept (a block bound, see :func:`_keep_threshold`), so memory stays
small whatever the number of orientations and heights.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ._lattice import (
    image_to_lattice,
    lattice_source_pixel,
    orientation_angles,
    quantized_rotation,
    warp_to_lattice,
)
from ._templates import HandTemplates, box3_widths, gaussian_weights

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
    "inside_bit",
    "quantize_stiffness",
    "template_cells",
]

Q_STIFFNESS = 65535  # stiffness is quantised to multiples of 1 / Q_STIFFNESS
# maps with fewer lattice points go to the NMS pool unbounded (tests lower it)
_BOUND_MIN_SIZE = 4096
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


MAX_LEVELS = 4 * 7  # grasp heights one evaluation takes (4 code planes of 7 levels)


def encode_levels(contacts: Sequence[np.ndarray], collisions: Sequence[np.ndarray]) -> np.ndarray:
    """Pack per-level I_t / I_c (each (H, W) bool) into one code image.

    Bit ``2l`` = contact at level ``l``, bit ``2l + 1`` = collision at level ``l``, the top bit
    (:func:`inside_bit`) = inside the image. (H, W) uint8 for up to 3 levels, uint16 for up to 7;
    for 8 to :data:`MAX_LEVELS` levels (H, W, P) uint16 with ``P = ceil(levels / 7)`` planes,
    plane ``p`` holding levels ``7p .. 7p + 6`` (level ``l`` at bits ``2 (l - 7p)`` and
    ``2 (l - 7p) + 1``) and the inside bit.
    """
    L = len(contacts)
    if len(collisions) != L or not 1 <= L <= MAX_LEVELS:
        raise ValueError(
            f"expected 1-{MAX_LEVELS} levels of (contact, collision) images, got {L}/{len(collisions)}"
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
    h, g, t = templates.half_opening, templates.half_width, templates.thickness
    if part == "contact":
        b = np.arange(-h, h + 1)
    elif part == "collision":
        b = np.concatenate([np.arange(-h - t, -h), np.arange(h + 1, h + t + 1)])
    else:
        raise ValueError(f"part: expected 'contact' or 'collision', got {part!r}")
    a = np.arange(li - g, li + g + 1)[:, None]
    cq, sq = quantized_rotation(float(templates.angles[angle_index]))
    r, c = lattice_source_pixel(a, lj + b[None, :], cq, sq, shape)
    return r.ravel(), c.ravel()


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


def _bit01(codes: np.ndarray, bit: int) -> np.ndarray:
    """uint8 0 / 1 image of one bit of a code image (box sums of it are counts in 16 bits)."""
    import cv2

    return cv2.bitwise_and(cv2.compare(cv2.bitwise_and(codes, bit), 0, cv2.CMP_NE), 1)


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    import cv2

    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    if w == 0 or h == 0:
        return None
    return y, y + h, x, x + w


def _block_max(a: np.ndarray, block: int, axis: int) -> np.ndarray:
    """Maxima of consecutive runs of ``block`` entries along ``axis`` (the last run may be short)."""
    if axis == 1:
        return _block_max(a.T, block, 0).T
    n = a.shape[0]
    full = n // block
    parts = []
    if full:
        parts.append(a[: full * block].reshape(full, block, *a.shape[1:]).max(axis=1))
    if n > full * block:
        parts.append(a[full * block :].max(axis=0, keepdims=True))
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _keep_threshold(score: np.ndarray, top_k: int, block: int) -> tuple[float, int] | None:
    """Bound on the candidates of this map that can still make the global top-k.

    Blocks of ``block`` x ``block`` lattice points are chosen greedily by their maximum, skipping
    the 8 neighbours of chosen blocks; representatives (each chosen block's first maximum in
    row-major order) of non-adjacent blocks are more than ``2 * nms_radius`` apart. If ``top_k``
    representatives exist, every candidate ranked below all of them (score below ``tau``, or
    equal to ``tau`` and later in row-major order than ``pos``) is preceded by ``top_k`` picks of
    the global greedy NMS (each representative is picked or suppressed by a different earlier
    pick, since a suppression disk holds at most one of them) and cannot be returned.

    Returns ``(tau, pos)`` with ``pos`` the largest row-major index among the representatives
    scoring ``tau``, or None (keep every valid candidate) when fewer than ``top_k`` exist.
    """
    n_i, n_j = score.shape
    bi, bj = -(-n_i // block), -(-n_j // block)
    if ((bi + 1) // 2) * ((bj + 1) // 2) < top_k:
        return None  # fewer than top_k pairwise non-adjacent blocks exist
    blocks = np.ascontiguousarray(_block_max(_block_max(score, block, 0), block, 1))
    flat = blocks.ravel()  # a view: suppressing blocks below updates it
    if int(np.count_nonzero(flat >= 0)) < top_k:
        return None
    chosen: list[tuple[int, float]] = []
    for _ in range(top_k):
        idx = int(np.argmax(flat))
        v = float(flat[idx])
        if v < 0:
            return None
        chosen.append((idx, v))
        r, c = divmod(idx, bj)
        blocks[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2] = -3
    tau, pos = chosen[-1][1], -1
    for idx, v in chosen:
        if v == tau:
            r, c = divmod(idx, bj)
            cell = score[r * block : (r + 1) * block, c * block : (c + 1) * block]
            a, b = divmod(int(np.argmax(cell == v)), cell.shape[1])
            pos = max(pos, (r * block + a) * n_j + (c * block + b))
    return tau, pos


def _smoother(lv: LevelSpec):
    """(how, radius, 2-D normaliser) of a level's graspability smoothing (exact integers)."""
    if lv.smoothing == "box3":
        widths = box3_widths(lv.sigma_px)
        prod = 1
        for w in widths:
            prod *= w
        return ("box3", widths, prod * prod < 2**31), sum((w - 1) // 2 for w in widths), prod * prod
    if lv.smoothing != "gaussian":
        raise ValueError(f"smoothing: expected 'gaussian' or 'box3', got {lv.smoothing!r}")
    w, norm = gaussian_weights(lv.sigma_px)
    return ("gaussian", w, True), len(w) // 2, norm


def _smooth_window(Cw: np.ndarray, sm_spec, i0: int, i1: int, j0: int, j1: int, nI: int, nJ: int):
    """The level's smoothing of the 0/1 map C on its window ``[i0, i1) x [j0, j1)`` of the
    canvas ``[0, nI) x [0, nJ)``, C being zero outside the window.

    Exactly what filtering the whole canvas map gives there: each box pass treats values
    outside the canvas as zero, and each pass is computed only where the remaining passes
    need it (the window grown by their radii, clipped to the canvas).
    """
    import cv2

    (how, param, small), R, _ = sm_spec
    # zero padding: the window grown by the total radius, clipped to the canvas
    p0, p1 = max(0, i0 - R), min(nI, i1 + R)
    q0, q1 = max(0, j0 - R), min(nJ, j1 + R)
    src = cv2.copyMakeBorder(
        Cw.view(np.uint8), i0 - p0, p1 - i1, j0 - q0, q1 - j1, cv2.BORDER_CONSTANT, value=0
    )
    if how == "gaussian":
        G = cv2.sepFilter2D(
            src.astype(np.float32), cv2.CV_32F, param, param, borderType=cv2.BORDER_CONSTANT
        )
        return G[i0 - p0 : i1 - p0, j0 - q0 : j1 - q0]
    rem = R
    G = src
    for n, w in enumerate(param):
        wide = cv2.CV_32S if small else cv2.CV_64F
        ddepth = cv2.CV_16U if n == 0 and w * w <= 65535 else wide  # 0/1 sums: exact in 16 bits
        G = cv2.boxFilter(G, ddepth, (w, w), normalize=False, borderType=cv2.BORDER_CONSTANT)
        rem -= (w - 1) // 2
        # what the remaining passes need: the window grown by rem, clipped to the canvas
        n0, n1 = max(0, i0 - rem), min(nI, i1 + rem)
        m0, m1 = max(0, j0 - rem), min(nJ, j1 + rem)
        G = G[n0 - p0 : n1 - p0, m0 - q0 : m1 - q0]
        p0, q0 = n0, m0
    return G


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


@dataclass
class _Pool:
    """Candidates that may still make the top-k: normalised score, level, orientation, lattice."""

    score: list = field(default_factory=list)
    level: list = field(default_factory=list)
    angle: list = field(default_factory=list)
    li: list = field(default_factory=list)
    lj: list = field(default_factory=list)
    bound: float = 0.0  # candidates scoring below this can never be returned

    @staticmethod
    def merge(pools: Sequence[_Pool]) -> _Pool:
        """One pool of the candidates of ``pools`` (each pool's bound holds for all of them)."""
        out = _Pool()
        for p in pools:
            out.score += p.score
            out.level += p.level
            out.angle += p.angle
            out.li += p.li
            out.lj += p.lj
            out.bound = max(out.bound, p.bound)
        return out

    def add(self, raw, norm, integer, li0, lj0, level, k, keep) -> None:
        flat = raw.ravel()
        if keep is not None and keep[0] / norm >= self.bound:
            tau, pos = keep
            self.bound = tau / norm
            eq = np.flatnonzero(flat == tau)
            idx = np.concatenate([np.flatnonzero(flat > tau), eq[eq <= pos]])
        else:
            idx = np.flatnonzero(flat >= _min_raw(self.bound, norm, integer))
        if idx.size == 0:
            return
        n_j = raw.shape[1]
        self.score.append(flat[idx].astype(np.float64) / norm)
        self.li.append(li0 + idx // n_j)
        self.lj.append(lj0 + idx % n_j)
        self.level.append(np.full(idx.size, level, np.int64))
        self.angle.append(np.full(idx.size, k, np.int64))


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
        threads: orientations are split over this many threads (OpenCV and numpy release the
            GIL); the result is the same for any number (ties are broken by the documented order,
            not by the order of evaluation).
        centres: optional (H, W) bool mask of the pixels a grasp centre may sample (a region
            of interest, a border margin): every map is computed as without it, then lattice
            points sampling other pixels are dropped.

    Returns:
        ``(peaks, maps)``: peaks best first (ties: lower level, orientation, lattice row, column
        first); ``maps`` is None unless ``keep_maps``.
    """
    import cv2

    planar = codes.ndim == 3 and codes.dtype == np.uint16 and 2 <= codes.shape[2] <= 4
    if not (planar or (codes.ndim == 2 and codes.dtype in (np.uint8, np.uint16))):
        raise ValueError(
            f"codes: expected an (H, W) uint8/uint16 or (H, W, 2-4) uint16 code image, got "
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
        bb = _bbox(any_contact)
    elif codes.dtype == np.uint8:
        bb = _bbox(cv2.bitwise_and(codes, contact_masks[0]))
    else:
        bb = _bbox((codes & contact_masks[0]) != 0)
    maps: list[MapData] | None = [] if keep_maps else None
    if bb is None:
        return [], maps
    y0, y1, x0, x1 = bb[0], bb[1] - 1, bb[2], bb[3] - 1
    outside_codes = [
        sum(1 << (2 * (lv % 7) + 1) for lv in in_plane[p]) if outside_collision else 0
        for p in range(n_planes)
    ]
    outside_code: float | tuple = (
        tuple(float(v) for v in outside_codes) + (0.0,) * (4 - n_planes)
        if planar
        else outside_codes[0]
    )
    mg = max(lv.templates.half_width for lv in levels)
    mc = max(lv.templates.half_opening + lv.templates.thickness for lv in levels)
    reach = max(lv.templates.reach for lv in levels)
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
    # stiffness scores, the largest stiffness under its contact (no score of the level exceeds it)
    level_box: list[tuple[int, int, int, int] | None] = []
    level_cap: list[float | None] = []
    for level in range(L):
        plane = codes[..., level // 7] if planar else codes
        it = (plane & (1 << (2 * (level % 7)))) != 0
        b = _bbox(it)
        level_box.append(None if b is None else (b[0], b[1] - 1, b[2], b[3] - 1))
        cap_l = None
        if b is not None and kind != "graspability" and not keep_maps:
            s_max = int(stiffness_q[b[0] : b[1], b[2] : b[3]][it[b[0] : b[1], b[2] : b[3]]].max())
            cap_l = s_max / Q_STIFFNESS
        level_cap.append(cap_l)
    r_px = float(nms_radius_px)
    angles = orientation_angles(K)
    rot = [quantized_rotation(float(a)) for a in angles]

    def orientation(k: int, pool: _Pool, maps: list[MapData] | None) -> None:
        cq, sq = rot[k]
        dn = math.hypot(cq, sq) / 512.0
        R1 = reach * dn + 0.75
        I0, I1, J0, J1 = _lattice_box(y0 - R1, y1 + R1, x0 - R1, x1 + R1, cq, sq, (H, W))
        A0, A1, B0, B1 = _lattice_box(-1.0, H, -1.0, W, cq, sq, (H, W))
        I0, I1, J0, J1 = max(I0, A0), min(I1, A1), max(J0, B0), min(J1, B1)
        nI, nJ = I1 - I0, J1 - J0
        if nI <= 0 or nJ <= 0:
            return
        warped = warp_to_lattice(
            codes, cq, sq, I0 - mg, J0 - mc, nI + 2 * mg, nJ + 2 * mc, outside_code
        )
        planes = (
            [np.ascontiguousarray(warped[..., p]) for p in range(n_planes)] if planar else [warped]
        )
        centre_ok = None  # 0 / 255: the lattice point samples an allowed grasp centre
        if centres is not None:
            centre_ok = cv2.compare(
                cv2.bitwise_and(planes[0][mg : mg + nI, mc : mc + nJ], INS >> 1), 0, cv2.CMP_NE
            )
        if _box_inside(I0, I1, J0, J1, cq, sq, (H, W)):
            inside = None  # every evaluated lattice point samples the image
        else:
            inside = cv2.compare(
                cv2.bitwise_and(planes[0][mg : mg + nI, mc : mc + nJ], INS), 0, cv2.CMP_NE
            )
        scan = None
        if stiffness_q is not None and kind != "graspability":
            scan = warp_to_lattice(
                stiffness_q, cq, sq, I0 - mg, J0 - mc, nI + 2 * mg, nJ + 2 * mc, 0
            )
        block = max(1, int(math.floor(2.0 * r_px / dn)) + 1)

        for level, lv in enumerate(levels):
            if level_box[level] is None:
                continue  # no contact at this height
            if level_cap[level] is not None and level_cap[level] < pool.bound:
                continue  # the stiffness under its contact cannot reach the top-k
            T = lv.templates
            h, g, t = T.half_opening, T.half_width, T.thickness
            area = T.contact_area
            canvas = planes[level // 7]
            cbit, dbit = 1 << (2 * (level % 7)), 1 << (2 * (level % 7) + 1)
            if keep_maps:
                oi, oj, ni, nj = 0, 0, nI, nJ
            else:
                # only lattice points whose contact template can touch this level's contact
                ly0, ly1, lx0, lx1 = level_box[level]
                r1 = T.reach * dn + 0.75
                a0, a1, b0, b1 = _lattice_box(
                    ly0 - r1, ly1 + r1, lx0 - r1, lx1 + r1, cq, sq, (H, W)
                )
                oi, oj = max(a0, I0) - I0, max(b0, J0) - J0
                ni, nj = min(a1, I1) - I0 - oi, min(b1, J1) - J0 - oj
                if ni <= 0 or nj <= 0:
                    continue
            # this level's view: its region (lattice rows I0 + oi.., columns J0 + oj..) plus
            # its own template margins
            rs, cs = mg - g + oi, mc - h - t + oj
            sub = canvas[rs : rs + ni + 2 * g, cs : cs + nj + 2 * (h + t)]
            if sub.dtype == np.uint8:  # 0 / bit: box sums are bit x the counts, in 16 bits
                ct, cc = cv2.bitwise_and(sub, cbit), cv2.bitwise_and(sub, dbit)
                cshift, dshift = 2 * (level % 7), 2 * (level % 7) + 1
            else:  # uint8 0 / 1 images: 16-bit box sums instead of 32-bit ones
                ct, cc = _bit01(sub, cbit), _bit01(sub, dbit)
                cshift = dshift = 0
            At = _box(ct, 2 * h + 1, 2 * g + 1, (-1, -1), area << cshift)[
                g : g + ni, h + t : h + t + nj
            ]
            F = _box(cc, t, 2 * g + 1, (0, g), (t * (2 * g + 1)) << dshift)
            right = F[g : g + ni, 2 * h + t + 1 : 2 * h + t + 1 + nj]
            left = F[g : g + ni, 0:nj]
            # C = enough contact, no finger collision, inside the image (0 / 255, then 0 / 1)
            C8 = cv2.bitwise_and(
                cv2.compare(At, max(1, lv.min_contact_px) << cshift, cv2.CMP_GE),
                cv2.compare(cv2.bitwise_or(right, left), 0, cv2.CMP_EQ),
            )
            if inside is not None:
                C8 = cv2.bitwise_and(C8, inside[oi : oi + ni, oj : oj + nj])
            C = cv2.bitwise_and(C8, 1).view(bool)
            if keep_maps:
                win = (0, ni, 0, nj)
            else:
                win = _bbox(C)
                if win is None:
                    continue
            wi0, wi1, wj0, wj1 = win
            if slip_max_ratio is not None:
                # slippage (§5.2): keep n_c - A_t <= ratio * n_c, i.e. A_t >= need[n_c], on the window
                n_c = (
                    _box(
                        cc[wi0 : wi1 + 2 * g, wj0 : wj1 + 2 * (h + t)],
                        2 * h + 1,
                        2 * g + 1,
                        (-1, -1),
                        area << dshift,
                    )[g : g + wi1 - wi0, h + t : h + t + wj1 - wj0]
                    >> dshift
                )
                C[wi0:wi1, wj0:wj1] &= (At[wi0:wi1, wj0:wj1] >> cshift) >= np.take(
                    slip_need[level], n_c
                )
                if not keep_maps:
                    win = _bbox(C)
                    if win is None:
                        continue
                    wi0, wi1, wj0, wj1 = win
            Cw = C[wi0:wi1, wj0:wj1]
            st_sum = st_cnt = None
            if kind == "graspability":
                # the window in canvas coordinates; the smoothing sees zeros outside the canvas
                G = _smooth_window(
                    Cw, smoothers[level], oi + wi0, oi + wi1, oj + wj0, oj + wj1, nI, nJ
                )
                raw = np.where(Cw, G, G.dtype.type(-1))
            else:
                # I_st = S o I_t (eq 6) on this window plus the contact-template margins
                ssub = scan[rs + wi0 : rs + wi1 + 2 * g, cs + wj0 : cs + wj1 + 2 * (h + t)]
                cts = ct[wi0 : wi1 + 2 * g, wj0 : wj1 + 2 * (h + t)]
                ist = cv2.bitwise_and(ssub, ssub, mask=cts)  # any non-zero mask value
                st_sum = _box(ist, 2 * h + 1, 2 * g + 1, (-1, -1), area * 65535)
                st_sum = st_sum[g : g + wi1 - wi0, h + t : h + t + wj1 - wj0]
                if kind == "g_st":
                    raw = np.where(Cw, st_sum, st_sum.dtype.type(-1))
                if kind == "mean_stiffness" or keep_maps:
                    pos = (ist > 0).view(np.uint8)
                    st_cnt = _box(pos, 2 * h + 1, 2 * g + 1, (-1, -1), area)
                    st_cnt = st_cnt[g : g + wi1 - wi0, h + t : h + t + wj1 - wj0]
                if kind == "mean_stiffness":
                    # the mean on the valid points only (0 where no contact cell has stiffness)
                    raw = np.full(Cw.shape, -1.0)
                    qr = Q_STIFFNESS * st_cnt[Cw].astype(np.float64)
                    raw[Cw] = np.divide(
                        st_sum[Cw].astype(np.float64), qr, out=np.zeros(qr.shape), where=qr > 0
                    )
            if centre_ok is not None:  # scored as without the mask, kept only at allowed centres
                raw[centre_ok[oi + wi0 : oi + wi1, oj + wj0 : oj + wj1] == 0] = -1
            norm = norms[level]
            if keep_maps:
                maps.append(
                    MapData(
                        level,
                        k,
                        I0,
                        J0,
                        np.where(raw >= 0, raw.astype(np.float64) / norm, -1.0),
                        At.astype(np.int64) >> cshift,
                        (left.astype(np.int64) + right) >> dshift,
                        None if st_sum is None else st_sum.astype(np.int64),
                        None if st_cnt is None else st_cnt.astype(np.int64),
                    )
                )
                keep = None
            else:
                if raw.max() / norm < pool.bound:
                    continue  # nothing here can make the top-k
                # bounding the pool only pays off for maps with many valid candidates
                keep = _keep_threshold(raw, top_k, block) if raw.size > _BOUND_MIN_SIZE else None
            pool.add(raw, norm, integer, I0 + oi + wi0, J0 + oj + wj0, level, k, keep)

    if threads == 1 or K == 1:
        pool = _Pool()
        for k in range(K):
            orientation(k, pool, maps)
    else:
        from concurrent.futures import ThreadPoolExecutor

        groups = [list(range(t, K, threads)) for t in range(min(threads, K))]
        pools = [_Pool() for _ in groups]
        part_maps: list[list[MapData] | None] = [[] if keep_maps else None for _ in groups]

        def run_group(g: int) -> None:
            for k in groups[g]:
                orientation(k, pools[g], part_maps[g])

        with ThreadPoolExecutor(len(groups)) as ex:
            list(ex.map(run_group, range(len(groups))))
        pool = _Pool.merge(pools)
        if maps is not None:
            for pm in part_maps:
                maps.extend(pm or [])
            maps.sort(key=lambda m: (m.angle_index, m.level))

    peaks = _greedy_nms(pool, rot, angles, (H, W), top_k, r_px)
    return peaks, maps


def _greedy_nms(pool: _Pool, rot, angles, shape, top_k: int, r_px: float) -> list[Peak]:
    """Greedy NMS: repeatedly take the best remaining candidate (ties: lower level, orientation,
    lattice row, column) and drop every candidate closer than ``r_px`` to it."""
    if not pool.score:
        return []
    score = np.concatenate(pool.score)
    keep = score >= pool.bound
    score = score[keep]
    level = np.concatenate(pool.level)[keep]
    ang = np.concatenate(pool.angle)[keep]
    li = np.concatenate(pool.li)[keep].astype(np.int64)
    lj = np.concatenate(pool.lj)[keep].astype(np.int64)
    cq = np.array([r[0] for r in rot], np.int64)[ang]
    sq = np.array([r[1] for r in rot], np.int64)[ang]
    H, W = shape
    x = (W // 2) + (lj * cq - li * sq) / 512.0 + 2.0**-10
    y = (H // 2) + (lj * sq + li * cq) / 512.0 + 2.0**-10
    alive = np.ones(score.shape, bool)
    r2 = r_px * r_px
    out: list[Peak] = []
    while len(out) < top_k:
        s = np.where(alive, score, -np.inf)
        m = s.max() if s.size else -np.inf
        if m == -np.inf:
            break
        ties = np.flatnonzero(s == m)
        i = (
            int(ties[np.lexsort((lj[ties], li[ties], ang[ties], level[ties]))[0]])
            if ties.size > 1
            else int(ties[0])
        )
        alive[i] = False
        if r_px > 0:
            alive &= (y - y[i]) ** 2 + (x - x[i]) ** 2 >= r2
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
        pool = _Pool()
        for m in self.maps:
            pool.add(m.score, 1.0, False, m.li0, m.lj0, m.level, m.angle_index, None)
        rot = [quantized_rotation(float(a)) for a in self.templates.angles]
        return _greedy_nms(pool, rot, self.templates.angles, self.shape, top_k, nms_radius_px)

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
