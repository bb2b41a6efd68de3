"""Paper metrics against explicit-loop references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp import GraspCandidate
from gentlegrasp.metrics import deformation_rate, grasp_region_mask, mean_of_stiffness


def _brute_mean(c: GraspCandidate, S: np.ndarray, ppm: float, fw: float, contact=None) -> float:
    """Eqs 13-14 by loops: s = S (times I_t when given) over the pixels whose centres lie in the
    rectangle between the open fingers."""
    if contact is not None:
        S = S * contact
    total, R = 0.0, 0
    for r in range(S.shape[0]):
        for q in range(S.shape[1]):
            dx, dy = q - c.col, r - c.row
            a = dx * math.cos(c.angle) + dy * math.sin(c.angle)
            b = -dx * math.sin(c.angle) + dy * math.cos(c.angle)
            if abs(a) <= c.opening * ppm / 2 + 1e-9 and abs(b) <= fw * ppm / 2 + 1e-9:
                total += S[r, q]
                R += S[r, q] > 0
    return total / R if R else 0.0


@pytest.mark.parametrize("angle_deg", [0, 30, 45, 90, 135])
def test_mean_of_stiffness_matches_loops(angle_deg):
    rng = np.random.default_rng(angle_deg)
    S = rng.uniform(0, 1, (40, 50)).astype(np.float32)
    S[S < 0.3] = 0  # background holes
    c = GraspCandidate(20, 25, math.radians(angle_deg), 0.06, 0.4, 1.0)
    got = mean_of_stiffness(c, S, px_per_m=400, finger_width=0.02)
    assert got == pytest.approx(_brute_mean(c, S, 400, 0.02), abs=1e-6)
    It = rng.random(S.shape) < 0.7
    got = mean_of_stiffness(c, S, px_per_m=400, finger_width=0.02, contact=It)
    assert got == pytest.approx(_brute_mean(c, S, 400, 0.02, It), abs=1e-6)


def test_region_shape_and_known_answer():
    c = GraspCandidate(10, 10, 0.0, 0.010, 0.4, 1.0)  # 10 mm at 1000 px/m = 10 px long
    m = grasp_region_mask((21, 21), c, px_per_m=1000, finger_width=0.004)
    assert m.sum() == 11 * 5  # columns 5..15, rows 8..12
    S = np.zeros((21, 21), np.float32)
    S[:, 5:10] = 0.4  # half object, soft
    S[:, 10:16] = 0.0
    assert mean_of_stiffness(c, S, px_per_m=1000, finger_width=0.004) == pytest.approx(0.4)
    assert mean_of_stiffness(c, np.zeros_like(S), px_per_m=1000, finger_width=0.004) == 0.0
    with pytest.raises(ValueError, match="contact: expected shape"):
        mean_of_stiffness(c, S, px_per_m=1000, finger_width=0.004, contact=np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="finger_width"):
        mean_of_stiffness(c, S, px_per_m=1000, finger_width=-0.004)


def test_deformation_rate():
    assert deformation_rate(0.1, 0.09) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="l_c must be > 0"):
        deformation_rate(0.0, 0.0)


@pytest.mark.parametrize("row, col", [(1, 2), (38, 48), (0, 49), (20, 0)])
@pytest.mark.parametrize("angle_deg", [0, 17, 60, 90, 151])
def test_regions_cut_by_the_image_border_match_loops(row, col, angle_deg):
    """The region is evaluated on its bounding box only: near the border the box is clipped."""
    rng = np.random.default_rng(row * 100 + col)
    S = rng.uniform(0, 1, (40, 50)).astype(np.float32)
    S[S < 0.3] = 0
    c = GraspCandidate(row, col, math.radians(angle_deg), 0.05, 0.4, 1.0)
    got = mean_of_stiffness(c, S, px_per_m=500, finger_width=0.013)
    assert got == pytest.approx(_brute_mean(c, S, 500, 0.013), abs=1e-6)
