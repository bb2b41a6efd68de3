"""stiffness_fge's re-ranking: FGE's stable pool, ordered by the mean of stiffness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec, StiffnessMap
from gentlegrasp.plugins import Registry


def _rect_mean(c, S, ppm, fw, contact) -> float:
    """Eqs 13-14 by loops: pixels whose centres lie in the rectangle between the open fingers
    (``c.opening`` along ``c.angle``, ``fw`` across, centred on pixel (c.row, c.col)), s = S * I_t."""
    total, R = 0.0, 0
    ca, sa = math.cos(c.angle), math.sin(c.angle)
    for r in range(S.shape[0]):
        for q in range(S.shape[1]):
            a = (q - c.col) * ca + (r - c.row) * sa
            b = -(q - c.col) * sa + (r - c.row) * ca
            if abs(a) <= c.opening * ppm / 2 + 1e-9 and abs(b) <= fw * ppm / 2 + 1e-9:
                s = float(S[r, q]) * bool(contact[r, q])
                total += s
                R += s > 0
    return total / R if R else 0.0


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


def _pool_and_rerank(registry, frame, S, g):
    """FGE's 12-candidate pool (8 orientations, graspability) and the same pool re-ranked by
    the mean of stiffness."""
    common = {"single_score": "graspability", "orientations": 8, "top_k": 12}
    pool = registry.create("grasp_scorers", "stiffness_fge", common).score(frame, S, g)
    ours = registry.create(
        "grasp_scorers", "stiffness_fge", {**common, "rerank": "mean_stiffness", "rerank_pool": 12}
    ).score(frame, S, g)
    return pool, ours


def test_rerank_orders_the_fge_pool_by_mean_stiffness(registry):
    frame, S = _bar_scene()
    g = GripperSpec()
    pool, ours = _pool_and_rerank(registry, frame, S, g)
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
        # the key is eqs 13-14 on I_st = S o I_t at the template's scale (loops, I_t by threshold)
        It = frame.depth < np.float32(c.depth - g.grasp_depth)
        ref = _rect_mean(c, S.values, c.info["px_per_m"], g.finger_width, It)
        assert c.score == pytest.approx(ref, abs=1e-9)
    # FGE alone grasps near the middle (soft); the re-ranked choice is on the hard end
    assert pool[0].info["mean_stiffness"] < 0.5
    assert ours[0].col < 80 and ours[0].score > 0.9


def test_rerank_key_reads_the_map_on_the_contact_image_only(registry):
    """An estimated map is not 0 off the item: here 0.05 on the table and a 1.0 patch on the
    table beside the bar's soft middle. The key is eqs 13-14 on ``S o I_t``: the table (outside
    I_t) counts for nothing, so the scores are the loops' values with I_t, the order is theirs
    and the hard end still wins; S itself, without I_t, would rank the grasps differently."""
    frame, S0 = _bar_scene()
    S = S0.values.copy()
    S[S == 0] = 0.05
    S[75:100, 110:170] = 1.0  # below the bar (rows 45..74), under the soft middle's grasps
    S = StiffnessMap(S)
    g = GripperSpec()
    pool, ours = _pool_and_rerank(registry, frame, S, g)
    assert len(ours) == len(pool) == 12
    ref, bare = [], []
    for c in pool:
        It = frame.depth < np.float32(c.depth - g.grasp_depth)
        ref.append(_rect_mean(c, S.values, c.info["px_per_m"], g.finger_width, It))
        bare.append(_rect_mean(c, S.values, c.info["px_per_m"], g.finger_width, np.ones_like(It)))
    want = sorted(range(len(pool)), key=lambda i: (-ref[i], i))
    assert [c.info["pool_rank"] for c in ours] == want
    for c in ours:
        assert c.score == pytest.approx(ref[c.info["pool_rank"]], abs=1e-9)
        assert c.info["mean_stiffness"] == c.score
    assert ours[0].col < 80 and ours[0].score > 0.9
    # the scene tells the two apart: without I_t every value and the order change
    assert min(abs(a - b) for a, b in zip(ref, bare, strict=True)) > 0.005
    assert sorted(range(len(pool)), key=lambda i: (-bare[i], i)) != want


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


def test_rerank_keeps_top_k_of_the_pool_exactly(registry):
    """With fewer grasps returned than pooled, the re-ranking returns the pool's candidates
    (built by the plain FGE path) in mean-of-stiffness order, every field unchanged but the
    score and the pool's rank and score."""
    frame, S = _bar_scene()
    g = GripperSpec()
    common = {"single_score": "graspability", "orientations": 8}
    pool = registry.create("grasp_scorers", "stiffness_fge", {**common, "top_k": 12}).score(
        frame, S, g
    )
    ours = registry.create(
        "grasp_scorers",
        "stiffness_fge",
        {**common, "top_k": 4, "rerank": "mean_stiffness", "rerank_pool": 12},
    ).score(frame, S, g)
    want = sorted(range(len(pool)), key=lambda i: (-pool[i].info["mean_stiffness"], i))[:4]
    assert [c.info["pool_rank"] for c in ours] == want
    for c, i in zip(ours, want, strict=True):
        ref = pool[i]
        assert c.score == ref.info["mean_stiffness"] and c.info["pool_score"] == ref.score
        assert {k: v for k, v in c.info.items() if k not in ("pool_score", "pool_rank")} == ref.info
        d, r = c.to_dict(), ref.to_dict()
        d.pop("score"), r.pop("score")
        d.pop("info", None), r.pop("info", None)
        assert d == r
        assert np.array_equal(c.pose_world, ref.pose_world)
