"""Cartesian paths and the top-down approach reach their poses (checked with forward kinematics)."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.world import HOME_Q, T_WORLD_BASE, TCP_FROM_FLANGE, fk
from gentlegrasp.world.motion import cartesian_path, plan_approach
from gentlegrasp.world.physics import APPROACH_DISTANCE


def _tcp(q):
    return fk(q, base=T_WORLD_BASE) @ TCP_FROM_FLANGE


def _down(x, y, z):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach axis (z) points down
    T[:3, 3] = [x, y, z]
    return T


def test_plan_approach_starts_above_and_ends_at_the_grasp():
    T = _down(0.0, 0.0, 0.05)
    q_pre, path = plan_approach(T, np.asarray(HOME_Q, float), 12)
    assert len(path) == 12
    pre = _tcp(q_pre)
    assert np.allclose(pre[:3, 3], T[:3, 3] + [0, 0, APPROACH_DISTANCE], atol=1e-5)
    assert np.allclose(_tcp(path[-1]), T, atol=1e-5)
    # the TCP moves monotonically down a straight vertical line
    zs = [_tcp(q)[2, 3] for q in path]
    assert all(a >= b - 1e-9 for a, b in zip(zs, zs[1:], strict=False))
    assert max(np.abs(_tcp(q)[:2, 3] - T[:2, 3]).max() for q in path) < 1e-5


def test_cartesian_path_out_of_reach_raises():
    with pytest.raises(ValueError):
        cartesian_path(_down(0.0, 0.0, 0.05), _down(3.0, 0.0, 0.05), 4, np.asarray(HOME_Q, float))
