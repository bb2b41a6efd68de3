"""The ``pybullet`` backend: options, scenes, rendering against closed forms, local compliance."""

from __future__ import annotations

import math

import numpy as np
import pybullet  # noqa: F401  a hard dependency: missing must fail, not skip
import pytest
from _physics_helpers import pad_patch_k

from gentlegrasp.errors import ConfigError  # noqa: E402
from gentlegrasp.plugins import Registry  # noqa: E402
from gentlegrasp.types import GraspCandidate, ItemPose, SceneSpec, SceneState  # noqa: E402
from gentlegrasp.world import (  # noqa: E402
    BIN,
    get_item,
    k_of_score,
    make_pose,
    sr305_intrinsics,
)
from gentlegrasp.world.transforms import rot_y, rot_z  # noqa: E402
from gentlegrasp_pybullet import PyBulletConfig, plugin  # noqa: E402
from gentlegrasp_pybullet._backend import PyBulletBackend  # noqa: E402

#: TCP pose for a top-down grasp closing along world y
R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


@pytest.fixture()
def backend(cache):
    be = PyBulletBackend(PyBulletConfig(cache_dir=cache, settle_steps=240))
    yield be
    be.close()


def _registry():
    reg = Registry()
    reg.register_plugin(plugin, name="pybullet")
    return reg


def _grasp(x, y, z, opening=0.13):
    return GraspCandidate(0, 0, 0.0, opening, 0.5, 1.0, pose_world=make_pose(R_DOWN, (x, y, z)))


def test_plugin_options_and_errors(cache):
    reg = _registry()
    assert "pybullet" in reg.names("backends")
    with pytest.raises(ConfigError, match="time_step"):
        reg.create("backends", "pybullet", {"time_step": 0})
    with pytest.raises(ConfigError, match="did you mean 'settle_steps'"):
        reg.create("backends", "pybullet", {"setle_steps": 3})
    with pytest.raises(ConfigError, match="observation_height"):
        reg.create("backends", "pybullet", {"observation_height": 2.0})  # beyond the SR305's range
    with pytest.raises(ConfigError, match="renderer"):
        reg.create("backends", "pybullet", {"renderer": "eevee"})
    # an option error (review 27 D2: `validate`, which no longer builds the backend, says it)
    with pytest.raises(ConfigError, match="renderer: 'opengl' needs gui: true"):
        reg.create("backends", "pybullet", {"renderer": "opengl"})
    be = reg.create("backends", "pybullet", {"cache_dir": cache})
    try:
        with pytest.raises(ValueError, match="call reset"):
            be.observation_pose()
        with pytest.raises(ValueError, match="did you mean 'tea_box'"):
            be.reset(SceneSpec(items=("tea_bxo",)))
        bad = SceneState("table", (ItemPose("no_such_thing", np.eye(4)),))
        with pytest.raises(ValueError, match="unknown catalog item"):
            be.reset(bad)
    finally:
        be.close()
        be.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        be.reset(SceneSpec())


def test_table_scene_is_seeded_and_resting(cache):
    states = []
    for seed in (4, 4, 5):
        be = PyBulletBackend(PyBulletConfig(cache_dir=cache, settle_steps=120))
        try:
            states.append(be.reset(SceneSpec(mode="table", split="train", num_items=1, seed=seed)))
        finally:
            be.close()
    a, b, c = states
    assert a.backend == "pybullet" and a.mode == "table"
    np.testing.assert_array_equal(a.items[0].pose, b.items[0].pose)  # deterministic per seed
    assert a.items[0].name != c.items[0].name or not np.allclose(a.items[0].pose, c.items[0].pose)
    it = get_item(a.items[0].name)
    V = it.mesh().vertices @ a.items[0].pose[:3, :3].T + a.items[0].pose[:3, 3]
    assert abs(V[:, 2].min()) < 0.003  # resting on the table top (z = 0)


def test_bin_scene_settles_inside_the_bin(backend):
    st = backend.reset(SceneSpec(mode="bin", items=("tea_box", "water_bottle", "soap_box"), seed=2))
    assert [i.name for i in st.items] == ["tea_box", "water_bottle", "soap_box"]
    for ip in st.items:
        V = get_item(ip.name).mesh().vertices @ ip.pose[:3, :3].T + ip.pose[:3, 3]
        assert V[:, 2].min() > BIN.floor_z - 0.003
        assert V[:, 2].max() < BIN.height + 0.12
        c = (V.max(0) + V.min(0)) / 2
        assert abs(c[0]) < BIN.inner[0] / 2 and abs(c[1]) < BIN.inner[1] / 2


def test_saved_state_loads_exactly(backend):
    T = make_pose(rot_z(0.7), (0.03, -0.04, 0.0))
    st = SceneState("table", (ItemPose("tea_box", T),), seed=9, backend="mujoco")
    back = backend.reset(st)
    np.testing.assert_allclose(back.items[0].pose, T, atol=1e-9)
    assert back.seed == 9 and back.backend == "pybullet"


def _raycast_top(K, T_world_cam, T_world_item, size):
    sx, sy, sz = size
    T_item_cam = np.linalg.inv(T_world_item) @ T_world_cam
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)
    d = d_cam @ T_item_cam[:3, :3].T
    o = T_item_cam[:3, 3]
    t = (sz - o[2]) / d[..., 2]
    p = o + t[..., None] * d
    inside = (np.abs(p[..., 0]) < sx / 2) & (np.abs(p[..., 1]) < sy / 2)
    return np.where(inside, t, np.nan), inside


def test_render_matches_closed_form(backend):
    item = get_item("tea_box")
    T_item = make_pose(rot_z(0.35), (0.02, -0.03, 0.0))
    backend.reset(SceneState("table", (ItemPose("tea_box", T_item),)))
    T_cam = backend.observation_pose()
    assert T_cam[2, 3] == pytest.approx(0.5, abs=1e-9)
    K = sr305_intrinsics(96, 72)
    out = backend.render(K, T_cam)
    assert out.rgb.shape == (72, 96, 3) and out.rgb.dtype == np.uint8
    assert out.depth.dtype == np.float32 and out.segmentation.dtype == np.int32
    ref_top, inside = _raycast_top(K, T_cam, T_item, item.shape.size)
    seg = out.segmentation == 1
    assert (inside & ~seg).sum() <= 2 and (seg & ~inside).sum() <= 2  # same pixels, no offset
    core = inside.copy()  # away from the 2 mm bevels at the rim
    core[1:-1, 1:-1] &= inside[:-2, 1:-1] & inside[2:, 1:-1] & inside[1:-1, :-2] & inside[1:-1, 2:]
    core[[0, -1]] = False
    core[:, [0, -1]] = False
    np.testing.assert_allclose(out.depth[core], ref_top[core], atol=5e-4)
    # table top: depth = camera height exactly (far from the box)
    assert out.depth[0, 0] == pytest.approx(0.5, abs=1e-4)
    # ground truth: the item's analytic field at the closed-form top-face points (item frame)
    T_item_cam = np.linalg.inv(T_item) @ T_cam
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    ray = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], -1)
    pts = T_item_cam[:3, 3] + ref_top[..., None] * (ray @ T_item_cam[:3, :3].T)
    want = item.stiffness_at(pts[core])
    assert want.max() - want.min() > 0.1  # the field varies over the face
    np.testing.assert_allclose(out.stiffness[core], want, atol=1e-6)  # float32 storage
    assert out.stiffness[~seg].max() == 0 and len(np.unique(out.stiffness[seg])) >= 2
    assert out.rgb[seg].mean(0).tolist() != out.rgb[~seg].mean(0).tolist()


def test_sr305_capture_from_pybullet(backend):
    from gentlegrasp.default_plugins import sensors

    backend.reset(SceneState("table", (ItemPose("soap_box", make_pose(t=(0, 0, 0))),)))
    s = sensors.SR305Sensor(sensors.SR305Config(width=64, height=48, seed=1))
    f = s.capture(backend)
    assert f.meta["backend"] == "pybullet"
    assert f.segmentation.max() == 1 and f.stiffness_gt.max() > 0
    assert np.isnan(f.depth).sum() > 0 and np.isfinite(f.depth_ideal).all()


def _flat_patch_scores(item, z_tcp, bevel):
    """Scores at the corners of the rectangle where a 27 mm pad meets the flat part of the
    item's +-y faces (independent of the backend)."""
    sy, top = item.shape.size[1], item.shape.size[2]
    z0, z1 = max(z_tcp, bevel), min(z_tcp + 0.065, top - bevel)
    pts = [[x, s * sy / 2, z] for x in (-0.0135, 0.0135) for z in (z0, z1) for s in (-1, 1)]
    return item.stiffness_at(np.array(pts))


@pytest.mark.parametrize(
    "name,z_tcp,pose_z",
    [("juice_carton", 0.095, 0.0), ("cookie_tin", 0.004, 0.0)],  # a soft and a hard flat part
)
def test_compliance_closure_is_f_over_k(backend, name, z_tcp, pose_z):
    item = get_item(name)
    scores = _flat_patch_scores(item, z_tcp, item.shape.bevel)
    assert len(set(scores)) == 1  # the patch corners (contact points) share one tone ...
    s = float(scores[0])
    backend.reset(SceneState("table", (ItemPose(name, make_pose(t=(0, 0, pose_z))),)))
    F = 62.5
    out = backend.execute(_grasp(0.0, 0.0, z_tcp), force=F)
    assert out.l_c == pytest.approx(item.shape.size[1], abs=0.002)
    closure = out.l_c - out.l_g
    # each pad sinks in by F / k, k = the field's stiffness averaged over the pressed patch
    k = [pad_patch_k(item, side=-1.0, z_tcp=z_tcp), pad_patch_k(item, side=1.0, z_tcp=z_tcp)]
    expected = F / k[0] + F / k[1]
    assert closure == pytest.approx(expected, rel=0.10), (name, s, closure, expected)
    assert closure == pytest.approx(out.predicted_closure, rel=0.02)
    assert out.info["pad_k_n_per_m"] == pytest.approx(k, rel=0.05)
    assert out.success and out.lifted_item == 0


def test_soft_wall_deforms_more_than_cap_region(backend):
    """A lying water bottle: the thin wall (score 0.2) closes far more than the hard vitamin
    jar (0.7) under the same 62.5 N; both are lifted."""
    res = {}
    for name, z_local in (("water_bottle", 0.075), ("vitamin_bottle", 0.04)):
        it = get_item(name)
        T = it.rest_pose(rot_y(math.pi / 2), (0.0, 0.0), 0.0, z_surface=0.0)
        p = T[:3, :3] @ [0.0, 0.0, z_local] + T[:3, 3]
        backend.reset(SceneState("table", (ItemPose(name, T),)))
        out = backend.execute(_grasp(p[0], p[1], max(0.012, p[2] - 0.02)), force=62.5)
        assert out.success, out.info
        res[name] = out
        s = it.stiffness_at([[it.shape.radius, 0, z_local]])[0]
        assert out.info["pad_scores"] == pytest.approx([s, s])
        closure = out.l_c - out.l_g
        assert closure == pytest.approx(2 * 62.5 / k_of_score(s), rel=0.15)
    assert res["water_bottle"].deformation_rate > 3 * res["vitamin_bottle"].deformation_rate


def test_execute_errors_and_misses(backend):
    backend.reset(SceneState("table", (ItemPose("tea_box", make_pose(t=(0, 0, 0))),)))
    with pytest.raises(ValueError, match="10.0-125.0 N"):
        backend.execute(_grasp(0, 0, 0.02), force=200.0)
    g = GraspCandidate(0, 0, 0.0, 0.1, 0.5, 1.0)
    with pytest.raises(ValueError, match="pose_world is None"):
        backend.execute(g, force=62.5)
    # fingers opened to 50 mm over the box's long side, 30 mm above the table: a finger lands on
    # the 65 mm high top and the guarded approach stops (this used to be the arm's elbow sweeping
    # into the box on the way to (0.25, 0.25); IK now keeps the elbow up, above the workspace)
    blocked = backend.execute(_grasp(0.0, 0.05, 0.03, opening=0.05), force=62.5)
    assert blocked.reason == "unreachable" and "approach blocked" in blocked.info["detail"]
    miss = backend.execute(_grasp(0.25, -0.25, 0.02), force=62.5)  # nothing there
    assert not miss.success and miss.l_c is None and miss.reason == "no_contact"
    far = backend.execute(_grasp(1.5, 0.0, 0.02), force=62.5)
    assert not far.success and far.reason == "unreachable"
