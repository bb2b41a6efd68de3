"""Draw grasp candidates (finger rectangles + closing line) on a depth picture."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gentlegrasp.types import GraspCandidate

__all__ = ["depth_to_rgb", "draw_grasps"]

BEST = (255, 0, 0)  # red
OTHERS = ((0, 160, 255), (0, 200, 0), (255, 160, 0), (200, 0, 200), (0, 200, 200))


def depth_to_rgb(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth in metres -> (H, W, 3) uint8 grey picture (near = bright, NaN = black)."""
    d = np.asarray(depth, np.float64)
    finite = np.isfinite(d)
    out = np.zeros(d.shape, np.uint8)
    if finite.any():
        lo, hi = float(d[finite].min()), float(d[finite].max())
        span = hi - lo if hi > lo else 1.0
        out[finite] = np.clip(40 + 215 * (hi - d[finite]) / span, 0, 255).astype(np.uint8)
    return np.repeat(out[..., None], 3, axis=2)


def _corners(cx, cy, d, n, b0, b1, a0, a1, scale):
    pts = []
    for b, a in ((b0, a0), (b1, a0), (b1, a1), (b0, a1)):
        pts.append(
            (
                (cx + b * d[0] + a * n[0] + 0.5) * scale - 0.5,
                (cy + b * d[1] + a * n[1] + 0.5) * scale - 0.5,
            )
        )
    return np.array(pts)


def draw_grasps(
    image: np.ndarray, candidates: Sequence[GraspCandidate], *, min_size: int = 384
) -> np.ndarray:
    """Draw candidates on an (H, W, 3) uint8 RGB image; returns a new (possibly enlarged) image.

    Each grasp shows its two finger rectangles and the closing line through its centre; the best
    (first) candidate is red, the others in other colours. Images smaller than ``min_size``
    pixels on their long side are enlarged by an integer factor first so the lines stay legible.
    Candidates need ``info["template_px"]`` and ``info["center_xy"]`` (the fge scorers set them).
    """
    import cv2

    img = np.ascontiguousarray(image)
    H, W = img.shape[:2]
    scale = max(1, math.ceil(min_size / max(H, W)))
    if scale > 1:
        img = cv2.resize(img, (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    shift = 4  # sub-pixel drawing
    for idx in range(len(candidates) - 1, -1, -1):
        c = candidates[idx]
        tp = c.info.get("template_px", {})
        h, g, t = tp.get("half_opening", 5), tp.get("half_width", 2), tp.get("thickness", 1)
        cx, cy = c.info.get("center_xy", (c.col, c.row))
        d = (math.cos(c.angle), math.sin(c.angle))
        n = (-d[1], d[0])
        color = BEST if idx == 0 else OTHERS[(idx - 1) % len(OTHERS)]
        width = 2 if idx == 0 else 1
        for b0, b1 in ((h + 0.5, h + t + 0.5), (-h - t - 0.5, -h - 0.5)):
            pts = _corners(cx, cy, d, n, b0, b1, -g - 0.5, g + 0.5, scale)
            cv2.polylines(
                img,
                [np.round(pts * (1 << shift)).astype(np.int32)],
                True,
                color,
                width,
                cv2.LINE_AA,
                shift,
            )
        p0 = ((cx - (h + t) * d[0] + 0.5) * scale - 0.5, (cy - (h + t) * d[1] + 0.5) * scale - 0.5)
        p1 = ((cx + (h + t) * d[0] + 0.5) * scale - 0.5, (cy + (h + t) * d[1] + 0.5) * scale - 0.5)
        cv2.line(
            img,
            tuple(int(round(v * (1 << shift))) for v in p0),
            tuple(int(round(v * (1 << shift))) for v in p1),
            color,
            width,
            cv2.LINE_AA,
            shift,
        )
    return img
