"""Drop poses, scene files and per-pixel ground-truth stiffness."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gentlegrasp.types import CameraIntrinsics, ItemPose, SceneSpec, SceneState
from gentlegrasp.world import (
    BIN,
    get_item,
    item_names,
    load_scene,
    make_pose,
    observation_camera_pose,
    resolve_items,
    sample_drop_poses,
    save_scene,
    stiffness_image,
)
from gentlegrasp.world.transforms import random_rotation


def test_drop_poses_are_seeded():
    spec = SceneSpec(mode="bin", split="train", num_items=5, seed=11)
    a = sample_drop_poses(spec)
    b = sample_drop_poses(spec)
    c = sample_drop_poses(SceneSpec(mode="bin", split="train", num_items=5, seed=12))
    assert [p.name for p in a] == [p.name for p in b]
    for p, q in zip(a, b, strict=True):
        np.testing.assert_array_equal(p.pose, q.pose)
    assert any(not np.allclose(p.pose, q.pose) for p, q in zip(a, c, strict=True))


def test_bin_poses_start_above_the_bin_and_apart():
    spec = SceneSpec(mode="bin", split="unknown", num_items=6, seed=3)
    poses = sample_drop_poses(spec)
    assert set(p.name for p in poses) <= set(item_names("unknown"))
    z_prev = 0.0
    for p in poses:
        V = get_item(p.name).mesh().vertices @ p.pose[:3, :3].T + p.pose[:3, 3]
        assert V[:, 2].min() > BIN.height + 0.01
        assert V[:, 2].min() >= z_prev  # stacked, not overlapping
        z_prev = V[:, 2].max()
        assert abs(V[:, 0]).max() <= BIN.inner[0] / 2 + 1e-6 or abs(V[:, 0].mean()) < 0.02
        assert abs((V.max(0) + V.min(0))[1] / 2) <= BIN.inner[1] / 2


def test_table_poses_rest_on_the_table():
    for seed in range(8):
        poses = sample_drop_poses(SceneSpec(mode="table", split="train", num_items=1, seed=seed))
        (p,) = poses
        it = get_item(p.name)
        V = it.mesh().vertices @ p.pose[:3, :3].T + p.pose[:3, 3]
        assert V[:, 2].min() == pytest.approx(0.001, abs=1e-9)
        widths = [
            np.ptp(V[:, :2] @ [math.cos(a), math.sin(a)]) for a in np.linspace(0, math.pi, 180)
        ]
        assert min(widths) <= 0.13  # top-down graspable in some closing direction
        assert np.linalg.norm((V.max(0) + V.min(0))[:2] / 2) < 0.05
    # several items on the table do not overlap (footprint circles apart)
    poses = sample_drop_poses(
        SceneSpec(mode="table", items=("tea_box", "water_bottle", "soap_box"), seed=1)
    )
    cs = [p.pose[:3, 3][:2] for p in poses]
    assert min(np.linalg.norm(a - b) for i, a in enumerate(cs) for b in cs[i + 1 :]) > 0.05


def test_resolve_items():
    rng = np.random.default_rng(0)
    names = resolve_items(SceneSpec(split="unknown", num_items=7, seed=0), rng)
    assert sorted(names) == sorted(item_names("unknown"))  # without replacement
    assert len(resolve_items(SceneSpec(split="unknown", num_items=12), rng)) == 12
    with pytest.raises(ValueError, match="did you mean 'tea_box'"):
        resolve_items(SceneSpec(items=("tee_box",)), rng)


def test_scene_save_load_round_trip(tmp_path):
    poses = sample_drop_poses(SceneSpec(mode="table", items=("tea_box",), seed=2))
    st = SceneState(mode="table", items=tuple(poses), seed=2, backend="test")
    save_scene(st, tmp_path / "s.json")
    back = load_scene(tmp_path / "s.json")
    assert back.mode == "table" and back.items[0].name == "tea_box"
    np.testing.assert_array_equal(back.items[0].pose, poses[0].pose)
    d = json.loads((tmp_path / "s.json").read_text())
    d["items"][0]["name"] = "tea_boks"
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="did you mean 'tea_box'"):
        load_scene(tmp_path / "bad.json")
    (tmp_path / "corrupt.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt"):
        load_scene(tmp_path / "corrupt.json")
    with pytest.raises(ValueError, match="not found"):
        load_scene(tmp_path / "missing.json")


def test_observation_pose_looks_down():
    T = observation_camera_pose()
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1])
    assert T[2, 3] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="0.2-1.5 m"):
        observation_camera_pose(height=2.0)


def _raycast_box_top(K, T_world_cam, T_world_item, size):
    """Depth and labels of the top face of an axis-aligned (in its frame) box, by exact
    ray-plane intersection (independent of the ground-truth code)."""
    sx, sy, sz = size
    T_item_cam = np.linalg.inv(T_world_item) @ T_world_cam
    H, W = K.height, K.width
    depth = np.full((H, W), np.nan, np.float32)
    seg = np.zeros((H, W), np.int32)
    pts = np.zeros((H, W, 3))
    o = T_item_cam[:3, 3]
    for v in range(H):
        for u in range(W):
            d_cam = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
            d = T_item_cam[:3, :3] @ d_cam
            if abs(d[2]) < 1e-9:
                continue
            t = (sz - o[2]) / d[2]
            p = o + t * d
            if t > 0 and abs(p[0]) <= sx / 2 and abs(p[1]) <= sy / 2:
                depth[v, u] = t  # d_cam has z = 1, so t is the depth
                seg[v, u] = 1
                pts[v, u] = p
    return depth, seg, pts


def test_ground_truth_stiffness_per_surface_point():
    K = CameraIntrinsics.from_fov(48, 36, 69, 54)
    T_cam = observation_camera_pose(height=0.45)
    item = get_item("tissue_box")
    R = np.array([[math.cos(0.4), -math.sin(0.4), 0], [math.sin(0.4), math.cos(0.4), 0], [0, 0, 1]])
    T_item = make_pose(R, (0.01, -0.02, 0.0))
    depth, seg, pts = _raycast_box_top(K, T_cam, T_item, item.shape.size)
    assert seg.sum() > 100
    S = stiffness_image(depth, seg, K, T_cam, [ItemPose("tissue_box", T_item)])
    assert S.dtype == np.float32
    assert np.all(S[seg == 0] == 0)
    expected = item.stiffness_at(pts[seg == 1])
    np.testing.assert_allclose(S[seg == 1], expected, atol=1e-6)
    # not one constant per item: face centre soft, rim hard
    assert S[seg == 1].min() <= 0.3 and S[seg == 1].max() >= 0.7
    # invariance: moving camera and item together gives the same image
    M = make_pose(random_rotation(np.random.default_rng(5)), (0.3, -0.2, 0.1))
    S2 = stiffness_image(depth, seg, K, M @ T_cam, [ItemPose("tissue_box", M @ T_item)])
    np.testing.assert_allclose(S2, S, atol=1e-6)


def test_ground_truth_bad_inputs():
    K = CameraIntrinsics.from_fov(8, 6, 69, 54)
    d = np.full((6, 8), 0.5, np.float32)
    seg = np.full((6, 8), 2, np.int32)
    with pytest.raises(ValueError, match="only 1 items"):
        stiffness_image(d, seg, K, observation_camera_pose(), [ItemPose("tea_box", np.eye(4))])
    with pytest.raises(ValueError, match="expected shape"):
        stiffness_image(d[:3], seg, K, observation_camera_pose(), [])


def test_item_in_bin_and_redrop():
    from gentlegrasp.world import item_in_bin, sample_redrop_pose

    inside = make_pose(t=(0.0, 0.0, BIN.floor_z))
    assert item_in_bin("tea_box", inside)
    assert not item_in_bin("tea_box", make_pose(t=(0.4, 0.0, 0.0)))  # on the table next to it
    assert not item_in_bin("tea_box", make_pose(t=(0.0, 0.0, -0.05)))  # under the floor
    rng = np.random.default_rng(0)
    for _ in range(10):
        T = sample_redrop_pose("water_bottle", rng)
        V = get_item("water_bottle").mesh().vertices @ T[:3, :3].T + T[:3, 3]
        assert V[:, 2].min() == pytest.approx(BIN.height + 0.1)
        c = (V.max(0) + V.min(0)) / 2
        assert abs(c[0]) <= BIN.inner[0] / 4 + 1e-9 and abs(c[1]) <= BIN.inner[1] / 4 + 1e-9
