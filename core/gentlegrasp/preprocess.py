"""Depth preprocessing of paper §5: fast digital inpainting of missing pixels, then contrast
emphasis, so noisy real (or SR305-simulated) depth looks like the clean training renders."""

from __future__ import annotations

import cv2
import numpy as np

from ._validate import check_array

__all__ = ["contrast_emphasis", "height_emphasis", "inpaint_depth", "preprocess_depth"]

# Oliveira et al., "Fast Digital Image Inpainting" (2001): diffusion kernel with a = 0.073235,
# b = 0.176765 (zero centre), iterated over the missing region only.
_A, _B = 0.073235, 0.176765
_KERNEL = np.array([[_A, _B, _A], [_B, 0.0, _B], [_A, _B, _A]], dtype=np.float32)


def inpaint_depth(depth: np.ndarray, *, iterations: int = 100) -> np.ndarray:
    """Fill NaN pixels of ``depth`` by Oliveira's fast digital inpainting.

    Args:
        depth: (H, W) float32 metres, NaN = missing.
        iterations: diffusion passes; holes are first seeded with a nearest-valid value
            (OpenCV Telea on a quantised copy would blur edges) so few passes suffice.

    Returns:
        (H, W) float32 with no NaN (an all-NaN input is returned as zeros). Valid pixels are
        never changed.
    """
    check_array("depth", depth, shape=(None, None), dtype=np.float32)
    missing = ~np.isfinite(depth)
    if not missing.any():
        return depth.copy()
    if missing.all():
        return np.zeros_like(depth)
    out = depth.copy()
    # Seed holes with the nearest valid depth (distance transform labels), then diffuse.
    _, labels = cv2.distanceTransformWithLabels(
        missing.astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    valid_idx = np.flatnonzero(~missing.ravel())
    # labels of valid pixels enumerate them in raster order starting at 1
    lab_of_valid = labels.ravel()[valid_idx]
    lut = np.zeros(labels.max() + 1, dtype=np.float32)
    lut[lab_of_valid] = depth.ravel()[valid_idx]
    out[missing] = lut[labels[missing]]
    ys, xs = np.nonzero(missing)
    y0, y1 = max(ys.min() - 1, 0), min(ys.max() + 2, depth.shape[0])
    x0, x1 = max(xs.min() - 1, 0), min(xs.max() + 2, depth.shape[1])
    sub, m = out[y0:y1, x0:x1], missing[y0:y1, x0:x1]
    for _ in range(iterations):
        blurred = cv2.filter2D(sub, -1, _KERNEL, borderType=cv2.BORDER_REPLICATE)
        sub[m] = blurred[m]
    out[y0:y1, x0:x1] = sub
    return out


def contrast_emphasis(
    depth: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    low_pct: float = 1.0,
    high_pct: float = 99.0,
) -> np.ndarray:
    """Stretch depth to [0, 1] with near = 1 (a height-like image), robust to outliers.

    The range is taken from the ``low_pct``/``high_pct`` percentiles of the finite pixels (of
    ``mask`` when given), so the items in view use the full contrast whatever the camera height.

    Args:
        depth: (H, W) float32 metres (NaN allowed: mapped to 0).
        mask: optional (H, W) bool, pixels used to choose the range.

    Returns:
        (H, W) float32 in [0, 1].
    """
    check_array("depth", depth, shape=(None, None), dtype=np.float32)
    finite = np.isfinite(depth)
    sel = finite if mask is None else (finite & mask)
    if not sel.any():
        return np.zeros_like(depth)
    lo, hi = np.percentile(depth[sel], [low_pct, high_pct])
    span = max(float(hi - lo), 1e-6)
    out = (float(hi) - depth) / span
    out = np.clip(np.nan_to_num(out, nan=0.0), 0.0, 1.0)
    return out.astype(np.float32)


def height_emphasis(
    depth: np.ndarray, *, range_m: float = 0.3, support_pct: float = 95.0
) -> np.ndarray:
    """Height above the support, stretched over ``range_m`` metres to [0, 1] (near = 1).

    The support (table or bin floor) is the ``support_pct`` percentile of the finite depth. Unlike
    :func:`contrast_emphasis` the scale is fixed in metres, so a box top and a bottle cap keep
    their true heights whatever else is in view, while the camera height still cancels out.

    Args:
        depth: (H, W) float32 metres (NaN allowed: mapped to 0).
        range_m: heights from 0 to ``range_m`` above the support map to 0..1 (clipped).
        support_pct: percentile of the finite depth taken as the support.

    Returns:
        (H, W) float32 in [0, 1].
    """
    check_array("depth", depth, shape=(None, None), dtype=np.float32)
    if not range_m > 0:
        raise ValueError(f"range_m: expected a positive height in metres, got {range_m}")
    finite = np.isfinite(depth)
    if not finite.any():
        return np.zeros_like(depth)
    support = float(np.percentile(depth[finite], support_pct))
    out = (support - np.nan_to_num(depth, nan=support)) / range_m
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def preprocess_depth(
    depth: np.ndarray, *, inpaint: bool = True, contrast: bool = True, iterations: int = 100
) -> np.ndarray:
    """Paper §5 preprocessing: inpaint (optional) then contrast emphasis (optional).

    Returns float32 (H, W): metres when ``contrast`` is False, else [0, 1] with near = 1.
    """
    out = (
        inpaint_depth(depth, iterations=iterations)
        if inpaint
        else depth.astype(np.float32, copy=True)
    )
    return contrast_emphasis(out) if contrast else out
