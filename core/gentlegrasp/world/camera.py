"""Intel RealSense SR305 model: intrinsics, range and a seeded depth-noise model (numpy + cv2).

The SR305 is a coded-light camera: depth 640x480, field of view about 69 x 54 degrees, range
0.2-1.5 m. Its depth images show (i) noise that grows with distance, (ii) holes at depth
discontinuities (the projector is offset from the imager, so background next to an edge is in
shadow), (iii) holes and extra noise on surfaces seen at grazing angles, (iv) nothing outside the
range, and (v) scattered dropouts. :func:`apply_depth_noise` reproduces these from an ideal
render so that the paper's preprocessing (inpainting + contrast emphasis, §5) has real work to do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_array
from ..types import CameraIntrinsics

__all__ = [
    "SR305_FOV_DEG",
    "SR305_RANGE_M",
    "SR305_SIZE",
    "DepthNoiseParams",
    "apply_depth_noise",
    "backproject",
    "surface_normals",
    "sr305_intrinsics",
]

#: Native depth resolution (width, height) in pixels.
SR305_SIZE = (640, 480)
#: (horizontal, vertical) field of view in degrees.
SR305_FOV_DEG = (69.0, 54.0)
#: Working range (near, far) in metres.
SR305_RANGE_M = (0.2, 1.5)


def sr305_intrinsics(width: int = 640, height: int = 480) -> CameraIntrinsics:
    """SR305 depth intrinsics at 640x480 (FOV 69 x 54 deg), scaled to ``width`` x ``height``.

    Another aspect ratio (e.g. 256x256) is a centre crop of the native image followed by a
    uniform resize, as pix2pix-style data pipelines do: pixels stay (nearly) square, so a metre
    spans the same number of pixels along both image axes (the grasp templates rely on that).
    """
    native = CameraIntrinsics.from_fov(*SR305_SIZE, *SR305_FOV_DEG)
    if (width, height) == SR305_SIZE:
        return native
    W, H = int(width), int(height)
    s = max(W / SR305_SIZE[0], H / SR305_SIZE[1])  # scale so the resized image covers the crop
    cx = (native.cx + 0.5) * s - 0.5 - (SR305_SIZE[0] * s - W) / 2.0
    cy = (native.cy + 0.5) * s - 0.5 - (SR305_SIZE[1] * s - H) / 2.0
    return CameraIntrinsics(W, H, native.fx * s, native.fy * s, cx, cy)


@dataclass(frozen=True)
class DepthNoiseParams:
    """Parameters of :func:`apply_depth_noise` (metres, degrees; pixel sizes at 640 px width and
    scaled with the image width).

    Attributes:
        sigma0, sigma2: axial noise std ``sigma(z) = sigma0 + sigma2 * z**2`` (m); defaults give
            1.1 mm at 0.5 m and 6.1 mm at 1.5 m.
        lowfreq_ratio: share of the noise std that is spatially smooth (wobble of coded light).
        quantum: depth unit (m) the result is rounded to (SR305: 1/8 mm).
        edge_jump: a depth step larger than ``edge_jump + edge_rel * z`` is a discontinuity.
        edge_width_px: half-width of the band around a discontinuity that may go missing.
        edge_drop_far, edge_drop_near: probability of losing a band pixel on the far (shadow) /
            near side of the step.
        oblique_start_deg, oblique_full_deg: surfaces tilted more than ``start`` from the view
            ray start losing pixels; all are lost beyond ``full``.
        dropout: probability of an isolated missing pixel.
        holes_per_image, hole_radius_px: mean count and max radius of small round holes.
        near, far: working range (m); depth outside becomes NaN.
    """

    sigma0: float = 0.0005
    sigma2: float = 0.0025
    lowfreq_ratio: float = 0.4
    quantum: float = 0.000125
    edge_jump: float = 0.006
    edge_rel: float = 0.01
    edge_width_px: float = 3.0
    edge_drop_far: float = 0.85
    edge_drop_near: float = 0.35
    oblique_start_deg: float = 68.0
    oblique_full_deg: float = 84.0
    dropout: float = 0.004
    holes_per_image: float = 3.0
    hole_radius_px: float = 5.0
    near: float = SR305_RANGE_M[0]
    far: float = SR305_RANGE_M[1]

    def sigma(self, z: np.ndarray | float) -> np.ndarray | float:
        """Axial noise std (m) at depth ``z`` (m) for a surface facing the camera."""
        return self.sigma0 + self.sigma2 * np.square(z)


def backproject(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Camera-frame points (H, W, 3) float64 (m) of a depth image (H, W) (NaN stays NaN)."""
    return np.stack(_planes(depth, intrinsics), axis=-1)


def _planes(depth: np.ndarray, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, ...]:
    """The back-projected points of :func:`backproject` as three (H, W) float64 planes x, y, z
    (the same numbers, without the (H, W, 3) interleaving that makes per-axis work slow)."""
    H, W = depth.shape
    u = np.arange(W, dtype=np.float64)[None, :]
    v = np.arange(H, dtype=np.float64)[:, None]
    z = depth.astype(np.float64)
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    return x, y, z


def _normal_planes(P: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Unit normals (three (H, W) float64 planes) of the points ``P`` (planes x, y, z), as
    :func:`surface_normals` defines them. Every operation is the one ``np.cross``,
    ``np.linalg.norm`` and ``np.sum`` do, in the same order, so the numbers are identical
    bit for bit to the interleaved formulation (pinned by ``tests/test_dataset_reference.py``)."""
    x, y, z = P
    H, W = x.shape
    du = [np.full((H, W), np.nan) for _ in range(3)]
    dv = [np.full((H, W), np.nan) for _ in range(3)]
    for c, q in enumerate(P):
        np.subtract(q[:, 2:], q[:, :-2], out=du[c][:, 1:-1])
        np.subtract(q[2:], q[:-2], out=dv[c][1:-1])
    # np.cross: cp0 = a1 b2 - a2 b1, cp1 = a2 b0 - a0 b2, cp2 = a0 b1 - a1 b0
    n0 = du[1] * dv[2] - du[2] * dv[1]
    n1 = du[2] * dv[0] - du[0] * dv[2]
    n2 = du[0] * dv[1] - du[1] * dv[0]
    norm = _norm3(n0, n1, n2)
    with np.errstate(invalid="ignore", divide="ignore"):
        n0 /= norm
        n1 /= norm
        n2 /= norm
    flip = _sum3(n0 * x, n1 * y, n2 * z) > 0
    for n in (n0, n1, n2):
        np.negative(n, out=n, where=flip)
    return n0, n1, n2


def _sum3(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``np.sum(stack([a, b, c], -1), axis=-1)`` in the order numpy's reduction adds."""
    return a + b + c


def _norm3(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(stack([a, b, c], -1), axis=-1)`` in the order numpy's reduction adds."""
    return np.sqrt(_sum3(a * a, b * b, c * c))


def surface_normals(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Unit normals (H, W, 3) float64 in the camera frame from the depth gradient (central
    differences of the back-projected points), oriented towards the camera; NaN where a
    neighbour is missing."""
    return np.stack(_normal_planes(_planes(depth, intrinsics)), axis=-1)


#: Rows per block of :func:`_incidence_cos` (blocks small enough to stay in the CPU cache).
_BLOCK_ROWS = 32


def _incidence_cos(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """|cos| of the angle between the surface normal and the viewing ray, (H, W) float64.

    Computed in blocks of :data:`_BLOCK_ROWS` rows, each with one halo row above and below for
    the vertical differences: every pixel gets the same operations on the same numbers as on
    the whole image (elementwise, neighbours within one row), so the result is identical bit for
    bit, but the temporaries stay in the cache (about 2x faster at 640 x 480)."""
    P = _planes(depth, intrinsics)
    H = P[0].shape[0]
    out = np.empty(P[0].shape)
    for r0 in range(0, H, _BLOCK_ROWS):
        r1 = min(H, r0 + _BLOCK_ROWS)
        h0, h1 = max(0, r0 - 1), min(H, r1 + 1)
        n = _normal_planes(tuple(p[h0:h1] for p in P))
        rows = slice(r0 - h0, r1 - h0)
        x, y, z = (p[r0:r1] for p in P)
        n0, n1, n2 = (q[rows] for q in n)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = _norm3(x, y, z)
            out[r0:r1] = np.abs(_sum3(n0 * (x / r), n1 * (y / r), n2 * (z / r)))
    return out


def apply_depth_noise(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator | int,
    params: DepthNoiseParams | None = None,
) -> np.ndarray:
    """SR305-like noisy depth from an ideal depth image.

    Args:
        depth: (H, W) float32 ideal depth in metres; NaN = no surface.
        intrinsics: camera intrinsics of the image (used for normals and to scale pixel sizes).
        rng: a numpy Generator or an integer seed (same seed -> same result).
        params: noise parameters (default :class:`DepthNoiseParams`).

    Returns:
        (H, W) float32 depth in metres with NaN for missing pixels.
    """
    check_array(
        "depth", depth, shape=(intrinsics.height, intrinsics.width), dtype=(np.float32, np.float64)
    )
    import cv2

    p = params or DepthNoiseParams()
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    H, W = depth.shape
    scale = W / SR305_SIZE[0]
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    zf = np.where(valid, z, p.far * 2).astype(np.float32)

    # (ii) discontinuities: local max - min over a (2w+1) window
    w = max(1, int(round(p.edge_width_px * scale)))
    k = np.ones((2 * w + 1, 2 * w + 1), np.uint8)
    zmax = cv2.dilate(zf, k)
    zmin = cv2.erode(zf, k)
    jump = zmax - zmin
    edge = jump > (p.edge_jump + p.edge_rel * zmin)
    far_side = (zf - zmin) > 0.5 * jump
    prob_edge = np.where(far_side, p.edge_drop_far, p.edge_drop_near) * edge
    # (iii) grazing angles
    cosang = _incidence_cos(z, intrinsics)
    ang = np.degrees(np.arccos(np.clip(np.nan_to_num(cosang, nan=1.0), 0.0, 1.0)))
    prob_obl = np.clip(
        (ang - p.oblique_start_deg) / (p.oblique_full_deg - p.oblique_start_deg), 0, 1
    )
    # blobby (not salt-and-pepper) missing regions: threshold a slightly smoothed uniform field
    u = rng.random((H, W)).astype(np.float32)
    sig = max(0.5, 0.8 * scale)
    u = cv2.GaussianBlur(u, (0, 0), sig)
    u = (u - u.mean()) / max(float(u.std()), 1e-6)
    u = 0.5 * (1 + _erf(u / math.sqrt(2)))  # back to ~uniform
    missing = u < np.maximum(prob_edge, prob_obl)

    # (i) noise: distance-dependent, larger at grazing angles, partly low-frequency
    cos_c = np.clip(np.nan_to_num(cosang, nan=1.0), 0.25, 1.0)
    sigma = p.sigma(zf) / cos_c
    white = rng.standard_normal((H, W))
    lh, lw = max(2, H // 16), max(2, W // 16)
    low = cv2.resize(
        rng.standard_normal((lh, lw)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC
    )
    low = low / max(float(low.std()), 1e-6)
    r = p.lowfreq_ratio
    noisy = z + sigma * (math.sqrt(1 - r * r) * white + r * low)
    if p.quantum > 0:
        noisy = np.round(noisy / p.quantum) * p.quantum

    # (v) dropouts and small holes
    missing |= rng.random((H, W)) < p.dropout
    n_holes = rng.poisson(p.holes_per_image)
    if n_holes:
        hole = np.zeros((H, W), np.uint8)
        for _ in range(n_holes):
            cx, cy = int(rng.integers(0, W)), int(rng.integers(0, H))
            rad = max(1, int(round(rng.uniform(1.0, p.hole_radius_px) * scale)))
            cv2.circle(hole, (cx, cy), rad, 1, -1)
        missing |= hole.astype(bool)

    # (iv) range
    out = np.where(valid & ~missing, noisy, np.nan)
    with np.errstate(invalid="ignore"):
        out[(out < p.near) | (out > p.far)] = np.nan
    return out.astype(np.float32)


def _erf(x: np.ndarray) -> np.ndarray:
    """Vectorised error function (Abramowitz-Stegun 7.1.26, |error| < 1.5e-7)."""
    s = np.sign(x)
    a = np.abs(x)
    t = 1.0 / (1.0 + 0.3275911 * a)
    y = 1.0 - (
        ((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t + 0.254829592
    ) * t * np.exp(-a * a)
    return s * y
