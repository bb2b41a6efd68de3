"""The simulator base (:mod:`gentlegrasp.world.simbase`) in both backends: what it adds beyond
the pinned behaviour (tests/test_simbase_pin.py). Argument checks of ``render``, the lifecycle
messages and the hooks a backend must write."""

from __future__ import annotations

import mujoco  # noqa: F401  hard dependencies: missing must fail, not skip
import numpy as np
import pybullet  # noqa: F401
import pytest

from gentlegrasp.types import ItemPose, SceneState
from gentlegrasp.world import sr305_intrinsics
from gentlegrasp.world.simbase import SimBackend, check_camera_pose


def _make(name: str, cache: str):
    if name == "pybullet":
        from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

        return PyBulletBackend(PyBulletConfig(cache_dir=cache))
    from gentlegrasp_mujoco import MuJoCoBackend, MuJoCoConfig

    return MuJoCoBackend(MuJoCoConfig(cache_dir=cache))


@pytest.mark.parametrize("name", ["pybullet", "mujoco"])
def test_lifecycle_messages_name_the_backend(tmp_path, name):
    be = _make(name, str(tmp_path))
    assert isinstance(be, SimBackend)
    with be:
        with pytest.raises(ValueError, match=f"backend '{name}': call reset"):
            be.state()
        st = be.reset(SceneState("table", (ItemPose("tea_box", np.eye(4)),)))
        assert st.backend == name and [it.name for it in st.items] == ["tea_box"]
    be.close()  # idempotent
    with pytest.raises(ValueError, match=f"backend '{name}': already closed"):
        be.reset(SceneState("table", (ItemPose("tea_box", np.eye(4)),)))


def test_pybullet_render_checks_its_arguments(tmp_path):
    """The base's render checks now hold in PyBullet too (its render used to take any array;
    MuJoCo's are in tests/test_mujoco_backend.py): one-line ValueErrors."""
    with _make("pybullet", str(tmp_path)) as be:
        be.reset(SceneState("table", (ItemPose("tea_box", np.eye(4)),)))
        K = sr305_intrinsics(32, 24)
        bad = {
            "not a rotation": np.diag([2.0, 1.0, 1.0, 1.0]),
            r"\(4, 4\) pose": np.eye(3),
            "last row": np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]),
        }
        for match, T in bad.items():
            with pytest.raises(ValueError, match=match):
                be.render(K, T)
        with pytest.raises(ValueError, match="CameraIntrinsics"):
            be.render((32, 24), np.eye(4))
        r = be.render(K, be.observation_pose())
        assert r.depth.shape == (24, 32) and r.stiffness.shape == (24, 32)


def test_camera_pose_check_and_abstract_hooks():
    T = check_camera_pose(np.eye(4).tolist())
    assert T.dtype == np.float64 and T.shape == (4, 4)
    with pytest.raises(ValueError, match="finite"):
        check_camera_pose(np.full((4, 4), np.nan))

    class Half(SimBackend):  # a backend that writes no hooks cannot be made
        name = "half"

    with pytest.raises(TypeError, match="abstract"):
        Half(None)
