"""The ground-truth stiffness image's speed-ups give the very same numbers as the formulations
they replaced: a box's hardness (three distances sorted per point, no argsort) and the
grouping of item pixels by label (one pass, not one mask per label)."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.types import ItemPose
from gentlegrasp.world import sr305_intrinsics, stiffness_image
from gentlegrasp.world.catalog import BoxShape, get_item
from gentlegrasp.world.transforms import invert


def _reference_box_hardness(shape: BoxShape, p: np.ndarray) -> np.ndarray:
    """BoxShape.hardness as first written: the distances sorted by a stable argsort."""
    h = np.asarray(shape.size) / 2
    q = p - np.array([0.0, 0.0, h[2]])
    u = np.clip(h - np.abs(q), 0, None)
    order = np.argsort(u, axis=1, kind="stable")
    us = np.take_along_axis(u, order, axis=1)
    base = np.where(order[:, 0] == 2, shape.top, shape.face)
    d_edge, d_corner = us[:, 1], np.hypot(us[:, 1], us[:, 2])
    H = np.maximum(base, base + (shape.edge - base) * np.exp(-d_edge / shape.falloff))
    return np.maximum(H, base + (shape.corner - base) * np.exp(-d_corner / shape.falloff))


def test_box_hardness_equals_the_sorted_formulation_with_ties():
    """Points inside, on faces, edges and corners and outside (distances clipped to 0: ties of
    two or three axes), and exact ties of equal distances inside a cube."""
    rng = np.random.default_rng(0)
    for shape in (BoxShape((0.1, 0.06, 0.2)), BoxShape((0.08, 0.08, 0.08))):
        h = np.asarray(shape.size) / 2
        inside = rng.uniform(-h, h, (4000, 3)) + [0, 0, h[2]]
        outside = rng.uniform(-1.5 * h, 1.5 * h, (4000, 3)) + [0, 0, h[2]]
        grid = np.stack(np.meshgrid(*[np.linspace(-x, x, 9) for x in h]), -1).reshape(-1, 3)
        pts = np.concatenate([inside, outside, grid + [0, 0, h[2]]])
        ref = _reference_box_hardness(shape, pts)
        assert np.array_equal(shape.hardness(pts), ref)


def _reference_stiffness(depth, seg, K, T_world_cam, items) -> np.ndarray:
    """One mask and np.nonzero per label, points back-projected as camera.backproject does."""
    out = np.zeros(seg.shape, np.float32)
    for lab in sorted(set(np.unique(seg).tolist()) - {0}):
        rows, cols = np.nonzero((seg == lab) & np.isfinite(depth))
        if not rows.size:
            continue
        it = items[lab - 1]
        T = invert(it.pose) @ T_world_cam
        z = depth[rows, cols].astype(np.float64)
        x = (cols.astype(np.float64) - K.cx) / K.fx * z
        y = (rows.astype(np.float64) - K.cy) / K.fy * z
        pl = np.stack([x, y, z], -1) @ T[:3, :3].T + T[:3, 3]
        out[rows, cols] = get_item(it.name).stiffness_at(pl).astype(np.float32)
    return out


@pytest.mark.parametrize("dtype", [np.uint8, np.int32, np.uint16, np.int64])
def test_stiffness_image_equals_the_per_label_formulation(dtype):
    """Blobs of five items (labels 1, 2, 4, 5; label 3 absent) over a camera 0.5 m above,
    some item pixels without depth, in several label dtypes: the same float32 bits."""
    K = sr305_intrinsics(96, 80)
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0 : K.height, 0 : K.width]
    seg = np.zeros((K.height, K.width), dtype)
    for lab, (cy, cx, r) in zip(
        (1, 2, 4, 5), ((20, 20, 14), (40, 60, 18), (65, 25, 12), (60, 80, 9)), strict=True
    ):
        seg[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = lab
    depth = (0.45 + 0.04 * rng.random((K.height, K.width))).astype(np.float32)
    depth[rng.random(depth.shape) < 0.05] = np.nan
    T_cam = np.eye(4)
    T_cam[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    T_cam[2, 3] = 0.5
    names = ("tissue_box", "water_bottle", "tea_box", "milk_jug", "cookie_tin")
    items = []
    for k, n in enumerate(names):
        T = np.eye(4)
        T[:3, 3] = (0.02 * k - 0.04, 0.01 * k, 0.0)
        items.append(ItemPose(n, T))
    got = stiffness_image(depth, seg, K, T_cam, items)
    ref = _reference_stiffness(depth, seg.astype(np.int64), K, T_cam, items)
    assert (ref > 0).sum() > 1000 and len(np.unique(ref)) > 3  # a real test: many tones
    assert np.array_equal(got.view(np.uint32), ref.view(np.uint32))
