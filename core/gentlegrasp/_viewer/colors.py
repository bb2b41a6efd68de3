"""Colour maps for the viewer: viridis for stiffness, plasma for scores, and colour-bar images
(the scorers' colours side by side: :mod:`gentlegrasp._palette`, shared with the figures).

The maps are 9-anchor piecewise-linear copies of matplotlib's viridis and plasma (sampled at
0, 1/8, ..., 1; the largest deviation from the 256-entry originals is under 2 % of full scale),
so the viewer needs no matplotlib.
"""

from __future__ import annotations

import numpy as np

VIRIDIS = np.array(
    [
        [0.2670, 0.0049, 0.3294], [0.2788, 0.1755, 0.4834], [0.2297, 0.3224, 0.5457],
        [0.1727, 0.4488, 0.5579], [0.1276, 0.5669, 0.5506], [0.1579, 0.6838, 0.5017],
        [0.3692, 0.7889, 0.3829], [0.6785, 0.8637, 0.1895], [0.9932, 0.9062, 0.1439],
    ]
)  # fmt: skip
PLASMA = np.array(
    [
        [0.0504, 0.0298, 0.5280], [0.2999, 0.0096, 0.6316], [0.4949, 0.0120, 0.6579],
        [0.6651, 0.1386, 0.5856], [0.7982, 0.2802, 0.4695], [0.9018, 0.4251, 0.3597],
        [0.9734, 0.5858, 0.2515], [0.9930, 0.7717, 0.1548], [0.9400, 0.9752, 0.1313],
    ]
)  # fmt: skip
#: Pixels with no value (background, NaN) in a stiffness colouring.
NO_VALUE = (120, 120, 128)


def apply(lut: np.ndarray, x: np.ndarray, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """Map values ``x`` (any shape) linearly from ``[lo, hi]`` through ``lut`` (K, 3) in [0, 1]
    -> uint8 RGB of shape ``x.shape + (3,)``; values outside are clipped, NaN -> NO_VALUE."""
    x = np.asarray(x, dtype=np.float64)
    s = np.clip((x - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    s = np.nan_to_num(s, nan=0.0) * (len(lut) - 1)
    i = np.minimum(s.astype(int), len(lut) - 2)
    f = (s - i)[..., None]
    rgb = (lut[i] * (1 - f) + lut[i + 1] * f) * 255
    out = np.rint(rgb).astype(np.uint8)
    out[~np.isfinite(x)] = NO_VALUE
    return out


def colour_bar(lut: np.ndarray, *, width: int = 256, height: int = 14) -> np.ndarray:
    """(height, width, 3) uint8 horizontal colour bar, low on the left."""
    row = apply(lut, np.linspace(0.0, 1.0, width))
    return np.ascontiguousarray(np.broadcast_to(row, (height, width, 3)))
