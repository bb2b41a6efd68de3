"""SIGTERM / SIGHUP (and Ctrl-C) through the whole of a command, in its own process (the
console script, argv[0] ``.../gentlegrasp``): one line ``interrupted`` / ``terminated`` and
130 / 143 / 129 from the import of gentlegrasp to the process's end (review 30 D1-D3).

The signal is sent by the command to itself at a chosen point, through a ``sitecustomize``
that wraps a function when its module is imported (``GG_AT=module:attr``; ``GG_WHEN``:
``before`` the call, ``in_del``: from a ``__del__`` run before the call, ``after`` it returns,
at ``atexit`` after it returned, or ``import``: while the module is imported, or ``teardown``:
from a ``__del__`` in the interpreter's teardown)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _cli_helpers import REPO, checkout_env
from _signal_helpers import LAUNCHER

#: the command's point where it signals itself (see the module's docstring)
SITECUSTOMIZE = r"""
import atexit, importlib.abc, importlib.util, os, signal, sys, time

_SIG = getattr(signal, os.environ["GG_SIG"])
_MOD, _, _ATTR = os.environ.get("GG_AT", "").partition(":")
_WHEN = os.environ.get("GG_WHEN", "before")


def _send(kill=os.kill, getpid=os.getpid, sig=_SIG, sleep=time.sleep):
    kill(getpid(), sig)
    sleep(3)  # the handler runs here, in the main thread


class _SendsWhenDeleted:
    def __del__(self, kill=os.kill, getpid=os.getpid, sig=_SIG, sleep=time.sleep):
        kill(getpid(), sig)
        sleep(0.3)  # the handler runs here, inside __del__


def _wrapped(f):
    def call(*a, **k):
        if _WHEN == "before":
            _send()
        elif _WHEN == "in_del":
            _SendsWhenDeleted()  # deleted at once: its __del__ runs here
        result = f(*a, **k)
        if _WHEN == "after":
            _send()
        elif _WHEN == "atexit":
            atexit.register(_send)  # after gentlegrasp's own: run before them
        return result

    return call


def _wrap(module):
    *parents, last = _ATTR.split(".")
    owner = module
    for name in parents:
        owner = getattr(owner, name)
    orig = owner.__dict__[last]
    if isinstance(orig, classmethod):
        setattr(owner, last, classmethod(_wrapped(orig.__func__)))
    else:
        setattr(owner, last, _wrapped(orig))


class _Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != _MOD:
            return None
        sys.meta_path.remove(self)
        if _WHEN == "import":
            _send()
            return None
        spec = importlib.util.find_spec(name)
        real = spec.loader.exec_module

        def exec_module(module):
            real(module)
            _wrap(module)

        spec.loader.exec_module = exec_module
        return spec


class _AtTeardown:
    def __del__(self, send=_send):
        send()


if _WHEN == "teardown":
    _at_teardown = _AtTeardown()  # deleted when the interpreter clears this module
elif _MOD:
    sys.meta_path.insert(0, _Hook())
"""


def _command(tmp_path: Path, argv: list[str], sig: str, at: str, when: str):
    site, bin_ = tmp_path / "site", tmp_path / "bin"
    site.mkdir()
    bin_.mkdir()
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
    (bin_ / "gentlegrasp").write_text(LAUNCHER)
    env = checkout_env(GG_SIG=sig, GG_AT=at, GG_WHEN=when)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env["PYTHONPATH"]])
    return subprocess.run(
        [sys.executable, str(bin_ / "gentlegrasp"), *argv],
        capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path,
    )  # fmt: skip


def _ended_by(proc: subprocess.CompletedProcess[str], sig: str) -> None:
    """The command ended on ``sig`` as documented: 128 + the signal and one line."""
    want = "interrupted" if sig == "SIGINT" else "terminated"
    assert proc.returncode == 128 + getattr(signal, sig), (proc.returncode, proc.stderr)
    assert proc.stderr.strip().splitlines()[-1:] == [want], proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
def test_a_signal_while_the_command_imports_is_its_line(tmp_path: Path, sig: str) -> None:
    """Was (review 30 D2): SIGTERM / SIGHUP in a command's first ~0.5 s (its imports) killed
    it without a line (status -15 / -1); only Ctrl-C had its one-line handler from the import
    of gentlegrasp on. Now all three have it."""
    proc = _command(tmp_path, ["plugins"], sig, "gentlegrasp.cli", "import")
    _ended_by(proc, sig)
    assert proc.stdout == ""


#: `run` on the repository's pipeline config, signalled while its pipeline is built (before
#: the output folder; its plugins imported, the simulator started)
RUN = ["run", str(REPO / "configs" / "pipeline.yaml"), "--out", "out"]
BUILD = "gentlegrasp.pipeline:Pipeline.from_config"


@pytest.mark.parametrize(
    ("argv", "sig"),
    [
        (RUN, "SIGTERM"),
        (RUN, "SIGHUP"),
        (["demo", "--item", "snack_box", "--poses", "1", "--out", "out"], "SIGTERM"),
    ],
    ids=["run-TERM", "run-HUP", "demo-TERM"],
)
def test_sigterm_or_sighup_before_the_output_folder_is_its_line(
    tmp_path: Path, argv: list[str], sig: str
) -> None:
    """Was (review 30 D1): SIGTERM / SIGHUP raised `terminated` only while the output folder
    was built (or a worker pool ran); before it, most of `run`, `detect` and `demo`, they
    killed the command without a line (-15 / -1). Now through the whole command; nothing is
    written."""
    proc = _command(tmp_path, argv, sig, BUILD, "before")
    _ended_by(proc, sig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bin", "site"]  # no OUT, no .tmp


def test_sigterm_inside_a_finalizer_still_ends_the_command(tmp_path: Path) -> None:
    """Was (found while fixing review 30 D1): SIGTERM while the main thread ran a ``__del__``
    (pybullet's ``BulletClient.__del__`` at the end of `run`: 3 of 4 tries) raised
    `Terminated` there, which Python prints as "Exception ignored in ..." with a traceback and
    drops: the command went on and exited 0. Now the signal is sent again until it lands
    outside the finalizer, and the command ends with its line, 143; nothing is written."""
    proc = _command(tmp_path, RUN, "SIGTERM", BUILD, "in_del")
    _ended_by(proc, "SIGTERM")
    assert "Exception ignored" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bin", "site"]


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
@pytest.mark.parametrize("when", ["after", "atexit"])
def test_a_signal_in_the_exit_after_success_is_its_line(
    tmp_path: Path, sig: str, when: str
) -> None:
    """Was (review 30 D3): after the command's result was complete the default dispositions
    were back (Ctrl-C's KeyboardInterrupt), and a signal in the exit (once `main()` returned,
    in an ``atexit`` function) ended it by the signal, -15 / -1, or with a traceback. Now its
    line and 130 / 143 / 129, as during the command (README: the signal paragraph); the
    output stays complete."""
    proc = _command(tmp_path, ["validate", str(REPO / "configs" / "pipeline.yaml")], sig,
                    "gentlegrasp.cli:main", when)  # fmt: skip
    _ended_by(proc, sig)
    assert proc.stdout.strip(), proc.stdout  # validate's report was printed whole


def test_the_interpreter_teardown_is_skipped_after_success(tmp_path: Path) -> None:
    """Past the last ``atexit`` function the interpreter resets every Python handler to the
    default, so a signal in its teardown (0.1 s and more with torch and a simulator) killed
    the command (-15). After a success the process now ends there with its status, 0: a
    ``__del__`` left for the teardown, which would signal, is not run."""
    proc = _command(tmp_path, ["validate", str(REPO / "configs" / "pipeline.yaml")], "SIGTERM",
                    "", "teardown")  # fmt: skip
    assert (proc.returncode, proc.stderr) == (0, ""), (proc.returncode, proc.stderr)
    assert proc.stdout.strip()
