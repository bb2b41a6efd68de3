"""Behaviour of the fge / stiffness_fge scorers on synthetic frames with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec, StiffnessMap
from gentlegrasp.config import validate_model
from gentlegrasp.errors import ConfigError
from gentlegrasp.plugins import Registry
from gentlegrasp_fge import (
    FGEOptions,
    FGEScorer,
    GraspRegion,
    StiffnessFGEOptions,
    StiffnessFGEScorer,
    clutter_levels,
    clutter_tip_depths,
    contact_collision_images,
    fge_maps,
    make_templates,
    mean_of_stiffness,
)

TABLE = 0.50
F = 140.0  # focal length (px) of the 128 x 128 test camera: ~300 px/m at the grasp depth


def camera(H=128, W=128, f=F) -> CameraIntrinsics:
    return CameraIntrinsics(W, H, f, f, W // 2 + 2**-10, H // 2 + 2**-10)


def frame_of(depth, *, seg=None, stiff_gt=None, T=None, f=F) -> Frame:
    H, W = depth.shape
    return Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=depth.astype(np.float32),
        intrinsics=camera(H, W, f),
        T_world_cam=np.eye(4) if T is None else T,
        segmentation=seg,
        stiffness_gt=stiff_gt,
    )


def bar_scene(phi_deg: float, *, length=0.10, width=0.03, height=0.04, H=128, W=128, hard_end=None):
    """A box of ``length`` x ``width`` (m) whose long axis points at phi (image x towards y),
    centred on pixel (H // 2, W // 2). Optional hard end: stiffness 0.9 on the last ``hard_end``
    metres of the +axis side, 0.3 elsewhere."""
    z = TABLE - height
    ppm = F / z
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    u = (
        (xx - W // 2) * math.cos(math.radians(phi_deg))
        + (yy - H // 2) * math.sin(math.radians(phi_deg))
    ) / ppm
    v = (
        -(xx - W // 2) * math.sin(math.radians(phi_deg))
        + (yy - H // 2) * math.cos(math.radians(phi_deg))
    ) / ppm
    m = (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2)
    depth = np.where(m, z, TABLE).astype(np.float32)
    stiff = np.zeros((H, W), np.float32)
    stiff[m] = 0.3
    if hard_end is not None:
        stiff[m & (u >= length / 2 - hard_end)] = 0.9
    stiff = (np.round(stiff * 255) / 255).astype(np.float32)
    return depth, stiff, m, ppm


GRIPPER = GripperSpec()


# ------------------------------------------------- references written from the definitions
def ref_rect_mean(c, S, ppm, fw, contact=None) -> float:
    """Eqs 13-14 over the pixels whose centres lie in the rectangle between the open fingers
    (``c.opening`` along ``c.angle``, ``fw`` across, centred on pixel (c.row, c.col)), each once;
    ``s_k = S * I_t`` when a contact image is given. Plain loops."""
    total, R = 0.0, 0
    ca, sa = math.cos(c.angle), math.sin(c.angle)
    for r in range(S.shape[0]):
        for q in range(S.shape[1]):
            a = (q - c.col) * ca + (r - c.row) * sa
            b = -(q - c.col) * sa + (r - c.row) * ca
            if abs(a) <= c.opening * ppm / 2 + 1e-9 and abs(b) <= fw * ppm / 2 + 1e-9:
                s = float(S[r, q]) * (1.0 if contact is None else float(contact[r, q]))
                total += s
                R += s > 0
    return total / R if R else 0.0


def ref_cells(c, along) -> list[tuple[int, int]]:
    """Pixels sampled by the lattice cells (a, b), |a| <= half_width, b in ``along``, of the
    candidate's region (docs/fge.md: integer rotation (round(512 cos), round(512 sin)), source
    pixel ``((W // 2) << 10) + 2 (lj cq - li sq) + 1 + 512 >> 10``, likewise rows)."""
    reg = c.info["region"]
    H, W = reg["shape"]
    cq, sq = round(512 * math.cos(reg["angle"])), round(512 * math.sin(reg["angle"]))
    out = []
    for a in range(-reg["half_width"], reg["half_width"] + 1):
        for b in along:
            li, lj = reg["li"] + a, reg["lj"] + b
            x = ((W // 2) << 10) + 2 * (lj * cq - li * sq) + 1 + 512
            y = ((H // 2) << 10) + 2 * (lj * sq + li * cq) + 1 + 512
            out.append((y >> 10, x >> 10))
    return out


def ref_lattice_mean(c, S, contact) -> float:
    """The engine's "mean_stiffness" score: eqs 13-14 over the (2h + 1) x (2g + 1) T_t cells
    (a pixel sampled twice counts twice, cells outside the image are 0)."""
    h = c.info["region"]["half_opening"]
    H, W = S.shape
    vals = [
        float(S[r, q]) * bool(contact[r, q]) if 0 <= r < H and 0 <= q < W else 0.0
        for r, q in ref_cells(c, range(-h, h + 1))
    ]
    R = sum(v > 0 for v in vals)
    return sum(vals) / R if R else 0.0


@pytest.mark.parametrize("phi", [0, 45, 90])
def test_rotation_known_answer(phi):
    """Closing across a 100 x 30 mm bar at its centre: angle = phi + 90 deg (mod 180).

    8 orientations (22.5 deg apart): FGE's graspability is not sharply angle-selective, with 16
    the 11.25 deg neighbours of the perpendicular score within a few percent of it.
    """
    depth, _, _, ppm = bar_scene(phi)
    cands = FGEScorer(FGEOptions(orientations=8)).score(frame_of(depth), None, GRIPPER)
    assert len(cands) == 5
    best = cands[0]
    for c in cands:
        assert math.degrees(c.angle) == pytest.approx((phi + 90) % 180, abs=1e-9)
    cx, cy = best.info["center_xy"]
    assert math.hypot(cx - 64, cy - 64) <= 0.01, (cx, cy)
    assert best.opening == pytest.approx(GRIPPER.max_opening)
    # angles are in [0, pi) and the image pixel is the rounded centre
    assert all(0 <= c.angle < math.pi for c in cands)
    assert (best.row, best.col) == (math.floor(cy + 0.5), math.floor(cx + 0.5))


@pytest.mark.parametrize(
    ("percentile", "want"),
    # nearest rank of the 100 finite depths 0.01 .. 1.00 m: the ceil(p / 100 * 100)-th smallest
    [
        (99.0, 0.99),
        (50.0, 0.50),
        (100.0, 1.00),
        (0.0, 0.01),
        (1.0, 0.01),
        (1.5, 0.02),
        (99.5, 1.00),
    ],
)
@pytest.mark.parametrize("missing", ["nan", "nan_and_inf"])
def test_support_depth_is_the_nearest_rank_percentile_of_the_finite_depth(
    percentile, want, missing
):
    """Review 35 D4: FGE's support depth (tips = support - heights, the support_clearance
    clamp, info["height"]) on distinct depths, shuffled, with missing pixels that do not count;
    every other test's support is one constant depth."""
    from gentlegrasp_fge._images import support_depth

    d = np.random.default_rng(5).permutation(np.arange(1, 101) / 100.0).astype(np.float32)
    extra = [np.nan] * 7 + ([np.inf, -np.inf, np.inf] if missing == "nan_and_inf" else [np.nan] * 3)
    depth = np.concatenate([d, np.array(extra, np.float32)])
    depth = np.random.default_rng(6).permutation(depth).reshape(11, 10)
    assert support_depth(depth, percentile) == pytest.approx(want, abs=1e-6)


@pytest.mark.parametrize(
    ("shape", "margin", "roi", "rows", "cols"),
    [  # allowed rows / cols written out: at least `margin` px from every border, inside the roi
        ((10, 12), 3, None, range(3, 7), range(3, 9)),
        ((10, 12), 1, None, range(1, 9), range(1, 11)),
        ((10, 12), 3, [2, 1, 11, 9], range(3, 7), range(3, 9)),
        ((10, 12), 2, [0, 5, 12, 10], range(5, 8), range(2, 10)),
        ((10, 12), 0, [4, 0, 6, 10], range(0, 10), range(4, 6)),
        ((10, 12), 0, [4, 7, 5, 8], range(7, 8), range(4, 5)),  # a one-pixel roi is allowed
        ((7, 7), 3, None, range(3, 4), range(3, 4)),
    ],
)
def test_margin_and_roi_mask_of_grasp_centres(shape, margin, roi, rows, cols):
    """Review 35 D5: the mask of allowed grasp centres, at the bottom and right edges too (a
    margin one pixel too wide there passed every scene test)."""
    mask = FGEScorer(FGEOptions(margin=margin, roi=roi))._centres(shape)
    want = np.zeros(shape, bool)
    for r in rows:
        for c in cols:
            want[r, c] = True
    assert mask is not None and np.array_equal(mask, want)


def test_pose_and_fields():
    depth, _, _, _ = bar_scene(30)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera looking down the world -z axis
    T[:3, 3] = (0.1, -0.2, 0.9)
    fr = frame_of(depth, T=T)
    c = FGEScorer().score(fr, None, GRIPPER)[0]
    K = fr.intrinsics
    cx, cy = c.info["center_xy"]
    z = c.depth
    assert z == pytest.approx(c.info["tip_depth_m"])
    np.testing.assert_allclose(
        c.pose_cam[:3, 3], [(cx - K.cx) / K.fx * z, (cy - K.cy) / K.fy * z, z]
    )
    np.testing.assert_allclose(c.pose_cam[:3, 2], [0, 0, 1])  # approach along the optical axis
    np.testing.assert_allclose(c.pose_cam[:3, 0], [math.cos(c.angle), math.sin(c.angle), 0])
    np.testing.assert_allclose(c.pose_world, T @ c.pose_cam)
    np.testing.assert_allclose(c.pose_world[:3, 2], [0, 0, -1], atol=1e-12)  # top-down in the world
    # automatic height: contact level height_below_top under the top, or the support clamp
    top = float(np.nanmin(depth))
    assert c.depth == pytest.approx(min(top + 0.02 + GRIPPER.grasp_depth, TABLE - 0.005))
    assert c.info["height"] == pytest.approx(TABLE - c.depth)
    assert c.info["contact_area"] > 0 and c.info["finger_collision"] == 0
    d = c.to_dict()
    assert set(d) >= {
        "row",
        "col",
        "angle_rad",
        "opening_m",
        "depth_m",
        "score",
        "pose_cam",
        "pose_world",
        "info",
    }


def test_stiffness_fge_prefers_the_hard_end():
    # a 180 x 50 mm block, longer than the 140 mm opening; its +x half is hard (0.9), the rest soft
    length, hard = 0.18, 0.09
    depth, stiff, mask, ppm = bar_scene(0, length=length, width=0.05, hard_end=hard)
    fr = frame_of(depth, stiff_gt=stiff, seg=mask.astype(np.int32))
    S = StiffnessMap(stiff)
    fge = FGEScorer().score(fr, S, GRIPPER)[0]
    sfge = StiffnessFGEScorer().score(fr, S, GRIPPER)[0]
    hard_start_px = 64 + (length / 2 - hard) * ppm
    assert sfge.info["center_xy"][0] >= hard_start_px + sfge.info["template_px"]["half_width"]
    assert abs(fge.info["center_xy"][0] - 64) <= 1.5  # FGE: the centre of the graspable region
    # Table-2 style metric with the ground truth (eqs 13-14, by loops): proposed > FGE
    fw = GRIPPER.finger_width
    m_fge = ref_rect_mean(fge, stiff, fge.info["px_per_m"], fw)
    m_sfge = ref_rect_mean(sfge, stiff, sfge.info["px_per_m"], fw)
    assert m_sfge >= 0.8
    assert m_sfge > m_fge + 0.15
    assert sfge.info["mean_stiffness"] == pytest.approx(m_sfge, abs=1e-6)
    assert fge.info["mean_stiffness"] == pytest.approx(m_fge, abs=1e-6)


def test_segmentation_contact_source_matches_mask_maps():
    """§4.2 evaluation: I_t = I_c = the object mask."""
    depth, stiff, mask, _ = bar_scene(20, length=0.16, hard_end=0.04)
    fr = frame_of(depth, seg=mask.astype(np.int32), stiff_gt=stiff)
    opts = StiffnessFGEOptions(contact_source="segmentation")
    c = StiffnessFGEScorer(opts).score(fr, StiffnessMap(stiff), GRIPPER)[0]
    T = make_templates(GRIPPER, px_per_m=c.info["px_per_m"], orientations=16)
    best = fge_maps(mask, mask, T, stiffness=stiff, score="g_st").best()
    assert (best.angle_index, best.li, best.lj) == (
        c.info["angle_index"],
        c.info["region"]["li"],
        c.info["region"]["lj"],
    )
    assert best.score == pytest.approx(c.score, abs=1e-12)
    with pytest.raises(ValueError, match="needs Frame.segmentation"):
        StiffnessFGEScorer(opts).score(frame_of(depth), StiffnessMap(stiff), GRIPPER)
    empty = frame_of(depth, seg=np.zeros(mask.shape, np.int32))
    assert StiffnessFGEScorer(opts).score(empty, StiffnessMap(stiff), GRIPPER) == []


def test_nms_distinct_and_topk():
    depth = np.full((128, 128), TABLE, np.float32)
    for r0, c0 in ((30, 30), (30, 95), (95, 40), (90, 100)):
        depth[r0 - 6 : r0 + 6, c0 - 9 : c0 + 9] = TABLE - 0.05
    fr = frame_of(depth)
    for radius in (0.01, 0.03, 0.06):
        cands = FGEScorer(FGEOptions(top_k=8, nms_radius=radius)).score(fr, None, GRIPPER)
        r_px = radius * cands[0].info["px_per_m"]
        assert 1 < len(cands) <= 8
        xy = np.array([c.info["center_xy"] for c in cands])
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        assert d[np.triu_indices(len(cands), 1)].min() >= r_px
        assert [c.score for c in cands] == sorted((c.score for c in cands), reverse=True)
    few = FGEScorer(FGEOptions(top_k=3, nms_radius=0.0)).score(fr, None, GRIPPER)
    assert len(few) == 3


@pytest.mark.parametrize(
    "scorer", [FGEScorer(), StiffnessFGEScorer(), FGEScorer(FGEOptions(mode="clutter"))]
)
def test_empty_scene_returns_no_candidate(scorer):
    rng = np.random.default_rng(0)
    flat = (TABLE + rng.normal(0, 0.001, (96, 96))).astype(np.float32)
    flat[rng.random(flat.shape) < 0.02] = np.nan
    S = StiffnessMap(np.zeros(flat.shape, np.float32))
    assert scorer.score(frame_of(flat), S, GRIPPER) == []


def test_clutter_heights_follow_section_5_2():
    """10 mm steps from where an item's region first appears in the contact image, 5 steps down."""
    depth = np.full((128, 128), TABLE, np.float32)
    depth[40:80, 40:80] = TABLE - 0.115  # a tall item, 40 x 40 px, top at 0.385 m
    depth[20:22, 100:102] = TABLE - 0.20  # a thin spike (4 px < the area threshold) above it
    gd = GRIPPER.grasp_depth
    tips = clutter_tip_depths(depth, grasp_depth=gd, step=0.01, levels=6, min_area_px=lambda t: 100)
    top = TABLE - 0.20
    # contact levels top + k * 10 mm: the spike alone until the item's top (0.385 m) is passed
    k0 = next(k for k in range(1, 30) if top + k * 0.01 > TABLE - 0.115)
    assert k0 == 9
    assert tips == pytest.approx([top + (k0 + i) * 0.01 + gd for i in range(6)])
    # the scorer searches these heights and reports them
    cands = FGEScorer(FGEOptions(mode="clutter", top_k=20, nms_radius=0.0)).score(
        frame_of(depth), None, GRIPPER
    )
    used = {round(c.info["tip_depth_m"], 9) for c in cands}
    assert used <= {round(t, 9) for t in tips}
    # levels whose fingertips would reach the table are dropped
    low = np.full((64, 64), TABLE, np.float32)
    low[20:40, 20:40] = TABLE - 0.05
    tips = clutter_tip_depths(low, grasp_depth=gd, step=0.01, levels=6, min_area_px=lambda t: 50)
    assert tips and max(tips) <= TABLE - 0.005 + 1e-9 and len(tips) < 6


def test_clutter_contact_margin_lowers_the_tips_not_the_contact_levels():
    """With ``clutter_margin`` the contact levels are those of the paper's search; the tips sit
    ``margin`` lower (clamped above the support), and the scorer grasps at those tips while its
    contact image is still taken at the contact level."""
    depth = np.full((128, 128), TABLE, np.float32)
    depth[40:80, 40:80] = TABLE - 0.115  # box top at 0.385 m
    gd, margin = GRIPPER.grasp_depth, 0.02
    kw = dict(grasp_depth=gd, step=0.01, levels=6, min_area_px=lambda t: 100)
    top = TABLE - 0.115
    pairs = clutter_levels(depth, contact_margin=margin, **kw)
    floor = TABLE - 0.005
    want_levels = [top + k * 0.01 for k in range(1, 7) if top + k * 0.01 + gd <= floor]
    assert [c for _, c in pairs] == pytest.approx(want_levels)
    assert [t for t, _ in pairs] == pytest.approx(
        [min(c + gd + margin, floor) for c in want_levels]
    )
    assert [t for t, _ in clutter_levels(depth, **kw)] == pytest.approx(
        [c + gd for c in want_levels]
    )
    # the scorer's grasps use the lowered tips
    cands = FGEScorer(
        FGEOptions(mode="clutter", clutter_margin=margin, top_k=20, nms_radius=0.0)
    ).score(frame_of(depth), None, GRIPPER)
    assert cands
    used = {round(c.info["tip_depth_m"], 9) for c in cands}
    assert used <= {round(t, 9) for t, _ in pairs}
    assert min(used) >= top + 0.01 + gd + margin - 1e-6


def test_clutter_stiffness_score_is_mean_of_stiffness_and_slip_filter():
    rng = np.random.default_rng(5)
    depth = np.full((128, 128), TABLE, np.float32)
    stiff = np.zeros((128, 128), np.float32)
    yy, xx = np.mgrid[0:128, 0:128]
    for r0, c0, rad in ((40, 40, 14), (85, 80, 12), (45, 95, 10)):
        d2 = (yy - r0) ** 2 + (xx - c0) ** 2
        dome = np.sqrt(np.clip(rad**2 - d2, 0, None)) / 300.0  # hemispheres: sloped sides
        m = dome > 0
        depth[m] = np.minimum(depth[m], TABLE - dome[m] - 0.02)
        stiff[m] = np.round(rng.uniform(0.2, 1.0) * 255) / 255
    fr = frame_of(depth)
    S = StiffnessMap(stiff)
    sc = StiffnessFGEScorer(StiffnessFGEOptions(mode="clutter", top_k=6))
    cands = sc.score(fr, S, GRIPPER)
    assert cands
    gd = GRIPPER.grasp_depth
    for c in cands:
        It = depth < np.float32(c.depth - gd)  # the contact threshold (no missing pixels here)
        Ic = depth < np.float32(c.depth)
        # the score: the engine's lattice mean; info: the metric (eqs 13-14 on I_st = S o I_t)
        assert c.score == pytest.approx(ref_lattice_mean(c, stiff, It), abs=1e-6)
        ppm = c.info["px_per_m"]
        want = ref_rect_mean(c, stiff, ppm, GRIPPER.finger_width, contact=It)
        assert c.info["mean_stiffness"] == pytest.approx(want, abs=1e-6)
        h = c.info["region"]["half_opening"]
        cells = ref_cells(c, range(-h, h + 1))
        n_t = sum(bool(It[r, q]) for r, q in cells if 0 <= r < 128 and 0 <= q < 128)
        n_c = sum(bool(Ic[r, q]) if 0 <= r < 128 and 0 <= q < 128 else True for r, q in cells)
        assert (c.info["contact_area"], c.info["collision_in_grasp_region"]) == (n_t, n_c)
        assert n_c - n_t <= 0.5 * n_c  # the §5.2 slippage filter (default 0.5)
    strict = StiffnessFGEScorer(
        StiffnessFGEOptions(mode="clutter", top_k=6, slip_max_ratio=0.0)
    ).score(fr, S, GRIPPER)
    for c in strict:
        assert c.info["collision_in_grasp_region"] == c.info["contact_area"]


def test_mean_of_stiffness_by_hand():
    from gentlegrasp import GraspCandidate
    from gentlegrasp.metrics import mean_of_stiffness as core_mean

    assert mean_of_stiffness is core_mean  # one definition of eqs 13-14
    S = np.zeros((20, 20), np.float32)
    S[8:12, 5:15] = 0.5
    S[8:12, 10:15] = 1.0
    region = GraspRegion(
        0.0, 0, 0, half_opening=6, half_width=1, shape=(20, 20)
    )  # rows 9-11, cols 4-16
    rows, cols = region.cells()
    assert sorted(set(rows.tolist())) == [9, 10, 11] and sorted(set(cols.tolist())) == list(
        range(4, 17)
    )
    # the same rectangle as a candidate: 13 x 3 px at 1000 px/m, centred on pixel (10, 10)
    c = GraspCandidate(10, 10, 0.0, 0.013, 0.5, 1.0)
    kw = {"px_per_m": 1000.0, "finger_width": 0.003}
    # R counts cells with s > 0: cols 5..14 in 3 rows; sum = 3 * (5 * 0.5 + 5 * 1.0)
    assert mean_of_stiffness(c, S, **kw) == pytest.approx(3 * 7.5 / 30)
    contact = np.zeros((20, 20), bool)
    contact[:, 10:] = True
    assert mean_of_stiffness(c, S, contact=contact, **kw) == pytest.approx(1.0)
    assert mean_of_stiffness(GraspCandidate(0, 0, 0.0, 0.003, 0.5, 1.0), S, **kw) == 0.0
    near = GraspRegion.from_center(10.0, 10.0, 0.0, opening_px=13, width_px=3, shape=(20, 20))
    assert (near.li, near.lj, near.half_opening, near.half_width) == (0, 0, 6, 1)
    with pytest.raises(ValueError, match="contact: expected shape"):
        mean_of_stiffness(c, S, contact=np.zeros((5, 5), bool), **kw)
    with pytest.raises(ValueError, match="px_per_m"):
        mean_of_stiffness(c, S, px_per_m=0.0, finger_width=0.003)
    with pytest.raises(ValueError, match="no 'region'"):
        GraspRegion.from_candidate(c)


def test_metric_and_lattice_mean_coincide_axis_aligned():
    """docs/fge.md: at 0 and 90 degrees, with odd whole-pixel template sizes, the lattice cells are
    the rectangle's pixels, so the engine's score equals the metric (both by loops here)."""
    rng = np.random.default_rng(4)
    H = W = 64
    depth = np.full((H, W), TABLE, np.float32)
    depth[26:38, 24:40] = TABLE - 0.04  # 12 x 16 px: graspable at 0 and 90 degrees
    stiff = np.zeros((H, W), np.float32)
    stiff[26:38, 24:40] = np.round(rng.uniform(0.1, 1.0, (12, 16)) * 255) / 255
    tip = TABLE - 0.01
    g = GripperSpec(max_opening=0.105, finger_width=0.025)
    depth[26:38, 35:40] = tip - g.grasp_depth / 2  # a lower step: collision, not contact (s o I_t)
    f = 200.0 * (tip - g.grasp_depth / 2)  # 200 px/m at mid-pad: 105 mm = 21 px, 25 mm = 5 px
    fr = frame_of(depth, f=f)
    It = depth < np.float32(tip - g.grasp_depth)
    angles = set()
    for n in (1, 2):  # 0 degrees only; then 0 and 90
        opts = StiffnessFGEOptions(
            single_score="mean_stiffness", orientations=n, tip_depth=tip, top_k=12, nms_radius=0.0
        )
        cands = StiffnessFGEScorer(opts).score(fr, StiffnessMap(stiff), g)
        assert len(cands) == 12
        for c in cands:
            angles.add(round(math.degrees(c.angle)))
            assert c.info["px_per_m"] == pytest.approx(200.0)
            m = ref_rect_mean(c, stiff, 200.0, g.finger_width, contact=It)
            assert c.score == pytest.approx(m, abs=1e-6)
            assert c.info["mean_stiffness"] == pytest.approx(m, abs=1e-6)
    assert angles == {0, 90}


# ------------------------------------------------------------------------------- bad inputs
def test_bad_inputs_raise_clear_errors():
    depth, stiff, _, _ = bar_scene(0)
    fr = frame_of(depth)
    with pytest.raises(ValueError, match="needs a stiffness map"):
        StiffnessFGEScorer().score(fr, None, GRIPPER)
    with pytest.raises(
        ValueError,
        match=r"stiffness map shape \(64, 64\) differs from the frame's depth shape \(128, 128\)",
    ):
        StiffnessFGEScorer().score(fr, StiffnessMap(np.zeros((64, 64), np.float32)), GRIPPER)
    # fge ignores stiffness: a map of another shape is not used (and not an error)
    c = FGEScorer().score(fr, StiffnessMap(np.zeros((64, 64), np.float32)), GRIPPER)
    assert c and "mean_stiffness" not in c[0].info
    nan = frame_of(np.full((32, 32), np.nan, np.float32))
    with pytest.raises(ValueError, match="no valid pixel"):
        FGEScorer().score(nan, None, GRIPPER)
    with pytest.raises(ValueError, match="opening: expected 0.0-0.14 m"):
        FGEScorer(FGEOptions(opening=0.2)).score(fr, None, GRIPPER)
    inf = depth.copy()
    inf[0, 0] = np.inf
    with pytest.raises(ValueError, match="inf"):
        contact_collision_images(inf, 0.48, grasp_depth=0.02)
    with pytest.raises(ValueError, match="float depth"):
        contact_collision_images(np.zeros((4, 4), np.uint16), 0.48, grasp_depth=0.02)
    with pytest.raises(ValueError, match="px_per_m"):
        make_templates(GRIPPER, px_per_m=-3.0)
    with pytest.raises(ValueError, match="at least one pixel"):
        make_templates(GRIPPER, px_per_m=1.0)
    with pytest.raises(ValueError, match="fx"):
        CameraIntrinsics(128, 128, -100.0, 100.0, 64, 64)


@pytest.mark.parametrize(
    "opts, key",
    [
        ({"orientations": 0}, "orientations"),
        ({"gaussian_sigma": -0.01}, "gaussian_sigma"),
        ({"top_k": 0}, "top_k"),
        ({"nms_radius": -1}, "nms_radius"),
        ({"opening": 0}, "opening"),
        ({"mode": "bin"}, "mode"),
        ({"orientation": 8}, "did you mean 'orientations'"),
        ({"mode": "clutter", "contact_source": "segmentation"}, "works with mode 'single' only"),
    ],
)
def test_options_are_validated(opts, key):
    with pytest.raises(ConfigError, match=key):
        validate_model(FGEOptions, opts, where="scorer")


def test_plugin_registers_both_scorers():
    from gentlegrasp_fge import plugin

    reg = Registry()
    rec = reg.register_plugin(plugin, name="fge-test")
    assert rec.error is None, rec.error
    assert {"fge", "stiffness_fge"} <= set(reg.names("grasp_scorers"))
    sc = reg.create("grasp_scorers", "stiffness_fge", {"orientations": 8, "mode": "clutter"})
    assert isinstance(sc, StiffnessFGEScorer) and sc.options.orientations == 8
    with pytest.raises(ConfigError, match="orientations"):
        reg.create("grasp_scorers", "fge", {"orientations": -1}, where="cfg.yaml: scorer")


@pytest.mark.parametrize("mode", ["single", "clutter"])
def test_targets_segmentation_ignores_bin_walls(mode):
    """A bin wall (label 0) higher than the item: with targets 'segmentation' only the item is
    grasped and the wall stays an obstacle."""
    depth = np.full((128, 128), TABLE, np.float32)
    seg = np.zeros((128, 128), np.int32)
    depth[4:124, 4:10] = depth[4:124, 118:124] = TABLE - 0.12  # two bin walls, 12 cm
    depth[50:78, 55:73] = TABLE - 0.06  # the item
    seg[50:78, 55:73] = 1
    fr = frame_of(depth, seg=seg)
    gd = GRIPPER.grasp_depth

    def on_item(c):
        It = depth < np.float32(c.depth - gd)
        h = c.info["region"]["half_opening"]
        cells = [(r, q) for r, q in ref_cells(c, range(-h, h + 1)) if 0 <= r < 128 and 0 <= q < 128]
        touched = [seg[r, q] > 0 for r, q in cells if It[r, q]]
        return bool(touched) and all(touched)

    walls = FGEScorer(FGEOptions(mode=mode)).score(fr, None, GRIPPER)
    assert walls and not on_item(walls[0])  # the highest surface is the wall
    items = FGEScorer(FGEOptions(mode=mode, targets="segmentation")).score(fr, None, GRIPPER)
    assert items and all(on_item(c) for c in items)
    assert all(c.info["finger_collision"] == 0 for c in items)
    with pytest.raises(ValueError, match="targets 'segmentation' needs Frame.segmentation"):
        FGEScorer(FGEOptions(targets="segmentation")).score(frame_of(depth), None, GRIPPER)


def test_min_contact_rejects_grazing_grasps():
    depth, _, _, _ = bar_scene(0, length=0.16, width=0.12)
    fr = frame_of(depth)
    for frac in (0.0, 0.05, 0.3):
        cands = FGEScorer(FGEOptions(min_contact=frac, top_k=20, nms_radius=0.0)).score(
            fr, None, GRIPPER
        )
        area = [c.info["contact_area"] for c in cands]
        T = cands[0].info["template_px"]
        full = (2 * T["half_opening"] + 1) * (2 * T["half_width"] + 1)
        assert min(area) >= max(1, math.ceil(frac * full))


@pytest.mark.parametrize("n, grasps", [(4, False), (5, True)])
def test_min_contact_rounds_up(n, grasps):
    """docs/fge.md: ``m = max(1, ceil(min_contact |T_t|))``. With ``min_contact |T_t| = 4.5`` a
    grasp needs 5 contact cells: a speck of 4 pixels (every grasp has A_t <= 4) is never grasped,
    one of 5 is, with A_t = 5 (``floor`` would admit the 4-pixel speck)."""
    ppm = 300.0
    depth = np.full((60, 80), TABLE)
    depth[30, 38 : 38 + n] = TABLE - 0.04  # one row of n pixels, 40 mm tall
    T = make_templates(GRIPPER, px_per_m=ppm, orientations=2)
    full = (2 * T.half_opening + 1) * (2 * T.half_width + 1)
    opts = FGEOptions(px_per_m=ppm, orientations=2, min_contact=4.5 / full, top_k=50)
    cands = FGEScorer(opts.model_copy(update={"nms_radius": 0.0})).score(
        frame_of(depth), None, GRIPPER
    )
    assert bool(cands) == grasps
    assert all(c.info["contact_area"] == 5 for c in cands)


def test_missing_depth_is_an_obstacle_for_the_fingers():
    """A 100 x 30 mm bar whose centre is flanked by two bands of missing depth where FGE's fingers
    would go. Default ``missing: collision``: no returned grasp puts a finger cell on a NaN pixel
    (checked with the documented lattice formula); with ``missing: free`` the best grasp does."""
    depth, _, _, _ = bar_scene(0)
    T = make_templates(GRIPPER, px_per_m=F / (TABLE - 0.04), orientations=8)
    h, t = T.half_opening, T.thickness
    for side in (-1, 1):  # rows of the finger bands of a closing across the bar at (64, 64)
        r0 = 64 + side * (h + 1)
        depth[min(r0, r0 + side * (t + 2)) : max(r0, r0 + side * (t + 2)) + 1, 44:85] = np.nan
    fr = frame_of(depth)

    def fingers_on_nan(c):
        hh, tt = c.info["region"]["half_opening"], c.info["template_px"]["thickness"]
        cells = ref_cells(c, [*range(-hh - tt, -hh), *range(hh + 1, hh + tt + 1)])
        return any(0 <= r < 128 and 0 <= q < 128 and np.isnan(depth[r, q]) for r, q in cells)

    safe = FGEScorer(FGEOptions(orientations=8, top_k=10, nms_radius=0.0)).score(fr, None, GRIPPER)
    assert safe and not any(fingers_on_nan(c) for c in safe)
    free = FGEScorer(FGEOptions(orientations=8, missing="free")).score(fr, None, GRIPPER)
    assert free and fingers_on_nan(free[0])


def test_a_height_without_contact_changes_nothing():
    """Explicit heights: adding one above every item (no contact, so no grasp there) leaves the
    candidates as they were. Before, the NMS radius was taken at the first height's scale, so a
    high empty height widened it and dropped candidates."""
    depth = np.full((128, 128), TABLE, np.float32)
    for r0, c0 in ((30, 30), (30, 95), (95, 40), (90, 100)):
        depth[r0 - 6 : r0 + 6, c0 - 9 : c0 + 9] = TABLE - 0.05
    fr = frame_of(depth)
    base = [0.03, 0.02, 0.015]
    want = FGEScorer(FGEOptions(heights=base, top_k=8)).score(fr, None, GRIPPER)
    got = FGEScorer(FGEOptions(heights=[0.40] + base, top_k=8)).score(fr, None, GRIPPER)
    assert len(want) > 4
    key = [(c.score, c.info["center_xy"], c.info["tip_depth_m"]) for c in want]
    assert [(c.score, c.info["center_xy"], c.info["tip_depth_m"]) for c in got] == key


def test_more_heights_than_one_warp_takes():
    """40 explicit heights (six code planes, two warps per orientation; 28 was the cap): the
    best grasp is the best of scoring each height on its own."""
    depth = np.full((128, 128), TABLE, np.float32)
    for r0, c0, h in ((30, 30, 0.05), (30, 95, 0.03), (95, 40, 0.045), (90, 100, 0.035)):
        depth[r0 - 6 : r0 + 6, c0 - 9 : c0 + 9] = TABLE - h
    fr = frame_of(depth)
    heights = [0.002 + 0.001 * i for i in range(40)]
    best = FGEScorer(FGEOptions(heights=heights, top_k=1)).score(fr, None, GRIPPER)
    singles = [
        FGEScorer(FGEOptions(heights=[h], top_k=1)).score(fr, None, GRIPPER) for h in heights
    ]
    # ties go to the higher grasp (the lower level index: heights are evaluated highest first)
    top = max((c[0] for c in singles if c), key=lambda c: (c.score, -c.info["tip_depth_m"]))
    assert best and best[0].score == top.score
    assert best[0].info["tip_depth_m"] == pytest.approx(top.info["tip_depth_m"])
