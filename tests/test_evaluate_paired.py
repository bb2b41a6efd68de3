"""The comparison against the first scorer is paired: over the scenes (clutter: episodes) where
both configurations define a statistic, with that n, and its interval resamples those scenes.
Hand-computed numbers on made-up attempts, and a scorer that abstains in all but one scene
(review 7, defect 2) end to end. Also the held-grasp mean of stiffness (defect 3)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gentlegrasp.evaluation import summarise


def _rec(scene, scorer, ms, *, ok=False, dr=None, slipped=False, grasp=True, attempt=0):
    """One attempt record with the fields the summary reads."""
    reason = "ok" if ok else ("slipped" if slipped else "dropped")
    if not grasp:
        reason = "no_grasp"
    return {
        "scene": scene,
        "scorer": scorer,
        "estimator": "e",
        "attempt": attempt,
        "item": "box",
        "mean_of_stiffness": ms if grasp else None,
        "deformation_rate_pct": dr,
        "success": ok,
        "reason": reason,
        "slipped": slipped,
        "dropped": reason == "dropped",
        "l_c_mm": 40.0 if (dr is not None or slipped) else None,
    }


# Four scenes; "sel" abstains in scenes 0 and 3 (no_grasp).
#   scene        0             1                 2                  3
#   ref   ms .5 ok dr 10   ms .6 slip       ms .9 ok dr 30     ms .4 ok dr 20
#   sel   no grasp         ms .8 ok dr 5    ms .5 drop dr 12   no grasp
SINGLE = [
    _rec(0, "ref", 0.5, ok=True, dr=10.0),
    _rec(0, "sel", None, grasp=False),
    _rec(1, "ref", 0.6, slipped=True),
    _rec(1, "sel", 0.8, ok=True, dr=5.0),
    _rec(2, "ref", 0.9, ok=True, dr=30.0),
    _rec(2, "sel", 0.5, dr=12.0),
    _rec(3, "ref", 0.4, ok=True, dr=20.0),
    _rec(3, "sel", None, grasp=False),
]


def _summary(records, scenes, mode="single", seed=3, resamples=500):
    return summarise(
        records, [], scenes=scenes, scorers=["ref", "sel"], estimators=["e"], items=[],
        mode=mode, seed=seed, resamples=resamples,
    )  # fmt: skip


def _plain_paired_interval(d_a, n_a, d_b, n_b, *, seed, resamples):
    """Resample the paired scenes one resample at a time (the documented draws:
    default_rng(seed).integers(0, n, size=n) per resample); pooled ratio a minus pooled b."""
    rng = np.random.default_rng(seed)
    n = len(d_a)
    stats = []
    for _ in range(resamples):
        pick = rng.integers(0, n, size=n)
        a = sum(d_a[k] for k in pick) / sum(n_a[k] for k in pick)
        b = sum(d_b[k] for k in pick) / sum(n_b[k] for k in pick)
        stats.append(a - b)
    return tuple(np.percentile(stats, [2.5, 97.5]))


def test_single_mode_differences_are_over_the_scenes_both_define():
    s = _summary(SINGLE, [0, 1, 2, 3])
    ref, sel = s["configs"]
    d = sel["vs_first"]["difference"]
    # stiffness: scenes 1 and 2 only: (0.8 + 0.5)/2 - (0.6 + 0.9)/2 = -0.10
    # (unpaired, the old rule: 0.65 - (0.5 + 0.6 + 0.9 + 0.4)/4 = +0.05)
    assert d["mean_of_stiffness"]["value"] == pytest.approx(-0.10)
    assert d["mean_of_stiffness"]["n"] == 2
    lo, hi = _plain_paired_interval([0.8, 0.5], [1, 1], [0.6, 0.9], [1, 1], seed=3, resamples=500)
    assert (d["mean_of_stiffness"]["lo"], d["mean_of_stiffness"]["hi"]) == pytest.approx((lo, hi))
    assert lo < 0 < hi  # two scenes, a win and a loss: nothing resolved
    # deformation: defined for both only in scene 2: 12 - 30 = -18, one scene, no interval
    # (old rule: (5 + 12)/2 - (10 + 30 + 20)/3 = -11.5 with an interval)
    assert d["deformation_rate_pct"] == {
        "value": pytest.approx(-18.0),
        "lo": None,
        "hi": None,
        "n": 1,
    }
    # held: no scene where both held (scene 1: ref slipped)
    assert d["mean_of_stiffness_held"] == {"value": None, "lo": None, "hi": None, "n": 0}
    # success: every scene (no_grasp = failure): 1/4 - 3/4
    assert d["success_rate"]["value"] == pytest.approx(-0.5) and d["success_rate"]["n"] == 4
    lo, hi = _plain_paired_interval(
        [0, 1, 0, 0], [1, 1, 1, 1], [1, 0, 1, 1], [1, 1, 1, 1], seed=3, resamples=500
    )
    assert (d["success_rate"]["lo"], d["success_rate"]["hi"]) == pytest.approx((lo, hi))
    o = sel["overall"]
    # abstaining is visible: grasps in 2 of 4 scenes; stiffness is over those 2
    assert o["grasp_rate"]["value"] == 0.5 and o["grasp_rate"]["n"] == 4
    assert ref["overall"]["grasp_rate"]["value"] == 1.0
    assert o["mean_of_stiffness"]["n"] == 2
    assert o["mean_of_stiffness"]["value"] == pytest.approx((0.8 + 0.5) / 2)
    # held grasps: sel held only in scene 1; ref in scenes 0, 2, 3
    assert o["mean_of_stiffness_held"]["value"] == pytest.approx(0.8)
    assert o["mean_of_stiffness_held"]["n"] == 1
    assert ref["overall"]["mean_of_stiffness_held"]["value"] == pytest.approx((0.5 + 0.9 + 0.4) / 3)
    assert ref["overall"]["mean_of_stiffness_held"]["n"] == 3
    # no_grasp stays a failure for success: 1 of 4
    assert o["success_rate"]["value"] == 0.25 and o["success_rate"]["n"] == 4

    # win / tie / loss on the same scenes: stiffness 0.8 > 0.6 win, 0.5 < 0.9 loss;
    # deformation (lower wins) 12 < 30 win; success: scene 1 win, 0 / 2 / 3 losses
    v = sel["vs_first"]
    assert v["mean_of_stiffness"] == {"win": 1, "tie": 0, "loss": 1}
    assert v["deformation_rate_pct"] == {"win": 1, "tie": 0, "loss": 0}
    assert v["mean_of_stiffness_held"] == {"win": 0, "tie": 0, "loss": 0}
    assert v["success_rate"] == {"win": 1, "tie": 0, "loss": 3}


def test_a_difference_of_exactly_the_tie_tolerance_is_a_tie():
    """Review 35 D8: ``|a - b| <= TIE_TOL`` (1e-3 for stiffness, 0.1 points for deformation):
    the differences below are exactly the tolerance in floating point (x - 0.0), one past it
    twice the tolerance; the sign of a tie does not matter."""
    records = [  # scene: ref ms / dr, sel ms / dr (all held)
        _rec(0, "ref", 0.0, ok=True, dr=0.0),
        _rec(0, "sel", 0.001, ok=True, dr=0.1),  # +tol, +tol: ties
        _rec(1, "ref", 0.0, ok=True, dr=0.0),
        _rec(1, "sel", 0.002, ok=True, dr=0.2),  # 2 tol: a stiffness win, a deformation loss
        _rec(2, "ref", 0.001, ok=True, dr=0.1),
        _rec(2, "sel", 0.0, ok=True, dr=0.0),  # -tol, -tol: ties
    ]
    _, sel = _summary(records, [0, 1, 2])["configs"]
    v = sel["vs_first"]
    assert v["mean_of_stiffness"] == {"win": 1, "tie": 2, "loss": 0}
    assert v["mean_of_stiffness_held"] == {"win": 1, "tie": 2, "loss": 0}
    assert v["deformation_rate_pct"] == {"win": 0, "tie": 2, "loss": 1}
    assert v["success_rate"] == {"win": 0, "tie": 3, "loss": 0}


def test_clutter_differences_pool_the_attempts_of_the_episodes_both_define():
    # episode (scene) 2: sel never grasps, so it has no stiffness there
    recs = [
        _rec(0, "ref", 0.6),
        _rec(0, "sel", 0.2, attempt=0),
        _rec(0, "sel", 0.4, attempt=1),
        _rec(1, "ref", 0.3, attempt=0),
        _rec(1, "ref", 0.5, attempt=1),
        _rec(1, "ref", 0.7, attempt=2),
        _rec(1, "sel", 0.9),
        _rec(2, "ref", 0.8),
        _rec(2, "sel", None, grasp=False),
    ]
    s = _summary(recs, [0, 1, 2], mode="clutter", seed=1, resamples=300)
    d = s["configs"][1]["vs_first"]["difference"]["mean_of_stiffness"]
    # episodes 0 and 1: (0.2 + 0.4 + 0.9)/3 - (0.6 + 0.3 + 0.5 + 0.7)/4 = 0.5 - 0.525
    assert d["value"] == pytest.approx(-0.025) and d["n"] == 2
    lo, hi = _plain_paired_interval([0.6, 0.9], [2, 1], [0.6, 1.5], [1, 3], seed=1, resamples=300)
    assert (d["lo"], d["hi"]) == pytest.approx((lo, hi))
    # success: every episode; sel 0/4 attempts, ref 0/5 attempts
    assert s["configs"][1]["vs_first"]["difference"]["success_rate"]["n"] == 3


def test_tables_show_n_and_grasp_rate():
    from gentlegrasp.evaluation._summary import console_tables, summary_markdown

    s = _summary(SINGLE, [0, 1, 2, 3])
    md = summary_markdown(s)
    assert "| sel | e | 4 | 50% [" in md  # grasp rate beside the attempts
    assert "| mean of stiffness, all grasps | mean of stiffness, held grasps |" in md
    diff_row = [line for line in md.splitlines() if line.startswith("| sel | e | ref | -0.1000")]
    assert len(diff_row) == 1
    assert "(n 2)" in diff_row[0] and "-18.00, no interval (n 1)" in diff_row[0]
    assert "n/a (n 0)" in diff_row[0]
    import io

    from rich.console import Console

    buf = io.StringIO()
    Console(file=buf, width=160).print(*console_tables(s))
    text = buf.getvalue()
    assert "grasp rate" in text and "held grasps" in text
    assert "n 2: 1 / 0 / 1" in text  # the paired n and win/tie/loss of the stiffness column


def test_a_scorer_that_abstains_gets_no_paired_gain_from_one_scene(tmp_path, capsys):
    """Review 7's selective scorer: the `top` scorer's grasp, but only where the map under it is
    >= 0.9 (here one scene of five: the vitamin bottle). Paired, its one comparable scene is the
    same grasp as the reference's: difference 0 over n = 1, no interval. The old rule compared
    that one scene with the reference's mean over all five (+0.47 [+0.22, +0.55])."""
    from gentlegrasp import GraspCandidate, grasp_pose_cam, hookimpl
    from gentlegrasp.cli import main
    from gentlegrasp.plugins import get_registry

    class Top:
        gate: float | None = None

        def score(self, frame, stiffness, gripper):
            d = np.nan_to_num(frame.depth, nan=np.inf)
            r, c = np.unravel_index(int(np.argmin(d)), d.shape)
            if self.gate is not None and float(stiffness.values[r, c]) < self.gate:
                return []
            z = float(d[r, c]) + 0.02
            T = grasp_pose_cam(c, r, 0.0, z, frame)
            return [
                GraspCandidate(
                    int(r), int(c), 0.0, 0.1, z, 1.0, pose_cam=T, pose_world=frame.T_world_cam @ T
                )
            ]

    class Selective(Top):
        gate = 0.9

    class Plugin:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("top_test", Top)
            register("selective_test", Selective)

    reg = get_registry()
    reg.register_plugin(Plugin(), name="paired-test")
    out = tmp_path / "sel"
    try:
        main([
            "evaluate", "grasps", "--backend", "pybullet", "--scenes", "5", "--size", "96",
            "--scorer", "top_test", "--scorer", "selective_test", "--estimator", "ground_truth",
            "--no-progress", "--out", str(out),
        ])  # fmt: skip
    finally:
        reg.unregister_plugin("paired-test")
    rows = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    sel = {r["scene"]: r for r in rows if r["scorer"] == "selective_test"}
    top = {r["scene"]: r for r in rows if r["scorer"] == "top_test"}
    grasped = [k for k, r in sel.items() if r["reason"] != "no_grasp"]
    assert len(grasped) == 1, "the scenes changed: the test needs one scene above the gate"
    k = grasped[0]
    assert sel[k]["mean_of_stiffness"] == top[k]["mean_of_stiffness"]  # the same grasp
    # what the unpaired rule compared: that one scene against the reference's 5-scene mean
    unpaired = sel[k]["mean_of_stiffness"] - np.mean([r["mean_of_stiffness"] for r in top.values()])
    assert unpaired > 0.2

    summary = json.loads((out / "summary.json").read_text())
    c = summary["configs"][1]
    for name in ("mean_of_stiffness", "deformation_rate_pct", "mean_of_stiffness_held"):
        d = c["vs_first"]["difference"][name]
        assert d["n"] <= 1
        assert d["value"] in (None, pytest.approx(0.0))
        assert d["lo"] is None and d["hi"] is None  # nothing significant from one scene
    assert c["overall"]["grasp_rate"]["value"] == pytest.approx(1 / 5)
    md = (out / "summary.md").read_text()
    assert "+0.0000, no interval (n 1)" in md
    assert "| selective_test | ground_truth (oracle) | 5 | 20% [" in md
    printed = capsys.readouterr().out
    assert "grasp rate" in printed and "n 1: 0 / 1 / 0" in printed


def test_a_backend_error_gets_no_grasp_or_stiffness_credit(fake_frame):
    """Review 17 D8: an attempt whose backend.execute raised (nothing executed) counted in the
    grasp rate and in "mean of stiffness, all grasps" with the unexecuted grasp's value. It is
    a failed attempt with no grasp: also for the records of older runs, which carry a value."""
    from gentlegrasp.evaluation import attempt_record
    from gentlegrasp.types import GripperSpec, ItemPose, SceneState

    def err(scene, scorer, ms):  # as older runs wrote it: the grasp's value kept
        return {**_rec(scene, scorer, ms), "reason": "backend_error", "dropped": False}

    recs = [_rec(0, "ref", 0.5, ok=True, dr=10.0), err(0, "sel", 0.9)]
    recs += [_rec(1, "ref", 0.6, ok=True, dr=20.0), _rec(1, "sel", 0.3, ok=True, dr=5.0)]
    ref, sel = _summary(recs, [0, 1])["configs"]
    o = sel["overall"]
    assert o["backend_errors"] == 1 and o["attempts"] == 2
    assert o["grasp_rate"]["value"] == 0.5 and o["grasp_rate"]["n"] == 2
    assert o["mean_of_stiffness"]["value"] == pytest.approx(0.3)  # not (0.9 + 0.3) / 2
    assert o["mean_of_stiffness"]["n"] == 1 and o["success_rate"]["value"] == 0.5
    d = sel["vs_first"]["difference"]["mean_of_stiffness"]
    assert (d["value"], d["n"]) == (pytest.approx(0.3 - 0.6), 1)  # paired on scene 1 only
    assert sel["vs_first"]["mean_of_stiffness"] == {"win": 0, "tie": 0, "loss": 1}
    assert sel["vs_first"]["success_rate"] == {"win": 0, "tie": 1, "loss": 1}
    # a new record: the grasp asked for is kept, no eqs 13-14 value
    from gentlegrasp.types import GraspCandidate

    state = SceneState(mode="table", items=(ItemPose("fake_box", np.eye(4)),), seed=0)
    c = GraspCandidate(24, 20, 0.0, 0.05, 0.45, 1.0)
    ok = attempt_record(c, None, fake_frame, state, GripperSpec())
    assert ok["mean_of_stiffness"] is not None  # the same grasp, no error: measured
    rec = attempt_record(c, None, fake_frame, state, GripperSpec(), "RuntimeError: motor fault")
    assert rec["reason"] == "backend_error" and rec["grasp"]["row"] == 24
    assert rec["mean_of_stiffness"] is None
