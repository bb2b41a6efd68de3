"""The calibration table shared by both backends' ``calibrate`` scripts
(:mod:`gentlegrasp.world.calibration`): rows, extra columns, the order of the calls and the
printed layout. The expected lines are copied from the scripts' output BEFORE they shared this
module (``python -m gentlegrasp_mujoco.calibrate`` / ``gentlegrasp_pybullet.calibrate`` at
c65783f), so a changed layout fails here."""

from __future__ import annotations

import json

import numpy as np

from gentlegrasp.types import GraspOutcome, SceneState
from gentlegrasp.world import calibration, k_of_score


class _StubBackend:
    """Records the calls; every press reports l_c 66 mm, l_g 43.6 mm at scores 0.2 / 0.2,
    except the cookie tin (no contact)."""

    def __init__(self, log: list[str]) -> None:
        self.log = log
        self.item = ""

    def reset(self, scene):
        self.item = scene.items[0].name if isinstance(scene, SceneState) else ""
        self.log.append(f"reset {self.item or scene.mode}")

    def execute(self, grasp, *, force):
        self.log.append(f"execute {self.item}")
        if self.item == "cookie_tin":
            return GraspOutcome(False, None, None, None, force, {}, reason="no_contact")
        info = {"pad_scores": [0.2, 0.2], "lift_rise_m": 0.149, "pad_force_n": [62.5, 62.5]}
        return GraspOutcome(True, 0, 0.066, 0.0436, force, info)

    def observation_pose(self):
        return np.eye(4)

    def render(self, K, T):
        self.log.append(f"render {K.width}x{K.height}")


def test_measure_rows_extras_and_call_order():
    log: list[str] = []
    be = _StubBackend(log)

    def compare(state, g):
        log.append(f"compare {state.items[0].name}")
        return 0.5

    res = calibration.measure(
        be, 62.5, compare=compare, extra=lambda out, pred, other: {"other": other, "p": pred}
    )
    assert res["force_n"] == 62.5
    rows = res["parts"]
    assert [r["part"] for r in rows] == [c[0] for c in calibration.press_cases()]
    assert rows[3] == {"part": "cookie_tin side (flat)", "error": "no_contact"}
    r = rows[0]
    pred = 2 * 62.5 / float(k_of_score(0.2))  # both pads at score 0.2
    assert list(r) == [
        "part", "scores", "k_n_per_m", "l_c_mm", "closure_mm", "predicted_mm", "ratio",
        "other", "p", "lifted", "lift_rise_mm", "execute_s",
    ]  # fmt: skip
    assert np.isclose(r["closure_mm"], 22.4) and np.isclose(r["predicted_mm"], pred * 1e3)
    assert np.isclose(r["ratio"], 0.0224 / pred) and r["other"] == 0.5 and r["lifted"] is True
    assert np.isclose(r["lift_rise_mm"], 149.0)
    # the comparison runs before the backend's own press, each part in turn
    assert log[:3] == ["compare water_bottle", "reset water_bottle", "execute water_bottle"]
    assert (
        log[-14:] == ["reset table", "reset bin"] + ["render 256x256"] * 6 + ["render 640x480"] * 6
    )
    assert sorted(res["timings"]) == sorted(
        ["reset_table_1_items_s", "reset_bin_6_items_s", "render_256x256_ms", "render_640x480_ms"]
    )


def _res(**extra):
    row = {
        "part": "water_bottle wall (lying)",
        "scores": [0.2, 0.2],
        "l_c_mm": 66.0,
        "closure_mm": 22.401,
        "predicted_mm": 22.402,
        "ratio": 0.99996,
        **extra,
        "lifted": True,
    }
    err = {"part": "cookie_tin side (flat)", "error": "no_contact"}
    return {"force_n": 62.5, "parts": [row, err], "timings": {"reset_table_1_items_s": 0.189}}


def test_print_table_layout_of_both_scripts(capsys):
    from gentlegrasp_mujoco.calibrate import COLUMNS

    calibration.print_table(_res())
    assert capsys.readouterr().out.splitlines() == [
        "force 62.5 N",
        "part                                 scores  l_c mm  closure    2F/k  ratio lifted",
        "water_bottle wall (lying)           0.2/0.2   66.00   22.401  22.402  1.000 True",
        "cookie_tin side (flat)           error: no_contact",
        "reset_table_1_items_s: 0.189",
    ]
    calibration.print_table(_res(pad_force_n=[62.5, 62.5], bare_solref_ratio=0.156), COLUMNS)
    lines = capsys.readouterr().out.splitlines()
    assert lines[1:3] == [
        "part                                 scores  l_c mm  closure    2F/k  ratio   pad F (N)   bare lifted",
        "water_bottle wall (lying)           0.2/0.2   66.00   22.401  22.402  1.000 62.50/62.50  0.156 True",
    ]
    calibration.print_table(_res(pad_force_n=None, bare_solref_ratio=None), COLUMNS)
    assert capsys.readouterr().out.splitlines()[2].endswith("1.000                  - True")


def test_main_prints_and_writes_json(tmp_path, capsys):
    seen = {}

    def fake(force, *, cache_dir=None):
        seen.update(force=force, cache_dir=cache_dir)
        return _res()

    out = tmp_path / "cal.json"
    calibration.main(
        ["--force", "40", "--json", str(out), "--cache-dir", "c"], "Measure it.\n", fake
    )
    assert seen == {"force": 40.0, "cache_dir": "c"}
    assert json.loads(out.read_text()) == _res()
    assert capsys.readouterr().out.startswith("force 62.5 N\n")
