"""The pipeline composes stages by name and talks to their Protocols only."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.config import validate_config
from gentlegrasp.pipeline import Pipeline, StageError
from gentlegrasp.preprocess import contrast_emphasis, inpaint_depth

CFG = {
    "backend": {"type": "fake"},
    "sensor": {"type": "fake_cam"},
    "estimator": {"type": "ground_truth"},
    "scorer": {"type": "highest"},
}


def test_pipeline_runs_stages_in_order(registry):
    cfg = validate_config(CFG, registry=registry)
    with Pipeline.from_config(cfg, registry=registry) as pipe:
        res = pipe.run()
        backend = pipe.backend
    assert backend.closed
    # preprocessing filled the sensor's missing pixels; the raw frame keeps them
    assert np.isnan(res.frame.depth).sum() == 5 and not np.isnan(res.frame_preprocessed.depth).any()
    assert res.stiffness.source == "ground_truth"
    # the highest point with a stiffness tie-break lies on the hard (left) half of the box
    c = res.chosen
    assert res.frame.segmentation[c.row, c.col] == 1 and res.frame.stiffness_gt[
        c.row, c.col
    ] == pytest.approx(0.8)
    assert res.outcome.success


def test_ground_truth_needs_a_simulated_frame(registry, fake_frame):
    est = registry.create("stiffness_estimators", "ground_truth")
    assert np.array_equal(est.estimate(fake_frame).values, fake_frame.stiffness_gt)
    with pytest.raises(ValueError, match="carries no ground-truth stiffness map"):
        est.estimate(fake_frame.replace(stiffness_gt=None))


def test_constant_estimator(registry, fake_frame):
    est = registry.create("stiffness_estimators", "constant", {"value": 0.3})
    s = est.estimate(fake_frame)
    assert s.shape == fake_frame.shape and np.all(s.values == np.float32(0.3))


def test_stage_not_satisfying_protocol_is_reported(registry):
    from gentlegrasp import hookimpl

    class P:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("not_a_scorer", object)

    registry.register_plugin(P(), name="p")
    # `object` cannot have a score method: `validate` already knows (the same message as `run`)
    with pytest.raises(
        StageError, match="scorer 'not_a_scorer' .plugin p.: .*does not satisfy GraspScorer"
    ):
        validate_config({**CFG, "scorer": {"type": "not_a_scorer"}}, registry=registry)


def test_inpaint_keeps_valid_pixels_and_fills_linear_ramp():
    # a linear ramp is harmonic: diffusion inpainting must reproduce it inside the hole
    x = np.linspace(0.4, 0.6, 40, dtype=np.float32)
    d = np.tile(x, (30, 1))
    holed = d.copy()
    holed[10:20, 12:28] = np.nan
    out = inpaint_depth(holed, iterations=500)
    assert np.array_equal(out[~np.isnan(holed)], d[~np.isnan(holed)])
    assert np.abs(out - d).max() < 2e-3


def test_contrast_emphasis_range():
    d = np.array([[0.5, 0.6], [0.55, np.nan]], np.float32)
    c = contrast_emphasis(d, low_pct=0, high_pct=100)
    assert c[0, 0] == pytest.approx(1.0) and c[0, 1] == pytest.approx(0.0) and c[1, 1] == 0.0


def test_height_emphasis_keeps_metric_heights():
    from gentlegrasp.preprocess import height_emphasis

    d = np.full((20, 20), 0.5, np.float32)  # table 0.5 m away
    d[5:10, 5:10] = 0.44  # 6 cm box
    d[12:15, 12:15] = 0.35  # 15 cm bottle
    d[0, 0] = np.nan
    h = height_emphasis(d, range_m=0.3)
    assert h[7, 7] == pytest.approx(0.2) and h[13, 13] == pytest.approx(0.5) and h[19, 19] == 0.0
    assert h[0, 0] == 0.0
    # the same scene seen from 10 cm further away maps to the same image
    assert np.allclose(height_emphasis(d + np.float32(0.1), range_m=0.3), h, atol=1e-5)
    with pytest.raises(ValueError, match="range_m"):
        height_emphasis(d, range_m=0)
