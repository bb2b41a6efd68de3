"""The CPython 3.11 race at exit after a stopped worker pool: the interpreter's threading
shutdown runs ``concurrent.futures.process._python_exit``, which wakes each pool's manager
thread without the lock the thread closes its wake-up pipe under; once, in CI, a command that
ended on SIGTERM printed ``terminated`` and then ``Exception ignored in: <module 'threading'>``
with an ``OSError: [Errno 9] Bad file descriptor`` traceback. Once the command ends on a
signal (``gentlegrasp._startup.ending_on_a_signal``) that one error is not printed; any other
is. The race itself is provoked here by a wake-up object that raises as the closed pipe did."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PROGRAM = textwrap.dedent(
    """
    import errno, os, sys, threading
    import concurrent.futures.process as cfp
    from gentlegrasp import _startup

    class Wakeup:  # a pool's _ThreadWakeup whose pipe its manager thread has just closed
        def wakeup(self):
            raise {exc}

    manager = threading.Thread(target=lambda: None)
    manager.start()
    manager.join()
    cfp._threads_wakeups[manager] = Wakeup()
    if {ending}:
        _startup.ending_on_a_signal(143)
    os.write(2, b"terminated\\n")
    """
)


def _run(exc: str, ending: bool) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    paths = [os.path.join(ROOT, "core"), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    code = PROGRAM.format(exc=exc, ending=ending)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )


@pytest.mark.parametrize(
    "exc", ['OSError(errno.EBADF, "Bad file descriptor")', 'OSError("handle is closed")']
)
def test_the_pool_exit_race_prints_nothing_after_the_line(exc):
    r = _run(exc, ending=True)
    assert (r.returncode, r.stderr) == (143, "terminated\n"), (r.returncode, r.stderr)


def test_the_same_error_elsewhere_at_exit_is_still_printed():
    """Only through ``_python_exit``: an EBADF from another object at exit (here a
    function on the threading module's own exit list, where the race shows) is printed."""
    code = textwrap.dedent(
        """
        import errno, os, threading
        from gentlegrasp import _startup

        def closing():
            raise OSError(errno.EBADF, "Bad file descriptor")

        threading._register_atexit(closing)
        _startup.ending_on_a_signal(143)
        os.write(2, b"terminated\\n")
        """
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (os.path.join(ROOT, "core"), env.get("PYTHONPATH", "")) if p
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert r.stderr.startswith("terminated\nException ignored in: <module 'threading'"), r.stderr
    assert "in closing" in r.stderr and "[Errno 9] Bad file descriptor" in r.stderr, r.stderr


@pytest.mark.parametrize(
    "exc, ending, shown",
    [
        ('OSError(errno.EBADF, "Bad file descriptor")', False, "[Errno 9] Bad file descriptor"),
        ('OSError(errno.EPIPE, "Broken pipe")', True, "[Errno 32] Broken pipe"),  # another error
        ('ValueError("not the race")', True, "ValueError: not the race"),
    ],
)
def test_anything_else_at_exit_is_still_printed(exc, ending, shown):
    r = _run(exc, ending)
    assert r.stderr.startswith("terminated\nException ignored in: <module 'threading'"), r.stderr
    assert "in _python_exit" in r.stderr and shown in r.stderr, r.stderr
