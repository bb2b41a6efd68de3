"""Ctrl-C while the ``gentlegrasp`` command is still starting (importing, before
:func:`gentlegrasp.cli.main` handles errors): one line ``interrupted`` and exit status 130
instead of a ``KeyboardInterrupt`` traceback from somewhere in an import.

Installed only when the process is the command (``gentlegrasp ...`` or ``python -m gentlegrasp``),
never for a program or notebook that imports the package; ``main()`` puts Python's own handler
back once its error handling is in place.

Also registered here, first of all ``atexit`` functions so that it runs last (in every
process, where it does nothing unless :func:`gentlegrasp.cli.main` ends the command on a
signal): :func:`_last_at_exit`, which ends such a command with its status before the
interpreter's teardown, where a repeated signal killed it (see :func:`ending_on_a_signal`)."""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys


def _interrupted(_signum: int, _frame: object) -> None:
    os.write(2, b"interrupted\n")
    os._exit(130)


def _is_the_command() -> bool:
    argv0 = sys.argv[0] if sys.argv else ""
    if argv0 == "-m":  # `python -m ...` while the package is imported: which module?
        orig = list(getattr(sys, "orig_argv", []))
        return "-m" in orig and orig[orig.index("-m") + 1 :][:1] == ["gentlegrasp"]
    return os.path.basename(argv0).removesuffix(".exe") == "gentlegrasp"


def in_the_command() -> bool:
    """Whether this is the command's own process, running it (the console script, or
    ``python -m gentlegrasp`` once ``__main__`` runs), not a program that imports the package
    nor one of the command's worker processes."""
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        return False
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return _is_the_command() or getattr(spec, "name", "") == "gentlegrasp.__main__"


def install() -> None:
    if _is_the_command() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)


def uninstall() -> None:
    """Back to Python's handler (``KeyboardInterrupt``), where :func:`install` set ours."""
    if signal.getsignal(signal.SIGINT) is _interrupted:
        signal.signal(signal.SIGINT, signal.default_int_handler)


#: whether the command ends on a signal (:func:`ending_on_a_signal`)
_ending: int | None = None


def ending_on_a_signal(status: int) -> None:
    """The command ends on a signal with ``status`` (:func:`gentlegrasp.cli.main`, which has
    set handlers that end the process with it on a repeat): the last ``atexit`` function ends
    the process with it (:func:`_last_at_exit`), and the known race of a stopped worker pool
    at exit prints nothing (:func:`_quiet_pool_exit_race`)."""
    global _ending, _previous_unraisable
    _ending = status
    if sys.unraisablehook is not _quiet_pool_exit_race:
        _previous_unraisable = sys.unraisablehook
        sys.unraisablehook = _quiet_pool_exit_race


_previous_unraisable = sys.unraisablehook


def _is_pool_exit_race(exc: BaseException | None, tb: object) -> bool:
    """``exc`` is ``OSError(EBADF)`` or ``OSError("handle is closed")`` raised through
    ``concurrent.futures.process._python_exit``:
    at interpreter exit it wakes each pool's manager thread without the lock that the thread
    closes the wake-up pipe under, so a pool whose thread is ending then writes to a closed
    pipe (CPython 3.11; the lock came with gh-125451 in 3.12 / 3.13)."""
    import errno

    if not isinstance(exc, OSError):
        return False
    if exc.errno != errno.EBADF and str(exc) != "handle is closed":  # the two ways it shows
        return False  # (a closed fd; multiprocessing's check of a closed Connection)
    while tb is not None:
        code = tb.tb_frame.f_code  # type: ignore[attr-defined]
        path = code.co_filename.replace("\\", "/")
        if code.co_name == "_python_exit" and path.endswith("concurrent/futures/process.py"):
            return True
        tb = tb.tb_next  # type: ignore[attr-defined]
    return False


def _quiet_pool_exit_race(unraisable: object) -> None:
    """``sys.unraisablehook`` once the command ends on a signal: the worker pools were
    stopped, and the interpreter's threading shutdown raising :func:`_is_pool_exit_race` is
    the CPython race, not an error of the command, so it is not printed after the command's
    one line (seen once in CI: ``terminated`` then ``Exception ignored in: <module
    'threading'>`` and an ``OSError: [Errno 9] Bad file descriptor`` traceback). Everything
    else goes to the hook that was set before."""
    exc = getattr(unraisable, "exc_value", None)
    if _ending is not None and _is_pool_exit_race(exc, getattr(unraisable, "exc_traceback", None)):
        return
    _previous_unraisable(unraisable)  # type: ignore[arg-type]


def _last_at_exit() -> None:
    """After every other ``atexit`` function, when the command ends on a signal: stdout /
    stderr flushed, then ``os._exit`` with the command's status, skipping the interpreter's
    finalization. That finalization (module teardown and ``__del__`` methods: 0.1 s and more
    with the simulators and torch loaded, and a simulator's GL teardown can hang) puts the
    default disposition back for every signal with a Python handler, so a repeat there ended
    the process by the signal (status -15 / -2 to a Python caller) instead of the line's 143 /
    130; ignoring the signals instead (the first fix) made a hang there unkillable but by
    SIGKILL (review 18 D1). Until here a repeat cuts the exit short with the status (a thread
    joined at shutdown, a plugin's ``atexit`` that hangs). The price: ``atexit`` functions
    registered before gentlegrasp was imported (a sitecustomize's, coverage's) do not run on
    such an exit."""
    if _ending is None:
        return
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed or broken stream: exit anyway
            stream.flush()
    os._exit(_ending)


install()
atexit.register(_last_at_exit)  # first registered: run last (atexit runs them in reverse)
