"""Building an FGE scorer pays the engine's one-time check (so the first frame does not)."""

from __future__ import annotations

from gentlegrasp_fge import _lattice
from gentlegrasp_fge._scorer import FGEScorer, StiffnessFGEScorer


def test_building_a_scorer_runs_the_engines_one_time_check():
    for cls in (FGEScorer, StiffnessFGEScorer):
        _lattice._warp_affine_is_exact.cache_clear()
        cls()
        info = _lattice._warp_affine_is_exact.cache_info()
        assert info.currsize == 1 and info.misses == 1  # computed at build, before any score
        cls()
        assert _lattice._warp_affine_is_exact.cache_info().misses == 1  # only once
