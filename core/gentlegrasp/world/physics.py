"""Physical constants and the local-compliance rule shared by the physics backends.

Local compliance (paper §5: the same grip force deforms soft parts more): each finger pad
presses the item's surface like a spring whose stiffness is the item's field at the contact,
``k = k_of_score(s)`` (N/m, :func:`gentlegrasp.world.catalog.k_of_score`). A pad held at force F
therefore sinks in by ``F / k(s)``; the opening shrinks by ``F / k(s_left) + F / k(s_right)``.

Simulators spread a contact over several points, each a spring of its own; the rule below
(:func:`per_point_stiffness`) gives each point the stiffness that makes the pad as a whole obey
``F = k * depth`` with ``depth`` the deepest penetration.
"""

from __future__ import annotations

import numpy as np

from .catalog import k_of_score

__all__ = [
    "APPROACH_DISTANCE",
    "CLOSE_SPEED",
    "ENV_FRICTION",
    "ITEM_FRICTION",
    "LIFT_HEIGHT",
    "PAD_FRICTION",
    "combined_pad_stiffness",
    "per_point_stiffness",
]

#: Coulomb friction coefficients (PyBullet multiplies the two bodies' values: pad-item 0.8,
#: item-table 0.48; MuJoCo takes the maximum unless configured otherwise).
PAD_FRICTION = 1.0
ITEM_FRICTION = 0.8
ENV_FRICTION = 0.6
#: Grasp motion: approach from this far above along the approach axis (m), close at this speed
#: per finger (m/s) until contact, lift by this much (m).
APPROACH_DISTANCE = 0.10
CLOSE_SPEED = 0.05
LIFT_HEIGHT = 0.15


def combined_pad_stiffness(scores: np.ndarray, depths: np.ndarray | None = None) -> float:
    """Stiffness (N/m) of one pad's contact: the depth-weighted mean of ``k_of_score`` over the
    contact points' scores (N,) (plain mean without depths, or when all depths are ~0)."""
    k = np.asarray(k_of_score(np.asarray(scores, dtype=np.float64)), dtype=np.float64).reshape(-1)
    if depths is None:
        return float(k.mean())
    w = np.clip(np.asarray(depths, dtype=np.float64).reshape(-1), 0, None)
    if w.sum() <= 1e-9:
        return float(k.mean())
    return float((w * k).sum() / w.sum())


def per_point_stiffness(k_pad: float, depths: np.ndarray) -> float:
    """Stiffness (N/m) to give each of a pad's N contact points (penetration ``depths`` (N,) m,
    positive = penetrating) so that their summed force is ``k_pad * max(depths)``.

    Equal depths give ``k_pad / N`` (PyBullet's measured F / (N K) per-point behaviour).
    """
    d = np.clip(np.asarray(depths, dtype=np.float64).reshape(-1), 0, None)
    n = max(1, d.size)
    if d.size == 0 or d.sum() <= 1e-9:
        return float(k_pad / n)
    return float(k_pad * d.max() / d.sum())


def close_report(
    *,
    steps: int,
    l_c: float | None,
    l_g: float | None,
    item: int | None,
    pad_depths: list[float],
    contact_info: list[tuple[float, float, int]] | None,
    force: float,
) -> dict:
    """The measurements of one constant-force close, as both backends report them:
    ``l_c`` / ``l_g`` (m), the held item, each pad's penetration and, from the compliance rule
    at first contact (``contact_info`` = per pad ``(k N/m, score, contact points)``), the pads'
    stiffness, scores and the predicted closure ``sum(F / k)``."""
    out: dict = {
        "close_steps": steps,
        "l_c": l_c,
        "l_g": l_g,
        "item": item,
        "pad_depth_m": pad_depths,
    }
    if contact_info is not None:
        out["pad_k_n_per_m"] = [c[0] for c in contact_info]
        out["pad_scores"] = [c[1] for c in contact_info]
        out["pad_contact_points"] = [c[2] for c in contact_info]
        out["predicted_closure_m"] = sum(force / c[0] for c in contact_info)
    return out
