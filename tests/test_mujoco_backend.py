"""The ``mujoco`` backend: options and errors, scenes, rendering against MuJoCo's ray caster and a
closed form, and local compliance (closure = F / k(s) per pad) against the world's law."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import mujoco  # a hard dependency of the mujoco backend: missing must fail, not skip
import numpy as np
import pytest
from _physics_helpers import pad_patch_k

from gentlegrasp.errors import ConfigError  # noqa: E402
from gentlegrasp.plugins import Registry  # noqa: E402
from gentlegrasp.types import GraspCandidate, ItemPose, SceneSpec, SceneState  # noqa: E402
from gentlegrasp.world import (  # noqa: E402
    BIN,
    get_item,
    item_in_bin,
    k_of_score,
    make_pose,
    sr305_intrinsics,
)
from gentlegrasp.world.transforms import rot_y, rot_z  # noqa: E402
from gentlegrasp_mujoco import MuJoCoConfig, plugin  # noqa: E402
from gentlegrasp_mujoco._backend import MuJoCoBackend  # noqa: E402

#: TCP pose for a top-down grasp closing along world y
R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


@pytest.fixture(scope="module")
def backend(cache):
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=600))
    yield be
    be.close()


def _registry():
    reg = Registry()
    reg.register_plugin(plugin, name="mujoco")
    return reg


def _grasp(x, y, z, opening=0.13):
    return GraspCandidate(0, 0, 0.0, opening, 0.5, 1.0, pose_world=make_pose(R_DOWN, (x, y, z)))


def test_mujoco_gl_is_set_before_import():
    assert os.environ.get("MUJOCO_GL") in ("egl", "osmesa", "glfw")


def test_plugin_options_and_errors(cache, monkeypatch):
    reg = _registry()
    assert "mujoco" in reg.names("backends")
    with pytest.raises(ConfigError, match="timestep"):
        reg.create("backends", "mujoco", {"timestep": 0})
    with pytest.raises(ConfigError, match="did you mean 'settle_steps'"):
        reg.create("backends", "mujoco", {"setle_steps": 3})
    with pytest.raises(ConfigError, match="observation_height"):
        reg.create("backends", "mujoco", {"observation_height": 2.0})  # beyond the SR305's range
    with pytest.raises(ConfigError, match="gl"):
        reg.create("backends", "mujoco", {"gl": "vulkan"})
    with pytest.raises(ConfigError, match="render"):
        reg.create("backends", "mujoco", {"render": "window"})
    be = reg.create("backends", "mujoco", {"cache_dir": cache})
    from gentlegrasp.protocols import Backend

    assert isinstance(be, Backend)
    try:
        with pytest.raises(ValueError, match="call reset"):
            be.observation_pose()
        with pytest.raises(ValueError, match="did you mean 'tea_box'"):
            be.reset(SceneSpec(items=("tea_bxo",)))
        bad = SceneState("table", (ItemPose("no_such_thing", np.eye(4)),))
        with pytest.raises(ValueError, match="unknown catalog item"):
            be.reset(bad)
        with pytest.raises(ValueError, match="no items"):
            be.reset(SceneState("bin", ()))
        with pytest.raises(TypeError, match="SceneSpec or SceneState"):
            be.reset({"mode": "table"})
        be.reset(SceneState("table", (ItemPose("tea_box", np.eye(4)),)))
        K = sr305_intrinsics(32, 24)
        with pytest.raises(ValueError, match="not a rotation"):
            be.render(K, np.diag([2.0, 1.0, 1.0, 1.0]))
        with pytest.raises(ValueError, match=r"\(4, 4\) pose"):
            be.render(K, np.eye(3))
        with pytest.raises(ValueError, match="CameraIntrinsics"):
            be.render((32, 24), np.eye(4))
    finally:
        be.close()
        be.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        be.reset(SceneSpec())
    # an OpenGL platform other than the one PyOpenGL was set up for: a clear error, no crash
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    other = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, gl="osmesa"))
    try:
        other.reset(SceneState("table", (ItemPose("tea_box", np.eye(4)),)))
        with pytest.raises(ValueError, match="PyOpenGL was already set up for 'egl'"):
            other.render(sr305_intrinsics(32, 24), other.observation_pose())
    finally:
        other.close()


def test_table_scene_is_seeded_and_resting(cache):
    states = []
    for seed in (4, 4, 5):
        be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=300))
        try:
            states.append(be.reset(SceneSpec(mode="table", split="train", num_items=1, seed=seed)))
        finally:
            be.close()
    a, b, c = states
    assert a.backend == "mujoco" and a.mode == "table"
    np.testing.assert_array_equal(a.items[0].pose, b.items[0].pose)  # deterministic per seed
    assert a.items[0].name != c.items[0].name or not np.allclose(a.items[0].pose, c.items[0].pose)
    it = get_item(a.items[0].name)
    V = it.mesh().vertices @ a.items[0].pose[:3, :3].T + a.items[0].pose[:3, 3]
    assert abs(V[:, 2].min()) < 0.003  # resting on the table top (z = 0)


def test_bin_scene_settles_inside_the_bin_deterministically(backend):
    spec = SceneSpec(mode="bin", items=("tea_box", "water_bottle", "soap_box"), seed=2)
    st = backend.reset(spec)
    assert [i.name for i in st.items] == ["tea_box", "water_bottle", "soap_box"]
    assert backend._at_rest()
    for ip in st.items:
        V = get_item(ip.name).mesh().vertices @ ip.pose[:3, :3].T + ip.pose[:3, 3]
        assert V[:, 2].min() > BIN.floor_z - 0.003
        assert V[:, 2].max() < BIN.height + 0.12
        c = (V.max(0) + V.min(0)) / 2
        assert abs(c[0]) < BIN.inner[0] / 2 and abs(c[1]) < BIN.inner[1] / 2
    again = backend.reset(spec)  # whatever was simulated before
    for x, y in zip(st.items, again.items, strict=True):
        np.testing.assert_array_equal(x.pose, y.pose)


def test_items_out_of_the_bin_are_redropped_then_removed(cache):
    """Seed 2 with 8 items: one item stays outside after 3 seeded re-drops and is removed (the
    model is rebuilt from the settled poses); the rest lie in the bin and render with their
    labels."""
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache))
    try:
        st = be.reset(SceneSpec(mode="bin", split="train", num_items=8, seed=2))
        assert len(st.items) == 7
        assert all(item_in_bin(i.name, i.pose) for i in st.items)
        assert be._settled_steps > be.cfg.settle_steps  # it was dropped again
        out = be.render(sr305_intrinsics(64, 48), be.observation_pose())
        assert set(np.unique(out.segmentation)) <= set(range(8))
        assert out.segmentation.max() >= 5
        np.testing.assert_allclose(be.state().items[0].pose, st.items[0].pose, atol=1e-12)
    finally:
        be.close()


def test_saved_state_loads_exactly(backend):
    T = make_pose(rot_z(0.7), (0.03, -0.04, 0.0))
    st = SceneState("table", (ItemPose("tea_box", T),), seed=9, backend="pybullet")
    back = backend.reset(st)
    np.testing.assert_allclose(back.items[0].pose, T, atol=1e-12)
    assert back.seed == 9 and back.backend == "mujoco"


def test_observation_pose_is_the_models_camera(backend):
    """The returned pose (DH forward kinematics) is where MuJoCo's MJCF camera ``sr305`` is."""
    backend.reset(SceneState("table", (ItemPose("soap_box", np.eye(4)),)))
    T = backend.observation_pose()
    assert T[2, 3] == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(backend.camera_pose(), T, atol=1e-9)


def _raycast_depth(backend, K, T_cam):
    """Depth and geom id per pixel from MuJoCo's own ray caster (visible groups 0-2)."""
    m, d = backend._m, backend._d
    mujoco.mj_forward(m, d)
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    dc = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)
    dw = (dc.reshape(-1, 3) @ T_cam[:3, :3].T).reshape(-1)
    n = K.width * K.height
    gid = np.zeros(n, np.int32)
    dist = np.zeros(n)
    groups = np.array([1, 1, 1, 0, 0, 0], np.uint8)
    mujoco.mj_multiRay(m, d, T_cam[:3, 3].copy(), dw, groups, 1, -1, gid, dist, None, n, 10.0)
    dist[gid < 0] = np.nan  # ray length in units of the (z = 1) direction: the depth
    return dist.reshape(K.height, K.width), gid.reshape(K.height, K.width)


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


def test_render_matches_ray_casting_and_closed_form(backend):
    item = get_item("tea_box")
    T_item = make_pose(rot_z(0.35), (0.02, -0.03, 0.0))
    backend.reset(SceneState("bin", (ItemPose("tea_box", T_item),)))
    T_cam = backend.observation_pose()
    K = sr305_intrinsics(96, 72)
    out = backend.render(K, T_cam)
    assert out.rgb.shape == (72, 96, 3) and out.rgb.dtype == np.uint8
    assert out.depth.dtype == np.float32 and out.segmentation.dtype == np.int32
    # 1) every pixel against mj_multiRay (independent of the rasteriser and its projection)
    ref, gid = _raycast_depth(backend, K, T_cam)
    item_geoms = np.where(backend._geom_item == 0)[0]
    ray_item = np.isin(gid, item_geoms)
    seg = out.segmentation == 1
    assert (ray_item != seg).sum() <= 2
    err = np.abs(out.depth - ref)
    assert np.nanmedian(err) < 1e-5 and np.nanpercentile(err, 95) < 1e-3
    np.testing.assert_allclose(out.depth[seg], ref[seg], atol=1e-3)
    # 2) the box top against a closed-form ray-plane intersection
    ref_top, inside = _raycast_top(K, T_cam, T_item, item.shape.size)
    assert (inside & ~seg).sum() <= 2 and (seg & ~inside).sum() <= 2  # same pixels, no offset
    core = inside.copy()  # away from the 2 mm bevels at the rim
    core[1:-1, 1:-1] &= inside[:-2, 1:-1] & inside[2:, 1:-1] & inside[1:-1, :-2] & inside[1:-1, 2:]
    core[[0, -1]] = False
    core[:, [0, -1]] = False
    np.testing.assert_allclose(out.depth[core], ref_top[core], atol=2e-4)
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


def test_render_non_square_pixels_and_large_frames(backend):
    """A 256x256 SR305 image (fx != fy) and a frame wider than MuJoCo's default 640x480
    offscreen buffer both land on the ray caster's pixels."""
    backend.reset(SceneState("table", (ItemPose("soap_box", make_pose(rot_z(0.2))),)))
    T_cam = backend.observation_pose()
    for K in (sr305_intrinsics(48, 48), sr305_intrinsics(720, 30)):
        out = backend.render(K, T_cam)
        ref, gid = _raycast_depth(backend, K, T_cam)
        seg = out.segmentation == 1
        assert seg.sum() > 20
        assert (np.isin(gid, np.where(backend._geom_item == 0)[0]) != seg).sum() <= 3
        assert np.nanmedian(np.abs(out.depth - ref)[seg]) < 1e-5


def test_sr305_capture_from_mujoco(backend):
    from gentlegrasp.default_plugins import sensors

    backend.reset(SceneState("table", (ItemPose("soap_box", make_pose(t=(0, 0, 0))),)))
    s = sensors.SR305Sensor(sensors.SR305Config(width=64, height=48, seed=1))
    f = s.capture(backend)
    assert f.meta["backend"] == "mujoco"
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
    "name,z_tcp",
    [("juice_carton", 0.095), ("cookie_tin", 0.004)],  # a soft and a hard flat part
)
def test_compliance_closure_is_f_over_k(backend, name, z_tcp):
    item = get_item(name)
    scores = _flat_patch_scores(item, z_tcp, item.shape.bevel)
    assert len(set(scores)) == 1  # the patch corners (contact points) share one tone ...
    s = float(scores[0])
    backend.reset(SceneState("table", (ItemPose(name, np.eye(4)),)))
    F = 62.5
    out = backend.execute(_grasp(0.0, 0.0, z_tcp), force=F)
    assert out.l_c == pytest.approx(item.shape.size[1], abs=0.002)
    closure = out.l_c - out.l_g
    # each pad sinks in by F / k, k = the field's stiffness averaged over the pressed patch
    k = [pad_patch_k(item, side=-1.0, z_tcp=z_tcp), pad_patch_k(item, side=1.0, z_tcp=z_tcp)]
    expected = F / k[0] + F / k[1]
    assert closure == pytest.approx(expected, rel=0.10), (name, s, closure, expected)
    assert closure == pytest.approx(expected, rel=0.05)  # patch grid vs fine grid: 2.5 %
    assert closure == pytest.approx(out.predicted_closure, rel=0.01)  # measured: within 0.1 %
    assert out.info["pad_k_n_per_m"] == pytest.approx(k, rel=0.05)
    assert out.info["pad_force_n"] == pytest.approx([F, F], rel=0.01)  # constant grip force
    assert out.success and out.lifted_item == 0
    assert out.info["lift_rise_m"] == pytest.approx(0.15, abs=0.001)  # held without slipping


def test_soft_wall_deforms_more_than_hard_jar(backend):
    """Lying bottles: the thin water-bottle wall (0.2) closes far more than the hard vitamin jar
    (0.7) under the same 62.5 N; curved walls follow F / k too, and both are lifted."""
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
        assert out.l_c - out.l_g == pytest.approx(2 * 62.5 / k_of_score(s), rel=0.15)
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


def test_osmesa_renders_like_egl(tmp_path):
    """Both headless platforms, each in its own process (MUJOCO_GL is fixed per process),
    give the same depth and labels."""
    code = (
        "import sys, numpy as np\n"
        "from gentlegrasp.types import ItemPose, SceneState\n"
        "from gentlegrasp.world import sr305_intrinsics\n"
        "from gentlegrasp_mujoco._backend import MuJoCoBackend\n"
        "from gentlegrasp_mujoco import MuJoCoConfig\n"
        "be = MuJoCoBackend(MuJoCoConfig(cache_dir=sys.argv[1]))\n"
        "be.reset(SceneState('table', (ItemPose('tea_box', np.eye(4)),)))\n"
        "r = be.render(sr305_intrinsics(40, 30), be.observation_pose())\n"
        "np.savez(sys.argv[2], depth=r.depth, seg=r.segmentation)\n"
        "be.close()\n"
    )
    out = {}
    for gl in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": gl}
        env.pop("PYOPENGL_PLATFORM", None)
        path = tmp_path / f"{gl}.npz"
        subprocess.run(
            [sys.executable, "-c", code, str(tmp_path / "cache"), str(path)],
            env=env,
            check=True,
            timeout=120,
        )
        out[gl] = np.load(path)
    np.testing.assert_array_equal(out["egl"]["seg"], out["osmesa"]["seg"])
    np.testing.assert_allclose(out["egl"]["depth"], out["osmesa"]["depth"], atol=2e-4)
