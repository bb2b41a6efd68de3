"""The shipped pix2stiffness checkpoint: loads without pickles, fits the size budget, and
estimates stiffness on a freshly simulated unknown item far better than a flat guess."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp import SceneSpec
from gentlegrasp.plugins import Registry
from gentlegrasp.preprocess import inpaint_depth

try:
    from gentlegrasp_pix2pix import DEFAULT_CHECKPOINT
except ImportError:  # pragma: no cover - the plugin is part of this distribution
    DEFAULT_CHECKPOINT = None


@pytest.fixture(scope="module")
def registry():
    return Registry().load()


def test_checkpoint_is_small_safetensors():
    assert DEFAULT_CHECKPOINT is not None and DEFAULT_CHECKPOINT.is_file()
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20 * 1024 * 1024
    assert DEFAULT_CHECKPOINT.read_bytes()[8:9] == b"{"  # safetensors: u64 header length, JSON


def test_estimates_unknown_items_better_than_flat_maps(registry):
    """Over a few simulated unknown items, the estimate beats the best per-item constant map on
    the item pixels and finds the background."""
    errs, flats = [], []
    for item, seed in [
        ("snack_box", 4),
        ("flask_bottle", 4),
        ("gift_box", 4),
        ("lotion_bottle", 3),
    ]:
        backend = registry.create("backends", "pybullet")
        try:
            backend.reset(SceneSpec(mode="table", items=(item,), seed=seed))
            frame = registry.create("sensors", "sr305", {"width": 256, "height": 256}).capture(
                backend
            )
        finally:
            backend.close()
        frame = frame.replace(depth=inpaint_depth(frame.depth))
        S = registry.create("stiffness_estimators", "pix2stiffness").estimate(frame)
        assert S.shape == frame.shape and S.source == "pix2stiffness"
        gt, items = frame.stiffness_gt, frame.segmentation > 0
        assert S.values[~items].mean() < 0.05 and S.values[items].mean() > 0.2
        errs.append(np.sqrt(np.mean((S.values[items] - gt[items]) ** 2)))
        flats.append(np.sqrt(np.mean((gt[items].mean() - gt[items]) ** 2)))
    assert np.mean(errs) < np.mean(flats), (errs, flats)
