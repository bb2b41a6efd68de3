"""The ``fge`` and ``stiffness_fge`` grasp scorers: Frame -> ranked GraspCandidates."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction
from typing import Any, NamedTuple

import numpy as np

from gentlegrasp.metrics import mean_of_stiffness, mean_of_stiffness_many
from gentlegrasp.types import (
    Frame,
    GraspCandidate,
    GripperSpec,
    StiffnessMap,
    grasp_candidates,
    grasp_pose_cam,
    grasp_poses_cam,
)

from ._engine import LevelSpec, Peak, encode_levels, evaluate, hand_cells, quantize_stiffness
from ._images import _threshold, auto_tip_depth, check_depth, clutter_levels, support_depth
from ._lattice import lattice_source_pixel, quantized_rotation
from ._metric import GraspRegion
from ._options import FGEOptions, StiffnessFGEOptions
from ._templates import MAX_SIGMA_PX, make_templates

__all__ = ["FGEScorer", "Prepared", "StiffnessFGEScorer", "grasp_pose_cam"]


@dataclasses.dataclass(frozen=True)
class Prepared:
    """What a scorer evaluates for one frame (see :meth:`FGEScorer.prepare`).

    ``stiffness`` (H, W) float32 or None; ``depth`` the checked depth; ``support`` the support
    depth (m) or None; per grasp height: ``tips`` (fingertip depth, m), ``contacts`` /
    ``collisions`` (bool I_t / I_c) and ``levels`` (templates and thresholds)."""

    stiffness: np.ndarray | None
    depth: np.ndarray
    support: float | None
    tips: list[float]
    contacts: list[np.ndarray]
    collisions: list[np.ndarray]
    levels: list[LevelSpec]


class _Rect(NamedTuple):
    """What :func:`gentlegrasp.metrics.mean_of_stiffness` reads of a candidate (the grasp's
    pixel centre, closing angle in radians and opening in metres), before it is built."""

    row: int
    col: int
    angle: float
    opening: float


#: ``threads`` apply only when an evaluated map has at least this many lattice points on
#: average (a height's contact box grown by the template's reach on every side): smaller maps
#: are too little work to share between Python threads (on the 2-core dev machine two threads
#: ran the 256 x 256 benchmark frames, about 12 000-40 000 points a map, 0.6-0.9x as fast as
#: one; the 640 x 480 ones, 150 000-210 000, 1.1-1.3x). The candidates are the same either way.
THREADS_MIN_MAP_POINTS = 80_000

#: the most pixel-levels (image pixels x grasp heights) one frame is scored at: the heights'
#: contact and collision images take 2 bytes per pixel-level, the code image and each
#: orientation's warped planes 2 bits more, the maps of heights that cut through items the
#: rest: 3.8 bytes per pixel-level measured with most heights above the items, 6.7-8.9 with
#: every height cutting through them (review 18 D6), so about 1.2 GB at this limit. Time grows
#: with the heights that have contact (2000 of them on 320 x 240: 107 s, AMD EPYC, loaded).
#: Any number of heights up to this.
MAX_PIXEL_LEVELS = 2**27


def min_contact_cells(min_contact: float, area: int) -> int:
    """``m = max(1, ceil(min_contact * |T_t|))``, the least contact cells of a grasp
    (docs/fge.md), computed exactly: ``min_contact`` is taken as the decimal it is written as
    (its shortest ``repr``, which reads back as the same float: 0.07 is 7/100), so a product
    that is a whole number is that number. The float product rounds up one cell too many
    where it lands just above it (0.07 x 100 is 7.000000000000001 in floating point, whose
    ceil is 8; the exact rational of the float 0.07 is above 7/100 too)."""
    return max(1, math.ceil(Fraction(repr(float(min_contact))) * area))


def heights_budget_problem(n_heights: int, width: int, height: int) -> str | None:
    """Why ``n_heights`` grasp heights on a ``width`` x ``height`` frame are more than the
    :data:`MAX_PIXEL_LEVELS` one frame is scored at (``heights (N) on a W x H frame ...; use
    at most M heights here``); None when they fit."""
    size = width * height
    if size * n_heights <= MAX_PIXEL_LEVELS:
        return None
    return (
        f"heights ({n_heights}) on a {width} x {height} frame are {size * n_heights:,} "
        f"pixel-levels, above the {MAX_PIXEL_LEVELS:,} one frame is scored at (about 1.2 GB of "
        f"memory); use at most {MAX_PIXEL_LEVELS // size} heights here"
    )


def frame_problem(options: FGEOptions, width: int, height: int) -> str | None:
    """What ``options`` cannot score on any ``width`` x ``height`` frame, known before a frame
    exists: explicit ``heights`` over the pixel-level budget (:func:`heights_budget_problem`;
    the clutter search's heights depend on the depth, and :meth:`FGEScorer.prepare` checks
    them); None when nothing is known to fail. Read by ``evaluate grasps`` before any scene."""
    if options.heights is None or options.contact_source != "depth":
        return None
    return heights_budget_problem(len(options.heights), width, height)


def _threads_for(prep: Prepared, threads: int) -> int:
    """The threads the engine gets for a prepared frame: ``threads``, or 1 when its maps are
    small (:data:`THREADS_MIN_MAP_POINTS`)."""
    if threads <= 1:
        return threads
    import cv2

    sizes = []
    for it, lv in zip(prep.contacts, prep.levels, strict=True):
        _, _, w, h = cv2.boundingRect(it.view(np.uint8))
        if w and h:
            r = 2 * lv.templates.reach
            sizes.append((h + r) * (w + r))
    return threads if sizes and sum(sizes) / len(sizes) >= THREADS_MIN_MAP_POINTS else 1


def _warm_engine() -> None:
    """Pay the FGE engine's one-time cost when a scorer is built rather than in its first
    score(): the process-wide, cached check that ``cv2.warpAffine`` samples exactly the lattice
    pixels (about 25 ms of CPU on the dev machine, with the NumPy modules it imports). Later
    calls return at once."""
    from ._lattice import _warp_affine_is_exact

    _warp_affine_is_exact()


class FGEScorer:
    """Fast Graspability Evaluation (Domae et al.; paper §3.2.1): stiffness-blind."""

    name = "fge"
    needs_stiffness = False
    #: The ranking never reads the stiffness map (it only reports ``info["mean_stiffness"]``):
    #: an evaluation may run one clutter episode for all estimators (see docs/evaluation.md).
    #: Not inherited: a subclass is ``False`` unless its own body says ``True`` (review 36 D1).
    ignores_stiffness = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "ignores_stiffness" not in cls.__dict__:  # a subclass re-ranks: assume it reads S
            cls.ignores_stiffness = False

    def __init__(self, options: FGEOptions | None = None) -> None:
        self.options = options if options is not None else self._default_options()
        _warm_engine()

    @staticmethod
    def _default_options() -> FGEOptions:
        return FGEOptions()

    # ------------------------------------------------------------------ helpers
    def score_kind(self) -> str:
        """The map this scorer ranks by, as :func:`gentlegrasp_fge.evaluate` takes it:
        ``graspability`` here, ``g_st`` or ``mean_stiffness`` for the stiffness scorers."""
        return "graspability"

    def _check_inputs(
        self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec
    ) -> np.ndarray | None:
        if not isinstance(frame, Frame):
            raise ValueError(
                f"{self.name}: expected a gentlegrasp Frame, got {type(frame).__name__}"
            )
        if not isinstance(gripper, GripperSpec):
            raise ValueError(f"{self.name}: expected a GripperSpec, got {type(gripper).__name__}")
        if stiffness is None:
            if self.needs_stiffness:
                raise ValueError(
                    f"{self.name}: needs a stiffness map (got None); configure a stiffness estimator "
                    "or use the stiffness-blind scorer 'fge'"
                )
            return None
        values = stiffness.values if isinstance(stiffness, StiffnessMap) else np.asarray(stiffness)
        if tuple(values.shape) != tuple(frame.shape):
            if not self.needs_stiffness:
                return None  # fge ignores stiffness (it only reports info["mean_stiffness"])
            raise ValueError(
                f"{self.name}: stiffness map shape {tuple(values.shape)} differs from the frame's "
                f"depth shape {tuple(frame.shape)}"
            )
        return values

    def _centres(self, shape: tuple[int, int]) -> np.ndarray | None:
        """(H, W) bool mask of allowed grasp centres (``roi``, ``margin``), or None: anywhere."""
        o = self.options
        if o.roi is None and o.margin == 0:
            return None
        H, W = shape
        x0, y0, x1, y1 = o.roi if o.roi is not None else (0, 0, W, H)
        if x1 > W or y1 > H:
            raise ValueError(
                f"{self.name}: roi {list(o.roi or ())} reaches outside the {W}x{H} image "
                f"(x1 <= {W}, y1 <= {H})"
            )
        m = o.margin
        r0, r1, c0, c1 = max(y0, m), min(y1, H - m), max(x0, m), min(x1, W - m)
        if r0 >= r1 or c0 >= c1:
            raise ValueError(
                f"{self.name}: margin {m} px leaves no grasp centre in the {W}x{H} image"
                + ("" if o.roi is None else f" inside roi {list(o.roi)}")
            )
        mask = np.zeros((H, W), bool)
        mask[r0:r1, c0:c1] = True
        return mask

    def _scale(self, frame: Frame, tip: float, gripper: GripperSpec) -> float:
        if self.options.px_per_m is not None:
            return float(self.options.px_per_m)
        K = frame.intrinsics
        z = tip - gripper.grasp_depth / 2.0  # middle of the finger pads
        if z <= 0:
            raise ValueError(f"{self.name}: grasp level at depth {z:.4g} m is behind the camera")
        return math.sqrt(K.fx * K.fy) / z

    def _single_tip(
        self, depth: np.ndarray, gd: float, support: float | None, mask: np.ndarray | None
    ) -> float | None:
        """The single-mode fingertip depth: ``tip_depth``, else :func:`auto_tip_depth` of the
        pixels ``mask`` (None: all) for the grasp depth ``gd`` (None where there is none)."""
        o = self.options
        if o.tip_depth is not None:
            return o.tip_depth
        return auto_tip_depth(
            depth,
            grasp_depth=gd,
            height_below_top=o.height_below_top,
            support_percentile=o.support_percentile,
            support_clearance=o.support_clearance,
            support=support,
            mask=mask,
        )

    def _depth_tips(
        self,
        frame: Frame,
        depth: np.ndarray,
        support: float | None,
        gripper: GripperSpec,
        item: np.ndarray | None,
        labels: np.ndarray | None,
    ) -> tuple[list[float], list[float], float | None]:
        """Fingertip depths and contact levels (m, camera depth) of the grasp heights, for
        ``contact_source: depth``: ``heights``, else the single-mode height or the clutter
        search (``item`` / ``labels``: ``targets: segmentation``), and the support depth."""
        o = self.options
        gd = gripper.grasp_depth
        if o.heights is not None:
            if support is None:
                support = support_depth(depth, o.support_percentile)
            heights = sorted(o.heights, reverse=True)
            tips = [support - h for h in heights]
            for h, t in zip(heights, tips, strict=True):
                if t - gd <= 0:
                    raise ValueError(
                        f"{self.name}: height {h:g} m above the support (depth {support:.4g} m) "
                        "puts the grasp behind the camera; heights must be below "
                        f"{support - gd:.4g} m ({(support - gd) * 1000:.0f} mm) here"
                    )
            return tips, [t - gd for t in tips], support
        if o.mode == "single":
            tip = self._single_tip(depth, gd, support, item)
            tips = [] if tip is None else [float(tip)]
            return tips, [t - gd for t in tips], support
        pairs = clutter_levels(
            depth,
            grasp_depth=gd,
            step=o.clutter_step,
            levels=o.clutter_levels,
            min_area_px=lambda t: o.clutter_min_area * self._scale(frame, t, gripper) ** 2,
            support_percentile=o.support_percentile,
            support_clearance=o.support_clearance,
            support=support,
            labels=labels,
            contact_margin=o.clutter_margin,
        )
        return [t for t, _ in pairs], [c for _, c in pairs], support

    def scale_excess(self, frame: Frame, gripper: GripperSpec) -> tuple[float, float] | None:
        """The first grasp height whose image scale is too fine for ``gaussian_sigma`` (above
        the engine's :data:`MAX_SIGMA_PX` pixels), as ``(fingertip depth m, px/m)``; None when
        every height is fine. The heights are those :meth:`prepare` takes from the frame's
        depth, found without the stiffness map, so that a caller can check the scale before it
        estimates one (``detect``: a too-near depth patch failed after the 5 s estimator,
        review 23 D8). None for ``contact_source`` / ``targets`` ``segmentation``
        (:meth:`prepare` checks those). Raises ``ValueError`` as :meth:`prepare` does."""
        o = self.options
        if o.contact_source != "depth" or o.targets != "all":
            return None
        depth = check_depth(frame.depth, name="Frame.depth")
        support = None
        if o.support_percentile is not None:
            support = support_depth(depth, o.support_percentile)
        tips, _, _ = self._depth_tips(frame, depth, support, gripper, None, None)
        for t in tips:
            ppm = self._scale(frame, t, gripper)
            if o.gaussian_sigma * ppm > MAX_SIGMA_PX:
                return t, ppm
        return None

    def _scale_message(
        self, frame: Frame, depth: np.ndarray, tip: float, ppm: float, gripper: GripperSpec
    ) -> str:
        """Why grasp level ``tip`` (px/m ``ppm``) is too fine for ``gaussian_sigma``, and what
        to change: the px/m limit for a fixed ``px_per_m``; for the intrinsics' scale (focal
        length / depth, where no px/m can be given) the nearest grasp level the focal length
        allows and the nearest depth of the frame."""
        o = self.options
        gs = o.gaussian_sigma
        too = (
            f"makes gaussian_sigma {gs:g} m {gs * ppm:.4g} px, above the engine's "
            f"{MAX_SIGMA_PX:g} px"
        )
        if o.px_per_m is not None:
            return (
                f"{self.name}: image scale {ppm:.4g} px/m (px_per_m) {too}; use at most "
                f"{MAX_SIGMA_PX / gs:g} px/m, or a smaller gaussian_sigma"
            )
        K = frame.intrinsics
        f = math.sqrt(K.fx * K.fy)
        z = tip - gripper.grasp_depth / 2.0
        return (
            f"{self.name}: the grasp level {z:.4g} m from the camera (the nearest depth is "
            f"{float(np.nanmin(depth)):.4g} m) is {ppm:.4g} px/m at the focal length "
            f"{f:.4g} px, which {too}; expected a grasp level at least {gs * f / MAX_SIGMA_PX:.4g} "
            "m from the camera (too-near depth pixels?), or a smaller gaussian_sigma"
        )

    # ------------------------------------------------------------------ main
    def prepare(
        self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec
    ) -> Prepared | None:
        """Checked inputs, grasp heights, contact / collision images and templates of one
        frame (everything :meth:`score` evaluates); None when there is nothing to grasp."""
        o = self.options
        S = self._check_inputs(frame, stiffness, gripper)
        depth = check_depth(frame.depth, name="Frame.depth")
        gd = gripper.grasp_depth
        support = None
        if o.support_percentile is not None:
            support = support_depth(depth, o.support_percentile)

        # ---- heights and contact / collision images
        if o.contact_source == "segmentation":
            if frame.segmentation is None:
                raise ValueError(
                    f"{self.name}: contact_source 'segmentation' needs Frame.segmentation (got None)"
                )
            mask = frame.segmentation > 0
            if not mask.any():
                return None
            tip = self._single_tip(depth, gd, support, mask)
            if tip is None:  # no depth on the mask: still score the silhouette at the median depth
                tip = float(np.nanmedian(depth)) + gd
            tips = [float(tip)]
            contacts, collisions = [mask], [mask]
        else:
            labels = item = None
            if o.targets == "segmentation":
                if frame.segmentation is None:
                    raise ValueError(
                        f"{self.name}: targets 'segmentation' needs Frame.segmentation (got None)"
                    )
                labels = frame.segmentation
                item = labels > 0
                if not item.any():
                    return None
            tips, contact_levels, support = self._depth_tips(
                frame, depth, support, gripper, item, labels
            )
            if not tips:
                return None
            problem = heights_budget_problem(len(tips), depth.shape[1], depth.shape[0])
            if problem is not None:
                raise ValueError(f"{self.name}: {problem}")
            contacts, collisions = [], []
            nan = np.isnan(depth) if o.missing == "collision" else None
            for t, c in zip(tips, contact_levels, strict=True):
                it, ic = _threshold(depth, c, t, nan)
                if item is not None:
                    it &= item  # only items are targets; everything else stays an obstacle
                contacts.append(it)
                collisions.append(ic)

        levels = []
        for t in tips:
            ppm = self._scale(frame, t, gripper)
            if o.gaussian_sigma * ppm > MAX_SIGMA_PX:
                raise ValueError(self._scale_message(frame, depth, t, ppm, gripper))
            T = make_templates(
                gripper, px_per_m=ppm, orientations=o.orientations, opening=o.opening
            )
            levels.append(
                LevelSpec(
                    T,
                    min_contact_px=min_contact_cells(o.min_contact, T.contact_area),
                    sigma_px=o.gaussian_sigma * ppm,
                    tip_depth=t,
                    smoothing=o.smoothing,
                )
            )
        return Prepared(S, depth, support, tips, contacts, collisions, levels)

    def score(
        self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec
    ) -> list[GraspCandidate]:
        """Ranked grasps, best first; ``[]`` for an empty scene. See docs/fge.md."""
        prep = self.prepare(frame, stiffness, gripper)
        if prep is None:
            return []
        return self._candidates(self._peaks(frame, prep), prep, frame, gripper)

    def _peaks(self, frame: Frame, prep: Prepared) -> list[Peak]:
        """The FGE engine's best grasps (``options.top_k``, best first) on a prepared frame."""
        o = self.options
        kind = self.score_kind()
        S, levels = prep.stiffness, prep.levels
        slip = o.slip_max_ratio if o.mode == "clutter" else None
        sq = quantize_stiffness(S) if (S is not None and kind != "graspability") else None
        # explicit heights: the NMS radius at the scale of the highest one with contact (a
        # height above every item has no grasp and must not widen it); the automatic heights
        # start where the contact does
        ref = None
        if o.heights is not None:
            ref = next((lv for lv, it in zip(levels, prep.contacts, strict=True) if it.any()), None)
        peaks, _ = evaluate(
            encode_levels(prep.contacts, prep.collisions),
            levels,
            kind=kind,
            stiffness_q=sq,
            slip_max_ratio=slip,
            outside_collision=o.missing == "collision",
            top_k=o.top_k,
            nms_radius_px=o.nms_radius * (ref or levels[0]).templates.px_per_m,
            threads=_threads_for(prep, o.threads),
            centres=self._centres(frame.shape),
        )
        return peaks

    def _candidate_of(
        self,
        p: Peak,
        prep: Prepared,
        frame: Frame,
        gripper: GripperSpec,
        mean_stiffness: float | None = None,
    ) -> GraspCandidate:
        """:meth:`_candidate` of peak ``p`` on the prepared frame ``prep``."""
        return self._candidate(
            p,
            prep.levels[p.level],
            frame,
            prep.stiffness,
            prep.contacts[p.level],
            prep.collisions[p.level],
            prep.support,
            self.score_kind(),
            gripper.grasp_depth,
            gripper.finger_width,
            mean_stiffness=mean_stiffness,
        )

    def _info(
        self, p: Peak, T, kind: str, tip: float, gd: float, support, n_t, n_c, finger, region
    ) -> dict:
        """A candidate's ``info`` (the batched and the one-at-a-time build share it)."""
        info: dict = {
            "scorer": self.name,
            "score_kind": kind,
            "level": p.level,
            "angle_index": p.angle_index,
            "center_xy": [p.x, p.y],
            "tip_depth_m": tip,
            "contact_depth_m": tip - gd,
            "px_per_m": T.px_per_m,
            "contact_area": n_t,
            "contact_area_m2": n_t / T.px_per_m**2,
            "collision_in_grasp_region": n_c,
            "finger_collision": finger,
            "template_px": {
                "half_opening": T.half_opening,
                "half_width": T.half_width,
                "thickness": T.thickness,
            },
            "region": region,
        }
        if support is not None:
            info["support_depth_m"] = support
            info["height"] = support - tip
        else:
            info["height"] = None
        return info

    def _candidates(
        self,
        peaks: list[Peak],
        prep: Prepared,
        frame: Frame,
        gripper: GripperSpec,
        means: list[float] | None = None,
    ) -> list[GraspCandidate]:
        """:meth:`_candidate_of` of every peak (with ``means[i]`` as its known mean of
        stiffness), the same candidates bit for bit, built together: the hand cells and counts
        of a height's peaks in one stack, the poses as one (n, 4, 4) array each
        (:func:`gentlegrasp.types.grasp_poses_cam`), the mean of stiffness with its inputs
        checked once per height, and the candidates' checks on all of them at once
        (:func:`gentlegrasp.types.grasp_candidates`). tests/test_fge_candidate_batch.py pins it
        against :meth:`_candidate`."""
        n = len(peaks)
        if n == 0:
            return []
        H, W = frame.shape
        kind = self.score_kind()
        gd = gripper.grasp_depth
        missing = self.options.missing == "collision"
        S = prep.stiffness
        by_level: dict[int, list[int]] = {}
        for i, p in enumerate(peaks):
            by_level.setdefault(p.level, []).append(i)
        counts: list[tuple[int, int, int]] = [(0, 0, 0)] * n
        mean = list(means) if means is not None else [0.0] * n
        for level, idx in by_level.items():
            T = prep.levels[level].templates
            h, g, t = T.half_opening, T.half_width, T.thickness
            rot = [quantized_rotation(float(peaks[i].angle)) for i in idx]
            cq = np.array([r[0] for r in rot], dtype=np.int64)[:, None, None]
            sq = np.array([r[1] for r in rot], dtype=np.int64)[:, None, None]
            li = np.array([peaks[i].li for i in idx], dtype=np.int64)[:, None, None]
            lj = np.array([peaks[i].lj for i in idx], dtype=np.int64)[:, None, None]
            # hand_cells of each peak, stacked: (m, 2g + 1, 2(h + t) + 1)
            rows, cols = lattice_source_pixel(
                li + np.arange(-g, g + 1)[None, :, None],
                lj + np.arange(-h - t, h + t + 1)[None, None, :],
                cq,
                sq,
                (H, W),
            )
            ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
            flat = np.where(ok, rows * W + cols, 0)
            it = prep.contacts[level].reshape(-1)[flat] & ok
            ic = prep.collisions[level].reshape(-1)[flat] & ok
            mid = slice(t, t + 2 * h + 1)
            n_t = np.count_nonzero(it[:, :, mid], axis=(1, 2)).tolist()
            n_ci = np.count_nonzero(ic[:, :, mid], axis=(1, 2)).tolist()
            n_ic = np.count_nonzero(ic, axis=(1, 2)).tolist()
            ok_mid = ok[:, :, mid]
            n_out = (ok_mid[0].size - np.count_nonzero(ok_mid, axis=(1, 2))).tolist()
            for k, i in enumerate(idx):
                counts[i] = (n_t[k], n_ci[k] + (n_out[k] if missing else 0), n_ic[k] - n_ci[k])
            if S is not None and means is None:
                got = mean_of_stiffness_many(
                    [_Rect(peaks[i].row, peaks[i].col, peaks[i].angle, T.opening) for i in idx],
                    S,
                    px_per_m=T.px_per_m,
                    finger_width=gripper.finger_width,
                    contact=prep.contacts[level],
                )
                for k, i in enumerate(idx):
                    mean[i] = got[k]
        tips = [float(prep.levels[p.level].tip_depth) for p in peaks]
        pose_cam = grasp_poses_cam(
            np.array([p.x for p in peaks], dtype=np.float64),
            np.array([p.y for p in peaks], dtype=np.float64),
            [p.angle for p in peaks],
            np.array(tips, dtype=np.float64),
            frame,
        )
        pose_world = frame.T_world_cam @ pose_cam
        support = prep.support
        infos = []
        for i, p in enumerate(peaks):
            T = prep.levels[p.level].templates
            tip = tips[i]
            n_t, n_c, finger = counts[i]
            region = GraspRegion(p.angle, p.li, p.lj, T.half_opening, T.half_width, (H, W))
            info = self._info(p, T, kind, tip, gd, support, n_t, n_c, finger, region.to_dict())
            if S is not None:
                info["mean_stiffness"] = mean[i]
            infos.append(info)
        return grasp_candidates(
            [p.row for p in peaks],
            [p.col for p in peaks],
            [p.angle for p in peaks],
            [prep.levels[p.level].templates.opening for p in peaks],
            tips,
            [p.score for p in peaks],
            pose_cam,
            pose_world,
            infos,
        )

    def _candidate(
        self,
        p: Peak,
        lv: LevelSpec,
        frame,
        S,
        contact,
        collision,
        support,
        kind,
        gd,
        finger_width,
        *,
        mean_stiffness: float | None = None,
    ) -> GraspCandidate:
        """The GraspCandidate of peak ``p`` with its ``info``; ``mean_stiffness``: the value of
        :func:`gentlegrasp.metrics.mean_of_stiffness` for it when already known."""
        T = lv.templates
        tip = float(lv.tip_depth)
        H, W = frame.shape
        h, g, t = T.half_opening, T.half_width, T.thickness
        region = GraspRegion(p.angle, p.li, p.lj, h, g, (H, W))
        # the pixels of the whole hand template at once: the contact cells are the columns
        # t .. t + 2h, the fingers the others
        rows, cols = hand_cells(T, p.angle, p.li, p.lj, (H, W))
        ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
        mid = slice(t, t + 2 * h + 1)
        # one flat gather per image (a view of the C-contiguous images; cells outside the
        # image read pixel 0 and are masked)
        flat = rows * W + cols
        inside = bool(ok.all())
        if not inside:
            flat = np.where(ok, flat, 0)
        it = contact.reshape(-1)[flat]
        ic = collision.reshape(-1)[flat]
        if not inside:
            it &= ok
            ic &= ok
        n_t = int(np.count_nonzero(it[:, mid]))
        n_ci = int(np.count_nonzero(ic[:, mid]))
        n_c = n_ci + (
            int(ok[:, mid].size - np.count_nonzero(ok[:, mid]))
            if self.options.missing == "collision" and not inside
            else 0
        )
        finger = int(np.count_nonzero(ic)) - n_ci
        info = self._info(p, T, kind, tip, gd, support, n_t, n_c, finger, region.to_dict())
        pose_cam = grasp_pose_cam(p.x, p.y, p.angle, tip, frame)
        cand = GraspCandidate(
            row=p.row,
            col=p.col,
            angle=p.angle,
            opening=T.opening,
            depth=tip,
            score=p.score,
            pose_cam=pose_cam,
            pose_world=frame.T_world_cam @ pose_cam,
            info=info,
        )
        if S is not None:  # eqs 13-14, the one definition (gentlegrasp.metrics), on I_st = S o I_t
            if mean_stiffness is None:
                mean_stiffness = mean_of_stiffness(
                    cand, S, px_per_m=T.px_per_m, finger_width=finger_width, contact=contact
                )
            info["mean_stiffness"] = mean_stiffness
        return cand


class StiffnessFGEScorer(FGEScorer):
    """Stiffness-weighted FGE (paper §3.2.2, eqs 6-10): grasps the hard part of deformable items."""

    name = "stiffness_fge"
    needs_stiffness = True
    ignores_stiffness = False
    options: StiffnessFGEOptions

    @staticmethod
    def _default_options() -> StiffnessFGEOptions:
        return StiffnessFGEOptions()

    def score_kind(self) -> str:
        if self.options.mode == "clutter":
            return self.options.clutter_score
        return self.options.single_score

    def score(
        self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec
    ) -> list[GraspCandidate]:
        o = self.options
        if o.mode != "single" or o.rerank == "none":
            return super().score(frame, stiffness, gripper)
        pool_opts = o.model_copy(update={"top_k": max(o.rerank_pool, o.top_k), "rerank": "none"})
        pool = StiffnessFGEScorer(pool_opts)
        prep = pool.prepare(frame, stiffness, gripper)
        if prep is None:
            return []
        peaks = pool._peaks(frame, prep)
        # the key of each pooled grasp first; full candidates only for the top_k kept
        means = [
            mean_of_stiffness(
                _Rect(p.row, p.col, p.angle, prep.levels[p.level].templates.opening),
                prep.stiffness,
                px_per_m=prep.levels[p.level].templates.px_per_m,
                finger_width=gripper.finger_width,
                contact=prep.contacts[p.level],
            )
            for p in peaks
        ]
        ranked = sorted(range(len(peaks)), key=lambda i: (-means[i], i))
        kept = ranked[: o.top_k]
        cands = pool._candidates(
            [peaks[i] for i in kept], prep, frame, gripper, [means[i] for i in kept]
        )
        out = []
        for pool_rank, c in zip(kept, cands, strict=True):
            info = {**c.info, "pool_score": c.score, "pool_rank": pool_rank}
            score = float(means[pool_rank])
            if not math.isfinite(score):  # the constructor's error (never: S is finite)
                out.append(dataclasses.replace(c, score=score, info=info))
                continue
            # c with its score and info replaced: every other field is the one c's checks
            # passed (no pose checked again), and score is the only one they look at
            r = object.__new__(GraspCandidate)
            r.__dict__.update(c.__dict__, score=score, info=info)
            out.append(r)
        return out
