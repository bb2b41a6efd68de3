"""Table-1 metrics against scikit-image and straightforward reference implementations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from gentlegrasp_pix2pix import mssim_regions, rmse_255, ssim_gaussian


def _pair(seed: int, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    r = np.random.default_rng(seed)
    gt = np.zeros(shape)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    for _ in range(4):  # piecewise-constant "stiffness tones"
        cy, cx, rad = r.uniform(0, shape[0]), r.uniform(0, shape[1]), r.uniform(5, 20)
        gt[(yy - cy) ** 2 + (xx - cx) ** 2 < rad**2] = 25.5 * r.integers(1, 11)
    pred = np.clip(gt + r.normal(0, 20, shape), 0, 255)
    return gt, pred


@pytest.mark.parametrize("shape", [(64, 64), (57, 83), (256, 256)])
def test_ssim_gaussian_matches_skimage(shape: tuple[int, int]) -> None:
    gt, pred = _pair(1, shape)
    want = structural_similarity(
        gt, pred, data_range=255, gaussian_weights=True, sigma=1.5, use_sample_covariance=False
    )
    assert ssim_gaussian(gt, pred) == pytest.approx(want, abs=1e-10)
    assert ssim_gaussian(gt, gt) == pytest.approx(1.0)


def _ssim_loops(x: list[float], y: list[float]) -> float:
    n = len(x)
    mx, my = sum(x) / n, sum(y) / n
    vx = sum((a - mx) ** 2 for a in x) / n
    vy = sum((b - my) ** 2 for b in y) / n
    cxy = sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / n
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    return (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))


def test_region_mssim_matches_plain_python() -> None:
    gt, pred = _pair(2, (53, 47))  # not divisible by 10: regions of 5/6 rows, 4/5 columns
    h, w = gt.shape
    # "evenly divided": the first n % 10 regions get one extra row (column).

    def bounds(n: int) -> list[tuple[int, int]]:
        base, extra = divmod(n, 10)
        out, start = [], 0
        for i in range(10):
            size = base + (1 if i < extra else 0)
            out.append((start, start + size))
            start += size
        return out

    vals = []
    for r0, r1 in bounds(h):
        for c0, c1 in bounds(w):
            xs = [gt[i][j] for i in range(r0, r1) for j in range(c0, c1)]
            ys = [pred[i][j] for i in range(r0, r1) for j in range(c0, c1)]
            vals.append(_ssim_loops(xs, ys))
    assert len(vals) == 100
    assert mssim_regions(gt, pred) == pytest.approx(sum(vals) / 100, rel=1e-12)
    assert mssim_regions(gt, gt) == pytest.approx(1.0)


def test_rmse_255() -> None:
    gt, pred = _pair(3, (20, 30))
    want = math.sqrt(
        sum((a - b) ** 2 for a, b in zip(gt.ravel(), pred.ravel(), strict=True)) / gt.size
    )
    assert rmse_255(gt, pred) == pytest.approx(want, rel=1e-12)
    assert rmse_255(np.zeros((4, 4)), np.full((4, 4), 255.0)) == 255.0


def test_metric_shape_errors() -> None:
    with pytest.raises(ValueError, match="one shape"):
        rmse_255(np.zeros((4, 4)), np.zeros((4, 5)))
    with pytest.raises(ValueError, match="smaller than"):
        mssim_regions(np.zeros((8, 8)), np.zeros((8, 8)))
