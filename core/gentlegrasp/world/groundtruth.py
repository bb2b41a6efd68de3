"""Ground-truth stiffness images, computed the same way for every backend.

Each item pixel is back-projected with its depth to a world point, moved into the item's frame
and looked up in the item's analytic stiffness field, so the map is per surface point (a cap is
hard, the wall next to it soft) and does not depend on the simulator's renderer.
"""

from __future__ import annotations

import numpy as np

from .._validate import check_array, check_pose
from ..types import CameraIntrinsics, ItemPose
from .catalog import get_item
from .transforms import invert

__all__ = ["stiffness_image"]


def stiffness_image(
    depth: np.ndarray,
    segmentation: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_cam: np.ndarray,
    items: list[ItemPose] | tuple[ItemPose, ...],
) -> np.ndarray:
    """Per-pixel stiffness score of the surface point seen.

    Args:
        depth: (H, W) float32/64 ideal depth (m, along the optical axis); NaN = nothing.
        segmentation: (H, W) integer labels; 0 = background, ``i + 1`` = ``items[i]``.
        intrinsics: camera intrinsics (H, W must match).
        T_world_cam: (4, 4) camera pose in the world (OpenCV camera axes).
        items: the scene's items with their world poses, in label order.

    Returns:
        (H, W) float32 scores quantised to 0.1 .. 1.0 on items, 0 on background (and on item
        pixels without a finite depth).
    """
    H, W = intrinsics.height, intrinsics.width
    check_array("depth", depth, shape=(H, W), dtype=(np.float32, np.float64))
    if not isinstance(segmentation, np.ndarray) or segmentation.shape != (H, W):
        raise ValueError(
            f"segmentation: expected shape ({H}, {W}), got {getattr(segmentation, 'shape', None)}"
        )
    check_pose("T_world_cam", np.asarray(T_world_cam, dtype=np.float64))
    out = np.zeros((H, W), np.float32)
    labels = _labels(segmentation)
    if labels.size and labels.max() > len(items):
        raise ValueError(
            f"segmentation: label {int(labels.max())} but only {len(items)} items given"
        )
    if not labels.size:
        return out
    # the item pixels with a finite depth, grouped by label in one pass (a stable sort keeps
    # each label's pixels in row-major order, as np.nonzero of its mask lists them)
    seg = segmentation.ravel()
    flat = np.flatnonzero((seg > 0) & np.isfinite(depth).ravel())
    by_label = flat[np.argsort(seg[flat], kind="stable")]
    bounds = np.searchsorted(seg[by_label], labels, side="left")
    ends = np.searchsorted(seg[by_label], labels, side="right")
    out_flat = out.reshape(-1)
    z_flat = depth.reshape(-1)
    for lab, lo, hi in zip(labels, bounds, ends, strict=True):
        if hi == lo:
            continue
        idx = by_label[lo:hi]
        rows, cols = np.divmod(idx, W)
        it = items[int(lab) - 1]
        T_item_cam = invert(it.pose) @ np.asarray(T_world_cam, dtype=np.float64)
        pc = _backproject_pixels(z_flat[idx], rows, cols, intrinsics)
        pl = pc @ T_item_cam[:3, :3].T + T_item_cam[:3, 3]
        out_flat[idx] = get_item(it.name).stiffness_at(pl).astype(np.float32)
    return out


def _labels(segmentation: np.ndarray) -> np.ndarray:
    """The item labels (> 0) in ``segmentation``, ascending (``np.unique``, by counting where
    the labels are small non-negative integers)."""
    if segmentation.dtype.kind in "iu" and segmentation.size:
        lo, hi = int(segmentation.min()), int(segmentation.max())
        if lo >= 0 and hi < 1 << 16:
            present = np.flatnonzero(np.bincount(segmentation.ravel(), minlength=1))
            return present[present > 0].astype(segmentation.dtype)
    labels = np.unique(segmentation)
    return labels[labels > 0]


def _backproject_pixels(
    z: np.ndarray, rows: np.ndarray, cols: np.ndarray, intrinsics: CameraIntrinsics
) -> np.ndarray:
    """Camera-frame points (N, 3) float64 of pixels (rows, cols) with depths ``z`` (N,) m: the
    rows of :func:`~gentlegrasp.world.camera.backproject` for these pixels, computed alike."""
    z = z.astype(np.float64)
    x = (cols.astype(np.float64) - intrinsics.cx) / intrinsics.fx * z
    y = (rows.astype(np.float64) - intrinsics.cy) / intrinsics.fy * z
    return np.stack([x, y, z], axis=-1)
