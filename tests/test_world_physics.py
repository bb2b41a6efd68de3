"""The per-contact compliance rule shared by the backends (closed-form checks)."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.world import combined_pad_stiffness, k_of_score, per_point_stiffness


def test_equal_depths_split_the_stiffness():
    # n points at the same depth d, each a spring K: total force n K d must equal k d
    for n in (1, 2, 3, 4):
        K = per_point_stiffness(10000.0, np.full(n, 0.003))
        assert K * n * 0.003 == pytest.approx(10000.0 * 0.003)


def test_unequal_depths_give_k_times_deepest():
    d = np.array([0.004, 0.001, 0.0025])
    K = per_point_stiffness(8000.0, d)
    assert K * d.sum() == pytest.approx(8000.0 * d.max())
    # points not (yet) penetrating do not count; no penetration at all splits evenly
    assert per_point_stiffness(8000.0, np.array([0.002, -0.001])) == pytest.approx(8000.0)
    assert per_point_stiffness(8000.0, np.zeros(4)) == pytest.approx(2000.0)


def test_combined_pad_stiffness():
    assert combined_pad_stiffness(np.array([0.3, 0.3])) == pytest.approx(k_of_score(0.3))
    k = combined_pad_stiffness(np.array([0.2, 0.9]), np.array([0.003, 0.001]))
    assert k == pytest.approx((3 * k_of_score(0.2) + k_of_score(0.9)) / 4)
