"""Hand templates T_t (contact) and T_c (collision) of a parallel two-finger gripper."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gentlegrasp.types import GripperSpec

from ._lattice import orientation_angles

__all__ = [
    "MIN_OPENING_PX",
    "HandTemplates",
    "box3_widths",
    "gaussian_weights",
    "hand_fits",
    "make_templates",
    "smoothing_kernel",
]

#: The smallest opening the contact template takes, pixels (``2h + 1`` with ``h >= 0``); a
#: finger is at least one pixel wide (``g >= 0``) and thick (``t >= 1``) by rounding.
MIN_OPENING_PX = 1.0


@dataclass(frozen=True)
class HandTemplates:
    """The two templates on the rotated lattice of each orientation (see :mod:`._lattice`).

    On the lattice of orientation ``theta_k = k * pi / orientations`` (columns ``b`` along the
    closing direction, rows ``a`` along the finger width), relative to the grasp centre:

    * contact template T_t: ``|a| <= half_width`` and ``|b| <= half_opening`` -- the region swept
      between the open fingers, ``(2 * half_width + 1) x (2 * half_opening + 1)`` cells;
    * collision template T_c: ``|a| <= half_width`` and
      ``half_opening < |b| <= half_opening + thickness`` -- the two finger footprints.

    Attributes:
        half_opening: h, pixels; the opening spans ``2h + 1`` pixels.
        half_width: g, pixels; a finger is ``2g + 1`` pixels wide.
        thickness: t >= 1, pixels; finger thickness along the closing direction.
        orientations: K, the number of orientations over 180 degrees.
        px_per_m: image scale the sizes were computed at (pixels per metre).
        opening: the finger opening in metres these templates model.
    """

    half_opening: int
    half_width: int
    thickness: int
    orientations: int
    px_per_m: float
    opening: float

    def __post_init__(self) -> None:
        if self.half_opening < 0 or self.half_width < 0 or self.thickness < 1:
            raise ValueError(
                f"HandTemplates: expected half_opening >= 0, half_width >= 0, thickness >= 1, got "
                f"{self.half_opening}, {self.half_width}, {self.thickness}"
            )
        if self.orientations < 1:
            raise ValueError(f"HandTemplates.orientations: expected >= 1, got {self.orientations}")

    @property
    def angles(self) -> np.ndarray:
        """(K,) float64 closing-direction angles in [0, pi), radians."""
        return orientation_angles(self.orientations)

    @property
    def hand_cells(self) -> tuple[int, int]:
        """The whole hand's cells (contact template and both fingers): ``2 (h + t) + 1`` along
        the closing direction, ``2g + 1`` across."""
        return 2 * (self.half_opening + self.thickness) + 1, 2 * self.half_width + 1

    @property
    def contact_area(self) -> int:
        """Number of cells of T_t."""
        return (2 * self.half_opening + 1) * (2 * self.half_width + 1)

    @property
    def reach(self) -> float:
        """Distance (pixels) from the centre to the farthest contact-template cell."""
        return math.hypot(self.half_opening, self.half_width)

    def kernels(self) -> tuple[np.ndarray, np.ndarray]:
        """(T_t, T_c) as (2g+1, 2h+2t+1) uint8 0/1 kernels on the lattice, centre in the middle."""
        h, g, t = self.half_opening, self.half_width, self.thickness
        tt = np.zeros((2 * g + 1, 2 * (h + t) + 1), np.uint8)
        tc = np.zeros_like(tt)
        tt[:, t : t + 2 * h + 1] = 1
        tc[:, :t] = 1
        tc[:, t + 2 * h + 1 :] = 1
        return tt, tc


def make_templates(
    gripper: GripperSpec,
    *,
    px_per_m: float,
    orientations: int = 16,
    opening: float | None = None,
) -> HandTemplates:
    """Templates of ``gripper`` at an image scale of ``px_per_m`` pixels per metre.

    ``opening`` (m, default ``gripper.max_opening``) must lie in
    ``[gripper.min_opening, gripper.max_opening]``. Sizes are rounded to whole pixels:
    ``2h + 1 = opening * px_per_m``, ``2g + 1 = finger_width * px_per_m``,
    ``t = max(1, finger_thickness * px_per_m)``.
    """
    if not (isinstance(px_per_m, (int, float)) and math.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"px_per_m: expected a positive finite number, got {px_per_m!r}")
    if orientations < 1:
        raise ValueError(f"orientations: expected >= 1, got {orientations}")
    op = gripper.max_opening if opening is None else float(opening)
    if not gripper.min_opening <= op <= gripper.max_opening + 1e-12:
        raise ValueError(
            f"opening: expected {gripper.min_opening}-{gripper.max_opening} m for this gripper, got {op}"
        )
    open_px = op * px_per_m
    # a relative tolerance: an opening of N px converted to metres and back (``--gripper-px``)
    # may come out one rounding step below N
    if open_px * (1.0 + 1e-9) < MIN_OPENING_PX:
        raise ValueError(
            f"opening: {op} m is {open_px:.3g} px at {px_per_m:.4g} px/m; the contact template needs "
            "at least one pixel (check the intrinsics / px_per_m)"
        )
    h = max(0, int(round((open_px - 1.0) / 2.0)))
    g = max(0, int(round((gripper.finger_width * px_per_m - 1.0) / 2.0)))
    t = max(1, int(round(gripper.finger_thickness * px_per_m)))
    return HandTemplates(h, g, t, int(orientations), float(px_per_m), op)


def hand_fits(templates: HandTemplates, shape: tuple[int, int]) -> bool:
    """Whether the whole hand (contact template and both fingers, ``2 (h + t) + 1`` lattice
    cells along the closing direction, ``2g + 1`` across) can lie inside an (H, W) image at one
    of its orientations at least: a necessary condition for any grasp when cells outside the
    image collide (``missing: collision``). At orientation k the cells span
    ``|c| (2 (h + t)) + |s| (2g)`` pixels in x and ``|s| (2 (h + t)) + |c| (2g)`` in y
    (``c, s`` the quantised cosine and sine of :mod:`._lattice`), and the sampled pixels of a
    span of ``x`` pixels cover more than ``x`` columns: the hand needs ``x < W`` and ``y < H``.
    False only when no orientation passes, so a hand that could fit is never refused."""
    from ._lattice import FRAC, quantized_rotation

    H, W = shape
    length, width = (n - 1 for n in templates.hand_cells)  # spans between the end cells
    for a in templates.angles:
        cq, sq = (abs(v) / FRAC for v in quantized_rotation(float(a)))
        if cq * length + sq * width < W and sq * length + cq * width < H:
            return True
    return False


#: Largest Gaussian sigma the engine smooths with, pixels (a 1801-pixel kernel).
MAX_SIGMA_PX = 300.0


def gaussian_weights(sigma_px: float) -> tuple[np.ndarray, int]:
    """Integer 1-D Gaussian weights and the 2-D normaliser ``sum(w) ** 2``.

    ``w[k] = round(W0 * exp(-k^2 / (2 sigma^2)))`` for ``|k| <= ceil(3 sigma)`` (zero tails
    dropped), with ``W0`` the largest integer that keeps ``sum(w)**2 < 2**24``: filtering a 0/1
    image with the separable kernel ``w w^T`` then gives exact integers even in float32, so equal
    graspabilities compare equal and ties are broken deterministically.
    """
    if not (math.isfinite(sigma_px) and sigma_px > 0):
        raise ValueError(f"gaussian sigma: expected a positive number of pixels, got {sigma_px}")
    if sigma_px > MAX_SIGMA_PX:
        raise ValueError(f"gaussian sigma: {sigma_px:.4g} px is too large (max 300 px)")
    R = max(1, int(math.ceil(3.0 * sigma_px)))
    k = np.arange(-R, R + 1, dtype=np.float64)
    e = np.exp(-(k**2) / (2.0 * sigma_px**2))
    w0 = math.floor((4095 - (2 * R + 1) / 2.0) / e.sum())
    w = np.round(w0 * e)
    nz = np.flatnonzero(w)
    w = w[nz[0] : nz[-1] + 1]
    total = int(w.sum())
    assert total * total < 2**24
    return w.astype(np.float32), total * total


def box3_widths(sigma_px: float) -> tuple[int, int, int]:
    """Odd widths of three box filters whose composition has a standard deviation near ``sigma_px``.

    A box of odd width w has variance (w^2 - 1) / 12; three passes add their variances. The
    widths are ``wl`` or ``wl + 2`` (``wl`` the largest odd width <= sqrt(4 sigma^2 + 1)), mixed to
    get closest to ``sigma_px`` (the 3-fold box filter is the classic O(1)-per-pixel Gaussian
    approximation, a quadratic B-spline kernel).
    """
    if not (math.isfinite(sigma_px) and sigma_px > 0):
        raise ValueError(f"smoothing sigma: expected a positive number of pixels, got {sigma_px}")
    if sigma_px > MAX_SIGMA_PX:
        raise ValueError(f"smoothing sigma: {sigma_px:.4g} px is too large (max 300 px)")
    ideal = math.sqrt(4.0 * sigma_px**2 + 1.0)
    wl = max(1, int(math.floor(ideal)))
    if wl % 2 == 0:
        wl -= 1
    wu = wl + 2
    vl, vu = (wl * wl - 1) / 12.0, (wu * wu - 1) / 12.0
    best = min(range(4), key=lambda m: abs(math.sqrt(m * vl + (3 - m) * vu) - sigma_px))
    return tuple([wl] * best + [wu] * (3 - best))  # type: ignore[return-value]


def smoothing_kernel(sigma_px: float, smoothing: str = "gaussian") -> tuple[np.ndarray, int]:
    """The 1-D integer kernel ``w`` (2-D kernel ``w w^T``) of FGE's graspability smoothing and
    its 2-D normaliser ``sum(w)**2``.

    ``"gaussian"``: :func:`gaussian_weights`. ``"box3"``: the convolution of three all-ones boxes
    of :func:`box3_widths` (computed as three box filters).
    """
    if smoothing == "gaussian":
        return gaussian_weights(sigma_px)
    if smoothing == "box3":
        k = np.ones(1)
        for w in box3_widths(sigma_px):
            k = np.convolve(k, np.ones(w))
        total = int(k.sum())
        return k.astype(np.float64), total * total
    raise ValueError(f"smoothing: expected 'gaussian' or 'box3', got {smoothing!r}")
