"""Ground-truth stiffness images, computed the same way for every backend.

Each item pixel is back-projected with its depth to a world point, moved into the item's frame
and looked up in the item's analytic stiffness field, so the map is per surface point (a cap is
hard, the wall next to it soft) and does not depend on the simulator's renderer.
"""

from __future__ import annotations

import numpy as np

from .._validate import check_array, check_pose
from ..types import CameraIntrinsics, ItemPose
from .camera import backproject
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
    labels = np.unique(segmentation)
    labels = labels[(labels > 0)]
    if labels.size and labels.max() > len(items):
        raise ValueError(
            f"segmentation: label {int(labels.max())} but only {len(items)} items given"
        )
    P = backproject(depth, intrinsics)
    for lab in labels:
        mask = (segmentation == lab) & np.isfinite(depth)
        if not mask.any():
            continue
        it = items[int(lab) - 1]
        T_item_cam = invert(it.pose) @ np.asarray(T_world_cam, dtype=np.float64)
        pc = P[mask]
        pl = pc @ T_item_cam[:3, :3].T + T_item_cam[:3, 3]
        out[mask] = get_item(it.name).stiffness_at(pl).astype(np.float32)
    return out
