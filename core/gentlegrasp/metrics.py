"""Scorer-neutral evaluation metrics of the paper.

- :func:`mean_of_stiffness` (eqs 13-14): the mean ground-truth stiffness over the object pixels of
  the grasp region (the rectangle between the two fingers).
- :func:`deformation_rate` (eq 15): ``(l_c - l_g) / l_c * 100``.

:func:`mean_of_stiffness` is the project's one definition of eqs 13-14: the demo, the benchmarks,
the evaluation harness and the fge scorers' ``info["mean_stiffness"]`` (and so stiffness_fge's
re-ranking) all call it (``gentlegrasp_fge.mean_of_stiffness`` is this function). The grasp region
is the set of image pixels whose centres lie in the rectangle between the open fingers, each
pixel counted once: it depends only on the candidate's geometry, not on how a scorer searched,
so FGE's and the proposed method's grasps are measured alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._validate import check_array
from .types import GraspCandidate

__all__ = ["deformation_rate", "grasp_region_mask", "mean_of_stiffness", "mean_of_stiffness_many"]


def _region_box(
    shape: tuple[int, int], candidate: GraspCandidate, *, px_per_m: float, finger_width: float
) -> tuple[slice, slice, np.ndarray]:
    """The grasp region's bounding box (rows, cols slices) and its mask inside that box."""
    H, W = shape
    ca, sa = math.cos(candidate.angle), math.sin(candidate.angle)
    half_len = candidate.opening * px_per_m / 2.0
    half_w = finger_width * px_per_m / 2.0
    # the rectangle's half extents along the image axes, plus a pixel of margin
    ex = abs(half_len * ca) + abs(half_w * sa) + 1.0
    ey = abs(half_len * sa) + abs(half_w * ca) + 1.0
    r0 = min(max(int(math.floor(candidate.row - ey)), 0), H)
    r1 = min(max(int(math.ceil(candidate.row + ey)) + 1, 0), H)
    c0 = min(max(int(math.floor(candidate.col - ex)), 0), W)
    c1 = min(max(int(math.ceil(candidate.col + ex)) + 1, 0), W)
    # pixel offsets as a row (columns) and a column (rows): broadcasting gives each pixel the
    # same products and sums as full grids would, at the cost of one row and one column
    dx = np.arange(c0, c1)[None, :] - candidate.col
    dy = np.arange(r0, r1)[:, None] - candidate.row
    along = dx * ca + dy * sa
    across = -dx * sa + dy * ca
    mask = (np.abs(along) <= half_len + 1e-9) & (np.abs(across) <= half_w + 1e-9)
    return slice(r0, r1), slice(c0, c1), mask


def grasp_region_mask(
    shape: tuple[int, int], candidate: GraspCandidate, *, px_per_m: float, finger_width: float
) -> np.ndarray:
    """Boolean (H, W) mask of the grasp region: pixel centres inside the rectangle spanned by
    the open fingers (``candidate.opening`` long along the closing direction ``candidate.angle``,
    ``finger_width`` wide across it), centred on ``(candidate.row, candidate.col)``."""
    rs, cs, box = _region_box(shape, candidate, px_per_m=px_per_m, finger_width=finger_width)
    mask = np.zeros(shape, bool)
    mask[rs, cs] = box
    return mask


def mean_of_stiffness(
    candidate: GraspCandidate,
    stiffness_gt: np.ndarray,
    *,
    px_per_m: float,
    finger_width: float,
    contact: np.ndarray | None = None,
) -> float:
    """Paper eqs 13-14: ``sum(s_k) / R`` over the L pixels of the grasp region
    (:func:`grasp_region_mask`) cropped from ``I_st = S o I_t``, where ``R = #{k : s_k > 0}`` is
    the object's part of the region. 0.0 when the region holds no object.

    Args:
        candidate: the grasp (its ``row``, ``col``, ``angle`` and ``opening``).
        stiffness_gt: (H, W) float32 / float64 stiffness in [0, 1], 0 on background (the ground
            truth for the paper's Table 2; a scorer passes its estimated map).
        px_per_m: image scale at the grasp depth (``fx / depth``), pixels per metre.
        finger_width: finger width across the closing direction, metres.
        contact: optional (H, W) bool contact image ``I_t``; without it ``I_st = S`` (right when
            S is 0 off the object, as the paper's evaluation with the segmentation as I_t).
    """
    _check_mean_inputs(stiffness_gt, px_per_m, finger_width, contact)
    return _mean_in_region(
        candidate,
        stiffness_gt,
        px_per_m,
        finger_width,
        None if contact is None else np.asarray(contact, bool),
    )


def mean_of_stiffness_many(
    candidates: Sequence[GraspCandidate],
    stiffness_gt: np.ndarray,
    *,
    px_per_m: float,
    finger_width: float,
    contact: np.ndarray | None = None,
) -> list[float]:
    """:func:`mean_of_stiffness` of several candidates on one map (one image scale and contact
    image): the same values, bit for bit, with the inputs checked once. ``candidates``: any
    objects with ``row``, ``col``, ``angle`` and ``opening``."""
    _check_mean_inputs(stiffness_gt, px_per_m, finger_width, contact)
    c = None if contact is None else np.asarray(contact, bool)
    return [_mean_in_region(k, stiffness_gt, px_per_m, finger_width, c) for k in candidates]


def _check_mean_inputs(stiffness_gt, px_per_m, finger_width, contact) -> None:
    check_array("stiffness_gt", stiffness_gt, shape=(None, None), dtype=(np.float32, np.float64))
    if not (math.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"px_per_m: expected a positive image scale (pixels / m), got {px_per_m}")
    if not (math.isfinite(finger_width) and finger_width > 0):
        raise ValueError(f"finger_width: expected > 0 m, got {finger_width}")
    if contact is not None and np.shape(contact) != stiffness_gt.shape:
        raise ValueError(
            f"contact: expected shape {stiffness_gt.shape} (the stiffness map's), "
            f"got {np.shape(contact)}"
        )


def _mean_in_region(candidate, stiffness_gt, px_per_m, finger_width, contact) -> float:
    """Eqs 13-14 for one candidate on checked inputs (``contact``: bool or None)."""
    # only the region's bounding box is looked at (the same pixels as grasp_region_mask)
    rs, cs, region = _region_box(
        stiffness_gt.shape, candidate, px_per_m=px_per_m, finger_width=finger_width
    )
    if contact is not None:
        region = region & contact[rs, cs]
    s = stiffness_gt[rs, cs][region].astype(np.float64)
    R = int(np.count_nonzero(s > 0))
    return float(s.sum() / R) if R else 0.0


def deformation_rate(l_c: float, l_g: float) -> float:
    """Paper eq 15, percent: ``(l_c - l_g) / l_c * 100``; ``l_c`` must be positive."""
    if not l_c > 0:
        raise ValueError(f"deformation_rate: l_c must be > 0 m, got {l_c}")
    return (l_c - l_g) / l_c * 100.0
