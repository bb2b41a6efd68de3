"""Local compliance in MuJoCo: contact parameters that make a pad obey ``F = k(s) * depth``.

MuJoCo's soft contacts are not springs in N/m. For a contact row with penetration ``r``
(positive), impedance ``d`` (``solimp`` with ``dmin = dmax = d``) and a direct ``solref =
(-K_ref, -B_ref)``, the solver uses the reference acceleration ``aref = -b v - k d r`` with
``k = K_ref / d**2``, ``b = B_ref / d``, and the regulariser ``R = (1 - d) / d * A`` where ``A``
is the row's ``efc_diagA`` (for a contact, the summed translational inverse weights
``body_invweight0`` of the two bodies, a constant of the pair). At rest every active row has zero
constraint-space acceleration, so its force is ``f = aref / R = K_ref r / ((1 - d) A)`` exactly,
whatever the coupling between rows. Hence

    K_ref = K_point * (1 - d) * A

gives each contact point the stiffness ``K_point`` N/m, and :func:`per_point_stiffness` makes
the pad as a whole obey ``F = k_pad * max(depth)``. (A bare ``solref = (-K, ...)`` with the
default ``solimp`` gives ``f = K r / ((1 - 0.95) A)``: a per-unit-mass law, the "0.42 F / K"
measured in issue 3.)

Dynamics: under a load F the row moves as ``m a = (1 - d) (F - K r)`` (with ``m = 1 / A``), so
``1 - d`` acts like an added mass; it is chosen so that ``omega dt <= OMEGA_DT`` keeps the
semi-implicit integration stable for hard parts, and ``B_ref = 2 zeta omega`` damps it.
"""

from __future__ import annotations

import math

import numpy as np

from gentlegrasp.world import per_point_stiffness

__all__ = ["OMEGA_DT", "pad_solref_solimp", "static_row_force"]

#: Largest omega * dt of the pad's contact oscillation (semi-implicit Euler is stable below 2).
OMEGA_DT = 0.35
#: Impedance range used for pad contacts.
D_MIN, D_MAX = 0.9, 0.9995


def pad_solref_solimp(
    k_pad: float,
    depths: np.ndarray,
    inv_weight: float,
    *,
    timestep: float,
    damping_ratio: float = 0.4,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Contact parameters for a pad pressing an item.

    Args:
        k_pad: the pad's stiffness (N/m), e.g. ``combined_pad_stiffness`` of its contacts.
        depths: (N,) penetration depths (m, positive = penetrating) of the pad's contact points.
        inv_weight: ``A``, the contact rows' ``efc_diagA`` (1/kg).
        timestep: physics step (s).
        damping_ratio: ``zeta`` of the pad's oscillation on the item.

    Returns:
        (solref (2,), solimp (5,), K_point N/m) for the pad geom.
    """
    if not (k_pad > 0 and inv_weight > 0 and timestep > 0):
        raise ValueError(
            f"pad_solref_solimp: expected positive k_pad, inv_weight and timestep, got "
            f"{k_pad}, {inv_weight}, {timestep}"
        )
    k_point = per_point_stiffness(k_pad, depths)
    one_minus_d = OMEGA_DT**2 / (timestep**2 * k_pad * inv_weight)
    d = float(np.clip(1.0 - one_minus_d, D_MIN, D_MAX))
    omega = math.sqrt(k_pad * (1.0 - d) * inv_weight)
    solref = np.array([-k_point * (1.0 - d) * inv_weight, -2.0 * damping_ratio * omega])
    solimp = np.array([d, d, 0.001, 0.5, 2.0])
    return solref, solimp, k_point


def static_row_force(k_ref: float, d: float, r: float, inv_weight: float) -> float:
    """Force (N) of one contact row at rest: ``K_ref r / ((1 - d) A)`` (see module docs)."""
    return k_ref * r / ((1.0 - d) * inv_weight)
