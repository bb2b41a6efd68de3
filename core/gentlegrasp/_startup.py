"""Ctrl-C while the ``gentlegrasp`` command is still starting (importing, before
:func:`gentlegrasp.cli.main` handles errors): one line ``interrupted`` and exit status 130
instead of a ``KeyboardInterrupt`` traceback from somewhere in an import.

Installed only when the process is the command (``gentlegrasp ...`` or ``python -m gentlegrasp``),
never for a program or notebook that imports the package; ``main()`` puts Python's own handler
back once its error handling is in place."""

from __future__ import annotations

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


def install() -> None:
    if _is_the_command() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)


def uninstall() -> None:
    """Back to Python's handler (``KeyboardInterrupt``), where :func:`install` set ours."""
    if signal.getsignal(signal.SIGINT) is _interrupted:
        signal.signal(signal.SIGINT, signal.default_int_handler)


install()
