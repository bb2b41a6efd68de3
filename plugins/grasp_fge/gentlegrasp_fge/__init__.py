"""gentlegrasp_fge: Fast Graspability Evaluation and stiffness-weighted FGE (paper §3.2).

Scorers ``fge``, ``stiffness_fge`` and ``stiffness_stability`` (registered by :mod:`gentlegrasp_fge.plugin`) and a
pure-numpy API usable without Frames::

    T = make_templates(GripperSpec(), px_per_m=400.0, orientations=16)
    I_t, I_c = contact_collision_images(depth, tip_depth=0.48, grasp_depth=0.02)
    maps = fge_maps(I_t, I_c, T, sigma_px=6.0)          # or stiffness=S, score="g_st"
    best = maps.best()
    mean_of_stiffness(candidate, S_gt, px_per_m=400.0, finger_width=0.027)  # eqs 13-14 (core)

The math, template definitions and benchmark are in docs/fge.md.
"""

from __future__ import annotations

from gentlegrasp.metrics import mean_of_stiffness  # the one definition of eqs 13-14

from ._engine import (
    Q_STIFFNESS,
    FGEMaps,
    LevelSpec,
    MapData,
    Peak,
    encode_levels,
    evaluate,
    fge_maps,
    quantize_stiffness,
    template_cells,
)
from ._images import (
    auto_tip_depth,
    check_depth,
    clutter_levels,
    clutter_tip_depths,
    contact_collision_images,
    support_depth,
)
from ._lattice import (
    lattice_source_pixel,
    lattice_to_image,
    orientation_angles,
    quantized_rotation,
    warp_to_lattice,
)
from ._metric import GraspRegion
from ._options import FGEOptions, StiffnessFGEOptions, StiffnessStabilityOptions
from ._scorer import FGEScorer, StiffnessFGEScorer, grasp_pose_cam
from ._stability import GraspFeatures, StiffnessStabilityScorer
from ._templates import (
    HandTemplates,
    box3_widths,
    gaussian_weights,
    make_templates,
    smoothing_kernel,
)

__all__ = [
    "Q_STIFFNESS",
    "FGEMaps",
    "FGEOptions",
    "FGEScorer",
    "GraspFeatures",
    "GraspRegion",
    "HandTemplates",
    "LevelSpec",
    "MapData",
    "Peak",
    "StiffnessFGEOptions",
    "StiffnessFGEScorer",
    "StiffnessStabilityOptions",
    "StiffnessStabilityScorer",
    "auto_tip_depth",
    "box3_widths",
    "check_depth",
    "clutter_levels",
    "clutter_tip_depths",
    "contact_collision_images",
    "encode_levels",
    "evaluate",
    "fge_maps",
    "gaussian_weights",
    "grasp_pose_cam",
    "lattice_source_pixel",
    "lattice_to_image",
    "make_templates",
    "mean_of_stiffness",
    "orientation_angles",
    "quantize_stiffness",
    "quantized_rotation",
    "smoothing_kernel",
    "support_depth",
    "template_cells",
    "warp_to_lattice",
]
