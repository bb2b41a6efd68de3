"""The NMS ranking (``_engine._ranking``) is ``np.lexsort((lj, li, ang, level, -score))``, the
documented order, element for element: without ties (one sort by score), with tied scores (the
other keys packed into one integer), with -0.0 / 0.0 ties and with keys too wide to pack."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp_fge._engine import _ranking


@pytest.mark.parametrize("case", ["distinct", "ties", "signed_zeros", "wide", "empty"])
def test_ranking_is_the_five_key_lexsort(case):
    rng = np.random.default_rng(["distinct", "ties", "signed_zeros", "wide", "empty"].index(case))
    for _ in range(200):
        n = 0 if case == "empty" else int(rng.integers(1, 2000))
        score = rng.random(n)
        if case == "ties":
            score = np.round(score, int(rng.integers(1, 3)))
        elif case == "signed_zeros":
            score = np.where(rng.random(n) < 0.5, -0.0, 0.0)
        level, ang = rng.integers(0, 12, n), rng.integers(0, 16, n)
        span = 2**40 if case == "wide" else 600
        li, lj = rng.integers(-span, span, n), rng.integers(-span, span, n)
        if case == "wide":
            score = np.round(score, 1)
        want = np.lexsort((lj, li, ang, level, -score))
        assert np.array_equal(_ranking(score, level, ang, li, lj), want)
