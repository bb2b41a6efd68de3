"""pix2stiffness: pix2pix stiffness maps (paper §3.1) for gentlegrasp.

Public API (torch is imported only when a torch-backed name is first used)::

    from gentlegrasp_pix2pix import (
        ModelConfig, TrainConfig, AugmentConfig, PreprocessOptions, PRESETS, model_config_from_preset,
        Pix2StiffnessConfig, Pix2StiffnessEstimator, DEFAULT_CHECKPOINT,
        UnetGenerator, UnetSkipConnectionBlock, NLayerDiscriminator, GANLoss, init_weights,
        define_G, define_D, get_norm_layer,
        train, TrainResult, evaluate_checkpoint, evaluate_estimator, sample_frame,
        rmse_255, mssim_regions, ssim_gaussian, region_ssim, rmse_items, ssim_items,
        ssim_gaussian_map, evaluate_baselines, item_median_from_data, bootstrap_pooled_rmse,
        bootstrap_mean,
        load_checkpoint, save_checkpoint, StiffnessDataset, build_input, depth_to_unit,
        resize_plane,
    )
"""

from __future__ import annotations

import importlib
from typing import Any

from ._config import (
    PRESETS,
    AugmentConfig,
    ModelConfig,
    PreprocessOptions,
    TrainConfig,
    model_config_from_preset,
)

_LAZY = {
    "Pix2StiffnessConfig": "_estimator",
    "Pix2StiffnessEstimator": "_estimator",
    "DEFAULT_CHECKPOINT": "_estimator",
    "UnetGenerator": "_networks",
    "UnetSkipConnectionBlock": "_networks",
    "NLayerDiscriminator": "_networks",
    "GANLoss": "_networks",
    "init_weights": "_networks",
    "define_G": "_networks",
    "define_D": "_networks",
    "get_norm_layer": "_networks",
    "patchgan_receptive_field": "_networks",
    "train": "_train",
    "TrainResult": "_train",
    "evaluate_checkpoint": "_evaluate",
    "evaluate_estimator": "_evaluate",
    "sample_frame": "_evaluate",
    "PAPER_TABLE1": "_evaluate",
    "rmse_255": "_metrics",
    "mssim_regions": "_metrics",
    "ssim_gaussian": "_metrics",
    "region_ssim": "_metrics",
    "rmse_items": "_metrics",
    "ssim_items": "_metrics",
    "ssim_gaussian_map": "_metrics",
    "evaluate_baselines": "_evaluate",
    "item_median_from_data": "_evaluate",
    "bootstrap_pooled_rmse": "_evaluate",
    "bootstrap_mean": "_evaluate",
    "load_checkpoint": "_checkpoint",
    "save_checkpoint": "_checkpoint",
    "Checkpoint": "_checkpoint",
    "StiffnessDataset": "_data",
    "build_input": "_data",
    "depth_to_unit": "_data",
    "resize_plane": "_data",
}

__all__ = [
    "PRESETS",
    "AugmentConfig",
    "ModelConfig",
    "PreprocessOptions",
    "TrainConfig",
    "model_config_from_preset",
    *sorted(_LAZY),
]


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'gentlegrasp_pix2pix' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
