"""The lattice grasp region (contact template cells) of a candidate.

The paper's *mean of stiffness* (eqs 13-14) has one definition, :func:`gentlegrasp.metrics.
mean_of_stiffness` (re-exported as ``gentlegrasp_fge.mean_of_stiffness``); the scorers call it for
``info["mean_stiffness"]``. The engine's ``"mean_stiffness"`` score kind is the search statistic
on this lattice region (see docs/fge.md for how the two relate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gentlegrasp.types import GraspCandidate

from ._lattice import image_to_lattice, lattice_source_pixel, quantized_rotation

__all__ = ["GraspRegion"]


@dataclass(frozen=True)
class GraspRegion:
    """The rectangle between the open fingers (the contact template T_t) of one grasp.

    Cells ``|a| <= half_width``, ``|b| <= half_opening`` around lattice point ``(li, lj)`` of the
    lattice of ``angle`` (see :mod:`gentlegrasp_fge._lattice`), in an image of ``shape`` (H, W).
    """

    angle: float
    li: int
    lj: int
    half_opening: int
    half_width: int
    shape: tuple[int, int]

    def cells(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) int64 of the pixel sampled by each cell (may lie outside the image)."""
        a = np.arange(self.li - self.half_width, self.li + self.half_width + 1)[:, None]
        b = np.arange(self.lj - self.half_opening, self.lj + self.half_opening + 1)[None, :]
        cq, sq = quantized_rotation(self.angle)
        r, c = lattice_source_pixel(a, b, cq, sq, self.shape)
        return r.ravel(), c.ravel()

    def to_dict(self) -> dict[str, Any]:
        return {
            "angle": self.angle,
            "li": self.li,
            "lj": self.lj,
            "half_opening": self.half_opening,
            "half_width": self.half_width,
            "shape": list(self.shape),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GraspRegion:
        try:
            return cls(
                float(d["angle"]),
                int(d["li"]),
                int(d["lj"]),
                int(d["half_opening"]),
                int(d["half_width"]),
                (int(d["shape"][0]), int(d["shape"][1])),
            )
        except (KeyError, TypeError, IndexError) as e:
            raise ValueError(f"grasp region: malformed parameters {d!r} ({e})") from None

    @classmethod
    def from_candidate(cls, candidate: GraspCandidate) -> GraspRegion:
        """The region stored by the fge scorers in ``candidate.info["region"]``."""
        region = candidate.info.get("region") if isinstance(candidate.info, dict) else None
        if region is None:
            raise ValueError(
                "candidate: info has no 'region' (not made by an fge scorer); build a GraspRegion "
                "with GraspRegion.from_center(...)"
            )
        return cls.from_dict(region)

    @classmethod
    def from_center(
        cls,
        row: float,
        col: float,
        angle: float,
        *,
        opening_px: float,
        width_px: float,
        shape: tuple[int, int],
    ) -> GraspRegion:
        """The region of a grasp centred near image position (row, col): the nearest lattice point."""
        if not 0 <= angle < math.pi + 1e-9:
            raise ValueError(f"angle: expected [0, pi) radians, got {angle}")
        if opening_px < 1 or width_px < 1:
            raise ValueError(
                f"opening_px / width_px: expected >= 1 pixel, got {opening_px}, {width_px}"
            )
        cq, sq = quantized_rotation(angle)
        li, lj = image_to_lattice(row, col, cq, sq, shape)
        return cls(
            float(angle),
            int(np.rint(li)),
            int(np.rint(lj)),
            max(0, int(round((opening_px - 1) / 2))),
            max(0, int(round((width_px - 1) / 2))),
            (int(shape[0]), int(shape[1])),
        )
