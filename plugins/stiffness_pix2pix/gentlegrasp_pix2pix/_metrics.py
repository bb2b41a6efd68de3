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
* :func:`ssim_items` — "MSSIM inside item masks": the same sliding-window SSIM map, averaged
  only over the item pixels (ground-truth mask) whose 11x11 window lies inside the image. It
  is the window-centred SSIM at each item pixel, so edges of items count (the window there
  straddles item and background) while the background's easy zeros do not. Equal to
  ``S[r:-r, r:-r][mask[r:-r, r:-r]].mean()`` of skimage's ``full=True`` map (r = 5).
* :func:`rmse_items` — eq. (11) restricted to the item pixels.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "mssim_regions",
    "region_ssim",
    "rmse_255",
    "rmse_items",
    "ssim_gaussian",
    "ssim_gaussian_map",
    "ssim_items",
]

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


def ssim_gaussian_map(
    gt: np.ndarray,
    pred: np.ndarray,
    *,
    data_range: float = 255.0,
    sigma: float = 1.5,
    truncate: float = 3.5,
) -> np.ndarray:
    """SSIM map (Gaussian window) at the window centres that lie ``r`` pixels or more inside
    the image: (H - 2r, W - 2r) float64, r = int(truncate * sigma + 0.5) = 5; entry (i, j)
    belongs to pixel (i + r, j + r)."""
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
    return ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))


def ssim_gaussian(
    gt: np.ndarray,
    pred: np.ndarray,
    *,
    data_range: float = 255.0,
    sigma: float = 1.5,
    truncate: float = 3.5,
) -> float:
    """Sliding-window SSIM (Gaussian 11x11, sigma 1.5) averaged over the valid window positions."""
    return float(
        ssim_gaussian_map(gt, pred, data_range=data_range, sigma=sigma, truncate=truncate).mean()
    )


def ssim_items(
    gt: np.ndarray,
    pred: np.ndarray,
    mask: np.ndarray,
    *,
    data_range: float = 255.0,
    sigma: float = 1.5,
    truncate: float = 3.5,
) -> float | None:
    """Mean of :func:`ssim_gaussian_map` over the item pixels ``mask`` ((H, W) bool) whose
    window lies inside the image; None when there is no such pixel."""
    s = ssim_gaussian_map(gt, pred, data_range=data_range, sigma=sigma, truncate=truncate)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != np.shape(gt):
        raise ValueError(f"ssim_items: mask {mask.shape} differs from the images {np.shape(gt)}")
    r = (mask.shape[0] - s.shape[0]) // 2
    inner = mask[r : r + s.shape[0], r : r + s.shape[1]]
    return float(s[inner].mean()) if inner.any() else None


def rmse_items(gt: np.ndarray, pred: np.ndarray, mask: np.ndarray) -> float | None:
    """Eq. (11) over the pixels of ``mask`` ((H, W) bool); None when the mask is empty."""
    a, b = _pair(gt, pred)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != a.shape:
        raise ValueError(f"rmse_items: mask {mask.shape} differs from the images {a.shape}")
    return float(np.sqrt(np.mean((a[mask] - b[mask]) ** 2))) if mask.any() else None
