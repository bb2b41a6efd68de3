"""The bootstrap intervals of the evaluation summary against a plain NumPy resampling written
here, and against the normal approximation."""

from __future__ import annotations

import numpy as np

from gentlegrasp.evaluation import (
    bootstrap_indices,
    bootstrap_paired_difference,
    bootstrap_ratio,
    summarise,
)


def _plain_bootstrap(num, den, *, seed, resamples):
    """Resample scenes one resample at a time; pooled ratio; 2.5 / 97.5 percentiles."""
    rng = np.random.default_rng(seed)
    n = len(num)
    stats = []
    for _ in range(resamples):
        pick = rng.integers(0, n, size=n)
        s_num = sum(num[k] for k in pick)
        s_den = sum(den[k] for k in pick)
        if s_den > 0:
            stats.append(s_num / s_den)
    stats = np.sort(np.array(stats))
    return float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5))


def test_mean_interval_matches_a_plain_resampling():
    x = np.random.default_rng(1).normal(5.0, 2.0, size=23)
    one = np.ones_like(x)
    v, lo, hi = bootstrap_ratio(x, one, bootstrap_indices(23, resamples=500, seed=7))
    assert v == np.mean(x)
    ref = _plain_bootstrap(x, one, seed=7, resamples=500)
    assert np.allclose((lo, hi), ref, rtol=0, atol=1e-12)


def test_pooled_ratio_with_empty_scenes_matches_a_plain_resampling():
    rng = np.random.default_rng(2)
    den = rng.integers(0, 4, size=15).astype(float)  # some scenes contribute nothing
    num = np.array([rng.uniform(0, 50, size=int(d)).sum() for d in den])
    v, lo, hi = bootstrap_ratio(num, den, bootstrap_indices(15, resamples=300, seed=0))
    assert np.isclose(v, num.sum() / den.sum())
    assert np.allclose((lo, hi), _plain_bootstrap(num, den, seed=0, resamples=300), atol=1e-12)


def test_paired_difference_matches_a_plain_paired_resampling():
    """The same scenes are drawn for both configurations in every resample (paired), so a
    shared per-scene offset cancels: the interval is much narrower than unpaired. A scene
    where one side has no value is left out of both sides, and the resamples draw from the
    remaining scenes only."""
    rng = np.random.default_rng(4)
    n = 20
    scene_effect = rng.normal(0, 10, size=n)  # hard and easy scenes, the same for both
    a = scene_effect + 1.0 + rng.normal(0, 0.5, size=n)
    b = scene_effect + rng.normal(0, 0.5, size=n)
    da, db = np.ones(n), np.ones(n)
    db[3] = 0.0  # a scene where the reference has no value
    b[3] = 0.0
    v, lo, hi, m = bootstrap_paired_difference(a, da, b, db, resamples=400, seed=5)
    keep = [k for k in range(n) if k != 3]
    assert m == n - 1
    assert np.isclose(v, np.mean([a[k] - b[k] for k in keep]))
    rng = np.random.default_rng(5)
    stats = []
    for _ in range(400):
        pick = [keep[j] for j in rng.integers(0, n - 1, size=n - 1)]
        stats.append(sum(a[k] for k in pick) / len(pick) - sum(b[k] for k in pick) / len(pick))
    assert np.allclose((lo, hi), np.percentile(stats, [2.5, 97.5]), atol=1e-12)
    assert lo > 0  # paired: the +1 shift is resolved despite the +-10 scene spread
    assert hi - lo < 2.0


def test_paired_difference_needs_two_scenes_for_an_interval():
    one = np.ones(3)
    assert bootstrap_paired_difference(
        np.array([0.9, 0, 0]), np.array([1.0, 0, 0]), one * 0.5, one, seed=0
    ) == (0.4, None, None, 1)
    assert bootstrap_paired_difference(one, np.zeros(3), one, one, seed=0) == (None, None, None, 0)


def test_interval_agrees_with_the_normal_approximation():
    x = np.random.default_rng(3).exponential(1.0, size=400)
    v, lo, hi = bootstrap_ratio(x, np.ones_like(x), bootstrap_indices(400, seed=1))
    half = 1.96 * x.std(ddof=1) / np.sqrt(len(x))
    assert abs((hi - lo) / 2 - half) < 0.1 * half
    assert lo < v < hi


def test_no_data_gives_no_interval():
    assert bootstrap_ratio(np.zeros(3), np.zeros(3), bootstrap_indices(3, seed=0)) == (
        None,
        None,
        None,
    )


def _rec(scene, scorer, dr, ms, ok, slipped=False):
    return {
        "scene": scene,
        "scorer": scorer,
        "estimator": "e",
        "item": f"item{scene % 2}",
        "deformation_rate_pct": dr,
        "mean_of_stiffness": ms,
        "success": ok,
        "reason": "ok" if ok else ("slipped" if slipped else "dropped"),
        "slipped": slipped,
        "dropped": False,
        "l_c_mm": 40.0 if dr is not None or slipped else None,
    }


def test_summary_statistics_are_paired_and_match_hand_counts():
    recs = [
        _rec(0, "a", 10.0, 0.5, True),
        _rec(0, "b", 5.0, 0.7, True),
        _rec(1, "a", None, 0.6, False, slipped=True),
        _rec(1, "b", 20.0, 0.6, False),
        _rec(2, "a", 30.0, 0.9, True),
        _rec(2, "b", 30.0, 0.2, True),
    ]
    s = summarise(
        recs, [], scenes=[0, 1, 2], scorers=["a", "b"], estimators=["e"], items=[],
        mode="single", seed=5, resamples=400,
    )  # fmt: skip
    a, b = s["configs"]
    # deformation only on non-slipping contacts: a has scenes 0 and 2
    assert a["overall"]["deformation_rate_pct"]["value"] == 20.0
    assert a["overall"]["deformation_rate_pct"]["n"] == 2
    assert a["overall"]["slip_rate"]["value"] == 1 / 3
    assert np.isclose(b["overall"]["success_rate"]["value"], 2 / 3)
    num = np.array([10.0, 0.0, 30.0])
    den = np.array([1.0, 0.0, 1.0])
    lo, hi = _plain_bootstrap(num, den, seed=5, resamples=400)
    assert np.isclose(a["overall"]["deformation_rate_pct"]["lo"], lo)
    assert np.isclose(a["overall"]["deformation_rate_pct"]["hi"], hi)
    # b vs a per scene: stiffness 0.7>0.5 win, 0.6=0.6 tie, 0.2<0.9 loss;
    # deformation (lower wins) 5<10 win, scene 1 undefined for a, 30=30 tie
    assert b["vs_first"]["mean_of_stiffness"] == {"win": 1, "tie": 1, "loss": 1}
    assert b["vs_first"]["deformation_rate_pct"] == {"win": 1, "tie": 1, "loss": 0}
    assert set(b["per_item"]) == {"item0", "item1"}
    assert b["per_item"]["item1"]["deformation_rate_pct"]["value"] == 20.0


def test_fewer_than_two_scenes_give_no_interval_in_any_output(tmp_path):
    """Review 17 D7: a statistic that one scene defines got "1.0000 [1.0000, 1.0000] (n 1)" in
    the tables, summary.csv, summary.json and figure8.png's whiskers, while the paired table
    said "no interval". The same rule everywhere now: an interval needs 2 scenes with data
    (however many attempts the one scene holds: a clutter episode)."""
    from gentlegrasp.evaluation import summary_markdown
    from gentlegrasp.evaluation._figures import figure8
    from gentlegrasp.evaluation._summary import summary_csv

    one_scene = np.array([0.0, 3.0, 0.0, 0.0]), np.array([0.0, 4.0, 0.0, 0.0])
    assert bootstrap_ratio(*one_scene, bootstrap_indices(4, seed=0)) == (0.75, None, None)
    two = bootstrap_ratio(
        np.array([0.0, 3.0, 1.0]), np.array([0.0, 4.0, 1.0]), bootstrap_indices(3, seed=0)
    )
    assert two[1] < two[2]  # two scenes: an interval
    # four scenes; "a" holds its grasp in scene 2 only, deforms in scene 2 only; "b" in all
    recs = [_rec(s, "a", 10.0 if s == 2 else None, 0.4 + 0.1 * s, s == 2) for s in range(4)]
    recs += [_rec(s, "b", 5.0 + s, 0.7, True) for s in range(4)]
    s = summarise(
        recs, [], scenes=[0, 1, 2, 3], scorers=["a", "b"], estimators=["e"], items=[],
        mode="single", seed=0, resamples=200,
    )  # fmt: skip
    a, b = s["configs"]
    for e in (
        a["overall"]["mean_of_stiffness_held"],
        a["overall"]["deformation_rate_pct"],
        a["per_item"]["item0"]["deformation_rate_pct"],
    ):
        assert e["value"] is not None and (e["lo"], e["hi"]) == (None, None), e
    assert a["overall"]["mean_of_stiffness"]["lo"] is not None  # 4 scenes: an interval
    # per item, two scenes each: b has intervals, a's item0 deformation (scene 2) has none
    assert b["per_item"]["item0"]["deformation_rate_pct"]["lo"] is not None
    md = summary_markdown(s)
    assert "0.6000, no interval (n 1)" in md and "10.00, no interval (n 1)" in md
    assert "[0.6000, 0.6000]" not in md and "[10.00, 10.00]" not in md
    rows = [r.split(",") for r in summary_csv(s).splitlines()]
    held = [r for r in rows if r[:4] == ["a", "e", "all", "mean_of_stiffness_held"]]
    assert len(held) == 1 and np.isclose(float(held[0][4]), 0.6) and held[0][5:] == ["", "", "1"]
    figure8(s, tmp_path / "f8.png")  # no whisker there (it raised a TypeError on None)
    assert (tmp_path / "f8.png").stat().st_size > 1000


def _attempt(scene, reason, *, scorer="a", item="item0", ms=0.5, slipped=False, dropped=False):
    """A record as `attempt_record` writes it: an executed grasp with two-pad contact
    (`l_c_mm` set) unless `reason` is `no_contact` (the pads closed on nothing: no l_c) or
    `no_grasp` (the scorer returned none: nothing executed, no item)."""
    contact = reason not in ("no_contact", "no_grasp")
    return {
        "scene": scene,
        "scorer": scorer,
        "estimator": "e",
        "item": None if reason == "no_grasp" else item,
        "deformation_rate_pct": 5.0 if contact and not slipped else None,
        "mean_of_stiffness": None if reason == "no_grasp" else ms,
        "success": reason == "ok",
        "reason": reason,
        "slipped": slipped,
        "dropped": dropped,
        "l_c_mm": 40.0 if contact else None,
    }


def test_slip_and_drop_rates_are_over_the_two_pad_contact_attempts():
    """Review 21 D3: docs/evaluation.md gives the slip and drop rates over "attempts with
    two-pad contact"; a grasp that never touched the item (no_contact) or was never executed
    (no_grasp) is neither a slip nor a hold. Hand counts: 3 contact attempts (scene 0 held,
    scene 1 slipped while closing, scene 2 slipped in the lift and dropped) among 6 attempts."""
    recs = [
        _attempt(0, "ok"),
        _attempt(0, "no_contact"),
        _attempt(1, "slipped", slipped=True),
        _attempt(1, "no_grasp"),
        _attempt(2, "dropped", slipped=True, dropped=True),
        _attempt(2, "no_contact"),
    ]
    s = summarise(
        recs, [], scenes=[0, 1, 2], scorers=["a"], estimators=["e"], items=[],
        mode="single", seed=3, resamples=300,
    )  # fmt: skip
    (a,) = s["configs"]
    o = a["overall"]
    assert o["attempts"] == 6
    assert (o["slip_rate"]["value"], o["slip_rate"]["n"]) == (2 / 3, 3)  # not 2 / 6
    assert (o["drop_rate"]["value"], o["drop_rate"]["n"]) == (1 / 3, 3)  # not 1 / 6
    assert (o["success_rate"]["value"], o["success_rate"]["n"]) == (1 / 6, 6)  # all attempts
    # the interval resamples the per-scene contact counts: one contact attempt per scene
    for name, num in (("slip_rate", [0.0, 1.0, 1.0]), ("drop_rate", [0.0, 0.0, 1.0])):
        lo, hi = _plain_bootstrap(np.array(num), np.ones(3), seed=3, resamples=300)
        assert np.isclose(o[name]["lo"], lo) and np.isclose(o[name]["hi"], hi), name
    # per item: item0 holds the 5 executed attempts, 3 of them with contact
    it = a["per_item"]["item0"]
    assert (it["slip_rate"]["value"], it["slip_rate"]["n"]) == (2 / 3, 3)
    assert (it["drop_rate"]["value"], it["drop_rate"]["n"]) == (1 / 3, 3)


def test_tie_tolerances_of_the_paired_counts():
    """Review 21 D9: docs/evaluation.md: mean of stiffness ties within 0.001, deformation rate
    within 0.1 (percentage points). Per scene, b against a: scene 0 within the tolerance (tie),
    scene 1 just above it (b better: win), scene 2 just below it (b worse: loss). Every grasp
    held, so the held-grasps mean (same 0.001) counts the same."""
    ms_a, ms_b = [0.5, 0.5, 0.5], [0.5008, 0.5015, 0.4985]
    dr_a, dr_b = [10.0, 10.0, 10.0], [10.08, 9.85, 10.15]  # lower deformation wins
    recs = []
    for s in range(3):
        recs.append(_attempt(s, "ok", ms=ms_a[s]) | {"deformation_rate_pct": dr_a[s]})
        recs.append(_attempt(s, "ok", scorer="b", ms=ms_b[s]) | {"deformation_rate_pct": dr_b[s]})
    s = summarise(
        recs, [], scenes=[0, 1, 2], scorers=["a", "b"], estimators=["e"], items=[],
        mode="single", seed=0, resamples=200,
    )  # fmt: skip
    b = s["configs"][1]["vs_first"]
    for name in ("mean_of_stiffness", "mean_of_stiffness_held", "deformation_rate_pct"):
        assert {k: b[name][k] for k in ("win", "tie", "loss")} == {"win": 1, "tie": 1, "loss": 1}
