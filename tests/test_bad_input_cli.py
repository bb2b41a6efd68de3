"""Hostile and careless command lines: click's own usage errors (missing or unknown options,
values click cannot parse) are one line ``error: ... (see: gentlegrasp CMD --help)`` on stderr
with exit status 2 -- not click's multi-line "Usage: ... Try ... Error:" block -- while
``--help`` and a bare group still print the normal help with status 0."""

from __future__ import annotations

import pytest
from _cli_helpers import FAKE_RUN_YAML

from gentlegrasp.cli import main
from gentlegrasp.errors import UserError


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(list(argv))
        raise SystemExit(0)
    cap = capsys.readouterr()
    return e.value.code, cap.out, cap.err


USAGE = [
    (["view", "runout", "--port", "abc"], "'--port'", "gentlegrasp view --help"),
    (["view", "runout", "--port", "99999"], "0<=x<=65535", "gentlegrasp view --help"),
    (["view"], "Missing argument 'FOLDER'", "gentlegrasp view --help"),
    (["run", "cfg.yaml"], "Missing option '--out'", "gentlegrasp run --help"),
    (["run"], "Missing argument 'CONFIG'", "gentlegrasp run --help"),
    (["validate", "a", "b"], "unexpected extra argument (b)", "gentlegrasp validate --help"),
    (["validate", "--bogus", "x"], "No such option '--bogus'", "gentlegrasp validate --help"),
    (["frobnicate"], "No such command 'frobnicate'", "gentlegrasp --help"),
    (["generate", "--scenes", "x"], "'x' is not a valid integer", "gentlegrasp generate --help"),
    (["generate", "--scenes", "1", "--split", "test"], "'test' is not one of", "generate --help"),
    (["plugins", "--jsn"], "Did you mean '--json'", "gentlegrasp plugins --help"),
]


@pytest.mark.parametrize(("argv", "needle", "see"), USAGE, ids=[" ".join(a) for a, _, _ in USAGE])
def test_usage_errors_are_one_line(capsys, argv, needle, see):
    code, out, err = _cli(capsys, *argv)
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert needle in lines[0] and lines[0].endswith(
        f"(see: {see})" if see.startswith("gentlegrasp") else f"{see})"
    ), lines
    assert "Usage:" not in err and "Try " not in err and "Error:" not in err and out == ""


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["view", "-h"], [], ["evaluate"]])
def test_help_and_bare_groups_print_the_help(capsys, argv):
    """`--help` and a group without its command print the usual help on stdout, status 0."""
    code, out, err = _cli(capsys, *argv)
    assert code == 0 and err == "", err
    assert out.startswith("Usage: gentlegrasp") and "Options:" in out


def _one_line_error(code: int, err: str) -> str:
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


GOOD = FAKE_RUN_YAML


@pytest.fixture
def fake_world(registry, monkeypatch, tmp_path):
    """The fake world as the process-wide registry, a good config and a symlink loop."""
    import gentlegrasp.plugins as plugins_mod

    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    (tmp_path / "cfg.yaml").write_text(GOOD)
    (tmp_path / "loop_a").symlink_to(tmp_path / "loop_b")
    (tmp_path / "loop_b").symlink_to(tmp_path / "loop_a")
    (tmp_path / "a_file").write_text("keep me")
    return tmp_path


@pytest.mark.parametrize(
    ("out", "needle"),
    [
        ("", "Invalid value for '--out': empty path (see: gentlegrasp run --help)"),
        ("x" * 300, "cannot write in"),  # ENAMETOOLONG: an UnboundLocalError traceback before
        ("/".join(["y" * 200] * 30), "cannot write in"),  # longer than PATH_MAX
        ("loop_a", "loop_a is a broken symbolic link (or a link loop)"),
        ("loop_a/sub", "loop_a is a broken symbolic link (or a link loop)"),
        ("a_file/sub", "is a file, not a folder"),
    ],
    ids=["empty", "long-name", "long-path", "loop", "under-loop", "under-file"],
)
def test_run_refuses_bad_out_before_simulating(fake_world, capsys, monkeypatch, out, needle):
    import gentlegrasp.pipeline as pipeline_mod

    ran = []
    monkeypatch.setattr(pipeline_mod.Pipeline, "run", lambda *a, **k: ran.append(1))
    monkeypatch.chdir(fake_world)
    before = sorted(p.name for p in fake_world.iterdir())
    line = _one_line_error(*_cli(capsys, "run", "cfg.yaml", "--out", out)[::2])
    assert needle in line and not ran
    assert sorted(p.name for p in fake_world.iterdir()) == before  # nothing created


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--out", ""], "Invalid value for '--out': empty path"),
        (["--out", "a_file"], "--out a_file: exists and is not a folder"),
        (["--out", "loop_a"], "loop_a is a broken symbolic link"),
        (["--poses", str(10**9)], "--poses: expected 1-100 scenes per item (the paper used 7)"),
        (["--poses", "0"], "--poses: expected 1-100"),
        (["--item", "nope"], "--item: unknown catalog item 'nope'"),
        (["--item", "snack_box", "--item", "snak_box"], "did you mean 'snack_box'"),
    ],
    ids=["out-empty", "out-file", "out-loop", "poses-huge", "poses-0", "item", "item-typo"],
)
def test_demo_refuses_bad_arguments_before_simulating(
    fake_world, capsys, monkeypatch, argv, needle
):
    """Before: a FileExistsError / ValueError traceback (exit 1), or --poses 10**9 running for
    ever; now one line, exit 2, and no output folder is created."""
    import gentlegrasp.demo as demo_mod

    cfg = fake_world / "demo.yaml"
    cfg.write_text(GOOD + "compare: {}\n")
    built = []
    monkeypatch.setattr(demo_mod.Pipeline, "from_config", lambda *a, **k: built.append(1))
    monkeypatch.chdir(fake_world)
    before = sorted(p.name for p in fake_world.iterdir())
    args = ["demo", "--config", str(cfg), *argv]
    if "--out" not in argv:
        args += ["--out", "demo_out"]
    line = _one_line_error(*_cli(capsys, *args)[::2])
    assert needle in line and not built
    assert sorted(p.name for p in fake_world.iterdir()) == before


@pytest.mark.parametrize("value", ["abc", "-1", "0", "nan", "inf", "1e400", "1e20"])
def test_junk_plugin_timeout_is_one_error(capsys, monkeypatch, value):
    """GENTLEGRASP_PLUGIN_TIMEOUT that is not seconds in (0, 86400]: before, junk silently
    meant the default and inf / huge values made *every* plugin fail to load (the alarm timer
    overflowed), so `validate` said the backend was unknown."""
    from gentlegrasp.plugins import Registry

    monkeypatch.setenv("GENTLEGRASP_PLUGIN_TIMEOUT", value)
    with pytest.raises(UserError, match=r"GENTLEGRASP_PLUGIN_TIMEOUT=.*expected seconds") as e:
        Registry().load()
    assert repr(value) in str(e.value) and "default 30" in str(e.value)


@pytest.mark.parametrize("value", ["", " ", "2.5", "86400"])
def test_good_plugin_timeout_loads_the_plugins(monkeypatch, value):
    from gentlegrasp.plugins import Registry

    monkeypatch.setenv("GENTLEGRASP_PLUGIN_TIMEOUT", value)
    reg = Registry().load()
    assert "fge" in reg.names("grasp_scorers") and not [r for r in reg.failed_plugins() if r.error]


def test_disable_plugins_warns_about_names_matching_no_plugin(capsys, monkeypatch):
    """A typo in GENTLEGRASP_DISABLE_PLUGINS disabled nothing, silently."""
    from gentlegrasp.plugins import Registry

    monkeypatch.setenv("GENTLEGRASP_DISABLE_PLUGINS", "fge, gentlegrasp_mujoco ,*")
    reg = Registry().load()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("warning: GENTLEGRASP_DISABLE_PLUGINS"), err
    assert "names no plugin: '*', 'gentlegrasp_mujoco'" in err and "mujoco" in err.split("(")[1]
    assert reg.records["fge"].disabled and "mujoco" in reg.names("backends")
    monkeypatch.setenv("GENTLEGRASP_DISABLE_PLUGINS", "fge,mujoco,gentlegrasp.sensors")
    Registry().load()
    assert capsys.readouterr().err == ""  # every name matched: no warning


def test_disable_plugins_warning_is_printed_once_with_workers(tmp_path):
    """Each spawned `generate` worker loads the registry again: the warning must not repeat."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "GENTLEGRASP_DISABLE_PLUGINS": "typo"}
    cmd = [sys.executable, "-m", "gentlegrasp.cli", "generate", "--backend", "pybullet"]
    cmd += ["--scenes", "2", "--size", "32", "--mode", "table", "--no-progress", "--workers", "2"]
    proc = subprocess.run(
        [*cmd, "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("names no plugin: 'typo'") == 1, proc.stderr
