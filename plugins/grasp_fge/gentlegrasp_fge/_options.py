"""Option models of the ``fge`` and ``stiffness_fge`` scorers (pydantic only: cheap to import)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from gentlegrasp.config import StrictModel

__all__ = [
    "MAX_CAMERA_DEPTH_M",
    "MAX_HEIGHT_M",
    "MAX_LENGTH_M",
    "FGEOptions",
    "StiffnessFGEOptions",
    "StiffnessStabilityOptions",
]

#: The most a length of the hand or the scene's items may be (m): the opening, the Gaussian's
#: sigma, height steps and clearances, distances between candidates, the stability gates' arms
#: (as the gripper's sizes, :class:`gentlegrasp.config.GripperConfig`, at most 1 m). Larger
#: values are typing errors (``gaussian_sigma: 1e308`` made an infinite pixel sigma, review
#: 23 D8) and are refused when the options are validated, naming the key.
MAX_LENGTH_M = 1.0
#: The most a grasp height above the support may be (m), as detect's ``--heights`` (10000 mm).
MAX_HEIGHT_M = 10.0
#: The farthest fixed fingertip depth ``tip_depth`` (m from the camera).
MAX_CAMERA_DEPTH_M = 100.0


class FGEOptions(StrictModel):
    """Options of the ``fge`` scorer (Domae et al.'s Fast Graspability Evaluation, paper §3.2.1).

    Lengths are metres; they are converted to pixels at the grasp depth with the frame's
    intrinsics (``f / z``, ``f = sqrt(fx * fy)``) unless ``px_per_m`` is given.
    """

    orientations: int = Field(
        default=16, ge=1, le=720, description="hand orientations over 180 degrees"
    )
    opening: float | None = Field(
        default=None,
        gt=0,
        le=MAX_LENGTH_M,
        description="finger opening in m (default: the gripper's max_opening)",
    )
    mode: Literal["single", "clutter"] = Field(
        default="single",
        description="single: one automatic grasp height (§5.1); clutter: height search (§5.2)",
    )
    contact_source: Literal["depth", "segmentation"] = Field(
        default="depth",
        description="depth: I_t/I_c from depth thresholds; segmentation: I_t = I_c = Frame.segmentation > 0 (§4.2)",
    )
    targets: Literal["all", "segmentation"] = Field(
        default="all",
        description="what may be grasped: all surfaces, or only items of Frame.segmentation > 0 (bin walls and table stay obstacles)",
    )
    tip_depth: float | None = Field(
        default=None,
        gt=0,
        le=MAX_CAMERA_DEPTH_M,
        description="fixed camera depth of the fingertip level in m (single mode); overrides the automatic height",
    )
    height_below_top: float = Field(
        default=0.02,
        ge=0,
        le=MAX_LENGTH_M,
        description="single mode: contact level this far below the highest point, m",
    )
    support_percentile: float | None = Field(
        default=99.0,
        gt=0,
        le=100,
        description="percentile of the finite depth taken as the support (table / bin floor); None: no support clamp",
    )
    support_clearance: float = Field(
        default=0.005,
        ge=0,
        le=MAX_LENGTH_M,
        description="fingertips stay at least this far above the support, m",
    )
    clutter_step: float = Field(
        default=0.010, gt=0, le=MAX_LENGTH_M, description="clutter mode: height step, m"
    )
    clutter_levels: int = Field(
        default=6,
        ge=1,
        description="clutter mode: heights searched (first + 5 lower); any number (a frame is "
        "scored at up to 2^27 pixel-levels: pixels x heights)",
    )
    heights: list[float] | None = Field(
        default=None,
        min_length=1,
        description="explicit grasp heights: fingertip levels in m above the support (the "
        "support_percentile depth, e.g. the table or bin floor), any number (a frame is scored "
        "at up to 2^27 pixel-levels: pixels x heights), "
        "evaluated highest first; replaces the automatic height (single) or height search (clutter)",
    )
    roi: tuple[int, int, int, int] | None = Field(
        default=None,
        description="region of interest x0, y0, x1, y1 (pixels, end exclusive): grasp centres "
        "only in columns x0..x1-1 and rows y0..y1-1",
    )
    margin: int = Field(
        default=0, ge=0, description="grasp centres at least this many pixels from the image border"
    )
    threads: int = Field(
        default=1,
        ge=1,
        le=64,
        description="opt-in: orientations evaluated on this many threads (the same result)",
    )
    clutter_margin: float = Field(
        default=0.0,
        ge=0,
        le=0.1,
        description="clutter mode: fingertips this far below the pads' lower edge at each contact level, m (clamped above the support); 0 = the paper's search",
    )
    clutter_min_area: float = Field(
        default=0.0004,
        gt=0,
        le=MAX_LENGTH_M**2,
        description="clutter mode: item area (m^2) in the contact image that starts the search",
    )
    min_contact: float = Field(
        default=0.05,
        ge=0,
        lt=1,
        description="minimum fraction of the contact template that must be contact",
    )
    gaussian_sigma: float = Field(
        default=0.04, gt=0, le=MAX_LENGTH_M, description="graspability Gaussian sigma, m"
    )
    smoothing: Literal["box3", "gaussian"] = Field(
        default="box3",
        description="graspability filter: box3 (3 box passes, O(1)/pixel Gaussian approximation) or gaussian (sampled)",
    )
    top_k: int = Field(default=5, ge=1, le=1000, description="candidates returned")
    nms_radius: float = Field(
        default=0.02,
        ge=0,
        le=MAX_LENGTH_M,
        description="candidates are at least this far apart, m",
    )
    missing: Literal["collision", "free"] = Field(
        default="collision",
        description="missing depth (NaN) and pixels outside the image: collision or free space",
    )
    slip_max_ratio: float | None = Field(
        default=None,
        ge=0,
        le=1,
        description="clutter mode: reject grasps whose (collision - contact) area in the grasp region exceeds this fraction of the collision area",
    )
    px_per_m: float | None = Field(
        default=None,
        gt=0,
        description="fixed image scale (orthographic height maps); default: from the intrinsics",
    )

    @model_validator(mode="after")
    def _check_modes(self) -> FGEOptions:
        if self.roi is not None:
            x0, y0, x1, y1 = self.roi
            if not (0 <= x0 < x1 and 0 <= y0 < y1):
                raise ValueError(
                    f"roi: expected x0, y0, x1, y1 with 0 <= x0 < x1 and 0 <= y0 < y1, got {list(self.roi)}"
                )
        if self.heights is not None:
            import math

            bad = [h for h in self.heights if not (math.isfinite(h) and 0 < h <= MAX_HEIGHT_M)]
            if bad:
                raise ValueError(
                    f"heights: expected positive metres, at most {MAX_HEIGHT_M:g}, got {bad[0]!r}"
                )
            if len(set(self.heights)) != len(self.heights):
                raise ValueError(f"heights: expected distinct values, got {self.heights}")
            if self.support_percentile is None:
                raise ValueError(
                    "heights are measured from the support: they need support_percentile (not None)"
                )
            if self.contact_source == "segmentation":
                raise ValueError("heights work with contact_source 'depth' only")
            if self.tip_depth is not None:
                raise ValueError("give either heights or tip_depth, not both")
        if self.mode == "clutter" and self.contact_source == "segmentation":
            raise ValueError(
                "contact_source 'segmentation' works with mode 'single' only (the paper's §4.2 evaluation); "
                "clutter mode searches heights in the depth image"
            )
        return self


class StiffnessFGEOptions(FGEOptions):
    """Options of the ``stiffness_fge`` scorer (paper §3.2.2, eqs 6-10; clutter re-scoring §5.2)."""

    slip_max_ratio: float | None = Field(
        default=0.5,
        ge=0,
        le=1,
        description="clutter mode: reject grasps whose (collision - contact) area in the grasp region exceeds this fraction of the collision area",
    )
    single_score: Literal["g_st", "mean_stiffness", "graspability"] = Field(
        default="g_st",
        description="single mode score: G_st (eq 8, the paper: stiffness summed over the template, "
        "so larger contact areas weigh more), the mean of stiffness over the object's part of the "
        "grasp region (eqs 13-14, the metric itself; min_contact guards against edge grasps), or "
        "FGE's graspability (stiffness-blind; useful as the pool of `rerank`)",
    )
    rerank: Literal["none", "mean_stiffness"] = Field(
        default="none",
        description="single mode: take the best `rerank_pool` distinct grasps by `single_score`, "
        "then order them by their mean of stiffness (as §5.2 does in clutter): stable grasps "
        "from the pool, the hardest of them first",
    )
    rerank_pool: int = Field(default=10, ge=1, le=1000, description="candidates re-ranked")
    clutter_score: Literal["mean_stiffness", "g_st"] = Field(
        default="mean_stiffness",
        description="clutter mode score: mean of stiffness (eqs 13-14, the paper) or G_st (eq 8)",
    )


class StiffnessStabilityOptions(FGEOptions):
    """Options of the ``stiffness_stability`` scorer: FGE's candidates ranked by their expected
    outcome (docs/fge.md, "The stiffness_stability scorer").

    The score of a candidate that passes the gates is ``w_graspability * G + w_pad_stiffness *
    s_pad + w_region_stiffness * s_region + w_alignment * A + w_contact_ratio * rho -
    w_deformation * D / deformation_ref - w_torque * r / torque_ref`` (every term in [0, 1] or a
    ratio to its reference); ``s_pad`` is the mean of the two pads' scores or, with
    ``pad_combine: min``, the softer pad's.
    """

    top_k: int = Field(default=5, ge=1, le=1000, description="candidates returned")
    pool: int = Field(
        default=16,
        ge=1,
        le=100,
        description="FGE candidates (by graspability) re-scored per grasp height and orientation",
    )
    pool_nms_radius: float = Field(
        default=0.015,
        ge=0,
        le=MAX_LENGTH_M,
        description="the pool's candidates are at least this far apart, m",
    )
    force: float = Field(
        default=62.5, gt=0, description="grip force F the closure 2F/k is predicted for, N"
    )
    k_soft: float = Field(
        default=4000.0, gt=0, description="pad-contact stiffness k at score 0.1, N/m"
    )
    k_hard: float = Field(
        default=80000.0, gt=0, description="pad-contact stiffness k at score 1.0, N/m (log-linear)"
    )
    pad_depth: float = Field(
        default=0.004,
        gt=0,
        le=MAX_LENGTH_M,
        description="a pad presses the surface cells within this distance of its plane, m",
    )
    w_graspability: float = Field(default=1.0, ge=0, description="weight of FGE's graspability G")
    w_pad_stiffness: float = Field(
        default=0.0, ge=0, description="weight of the estimated stiffness score under the pads"
    )
    pad_combine: Literal["mean", "min"] = Field(
        default="mean",
        description="how the pad-stiffness term combines the two pads' mean scores: their mean "
        "or the softer pad's (min)",
    )
    w_region_stiffness: float = Field(
        default=1.0,
        ge=0,
        description="weight of the estimated mean of stiffness of the grasp region (eqs 13-14)",
    )
    w_alignment: float = Field(
        default=0.0, ge=0, description="weight of the antipodal alignment A of the pad normals"
    )
    w_contact_ratio: float = Field(
        default=0.0, ge=0, description="weight of contact / collision area rho in the hand"
    )
    w_deformation: float = Field(
        default=1.0, ge=0, description="weight of the predicted deformation D = 2F/k / width"
    )
    deformation_ref: float = Field(
        default=0.02, gt=0, description="predicted deformation (fraction) that costs w_deformation"
    )
    w_torque: float = Field(
        default=0.25, ge=0, description="weight of the torque arm r of the grasp axis"
    )
    torque_ref: float = Field(
        default=0.03, gt=0, le=MAX_LENGTH_M, description="torque arm (m) that costs w_torque"
    )
    min_alignment: float = Field(
        default=0.9,
        ge=0,
        le=1,
        description="gate: both pads' surface normals within acos(min_alignment) of the closing axis",
    )
    min_pad_contact: float = Field(
        default=0.3,
        ge=0,
        le=1,
        description="gate: least fraction of each pad's width that presses the surface",
    )
    min_contact_ratio: float = Field(
        default=0.85,
        ge=0,
        le=1,
        description="gate: least contact / collision area rho in the hand (0: off)",
    )
    max_torque_arm: float | None = Field(
        default=None,
        gt=0,
        le=MAX_LENGTH_M,
        description="gate: largest torque arm of the grasp axis from the item's centroid, m (None: off)",
    )
    max_deformation: float | None = Field(
        default=0.15,
        gt=0,
        description="gate: largest predicted deformation D = 2F/k / width, a fraction (None: off)",
    )
    min_clearance: float = Field(
        default=0.004,
        ge=0,
        le=MAX_LENGTH_M,
        description="gate: predicted width plus this must fit inside the opening, m",
    )

    @model_validator(mode="after")
    def _check_law(self) -> StiffnessStabilityOptions:
        if self.k_hard < self.k_soft:
            raise ValueError(
                f"k_hard ({self.k_hard}) must be >= k_soft ({self.k_soft}): stiffer parts have larger k"
            )
        return self
