"""Contact / collision images from depth, and the choice of grasp heights."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from gentlegrasp.preprocess import kth_smallest

__all__ = [
    "auto_tip_depth",
    "check_depth",
    "clutter_levels",
    "clutter_tip_depths",
    "contact_collision_images",
    "support_depth",
]


def check_depth(depth: object, *, name: str = "depth") -> np.ndarray:
    """Validate an (H, W) float depth map in metres (NaN = missing); returns it as float32.

    Raises ``ValueError`` for a wrong shape or dtype, inf, negative values, or no finite pixel.
    """
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.size == 0:
        got = f"shape {depth.shape}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise ValueError(f"{name}: expected an (H, W) float depth map in metres, got {got}")
    if depth.dtype.kind != "f":
        raise ValueError(
            f"{name}: expected float depth in metres (NaN = missing), got dtype {depth.dtype}"
        )
    d = depth.astype(np.float32, copy=False)
    flat = d.ravel()
    lo, hi = float(np.fmin.reduce(flat)), float(np.fmax.reduce(flat))  # NaN-ignoring
    if math.isinf(lo) or math.isinf(hi):
        raise ValueError(f"{name}: contains inf; mark missing pixels with NaN")
    if math.isnan(lo):
        raise ValueError(f"{name}: no valid pixel (all NaN): nothing to grasp from")
    if lo < 0:
        raise ValueError(f"{name}: depth must be >= 0 m, got minimum {lo:.4g}")
    return d


def contact_collision_images(
    depth: np.ndarray,
    tip_depth: float,
    *,
    grasp_depth: float,
    missing: Literal["collision", "free"] = "collision",
) -> tuple[np.ndarray, np.ndarray]:
    """Contact image I_t and collision image I_c at one grasp height (Domae et al.'s FGE).

    Args:
        depth: (H, W) float depth along the optical axis, metres; NaN = missing.
        tip_depth: camera depth of the fingertip level, metres.
        grasp_depth: how far the finger pads reach above the tips, metres (GripperSpec.grasp_depth).
        missing: what a NaN pixel is in I_c: ``"collision"`` (unknown space may hold an obstacle;
            the default) or ``"free"``. A NaN pixel is never contact.

    Returns:
        ``(I_t, I_c)``, (H, W) bool: ``I_c = depth < tip_depth`` (the surface is above the
        fingertip level, so a finger there collides) and ``I_t = depth < tip_depth - grasp_depth``
        (above tip level plus grasp depth: the pads touch it over their full depth). ``I_t`` is a
        subset of ``I_c``.
    """
    d = check_depth(depth)
    if not (math.isfinite(tip_depth) and tip_depth > 0):
        raise ValueError(f"tip_depth: expected a positive depth in metres, got {tip_depth}")
    if not grasp_depth > 0:
        raise ValueError(f"grasp_depth: expected > 0 m, got {grasp_depth}")
    if missing not in ("collision", "free"):
        raise ValueError(f"missing: expected 'collision' or 'free', got {missing!r}")
    nan = np.isnan(d) if missing == "collision" else None
    return _threshold(d, tip_depth - grasp_depth, tip_depth, nan)


def _threshold(d: np.ndarray, contact_level: float, tip_depth: float, nan: np.ndarray | None):
    """The thresholds of :func:`contact_collision_images` on validated float32 depth: contact
    above ``contact_level``, collision above ``tip_depth`` (and, with ``nan``, missing depth)."""
    contact = d < np.float32(contact_level)
    collision = d < np.float32(tip_depth)
    if nan is not None:
        collision |= nan
    return contact, collision


def support_depth(depth: np.ndarray, percentile: float = 99.0) -> float:
    """Depth (m) of the support surface (table or bin floor): a high percentile of the finite depth.

    Assumes a roughly top-down camera, for which the support is the farthest large surface.
    """
    n = int(np.count_nonzero(np.isfinite(depth)))
    if n == 0:
        raise ValueError("depth: no valid pixel (all NaN)")
    idx = min(n - 1, max(0, int(math.ceil(percentile / 100.0 * n)) - 1))
    # the finite value of rank idx: NaN ranks after every number (np.partition's order), so
    # without an infinity it is the value of rank idx of the whole depth, as it is (no copy of
    # the finite pixels; kth_smallest does not write)
    whole = n == depth.size or not np.isinf(depth).any()
    values = depth.ravel() if whole else depth[np.isfinite(depth)]
    return float(kth_smallest(values, idx))


def _top_depth(depth: np.ndarray, mask: np.ndarray | None) -> float | None:
    vals = depth if mask is None else depth[mask]
    if vals.size == 0:
        return None
    top = np.nanmin(vals) if np.isfinite(vals).any() else math.nan
    return float(top) if math.isfinite(top) else None


def auto_tip_depth(
    depth: np.ndarray,
    *,
    grasp_depth: float,
    height_below_top: float = 0.02,
    support_percentile: float | None = 99.0,
    support_clearance: float = 0.005,
    mask: np.ndarray | None = None,
    support: float | None = None,
) -> float | None:
    """Fingertip depth (m) for a single item (paper §5.1 sets it by hand; this chooses it).

    The contact level is ``height_below_top`` below the highest point (``min(depth)``, over
    ``mask`` when given) and the fingertips ``grasp_depth`` below that; the fingertips are then
    raised, if needed, to stay ``support_clearance`` above the support (:func:`support_depth`).
    Returns None when nothing rises above the contact level (an empty scene). ``support``
    (m) skips the percentile computation when the caller already has it.
    """
    top = _top_depth(depth, mask)
    if top is None:
        return None
    tip = top + height_below_top + grasp_depth
    if support_percentile is not None:
        if support is None:
            support = support_depth(depth, support_percentile)
        tip = min(tip, support - support_clearance)
    if tip - grasp_depth <= top:  # contact level at or above the highest point: no contact
        return None
    return float(tip)


def clutter_levels(
    depth: np.ndarray,
    *,
    grasp_depth: float,
    step: float = 0.010,
    levels: int = 6,
    min_area_px: Callable[[float], float],
    support_percentile: float | None = 99.0,
    support_clearance: float = 0.005,
    support: float | None = None,
    labels: np.ndarray | None = None,
    contact_margin: float = 0.0,
) -> list[tuple[float, float]]:
    """``(tip_depth, contact_level)`` pairs (m, camera depth) of the clutter-mode height search
    (paper §5.2).

    Contact levels ``top + k * step`` (k = 1, 2, ...) are tried from the highest point down; the
    first level at which one item's region of the contact image reaches ``min_area_px(tip_depth)``
    pixels starts the search, which takes that level and the next ``levels - 1`` lower ones.
    Levels whose fingertips would come closer than ``support_clearance`` to the support are
    dropped. Empty list: no item found.

    An item's region is an 8-connected component of the contact image or, with ``labels``
    ((H, W) int item labels, 0 = background such as a bin), the contact pixels of one label; then
    only labelled pixels count and the highest point is the highest item point.

    ``contact_margin`` (m) puts the fingertips that far below the pads' lower edge at the contact
    level (``tip = contact_level + grasp_depth + contact_margin``, clamped to the support
    clearance), so that on a sloping face -- a lying bottle, a tilted box -- the pads close at
    the item's widest section instead of wedging it from above; the contact image of a level
    stays ``depth < contact_level`` and the collision image ``depth < tip``. 0 is the paper's
    search (the pads' upper edge at the contact level).
    """
    import cv2

    mask = None if labels is None else labels > 0
    top = _top_depth(depth, mask)
    if top is None:
        return []
    floor = math.inf
    if support_percentile is not None:
        if support is None:
            support = support_depth(depth, support_percentile)
        floor = support - support_clearance
    deepest = float(np.nanmax(depth))
    k = 1
    while True:
        contact_level = top + k * step
        tip = contact_level + grasp_depth
        if tip > floor or contact_level > deepest + step:
            return []
        need = float(min_area_px(tip))
        It = depth < np.float32(contact_level)
        if mask is not None:
            It &= mask
        if It.sum() >= need:
            if labels is not None:
                if np.bincount(labels[It].astype(np.int64)).max() >= need:
                    break
            else:
                n, _, stats, _ = cv2.connectedComponentsWithStats(It.view(np.uint8), connectivity=8)
                if n > 1 and stats[1:, cv2.CC_STAT_AREA].max() >= need:
                    break
        k += 1
    out: list[tuple[float, float]] = []
    for i in range(levels):
        contact_level = top + (k + i) * step
        if contact_level + grasp_depth > floor:
            break
        tip = min(contact_level + grasp_depth + contact_margin, floor)
        out.append((float(tip), float(contact_level)))
    return out


def clutter_tip_depths(depth: np.ndarray, **kwargs: Any) -> list[float]:
    """Fingertip depths (m) of the clutter-mode height search: the tips of
    :func:`clutter_levels` (same keyword arguments)."""
    return [t for t, _ in clutter_levels(depth, **kwargs)]
