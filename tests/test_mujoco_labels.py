"""The renderer's label decoding (segmentation colour -> geom id) equals the int64 formulation
it replaced, on the 8-bit fast path and on the wide fallback."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp_mujoco._render import decode_labels


def _reference(seg: np.ndarray, lut: np.ndarray) -> np.ndarray:
    s = seg.astype(np.int64)
    segid = s[..., 0] | (s[..., 1] << 8) | (s[..., 2] << 16)
    segid[(segid < 0) | (segid > len(lut) - 1)] = 0
    return lut[segid]


@pytest.mark.parametrize(
    ("n", "wide"),
    [(17, False), (256, False), (17, True), (300, True), (300, False)],
)
def test_decode_labels_equals_the_int64_formulation(n, wide):
    """Ids 0 .. 300 (past the table: background), a flipped (strided) view as the renderer
    passes it; green/blue bytes set (ids >= 256) only where ``wide``."""
    rng = np.random.default_rng(n)
    seg = np.zeros((40, 30, 3), np.uint8)
    seg[..., 0] = rng.integers(0, 256, (40, 30))
    if wide:
        seg[::7, ::5, 1] = rng.integers(0, 3, seg[::7, ::5, 1].shape)
        seg[0, 0, 2] = 1
    lut = np.full(n, -1, np.int32)
    lut[1:] = rng.permutation(10 * n)[: n - 1]
    view = seg[::-1]
    got = decode_labels(view, lut)
    assert got.dtype == np.int32 and got.shape == (40, 30)
    assert np.array_equal(got, _reference(view, lut))
    assert (got >= 0).any() and (got == -1).any()


def test_linearize_depth_equals_the_plain_formula():
    """The in-place depth linearisation gives the formula's float32 bits: z = (n f / (f - n)) /
    (b + n / (f - n)), NaN where the buffer is <= 0, not finite, or at the far plane."""
    from gentlegrasp_mujoco._render import FAR, NEAR, linearize_depth

    rng = np.random.default_rng(0)
    buf = rng.random((33, 40)).astype(np.float32)
    buf[::5, ::3] = 0.0
    buf[1, :4] = (-1.0, 1e-30, np.nan, 1.0)
    buf[2, :2] = (1e-6, 1.1e-6)  # near the far plane: z >= f (1 - 1e-6) is NaN
    n, f = float(np.float32(NEAR)), float(np.float32(FAR))
    b = buf[::-1].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (n * f / (f - n)) / (b + n / (f - n))
    z[(b <= 0.0) | ~np.isfinite(z) | (z >= f * (1 - 1e-6))] = np.nan
    ref = z.astype(np.float32)
    got = linearize_depth(buf[::-1], NEAR, FAR)
    assert got.dtype == np.float32 and np.isnan(got).any() and np.isfinite(got).any()
    assert np.array_equal(got, ref, equal_nan=True)
