"""A backend whose ``execute()`` returns something other than a GraspOutcome: `evaluate grasps`
gives the one line that `run` gives (review 17 D2: an ``AttributeError`` traceback from
``attempt_record``), exit 1, and a new output folder is not left behind; an exception raised
inside ``execute()`` is still a recorded ``backend_error`` attempt."""

from __future__ import annotations

import pytest
from _cli_helpers import run_main
from conftest import FakeBackend

from gentlegrasp import hookimpl
from gentlegrasp import plugins as plugins_mod
from gentlegrasp.errors import StageError
from gentlegrasp.evaluation import execute_attempt
from gentlegrasp.pipeline import StageCalls
from gentlegrasp.plugins import PluginRecord
from gentlegrasp.types import GraspCandidate

WHO = "backend 'dict_world' (plugin dw (gg-dw 0.3))"
WANT = f"error: {WHO}: execute() returned dict, expected GraspOutcome"


class DictBackend(FakeBackend):
    def execute(self, grasp, *, force):
        return {"success": True}


class DictPlugin:
    @hookimpl
    def register_backends(self, register):
        register("dict_world", DictBackend)


def _one_line(res: tuple[int, str, str]) -> str:
    code, out, err = res
    assert code == 1, (code, out, err)
    assert "Traceback" not in out + err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_evaluate_gives_runs_line_for_a_wrong_execute_return(
    registry, monkeypatch, tmp_path, capsys
):
    rec = PluginRecord(name="dw", distribution="gg-dw", version="0.3", module="gg_dw")
    registry.register_plugin(DictPlugin(), record=rec)
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        "backend: {type: dict_world}\nsensor: {type: fake_cam, width: 64, height: 48}\n"
        "scorer: {type: highest}\nscene: {mode: table, split: unknown, seed: 0}\n"
    )
    assert _one_line(run_main(["run", cfg, "--out", tmp_path / "r"], capsys)) == WANT
    out = tmp_path / "ev"
    argv = ["evaluate", "grasps", "--backend", "dict_world", "--scenes", "2", "--size", "64"]
    argv += ["--scorer", "highest", "--estimator", "constant", "--no-progress", "--out", out]
    assert _one_line(run_main(argv, capsys)) == WANT
    assert not out.exists()  # failed before its first scene: nothing left


def test_execute_attempt_checks_the_return_and_keeps_exceptions_as_data(fake_frame):
    c = GraspCandidate(8, 8, 0.0, 0.05, 0.45, 1.0)
    calls = StageCalls({"backend": WHO})
    with pytest.raises(StageError) as e:
        execute_attempt(DictBackend(), c, 62.5, calls)
    assert e.value.exit_code == 1
    assert str(e.value) == f"{WHO}: execute() returned dict, expected GraspOutcome"
    with pytest.raises(StageError, match=r"^backend: execute\(\) returned dict"):
        execute_attempt(DictBackend(), c, 62.5)  # no names given: the stage's key

    class Raises(FakeBackend):
        def execute(self, grasp, *, force):
            raise RuntimeError("motor fault")

    assert execute_attempt(Raises(), c, 62.5, calls) == (None, "RuntimeError: motor fault")
    outcome, error = execute_attempt(FakeBackend(), c, 62.5, calls)
    assert error is None and outcome.success
