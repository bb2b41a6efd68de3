"""The fast paths of depth preprocessing give NumPy's / the formula's values bit for bit:
``percentile`` against ``np.percentile``, the emphases against their formulas written out with
``np.percentile``."""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest

from gentlegrasp.preprocess import (
    _median,
    contrast_emphasis,
    fit_support_plane,
    height_emphasis,
    kth_smallest,
    percentile,
    support_depth,
)


def _arrays(rng: np.random.Generator):
    """Large 1-D arrays of several kinds: uniform, heavy ties, float64, a constant half."""
    for n in (8192, 20011, 65536, 307200):
        yield rng.random(n).astype(np.float32)
        yield np.round(rng.normal(0.5, 0.1, n), 3).astype(np.float32)  # many equal values
        yield rng.exponential(1.0, n)  # float64, skewed
        half = np.full(n // 2, 0.7, np.float32)
        yield np.concatenate([half, rng.random(n - n // 2).astype(np.float32)])


def test_percentile_is_numpys_bit_for_bit():
    rng = np.random.default_rng(3)
    cases = [
        (x, q)
        for x in _arrays(rng)
        for q in (0.5, 1.0, 50.0, 95.0, 99.0, 99.9, float(rng.uniform(0, 100)))
    ]
    want = [np.percentile(x, q) for x, q in cases]
    with mock.patch.object(np, "percentile", wraps=np.percentile) as fallback:
        got = [percentile(x, q) for x, q in cases]
    # every case took the fast path (the comparison would be vacuous otherwise)
    assert fallback.call_count == 0
    for (x, q), w, g in zip(cases, want, got, strict=True):
        assert g == w and np.asarray(g).dtype == np.asarray(w).dtype, (x.size, x.dtype, q)


def test_percentile_edges_fall_back_to_numpy():
    rng = np.random.default_rng(4)
    small = rng.random(100).astype(np.float32)
    big = rng.random(10000).astype(np.float32)
    for x, q in ((small, 95.0), (big, 0.0), (big, 100.0)):
        assert percentile(x, q) == np.percentile(x, q)


def test_kth_smallest_is_numpys_partition():
    rng = np.random.default_rng(5)
    cases = []
    for x in _arrays(rng):
        n = x.size
        for k in (n // 100, n // 2, n - 1 - n // 100, int(rng.integers(n // 100, n - n // 100))):
            cases.append((x, k))
        holed = x.copy()  # NaN ranks last, as in np.partition: the ranks below it are the numbers'
        holed[rng.random(n) < 0.01] = np.nan
        numbers = int(np.count_nonzero(~np.isnan(holed)))
        cases += [(holed, numbers - 1 - n // 100), (holed, n // 3)]
    with mock.patch.object(np, "partition", wraps=np.partition) as fallback:
        got = [kth_smallest(x, k) for x, k in cases]
    assert fallback.call_count == 0  # every case took the band path
    for (x, k), g in zip(cases, got, strict=True):
        w = np.partition(x, k)[k]
        assert g == w and np.asarray(g).dtype == np.asarray(w).dtype, (x.size, x.dtype, k)
    # the ends of the ranks and small arrays (np.partition's answer by the fallback)
    x = rng.random(20000).astype(np.float32)
    for y, k in ((x, 0), (x, 1), (x, 19998), (x, 19999), (x[:100], 37)):
        assert kth_smallest(y, k) == np.partition(y, k)[k]


def test_median_is_numpys_bit_for_bit():
    rng = np.random.default_rng(6)
    for n in (1, 2, 3, 10, 999, 1000, 4096, 4097):
        signed_zeros = np.where(rng.random(n) < 0.5, -0.0, 0.0)  # np.mean makes -0.0 0.0
        for x in (
            rng.normal(size=n),
            np.round(rng.normal(size=n), 1),
            -rng.exponential(size=n),
            signed_zeros,
        ):
            w = np.median(x)
            g = _median(x)
            assert np.float64(g).tobytes() == np.float64(w).tobytes(), (n, g, w)
    with_nan = rng.normal(size=50)
    with_nan[7] = np.nan
    assert np.isnan(_median(with_nan))


def _scene(H: int, W: int, seed: int) -> np.ndarray:
    """A tilted table at ~0.5 m with two boxes and scattered missing pixels, (H, W) float32 m."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    d = (0.5 + 0.0002 * (v - H / 2) + 0.00005 * (u - W / 2)).astype(np.float32)
    d[H // 4 : H // 2, W // 4 : W // 2] -= np.float32(0.06)
    d[H // 2 : 3 * H // 4, W // 2 : 5 * W // 8] -= np.float32(0.15)
    d += rng.normal(0, 0.001, d.shape).astype(np.float32)
    d[rng.random(d.shape) < 0.01] = np.nan
    return d


@pytest.mark.parametrize(
    "shape, holes", [((256, 256), True), ((480, 640), True), ((240, 320), False)]
)
def test_height_emphasis_is_its_formula(shape, holes):
    d = _scene(*shape, seed=1)
    if not holes:  # an inpainted frame: every pixel finite
        d = np.where(np.isfinite(d), d, np.float32(0.5))
    finite = np.isfinite(d)
    coef = fit_support_plane(d)
    H, W = shape
    u, v = np.arange(W, dtype=np.float32)[None, :], np.arange(H, dtype=np.float32)[:, None]
    wp = np.float32(coef[0]) * u + np.float32(coef[1]) * v + np.float32(coef[2])
    plane = (np.float32(1.0) / np.maximum(wp, np.float32(1e-6))).astype(np.float32)
    assert np.array_equal(support_depth(d, coef), plane)
    # plane mode, written out with np.percentile (docs: support offset = the 95th percentile
    # of the depth relative to the fitted plane)
    base = support_depth(d, fit_support_plane(d))
    base = base + np.float32(np.percentile((d - base)[finite], 95.0))
    want = np.clip((base - np.where(finite, d, base)) / np.float32(0.3), 0.0, 1.0)
    assert np.array_equal(height_emphasis(d, range_m=0.3), want.astype(np.float32))
    level = float(np.percentile(d[finite], 95.0))
    want = np.clip((level - np.nan_to_num(d, nan=level)) / 0.3, 0.0, 1.0).astype(np.float32)
    assert np.array_equal(height_emphasis(d, range_m=0.3, support="percentile"), want)


def test_contrast_emphasis_is_its_formula():
    d = _scene(240, 320, seed=2)
    lo, hi = np.percentile(d[np.isfinite(d)], [1.0, 99.0])
    want = np.clip(np.nan_to_num((float(hi) - d) / max(float(hi - lo), 1e-6), nan=0.0), 0, 1)
    assert np.array_equal(contrast_emphasis(d), want.astype(np.float32))


def _all_passes(img: np.ndarray, holes: np.ndarray, n: int) -> np.ndarray:
    """Oliveira's kernel over the hole pixels, all ``n`` Jacobi passes, written out: the 8
    neighbours in raster order (zero centre skipped), border pixels repeated."""
    a, b = np.float32(0.073235), np.float32(0.176765)
    H, W = img.shape
    ys, xs = np.nonzero(holes)
    nbrs, wts = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == dx == 0:
                continue
            nbrs.append(np.clip(ys + dy, 0, H - 1) * W + np.clip(xs + dx, 0, W - 1))
            wts.append(a if dy and dx else b)
    idx, w = np.stack(nbrs), np.array(wts, np.float32)
    out = img.copy()
    flat, at = out.reshape(-1), ys * W + xs
    for _ in range(n):
        flat[at] = w @ np.take(flat, idx)
    return out


@pytest.mark.parametrize(
    "seed, big, stops",
    [
        (0, False, True),  # reaches a float32 fixed point after ~23 passes
        (11, False, True),  # ends in a 2-cycle of the last bits after ~22 passes
        (0, True, False),  # a 16 x 20 hole: still moving after 300 passes
    ],
)
def test_diffusion_stops_early_with_the_bits_of_all_passes(seed, big, stops):
    """The sparse diffusion stops at a repeated state and returns what every pass would."""
    from gentlegrasp.preprocess import _diffuse_sparse

    rng = np.random.default_rng(seed)
    img = (0.5 + 0.05 * rng.random((48, 64))).astype(np.float32)
    holes = rng.random(img.shape) < 0.04
    holes[5:7, 5:8] = holes[0, 10:12] = holes[47, 63] = True  # small clusters, border holes
    if big:
        holes[20:36, 25:45] = True
    for n in (1, 3, 4, 7, 40, 299, 300):
        got = img.copy()
        with mock.patch.object(np, "take", wraps=np.take) as take:
            _diffuse_sparse(got, *np.nonzero(holes), n)
        want = _all_passes(img, holes, n)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), n
        if n >= 299:  # the early stop was (or was not) taken
            assert (take.call_count < n) == stops, take.call_count
