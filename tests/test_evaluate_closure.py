"""Review 36: the absolute closure l_c - l_g (mm) beside eq 15, the paired per-episode
difference of failed attempts in clutter, and the oracle label in every summary.md table;
references are hand counts and a plain paired resampling written here."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp.evaluation._summary import (
    console_tables,
    mark_oracles,
    summarise,
    summary_csv,
    summary_markdown,
)


def _rec(scene, scorer, l_c, l_g, *, slipped=False, est="e", ok=True):
    dr = None if slipped else (l_c - l_g) / l_c * 100.0
    return {
        "scene": scene, "scorer": scorer, "estimator": est, "item": "box",
        "deformation_rate_pct": dr, "mean_of_stiffness": 0.5, "success": ok and not slipped,
        "reason": "slipped" if slipped else ("ok" if ok else "dropped"), "slipped": slipped,
        "dropped": False, "l_c_mm": l_c, "l_g_mm": l_g,
    }  # fmt: skip


def _plain_paired(a, b, *, seed, resamples):
    """The paired mean difference resampled one scene list at a time; 2.5 / 97.5 %."""
    rng = np.random.default_rng(seed)
    n = len(a)
    stats = []
    for _ in range(resamples):
        pick = rng.integers(0, n, size=n)
        stats.append(sum(a[k] - b[k] for k in pick) / n)
    return tuple(float(x) for x in np.percentile(stats, [2.5, 97.5]))


def test_closure_is_eq15s_numerator_over_the_same_slip_free_records():
    """b grasps twice as wide as a and squeezes about as far: eq 15 halves, the closure in mm
    does not. A slipped record (it has l_c and l_g) counts for neither."""
    # (l_c, l_g) per scene; scene 3: b slipped while closing
    a = [(40.0, 36.0), (50.0, 45.0), (30.0, 27.0), (44.0, 40.0), (60.0, 54.0)]
    b = [(80.0, 76.2), (100.0, 94.8), (60.0, 57.05), (88.0, 84.0), (120.0, 114.3)]
    recs = [_rec(k, "a", *x) for k, x in enumerate(a)]
    recs += [_rec(k, "b", *x, slipped=(k == 3)) for k, x in enumerate(b)]
    s = summarise(
        recs, [], scenes=list(range(5)), scorers=["a", "b"], estimators=["e"], items=[],
        mode="single", seed=3, resamples=500,
    )  # fmt: skip
    ca, cb = s["configs"]
    assert ca["overall"]["closure_mm"]["value"] == pytest.approx((4 + 5 + 3 + 4 + 6) / 5)
    assert ca["overall"]["closure_mm"]["n"] == 5
    closure_b = [3.8, 5.2, 2.95, 5.7]  # scenes 0, 1, 2, 4
    assert cb["overall"]["closure_mm"]["value"] == pytest.approx(np.mean(closure_b))
    assert cb["overall"]["closure_mm"]["n"] == 4
    assert cb["overall"]["deformation_rate_pct"]["n"] == 4  # the same records as eq 15
    d = cb["vs_first"]["difference"]["closure_mm"]
    da, db = [4.0, 5.0, 3.0, 6.0], closure_b
    assert d["n"] == 4 and d["value"] == pytest.approx(np.mean(db) - np.mean(da))
    assert (d["lo"], d["hi"]) == pytest.approx(_plain_paired(db, da, seed=3, resamples=500))
    # eq 15: b is about half of a, so its paired difference is clearly negative
    assert cb["vs_first"]["difference"]["deformation_rate_pct"]["hi"] < -3.0
    # win / tie / loss with a 0.1 mm tie: 3.8 v 4 win, 5.2 v 5 loss, 2.95 v 3 tie, 5.7 v 6 win
    assert cb["vs_first"]["closure_mm"] == {"win": 2, "tie": 1, "loss": 1}
    md = summary_markdown(s)
    assert "closure mm" in md and "## Per item: closure mm" in md
    assert f"{d['value']:+.2f} [{d['lo']:+.2f}, {d['hi']:+.2f}] (n 4)" in md
    rows = [r.split(",") for r in summary_csv(s).splitlines()]
    row = next(r for r in rows if r[:4] == ["b", "e", "all", "closure_mm"])
    assert float(row[4]) == pytest.approx(np.mean(closure_b)) and row[7] == "4"
    overall, paired = console_tables(s)  # the console: in the paired table only (width)
    assert "closure mm" not in [c.header for c in overall.columns]
    assert "closure mm" in [c.header for c in paired.columns]


def _episode(scene, scorer, failed, est="e"):
    return {
        "scene": scene, "scorer": scorer, "estimator": est, "attempts": failed + 1,
        "initial": ["box", "bottle"], "failed_attempts": failed, "picked": ["box"],
        "left": ["bottle"], "fell_out": [], "reached_cap": True,
    }  # fmt: skip


def test_failed_attempts_in_clutter_are_paired_per_episode():
    """Review 36 D4: the episodes of a scene start from the same bin, so the failed attempts
    are compared episode by episode, with a paired interval and win / tie / loss (fewer wins);
    an estimator is compared with the first scorer under the same estimator."""
    fa = [10, 14, 20, 8, 16, 12]
    fb = [9, 13, 20, 6, 15, 13]
    eps = [_episode(k, "a", f) for k, f in enumerate(fa)]
    eps += [_episode(k, "b", f) for k, f in enumerate(fb)]
    eps += [_episode(k, "a", 0, est="x") for k in range(6)]  # another estimator: not paired
    eps += [_episode(k, "b", 1, est="x") for k in range(6)]
    recs = [_rec(k, sc, 40.0, 36.0, est=e) for k in range(6) for sc in "ab" for e in "ex"]
    s = summarise(
        recs, eps, scenes=list(range(6)), scorers=["a", "b"], estimators=["e", "x"], items=[],
        mode="clutter", seed=2, resamples=400,
    )  # fmt: skip
    b = next(c for c in s["configs"] if c["scorer"] == "b" and c["estimator"] == "e")
    d = b["vs_first"]["difference"]["failed_attempts"]
    assert d["n"] == 6 and d["value"] == pytest.approx((sum(fb) - sum(fa)) / 6)
    assert (d["lo"], d["hi"]) == pytest.approx(_plain_paired(fb, fa, seed=2, resamples=400))
    assert b["vs_first"]["failed_attempts"] == {"win": 4, "tie": 1, "loss": 1}
    bx = next(c for c in s["configs"] if c["scorer"] == "b" and c["estimator"] == "x")
    assert bx["vs_first"]["difference"]["failed_attempts"]["value"] == pytest.approx(1.0)
    md = summary_markdown(s)
    paired = md[md.index("## Paired difference") :]
    assert "failed attempts" in paired
    assert f"{d['value']:+.2f} [{d['lo']:+.2f}, {d['hi']:+.2f}] (n 6)" in paired
    # single mode has no episodes and no such column
    single = summarise(
        recs, [], scenes=list(range(6)), scorers=["a", "b"], estimators=["e", "x"], items=[],
        mode="single", seed=2, resamples=50,
    )  # fmt: skip
    assert "failed_attempts" not in single["configs"][1]["vs_first"]["difference"]
    assert "failed attempts" not in summary_markdown(single)


def test_every_summary_table_labels_the_oracle_rows():
    """Review 36 D5: "(oracle)" in the clutter-episodes, per-item and paired tables too, not
    only in the overall one."""
    eps = [_episode(k, sc, 3) for k in range(3) for sc in "ab"]
    recs = [_rec(k, sc, 40.0, 36.0) for k in range(3) for sc in "ab"]
    s = summarise(
        recs, eps, scenes=[0, 1, 2], scorers=["a", "b"], estimators=["e"], items=[],
        mode="clutter", seed=0, resamples=50,
    )  # fmt: skip
    s["stages"] = {"estimators": [{"label": "e", "oracle": True}], "scorers": []}
    mark_oracles(s)
    md = summary_markdown(s)
    tables = md.split("\n## ")[1:]
    assert len(tables) >= 6  # overall, clutter episodes, 4 per item, 2 paired
    for t in tables:
        rows = [r for r in t.splitlines() if r.startswith("| ")]
        if t.startswith("Per item"):  # one column per config, named in the header
            assert "| a/e (oracle) | b/e (oracle) |" in rows[0], t
        else:  # one row per config, after the header
            assert rows[1:] and all("| e (oracle) |" in r for r in rows[1:]), t
    assert "| e |" not in md
