"""Simulator-neutral arm motion for grasp execution: straight-line Cartesian paths of the TCP
through the UR5's IK, and the top-down approach every backend uses."""

from __future__ import annotations

import numpy as np

from .physics import APPROACH_DISTANCE
from .robot import T_WORLD_BASE, flange_from_tcp, ik, ik_solutions

__all__ = ["IK_SPACING", "MAX_JOINT_STEP", "cartesian_path", "plan_approach"]


#: Largest TCP distance (m) between two waypoints solved by IK; the joints of the waypoints in
#: between are interpolated (along the path parameter). On these straight, short paths the TCP
#: then leaves the line by < 1 um, and a 0.15 m lift needs ~50 IK solves instead of 375.
IK_SPACING = 0.003
#: Largest joint change (rad) between two solved waypoints of a path. Waypoints 3 mm apart move
#: a joint by ~0.02 rad; a larger step means IK left the arm's branch (the branch ran out of
#: reach, e.g. the arm stretched straight) and the kinematic arm would jump across the
#: workspace in one step, flinging what the fingers hold.
MAX_JOINT_STEP = 0.5


def cartesian_path(
    T0: np.ndarray, T1: np.ndarray, steps: int, q0: np.ndarray, *, ik_spacing: float = IK_SPACING
) -> list[np.ndarray]:
    """Joint configurations moving the TCP from ``T0`` to ``T1`` (positions interpolated with a
    smooth cosine profile, orientation of ``T1``): waypoints at most ``ik_spacing`` m apart
    are solved by IK (seeded with the previous solution, starting from ``q0``), the ones in
    between interpolated in joint space along the path parameter. Raises ``ValueError`` when a
    waypoint is out of reach or its solution leaves the branch (a joint moves more than
    :data:`MAX_JOINT_STEP` from the previous waypoint's solution)."""
    a = 0.5 - 0.5 * np.cos(np.pi * np.arange(0, steps + 1) / steps)  # smooth start and stop
    length = float(np.linalg.norm(np.asarray(T1)[:3, 3] - np.asarray(T0)[:3, 3]))
    solve, last = [], 0
    for k in range(1, steps + 1):  # greedy: the next waypoint would be too far from the last
        if k == steps or ik_spacing <= 0 or (a[k + 1] - a[last]) * length > ik_spacing:
            solve.append(k)
            last = k
    solved: dict[int, np.ndarray] = {0: np.asarray(q0, dtype=np.float64)}
    q = solved[0]
    for k in solve:
        T = T1.copy()
        T[:3, 3] = (1 - a[k]) * T0[:3, 3] + a[k] * T1[:3, 3]
        q_prev = q
        q = ik(flange_from_tcp(T), q, base=T_WORLD_BASE)
        step = float(np.max(np.abs(q - q_prev)))
        if step > MAX_JOINT_STEP:
            raise ValueError(
                f"cartesian path: the arm leaves its IK branch at TCP {np.round(T[:3, 3], 3).tolist()} m "
                f"(a joint would jump {step:.2f} rad)"
            )
        solved[k] = q
    keys = sorted(solved)
    qs = []
    j = 0
    for k in range(1, steps + 1):
        while keys[j + 1] < k:
            j += 1
        k0, k1 = keys[j], keys[j + 1]
        if k == k1:
            qs.append(solved[k1])
            continue
        w = (a[k] - a[k0]) / max(a[k1] - a[k0], 1e-12)
        qs.append((1 - w) * solved[k0] + w * solved[k1])
    return qs


def plan_approach(
    T_tcp: np.ndarray, q_seed: np.ndarray, steps: int, *, lift: float = 0.0
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The pre-grasp configuration ``APPROACH_DISTANCE`` back along the grasp's approach axis
    (its z) and the descent path from there to ``T_tcp``.

    The pre-grasp configuration is the first of :func:`gentlegrasp.world.robot.ik_solutions`
    (seeded with ``q_seed``) from which the descent and, with ``lift`` > 0 (m), a straight lift
    of that height above ``T_tcp`` stay on one IK branch: near the reach limit the nearest
    branch runs out during the lift and the arm would jump. Raises ``ValueError`` when out of
    reach (no solution, or none whose paths stay on a branch)."""
    T_pre = T_tcp.copy()
    T_pre[:3, 3] -= APPROACH_DISTANCE * T_tcp[:3, 2]
    sols = ik_solutions(flange_from_tcp(T_pre), q_seed, base=T_WORLD_BASE)
    if not sols:  # near a singular configuration: the numeric solution (or its error)
        sols = [ik(flange_from_tcp(T_pre), q_seed, base=T_WORLD_BASE)]
    T_up = T_tcp.copy()
    T_up[2, 3] += lift
    err: ValueError | None = None
    for q_pre in sols:
        try:
            descend = cartesian_path(T_pre, T_tcp, steps, q_pre)
            if lift > 0:
                cartesian_path(T_tcp, T_up, max(2, int(np.ceil(lift / IK_SPACING))), descend[-1])
        except ValueError as e:
            err = e
            continue
        return q_pre, descend
    assert err is not None
    raise err
