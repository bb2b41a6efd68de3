"""UR5 kinematics against the DH closed form; IK round trips; gripper and camera mounts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp.world import robot as rb
from gentlegrasp.world import sr305_intrinsics


def _dh_reference(q):
    """Independent DH product: Rz(theta) . Tz(d) . Tx(a) . Rx(alpha), built from elementary
    matrices with the published UR5 parameters typed in again."""
    d = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823]
    a = [0, -0.425, -0.39225, 0, 0, 0]
    al = [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0]

    def Rz(t):
        M = np.eye(4)
        M[:2, :2] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
        return M

    def Rx(t):
        M = np.eye(4)
        M[1:3, 1:3] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
        return M

    def Tr(x, y, z):
        M = np.eye(4)
        M[:3, 3] = [x, y, z]
        return M

    T = np.eye(4)
    for i in range(6):
        T = T @ Rz(q[i]) @ Tr(0, 0, d[i]) @ Tr(a[i], 0, 0) @ Rx(al[i])
    return T


def test_fk_matches_dh_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 6)
        np.testing.assert_allclose(rb.fk(q), _dh_reference(q), atol=1e-12)


def test_fk_zero_configuration_known_position():
    # at q = 0 the UR5 flange sits at (a2 + a3, -(d4 + d6), d1 - d5)
    T = rb.fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [-0.81725, -0.19145, 0.089159 - 0.09465], atol=1e-12)


def test_fk_with_base_pose():
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.5, 0.1])
    np.testing.assert_allclose(
        rb.fk(q, base=rb.T_WORLD_BASE), rb.T_WORLD_BASE @ rb.fk(q), atol=1e-12
    )


def test_analytic_ik_all_solutions_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = rng.uniform(-math.pi, math.pi, 6)
        T = rb.fk(q)
        sols = rb.ik_analytic(T)
        assert len(sols) >= 2
        for s in sols:
            np.testing.assert_allclose(rb.fk(s), T, atol=1e-8)
        # the generating configuration is among them (up to 2 pi)
        diff = np.abs((sols - q + math.pi) % (2 * math.pi) - math.pi).max(axis=1)
        assert diff.min() < 1e-6


def test_ik_nearest_seed_and_limits():
    rng = np.random.default_rng(2)
    for _ in range(30):
        q = rb.HOME_Q + rng.uniform(-0.3, 0.3, 6)
        q2 = rb.ik(rb.fk(q), q)
        np.testing.assert_allclose(q2, q, atol=1e-6)
        assert np.all(q2 >= rb.JOINT_LIMITS[:, 0]) and np.all(q2 <= rb.JOINT_LIMITS[:, 1])


def test_ik_world_frame_and_unreachable():
    T = rb.fk(rb.HOME_Q, base=rb.T_WORLD_BASE)
    q = rb.ik(T, rb.HOME_Q, base=rb.T_WORLD_BASE)
    np.testing.assert_allclose(rb.fk(q, base=rb.T_WORLD_BASE), T, atol=1e-6)
    far = T.copy()
    far[:3, 3] = [2.0, 0.0, 0.5]
    with pytest.raises(ValueError, match="out of the UR5's reach"):
        rb.ik(far, rb.HOME_Q, base=rb.T_WORLD_BASE)
    with pytest.raises(ValueError, match="6 finite angles"):
        rb.fk([0.0, 1.0])


def test_jacobian_matches_finite_differences():
    q = np.array([0.2, -1.1, 1.3, -0.7, 0.9, 0.4])
    J = rb.jacobian(q)
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        T1, T0 = rb.fk(q + dq), rb.fk(q - dq)
        np.testing.assert_allclose(J[:3, i], (T1[:3, 3] - T0[:3, 3]) / (2 * eps), atol=1e-6)
        dR = (T1[:3, :3] - T0[:3, :3]) / (2 * eps) @ rb.fk(q)[:3, :3].T
        w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
        np.testing.assert_allclose(J[3:, i], w, atol=1e-6)


def test_masses_and_geometry_are_realistic():
    np.testing.assert_allclose(rb.LINK_MASSES, [3.7, 8.393, 2.275, 1.219, 1.219, 0.1879])
    assert [lk.mass for lk in rb.ARM_LINKS[1:]] == list(rb.LINK_MASSES)
    upper = rb.ARM_LINKS[2]
    lengths = [s.size[1] for s in upper.shapes if s.kind == "cylinder"]
    assert max(lengths) == pytest.approx(0.425, abs=1e-9)  # tube spans the 0.425 m link
    gm = sum(lk.mass for lk in rb.GRIPPER_LINKS)
    assert gm == pytest.approx(rb.GRIPPER_MASS)
    for lk in rb.ARM_LINKS + rb.GRIPPER_LINKS:
        com, inertia = lk.mass_properties()
        ev = np.linalg.eigvalsh(inertia)
        assert ev.min() > 0
        assert ev[0] + ev[1] >= ev[2] - 1e-12  # triangle inequality of principal moments


def test_gripper_stroke_and_force():
    lo, hi = rb.finger_joint_range()
    assert (lo, hi) == (0.0, 0.07)
    assert rb.GRIPPER.force_min == 10.0 and rb.GRIPPER.force_max == 125.0
    # TCP and camera look along the flange z axis
    np.testing.assert_allclose(rb.TCP_FROM_FLANGE[:3, :3], np.eye(3))
    np.testing.assert_allclose(rb.CAMERA_FROM_FLANGE[:3, 2], [0, 0, 1])


def test_fingers_stay_out_of_the_camera_view():
    K = sr305_intrinsics()
    T_cam_flange = np.linalg.inv(rb.CAMERA_FROM_FLANGE)
    lo, hi = rb.finger_joint_range()
    seen = 0
    for sign, link in ((-1, rb.GRIPPER_LINKS[1]), (1, rb.GRIPPER_LINKS[2])):
        for opening in (lo, hi):
            for s in link.shapes:
                h = np.array(s.size)
                corners = (
                    np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h
                )
                pts = corners + s.pose[:3, 3] + [sign * opening, 0, 0]
                pts = pts + rb.FINGER_JOINT_ORIGIN[:3, 3]
                pc = pts @ T_cam_flange[:3, :3].T + T_cam_flange[:3, 3]
                v = K.fy * pc[:, 1] / pc[:, 2] + K.cy
                seen += int(np.sum((v >= 0) & (v < K.height)))
    assert seen == 0


def test_observation_pose_reachable_from_home():
    from gentlegrasp.world import observation_camera_pose

    T_cam = observation_camera_pose()
    q = rb.ik(rb.flange_from_camera(T_cam), rb.HOME_Q, base=rb.T_WORLD_BASE)
    T = rb.fk(q, base=rb.T_WORLD_BASE) @ rb.CAMERA_FROM_FLANGE
    np.testing.assert_allclose(T, T_cam, atol=1e-6)
    np.testing.assert_allclose(q, rb.HOME_Q, atol=2e-3)
