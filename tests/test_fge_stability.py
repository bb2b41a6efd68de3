"""The ``stiffness_stability`` scorer: its depth / stiffness features against hand-computed
values of synthetic scenes, and its choice on a bar with a soft middle and a hard end."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec, StiffnessMap
from gentlegrasp.plugins import Registry
from gentlegrasp.world.catalog import k_of_score as world_k_of_score
from gentlegrasp_fge import GraspRegion
from gentlegrasp_fge._options import StiffnessStabilityOptions
from gentlegrasp_fge._stability import (
    GraspFeatures,
    StabilityImages,
    StiffnessStabilityScorer,
    grasp_features,
    k_of_score,
)

PPM = 1000.0  # px per m of the orthographic feature scenes: 1 px = 1 mm


def _frame(depth: np.ndarray, seg: np.ndarray, S: np.ndarray, f: float = 1000.0) -> Frame:
    H, W = depth.shape
    K = CameraIntrinsics(W, H, f, f, (W - 1) / 2, (H - 1) / 2)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    rgb = np.zeros((H, W, 3), np.uint8)
    return Frame(rgb, depth.astype(np.float32), K, T, seg.astype(np.int32), S.astype(np.float32))


def _features(frame: Frame, S: np.ndarray, row: float, col: float, angle: float, tip: float):
    o = StiffnessStabilityOptions(px_per_m=PPM)
    g = GripperSpec()
    region = GraspRegion.from_center(
        row,
        col,
        angle,
        opening_px=g.max_opening * PPM,
        width_px=g.finger_width * PPM,
        shape=frame.shape,
    )
    return grasp_features(
        StabilityImages(frame, o),
        S.astype(np.float64),
        region,
        center_xy=(col, row),
        tip_depth=tip,
        grasp_depth=g.grasp_depth,
        px_per_m=PPM,
        o=o,
    )


def _box(H=120, W=200, rows=(40, 80), cols=(40, 120), top=0.46, s=0.55):
    depth = np.full((H, W), 0.5)
    seg = np.zeros((H, W), int)
    depth[rows[0] : rows[1], cols[0] : cols[1]] = top
    seg[rows[0] : rows[1], cols[0] : cols[1]] = 1
    S = np.where(seg > 0, s, 0.0)
    return depth, seg, S


def test_k_law_is_the_worlds_compliance_law():
    s = np.array([0.0, 0.1, 0.2, 0.35, 0.55, 0.8, 1.0])
    assert np.allclose(k_of_score(s), world_k_of_score(s), rtol=1e-12)


def test_width_pad_stiffness_closure_and_deformation_of_a_box():
    depth, seg, S = _box()  # an 80 mm (x) by 40 mm (y) box, uniform score 0.55
    S[40:80, 40:44] = 1.0  # a 4 mm hard rim under pad 1 (the pad patch is 4 mm deep)
    frame = _frame(depth, seg, S)
    f = _features(frame, S, 60.0, 80.0, 0.0, tip=0.48)  # closing along x, centred on the box
    assert f.width == pytest.approx(0.080, abs=1e-9)  # cols 40..119
    assert f.pad_contact == (1.0, 1.0)
    k1, k2 = world_k_of_score(1.0), world_k_of_score(0.55)
    assert f.pad_k == pytest.approx((k1, k2), rel=1e-9)
    assert f.pad_score == pytest.approx((1.0, 0.55), abs=1e-9)
    F = 62.5
    assert f.closure == pytest.approx(F / k1 + F / k2, rel=1e-9)
    assert f.deformation == pytest.approx((F / k1 + F / k2) / 0.080, rel=1e-9)
    # a mean, not a sum: a patch twice as tall (another box row band) keeps k
    depth2, seg2, S2 = _box(rows=(30, 90))
    S2[30:90, 40:44] = 1.0
    f2 = _features(_frame(depth2, seg2, S2), S2, 60.0, 80.0, 0.0, tip=0.48)
    assert f2.pad_k == pytest.approx(f.pad_k, rel=1e-9)


def test_pad_stiffness_is_the_mean_of_k_over_a_mixed_patch():
    """``k_pad = mean over the patch of k(s)``, not ``k(mean s)``: pad 1's 4 mm patch (cols
    40..43) is half 0.2 (cols 40, 41) and half 1.0 (cols 42, 43) in every row, so k_pad is
    (k(0.2) + k(1.0)) / 2 whatever the rows; the law is log-linear, so k(0.6) is about half."""
    depth, seg, S = _box()
    S[40:80, 40:42] = 0.2
    S[40:80, 42:44] = 1.0
    frame = _frame(depth, seg, S)
    f = _features(frame, S, 60.0, 80.0, 0.0, tip=0.48)
    k_soft, k_hard = 4000.0, 80000.0  # the world's law, written out: k_soft (k_hard/k_soft)^u
    k = [k_soft * (k_hard / k_soft) ** ((s - 0.1) / 0.9) for s in (0.2, 1.0, 0.55)]
    want = ((k[0] + k[1]) / 2, k[2])
    assert f.pad_k == pytest.approx(want, rel=1e-9)
    assert f.pad_score == pytest.approx((0.6, 0.55), abs=1e-9)
    assert f.closure == pytest.approx(62.5 / want[0] + 62.5 / want[1], rel=1e-9)
    assert world_k_of_score(0.6) < 0.6 * want[0]  # k(mean s) would be another number


def test_square_walls_align_and_a_tilted_face_scores_lower():
    depth, seg, S = _box()
    # the right side is a 45 degree ramp: depth 0.46 at col 120 down to 0.50 at col 160
    ramp = np.linspace(0.46, 0.50, 41)[1:]
    depth[40:80, 120:160] = ramp[None, :]
    seg[40:80, 120:160] = 1
    S[40:80, 120:160] = 0.55
    frame = _frame(depth, seg, S)
    f = _features(frame, S, 60.0, 90.0, 0.0, tip=0.48)
    slope_step = (0.50 - 0.46) / 2 * PPM  # central difference across the 40 mm step edge
    slope_ramp = (0.50 - 0.46) / 40 * PPM  # 1 mm per mm: 45 degrees
    assert f.alignment[0] == pytest.approx(slope_step / math.hypot(1, slope_step), abs=1e-9)
    assert f.alignment[1] == pytest.approx(slope_ramp / math.hypot(1, slope_ramp), abs=1e-5)
    assert f.alignment[1] < 0.75 < 0.99 < f.alignment[0]
    # the ramp crosses the tip level (0.48) half-way: the pad stops at col 139
    assert f.width == pytest.approx((139 - 40 + 1) / PPM, abs=1e-9)
    # closing at 90 degrees (along y) both walls are steps again
    g = _features(frame, S, 60.0, 80.0, math.pi / 2, tip=0.48)
    assert min(g.alignment) > 0.99


def test_torque_arm_is_the_centroid_offset_across_the_grasp_axis():
    depth, seg, S = _box()  # centroid (x, y) = (79.5, 59.5)
    frame = _frame(depth, seg, S)
    f = _features(frame, S, 50.0, 70.0, math.pi / 2, tip=0.48)  # closing along y at x = 70
    assert f.torque_arm == pytest.approx((79.5 - 70.0) / PPM, abs=1e-9)
    # an offset along the axis gives no torque about it
    f0 = _features(frame, S, 50.0, 79.5, math.pi / 2, tip=0.48)
    assert f0.torque_arm == pytest.approx(0.0, abs=1e-9)
    # the centroid is height-weighted: a tall half pulls it (heights 0.04 / 0.02 m)
    depth[40:80, 80:120] = 0.48
    f2 = _features(_frame(depth, seg, S), S, 50.0, 70.0, math.pi / 2, tip=0.49)
    cx = (0.04 * 59.5 + 0.02 * 99.5) / 0.06  # the two halves' centroids, weighted by height
    assert f2.torque_arm == pytest.approx((cx - 70.0) / PPM, abs=1e-7)  # float32 depth


def test_contact_ratio_counts_cells_above_the_pad_top():
    depth, seg, S = _box()
    depth[40:80, 80:120] = 0.47  # right half below the contact level (tip - 0.02 = 0.46)
    depth[40:80, 40:80] = 0.45
    frame = _frame(depth, seg, S)
    f = _features(frame, S, 60.0, 80.0, 0.0, tip=0.48)
    assert f.contact_ratio == pytest.approx(0.5, abs=1e-9)


def test_region_stiffness_is_the_mean_over_the_stiff_contact_cells():
    """Eqs 13-14 on the region's cells (review 35 D2): the mean of S over the cells in contact
    (depth < tip - grasp_depth) with S > 0, not over the region nor over the collision cells."""
    depth, seg, S = _box()  # uniform 0.55; the 140 mm region spans cols 10..150, the box 40..119
    f = _features(_frame(depth, seg, S), S, 60.0, 80.0, 0.0, tip=0.49)
    assert f.region_stiffness == pytest.approx(0.55, abs=1e-6)
    S[40:80, 40:80] = 0.3  # left half soft
    S[40:80, 80:120] = 0.9  # right half hard, its outer 20 mm lower: 0.48 is above the tip
    depth[40:80, 100:120] = 0.48  # (0.49) but below the contact level (0.47): no contact
    frame = _frame(depth, seg, S)
    # per row 40 contact cells at 0.3, 20 at 0.9 (over the collision cells: (0.3 + 0.9) / 2)
    want = (40 * 0.3 + 20 * 0.9) / 60
    f = _features(frame, S, 60.0, 80.0, 0.0, tip=0.49)
    assert f.region_stiffness == pytest.approx(want, abs=1e-6)
    # a region across the box's top edge (rows 27..53, the box from row 40): the same mean
    f = _features(frame, S, 40.0, 80.0, 0.0, tip=0.49)
    assert f.region_stiffness == pytest.approx(want, abs=1e-6)


def _bar_scene():
    """A 200 x 30 px bar (0.8 px/mm), 40 mm tall, on a table 0.5 m away; its left 40 % is
    hard (score 1.0) up to column 110, the rest soft (0.2)."""
    H, W = 160, 260
    depth = np.full((H, W), 0.5)
    seg = np.zeros((H, W), int)
    depth[65:95, 30:230] = 0.46
    seg[65:95, 30:230] = 1
    S = np.where(seg > 0, 0.2, 0.0)
    S[65:95, 30:110] = 1.0
    return _frame(depth, seg, S, f=400.0), StiffnessMap(S.astype(np.float32))


@pytest.fixture(scope="module")
def registry():
    return Registry().load()


def test_scorer_picks_the_hard_end_of_a_soft_bar(registry):
    frame, S = _bar_scene()
    g = GripperSpec()
    fge = registry.create("grasp_scorers", "fge", {"orientations": 8}).score(frame, S, g)
    ours = registry.create(
        "grasp_scorers", "stiffness_stability", {"orientations": 8, "top_k": 3}
    ).score(frame, S, g)
    assert fge and ours
    assert 120 <= fge[0].col <= 140  # FGE: the middle (soft)
    best = ours[0]
    st = best.info["stability"]
    assert st["gated"] == []
    assert [c.score for c in ours] == sorted((c.score for c in ours), reverse=True)
    # closing across the bar (along y) with its 27 mm fingers (+-11 px at 0.8 px/mm) inside the
    # hard end (cols 30..109): pads and region see only score 1.0 (review 35 D2: the sum below
    # read region_stiffness from this output, so it checked nothing about the term)
    assert best.angle == pytest.approx(math.pi / 2) and 30 <= best.col - 11 < best.col + 11 < 110
    assert st["pad_score"] == pytest.approx([1.0, 1.0], abs=1e-6)
    assert st["region_stiffness"] == pytest.approx(1.0, abs=1e-6)
    # the value is the documented weighted sum of the stored features
    o = StiffnessStabilityOptions()
    v = (
        o.w_graspability * best.info["pool_score"]
        + o.w_pad_stiffness * 1.0
        + o.w_region_stiffness * 1.0
        + o.w_alignment * sum(st["alignment"]) / 2
        + o.w_contact_ratio * st["contact_ratio"]
        - o.w_deformation * st["deformation"] / o.deformation_ref
        - o.w_torque * st["torque_arm"] / o.torque_ref
    )
    assert best.score == pytest.approx(v, rel=1e-12)


def test_scorer_needs_a_map_and_handles_empty_scenes(registry):
    frame, S = _bar_scene()
    sc = registry.create("grasp_scorers", "stiffness_stability", {})
    with pytest.raises(ValueError, match="stiffness map"):
        sc.score(frame, None, GripperSpec())
    empty = _frame(np.full((40, 40), 0.5), np.zeros((40, 40), int), np.zeros((40, 40)))
    assert sc.score(empty, StiffnessMap(np.zeros((40, 40), np.float32)), GripperSpec()) == []


def test_options_are_validated_and_the_preset_resolves(registry):
    from gentlegrasp.errors import ConfigError
    from gentlegrasp.evaluation import scorer_preset

    with pytest.raises(ConfigError, match="k_hard"):
        registry.create("grasp_scorers", "stiffness_stability", {"k_hard": 100.0}, where="cfg")
    with pytest.raises(ConfigError, match="min_alignment"):
        registry.create("grasp_scorers", "stiffness_stability", {"min_alignment": 2}, where="cfg")
    with pytest.raises(ConfigError, match="w_torque"):
        registry.create("grasp_scorers", "stiffness_stability", {"w_torque": -1}, where="cfg")
    assert scorer_preset("stability")["type"] == "stiffness_stability"


def test_each_gate_trips_on_its_own_feature():
    o = StiffnessStabilityOptions(
        min_alignment=0.8,
        min_pad_contact=0.3,
        min_contact_ratio=0.85,
        max_torque_arm=0.02,
        max_deformation=0.2,
    )
    sc = StiffnessStabilityScorer(o)
    good = GraspFeatures(
        width=0.06,
        pad_contact=(1.0, 1.0),
        pad_score=(0.5, 0.5),
        pad_k=(1e4, 1e4),
        closure=0.003,
        deformation=0.003 / 0.06,
        alignment=(1.0, 1.0),
        torque_arm=0.0,
        contact_ratio=1.0,
        region_stiffness=0.5,
    )
    assert sc._gates(good, 0.14) == []
    for change, gate in (
        ({"alignment": (1.0, 0.79)}, "alignment"),
        ({"pad_contact": (0.29, 1.0)}, "pad_contact"),
        ({"contact_ratio": 0.84}, "contact_ratio"),
        ({"torque_arm": 0.021}, "torque_arm"),
        ({"deformation": 0.201}, "deformation"),
        ({"width": 0.137}, "fit"),  # 137 mm + 4 mm clearance > 140 mm
        ({"closure": 0.07}, "fit"),  # closes by more than the item is wide
    ):
        assert sc._gates(dataclasses.replace(good, **change), 0.14) == [gate]


def test_clutter_mode_scores_every_height_and_labels_each_item(registry):
    # two boxes of different heights (40 and 25 mm) on a table 0.5 m away, 1 px per mm
    H, W = 200, 260
    depth = np.full((H, W), 0.5)
    seg = np.zeros((H, W), int)
    depth[60:100, 40:110], seg[60:100, 40:110] = 0.46, 1
    depth[120:160, 150:210], seg[120:160, 150:210] = 0.475, 2
    S = np.where(seg > 0, 0.6, 0.0)
    frame = _frame(depth, seg, S, f=500.0)
    sc = registry.create(
        "grasp_scorers",
        "stiffness_stability",
        {"mode": "clutter", "contact_source": "depth", "targets": "segmentation", "top_k": 4},
    )
    out = sc.score(frame, StiffnessMap(S.astype(np.float32)), GripperSpec())
    assert out
    assert {c.info["scorer"] for c in out} == {"stiffness_stability"}
    assert out[0].info["stability"]["gated"] == []
    for c in out:
        st = c.info["stability"]
        # the torque arm is measured from the grasped box's own centroid
        lab = seg[c.row, c.col]
        cy, cx = ((79.5, 74.5) if lab == 1 else (139.5, 179.5)) if lab else (None, None)
        if cx is not None:
            d = (math.cos(c.angle), math.sin(c.angle))
            x, y = c.info["center_xy"]
            off = abs((cx - x) * -d[1] + (cy - y) * d[0]) / c.info["px_per_m"]
            assert st["torque_arm"] == pytest.approx(off, abs=1e-6)


def test_when_every_grasp_is_gated_the_order_is_fges(registry):
    frame, S = _bar_scene()
    g = GripperSpec()
    fge = registry.create("grasp_scorers", "fge", {"orientations": 8, "top_k": 1})
    # no grasp has both pads exactly square (alignment 1) and a torque arm of at most 1 um
    ours = registry.create(
        "grasp_scorers",
        "stiffness_stability",
        {"orientations": 8, "top_k": 3, "max_torque_arm": 1e-6, "min_alignment": 1.0},
    ).score(frame, S, g)
    best = fge.score(frame, S, g)[0]
    assert all(c.info["stability"]["gated"] for c in ours)
    assert (ours[0].row, ours[0].col, ours[0].angle) == (best.row, best.col, best.angle)
    pool = [c.info["pool_score"] for c in ours]
    assert pool == sorted(pool, reverse=True)


def test_deformation_budget_gates_soft_grasps(registry):
    # weights that ignore stiffness and pull to the bar's centre: the soft middle wins, unless
    # the predicted deformation budget (hard end: 2F/k ~ 1.6 mm over 37.5 mm, ~0.04; soft part:
    # ~22 mm, ~0.6) gates every soft grasp
    frame, S = _bar_scene()
    g = GripperSpec()
    base = {
        "orientations": 8,
        "top_k": 3,
        "w_region_stiffness": 0.0,
        "w_deformation": 0.0,
        "w_torque": 2.0,
        "max_deformation": None,
    }
    free = registry.create("grasp_scorers", "stiffness_stability", base).score(frame, S, g)
    assert free[0].col > 110 and free[0].info["stability"]["deformation"] > 0.3
    ours = registry.create(
        "grasp_scorers", "stiffness_stability", {**base, "max_deformation": 0.1}
    ).score(frame, S, g)
    best = ours[0]
    assert best.info["stability"]["gated"] == []
    assert best.col < 110 and best.info["stability"]["deformation"] <= 0.1
    assert all(
        "deformation" in c.info["stability"]["gated"]
        for c in ours
        if c.info["stability"]["deformation"] > 0.1
    )


def _two_sided_bar():
    """The bar of :func:`_bar_scene`, scores by place: left part (to column 110) a hard top
    edge (1.0, rows 65-69) over a soft bottom edge (0.2, rows 90-94), middle 0.3; right part
    (from column 150) 0.55 everywhere; 0.3 in between."""
    frame, _ = _bar_scene()
    seg = frame.segmentation
    S = np.where(seg > 0, 0.3, 0.0)
    S[65:70, 30:110] = 1.0
    S[90:95, 30:110] = 0.2
    S[65:95, 150:230] = 0.55
    return dataclasses.replace(frame, stiffness_gt=S.astype(np.float32)), StiffnessMap(
        S.astype(np.float32)
    )


def test_pad_combine_min_prefers_two_firm_pads_to_one_hard_one_soft(registry):
    frame, S = _two_sided_bar()
    g = GripperSpec()
    only_pads = {
        "orientations": 8,
        "top_k": 3,
        "w_graspability": 0.0,
        "w_region_stiffness": 0.0,
        "w_deformation": 0.0,
        "w_torque": 0.0,
        "w_pad_stiffness": 1.0,
        "max_deformation": None,
    }
    mean = registry.create("grasp_scorers", "stiffness_stability", only_pads).score(frame, S, g)
    low = registry.create(
        "grasp_scorers", "stiffness_stability", {**only_pads, "pad_combine": "min"}
    ).score(frame, S, g)
    pm, pl = mean[0].info["stability"]["pad_score"], low[0].info["stability"]["pad_score"]
    # a hard pad beside a soft one (mean of (1.0, 0.2-0.3) > 0.55) wins on the mean; on the
    # softer pad, the right part's two 0.55 pads win
    assert sum(pm) / 2 > 0.58 and max(pm) > 0.95 and min(pm) < 0.35
    assert low[0].col >= 150 and min(pl) > 0.5 and sum(pl) / 2 < sum(pm) / 2
    assert low[0].score == pytest.approx(min(pl), abs=1e-9)


def test_only_fge_itself_is_stiffness_blind_and_a_subclass_does_not_inherit_it(registry):
    """Review 36 D1: ``stiffness_stability`` inherited FGE's ``ignores_stiffness = True``, so a
    clutter run reused its first estimator's episode for the others. Among the bundled scorers
    only ``fge`` says it; an FGEScorer subclass is ``False`` unless its own body says ``True``."""
    from gentlegrasp_fge._scorer import FGEScorer

    built = {}
    for n in ("fge", "stiffness_fge", "stiffness_stability"):
        reg = registry.get("grasp_scorers", n)
        built[n] = reg.factory(reg.config())
    assert {n: s.ignores_stiffness for n, s in built.items()} == {
        "fge": True,
        "stiffness_fge": False,
        "stiffness_stability": False,
    }

    class ReadsTheMap(FGEScorer):
        pass

    class SaysBlind(FGEScorer):
        ignores_stiffness = True

    class Below(SaysBlind):
        pass

    assert (ReadsTheMap.ignores_stiffness, SaysBlind.ignores_stiffness) == (False, True)
    assert Below.ignores_stiffness is False
