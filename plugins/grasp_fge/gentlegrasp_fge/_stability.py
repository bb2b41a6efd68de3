"""The ``stiffness_stability`` scorer: FGE's candidates ranked by their expected outcome.

FGE (:class:`._scorer.FGEScorer`) proposes a pool of collision-free grasps (``pool`` best by
graspability, ``pool_nms_radius`` apart). Each is then measured in the depth image and the
estimated stiffness map, on the lattice cells of its contact template
(:meth:`._metric.GraspRegion.cells`: rows ``a`` along the finger width, columns ``b`` along the
closing direction ``d = (cos angle, sin angle)`` in image (x=col, y=row) coordinates):

* the pads: per row the first / last cell above the fingertip level (depth < tip); the rigid
  pads stop at the outermost of them (``b1 = min``, ``b2 = max``), so the predicted item width is
  ``(b2 - b1 + 1) * step / px_per_m`` and each pad presses the cells within ``pad_depth`` of its
  plane (its patch; ``pad_contact`` = fraction of the pad's rows in the patch);
* pad stiffness: ``k_pad = mean over the patch of k(s)``, ``k(s) = k_soft (k_hard / k_soft) **
  ((clip(s, 0.1, 1) - 0.1) / 0.9)`` (the world's compliance law, a MEAN over the patch, never a
  sum), ``s_pad`` the mean estimated score of both patches;
* predicted closure ``2F/k``: ``F / k_pad1 + F / k_pad2`` (m) and predicted deformation
  ``D = closure / width`` (eq 15's ratio, as a fraction);
* antipodal alignment: the surface normal from the depth gradient, ``n ~ (dz/dx, dz/dy, -1)``
  (metric slopes), at each patch row's boundary cell; its horizontal component along ``-d``
  (pad 1) / ``+d`` (pad 2) is 1 for a vertical wall square to the closing axis, ``cos(tilt)`` for
  a wall turned in the image plane and small for a sloped surface (a bottle's shoulder).
  ``A = mean(A1, A2)``;
* torque arm: distance (m) from the item's height-weighted centroid (its segmentation label, else
  its connected region above the support) to the grasp axis, across the axis: gravity's lever
  about the pads' contact line;
* contact ratio ``rho``: contact (depth < tip - grasp_depth) over collision (depth < tip) cells
  in the hand (§5.2's slippage predictor).

Gated candidates (alignment, pad contact, contact ratio, torque arm, deformation budget, fit)
rank after every ungated one, in FGE's order (graspability): where no candidate passes, the
scorer falls back to FGE's choice, and it returns grasps whenever FGE does.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from gentlegrasp.types import Frame, GraspCandidate, GripperSpec, StiffnessMap

from ._engine import FGEMaps, Peak, fge_maps
from ._images import check_depth, support_depth
from ._lattice import quantized_rotation
from ._metric import GraspRegion
from ._options import FGEOptions, StiffnessStabilityOptions
from ._scorer import FGEScorer

__all__ = [
    "GraspFeatures",
    "StabilityImages",
    "StiffnessStabilityScorer",
    "grasp_features",
    "k_of_score",
]


def k_of_score(s: np.ndarray, k_soft: float = 4000.0, k_hard: float = 80000.0) -> np.ndarray:
    """Pad-contact stiffness (N/m) of stiffness scores ``s`` (any shape): log-linear from
    ``k_soft`` at 0.1 to ``k_hard`` at 1.0, scores clipped to [0.1, 1]."""
    a = np.clip(np.asarray(s, dtype=np.float64), 0.1, 1.0)
    return k_soft * (k_hard / k_soft) ** ((a - 0.1) / 0.9)


@dataclasses.dataclass(frozen=True)
class GraspFeatures:
    """What :func:`grasp_features` measures for one grasp (lengths m, stiffness N/m)."""

    width: float
    pad_contact: tuple[float, float]
    pad_score: tuple[float, float]
    pad_k: tuple[float, float]
    closure: float
    deformation: float
    alignment: tuple[float, float]
    torque_arm: float
    contact_ratio: float
    region_stiffness: float

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()
        }


class StabilityImages:
    """Per-frame images shared by every candidate: filled depth, its gradient, item labels."""

    def __init__(self, frame: Frame, o: StiffnessStabilityOptions) -> None:
        import cv2

        depth = check_depth(frame.depth, name="Frame.depth")
        finite = np.isfinite(depth)
        if o.support_percentile is not None:
            support = support_depth(depth, o.support_percentile)
        else:
            support = float(np.nanmax(depth))
        self.depth = np.where(finite, depth, np.float32(support)).astype(np.float64)
        self.gy, self.gx = np.gradient(self.depth)  # m per pixel
        self.support = support
        height = np.clip(support - self.depth, 0.0, None)
        if frame.segmentation is not None:
            self.labels = np.asarray(frame.segmentation).astype(np.int64)
        else:
            obj = (height > o.support_clearance).astype(np.uint8)
            _, lab = cv2.connectedComponents(obj, connectivity=8)
            self.labels = lab.astype(np.int64)
        self.height = height
        self._centroids: dict[int, tuple[float, float] | None] = {}

    def centroid(self, label: int) -> tuple[float, float] | None:
        """Height-weighted centroid (x=col, y=row) of item ``label``, pixels."""
        if label not in self._centroids:
            m = self.labels == label
            w = self.height * m
            tot = float(w.sum())
            if tot <= 0:
                w, tot = m.astype(np.float64), float(m.sum())
            if tot <= 0:
                self._centroids[label] = None
            else:
                yy, xx = np.nonzero(w)
                ww = w[yy, xx]
                self._centroids[label] = (
                    float((xx * ww).sum() / tot),
                    float((yy * ww).sum() / tot),
                )
        return self._centroids[label]


def grasp_features(
    scene: StabilityImages,
    stiffness: np.ndarray,
    region: GraspRegion,
    *,
    center_xy: tuple[float, float],
    tip_depth: float,
    grasp_depth: float,
    px_per_m: float,
    o: StiffnessStabilityOptions,
    contact: np.ndarray | None = None,
) -> GraspFeatures | None:
    """Measure one grasp (see the module doc); None when nothing lies between the fingers.

    ``contact``: the (H, W) bool contact image I_t of the grasp's height for the region's mean
    of stiffness (default: depth < tip - grasp_depth)."""
    H, W = scene.depth.shape
    n_a, n_b = 2 * region.half_width + 1, 2 * region.half_opening + 1
    rows, cols = region.cells()
    ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    r = np.clip(rows, 0, H - 1).reshape(n_a, n_b)
    c = np.clip(cols, 0, W - 1).reshape(n_a, n_b)
    ok = ok.reshape(n_a, n_b)
    z = scene.depth[r, c]
    coll = ok & (z < tip_depth)
    has = coll.any(axis=1)
    if not has.any():
        return None
    cq, sq = quantized_rotation(region.angle)
    step = math.hypot(cq, sq) / 512.0  # pixels per lattice cell
    first = np.argmax(coll, axis=1)
    last = n_b - 1 - np.argmax(coll[:, ::-1], axis=1)
    b1, b2 = int(first[has].min()), int(last[has].max())
    width = (b2 - b1 + 1) * step / px_per_m
    # a cell is pressed when its centre lies within pad_depth of the pad plane (the outer face
    # of the first cell hit): b - b1 + 1/2 <= pad_depth in cells
    dcells = o.pad_depth * px_per_m / step - 0.5
    touch1 = has & (first <= b1 + dcells)
    touch2 = has & (last >= b2 - dcells)
    bidx = np.arange(n_b)[None, :]
    patch1 = coll & (bidx <= b1 + dcells)
    patch2 = coll & (bidx >= b2 - dcells)
    S = stiffness[r, c]
    k1 = float(k_of_score(S[patch1], o.k_soft, o.k_hard).mean())
    k2 = float(k_of_score(S[patch2], o.k_soft, o.k_hard).mean())
    closure = o.force / k1 + o.force / k2

    # surface normals from the depth gradient (metric slopes at the grasp scale)
    dx, dy = math.cos(region.angle), math.sin(region.angle)
    gx = scene.gx[r, c] * px_per_m
    gy = scene.gy[r, c] * px_per_m
    horiz = (gx * dx + gy * dy) / np.sqrt(1.0 + gx * gx + gy * gy)  # n . d, n outward

    def _align(touch: np.ndarray, edge: np.ndarray, sign: float) -> float:
        vals = []
        for a in np.flatnonzero(touch):
            e = int(edge[a])
            lo, hi = max(0, e - 1), min(n_b, e + 2)
            vals.append(float(np.max(sign * horiz[a, lo:hi])))
        return max(0.0, float(np.mean(vals))) if vals else 0.0

    a1 = _align(touch1, first, -1.0)  # pad 1 sits at -d: the outward normal points along -d
    a2 = _align(touch2, last, +1.0)

    # torque arm of the grasp axis from the item's centroid (across the axis)
    lab = scene.labels[r[coll], c[coll]]
    lab = lab[lab > 0]
    arm = math.inf
    if lab.size:
        cen = scene.centroid(int(np.bincount(lab).argmax()))
        if cen is not None:
            off = (cen[0] - center_xy[0]) * -dy + (cen[1] - center_xy[1]) * dx
            arm = abs(off) / px_per_m
    contact_d = ok & (z < tip_depth - grasp_depth)
    it = contact_d if contact is None else ok & np.asarray(contact, bool)[r, c]
    ist = S * it  # eqs 13-14 on the lattice cells of the region: mean over R = #(I_st > 0)
    n_r = int(np.count_nonzero(ist > 0))
    return GraspFeatures(
        width=width,
        pad_contact=(float(touch1.sum()) / n_a, float(touch2.sum()) / n_a),
        pad_score=(float(S[patch1].mean()), float(S[patch2].mean())),
        pad_k=(k1, k2),
        closure=closure,
        deformation=closure / width,
        alignment=(a1, a2),
        torque_arm=arm,
        contact_ratio=float(contact_d.sum()) / float(coll.sum()),
        region_stiffness=float(ist.sum()) / n_r if n_r else 0.0,
    )


class StiffnessStabilityScorer(FGEScorer):
    """FGE's candidates re-scored by expected outcome: stiff pads, small predicted deformation,
    square antipodal contacts and a short torque arm (docs/fge.md)."""

    name = "stiffness_stability"
    needs_stiffness = True
    ignores_stiffness = False  # its ranking reads the map (pad and region stiffness, 2F/k)
    options: StiffnessStabilityOptions

    @staticmethod
    def _default_options() -> StiffnessStabilityOptions:
        return StiffnessStabilityOptions()

    def _pool(self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec):
        """FGE's candidates: per grasp height and orientation the ``pool`` best by graspability,
        ``pool_nms_radius`` apart (FGE's own top-k keeps one orientation per place; the pool
        keeps every orientation, so a wide face's long-axis grasp competes with the cross grasp).

        Returns ``(fge, prep, peaks)``: the FGE scorer, its :class:`Prepared` frame (None: nothing
        to grasp) and the pool's :class:`Peak` s (``level`` set), best graspability first."""
        o = self.options
        base = {k: getattr(o, k) for k in FGEOptions.model_fields}
        fge = FGEScorer(FGEOptions(**base))
        prep = fge.prepare(frame, stiffness, gripper)
        peaks: list[Peak] = []
        if prep is None:
            return fge, None, peaks
        for level, lv in enumerate(prep.levels):
            maps = fge_maps(
                prep.contacts[level],
                prep.collisions[level],
                lv.templates,
                sigma_px=lv.sigma_px,
                min_contact_px=lv.min_contact_px,
                slip_max_ratio=o.slip_max_ratio if o.mode == "clutter" else None,
                outside=o.missing,
                smoothing=lv.smoothing,
            )
            r_px = o.pool_nms_radius * lv.templates.px_per_m
            for m in maps.maps:
                one = FGEMaps(maps.templates, maps.shape, maps.kind, [m], [])
                peaks.extend(dataclasses.replace(p, level=level) for p in one.peaks(o.pool, r_px))
        peaks.sort(key=lambda p: -p.score)
        return fge, prep, peaks

    def _gates(self, f: GraspFeatures, opening: float) -> list[str]:
        """Names of the gates grasp features ``f`` fail (an empty list: it passes)."""
        o = self.options
        out = []
        if min(f.alignment) < o.min_alignment:
            out.append("alignment")
        if min(f.pad_contact) < o.min_pad_contact:
            out.append("pad_contact")
        if f.contact_ratio < o.min_contact_ratio:
            out.append("contact_ratio")
        if o.max_torque_arm is not None and f.torque_arm > o.max_torque_arm:
            out.append("torque_arm")
        if o.max_deformation is not None and f.deformation > o.max_deformation:
            out.append("deformation")
        if f.width + o.min_clearance > opening or f.closure >= f.width:
            out.append("fit")
        return out

    def _rank_key(
        self, gates: list[str], graspability: float, value: float, index: int
    ) -> tuple[int, float, int]:
        """Sort key of a pool candidate (smaller first): ungated ones by value, then the gated
        ones in FGE's order (graspability), so where every grasp is gated FGE's choice leads."""
        return (0, -value, index) if not gates else (1, -graspability, index)

    def _value(self, graspability: float, f: GraspFeatures) -> float:
        """The expected-outcome value of a grasp (see StiffnessStabilityOptions)."""
        o = self.options
        arm = f.torque_arm if math.isfinite(f.torque_arm) else 10.0 * o.torque_ref
        if o.pad_combine == "min":
            s_pad = min(f.pad_score)
        else:
            s_pad = (f.pad_score[0] + f.pad_score[1]) / 2.0
        return float(
            o.w_graspability * graspability
            + o.w_pad_stiffness * s_pad
            + o.w_region_stiffness * f.region_stiffness
            + o.w_alignment * (f.alignment[0] + f.alignment[1]) / 2.0
            + o.w_contact_ratio * f.contact_ratio
            - o.w_deformation * f.deformation / o.deformation_ref
            - o.w_torque * arm / o.torque_ref
        )

    def score(
        self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec
    ) -> list[GraspCandidate]:
        """Ranked grasps, best first (score = the expected-outcome value); ``[]`` when FGE finds none."""
        o = self.options
        S = self._check_inputs(frame, stiffness, gripper)
        assert S is not None  # needs_stiffness: _check_inputs raised otherwise
        fge, prep, pool = self._pool(frame, stiffness, gripper)
        if prep is None or not pool:
            return []
        scene = StabilityImages(frame, o)
        Sf = np.asarray(S, dtype=np.float64)
        H, W = frame.shape
        ranked: list[tuple[tuple[int, float, int], Peak, GraspFeatures, list[str], float]] = []
        for i, p in enumerate(pool):
            lv = prep.levels[p.level]
            T = lv.templates
            f = grasp_features(
                scene,
                Sf,
                GraspRegion(p.angle, p.li, p.lj, T.half_opening, T.half_width, (H, W)),
                center_xy=(p.x, p.y),
                tip_depth=float(prep.tips[p.level]),
                grasp_depth=gripper.grasp_depth,
                px_per_m=T.px_per_m,
                o=o,
                contact=prep.contacts[p.level],
            )
            if f is None:
                continue
            gates = self._gates(f, T.opening)
            v = self._value(p.score, f)
            ranked.append((self._rank_key(gates, p.score, v, i), p, f, gates, v))
        ranked.sort(key=lambda t: t[0])
        out: list[GraspCandidate] = []
        kept: list[Peak] = []
        for (_, _, i), p, f, gates, v in ranked:
            lv = prep.levels[p.level]
            r_px = o.nms_radius * lv.templates.px_per_m
            if any((p.x - k.x) ** 2 + (p.y - k.y) ** 2 < r_px**2 for k in kept):
                continue
            kept.append(p)
            c = fge._candidate(
                p,
                lv,
                frame,
                prep.stiffness,
                prep.contacts[p.level],
                prep.collisions[p.level],
                prep.support,
                "graspability",
                gripper.grasp_depth,
                gripper.finger_width,
            )
            info = {
                **c.info,
                "scorer": self.name,
                "score_kind": "stability",
                "pool_rank": i,
                "pool_score": p.score,
                "stability": {**f.to_dict(), "gated": gates, "value": v},
            }
            out.append(dataclasses.replace(c, score=v, info=info))
            if len(out) >= o.top_k:
                break
        return out
