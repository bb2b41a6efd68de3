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
