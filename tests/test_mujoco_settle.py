"""The MuJoCo backend's optional longer settle step (``settle_timestep``): the items still come
to rest in the bin, the grasping step is restored, and the default keeps the old steps (the
byte-identical datasets of tests/test_dataset_reference.py)."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.errors import ConfigError
from gentlegrasp.plugins import get_registry
from gentlegrasp.types import SceneSpec
from gentlegrasp.world import item_in_bin
from gentlegrasp_mujoco import MuJoCoConfig
from gentlegrasp_mujoco._backend import MuJoCoBackend


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


def test_longer_settle_step_rests_the_items_and_restores_the_step(cache):
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_timestep=0.004))
    try:
        for seed in (0, 1):
            st = be.reset(SceneSpec(mode="bin", split="train", num_items=3, seed=seed))
            assert be._m.opt.timestep == 0.002  # grasping runs at `timestep` again
            assert 0 < be._settled_steps * 0.004 <= 3.0 + 1e-9
            assert all(item_in_bin(it.name, it.pose) for it in st.items)
            v = np.array([be._d.qvel[a : a + 6] for a in be._item_v])
            assert np.linalg.norm(v[:, :3], axis=1).max() < 0.01  # settle_velocity
    finally:
        be.close()


def test_settle_timestep_is_checked():
    reg = get_registry()
    with pytest.raises(ConfigError, match="settle_timestep"):
        reg.create("backends", "mujoco", {"settle_timestep": 0.05})
