"""The grasp region of a candidate and the paper's *mean of stiffness* (eqs 13-14)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gentlegrasp.types import GraspCandidate

from ._lattice import image_to_lattice, lattice_source_pixel, quantized_rotation

__all__ = ["GraspRegion", "mean_of_stiffness"]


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


def mean_of_stiffness(
    grasp: GraspCandidate | GraspRegion,
    stiffness: np.ndarray,
    *,
    contact: np.ndarray | None = None,
) -> float:
    """Mean of stiffness of a grasp (paper eqs 13-14).

    The grasp region (:class:`GraspRegion`, L cells) is cropped from ``I_st = S o I_t``; with
    ``s_k`` its values, ``R = #{k : s_k > 0}`` and the result is ``sum(s_k) / R`` (0.0 when
    ``R == 0``). Cells outside the image count as 0.

    Args:
        grasp: a candidate from an fge scorer (its ``info["region"]``) or a :class:`GraspRegion`.
        stiffness: (H, W) stiffness in [0, 1] (e.g. the ground truth ``Frame.stiffness_gt``, 0 on
            background, for the paper's Table 2).
        contact: optional (H, W) bool contact image ``I_t`` (e.g. the object mask); without it
            ``I_st = S`` (right when S is 0 off the object).
    """
    region = grasp if isinstance(grasp, GraspRegion) else GraspRegion.from_candidate(grasp)
    S = np.asarray(stiffness)
    if S.ndim != 2 or tuple(S.shape) != tuple(region.shape):
        raise ValueError(
            f"stiffness: expected shape {tuple(region.shape)} (the grasp's image), got {S.shape}"
        )
    if contact is not None and np.shape(contact) != S.shape:
        raise ValueError(f"contact: expected shape {S.shape}, got {np.shape(contact)}")
    rows, cols = region.cells()
    return _mean_on_cells(rows, cols, S, contact)


def _mean_on_cells(
    rows: np.ndarray, cols: np.ndarray, S: np.ndarray, contact: np.ndarray | None
) -> float:
    H, W = S.shape
    ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    s = np.zeros(rows.shape, np.float64)
    s[ok] = S[rows[ok], cols[ok]]
    if contact is not None:
        s[ok] *= np.asarray(contact)[rows[ok], cols[ok]].astype(bool)
    R = int(np.count_nonzero(s > 0))
    return float(s.sum() / R) if R else 0.0
