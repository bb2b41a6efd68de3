"""Review 10: the simulated backends execute with their own 2F-140 (140 mm), whatever the
config's ``gripper`` says; `run`, `demo` and `validate` refuse a config gripper that opens wider than the
backend's (``Backend.gripper``, where the backend has one) before anything runs: one line
naming the key and both values, exit 2. Before, `run` printed `opening 300.0 mm` for a grasp
executed at 140 mm and `demo` measured eqs 13-14 over 300 mm."""

from __future__ import annotations

import pytest
from _cli_helpers import run_main
from conftest import FakeBackend

from gentlegrasp import GripperSpec, hookimpl
from gentlegrasp import plugins as plugins_mod
from gentlegrasp.plugins import PluginRecord
from gentlegrasp.world import GRIPPER


class FakeBackend2F140(FakeBackend):
    """The fake world, executing with the 2F-140 like the bundled backends."""

    gripper = GripperSpec()


class NarrowPlugin:
    @hookimpl
    def register_backends(self, register):
        register("fake_2f140", FakeBackend2F140)


@pytest.fixture
def world(registry, monkeypatch):
    rec = PluginRecord(name="narrow", distribution="gg-narrow", version="0.1", module="gg_narrow")
    registry.register_plugin(NarrowPlugin(), record=rec)
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    return registry


def _config(tmp_path, backend: str, opening: float, *, execute: bool = True):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        f"backend: {{type: {backend}}}\nsensor: {{type: fake_cam, width: 64, height: 48}}\n"
        "scorer: {type: highest}\nscene: {mode: table, split: unknown, seed: 0}\n"
        f"execute: {{enabled: {str(execute).lower()}}}\ngripper: {{max_opening: {opening}}}\n"
    )
    return cfg


WANT = (
    "gripper.max_opening: 0.3 m is wider than the gripper of backend 'fake_2f140' "
    "(plugin narrow (gg-narrow 0.1)), which opens at most 0.14 m; give at most 0.14"
)


def _refused(res, source: str) -> None:
    code, out, err = res
    assert code == 2, (code, out, err)
    assert "Traceback" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {source}: {WANT}"), err


def test_run_refuses_a_gripper_wider_than_the_backends(world, tmp_path, capsys):
    res = run_main(["run", _config(tmp_path, "fake_2f140", 0.3), "--out", tmp_path / "o"], capsys)
    _refused(res, str(tmp_path / "cfg.yaml"))
    assert not (tmp_path / "o").exists()


def test_demo_refuses_it_executed_or_not(world, tmp_path, capsys):
    """demo measures eqs 13-14 at the grasp the backend executes, also with --no-execute."""
    for flags in ([], ["--no-execute"]):
        cfg = _config(tmp_path, "fake_2f140", 0.3)
        args = ["demo", "--config", cfg, "--item", "snack_box", "--out", tmp_path / "d", *flags]
        _refused(run_main(args, capsys), "demo")  # as demo's other config errors
        assert not (tmp_path / "d").exists()


def test_validate_refuses_it_with_runs_line(world, tmp_path, capsys):
    """Review 22: `validate` said `ok` for the gripper `run` then refused; now the same line,
    exit 2 (and `ok` where `run` accepts: nothing executed, a backend naming no gripper)."""
    cfg = _config(tmp_path, "fake_2f140", 0.3)
    validated = run_main(["validate", cfg], capsys)
    ran = run_main(["run", cfg, "--out", tmp_path / "o"], capsys)
    _refused(validated, str(cfg))
    assert validated[2] == ran[2]
    for backend, execute in (("fake_2f140", False), ("fake", True)):
        code, out, err = run_main(
            ["validate", _config(tmp_path, backend, 0.3, execute=execute)], capsys
        )
        assert code == 0 and out.startswith(f"{cfg}: ok ("), (out, err)


@pytest.mark.parametrize(
    "backend, opening, execute, flags",
    [
        ("fake_2f140", 0.14, True, []),  # exactly the backend's
        ("fake_2f140", 0.085, True, []),  # narrower: the backend opens to what is asked
        ("fake_2f140", 0.3, False, []),  # nothing executed
        ("fake_2f140", 0.3, True, ["--no-execute"]),
        ("fake", 0.3, True, []),  # a backend that names no gripper is not checked
    ],
)
def test_run_accepts(world, tmp_path, capsys, backend, opening, execute, flags):
    cfg = _config(tmp_path, backend, opening, execute=execute)
    code, out, err = run_main(["run", cfg, "--out", tmp_path / "o", *flags], capsys)
    assert code == 0, (out, err)
    assert (tmp_path / "o" / "result.json").exists()


def test_the_bundled_backends_name_the_gripper_they_execute_with():
    from gentlegrasp_mujoco._backend import MuJoCoBackend
    from gentlegrasp_pybullet._backend import PyBulletBackend

    for cls in (PyBulletBackend, MuJoCoBackend):
        assert cls.gripper is GRIPPER
        assert cls.gripper.max_opening == 0.140
