"""The ``sr305`` sensor plugin against a tiny numpy backend (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.default_plugins import sensors
from gentlegrasp.errors import BackendFault, ConfigError
from gentlegrasp.plugins import Registry
from gentlegrasp.types import CameraIntrinsics, ItemPose, RenderOutput
from gentlegrasp.world import get_item, make_pose, observation_camera_pose, stiffness_image


class FlatBackend:
    """Looks down at the table (z = 0) with a tea box top at z = 0.065 under the camera."""

    name = "flat"

    def __init__(self):
        self.calls = []
        self.item = ItemPose("tea_box", make_pose(t=(0.0, 0.0, 0.0)))

    def observation_pose(self):
        return observation_camera_pose(height=0.5)

    def render(self, K: CameraIntrinsics, T):
        self.calls.append((K, T.copy()))
        H, W = K.height, K.width
        u = np.arange(W)[None, :]
        v = np.arange(H)[:, None]
        sx, sy, sz = get_item("tea_box").shape.size
        # camera at height h looking down: world x = cam y, world y = cam x
        h = T[2, 3]
        depth = np.full((H, W), h, np.float32)
        xw = (v - K.cy) / K.fy * (h - sz)
        yw = (u - K.cx) / K.fx * (h - sz)
        inside = (np.abs(xw) < sx / 2 - 0.004) & (np.abs(yw) < sy / 2 - 0.004)
        depth[inside] = h - sz
        seg = inside.astype(np.int32)
        stiff = stiffness_image(depth, seg, K, T, [self.item])
        rgb = np.zeros((H, W, 3), np.uint8)
        rgb[inside] = (200, 100, 50)
        return RenderOutput(rgb, depth, seg, stiff)


def _registry():
    reg = Registry()
    reg.register_plugin(sensors, name="gentlegrasp.sensors")
    return reg


def test_registered_with_options_model():
    reg = _registry()
    assert "sr305" in reg.names("sensors")
    s = reg.create("sensors", "sr305", {"width": 128, "height": 96, "seed": 3})
    assert (s.intrinsics.width, s.intrinsics.height) == (128, 96)
    assert s.intrinsics.fov_deg[0] == pytest.approx(69.0)
    with pytest.raises(ConfigError, match="width"):
        reg.create("sensors", "sr305", {"width": 0})
    with pytest.raises(ConfigError, match="did you mean 'noise'"):
        reg.create("sensors", "sr305", {"nosie": False})


def test_capture_frame_contents():
    reg = _registry()
    be = FlatBackend()
    s = reg.create("sensors", "sr305", {"width": 96, "height": 72, "seed": 5})
    f = s.capture(be)
    K, T = be.calls[0]
    np.testing.assert_array_equal(T, be.observation_pose())
    assert (K.width, K.height) == (96, 72)
    assert f.depth.shape == (72, 96) and f.depth.dtype == np.float32
    assert f.depth_ideal is not None and np.isfinite(f.depth_ideal).all()
    assert np.isnan(f.depth).any()  # edges of the box / dropouts
    ok = np.isfinite(f.depth)
    err = np.abs(f.depth[ok] - f.depth_ideal[ok])
    assert np.median(err) < 0.003
    assert f.segmentation.dtype == np.int32 and f.segmentation.max() == 1
    # ground truth stiffness: face centre soft, rim harder, background 0
    st = f.stiffness_gt
    assert st[f.segmentation == 0].max() == 0
    top_centre = get_item("tea_box").stiffness_at([[0, 0, 0.065]])[0]
    assert (
        st[36, 48] == pytest.approx(top_centre)
        and st[f.segmentation == 1].max() >= top_centre + 0.15
    )
    # every item pixel: the analytic field at the closed-form top-face point (item at the origin;
    # world x = camera y, world y = camera x for this camera)
    sz = get_item("tea_box").shape.size[2]
    v, u = np.nonzero(f.segmentation == 1)
    zc = T[2, 3] - sz
    pts = np.column_stack([(v - K.cy) / K.fy * zc, (u - K.cx) / K.fx * zc, np.full(v.size, sz)])
    want = get_item("tea_box").stiffness_at(pts)
    assert want.max() - want.min() > 0.15
    np.testing.assert_allclose(st[v, u], want, atol=1e-6)
    assert f.meta["sensor"] == "sr305" and f.meta["backend"] == "flat" and f.meta["capture"] == 0


def test_noise_seeded_and_switchable():
    reg = _registry()
    a = reg.create("sensors", "sr305", {"width": 64, "height": 48, "seed": 1}).capture(
        FlatBackend()
    )
    b = reg.create("sensors", "sr305", {"width": 64, "height": 48, "seed": 1}).capture(
        FlatBackend()
    )
    c = reg.create("sensors", "sr305", {"width": 64, "height": 48, "seed": 2}).capture(
        FlatBackend()
    )
    np.testing.assert_array_equal(a.depth, b.depth)
    assert not np.array_equal(np.nan_to_num(a.depth), np.nan_to_num(c.depth))
    s = reg.create("sensors", "sr305", {"width": 64, "height": 48, "noise": False})
    f = s.capture(FlatBackend())
    np.testing.assert_array_equal(f.depth, f.depth_ideal)
    # successive captures of one sensor differ but are reproducible
    s1 = reg.create("sensors", "sr305", {"width": 64, "height": 48, "seed": 9})
    s2 = reg.create("sensors", "sr305", {"width": 64, "height": 48, "seed": 9})
    be = FlatBackend()
    f1, f2 = s1.capture(be), s1.capture(be)
    g1, g2 = s2.capture(be), s2.capture(be)
    assert not np.array_equal(np.nan_to_num(f1.depth), np.nan_to_num(f2.depth))
    np.testing.assert_array_equal(f2.depth, g2.depth)
    np.testing.assert_array_equal(f1.depth, g1.depth)


def test_out_of_range_pose_gives_empty_depth():
    reg = _registry()
    s = reg.create("sensors", "sr305", {"width": 32, "height": 24, "noise": False})
    T = observation_camera_pose(height=0.5)
    T[2, 3] = 1.9  # table 1.9 m away: beyond the 1.5 m range
    f = s.capture(FlatBackend(), T)
    assert np.isnan(f.depth[f.segmentation == 0]).all()


def test_bad_backend_output():
    class Bad(FlatBackend):
        def render(self, K, T):
            out = super().render(K, T)
            return RenderOutput(out.rgb, out.depth[:-1], out.segmentation, out.stiffness)

    s = sensors.SR305Sensor(sensors.SR305Config(width=32, height=24))
    # the backend's fault, not the sensor's: the stage calls name the backend (review 17)
    with pytest.raises(BackendFault, match=r"render\(\) returned depth of shape \(23, 32\)"):
        s.capture(Bad())
