"""The numbers of the viewer's panel (review 8, defects 1, 3, 4 and 9): the mean of stiffness
of the selected grasp, each value labelled with its map and mask and, where the output recorded
it, the recorded value; clutter attempts after the first; the evaluation's force and estimator
note; why a candidate has no outcome. The expected numbers come from the outputs' own JSON (or
from the data the test wrote), not from the viewer's code."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from _cli_helpers import RUN_PIPELINE_YAML

from gentlegrasp._viewer.synthetic import ITEMS, write_synthetic_run
from gentlegrasp.viewer import serve


@pytest.fixture
def served():
    servers = []

    def make(folder):
        s = serve(folder, port=0, block=False)
        servers.append(s)
        return s.gentlegrasp["view"]

    yield make
    for s in servers:
        s.stop()


def _value(text: str, label: str) -> tuple[float, str]:
    """(number, the parenthesised source after it) of panel line ``**LABEL** NUMBER (...)``."""
    m = re.search(re.escape(f"**{label}**") + r" ([0-9.]+) \(([^)]*)\)", text)
    assert m, f"no {label!r} line in:\n{text}"
    return float(m.group(1)), m.group(2)


EST = "mean of stiffness, estimated map"
TRUE = "mean of stiffness, true map"


def test_run_panel_shows_the_scorers_value_and_masks_the_background(tmp_path, served):
    """An estimated map above 0 off the items (as pix2stiffness's is): the scorer's own value
    is shown as recorded, and the value computed here counts the items only (the old panel
    averaged in the background under the grasp region: a lower, wrong number)."""
    run = write_synthetic_run(tmp_path / "run", width=160, height=120, n=3)
    with np.load(run / "frame.npz") as z:
        a = {k: z[k] for k in z.files}
    on = a["segmentation"] > 0
    a["stiffness"] = np.where(on, 0.5, 0.05).astype(np.float32)  # 0.05 on the background
    np.savez_compressed(run / "frame.npz", **a)
    res = json.loads((run / "result.json").read_text())
    res["candidates"][0]["info"] = {"mean_stiffness": 0.5123, "graspability": 0.75}
    (run / "result.json").write_text(json.dumps(res))
    v = served(run)
    text = v.info.content
    want = res["candidates"][0]["info"]["mean_stiffness"]
    assert _value(text, EST) == (pytest.approx(want), _value(text, EST)[1])
    assert "recorded by the scorer" in _value(text, EST)[1]
    assert "mean_stiffness" not in text  # not again, unlabelled, among the scorer's info
    assert "graspability 0.75" in text
    # the true map is 0 off the items: its mean over the item under candidate 0
    assert _value(text, TRUE)[0] == pytest.approx(ITEMS[0][5], abs=1e-4)
    assert "computed here" in _value(text, TRUE)[1]
    # candidate 1 records nothing: computed here on the item pixels (segmentation) only
    v.rank.value = 1
    est, how = _value(v.info.content, EST)
    assert est == pytest.approx(0.5, abs=1e-4) and how == "computed here, I_t = the segmentation"
    assert _value(v.info.content, TRUE)[0] == pytest.approx(ITEMS[1][5], abs=1e-4)


def test_demo_panel_shows_the_values_demo_json_recorded(tmp_path, served):
    from gentlegrasp.demo import run_demo

    cfg = tmp_path / "demo.yaml"
    cfg.write_text(RUN_PIPELINE_YAML)
    out = tmp_path / "out"
    run_demo(out=out, config=cfg, items=["vitamin_bottle"], echo=lambda _s: None)
    doc = json.loads((out / "demo.json").read_text())
    v = served(out)
    v.scorer_dd.value = "ours"
    rec = doc["items"][0]["scorers"]["ours"]
    want = rec["mean_of_stiffness"]
    got, src = _value(v.info.content, TRUE)
    assert got == pytest.approx(want, abs=5e-5) and src == "recorded in demo.json"
    res = json.loads((out / "scenes" / "vitamin_bottle-p0" / "ours" / "result.json").read_text())
    got, src = _value(v.info.content, EST)
    assert got == pytest.approx(res["candidates"][0]["info"]["mean_stiffness"], abs=5e-5)
    assert "recorded by the scorer" in src
    if len(res["candidates"]) > 1:  # demo.json records rank 0 only: rank 1 is computed
        v.rank.value = 1
        assert "computed here" in _value(v.info.content, TRUE)[1]


def _clutter_evaluation(root, est_names=("pix2stiffness",)):
    """An evaluation folder in clutter mode: one scorer's four attempts on scene 0 (two items,
    the first picked at attempt 0, one attempt without a grasp), the first capture kept."""
    sd = root / "scenes"
    sd.mkdir(parents=True)
    man = {"format": "gentlegrasp.evaluate/1", "args": {"mode": "clutter", "force": 47.5}}
    (root / "manifest.json").write_text(json.dumps(man))
    H, W, fx = 40, 48, 50.0
    depth = np.full((H, W), 0.6, np.float32)
    seg = np.zeros((H, W), np.int32)
    depth[8:20, 8:40], seg[8:20, 8:40] = 0.5, 1  # item 1 (picked at attempt 0)
    depth[24:34, 8:40], seg[24:34, 8:40] = 0.52, 2  # item 2
    gt = np.where(seg == 1, 0.9, np.where(seg == 2, 0.3, 0.0)).astype(np.float32)
    maps = {f"est__{n}": np.where(seg > 0, 0.4 + 0.1 * k, 0.02) for k, n in enumerate(est_names)}
    np.savez_compressed(
        sd / "000000.npz", depth=depth, fx=np.float64(fx), segmentation=seg, stiffness_gt=gt,
        **{k: m.astype(np.float32) for k, m in maps.items()},
    )  # fmt: skip

    def attempt(k, row, mos, success, grasp=True):
        return {
            "scene": 0, "mode": "clutter", "scorer": "fge", "estimator": est_names[0],
            "attempt": k, "item": "box" if grasp else None, "success": success,
            "reason": "ok" if success else ("no_grasp" if not grasp else "dropped"),
            "l_c_mm": 60.0 if grasp else None, "l_g_mm": 55.5 if grasp else None,
            "deformation_rate_pct": 7.5 if grasp else None, "slip_close_mm": None,
            "slip_lift_mm": None, "slipped": False, "dropped": False,
            "mean_of_stiffness": mos, "items_before": 2 if k == 0 else 1,
            "grasp": {"row": row, "col": 24, "angle_deg": 90.0, "opening_mm": 90.0,
                      "depth_m": 0.52, "score": 0.5} if grasp else None,
        }  # fmt: skip

    # the recorded values were computed on each attempt's own capture: attempt 1 grasps item
    # 2 where the first capture still shows item 1 as well (a stale map would say otherwise)
    attempts = [
        attempt(0, 14, 0.9, True),
        attempt(1, 22, 0.3017, False),
        attempt(2, 0, None, False, grasp=False),
        attempt(3, 29, 0.2981, True),
    ]
    (sd / "000000.json").write_text(json.dumps({"scene": 0, "items": ["box", "tin"],
                                                "attempts": attempts}))  # fmt: skip
    return attempts


def test_clutter_attempts_after_the_first_show_the_recorded_values_only(tmp_path, served):
    ev = tmp_path / "evc"
    attempts = _clutter_evaluation(ev)
    v = served(ev)
    assert "first capture" in v.note.content
    drawn = [a for a in attempts if a["grasp"] is not None]  # the attempt without one: not drawn
    for rank, a in enumerate(drawn):
        v.rank.value = rank
        text = v.info.content
        assert f"(attempt {a['attempt']})" in text
        got, src = _value(text, TRUE)
        assert got == pytest.approx(a["mean_of_stiffness"], abs=5e-5)
        assert src == "recorded in scenes/000000.json"
        if a["attempt"] == 0:  # planned on the kept capture: the estimate is computed on it
            est, how = _value(text, EST)
            assert est == pytest.approx(0.4, abs=1e-4) and "segmentation" in how
            assert "first capture" not in text
        else:  # planned on a later capture: nothing computed on the first one
            assert "computed here" not in text and "first capture" in text
        assert "**force** 47.5 N" in v.outcome.content  # the manifest's args.force
    assert "scorer info" not in text  # the evaluation keeps none: no mislabelled line


def test_evaluation_note_names_each_kept_estimator_once(tmp_path, served):
    ev = tmp_path / "one"
    _clutter_evaluation(ev)
    v = served(ev)
    assert "estimated stiffness shown: pix2stiffness" in v.note.content.split("  \n")
    assert "also kept" not in v.note.content
    ev2 = tmp_path / "two"
    _clutter_evaluation(ev2, est_names=("blind", "pix2stiffness"))
    v2 = served(ev2)
    assert "estimated stiffness shown: pix2stiffness (also kept: blind)" in v2.note.content
    # a pick's estimated value is computed on its own estimator's map (blind: 0.4 on items;
    # the map shown is pix2stiffness's, 0.5)
    assert _value(v2.info.content, EST)[0] == pytest.approx(0.4, abs=1e-4)


def test_outcome_says_why_nothing_was_executed(tmp_path, served):
    # a run whose scorer found nothing
    run = write_synthetic_run(tmp_path / "none", width=64, height=48, n=0)
    res = json.loads((run / "result.json").read_text())
    res["outcome"] = None
    (run / "result.json").write_text(json.dumps(res))
    v = served(run)
    assert v.outcome.content == "**outcome**: nothing executed (no grasp candidate was found)"
    # a run with execution off: rank 0 was not executed either
    run = write_synthetic_run(tmp_path / "off", width=64, height=48, n=2)
    res = json.loads((run / "result.json").read_text())
    res.update(outcome=None, config={"execute": {"enabled": False}})
    (run / "result.json").write_text(json.dumps(res))
    v = served(run)
    assert "execution was off" in v.outcome.content
    v.rank.value = 1
    assert "only the chosen grasp, rank 0, of a run is executed" in v.outcome.content
    # a detect output: nothing is ever executed
    det = tmp_path / "det"
    det.mkdir()
    doc = {
        "format": "gentlegrasp.candidates/1", "scorer": "fge", "gripper": {},
        "intrinsics": {"width": 32, "height": 24, "fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5},
        "candidates": [{"row": 12, "col": 15, "angle_deg": 0.0, "opening_m": 0.05,
                        "depth_m": 0.47, "score": 1.0}],
    }  # fmt: skip
    (det / "candidates.json").write_text(json.dumps(doc))
    v = served(det)
    assert "detect` plans grasps, it executes none" in v.outcome.content
    assert "rank 0" not in v.outcome.content


def test_run_view_says_the_grasp_is_not_executed_yet(tmp_path, registry, monkeypatch):
    """`run --view`: between `score` and `execute` the chosen grasp has no outcome yet."""
    import gentlegrasp._viewer.live as live_mod
    import gentlegrasp.plugins as plugins_mod
    import gentlegrasp.viewer as viewer_mod
    from gentlegrasp.cli import main

    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    texts: dict[str, str] = {}
    real = live_mod.LiveView.observe

    def spy(self, step, value):
        real(self, step, value)
        if self.view is not None:
            texts[step] = self.view.outcome.content

    monkeypatch.setattr(live_mod.LiveView, "observe", spy)
    monkeypatch.setattr(viewer_mod, "wait_forever", lambda server: server.stop())
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "backend: {type: fake}\nsensor: {type: fake_cam, width: 64, height: 48}\n"
        "estimator: {type: ground_truth}\nscorer: {type: highest}\n"
    )
    main(["run", str(cfg), "--out", str(tmp_path / "out"), "--view", "--view-port", "0"])
    assert texts["score"].startswith("**outcome**: not executed yet (the run has not finished")
    assert "**success**" in texts["execute"]
