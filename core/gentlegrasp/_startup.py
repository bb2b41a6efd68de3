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
    the process with it (:func:`_last_at_exit`)."""
    global _ending
    _ending = status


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
