"""Depth preprocessing of paper §5: fast digital inpainting of missing pixels, then contrast
emphasis, so noisy real (or SR305-simulated) depth looks like the clean training renders."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from ._validate import check_array

__all__ = [
    "contrast_emphasis",
    "fit_support_plane",
    "height_emphasis",
    "inpaint_depth",
    "kth_smallest",
    "percentile",
    "preprocess_depth",
    "support_depth",
]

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
    ys, xs = np.nonzero(missing)
    if ys.size * 9 < missing.size:  # scattered holes (SR305 noise): update only the holes
        idx, wts = _neighbours(depth.shape, ys, xs)
        # A hole with no hole among its neighbours (most SR305 noise) reads valid pixels only,
        # so every pass gives it the same value (its seed is never read): one pass is all its
        # passes. The other holes never read those (the neighbour relation is symmetric) and
        # are seeded, then iterate among themselves.
        lone = ~missing.reshape(-1)[idx].any(axis=0)
        flat = out.reshape(-1)
        holes = ys * depth.shape[1] + xs
        if iterations > 0 and lone.any():
            flat[holes[lone]] = wts @ np.take(flat, idx[:, lone])
        if not lone.all():
            keep = ~lone
            _seed_nearest(out, depth, missing, ys[keep], xs[keep])
            if iterations > 0:
                _jacobi(flat, holes[keep], idx[:, keep], wts, iterations)
        return out
    _seed_nearest(out, depth, missing, ys, xs)
    y0, y1 = max(ys.min() - 1, 0), min(ys.max() + 2, depth.shape[0])
    x0, x1 = max(xs.min() - 1, 0), min(xs.max() + 2, depth.shape[1])
    sub, m = out[y0:y1, x0:x1], missing[y0:y1, x0:x1]
    for _ in range(iterations):
        blurred = cv2.filter2D(sub, -1, _KERNEL, borderType=cv2.BORDER_REPLICATE)
        sub[m] = blurred[m]
    out[y0:y1, x0:x1] = sub
    return out


def _seed_nearest(
    out: np.ndarray, depth: np.ndarray, missing: np.ndarray, ys: np.ndarray, xs: np.ndarray
) -> None:
    """Set the holes ``(ys, xs)`` of ``out`` to the depth of their nearest valid pixel (OpenCV's
    distance transform labels, 5x5 L2 mask), in place.

    The transform runs on the holes' bounding box grown by a margin; a hole whose nearest valid
    pixel there is closer than the box's inner edges has the same nearest pixel in the whole
    image (up to ties), else the whole image is used."""
    H, W = missing.shape
    m = 8
    boxes = [
        (
            max(0, ys.min() - m),
            min(H, ys.max() + 1 + m),
            max(0, xs.min() - m),
            min(W, xs.max() + 1 + m),
        ),
        (0, H, 0, W),
    ]
    for y0, y1, x0, x1 in boxes:
        sub = missing[y0:y1, x0:x1]
        if sub.all():
            continue
        dist, labels = cv2.distanceTransformWithLabels(
            sub.astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
        )
        ly, lx = ys - y0, xs - x0
        if (y0, y1, x0, x1) != (0, H, 0, W):
            inf = np.iinfo(np.int64).max
            edge = np.minimum.reduce(
                [
                    ly + 1 if y0 > 0 else np.full(ly.shape, inf),
                    (y1 - y0) - ly if y1 < H else np.full(ly.shape, inf),
                    lx + 1 if x0 > 0 else np.full(lx.shape, inf),
                    (x1 - x0) - lx if x1 < W else np.full(lx.shape, inf),
                ]
            )
            if not np.all(dist[ly, lx] < edge):
                continue  # a nearer valid pixel may lie outside the box
        valid_idx = np.flatnonzero(~sub.ravel())
        lab = labels[ly, lx]
        # OpenCV numbers the valid (zero) pixels 1, 2, ... in raster order: a hole's seed is
        # valid pixel number label - 1 (checked on a few pixels, else a lookup table)
        probe = valid_idx[[0, valid_idx.size // 2, -1]]
        if np.array_equal(labels.ravel()[probe], [1, valid_idx.size // 2 + 1, valid_idx.size]):
            src = valid_idx[lab - 1]
        else:
            lut = np.zeros(labels.max() + 1, dtype=np.int64)
            lut[labels.ravel()[valid_idx]] = valid_idx
            src = lut[lab]
        out[ys, xs] = depth[y0 + src // (x1 - x0), x0 + src % (x1 - x0)]
        return


def _neighbours(shape: tuple[int, int], ys: np.ndarray, xs: np.ndarray):
    """(8, n) flat indices of the 8 neighbours of pixels ``(ys, xs)`` (border pixels repeat)
    and the (8,) float32 kernel weights of Oliveira's filter for them."""
    H, W = shape
    # the three clipped rows (as flat offsets) and columns, each computed once
    rows = [np.minimum(np.maximum(ys + dy, 0), H - 1) * W for dy in (-1, 0, 1)]
    cols = [np.minimum(np.maximum(xs + dx, 0), W - 1) for dx in (-1, 0, 1)]
    nbrs, weights = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            w = _KERNEL[dy + 1, dx + 1]
            if w == 0:
                continue
            nbrs.append(rows[dy + 1] + cols[dx + 1])
            weights.append(w)
    return np.stack(nbrs), np.asarray(weights, dtype=np.float32)


def _jacobi(flat: np.ndarray, holes: np.ndarray, idx: np.ndarray, wts: np.ndarray, n: int) -> None:
    """``n`` Jacobi passes of the kernel over the flat indices ``holes`` (neighbours ``idx``) of
    the float32 image ``flat``, in place.

    Each pass is a fixed function of the hole values, so once a state repeats the rest of the
    sequence is known: every 4th pass compares its result bit for bit with the values it
    started from (a fixed point: every later pass returns the same bits) and with those of the
    pass before (a 2-cycle in the last bits: later passes alternate between the two), and the
    loop stops with exactly the values all ``n`` passes would leave (scattered SR305 holes at
    256 x 256 reach their float32 fixed point after ~35 of the 100 passes)."""
    before = None
    for i in range(n):  # flat holds x_i, the values after i passes
        new = wts @ np.take(flat, idx)  # x_{i+1}
        if i % 4 == 2:
            before = flat[holes]  # x_{i}, the x_{i-1} of the next pass
        elif i % 4 == 3 and before is not None:
            now = flat[holes].view(np.uint32)
            if np.array_equal(new.view(np.uint32), now):
                return  # x_{i+1} == x_i: x_n == x_i
            if np.array_equal(new.view(np.uint32), before.view(np.uint32)):
                if (n - i) % 2:  # x_{i+1} == x_{i-1}: x_n is x_i or x_{i+1} by parity
                    flat[holes] = new
                return
        flat[holes] = new


def _diffuse_sparse(out: np.ndarray, ys: np.ndarray, xs: np.ndarray, iterations: int) -> None:
    """The same Jacobi iteration as ``cv2.filter2D(out, -1, _KERNEL, BORDER_REPLICATE)``
    restricted to the hole pixels ``(ys, xs)``, in place: each pass sets every hole pixel to the
    kernel-weighted sum of its 8 neighbours from the previous pass (border pixels repeat)."""
    idx, wts = _neighbours(out.shape, ys, xs)
    _jacobi(out.reshape(-1), ys * out.shape[1] + xs, idx, wts, iterations)


def _order_stats(
    x: np.ndarray, k: int, count: int, sample: np.ndarray | None = None
) -> np.ndarray | None:
    """The ``count`` (1 or 2) consecutive order statistics of rank ``k``, ``k + 1`` ... of the
    1-D float array ``x`` (0 = smallest; NaN, which no comparison selects, ranks last), as
    :func:`np.partition` would place them, without partitioning the whole array; None when the
    strided sample misses the rank (the caller falls back to :func:`np.partition`).

    A strided sample of ``x`` brackets the rank, one comparison pass counts the values below
    the band and only the band (a few percent of ``x``) is partitioned: an order statistic is a
    value of ``x``, so the result is exact, not an estimate."""
    n = int(x.size)
    if sample is None:  # (the caller's, when it has sorted the same strided sample)
        sample = np.sort(x[:: n // 2048])
    m = sample.size
    mv = m - int(np.count_nonzero(np.isnan(sample))) if np.isnan(sample[-1]) else m
    if mv == 0:
        return None
    p = k / (n - 1)
    pos = p * (m - 1)
    margin = 6.0 * math.sqrt(m * p * (1.0 - p)) + 2.0  # about 6 sigma of a sampled rank
    # band edges from the sample's numbers (its NaN, sorted last, bound nothing)
    lo = sample[min(max(int(pos - margin), 0), mv - 1)]
    hi = sample[min(int(pos + margin) + 1, mv - 1)]
    below = int(np.count_nonzero(x < lo))
    band = x[(x >= lo) & (x <= hi)]
    if not below <= k <= below + band.size - count:
        return None
    i = k - below
    kth = [i, i + 1] if count == 2 else i
    band.partition(kth)
    return band[i : i + count]


def percentile(x: np.ndarray, q: float) -> float:
    """``np.percentile(x, q)`` (its default, linear interpolation) of a 1-D array of finite
    floats, bit for bit, without partitioning the whole array.

    NumPy's answer depends only on ``x.size``, ``q`` and the two order statistics around rank
    ``(n - 1) q / 100``. Those are found exactly by :func:`_order_stats` (a strided sample of
    ``x`` brackets the rank, one comparison pass counts the values below the band and only the
    band, a few percent of ``x``, is partitioned). NumPy then interpolates between the
    two values exactly as it would have (``np.quantile`` of the pair at the same weight), so
    the result is the same float. Falls back to ``np.percentile`` for small arrays, ``q`` at 0
    or 100, a sample that misses the rank, or a zero at it (whose sign the band does not
    keep: review 32 D4) (never wrong, only slower).

    Args:
        x: (n,) float32 / float64, no NaN.
        q: percentile in [0, 100].

    Returns:
        The percentile, of ``x``'s dtype (as NumPy returns it).
    """
    n = int(x.size)
    vi = (n - 1) * (q / 100)  # NumPy's virtual index for the linear method
    k = math.floor(vi)
    if x.ndim != 1 or n < 8192 or not 0 <= k < n - 1:
        return np.percentile(x, q)
    two = _order_stats(x, k, 2)
    if two is None or 0 in two:  # a zero there may be -0.0 or 0.0: NumPy's own (review 32 D4)
        return np.percentile(x, q)
    pair = np.array(two, dtype=x.dtype)
    return np.quantile(pair, vi - k)


def kth_smallest(x: np.ndarray, k: int) -> Any:
    """``np.partition(x, k)[k]`` (the value of rank ``k``, 0 = smallest) of a 1-D float array
    without infinities, the same value, without partitioning the whole array
    (:func:`_order_stats`; ``np.partition`` for small arrays, ``k`` at either end or a sample
    that misses it). NaN ranks after every number, as in ``np.partition``: for ``k`` below the
    count of numbers the result is the number of rank ``k``, as without the NaN."""
    n = int(x.size)
    if x.ndim == 1 and n >= 8192 and 0 < k < n - 1:
        sample = np.sort(x[:: n // 2048])
        tied = _tied_rank(x, k, sample)
        if tied is not None:
            return tied
        one = _order_stats(x, k, 1, sample)
        if one is not None and one[0] != 0:  # (which zero, -0.0 or 0.0: np.partition's)
            return one[0]
    return np.partition(x, k)[k]


def _tied_rank(x: np.ndarray, k: int, sample: np.ndarray) -> Any:
    """The value of rank ``k`` of ``x`` when the strided sample shows it among equal values
    (quantised depth: millimetres) and two counts prove it: ``#(x < c) <= k < #(x <= c)`` for
    the sampled value ``c`` at that rank; None otherwise (and for ``c`` = 0, whose sign
    np.partition picks); ``sample``: the sorted strided sample of :func:`_order_stats`."""
    n = int(x.size)
    i = min(round(k / (n - 1) * (sample.size - 1)), sample.size - 2)
    c = sample[i]
    if not (c == sample[i + 1] or (i > 0 and c == sample[i - 1])) or c == 0 or np.isnan(c):
        return None
    if int(np.count_nonzero(x < c)) <= k < int(np.count_nonzero(x <= c)):
        return c
    return None


def _median(x: np.ndarray) -> float:
    """``float(np.median(x))`` of a 1-D float64 array, bit for bit, with less overhead: the
    same partition as NumPy's (the middle rank(s) and the last, whose NaN makes the median
    NaN), then the middle value or the mean of the two, ``(0 + a + b) / 2`` as ``np.mean``
    computes it. Other arrays go to ``np.median``."""
    n = int(x.size)
    if x.ndim != 1 or x.dtype != np.float64 or n == 0:
        return float(np.median(x))
    m = n // 2
    part = np.partition(x, [m, -1] if n % 2 else [m - 1, m, -1])
    if np.isnan(part[-1]):
        return float(part[-1])
    if n % 2:  # np.mean's sum starts from 0.0 (so -0.0 comes out as 0.0)
        return float(0.0 + part[m])
    return float((0.0 + part[m - 1] + part[m]) / 2.0)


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
    values = depth[sel]
    lo, hi = percentile(values, low_pct), percentile(values, high_pct)
    span = max(float(hi - lo), 1e-6)
    out = (float(hi) - depth) / span
    out = np.clip(np.nan_to_num(out, nan=0.0), 0.0, 1.0)
    return out.astype(np.float32)


def fit_support_plane(
    depth: np.ndarray,
    *,
    far_pct: float = 70.0,
    tol_m: float = 0.01,
    iterations: int = 6,
    max_points: int = 6000,
) -> np.ndarray:
    """Robust fit of the support plane (table or bin floor) seen in a depth image.

    A plane seen by a pinhole camera has an inverse depth that is affine in the pixel
    coordinates, ``1 / z = a u + b v + c``, whatever the intrinsics or the camera's tilt, so the
    fit needs no calibration. It starts from the farthest ``100 - far_pct`` % of the valid
    pixels (the support lies behind the items) and then refits on the pixels within ``tol_m``
    metres (or 3 robust standard deviations of the residual, if larger) of the current plane,
    ``iterations`` times; items, walls and outliers drop out. At most ``max_points`` pixels (a
    regular subsample) are used.

    Args:
        depth: (H, W) float32 metres (NaN = missing).

    Returns:
        (3,) float64 ``(a, b, c)`` of the inverse depth in 1/m per pixel (``u`` = column,
        ``v`` = row); the plane's depth at pixel (v, u) is ``1 / (a u + b v + c)``. A constant
        plane at the median depth when fewer than 3 valid pixels make the fit ill-posed.
    """
    check_array("depth", depth, shape=(None, None), dtype=np.float32)
    H, W = depth.shape
    step = max(1, int(np.ceil(np.sqrt(H * W / max_points))))
    sub = depth[::step, ::step]
    vv, uu = np.mgrid[0:H:step, 0:W:step]
    ok = np.isfinite(sub) & (sub > 0)
    z = sub[ok].astype(np.float64)
    if z.size < 3:
        med = float(np.nanmedian(depth)) if np.isfinite(depth).any() else 1.0
        return np.array([0.0, 0.0, 1.0 / max(med, 1e-6)])
    A = np.stack([uu[ok], vv[ok], np.ones(z.size)], axis=1).astype(np.float64)
    w = 1.0 / z
    sel = z >= percentile(z, far_pct)
    coef = np.array([0.0, 0.0, _median(w[sel])])
    for _ in range(iterations + 1):
        if sel.sum() < 3:
            break
        coef, *_ = np.linalg.lstsq(A[sel], w[sel], rcond=None)
        wp = A @ coef
        zp = np.where(wp > 1e-9, 1.0 / np.maximum(wp, 1e-9), np.inf)
        r = z - zp  # > 0 behind the plane, < 0 in front of it (items)
        rs = r[sel]
        mad = _median(np.abs(rs - _median(rs))) * 1.4826
        new = np.abs(r) < max(tol_m, 3.0 * mad)
        if new.sum() < 3 or np.array_equal(new, sel):
            break
        sel = new
    return coef


def support_depth(depth: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth (m) of the plane :func:`fit_support_plane` returned, per pixel."""
    H, W = depth.shape
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    wp = np.float32(coef[0]) * u + np.float32(coef[1]) * v  # (H, W), the one allocation
    wp += np.float32(coef[2])
    np.maximum(wp, np.float32(1e-6), out=wp)
    return np.divide(1.0, wp, out=wp)


def height_emphasis(
    depth: np.ndarray,
    *,
    range_m: float = 0.3,
    support_pct: float = 95.0,
    support: str = "plane",
) -> np.ndarray:
    """Height above the support, stretched over ``range_m`` metres to [0, 1] (near = 1).

    The support (table or bin floor) is found in the image itself, so the emphasis adapts to the
    camera it is given (height, tilt, intrinsics, resolution): with ``support="plane"`` a
    robust plane fit (:func:`fit_support_plane`) gives the support's depth per pixel, and the
    ``support_pct`` percentile of the depth relative to that plane sets its offset (for a level
    camera this is exactly the ``support_pct`` percentile of the depth, as with
    ``support="percentile"``, the earlier rule, which assumes the camera looks straight down).
    Unlike :func:`contrast_emphasis` the scale is fixed in metres, so a box top and a bottle cap
    keep their true heights whatever else is in view, while the camera distance cancels out.

    Args:
        depth: (H, W) float32 metres (NaN allowed: mapped to 0).
        range_m: heights from 0 to ``range_m`` above the support map to 0..1 (clipped).
        support_pct: percentile of the (plane-relative) depth taken as the support.
        support: ``"plane"`` (tilt-aware, default) or ``"percentile"`` (a level support).

    Returns:
        (H, W) float32 in [0, 1].
    """
    check_array("depth", depth, shape=(None, None), dtype=np.float32)
    if not range_m > 0:
        raise ValueError(f"range_m: expected a positive height in metres, got {range_m}")
    if support not in ("plane", "percentile"):
        raise ValueError(f"support: expected 'plane' or 'percentile', got {support!r}")
    finite = np.isfinite(depth)
    if not finite.any():
        return np.zeros_like(depth)
    if support == "plane":
        # in-place steps where they compute the same values (full-frame temporaries cost more
        # than the arithmetic at camera resolutions)
        base = support_depth(depth, fit_support_plane(depth))
        out = np.subtract(depth, base)  # depth relative to the plane
        all_finite = bool(finite.all())
        offset = np.float32(percentile(out.ravel() if all_finite else out[finite], support_pct))
        base += offset
        np.subtract(base, depth if all_finite else np.where(finite, depth, base), out=out)
        np.divide(out, np.float32(range_m), out=out)
    else:
        level = float(percentile(depth[finite], support_pct))
        out = (level - np.nan_to_num(depth, nan=level)) / range_m
    return np.clip(out, 0.0, 1.0, out=out).astype(np.float32, copy=False)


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
