"""Sim-to-real robustness without hardware (issue 15 item 4).

The shipped checkpoint was trained on 256 x 256 SR305 renders from 0.5 m straight above the
table. Here the project's own simulator renders another camera: 0.65 m high, tilted 15 deg,
424 x 240 with 15 % longer focal lengths; the frames are saved to files (16-bit PNG mm and .npy
metres), replayed by the ``files`` sensor in a perception-only pipeline, and item pixels must get
stiffness while the background stays near 0. With the old level-support rule (a depth
percentile) the tilted table reads as up to 0.5 stiffness.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from gentlegrasp.config import validate_config
from gentlegrasp.default_plugins.sensors import SR305Config, SR305Sensor
from gentlegrasp.depthio import write_depth_png
from gentlegrasp.pipeline import Pipeline
from gentlegrasp.preprocess import fit_support_plane, height_emphasis, support_depth
from gentlegrasp.types import CameraIntrinsics, SceneSpec

HEIGHT, TILT_DEG, SIZE, FSCALE = 0.65, 15.0, (424, 240), 1.15


def _tilted(T: np.ndarray, height: float, deg: float) -> np.ndarray:
    """``T`` turned by ``deg`` about its own x axis, around the table point ``height`` metres
    along the optical axis (the view stays on the workspace)."""
    a = np.radians(deg)
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    p = T[:3, 3] + T[:3, 2] * height
    out = np.eye(4)
    out[:3, :3] = T[:3, :3] @ Rx
    out[:3, 3] = p + (T[:3, :3] @ Rx @ T[:3, :3].T) @ (T[:3, 3] - p)
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

    d = tmp_path_factory.mktemp("sim2real")
    W, H = SIZE
    sensor = SR305Sensor(SR305Config(width=W, height=H, seed=3))
    K0 = sensor.intrinsics
    sensor.intrinsics = CameraIntrinsics(W, H, K0.fx * FSCALE, K0.fy * FSCALE, K0.cx, K0.cy)
    (d / "K.json").write_text(json.dumps(sensor.intrinsics.to_dict()))
    segs = []
    with PyBulletBackend(PyBulletConfig(observation_height=HEIGHT)) as be:
        for i, (item, seed) in enumerate([("snack_box", 1), ("lotion_bottle", 2)]):
            be.reset(SceneSpec(mode="table", items=(item,), seed=seed))
            f = sensor.capture(be, _tilted(be.observation_pose(), HEIGHT, TILT_DEG))
            if i == 0:
                write_depth_png(d / "depth_000.png", f.depth)
            else:
                np.save(d / "depth_001.npy", f.depth)
            segs.append(f.segmentation > 0)
    return d, segs


def test_shipped_checkpoint_on_another_camera(recording):
    d, segs = recording
    cfg = validate_config(
        {
            "backend": {"type": "none"},
            "sensor": {"type": "files", "depth": f"{d}/depth_*", "intrinsics": f"{d}/K.json"},
            "estimator": {"type": "pix2stiffness"},
            "scorer": {"type": "stiffness_fge"},
            "execute": {"enabled": False},
        }
    )
    with Pipeline.from_config(cfg) as pipe:
        assert pipe.num_frames == 2
        for seg in segs:
            r = pipe.run()
            S = r.stiffness.values
            assert S.shape == (SIZE[1], SIZE[0])
            assert seg.sum() > 1000  # the item is in view
            ring = cv2.dilate(seg.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
            assert np.median(S[seg]) > 0.15 and (S[seg] > 0.05).mean() > 0.9
            assert np.percentile(S[~ring], 99) < 0.05, np.percentile(S[~ring], 99)
            best = r.candidates[0]
            assert seg[best.row, best.col]  # the chosen grasp is on the item


def _tilted_plane_scene(H: int = 120, W: int = 160) -> tuple[np.ndarray, np.ndarray]:
    """Ray-traced by hand: a table plane tilted 20 deg about the camera x axis, 0.6 m away on
    the optical axis, and a 50 mm tall block on it. Returns (depth m, true height above plane m)."""
    fx = fy = 150.0
    cx, cy = (W - 1) / 2, (H - 1) / 2
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    a = np.radians(20.0)
    n = np.array([0.0, -np.sin(a), -np.cos(a)])  # table normal towards the camera
    p0 = np.array([0.0, 0.0, 0.6])
    t_table = (p0 @ n) / (rays @ n)
    depth = t_table.copy()
    height = np.zeros_like(depth)
    # the block's top: a plane 50 mm closer along the normal, over a patch of the image
    t_top = ((p0 + 0.05 * n) @ n) / (rays @ n)
    block = (np.abs(u - cx) < 20) & (np.abs(v - cy) < 15)
    depth[block] = t_top[block]
    height[block] = 0.05
    return depth.astype(np.float32), height


def test_plane_fit_recovers_a_tilted_table():
    depth, height = _tilted_plane_scene()
    rng = np.random.default_rng(0)
    noisy = (depth + rng.normal(0, 0.001, depth.shape)).astype(np.float32)
    noisy[rng.random(depth.shape) < 0.02] = np.nan
    base = support_depth(noisy, fit_support_plane(noisy))
    table = height == 0
    assert np.abs(base - depth)[table].max() < 0.003  # the table, not the block
    e = height_emphasis(noisy, range_m=0.3)
    # depth-axis heights: the block reads 50 mm / cos(20 deg) along the ray at most
    assert np.median(e[~table]) == pytest.approx(0.05 / 0.3, abs=0.02)
    assert np.percentile(e[table & np.isfinite(noisy)], 95) < 0.02
    # the old rule (a level support) turns the tilted table into a ramp of fake heights
    old = height_emphasis(noisy, range_m=0.3, support="percentile")
    assert np.percentile(old[table], 95) > 0.3


def test_inpainting_of_scattered_holes_is_exact_on_a_plane():
    """SR305-like scattered holes take the holes-only path; Oliveira's kernel is symmetric with
    weights summing to 1, so a linear ramp is its fixed point and must come back (to float32
    precision) inside single pixels and small clusters; at the image border (repeated pixels) a
    constant image must."""
    from gentlegrasp.preprocess import inpaint_depth

    H, W = 60, 80
    v, u = np.mgrid[0:H, 0:W]
    ramp = (0.5 + 0.001 * u + 0.0005 * v).astype(np.float32)
    rng = np.random.default_rng(1)
    holes = rng.random((H, W)) < 0.03
    holes[20:23, 30:33] = True  # a 3 x 3 cluster
    holes[0, :] = holes[-1, :] = False  # the border stays valid here
    holes[:, 0] = holes[:, -1] = False
    d = ramp.copy()
    d[holes] = np.nan
    out = inpaint_depth(d, iterations=300)
    assert np.array_equal(out[~holes], ramp[~holes])
    assert np.abs(out - ramp).max() < 1e-5
    flat = np.full((H, W), 0.7, np.float32)
    flat[0, :5] = flat[-1, -3:] = flat[7, 0] = np.nan
    assert np.abs(inpaint_depth(flat) - 0.7).max() < 1e-6


def test_holes_only_diffusion_matches_the_papers_filter():
    """The holes-only path against Oliveira's filter written out here (a = 0.073235,
    b = 0.176765, zero centre, repeated border), a few passes from the same seed."""
    from gentlegrasp.preprocess import _diffuse_sparse

    a, b = 0.073235, 0.176765
    kernel = np.array([[a, b, a], [b, 0, b], [a, b, a]], np.float32)
    rng = np.random.default_rng(2)
    img = rng.random((30, 40)).astype(np.float32)
    holes = rng.random((30, 40)) < 0.05
    holes[0, 3] = holes[29, 39] = True  # border holes too
    ref = img.copy()
    for _ in range(4):
        blurred = cv2.filter2D(ref, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        ref[holes] = blurred[holes]
    got = img.copy()
    _diffuse_sparse(got, *np.nonzero(holes), 4)
    np.testing.assert_allclose(got, ref, atol=1e-6)


def test_scattered_holes_converge_to_the_papers_filter_fixed_point():
    """The holes-only path (lone holes: one pass from their valid neighbours; touching holes:
    seeded, then iterated) reaches the fixed point of Oliveira's filter iterated over every hole
    from a constant seed, written out here with cv2.filter2D."""
    from gentlegrasp.preprocess import inpaint_depth

    a, b = 0.073235, 0.176765
    kernel = np.array([[a, b, a], [b, 0, b], [a, b, a]], np.float32)
    rng = np.random.default_rng(5)
    img = (0.5 + 0.1 * rng.random((40, 50))).astype(np.float32)
    holes = rng.random((40, 50)) < 0.06  # lone holes and touching pairs
    holes[10:13, 20:24] = True  # a cluster
    holes[0, 0:2] = holes[39, 49] = True  # at the border
    assert holes.sum() * 9 < holes.size
    d = img.copy()
    d[holes] = np.nan
    ref = np.where(holes, np.float32(0.5), img)
    for _ in range(3000):
        blurred = cv2.filter2D(ref, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        ref[holes] = blurred[holes]
    out = inpaint_depth(d, iterations=3000)
    assert np.array_equal(out[~holes], img[~holes])
    assert np.abs(out - ref).max() < 2e-6
