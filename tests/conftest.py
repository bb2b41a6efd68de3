"""Shared test fixtures: a tiny fake world (backend, sensor, scorer) registered like a plugin."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess

import numpy as np
import pytest

from gentlegrasp import (
    CameraIntrinsics,
    Frame,
    GraspCandidate,
    GraspOutcome,
    ItemPose,
    RenderOutput,
    SceneState,
    hookimpl,
)
from gentlegrasp.config import StrictModel
from gentlegrasp.plugins import Registry

# A session started with an end signal ignored (SIGINT in a script's background job or on some
# CI runners, SIGHUP under nohup) would make every test of that signal fail, since the commands
# rightly leave an ignored signal ignored: the tests run with the usual dispositions (Python's
# Ctrl-C, the default SIGHUP / SIGTERM), which their subprocesses then inherit (review 13; a
# fresh-clone `nohup bash .ci/run` failed the 10 SIGHUP tests).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
for _sig in (signal.SIGHUP, signal.SIGTERM):
    if signal.getsignal(_sig) is signal.SIG_IGN:
        signal.signal(_sig, signal.SIG_DFL)


@pytest.fixture(autouse=True)
def _environ_restored():
    """Each test sees the environment the session started with: the CLI run in-process sets
    variables for itself (``OMP_WAIT_POLICY``, ``LP_NUM_THREADS``), which must not leak into a
    later test's subprocesses (a benchmark then reported its '1' row as '1p')."""
    saved = dict(os.environ)
    yield
    if dict(os.environ) != saved:
        os.environ.clear()
        os.environ.update(saved)


def top_down_pose(height: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera looks down -z world
    T[2, 3] = height
    return T


class FakeBackend:
    """A box of 60 x 40 mm, 50 mm tall, on a table 0.5 m below the camera; stiffness 0.8 on the
    left half, 0.2 on the right."""

    def __init__(self, config=None) -> None:
        self.closed = False
        self.state: SceneState | None = None

    def reset(self, scene):
        self.state = SceneState(
            mode="table", items=(ItemPose("fake_box", np.eye(4)),), seed=0, backend="fake"
        )
        return self.state

    def observation_pose(self):
        return top_down_pose(0.5)

    def render(self, intrinsics, T_world_cam):
        H, W = intrinsics.height, intrinsics.width
        u, v = np.meshgrid(np.arange(W), np.arange(H))
        z_cam = T_world_cam[2, 3]
        X = (u - intrinsics.cx) / intrinsics.fx * (z_cam - 0.05)
        Y = (v - intrinsics.cy) / intrinsics.fy * (z_cam - 0.05)
        inside = (np.abs(X) < 0.03) & (np.abs(Y) < 0.02)
        depth = np.where(inside, z_cam - 0.05, z_cam).astype(np.float32)
        seg = inside.astype(np.int32)
        stiff = np.where(inside, np.where(X < 0, 0.8, 0.2), 0.0).astype(np.float32)
        rgb = np.full((H, W, 3), 200, np.uint8)
        rgb[inside] = (180, 40, 40)
        return RenderOutput(rgb, depth, seg, stiff)

    def execute(self, grasp, *, force):
        return GraspOutcome(True, 0, 0.04, 0.038, force)

    def close(self):
        self.closed = True


class FakeSensorConfig(StrictModel):
    width: int = 64
    height: int = 48


class FakeSensor:
    def __init__(self, config: FakeSensorConfig) -> None:
        self.intrinsics = CameraIntrinsics.from_fov(config.width, config.height, 69.0, 54.0)

    def capture(self, backend, T_world_cam=None):
        T = backend.observation_pose() if T_world_cam is None else T_world_cam
        r = backend.render(self.intrinsics, T)
        depth = r.depth.copy()
        depth[0, :5] = np.nan
        return Frame(r.rgb, depth, self.intrinsics, T, r.segmentation, r.stiffness, r.depth)


class HighestPointScorer:
    """Picks the nearest pixel; weights by stiffness when given."""

    def score(self, frame, stiffness, gripper):
        d = np.nan_to_num(frame.depth, nan=np.inf)
        w = -d + (stiffness.values * 1e-3 if stiffness is not None else 0)
        r, c = np.unravel_index(np.argmax(w), w.shape)
        K, z = frame.intrinsics, float(d[r, c])
        pose_cam = np.eye(4)
        pose_cam[:3, 3] = ((c - K.cx) / K.fx * z, (r - K.cy) / K.fy * z, z)
        return [
            GraspCandidate(
                int(r),
                int(c),
                0.0,
                0.05,
                z,
                float(w[r, c]),
                pose_cam=pose_cam,
                pose_world=frame.T_world_cam @ pose_cam,
            )
        ]


class FakePlugin:
    @hookimpl
    def register_backends(self, register):
        register("fake", FakeBackend)

    @hookimpl
    def register_sensors(self, register):
        register("fake_cam", FakeSensor, config=FakeSensorConfig)

    @hookimpl
    def register_grasp_scorers(self, register):
        register("highest", HighestPointScorer)


@pytest.fixture
def registry() -> Registry:
    """A registry with the core's default plugins plus the fake world (no entry points)."""
    reg = Registry().load(entry_points=False)
    reg.register_plugin(FakePlugin(), name="fake-world")
    return reg


@pytest.fixture
def fake_frame() -> Frame:
    K = CameraIntrinsics.from_fov(64, 48, 69.0, 54.0)
    b = FakeBackend()
    r = b.render(K, b.observation_pose())
    return Frame(r.rgb, r.depth, K, b.observation_pose(), r.segmentation, r.stiffness, r.depth)


def deg(x: float) -> float:
    return math.radians(x)


@pytest.fixture
def unwritable(tmp_path):
    """A folder nobody may write into, not even root: ``chattr +i`` (immutable; root ignores
    mode bits, so chmod would test nothing here). Falls back to chmod 0555 for a non-root user."""
    d = tmp_path / "ro"
    d.mkdir()
    how = None
    chattr = shutil.which("chattr")
    if chattr and subprocess.run([chattr, "+i", str(d)], capture_output=True).returncode == 0:
        how = "chattr"
    elif os.geteuid() != 0:
        d.chmod(0o555)
        how = "chmod"
    if how is None:
        pytest.skip("needs chattr +i (root on ext4/xfs/btrfs/tmpfs) or a non-root user")
    try:
        (d / "probe").write_text("x")
        writable = True
    except OSError:
        writable = False
    if writable:
        pytest.fail(f"{d} is still writable after {how}")
    yield d
    if how == "chattr":
        subprocess.run([chattr, "-i", str(d)], check=True)
    else:
        d.chmod(0o755)
