"""Pictures people would rather look at than read: colour maps for depth and stiffness, grasps
drawn as two finger pads and a closing line, and labelled panels side by side."""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from .types import GraspCandidate

__all__ = ["colorize_depth", "colorize_stiffness", "draw_grasps", "label", "panel_row"]


def colorize_depth(
    depth: np.ndarray, *, lo: float | None = None, hi: float | None = None
) -> np.ndarray:
    """(H, W) float depth in metres (NaN = missing) -> (H, W, 3) uint8 RGB; near is bright,
    missing pixels are black."""
    finite = np.isfinite(depth)
    if not finite.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    lo = float(np.nanmin(depth)) if lo is None else lo
    hi = float(np.nanmax(depth)) if hi is None else hi
    norm = np.clip((hi - np.nan_to_num(depth, nan=hi)) / max(hi - lo, 1e-6), 0, 1)
    img = cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    img[~finite] = 0
    return img


def colorize_stiffness(stiffness: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W) stiffness in [0, 1] -> (H, W, 3) uint8 in the paper's green gradation (10 tones:
    dark = soft, bright = hard); pixels outside ``mask`` (or exactly 0) are black."""
    s = np.clip(np.nan_to_num(stiffness, nan=0.0), 0.0, 1.0)
    g = (s * 255).astype(np.uint8)
    img = np.zeros((*s.shape, 3), np.uint8)
    img[..., 1] = g
    img[..., 0] = (s * 60).astype(np.uint8)
    img[..., 2] = (s * 60).astype(np.uint8)
    off = (s <= 0) if mask is None else ~mask
    img[off] = 0
    return img


def _pad_corners(
    c: GraspCandidate, px_per_m: float, finger_w: float, finger_t: float
) -> list[np.ndarray]:
    ca, sa = math.cos(c.angle), math.sin(c.angle)
    u = np.array([ca, sa])  # closing direction (x, y) in image
    v = np.array([-sa, ca])
    centre = np.array([c.col, c.row], dtype=float)
    half_open = c.opening * px_per_m / 2
    hw, ht = finger_w * px_per_m / 2, finger_t * px_per_m / 2
    pads = []
    for side in (-1, 1):
        pc = centre + side * (half_open + ht) * u
        corners = [
            pc + su * ht * u + sv * hw * v for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        pads.append(np.array(corners))
    return pads


def draw_grasps(
    image: np.ndarray,
    candidates: Sequence[GraspCandidate],
    *,
    px_per_m: Sequence[float] | float,
    finger_width: float = 0.027,
    finger_thickness: float = 0.010,
    colors: Sequence[tuple[int, int, int]] | None = None,
    thickness: int = 2,
) -> np.ndarray:
    """Draw grasps on a copy of an (H, W, 3) uint8 RGB image.

    Each grasp is the two finger pads (rectangles) and the closing line between them. The first
    candidate is red unless ``colors`` says otherwise; the others fade to yellow.
    ``px_per_m`` is the image scale at each grasp's depth (one value or one per candidate).
    """
    out = np.ascontiguousarray(image.copy())
    scales = [px_per_m] * len(candidates) if np.isscalar(px_per_m) else list(px_per_m)
    for i, c in enumerate(candidates):
        col = colors[i] if colors is not None else ((255, 0, 0) if i == 0 else (255, 200, 0))
        pads = _pad_corners(c, float(scales[i]), finger_width, finger_thickness)
        for p in pads:
            cv2.polylines(out, [np.round(p).astype(np.int32)], True, col, thickness, cv2.LINE_AA)
        a, b = pads[0].mean(axis=0), pads[1].mean(axis=0)
        cv2.line(
            out,
            tuple(np.round(a).astype(int)),
            tuple(np.round(b).astype(int)),
            col,
            max(1, thickness - 1),
            cv2.LINE_AA,
        )
        cv2.circle(out, (int(c.col), int(c.row)), max(2, thickness), col, -1)
    return out


def label(image: np.ndarray, text: str) -> np.ndarray:
    """A copy of ``image`` with a caption bar on top."""
    h, w = image.shape[:2]
    bar = np.full((max(18, h // 14), w, 3), 255, np.uint8)
    scale = max(0.35, bar.shape[0] / 40)
    cv2.putText(
        bar, text, (4, bar.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA
    )
    return np.vstack([bar, image])


def panel_row(
    images: Sequence[np.ndarray], titles: Sequence[str] | None = None, *, gap: int = 4
) -> np.ndarray:
    """Images (H, W, 3) uint8 (or (H, W) grey) side by side with optional titles."""
    imgs = []
    for i, im in enumerate(images):
        if im.ndim == 2:
            im = cv2.cvtColor(im.astype(np.uint8), cv2.COLOR_GRAY2RGB)
        if titles is not None:
            im = label(im, titles[i])
        imgs.append(im)
    h = max(im.shape[0] for im in imgs)
    padded = [
        np.vstack([im, np.full((h - im.shape[0], im.shape[1], 3), 255, np.uint8)]) for im in imgs
    ]
    spacer = np.full((h, gap, 3), 255, np.uint8)
    row = [padded[0]]
    for im in padded[1:]:
        row += [spacer, im]
    return np.hstack(row)
