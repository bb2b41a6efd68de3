"""`gentlegrasp demo` end to end on one item with the oracle estimator (fast, no checkpoint)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _cli_helpers import RUN_PIPELINE_YAML

from gentlegrasp import GripperSpec
from gentlegrasp.demo import run_demo
from gentlegrasp.errors import ConfigError, UserError
from gentlegrasp.io import read_png
from gentlegrasp.plugins import Registry
from gentlegrasp.types import SceneSpec

#: the vitamin jar's stiffness scores in the catalog (world/catalog.py, "Bottle 3"): body wall
#: 0.70; shoulder 0.80, bottom 0.86, neck 0.90 and cap 0.95 are harder
WALL, SHOULDER = 0.70, 0.80


def _rect_mean(g: dict, S: np.ndarray, ppm: float, fw: float) -> float:
    """Eqs 13-14 by loops over the pixels whose centres lie in the rectangle between the open
    fingers of the saved grasp ``g`` (demo.json's ``grasp``)."""
    ca, sa = math.cos(g["angle_rad"]), math.sin(g["angle_rad"])
    total, R = 0.0, 0
    for r in range(S.shape[0]):
        for q in range(S.shape[1]):
            a = (q - g["col"]) * ca + (r - g["row"]) * sa
            b = -(q - g["col"]) * sa + (r - g["row"]) * ca
            if abs(a) <= g["opening_m"] * ppm / 2 + 1e-9 and abs(b) <= fw * ppm / 2 + 1e-9:
                total += float(S[r, q])
                R += S[r, q] > 0
    return total / R if R else 0.0


def test_demo_writes_table_numbers_and_figure(tmp_path):
    cfg = tmp_path / "demo.yaml"
    cfg.write_text(RUN_PIPELINE_YAML)
    lines: list[str] = []
    res = run_demo(out=tmp_path / "out", config=cfg, items=["vitamin_bottle"], echo=lines.append)
    assert set(res["summary"]) == {"ours", "fge"}
    row = res["items"][0]
    # the ground truth of the same scene, rendered again (the demo does not store it)
    reg = Registry().load()
    be = reg.create("backends", "pybullet", {})
    try:
        be.reset(SceneSpec(mode="table", items=("vitamin_bottle",), seed=row["seed"]))
        frame = reg.create("sensors", "sr305", {"width": 96, "height": 96}).capture(be)
    finally:
        be.close()
    S_gt = frame.stiffness_gt
    assert S_gt[frame.segmentation > 0].min() >= WALL - 1e-6  # the catalog's softest part
    fw = GripperSpec().finger_width
    got = {}
    for label in ("ours", "fge"):
        r = row["scorers"][label]
        g = r["grasp"]
        got[label] = _rect_mean(g, S_gt, frame.intrinsics.fx / g["depth_m"], fw)
        assert r["mean_of_stiffness"] == pytest.approx(got[label], abs=1e-6), label
        o = r["outcome"]
        assert o["force_n"] == 62.5
        if o["l_c_m"] is None or o["slipped_closing"] or o["reason"] == "sim_unstable":
            assert o["deformation_rate_pct"] is None  # slip is never reported as deformation
        else:
            assert o["deformation_rate_pct"] == pytest.approx(
                (o["l_c_m"] - o["l_g_m"]) / o["l_c_m"] * 100, rel=1e-9
            )  # eq 15
    # with the oracle map the re-ranked grasp is on the jar's hard end (shoulder, neck, cap:
    # >= 0.80), not on its 0.70 wall; it is one of the pool's grasps, re-scored
    assert got["ours"] >= SHOULDER, got
    assert "pool_rank" in row["scorers"]["ours"]["grasp"]["info"]
    saved = json.loads((tmp_path / "out" / "demo.json").read_text())
    assert saved["summary"] == res["summary"]
    assert saved["oracle"] == ["estimator"]  # ground_truth: handed the truth, and says so
    fig = read_png(tmp_path / "out" / "figure6.png")
    assert fig.ndim == 3 and fig.shape[0] > 3 * 96  # three rows: grasps, estimate, ground truth
    assert "vitamin_bottle" in lines[0]


def test_demo_rejects_bad_input(tmp_path):
    cfg = tmp_path / "demo.yaml"
    cfg.write_text(RUN_PIPELINE_YAML.replace("fge: {type: fge", "fge: {type: fgee"))
    with pytest.raises(
        ConfigError, match=r"compare.fge.type: unknown grasp scorer 'fgee'; did you mean 'fge'"
    ):
        run_demo(out=tmp_path / "o", config=cfg)
    cfg.write_text(RUN_PIPELINE_YAML)
    with pytest.raises((ValueError, UserError), match="vitamin_botle"):
        run_demo(out=tmp_path / "o", config=cfg, items=["vitamin_botle"])


def test_the_per_item_line_says_why_a_grasp_has_no_deformation_rate():
    """Review 22: a successful grasp that slipped while closing printed "paper 0.4377 (n/a %)".
    The line now says what is missing and why (GraspOutcome.deformation_rate's three cases)."""
    from gentlegrasp.demo import _echo_row

    def outcome(**kw):
        return {"success": True, "reason": "ok", "slipped_closing": False, **kw}

    row = {
        "item": "snack_box",
        "scorers": {
            "ours": {"mean_of_stiffness": 0.5, "outcome": outcome(deformation_rate_pct=3.14)},
            "paper": {
                "mean_of_stiffness": 0.4377,
                "outcome": outcome(deformation_rate_pct=None, slipped_closing=True),
            },
            "fge": {
                "mean_of_stiffness": 0.25,
                "outcome": outcome(success=False, reason="no_contact", deformation_rate_pct=None),
            },
            "wobbly": {
                "mean_of_stiffness": None,
                "outcome": outcome(success=False, reason="sim_unstable", deformation_rate_pct=None),
            },
            "plain": {"mean_of_stiffness": 0.3},
        },
    }
    lines: list[str] = []
    _echo_row(lines.append, row)
    assert lines == [
        "       snack_box  mean of stiffness (deformation): ours 0.5000 (3.1 %)   "
        "paper 0.4377 (no deformation rate: slipped while closing)   "
        "fge 0.2500 (no deformation rate: no two-pad contact, failed)   "
        "wobbly n/a (no deformation rate: unstable simulation, failed)   plain 0.3000"
    ]
