"""Simulator-neutral arm motion for grasp execution: straight-line Cartesian paths of the TCP
through the UR5's IK, and the top-down approach every backend uses."""

from __future__ import annotations

import math

import numpy as np

from .physics import APPROACH_DISTANCE
from .robot import T_WORLD_BASE, flange_from_tcp, ik

__all__ = ["cartesian_path", "plan_approach"]


def cartesian_path(T0: np.ndarray, T1: np.ndarray, steps: int, q0: np.ndarray) -> list[np.ndarray]:
    """Joint configurations moving the TCP from ``T0`` to ``T1`` (positions interpolated with a
    smooth cosine profile, orientation of ``T1``), each solved by IK seeded with the previous
    one starting from ``q0``. Raises ``ValueError`` when a waypoint is out of reach."""
    qs, q = [], q0
    for k in range(1, steps + 1):
        a = 0.5 - 0.5 * math.cos(math.pi * k / steps)  # smooth start and stop
        T = T1.copy()
        T[:3, 3] = (1 - a) * T0[:3, 3] + a * T1[:3, 3]
        q = ik(flange_from_tcp(T), q, base=T_WORLD_BASE)
        qs.append(q)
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
