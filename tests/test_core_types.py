"""Value types validate their inputs and say what was expected and what arrived."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp import (
    CameraIntrinsics,
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    ItemPose,
    SceneSpec,
    SceneState,
    StiffnessMap,
)

K = CameraIntrinsics.from_fov(8, 6, 69.0, 54.0)


def _frame(**kw):
    args = dict(
        rgb=np.zeros((6, 8, 3), np.uint8),
        depth=np.ones((6, 8), np.float32),
        intrinsics=K,
        T_world_cam=np.eye(4),
    )
    args.update(kw)
    return Frame(**args)


def test_intrinsics_from_fov_matches_closed_form():
    k = CameraIntrinsics.from_fov(640, 480, 69.0, 54.0)
    assert k.fx == pytest.approx(320 / math.tan(math.radians(34.5)))
    assert k.fov_deg == pytest.approx((69.0, 54.0))
    r = k.resized(256, 256)
    assert r.fov_deg[0] == pytest.approx(69.0, abs=1e-9)
    assert r.matrix.shape == (3, 3)


@pytest.mark.parametrize(
    "kw, msg",
    [
        (
            dict(depth=np.ones((6, 8), np.float64)),
            "Frame.depth: expected dtype float32, got float64",
        ),
        (dict(depth=np.ones((5, 8), np.float32)), "Frame.depth: expected shape (6, 8), got (5, 8)"),
        (dict(rgb=np.zeros((6, 8), np.uint8)), "Frame.rgb: expected shape (6, 8, 3), got (6, 8)"),
        (dict(depth=np.full((6, 8), np.inf, np.float32)), "Frame.depth: contains inf"),
        (dict(depth=-np.ones((6, 8), np.float32)), "depth must be >= 0"),
        (dict(T_world_cam=np.eye(3)), "Frame.T_world_cam: expected shape (4, 4), got (3, 3)"),
        (dict(T_world_cam=np.diag([2.0, 1, 1, 1])), "not a rotation matrix"),
        (dict(segmentation=np.zeros((6, 8), np.uint8)), "Frame.segmentation: expected dtype int32"),
        (
            dict(stiffness_gt=np.full((6, 8), 1.5, np.float32)),
            "Frame.stiffness_gt: values must lie in [0.0, 1.0]",
        ),
        # review 10: a meta that is not a dict crashed the core's truth filter later
        (dict(meta=None), "Frame.meta: expected a dict, got NoneType"),
        (dict(meta="seed"), "Frame.meta: expected a dict, got str"),
        (dict(meta=[["seed", 1]]), "Frame.meta: expected a dict, got list"),
    ],
)
def test_frame_validation(kw, msg):
    with pytest.raises(ValueError) as e:
        _frame(**kw)
    assert msg in str(e.value)


def test_frame_nan_depth_is_missing_not_error():
    d = np.ones((6, 8), np.float32)
    d[0, 0] = np.nan
    f = _frame(depth=d)
    assert f.shape == (6, 8)
    g = f.replace(depth=np.ones((6, 8), np.float32))
    assert not np.isnan(g.depth).any() and np.isnan(f.depth[0, 0])


def test_stiffness_map_range_and_nan():
    with pytest.raises(ValueError, match="contains NaN"):
        StiffnessMap(np.full((2, 2), np.nan, np.float32))
    with pytest.raises(ValueError, match=r"values must lie in \[0.0, 1.0\], got \[-0.1"):
        StiffnessMap(np.array([[-0.1, 0.5]], np.float32))
    assert StiffnessMap(np.zeros((3, 4), np.float32)).shape == (3, 4)


def test_gripper_spec_defaults_are_2f140_and_validate():
    g = GripperSpec()
    assert g.max_opening == pytest.approx(0.140) and (g.force_min, g.force_max) == (10.0, 125.0)
    with pytest.raises(ValueError, match="GripperSpec.finger_width"):
        GripperSpec(finger_width=-1)
    with pytest.raises(ValueError, match="grip force: expected 10.0-125.0 N"):
        g.check_force(200)


def test_grasp_candidate_and_outcome():
    c = GraspCandidate(3, 4, math.pi / 4, 0.05, 0.4, 0.7, pose_cam=np.eye(4))
    d = c.to_dict()
    assert d["angle_deg"] == pytest.approx(45.0) and d["pose_cam"][0][0] == 1.0
    with pytest.raises(ValueError, match="GraspCandidate.angle"):
        GraspCandidate(0, 0, 4.0, 0.05, 0.4, 0.1)
    with pytest.raises(ValueError, match="GraspCandidate.score"):
        GraspCandidate(0, 0, 0.0, 0.05, 0.4, float("nan"))
    o = GraspOutcome(True, 0, l_c=0.080, l_g=0.070, force=62.5)
    assert o.deformation_rate == pytest.approx(12.5)  # eq. 15
    assert GraspOutcome(False, None, None, None, 62.5, reason="no_contact").deformation_rate is None


def test_scene_roundtrip_and_errors(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.03]
    s = SceneState("bin", (ItemPose("bottle_a", T),), seed=3, backend="x")
    p = tmp_path / "scene.json"
    s.save(p)
    back = SceneState.load(p)
    assert (
        back.items[0].name == "bottle_a" and np.allclose(back.items[0].pose, T) and back.seed == 3
    )
    p.write_text("{not json")
    with pytest.raises(ValueError, match="corrupt scene file"):
        SceneState.load(p)
    with pytest.raises(ValueError, match="scene file not found"):
        SceneState.load(tmp_path / "nope.json")
    p.write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="not a gentlegrasp scene file"):
        SceneState.load(p)
    with pytest.raises(ValueError, match="SceneSpec.mode"):
        SceneSpec(mode="floor")


def test_outcome_deformation_only_without_slip_while_closing():
    """eq 15 is measured between first contact and rest: slip there voids it; slip in the lift
    (after l_g was read) is counted as slip but keeps the deformation; thresholds are exclusive."""
    from gentlegrasp.types import SLIP_ROTATION_RAD, SLIP_TRANSLATION_M

    base = dict(success=False, lifted_item=None, l_c=0.05, l_g=0.045, force=62.5)
    lift = GraspOutcome(**base, slip_lift=0.02, dropped=True, reason="dropped")
    assert lift.slipped and lift.slipped_lift and not lift.slipped_closing
    assert lift.deformation_rate == pytest.approx(10.0)
    close = GraspOutcome(**base, slip_close=SLIP_TRANSLATION_M + 1e-4, reason="slipped")
    assert close.slipped_closing and close.deformation_rate is None
    turn = GraspOutcome(**base, slip_close_rot=SLIP_ROTATION_RAD + 1e-3, reason="slipped")
    assert turn.deformation_rate is None
    edge = GraspOutcome(**base, slip_close=SLIP_TRANSLATION_M, reason="dropped")
    assert not edge.slipped and edge.deformation_rate == pytest.approx(10.0)
    unstable = GraspOutcome(**base, reason="sim_unstable")
    assert unstable.deformation_rate is None
    with pytest.raises(ValueError, match="l_g"):
        GraspOutcome(False, None, 0.04, 0.05, 62.5, reason="dropped")
    with pytest.raises(ValueError, match="reason"):
        GraspOutcome(True, 0, 0.05, 0.04, 62.5, reason="dropped")
    with pytest.raises(ValueError, match=">= 0"):
        GraspOutcome(False, None, 0.05, -0.001, 62.5, reason="dropped")


def test_slip_thresholds_are_the_documented_3_mm_and_0_1_rad():
    """Review 21 D9: the thresholds written as numbers (docs/evaluation.md: "more than 3 mm or
    0.1 rad"), not read from the constants: a 4 mm close-slip is slip and voids eq 15, 2 mm
    is deformation; the same 3 mm in the lift (slip there keeps eq 15)."""
    base = dict(success=False, lifted_item=None, l_c=0.05, l_g=0.045, force=62.5)
    four = GraspOutcome(**base, slip_close=0.004, reason="slipped")
    assert four.slipped and four.slipped_closing and four.deformation_rate is None
    two = GraspOutcome(**base, slip_close=0.002, reason="dropped")
    assert not two.slipped and two.deformation_rate == pytest.approx(10.0)
    lift4 = GraspOutcome(**base, slip_lift=0.004, dropped=True, reason="dropped")
    assert lift4.slipped_lift and lift4.deformation_rate == pytest.approx(10.0)
    assert not GraspOutcome(**base, slip_lift=0.002, reason="dropped").slipped
    assert GraspOutcome(**base, slip_close_rot=0.12, reason="slipped").slipped_closing
    assert not GraspOutcome(**base, slip_close_rot=0.08, reason="dropped").slipped
    assert GraspOutcome(**base, slip_lift_rot=0.12, reason="dropped").slipped_lift
    assert not GraspOutcome(**base, slip_lift_rot=0.08, reason="dropped").slipped


def test_a_closure_the_compliance_cannot_explain_is_slip_not_deformation():
    """In simulation only the contact compliance gives, so closing far past F/k (pads sliding
    off a cap's rim down to l_g = 0, seen in the harness) voids eq 15; a closure within the
    bound keeps it; the bound is CLOSURE_FACTOR x predicted + CLOSURE_SLACK_M."""
    from gentlegrasp.types import CLOSURE_FACTOR, CLOSURE_SLACK_M

    pred = 0.002
    edge = CLOSURE_FACTOR * pred + CLOSURE_SLACK_M
    kw = dict(success=False, lifted_item=None, force=62.5, predicted_closure=pred)
    off = GraspOutcome(l_c=0.0146, l_g=0.0, reason="dropped", **kw)
    assert off.closure_unexplained and off.slipped_closing and off.deformation_rate is None
    ok = GraspOutcome(l_c=0.05, l_g=0.05 - edge + 1e-5, reason="dropped", **kw)
    assert not ok.closure_unexplained and ok.deformation_rate == pytest.approx(
        100 * (edge - 1e-5) / 0.05
    )
    over = GraspOutcome(l_c=0.05, l_g=0.05 - edge - 1e-5, reason="dropped", **kw)
    assert over.closure_unexplained and over.deformation_rate is None
    unknown = GraspOutcome(False, None, 0.05, 0.01, 62.5, reason="dropped")  # no prediction
    assert not unknown.closure_unexplained and unknown.deformation_rate == pytest.approx(80.0)
    # pads closed completely hold nothing, even where the prediction would allow it (a 7 mm
    # rim predicted to give 5 mm, seen in clutter)
    shut = GraspOutcome(False, None, 0.0074, 0.0, 62.5, predicted_closure=0.0051, reason="dropped")
    assert shut.closure_unexplained and shut.deformation_rate is None
    assert GraspOutcome(False, None, 0.05, 0.0, 62.5, reason="dropped").deformation_rate is None
    assert off.to_dict()["closure_unexplained"] is True


def test_json_problem_names_the_value_that_is_not_strict_json():
    """`GraspCandidate.info` is checked after score() (review 17): what `to_dict` writes must
    be strict JSON; the message names the key path of the first offending value."""
    import json

    from gentlegrasp.types import _jsonable, json_problem

    cyclic: dict = {}
    cyclic["me"] = cyclic
    bad = {
        "{'s': {1, 2}}": ({"s": {1, 2}}, "I['s']: a set is not JSON"),
        "nan": ({"x": [1.0, float("nan")]}, "I['x'][1]: nan is not a finite number"),
        "-inf deep": ({"a": {"b": (0, {"c": -math.inf})}}, "I['a']['b'][1]['c']: -inf is not"),
        "array nan": ({"a": np.array([[0.5], [np.nan]], np.float32)}, "I['a'][1][0]: nan is"),
        "object array": ({"o": np.array([object()], dtype=object)}, "I['o'][0]: a object is"),
        "np.float64 inf": ({"f": np.float64("inf")}, "I['f']: inf is not"),
        "cycle": (cyclic, "I: nested more than 64 levels deep"),
        "complex": ({"z": 1j}, "I['z']: a complex is not JSON"),
    }
    for case, (value, want) in bad.items():
        got = json_problem(value, "I")
        assert got is not None and got.startswith(want), (case, got)
    good = [
        {},
        {"a": np.arange(3), "b": np.float32(0.5), "c": [None, True, "x", 2, 2.5], "d": {"e": ()}},
        {(1, 2): 3, 4: np.int64(5)},  # keys are written as str()
        {"deep": np.ones((2, 2), np.float64), "u": np.array(["a", "b"])},
    ]
    for value in good:
        assert json_problem(value, "I") is None, value
        json.dumps(_jsonable(value), allow_nan=False)  # what to_dict writes: strict JSON
