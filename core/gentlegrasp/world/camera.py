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
    z = np.asarray(depth, dtype=np.float64)  # read only: float64 input is not copied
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
_BLOCK_ROWS = 64


def _incidence_cos(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """|cos| of the angle between the surface normal and the viewing ray, (H, W) float64; NaN
    on the one-pixel border and where a neighbour is missing.

    The numbers are those of the (H, W, 3) formulation (``np.cross``, ``np.linalg.norm``,
    ``np.sum``; pinned bit for bit by ``tests/test_world_camera.py``): every pixel gets the same
    IEEE operations on the same numbers, in the same order. What differs is only work whose
    result cannot change: the normal's orientation towards the camera is skipped (negating
    every term negates their sum exactly, and the absolute value takes it off again); the
    border, where a central difference has no neighbour and every term is NaN, is set to NaN
    without arithmetic; and the interior is done in blocks of :data:`_BLOCK_ROWS` rows into
    preallocated buffers (``out=``), so the temporaries stay in the cache."""
    x, y, z = _planes(depth, intrinsics)
    H, W = x.shape
    out = np.full((H, W), np.nan)
    if H < 3 or W < 3:
        return out
    br = min(_BLOCK_ROWS, H - 2)
    du0, du1, du2, dv0, dv1, dv2, n0, n1, n2, t = np.empty((10, br, W - 2))
    mul, sub, add, div = np.multiply, np.subtract, np.add, np.divide
    with np.errstate(invalid="ignore", divide="ignore"):
        for r0 in range(1, H - 1, br):
            r1 = min(H - 1, r0 + br)
            k = r1 - r0
            a0, a1, a2, b0, b1, b2 = (q[:k] for q in (du0, du1, du2, dv0, dv1, dv2))
            c0, c1, c2, tt = n0[:k], n1[:k], n2[:k], t[:k]
            rows, up, down = slice(r0, r1), slice(r0 - 1, r1 - 1), slice(r0 + 1, r1 + 1)
            for q, du, dv in ((x, a0, b0), (y, a1, b1), (z, a2, b2)):
                sub(q[rows, 2:], q[rows, :-2], out=du)  # central differences along u
                sub(q[down, 1:-1], q[up, 1:-1], out=dv)  # and along v
            # np.cross: cp0 = a1 b2 - a2 b1, cp1 = a2 b0 - a0 b2, cp2 = a0 b1 - a1 b0
            for c, (p, q, r, s) in ((c0, (a1, b2, a2, b1)), (c1, (a2, b0, a0, b2)),
                                    (c2, (a0, b1, a1, b0))):  # fmt: skip
                mul(p, q, out=c)
                mul(r, s, out=tt)
                sub(c, tt, out=c)
            norm = a0  # the differences are used up: their buffers hold what follows
            _norm3_into(c0, c1, c2, norm, tt)
            for c in (c0, c1, c2):
                div(c, norm, out=c)
            xi, yi, zi = x[rows, 1:-1], y[rows, 1:-1], z[rows, 1:-1]
            ray = a1
            _norm3_into(xi, yi, zi, ray, tt)
            acc, term = a2, b0
            div(xi, ray, out=acc)
            mul(c0, acc, out=acc)  # n0 * (x / r) + n1 * (y / r) + n2 * (z / r)
            for c, q in ((c1, yi), (c2, zi)):
                div(q, ray, out=term)
                mul(c, term, out=term)
                add(acc, term, out=acc)
            np.abs(acc, out=out[rows, 1:-1])
    return out


def _norm3_into(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, out: np.ndarray, tmp: np.ndarray
) -> None:
    """:func:`_norm3` (``sqrt(a a + b b + c c)``, added in that order) into ``out``."""
    np.multiply(a, a, out=out)
    np.multiply(b, b, out=tmp)
    np.add(out, tmp, out=out)
    np.multiply(c, c, out=tmp)
    np.add(out, tmp, out=out)
    np.sqrt(out, out=out)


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

    The arithmetic is pinned bit for bit (``tests/test_world_camera.py`` against the
    straightforward formulation kept there, ``tests/test_dataset_reference.py``): the
    speed-ups only reuse buffers (``out=``), draw the random numbers in the same order, and
    evaluate the grazing-angle ramp only where it can be above zero.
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
    valid = np.isfinite(depth)
    valid &= depth > 0
    zf = np.where(valid, depth, p.far * 2).astype(np.float32, copy=False)

    # (ii) discontinuities: local max - min over a (2w+1) window
    w = max(1, int(round(p.edge_width_px * scale)))
    k = np.ones((2 * w + 1, 2 * w + 1), np.uint8)
    zmax = cv2.dilate(zf, k)
    zmin = cv2.erode(zf, k)
    jump = zmax - zmin
    edge = jump > (p.edge_jump + p.edge_rel * zmin)
    far_side = (zf - zmin) > 0.5 * jump
    # the drop probability max(edge, oblique): edge band first (0 off the band) ...
    thr = np.zeros((H, W))
    thr[edge & far_side] = p.edge_drop_far
    thr[edge & ~far_side] = p.edge_drop_near
    # (iii) grazing angles
    cos1 = np.nan_to_num(_incidence_cos(z, intrinsics), copy=False, nan=1.0)
    # ... then the oblique ramp, clip((angle - start) / (full - start), 0, 1), which is 0 for
    # every angle up to `start`: it is evaluated (the same operations) only where the cosine
    # lies below cos(start) by far more than any rounding, elsewhere it is 0 and max() keeps
    # the edge value
    if p.oblique_full_deg > p.oblique_start_deg > 0.5:
        cand = cos1 < math.cos(math.radians(p.oblique_start_deg - 0.5))
    else:  # a ramp from (near) 0 degrees, or falling: evaluated everywhere
        cand = np.ones((H, W), bool)
    if cand.any():
        ang = np.degrees(np.arccos(np.clip(cos1[cand], 0.0, 1.0)))
        prob_obl = np.clip(
            (ang - p.oblique_start_deg) / (p.oblique_full_deg - p.oblique_start_deg), 0, 1
        )
        thr[cand] = np.maximum(thr[cand], prob_obl)
    # blobby (not salt-and-pepper) missing regions: threshold a slightly smoothed uniform field
    u = rng.random((H, W)).astype(np.float32)
    sig = max(0.5, 0.8 * scale)
    u = cv2.GaussianBlur(u, (0, 0), sig)
    u = (u - u.mean()) / max(float(u.std()), 1e-6)
    np.divide(u, math.sqrt(2), out=u)
    for r0 in range(0, H, _BLOCK_ROWS):  # in row blocks that stay in the cache (elementwise)
        _erf_inplace(u[r0 : r0 + _BLOCK_ROWS])
    np.add(u, 1, out=u)
    np.multiply(u, 0.5, out=u)  # back to ~uniform: 0.5 * (1 + erf(u / sqrt 2))
    missing = u < thr

    # (i) noise: distance-dependent, larger at grazing angles, partly low-frequency
    cos_c = np.clip(cos1, 0.25, 1.0, out=cos1)
    sigma = p.sigma(zf) / cos_c
    noisy = rng.standard_normal((H, W))  # the white part, scaled in place below
    lh, lw = max(2, H // 16), max(2, W // 16)
    low = cv2.resize(
        rng.standard_normal((lh, lw)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC
    )
    low = low / max(float(low.std()), 1e-6)
    r = p.lowfreq_ratio
    # z + sigma * (sqrt(1 - r r) white + r low), each operation as written, in place
    np.multiply(noisy, math.sqrt(1 - r * r), out=noisy)
    np.multiply(low, r, out=low)
    np.add(noisy, low, out=noisy)
    np.multiply(noisy, sigma, out=noisy)
    np.add(noisy, z, out=noisy)
    if p.quantum > 0:
        np.divide(noisy, p.quantum, out=noisy)
        np.rint(noisy, out=noisy)
        np.multiply(noisy, p.quantum, out=noisy)

    # (v) dropouts and small holes
    missing |= rng.random((H, W)) < p.dropout
    n_holes = rng.poisson(p.holes_per_image)
    if n_holes:
        hole = np.zeros((H, W), np.uint8)
        for _ in range(n_holes):
            cx, cy = int(rng.integers(0, W)), int(rng.integers(0, H))
            rad = max(1, int(round(rng.uniform(1.0, p.hole_radius_px) * scale)))
            cv2.circle(hole, (cx, cy), rad, 1, -1)
        missing |= hole.view(bool)

    # (iv) range
    keep = ~missing
    keep &= valid
    with np.errstate(invalid="ignore"):
        keep &= noisy >= p.near
        keep &= noisy <= p.far
    out = noisy.astype(np.float32)
    out[~keep] = np.nan
    return out


def _erf_inplace(x: np.ndarray) -> np.ndarray:
    """The error function of ``x`` (Abramowitz-Stegun 7.1.26, |error| < 1.5e-7) into ``x``
    itself: ``sign(x) (1 - poly(t) t exp(-a a))`` with ``a = |x|``, ``t = 1 / (1 + 0.3275911 a)``,
    the operations of the plain formula in the same order and dtype (pinned bit for bit by
    ``tests/test_world_camera.py``), on three buffers instead of a dozen temporaries; returns
    ``x``."""
    a = np.abs(x)
    e = np.negative(a)
    np.multiply(e, a, out=e)
    np.exp(e, out=e)  # exp(-a a)
    t = np.multiply(a, 0.3275911, out=a)
    np.add(t, 1.0, out=t)
    np.divide(1.0, t, out=t)  # t = 1 / (1 + 0.3275911 a)
    y = np.multiply(t, 1.061405429)
    for c in (-1.453152027, 1.421413741, -0.284496736, 0.254829592):
        np.add(y, c, out=y)  # (... - 1.453152027) etc.: adding the negative is the same
        np.multiply(y, t, out=y)
    np.multiply(y, e, out=y)
    np.subtract(1.0, y, out=y)
    np.sign(x, out=x)
    np.multiply(x, y, out=x)
    return x
