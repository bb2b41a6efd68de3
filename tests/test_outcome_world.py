"""gentlegrasp.world.outcome without a simulator: patch stiffness against an analytic patch,
slip relative to the pads, the stability monitor and the failure reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp.types import GraspOutcome
from gentlegrasp.world import get_item, k_of_score, make_pose
from gentlegrasp.world.outcome import (
    SANE_BOX,
    SlipTracker,
    StabilityMonitor,
    classify,
    compliance_shift,
    grasp_outcome,
    pad_frame,
    pad_patch,
)
from gentlegrasp.world.transforms import rot_z

#: TCP for a top-down grasp closing along world y (TCP x = world y, TCP y = world x)
R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
PAD_W, PAD_L = 0.027, 0.065


def _analytic_patch_k(item, x_c: float, z_tcp: float, side: float, n: int = 300) -> float:
    """Mean k over the pad rectangle clipped to a box's face (world = item frame), sampled on a
    fine grid by plain geometry: x in [x_c -+ 13.5 mm] and z in [z_tcp, z_tcp + 65 mm], both cut
    to the box's extent, on the face plane y = side * sy / 2."""
    sx, sy, sz = item.shape.size
    x0, x1 = max(x_c - PAD_W / 2, -sx / 2), min(x_c + PAD_W / 2, sx / 2)
    z0, z1 = max(z_tcp, 0.0), min(z_tcp + PAD_L, sz)
    X, Z = np.meshgrid(np.linspace(x0, x1, n), np.linspace(z0, z1, n), indexing="ij")
    P = np.column_stack([X.ravel(), np.full(X.size, side * sy / 2), Z.ravel()])
    return float(np.mean(k_of_score(item.stiffness_at(P))))


@pytest.mark.parametrize("x_c", [0.0, 0.06, 0.09])
def test_patch_stiffness_is_the_area_average_of_the_field(x_c):
    it = get_item("cracker_box")
    T_tcp = make_pose(R_DOWN, (x_c, 0.0, 0.005))
    half = it.shape.size[1] / 2
    for side, sign in ((0, -1.0), (1, 1.0)):
        p = pad_patch(it, np.eye(4), T_tcp, side, half)
        ref = _analytic_patch_k(it, x_c, 0.005, sign)
        assert p.k == pytest.approx(ref, rel=0.04), (x_c, side)  # grid: 2.5 % low at the edges
        assert p.depth == pytest.approx(0.0, abs=1e-6)
    # the patch differs from the field at its corners (where contact points sit)
    corners = it.stiffness_at(
        np.array([[x_c + dx, half, z] for dx in (-0.0135, 0.0135) for z in (0.007, 0.053)])
    )
    assert abs(float(np.mean(k_of_score(corners))) - ref) / ref > 0.1


def test_patch_is_clipped_to_the_item_and_follows_its_pose():
    it = get_item("cracker_box")
    sx = it.shape.size[0]
    half = it.shape.size[1] / 2
    full = pad_patch(it, np.eye(4), make_pose(R_DOWN, (0.0, 0.0, 0.005)), 1, half)
    # pad centred on the box's end: half of it hangs over the edge
    edge = pad_patch(it, np.eye(4), make_pose(R_DOWN, (sx / 2, 0.0, 0.005)), 1, half)
    assert edge.area == pytest.approx(full.area / 2, rel=0.15)
    # the same relative pose anywhere in the world gives the same patch
    T = make_pose(rot_z(0.7), (0.3, -0.2, 0.0))
    moved = pad_patch(it, T, T @ make_pose(R_DOWN, (0.0, 0.0, 0.005)), 1, half)
    assert moved.k == pytest.approx(full.k, rel=1e-9)
    # a pad 5 mm away from the face presses nothing of it ... but the nearest surface counts
    gap = pad_patch(it, np.eye(4), make_pose(R_DOWN, (0.0, 0.0, 0.005)), 1, half + 0.005)
    assert gap.depth == pytest.approx(-0.005, abs=1e-6)
    # no item under the pad at all
    assert pad_patch(it, np.eye(4), make_pose(R_DOWN, (0.5, 0.0, 0.005)), 1, half) is None


def test_a_curved_wall_is_pressed_along_a_strip_that_widens_with_depth():
    it = get_item("water_bottle")  # round body, radius r, axis along item z
    r = it.shape.radius
    T_item = make_pose(t=(0.0, 0.0, 0.0))
    T_tcp = make_pose(R_DOWN, (0.0, 0.0, 0.03))  # pads close along world y onto the body
    touch = pad_patch(it, T_item, T_tcp, 1, r)
    deep = pad_patch(it, T_item, T_tcp, 1, r - 0.001)
    assert 0 < touch.area < deep.area < PAD_W * PAD_L
    # pressed strip on a circle, surface within depth d (+ 1 mm slack): width 2 sqrt(2 r d)
    w = 2 * math.sqrt(2 * r * 0.002)
    assert deep.area == pytest.approx(w * PAD_L, rel=0.2)


def test_slip_is_measured_relative_to_the_pads():
    T_tcp = make_pose(R_DOWN, (0.1, 0.0, 0.05))
    T_item = make_pose(rot_z(0.3), (0.1, 0.0, 0.0))
    s = SlipTracker()
    s.contact(pad_frame(T_tcp, 0.03, 0.03), T_item)
    # at rest: the pads closed by 2 mm each (symmetric) and the item did not move
    s.rest(pad_frame(T_tcp, 0.028, 0.028), T_item)
    assert s.close_slip() == pytest.approx((0.0, 0.0), abs=1e-12)
    # the item moved 5 mm along the pads' width (TCP y = world x) and turned 0.2 rad
    s.rest(pad_frame(T_tcp, 0.028, 0.028), make_pose(rot_z(0.5), (0.105, 0.0, 0.0)))
    tr, rot = s.close_slip()
    assert rot == pytest.approx(0.2, abs=1e-9)
    assert tr == pytest.approx(0.005, abs=1e-9)  # the anchor sits on the rotation axis
    # lift: everything moved up together -> no lift slip
    up = make_pose(t=(0, 0, 0.15))
    s.rest(pad_frame(T_tcp, 0.028, 0.028), T_item)
    s.lift(up @ pad_frame(T_tcp, 0.028, 0.028), up @ T_item)
    assert s.lift_slip() == pytest.approx((0.0, 0.0), abs=1e-9)


def test_the_shift_explained_by_compliance_is_not_slip():
    F, kl, kr = 50.0, 5000.0, 20000.0
    # left pad sinks 10 mm, right 2.5 mm: the item's centre moves (2.5 - 10) / 2 mm along x
    shift = compliance_shift(F, kl, kr)
    assert shift == pytest.approx((F / kr - F / kl) / 2)
    T_tcp = make_pose(R_DOWN, (0.0, 0.0, 0.05))
    s = SlipTracker()
    s.contact(pad_frame(T_tcp, 0.04, 0.04), np.eye(4))
    ql = 0.04 - F / kl  # each pad face moved in by its sinking
    qr = 0.04 - F / kr
    # the item stays put in the world; the pad frame's origin moved to (qr - ql) / 2 along TCP x
    s.rest(pad_frame(T_tcp, ql, qr), np.eye(4))
    assert s.close_slip(shift)[0] == pytest.approx(0.0, abs=1e-12)
    assert s.close_slip(0.0)[0] == pytest.approx(abs(shift), rel=1e-9)


def test_stability_monitor():
    ok = StabilityMonitor()
    assert ok.check(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    for pos, lin, ang, what in (
        ([[0, 0, np.nan]], None, None, "non-finite"),
        ([[0, 0, SANE_BOX[0][2] - 1]], None, None, "left the workspace"),
        ([[0, 0, 0]], [[0, 0, -20.0]], None, "speed"),
        ([[0, 0, 0]], [[0, 0, 0]], [[500.0, 0, 0]], "spin"),
    ):
        m = StabilityMonitor()
        assert not m.check(np.array(pos, float), lin, ang)
        assert m.unstable and what in m.detail
    m = StabilityMonitor()
    assert not m.check_opening("l_g", -0.036, 0.14)
    assert "l_g" in m.detail


def test_reasons_first_cause_first():
    kw = dict(l_c=0.05, held_at_rest=True, lifted=True, close_slip=(0.0, 0.0), unstable=False)
    assert classify(**kw) == "ok"
    assert classify(**kw | {"unstable": True}) == "sim_unstable"
    assert classify(**kw | {"l_c": None}) == "no_contact"
    assert classify(**kw | {"l_c": None, "approach_blocked": True}) == "unreachable"
    assert classify(**kw | {"approach_blocked": True}) == "ok"  # closed where it stopped
    assert classify(**kw | {"lift_reachable": False}) == "unreachable"
    assert classify(**kw | {"lifted": False}) == "dropped"
    assert classify(**kw | {"lifted": False, "close_slip": (0.01, 0.0)}) == "slipped"
    assert classify(**kw | {"lifted": False, "close_slip": (0.0, 0.5)}) == "slipped"
    assert classify(**kw | {"lifted": False, "held_at_rest": False}) == "slipped"
    assert classify(**kw | {"lifted": False, "closure_unexplained": True}) == "slipped"
    assert classify(**kw | {"closure_unexplained": True}) == "ok"  # lifted and held wins


def test_closing_on_nothing_is_slipped_not_dropped():
    """Review 38 D2: the pads first touched the carton's top face 60.8 mm apart and closed to
    0 (nothing between them), still touching the top at rest (held_at_rest). Nothing was held:
    the reason is slipped, not dropped (which counts in drop_rate)."""

    def outcome(l_c, l_g):
        m = _report(l_c, l_g, predicted_closure_m=0.0115)
        return grasp_outcome(
            m, 62.5, StabilityMonitor(), _tracker(), lifted=None, lift_reachable=True, names=["a"]
        )

    o = outcome(0.0608, 0.0)
    assert o.reason == "slipped" and not o.dropped
    assert o.slipped_closing and o.deformation_rate is None
    # closed by 40 mm where 11.5 explains it (> 1.5 x 11.5 + 1 mm): slipped too
    o = outcome(0.07, 0.03)
    assert o.reason == "slipped" and not o.dropped
    # the closure the compliance explains, then lost during the lift: dropped
    o = outcome(0.07, 0.0585)
    assert o.reason == "dropped" and o.dropped and not o.slipped_closing
    assert o.deformation_rate == pytest.approx(100 * 0.0115 / 0.07)


def _report(l_c, l_g, **kw):
    return {"l_c": l_c, "l_g": l_g, "item": 0, "held_at_rest": True, **kw}


def _tracker(shift_y: float = 0.0) -> SlipTracker:
    s = SlipTracker()
    T_pad = make_pose(R_DOWN, (0.0, 0.0, 0.05))
    s.contact(T_pad, np.eye(4))
    s.rest(T_pad, make_pose(t=(shift_y, 0, 0)))
    s.lift(T_pad, make_pose(t=(shift_y, 0, 0)))
    return s


def test_grasp_outcome_never_reports_impossible_openings():
    # the MuJoCo case of the issue: l_g = -36 mm -> unstable, no openings reported
    o = grasp_outcome(
        _report(0.05, -0.036),
        62.5,
        StabilityMonitor(),
        _tracker(),
        lifted=None,
        lift_reachable=True,
        names=["a"],
    )
    assert o.reason == "sim_unstable" and o.l_c is None and o.deformation_rate is None
    # l_g > l_c ("deformation rate 159 %" / negative) -> unstable
    o = grasp_outcome(
        _report(0.05, 0.06), 62.5, StabilityMonitor(), _tracker(), lifted=0, lift_reachable=True,
        names=["a"],
    )  # fmt: skip
    assert o.reason == "sim_unstable" and not o.success
    # a clean grasp: eq 15 reported
    o = grasp_outcome(
        _report(0.05, 0.045), 62.5, StabilityMonitor(), _tracker(), lifted=0, lift_reachable=True,
        names=["a"],
    )  # fmt: skip
    assert o.success and o.deformation_rate == pytest.approx(10.0)
    assert o.item_name == "a"
    # slid 1 cm along the pads while closing and still lifted: success, but no deformation rate
    o = grasp_outcome(
        _report(0.05, 0.03), 62.5, StabilityMonitor(), _tracker(0.01), lifted=0,
        lift_reachable=True, names=["a"],
    )  # fmt: skip
    assert o.success and o.slipped and o.deformation_rate is None
    assert o.slip_close == pytest.approx(0.01, abs=1e-9)
    assert isinstance(o, GraspOutcome)
