"""A small seeded stress run per backend (benchmarks/stress.py): random scenes through reset,
capture and one FGE grasp; no explosion, NaN or impossible outcome, and resumable."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from gentlegrasp.types import OUTCOME_REASONS

ROOT = Path(__file__).resolve().parents[1]


def _stress():
    spec = importlib.util.spec_from_file_location("gg_stress", ROOT / "benchmarks" / "stress.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_small_stress_run_is_clean(backend, tmp_path, capsys):
    stress = _stress()
    out = tmp_path / backend
    argv = ["--backend", backend, "--attempts", "2", "--seed", "7", "--out", str(out)]
    argv += ["--cache-dir", str(tmp_path / "cache")]
    assert stress.main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["attempts"] == 2
    bad = {k: v for k, v in s["categories"].items() if k not in ("clean", "sim_unstable")}
    assert bad == {"explosion": 0, "nan": 0, "out_of_bounds": 0, "error": 0}
    assert s["categories"]["clean"] == 2  # these seeds: no blow-up at all
    recs = [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    for r in recs:
        assert r["reason"] in (*OUTCOME_REASONS, "no_candidate")
        o = r.get("outcome")
        if o and o["l_c_m"] is not None:
            assert 0 <= o["l_g_m"] <= o["l_c_m"] <= 0.14
    # resumable: a second run with one more attempt only runs the new one
    assert stress.main([*argv[:3], "3", *argv[4:]]) == 0
    recs2 = [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    assert [r["i"] for r in recs2] == [0, 1, 2] and recs2[:2] == recs
    assert stress.draw_scene(7, 2) == stress.draw_scene(7, 2)  # seeded scenes


def test_stress_classifies_impossible_outcomes():
    stress = _stress()

    class Fake:  # a hand-made outcome (GraspOutcome itself refuses these values)
        def __init__(self, l_c, l_g, reason="dropped"):
            self.l_c, self.l_g, self.reason = l_c, l_g, reason
            self.predicted_closure = self.slip_close = None

    assert stress.classify_attempt(Fake(0.05, 0.04), "") == "clean"
    assert stress.classify_attempt(Fake(0.05, -0.036), "") == "out_of_bounds"
    assert stress.classify_attempt(Fake(0.05, 0.06), "") == "out_of_bounds"
    assert stress.classify_attempt(Fake(float("nan"), 0.04), "") == "nan"
    assert stress.classify_attempt(Fake(None, None), "juice_bottle at [614, 1159, -382] m") == (
        "explosion"
    )
    assert stress.classify_attempt(Fake(None, None, "sim_unstable"), "x at [9, 9, 9] m") == (
        "sim_unstable"
    )


def test_stress_rejects_bad_options(tmp_path, capsys):
    stress = _stress()
    assert stress.main(["--backend", "gazebo", "--out", str(tmp_path)]) == 2
    assert "--backend" in capsys.readouterr().err
    assert stress.main(["--backend", "mujoco", "--attempts", "0", "--out", str(tmp_path)]) == 2
    assert stress.main(["--backend", "mujoco", "--force", "500", "--out", str(tmp_path)]) == 2
    assert not any(tmp_path.iterdir())  # nothing written
