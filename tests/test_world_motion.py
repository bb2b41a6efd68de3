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


# --------------------------------------------------------------------------- IK branches
# Seen in the clutter evaluation (scene 0 of seed 0, an 8-item bin): top-down grasps over the
# bin's far half either hung the elbow among the items (elbow-down branch, the forearm pressed a
# gift box 100 mm above the grasp) or lifted on a branch that ran out of reach 0.1 m up, where
# IK switched branch and the kinematic arm jumped, throwing the held item (slip_lift ~150 mm).


def _down_at(x, y, z, yaw):
    T = _down(x, y, z)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ T[:3, :3]
    return T


def _elbow_above_line(q):
    """Elbow height (m) above the shoulder-wrist line, from the frame origins (own geometry)."""
    from gentlegrasp.world import fk_all

    Ts = fk_all(q)
    s, e, w = (Ts[i][:3, 3] for i in (1, 2, 3))
    d = w - s
    t = np.dot(e - s, d) / np.dot(d, d)
    return e[2] - (s + t * d)[2]


def test_ik_keeps_the_seeds_elbow_up_over_the_far_half_of_the_bin():
    from gentlegrasp.world import flange_from_tcp, ik

    assert _elbow_above_line(HOME_Q) > 0.05  # the observation pose is elbow-up
    T = _down(0.074, -0.055, 0.18 + APPROACH_DISTANCE)
    q = ik(flange_from_tcp(T), np.asarray(HOME_Q, float), base=T_WORLD_BASE)
    assert np.allclose(_tcp(q), T, atol=1e-5)
    assert _elbow_above_line(q) > 0.05
    from gentlegrasp.world import fk_all

    assert fk_all(q, base=T_WORLD_BASE)[2][2, 3] > 0.35  # well above the bin's items


def _max_step(qs):
    return max(float(np.max(np.abs(b - a))) for a, b in zip(qs, qs[1:], strict=False))


def test_cartesian_path_refuses_to_leave_its_branch():
    from gentlegrasp.world import flange_from_tcp, ik

    T0 = _down_at(0.06, -0.072, 0.18, -np.pi / 4)
    T1 = T0.copy()
    T1[2, 3] += 0.15
    # the branch nearest the observation pose (shoulder turned back, q1 ~ 2.8 rad) reaches the
    # grasp but stretches out ~0.1 m above it
    q0 = ik(flange_from_tcp(T0), np.asarray(HOME_Q, float), base=T_WORLD_BASE)
    assert q0[0] > 2.0
    with pytest.raises(ValueError, match="branch"):
        cartesian_path(T0, T1, 60, q0)


def test_plan_approach_picks_a_branch_that_can_also_lift():
    T = _down_at(0.06, -0.072, 0.18, -np.pi / 4)
    q_pre, path = plan_approach(T, np.asarray(HOME_Q, float), 48, lift=0.15)
    assert np.allclose(_tcp(path[-1]), T, atol=1e-5)
    assert _elbow_above_line(q_pre) > 0.05
    up = T.copy()
    up[2, 3] += 0.15
    lift = cartesian_path(T, up, 60, path[-1])
    assert np.allclose(_tcp(lift[-1]), up, atol=1e-5)
    assert _max_step([path[-1], *lift]) < 0.1  # smooth: no joint jumps anywhere on the lift
    # with no lift asked for, the approach is the plain nearest-branch one
    q_pre0, _ = plan_approach(T, np.asarray(HOME_Q, float), 48)
    assert not np.allclose(q_pre0, q_pre)
