"""The rotated pixel lattices on which the hand templates are defined.

For orientation ``theta`` the closing direction is ``d = (c, s)`` and the finger-width direction
``n = (-s, c)`` (image x = column, y = row), with the cosine and sine *quantised* to multiples of
``2**-9``::

    cq = round(512 * cos(theta)),  sq = round(512 * sin(theta)),  c = cq / 512,  s = sq / 512

Lattice point ``(li, lj)`` (integers; ``lj`` along ``d``, ``li`` along ``n``) sits at the image
position::

    x = W // 2 + lj * c - li * s + 2**-10
    y = H // 2 + lj * s + li * c + 2**-10

and *samples* the image pixel ``(row, col) = (floor(y + 0.5), floor(x + 0.5))``. Every quantity is
a multiple of ``2**-10`` and, thanks to the ``2**-10`` offset, never exactly half-way between two
pixels: the nearest pixel is unambiguous and computed exactly in integers
(:func:`lattice_source_pixel`). Templates are axis-aligned rectangles on this lattice, so
rotating the *image* onto the lattice (one ``cv2.warpAffine`` with nearest-neighbour sampling,
which performs exactly this integer arithmetic; verified at first use, with a ``cv2.remap``
fallback) turns every template sum into a box filter.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = [
    "FRAC",
    "image_to_lattice",
    "lattice_source_pixel",
    "lattice_to_image",
    "orientation_angles",
    "quantized_rotation",
    "warp_to_lattice",
]

FRAC = 512  # cos/sin are multiples of 1/FRAC
_OFF = 2.0**-10


def orientation_angles(orientations: int) -> np.ndarray:
    """(K,) float64 angles ``k * pi / K`` of the closing direction, radians in [0, pi)."""
    if orientations < 1:
        raise ValueError(f"orientations: expected >= 1, got {orientations}")
    return np.arange(orientations, dtype=np.float64) * (math.pi / orientations)


def quantized_rotation(theta: float) -> tuple[int, int]:
    """``(round(512 cos theta), round(512 sin theta))`` as Python ints."""
    return int(round(FRAC * math.cos(theta))), int(round(FRAC * math.sin(theta)))


def lattice_to_image(li, lj, cq: int, sq: int, shape: tuple[int, int]):
    """Exact image position ``(y, x)`` (float64, pixels) of lattice points ``(li, lj)``."""
    H, W = shape
    li = np.asarray(li, dtype=np.float64)
    lj = np.asarray(lj, dtype=np.float64)
    x = (W // 2) + (lj * cq - li * sq) / FRAC + _OFF
    y = (H // 2) + (lj * sq + li * cq) / FRAC + _OFF
    return y, x


def lattice_source_pixel(li, lj, cq: int, sq: int, shape: tuple[int, int]):
    """Integer ``(row, col)`` of the image pixel sampled by lattice points ``(li, lj)``.

    Exact integer arithmetic in units of ``2**-10``; the result may lie outside the image.
    """
    H, W = shape
    li = np.asarray(li, dtype=np.int64)
    lj = np.asarray(lj, dtype=np.int64)
    X = ((W // 2) << 10) + 2 * (lj * cq - li * sq) + 1 + 512
    Y = ((H // 2) << 10) + 2 * (lj * sq + li * cq) + 1 + 512
    return Y >> 10, X >> 10


def image_to_lattice(y, x, cq: int, sq: int, shape: tuple[int, int]):
    """Inverse of :func:`lattice_to_image`: real-valued lattice coordinates ``(li, lj)``."""
    H, W = shape
    c, s = cq / FRAC, sq / FRAC
    n2 = c * c + s * s
    X = np.asarray(x, dtype=np.float64) - (W // 2) - _OFF
    Y = np.asarray(y, dtype=np.float64) - (H // 2) - _OFF
    return (-s * X + c * Y) / n2, (c * X + s * Y) / n2


def _affine(cq: int, sq: int, shape: tuple[int, int], li0: int, lj0: int) -> np.ndarray:
    H, W = shape
    c, s = cq / FRAC, sq / FRAC
    return np.array(
        [
            [c, -s, (W // 2) + lj0 * c - li0 * s + _OFF],
            [s, c, (H // 2) + lj0 * s + li0 * c + _OFF],
        ],
        dtype=np.float64,
    )


def _warp_cv(src, cq, sq, li0, lj0, n_i, n_j, border):
    import cv2

    M = _affine(cq, sq, src.shape[:2], li0, lj0)
    return cv2.warpAffine(
        src,
        M,
        (int(n_j), int(n_i)),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=border,
    )


def _warp_remap(src, cq, sq, li0, lj0, n_i, n_j, border):
    import cv2

    li = np.arange(li0, li0 + n_i, dtype=np.int64)[:, None]
    lj = np.arange(lj0, lj0 + n_j, dtype=np.int64)[None, :]
    r, c = lattice_source_pixel(li, lj, cq, sq, src.shape[:2])
    big = 30000
    m = np.empty((n_i, n_j, 2), np.int16)
    m[..., 0] = np.clip(c, -big, big)
    m[..., 1] = np.clip(r, -big, big)
    return cv2.remap(
        src, m, None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=border
    )


@functools.lru_cache(maxsize=1)
def _warp_affine_is_exact() -> bool:
    """Check once that cv2.warpAffine samples exactly the pixels of :func:`lattice_source_pixel`.

    Small images in full, and strips of lattice rows across a 641 x 481 image (all columns, the
    full range of coordinates): 16 + 8 random orientations each, a few milliseconds (the first
    FGE call pays for it)."""
    rng = np.random.default_rng(12345)
    for H, W, strips in ((37, 53, False), (96, 128, False), (481, 641, True)):
        src = np.arange(H * W, dtype=np.float32).reshape(H, W)
        for theta in list(orientation_angles(16)) + list(rng.random(8) * math.pi):
            cq, sq = quantized_rotation(float(theta))
            li0, lj0 = int(rng.integers(-H, 1)), int(rng.integers(-W, 1))
            n_i, n_j = H + 40, W + 40
            rows = [(li0, n_i)]
            if strips:  # 3 strips of 4 lattice rows: top, middle and bottom of the range
                rows = [(li0 + off, 4) for off in (0, n_i // 2, n_i - 4)]
            for r0, nr in rows:
                out = _warp_cv(src, cq, sq, r0, lj0, nr, n_j, -1.0)
                li = np.arange(r0, r0 + nr)[:, None]
                lj = np.arange(lj0, lj0 + n_j)[None, :]
                r, c = lattice_source_pixel(li, lj, cq, sq, (H, W))
                inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
                ref = np.where(inside, r * W + c, -1).astype(np.float32)
                if not np.array_equal(out, ref):
                    return False
    return True


_FORCE_REMAP = False  # tests set this to exercise the fallback


def warp_to_lattice(
    src: np.ndarray, cq: int, sq: int, li0: int, lj0: int, n_i: int, n_j: int, border: float
) -> np.ndarray:
    """Sample ``src`` (H, W) on lattice points ``li0..li0+n_i-1`` x ``lj0..lj0+n_j-1``.

    Returns an (n_i, n_j) array of ``src``'s dtype; lattice points sampling outside the image get
    ``border``. Exactly ``src[lattice_source_pixel(...)]``.
    """
    if n_i <= 0 or n_j <= 0:
        return np.empty((max(n_i, 0), max(n_j, 0)), src.dtype)
    if not _FORCE_REMAP and _warp_affine_is_exact():
        return _warp_cv(src, cq, sq, li0, lj0, n_i, n_j, border)
    return _warp_remap(src, cq, sq, li0, lj0, n_i, n_j, border)
