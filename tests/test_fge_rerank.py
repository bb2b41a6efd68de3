"""stiffness_fge's re-ranking: FGE's stable pool, ordered by the mean of stiffness."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec, StiffnessMap
from gentlegrasp.metrics import mean_of_stiffness
from gentlegrasp.plugins import Registry


def _bar_scene():
    """A 200 x 30 px bar, 40 mm tall, on a table 0.5 m away; its left quarter is hard."""
    H, W = 120, 260
    K = CameraIntrinsics(W, H, 400.0, 400.0, (W - 1) / 2, (H - 1) / 2)  # 0.8 px/mm at 0.5 m
    depth = np.full((H, W), 0.5, np.float32)
    seg = np.zeros((H, W), np.int32)
    depth[45:75, 30:230] = 0.46
    seg[45:75, 30:230] = 1
    S = np.where(seg > 0, 0.2, 0.0).astype(np.float32)
    S[45:75, 30:80] = 1.0
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    rgb = np.zeros((H, W, 3), np.uint8)
    return Frame(rgb, depth, K, T, seg, S, depth), StiffnessMap(S)


@pytest.fixture(scope="module")
def registry():
    return Registry().load()


def test_rerank_orders_the_fge_pool_by_mean_stiffness(registry):
    frame, S = _bar_scene()
    g = GripperSpec()
    common = {"single_score": "graspability", "orientations": 8, "top_k": 12}
    pool = registry.create("grasp_scorers", "stiffness_fge", common).score(frame, S, g)
    ours = registry.create(
        "grasp_scorers", "stiffness_fge", {**common, "rerank": "mean_stiffness", "rerank_pool": 12}
    ).score(frame, S, g)
    assert len(ours) == len(pool) == 12
    # the same grasps, reordered: scores are the mean stiffness, non-increasing
    assert sorted((c.row, c.col, c.angle) for c in ours) == sorted(
        (c.row, c.col, c.angle) for c in pool
    )
    scores = [c.score for c in ours]
    assert scores == sorted(scores, reverse=True)
    for c in ours:
        assert c.score == pytest.approx(c.info["mean_stiffness"])
        assert pool[c.info["pool_rank"]].col == c.col
        # the scorer's own mean agrees with the core's scorer-neutral metric
        ppm = frame.intrinsics.fx / c.depth
        ref = mean_of_stiffness(c, S.values, px_per_m=ppm, finger_width=g.finger_width)
        assert c.score == pytest.approx(ref, abs=0.05)
    # FGE alone grasps near the middle (soft); the re-ranked choice is on the hard end
    assert pool[0].info["mean_stiffness"] < 0.5
    assert ours[0].col < 80 and ours[0].score > 0.9


def test_rerank_options_are_validated(registry):
    from gentlegrasp.errors import ConfigError

    with pytest.raises(ConfigError, match="rerank_pool"):
        registry.create(
            "grasp_scorers",
            "stiffness_fge",
            {"rerank": "mean_stiffness", "rerank_pool": 0},
            where="cfg",
        )
    with pytest.raises(ConfigError, match="rerank"):
        registry.create("grasp_scorers", "stiffness_fge", {"rerank": "hardest"}, where="cfg")
