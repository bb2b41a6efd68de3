"""The scorer presets of ``evaluate grasps``, ``demo``, ``validate`` and ``run`` (plain data, so
that the registry can reserve their names and configs can expand them without importing the
applications; :func:`gentlegrasp.evaluation.scorer_preset` resolves one for a run)."""

from __future__ import annotations

from typing import Any

__all__ = ["CLUTTER_PRESET_OPTIONS", "SCORER_PRESETS"]

#: Scorer presets (type and options; ``contact_source`` and ``mode`` follow the run).
SCORER_PRESETS: dict[str, dict[str, Any]] = {
    # The baseline: Domae et al.'s Fast Graspability Evaluation, stiffness-blind.
    "fge": {"type": "fge"},
    # The paper's eq 8 exactly: G_st = graspability weighted by stiffness summed over the
    # contact template (single mode); in clutter the same G_st re-scores the candidates.
    "eq8": {"type": "stiffness_fge", "single_score": "g_st", "clutter_score": "g_st"},
    # The re-rank variant: FGE's 10 best distinct grasps, ordered by their estimated mean of
    # stiffness (eqs 13-14); in clutter the paper's §5.2 mean-of-stiffness re-scoring.
    "rerank": {
        "type": "stiffness_fge",
        "single_score": "graspability",
        "rerank": "mean_stiffness",
        "rerank_pool": 10,
        "clutter_score": "mean_stiffness",
    },
    # Expected outcome: FGE's candidates re-scored by mean pad stiffness, predicted deformation
    # 2F/k / width, antipodal alignment of the depth normals and the torque arm (docs/fge.md).
    "stability": {"type": "stiffness_stability"},
}


#: What every preset adds in clutter mode (depth contacts, height search). ``targets``: only the
#: items of the segmentation are grasp targets, so the bin rim -- the highest surface of a
#: half-empty bin -- neither starts the height search nor is "grasped" (the paper's search starts
#: where "a certain amount of one object area" shows). ``clutter_margin``: the fingertips 20 mm
#: below the pads' lower edge at each contact level, so the pads close on a sloping face's wider
#: section instead of wedging it from above. ``top_k``: enough distinct candidates that the loop
#: can pass over grasps that failed on the unchanged scene. See docs/evaluation.md.
CLUTTER_PRESET_OPTIONS: dict[str, Any] = {
    "targets": "segmentation",
    "clutter_margin": 0.02,
    "top_k": 20,
}
