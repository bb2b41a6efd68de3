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
from gentlegrasp.config import StrictModel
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


# --- review 27 D2: `validate` built the backend: a `gui: true` pybullet config on a headless
# machine ended `validate` with rc 1 and no output (PyBullet's X11 connect ends the process),
# with a display it opened the GUI window, and a hardware backend would have been connected.

BUILT: list[str] = []


class DeclaredBackend(FakeBackend2F140):
    """A backend class declaring its gripper: `validate` checks it without building it."""

    def __init__(self, config=None) -> None:
        BUILT.append("declared")
        super().__init__(config)


class GuiOptions(StrictModel):
    gui: bool = False


def _undeclared(config: GuiOptions) -> FakeBackend2F140:
    """A factory function naming no gripper (its backend does, once built)."""
    BUILT.append(f"undeclared gui={config.gui}")
    return FakeBackend2F140(config)


class BuildCountPlugin:
    @hookimpl
    def register_backends(self, register):
        register("declared", DeclaredBackend)
        register("undeclared", _undeclared, config=GuiOptions)


@pytest.fixture
def counting(world):
    rec = PluginRecord(name="count", distribution="gg-count", version="0.1", module="gg_count")
    world.register_plugin(BuildCountPlugin(), record=rec)
    BUILT.clear()
    return world


def test_validate_checks_a_declared_gripper_without_building_the_backend(
    counting, tmp_path, capsys
):
    ok = run_main(["validate", _config(tmp_path, "declared", 0.14)], capsys)
    assert ok[0] == 0 and ": ok (backend=declared" in ok[1], ok
    code, out, err = run_main(["validate", _config(tmp_path, "declared", 0.3)], capsys)
    assert code == 2 and "which opens at most 0.14 m" in err, (code, out, err)
    assert BUILT == []


def test_validate_does_not_build_an_undeclared_gui_backend(counting, tmp_path, capsys):
    """No declaration: built (and checked) without `gui`, not built with `gui: true`; `run`
    builds it and refuses the wider gripper there."""
    cfg = _config(tmp_path, "undeclared", 0.3)
    code, out, err = run_main(["validate", cfg], capsys)
    assert code == 2 and "which opens at most 0.14 m" in err, (code, out, err)
    assert BUILT == ["undeclared gui=False"]
    BUILT.clear()
    cfg.write_text(cfg.read_text().replace("{type: undeclared}", "{type: undeclared, gui: true}"))
    code, out, err = run_main(["validate", cfg], capsys)
    assert (code, out.strip(), err) == (
        0,
        f"{cfg}: ok (backend=undeclared, sensor=fake_cam, scorer=highest)",
        "",
    ), (code, out, err)
    assert BUILT == []
    code, out, err = run_main(["run", cfg, "--out", tmp_path / "o"], capsys)
    assert code == 2 and "which opens at most 0.14 m" in err and BUILT == ["undeclared gui=True"]


def test_the_bundled_factories_declare_their_backends_gripper():
    from gentlegrasp_mujoco._backend import MuJoCoBackend
    from gentlegrasp_mujoco.plugin import _make_backend as make_mujoco
    from gentlegrasp_pybullet._backend import PyBulletBackend
    from gentlegrasp_pybullet.plugin import _make_backend as make_pybullet

    assert make_pybullet.gripper == PyBulletBackend.gripper
    assert make_mujoco.gripper == MuJoCoBackend.gripper


@pytest.mark.parametrize(
    "display, why",
    [
        (None, "neither DISPLAY nor WAYLAND_DISPLAY is set"),
        (":97", "DISPLAY :97 names no running X server (/tmp/.X11-unix/X97 is missing)"),
    ],
)
def test_a_gui_config_on_a_headless_machine(tmp_path, display, why):
    """`validate` and `run` refuse it alike, in one line (exit 2), before PyBullet's X11
    connect, which ended the process with rc 1 and no output (review 27 D2); a DISPLAY naming
    no local X server too (review 28 D4), and `validate` no longer says ok where `run` refuses
    (review 28 D5)."""
    import os
    import subprocess
    import sys

    from _cli_helpers import REPO, checkout_env

    if not sys.platform.startswith("linux"):
        pytest.skip("DISPLAY / WAYLAND_DISPLAY are how Linux names a display")
    if display and os.path.exists("/tmp/.X11-unix/X97"):
        pytest.skip("an X server runs on :97 here")
    text = (REPO / "configs" / "oracle_fge.yaml").read_text()
    assert "backend:   {type: pybullet}" in text
    cfg = tmp_path / "gui.yaml"
    cfg.write_text(
        text.replace("backend:   {type: pybullet}", "backend:   {type: pybullet, gui: true}")
    )
    env = checkout_env()
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    if display:
        env["DISPLAY"] = display
    cli = [sys.executable, "-m", "gentlegrasp"]
    want = (
        f"error: {cfg}: backend.gui: true needs a display, and {why}; use gui: false here "
        "(backend 'pybullet', plugin pybullet (gentlegrasp "  # the stage and plugin (review 29 D8)
    )
    out = tmp_path / "o"
    for argv in (["validate", cfg], ["run", cfg, "--out", out]):
        r = subprocess.run([*cli, *argv], env=env, capture_output=True, text=True, timeout=60)
        err = r.stderr.strip()
        assert (r.returncode, err[: len(want)]) == (2, want), (argv[0], r.returncode, r.stderr)
        assert err.endswith("))") and "\n" not in err, (argv[0], r.stderr)
    assert not out.exists()


def test_run_refuses_the_gripper_before_it_says_running(counting, tmp_path, capsys):
    """Review 22: `run` printed `CFG: running` and built every stage (the estimator's model
    included) before the gripper refusal. A backend whose factory declares its gripper is
    now checked first, building nothing, and `running` is printed only when it will run; one
    that declares none is checked once built, `running` after that check."""
    for backend in ("declared", "undeclared"):
        BUILT.clear()
        cfg = _config(tmp_path, backend, 0.3)
        code, out, err = run_main(["run", cfg, "--out", tmp_path / backend], capsys)
        assert code == 2 and "which opens at most 0.14 m" in err, (code, out, err)
        assert "running" not in out, out
        want = [] if backend == "declared" else ["undeclared gui=False"]
        assert want == BUILT
        assert not (tmp_path / backend).exists()
        code, out, err = run_main(
            ["run", _config(tmp_path, backend, 0.14), "--out", tmp_path / backend], capsys
        )
        assert code == 0 and out.startswith(f"{cfg}: running\n"), (code, out, err)
        assert BUILT[-1:] == ["declared" if backend == "declared" else "undeclared gui=False"]
        # with --no-execute nothing executes: the wider gripper runs, as before
        code, out, err = run_main(["run", cfg, "--out", tmp_path / backend, "--no-execute"], capsys)
        assert code == 0 and out.startswith(f"{cfg}: running\n"), (code, out, err)
