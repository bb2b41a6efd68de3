"""Image-quality metrics of paper §4.1 on the 0-255 scale (NumPy only).

* :func:`rmse_255` — eq. (11): sqrt(mean((s - s_hat)^2)) over all M pixels.
* :func:`mssim_regions` — eq. (12): the image is divided into a ``grid`` x ``grid`` array of
  (as nearly as possible) equal rectangles (``np.array_split`` of rows and of columns; N = 100
  for grid=10) and SSIM is computed once per region from that region's global statistics
  (means, population variances and covariance over all its pixels), then averaged:

      SSIM(x, y) = (2 mu_x mu_y + C1)(2 sigma_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(sigma_x^2 + sigma_y^2 + C2))

  with C1 = (0.01 L)^2, C2 = (0.03 L)^2, L = 255.
* :func:`ssim_gaussian` — standard SSIM of Wang et al. (2004): local statistics under an
  11x11 Gaussian window (sigma 1.5, truncated at 3.5 sigma), population (not sample)
  covariance, same C1/C2, mean over the pixels whose window lies inside the image. Equal to
  ``skimage.metrics.structural_similarity(a, b, data_range=255, gaussian_weights=True,
  sigma=1.5, use_sample_covariance=False)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["region_ssim", "mssim_regions", "rmse_255", "ssim_gaussian"]

K1, K2 = 0.01, 0.03


def _pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(
            f"metrics: expected two (H, W) images of one shape, got {a.shape} and {b.shape}"
        )
    return a, b


def rmse_255(gt: np.ndarray, pred: np.ndarray) -> float:
    """Eq. (11) for two (H, W) images on the 0-255 scale."""
    a, b = _pair(gt, pred)
    return float(np.sqrt(np.mean((a - b) ** 2)))


def region_ssim(x: np.ndarray, y: np.ndarray, *, data_range: float = 255.0) -> float:
    """SSIM of two equally sized patches from their global statistics (population variances)."""
    x, y = _pair(x, y)
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    mx, my = x.mean(), y.mean()
    vx, vy = ((x - mx) ** 2).mean(), ((y - my) ** 2).mean()
    cxy = ((x - mx) * (y - my)).mean()
    return float((2 * mx * my + c1) * (2 * cxy + c2) / ((mx**2 + my**2 + c1) * (vx + vy + c2)))


def mssim_regions(
    gt: np.ndarray, pred: np.ndarray, *, grid: int = 10, data_range: float = 255.0
) -> float:
    """Eq. (12): mean SSIM over ``grid * grid`` evenly divided regions (N = 100 for grid 10)."""
    a, b = _pair(gt, pred)
    h, w = a.shape
    if h < grid or w < grid:
        raise ValueError(f"mssim_regions: image {w}x{h} is smaller than the {grid}x{grid} grid")
    rows = np.array_split(np.arange(h), grid)
    cols = np.array_split(np.arange(w), grid)
    vals = [
        region_ssim(
            a[r[0] : r[-1] + 1, c[0] : c[-1] + 1],
            b[r[0] : r[-1] + 1, c[0] : c[-1] + 1],
            data_range=data_range,
        )
        for r in rows
        for c in cols
    ]
    return float(np.mean(vals))


def _gaussian_kernel(sigma: float, truncate: float) -> np.ndarray:
    r = int(truncate * sigma + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _filter_valid(img: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Separable correlation keeping only positions where the kernel lies inside the image."""
    n = len(k)
    h, w = img.shape
    tmp = sum(k[i] * img[i : h - n + 1 + i, :] for i in range(n))
    return sum(k[j] * tmp[:, j : w - n + 1 + j] for j in range(n))


def ssim_gaussian(
    gt: np.ndarray,
    pred: np.ndarray,
    *,
    data_range: float = 255.0,
    sigma: float = 1.5,
    truncate: float = 3.5,
) -> float:
    """Sliding-window SSIM (Gaussian 11x11, sigma 1.5) averaged over the valid window positions."""
    a, b = _pair(gt, pred)
    k = _gaussian_kernel(sigma, truncate)
    if min(a.shape) < len(k):
        raise ValueError(
            f"ssim_gaussian: image {a.shape} is smaller than the {len(k)}x{len(k)} window"
        )
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    mx, my = _filter_valid(a, k), _filter_valid(b, k)
    vx = _filter_valid(a * a, k) - mx * mx
    vy = _filter_valid(b * b, k) - my * my
    cxy = _filter_valid(a * b, k) - mx * my
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    return float(s.mean())
