"""The edges of the command: Ctrl-C while it is still importing, and stdout that cannot take
the output (``> /dev/full``): one line on stderr and a status, never a traceback or Python's
"Exception ignored" at exit."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
@pytest.mark.parametrize("argv", [["plugins"], ["items", "--json"], ["items"], ["--help"]])
def test_stdout_full_is_one_line(argv):
    """Before: an OSError traceback from click.echo / rich (exit 1)."""
    with open("/dev/full", "w") as full:
        r = subprocess.run(
            [sys.executable, "-m", "gentlegrasp", *argv],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
            cwd=ROOT,
            timeout=120,
        )
    assert r.returncode == 1, r.stderr
    assert r.stderr.splitlines() == [
        "error: cannot write the output to stdout (No space left on device)"
    ], r.stderr


SCRIPT = """
import os, signal, sys
sys.argv[0] = {argv0!r}
import gentlegrasp  # the command's first import installs the start-up handler
os.kill(os.getpid(), signal.SIGINT)
signal.sigtimedwait([], 0)
print("survived")
"""


def test_ctrl_c_while_the_command_imports_is_one_line():
    """Before: a KeyboardInterrupt traceback from whatever module was being imported."""
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(argv0="/venv/bin/gentlegrasp")],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=120,
    )
    assert (r.returncode, r.stdout, r.stderr) == (130, "", "interrupted\n")


def test_library_import_and_main_keep_pythons_ctrl_c():
    """A program that imports gentlegrasp keeps KeyboardInterrupt; so does the command once
    main() runs (its own handling prints the one line)."""
    import gentlegrasp  # noqa: F401

    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    code = (
        "import signal, sys\n"
        "sys.argv[0] = '/venv/bin/gentlegrasp'\n"
        "from gentlegrasp.cli import main\n"
        "assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler\n"
        "try:\n"
        "    main(['--version'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "assert signal.getsignal(signal.SIGINT) is signal.default_int_handler\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=120
    )
    assert r.returncode == 0, r.stderr


def test_plugin_commands_follow_a_replaced_registry(registry, monkeypatch, capsys):
    """The root group loads the plugin commands of the registry in use: a first call under a
    test's registry (no entry points, so no ``evaluate stiffness``) must not hide the real
    registry's commands from later calls in the same process (was: order-dependent failures,
    "No such command 'stiffness'")."""
    import gentlegrasp.plugins as plugins_mod
    from gentlegrasp.cli import main

    def status(argv: list[str]) -> int:
        try:
            main(argv)
        except SystemExit as e:
            return int(e.code or 0)
        return 0

    real = plugins_mod.get_registry()
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    assert status(["plugins"]) == 0
    monkeypatch.setattr(plugins_mod, "_REGISTRY", real)
    capsys.readouterr()
    assert status(["evaluate", "stiffness", "--help"]) == 0, capsys.readouterr().err
