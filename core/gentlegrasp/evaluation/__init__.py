"""Grasp evaluation (paper §4.2 and §5.2; Tables 2-4, Figures 6 and 8).

``gentlegrasp evaluate grasps`` runs every scorer and estimator on the same seeded scenes of one
backend, in single-item mode (one grasp per scene) or clutter mode (a bin emptied grasp by
grasp, up to a cap), and writes per-attempt records, bootstrap-interval summaries and figures.
"""

from __future__ import annotations

import importlib
from typing import Any

# Loaded on first use, so that `gentlegrasp --help` does not import cv2 and the plugins.
_WHERE = {
    "Stages": "_episode",
    "attempt_record": "_episode",
    "execute_attempt": "_episode",
    "executed_grasp": "_episode",
    "grasp_mean_of_stiffness": "_episode",
    "run_clutter_episode": "_episode",
    "run_single_scene": "_episode",
    "EVAL_FORMAT": "_runner",
    "STAGE_CHECKS": "_runner",
    "EvalArgs": "_runner",
    "build_stages": "_runner",
    "run_evaluation": "_runner",
    "scene_seed": "_runner",
    "CLUTTER_PRESET_OPTIONS": "_stages",
    "SCORER_PRESETS": "_stages",
    "StageSpec": "_stages",
    "check_labels": "_stages",
    "input_hash_cache": "_stages",
    "input_identity": "_stages",
    "folder_reads": "_stages",
    "stage_inputs": "_stages",
    "parse_stage": "_stages",
    "scorer_preset": "_stages",
    "stage_name": "_stages",
    "stage_provenance": "_stages",
    "bootstrap_indices": "_summary",
    "bootstrap_paired_difference": "_summary",
    "bootstrap_ratio": "_summary",
    "summarise": "_summary",
    "summary_markdown": "_summary",
    "build_args": "_cli",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CLUTTER_PRESET_OPTIONS",
    "EVAL_FORMAT",
    "SCORER_PRESETS",
    "STAGE_CHECKS",
    "EvalArgs",
    "StageSpec",
    "Stages",
    "attempt_record",
    "bootstrap_indices",
    "bootstrap_paired_difference",
    "bootstrap_ratio",
    "build_args",
    "build_stages",
    "check_labels",
    "execute_attempt",
    "executed_grasp",
    "grasp_mean_of_stiffness",
    "input_hash_cache",
    "input_identity",
    "folder_reads",
    "stage_inputs",
    "parse_stage",
    "run_clutter_episode",
    "run_evaluation",
    "run_single_scene",
    "scene_seed",
    "scorer_preset",
    "stage_name",
    "stage_provenance",
    "summarise",
    "summary_markdown",
]
