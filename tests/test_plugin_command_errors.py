"""A command that a plugin adds through ``register_commands`` fails like a stage (review 17,
D6: a full traceback, no line naming the plugin, a ValueError exit 1): one line
``error: command 'NAME' (plugin P (DIST VERSION)) failed in FUNCTION(): ...``, exit 2 for a
ValueError / OSError, 1 with the hint for anything else; its own UserError, click's usage
errors and exits, SystemExit and Ctrl-C keep their line and status."""

from __future__ import annotations

import copy

import click
import pytest
from _cli_helpers import run_main

from gentlegrasp import UserError, hookimpl
from gentlegrasp import plugins as plugins_mod
from gentlegrasp.plugins import PluginRecord, Registry

HINT = "(a bug in the plugin? GENTLEGRASP_TRACEBACK=1 shows where)"
WHO = "command 'cmd-boom' (plugin cmds (gg-cmds 1.2.3))"


def _raise(kind: str) -> None:
    if kind == "runtime":
        raise RuntimeError("command exploded")
    if kind == "value":
        raise ValueError("bad input")
    if kind == "missing":
        open("/nonexistent/gg-cmds/input.yaml")  # noqa: SIM115 - FileNotFoundError
    if kind == "user":
        raise UserError("--kind: user is what the plugin says")
    if kind == "user1":
        raise UserError("the plugin's own failure", exit_code=1)
    if kind == "usage":
        raise click.UsageError("--kind: not like that")
    if kind == "ctxexit":
        click.get_current_context().exit(3)
    if kind == "sysexit":
        raise SystemExit(4)
    if kind == "interrupt":
        raise KeyboardInterrupt
    click.echo(f"ok {kind}")


class CmdPlugin:
    @hookimpl
    def register_commands(self, cli):
        @cli.command("cmd-boom")
        @click.option("--kind", default="runtime")
        def boom(kind):
            """Misbehave as --kind says."""
            _raise(kind)

        @cli.commands["evaluate"].command("boom")
        @click.option("--kind", default="runtime")
        @click.pass_context
        def evaluate_boom(ctx, kind):
            """The same, as a sub-command of the core's group."""
            _raise(kind)


@pytest.fixture
def cmds(monkeypatch):
    """The root CLI (a copy of its command table and of the `evaluate` group's, so nothing
    stays behind) loading the plugin commands of a registry with CmdPlugin as gg-cmds 1.2.3."""
    from gentlegrasp.cli import cli

    commands = dict(cli.commands)
    evaluate = copy.copy(commands["evaluate"])
    evaluate.commands = dict(evaluate.commands)
    commands["evaluate"] = evaluate
    monkeypatch.setattr(cli, "commands", commands)
    monkeypatch.setattr(cli, "_loaded_from", None)
    reg = Registry().load(entry_points=False)
    rec = PluginRecord(name="cmds", distribution="gg-cmds", version="1.2.3", module="gg_cmds")
    reg.register_plugin(CmdPlugin(), record=rec)
    monkeypatch.setattr(plugins_mod, "_REGISTRY", reg)
    monkeypatch.delenv("GENTLEGRASP_TRACEBACK", raising=False)
    return cli


#: --kind -> (exit status, the one line on stderr; None: no such line)
CASES = {
    "runtime": (1, f"error: {WHO} failed in boom(): RuntimeError: command exploded {HINT}"),
    "value": (2, f"error: {WHO} failed in boom(): ValueError: bad input"),
    "missing": (
        2,
        f"error: {WHO} failed in boom(): FileNotFoundError: [Errno 2] No such file or "
        "directory: '/nonexistent/gg-cmds/input.yaml'",
    ),
    "user": (2, "error: --kind: user is what the plugin says"),
    "user1": (1, "error: the plugin's own failure"),
    "usage": (2, "error: --kind: not like that (see: gentlegrasp cmd-boom --help)"),
    "ctxexit": (3, None),
    "sysexit": (4, None),
    "interrupt": (130, "interrupted"),
    "fine": (0, None),
}


@pytest.mark.parametrize("kind", list(CASES))
def test_a_plugin_command_fails_in_one_line(cmds, capsys, kind):
    code, line = CASES[kind]
    res = run_main(["cmd-boom", "--kind", kind], capsys)
    assert res[0] == code, res
    assert "Traceback" not in res[1] + res[2], res[2]
    assert res[2].strip() == (line or ""), res[2]
    assert res[1] == ("ok fine\n" if kind == "fine" else "")


@pytest.mark.parametrize("kind", ["runtime", "value", "user", "interrupt"])
def test_a_plugin_sub_command_of_a_core_group_too(cmds, capsys, kind):
    code, line = CASES[kind]
    line = line.replace("'cmd-boom'", "'evaluate boom'").replace("boom()", "evaluate_boom()")
    res = run_main(["evaluate", "boom", "--kind", kind], capsys)
    assert (res[0], res[2].strip()) == (code, line), res


def test_wrapped_once_and_the_traceback_on_request(cmds, capsys, monkeypatch):
    """A second registry loading into the same CLI leaves one wrapper; with
    GENTLEGRASP_TRACEBACK=1 the plugin's own frame is shown, as for a stage."""
    run_main(["cmd-boom", "--kind", "fine"], capsys)
    callback = cmds.commands["cmd-boom"].callback
    assert callback._gentlegrasp_plugin == WHO
    monkeypatch.setattr(cmds, "_loaded_from", None)  # as a new registry would
    run_main(["cmd-boom", "--kind", "fine"], capsys)
    assert cmds.commands["cmd-boom"].callback is callback
    monkeypatch.setenv("GENTLEGRASP_TRACEBACK", "1")
    code, _, err = run_main(["cmd-boom"], capsys)
    assert code == 1 and "Traceback" in err and 'raise RuntimeError("command exploded")' in err
    assert err.strip().splitlines()[-1] == CASES["runtime"][1]


def test_an_installed_plugins_command_in_a_fresh_process(tmp_path):
    """The console entry point with a real distribution: the line names it and its version."""
    from test_core_thirdparty import _cli, _make_dist

    site = tmp_path / "site"
    site.mkdir()
    source = """
        import click
        from gentlegrasp import hookimpl

        @hookimpl
        def register_commands(cli):
            @cli.command("cmd-boom")
            def boom():
                raise RuntimeError("command exploded")
    """
    _make_dist(site, "gg-cmds", "gg_cmds_plugin", source, ep_name="cmds")
    r = _cli(site, "cmd-boom")
    assert (r.returncode, r.stdout) == (1, ""), r.stderr
    assert r.stderr.strip() == CASES["runtime"][1], r.stderr
