"""benchmarks/bench_fge.py's fair baseline computes FGE's maps: on a tiny image (the templates
and the smoothing reach well past its border), :func:`fair_maps` / :func:`fair_best` against a
plain float64 reference written from the definition -- the images padded explicitly (zero for
contact, one for collision where outside the image counts as collision), every kernel cell
summed by shifted slices, and the smoothing by the full 2-D kernel ``w w^T`` over the zero-padded
map. Only :func:`rotated_kernels` (the pixel-grid templates) is shared. Nothing is timed here."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gentlegrasp_fge import box3_widths, gaussian_weights
from gentlegrasp_fge._engine import LevelSpec
from gentlegrasp_fge._templates import HandTemplates

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bench():
    env = dict(os.environ)  # bench_fge sets OMP / BLAS thread variables at import
    sys.path.insert(0, str(BENCH))
    try:
        yield importlib.import_module("bench_fge")
    finally:
        sys.path.remove(str(BENCH))
        os.environ.clear()
        os.environ.update(env)


def _correlate(img: np.ndarray, K: np.ndarray, outside: float) -> np.ndarray:
    """sum_{dy,dx} K[dy, dx] img[y + dy - r, x + dx - r], ``outside`` beyond the image."""
    r = K.shape[0] // 2
    H, W = img.shape
    p = np.pad(img.astype(np.float64), r, constant_values=outside)
    out = np.zeros((H, W))
    for dy, dx in zip(*np.nonzero(K), strict=True):
        out += K[dy, dx] * p[dy : dy + H, dx : dx + W]
    return out


def _reference_maps(bench, prep, kind, *, outside_collision, slip):
    out = []
    for level, lv in enumerate(prep.levels):
        T = lv.templates
        it = prep.contacts[level].astype(np.float64)
        ic = prep.collisions[level].astype(np.float64)
        for k in range(T.orientations):
            Kt, Kc = bench.rotated_kernels(T, float(T.angles[k]))
            At = _correlate(it, Kt, 0.0)
            Ac = _correlate(ic, Kc, 1.0 if outside_collision else 0.0)
            C = (At >= max(1, lv.min_contact_px)) & (Ac == 0)
            if slip is not None:
                nc = _correlate(ic, Kt, 1.0 if outside_collision else 0.0)
                C &= (nc - At) <= slip * nc + 1e-3
            if kind == "graspability":
                if lv.smoothing == "box3":
                    w = np.ones(1)
                    for b in box3_widths(lv.sigma_px):
                        w = np.convolve(w, np.ones(b))
                else:
                    w = gaussian_weights(lv.sigma_px)[0].astype(np.float64)
                G = _correlate(C.astype(np.float64), np.outer(w, w), 0.0)
                score = np.where(C, G / w.sum() ** 2, -1.0)
            else:
                sst = prep.stiffness.astype(np.float64) * it
                Ast = _correlate(sst, Kt, 0.0)
                if kind == "g_st":
                    score = np.where(C, Ast / T.contact_area, -1.0)
                else:
                    n = _correlate((sst > 0).astype(np.float64), Kt, 0.0)
                    score = np.where(C, np.divide(Ast, n, out=np.zeros_like(n), where=n > 0), -1.0)
            out.append((level, k, score))
    return out


def _prep(seed: int, smoothing: str):
    rng = np.random.default_rng(seed)
    H, W = 23, 30  # the templates reach 8 px, the box3 smoothing 8 px: past half the image
    levels, contacts, collisions = [], [], []
    for half_opening in (4, 3):
        T = HandTemplates(half_opening, 1, 2, 6, 1000.0, 0.01)
        levels.append(LevelSpec(T, min_contact_px=5, sigma_px=3.0, smoothing=smoothing))
        ic = rng.random((H, W)) < 0.03
        contacts.append((rng.random((H, W)) < 0.7) & ~ic)
        collisions.append(ic)
    stiff = np.round(rng.random((H, W)) * 255) / 255
    stiff[rng.random((H, W)) < 0.2] = 0
    return SimpleNamespace(
        levels=levels, contacts=contacts, collisions=collisions, stiffness=stiff.astype(np.float32)
    )


@pytest.mark.parametrize("outside_collision", [True, False])
@pytest.mark.parametrize("slip", [None, 0.5])
@pytest.mark.parametrize(
    "kind, smoothing",
    [
        ("graspability", "box3"),
        ("graspability", "gaussian"),
        ("g_st", "box3"),
        ("mean_stiffness", "box3"),
    ],
)
def test_fair_maps_and_best_match_a_direct_reference(
    bench, kind, smoothing, slip, outside_collision
):
    kw = dict(outside_collision=outside_collision, slip=slip)
    for seed in range(3):
        prep = _prep(seed, smoothing)
        ref = _reference_maps(bench, prep, kind, **kw)
        got = list(bench.fair_maps(prep, kind, **kw))
        assert [g[:2] for g in got] == [r[:2] for r in ref]
        for (level, k, s), (_, _, r) in zip(got, ref, strict=True):
            assert s.dtype == np.float32
            np.testing.assert_array_equal(s < 0, r < 0, err_msg=f"feasible cells {level}/{k}")
            np.testing.assert_allclose(s, r, rtol=2e-6, atol=1e-7, err_msg=f"{level}/{k}")
        assert any((r >= 0).any() for *_, r in ref)  # something is graspable
        top = max(float(r.max()) for *_, r in ref)
        best, probed = bench.fair_best(prep, kind, **kw, probe=(0, 1, 11, 15))
        level, k, row, col = best[1:]
        assert best[0] == pytest.approx(top, rel=2e-6)
        assert ref[level * 6 + k][2][row, col] == pytest.approx(top, rel=2e-6)
        assert probed == pytest.approx(float(ref[1][2][10:13, 14:17].max()), rel=2e-6, abs=1e-7)


def test_agrees_bounds_the_score_difference_at_our_point(bench):
    fair = (0.50, 0, 3, 10, 10)  # the baseline's best: score, level, orientation, row, col
    right = (0.52, 0, 3, -1, 4)  # ours there, 4 % off: the rasterisation difference
    assert bench.agrees(right, fair, 0.50)
    assert bench.rel_diff_at_ours(right, 0.50) == pytest.approx(0.02 / 0.52)
    # the right grasp with score values 1.5x too large (a scale bug) passed before review 26
    assert not bench.agrees((0.75, 0, 3, -1, 4), fair, 0.50)
    assert not bench.agrees(right, fair, 0.40)  # 20 % below the baseline's maximum
    assert not bench.agrees(right, fair, -1.0)  # infeasible for the baseline
    assert bench.agrees(None, None, None) and not bench.agrees(right, None, None)
