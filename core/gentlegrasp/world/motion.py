"""Simulator-neutral arm motion for grasp execution: straight-line Cartesian paths of the TCP
through the UR5's IK, and the top-down approach every backend uses."""

from __future__ import annotations

import numpy as np

from .physics import APPROACH_DISTANCE
from .robot import T_WORLD_BASE, flange_from_tcp, ik

__all__ = ["IK_SPACING", "cartesian_path", "plan_approach"]


#: Largest TCP distance (m) between two waypoints solved by IK; the joints of the waypoints in
#: between are interpolated (along the path parameter). On these straight, short paths the TCP
#: then leaves the line by < 1 um, and a 0.15 m lift needs ~50 IK solves instead of 375.
IK_SPACING = 0.003


def cartesian_path(
    T0: np.ndarray, T1: np.ndarray, steps: int, q0: np.ndarray, *, ik_spacing: float = IK_SPACING
) -> list[np.ndarray]:
    """Joint configurations moving the TCP from ``T0`` to ``T1`` (positions interpolated with a
    smooth cosine profile, orientation of ``T1``): waypoints at most ``ik_spacing`` m apart
    are solved by IK (seeded with the previous solution, starting from ``q0``), the ones in
    between interpolated in joint space along the path parameter. Raises ``ValueError`` when a
    waypoint is out of reach."""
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
        q = ik(flange_from_tcp(T), q, base=T_WORLD_BASE)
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
    T_tcp: np.ndarray, q_seed: np.ndarray, steps: int
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The pre-grasp configuration ``APPROACH_DISTANCE`` back along the grasp's approach axis
    (its z) and the descent path from there to ``T_tcp``. Raises ``ValueError`` when out of reach."""
    T_pre = T_tcp.copy()
    T_pre[:3, 3] -= APPROACH_DISTANCE * T_tcp[:3, 2]
    q_pre = ik(flange_from_tcp(T_pre), q_seed, base=T_WORLD_BASE)
    return q_pre, cartesian_path(T_pre, T_tcp, steps, q_pre)
