"""Ctrl-C, SIGTERM or SIGHUP while the ``gentlegrasp`` command is still starting (importing,
before :func:`gentlegrasp.cli.main` handles errors): one line ``interrupted`` / ``terminated``
and exit status 130 / 143 / 129 instead of a ``KeyboardInterrupt`` traceback from somewhere in
an import, or a death by the signal without a line (review 30 D2: SIGTERM / SIGHUP in the first
~0.5 s of every command). The same handlers end the command once its result is complete
(:func:`exiting`).

Installed only when the process is the command (``gentlegrasp ...`` or ``python -m gentlegrasp``),
never for a program or notebook that imports the package nor in the command's worker processes
(spawned ones import the package with the command's ``sys.argv``); ``main()`` puts Python's
own Ctrl-C handler back once its error handling is in place, and has SIGTERM / SIGHUP raise
:class:`~gentlegrasp.errors.Terminated` through the whole command (:func:`uninstall`). A
signal that was ignored when the command started (``nohup``, ``trap '' HUP``) stays ignored.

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


def _flush_stdio() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed or broken stream: exit anyway
            stream.flush()


def _ended(signum: int, _frame: object) -> None:
    """The command ends on this signal at once: its one line and 128 + the signal."""
    _flush_stdio()
    os.write(2, b"interrupted\n" if signum == signal.SIGINT else b"terminated\n")
    os._exit(128 + signum)


#: the signals that end the command (Ctrl-C, ``kill``, a closed terminal), where they exist
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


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


def launched_as_command() -> bool:
    """Whether the interpreter was started to run the command itself and this is its main
    thread: the outermost frame is the console script's own module (the file ``sys.argv[0]``
    names, called ``gentlegrasp``) or ``python -m gentlegrasp``'s ``runpy`` entry, not a host
    program that set ``sys.argv[0]`` to ``gentlegrasp`` or ran ``gentlegrasp.__main__`` with
    ``runpy.run_module`` (review 32 D1: a pytest process that called ``main()`` so got its
    failing status replaced by 0, a runpy host its atexit work skipped). Stricter than
    :func:`in_the_command`, for what only the command's own process may do to its exit."""
    import threading

    if threading.current_thread() is not threading.main_thread() or not in_the_command():
        return False
    frame = sys._getframe()
    while frame.f_back is not None:
        frame = frame.f_back
    code = frame.f_code
    argv0 = sys.argv[0] if sys.argv else ""
    if code.co_name == "_run_module_as_main":  # python -m: runpy's entry, __main__ is ours
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        if getattr(spec, "name", "") == "gentlegrasp.__main__":
            return True
        # a zip run as the script (pip's / uv's Windows gentlegrasp.exe launcher, a zipapp
        # named gentlegrasp): runpy runs its __main__.py, which lies inside argv[0] (review 33)
        main_file = getattr(sys.modules.get("__main__"), "__file__", None) or ""
        inside = bool(argv0) and main_file.startswith(os.path.join(argv0, ""))
        return inside and _is_the_command()
    if code.co_name != "<module>" or not argv0:
        return False
    with contextlib.suppress(OSError):
        return os.path.samefile(code.co_filename, argv0) and _is_the_command()
    return False


def _is_a_worker() -> bool:
    """A worker process multiprocessing spawned (it imports the package with the command's
    ``sys.argv`` while it starts): the pool stops it with SIGTERM, which must not print."""
    return "--multiprocessing-fork" in getattr(sys, "orig_argv", ())


def _install(untouched: tuple[object, ...]) -> None:
    """:func:`_ended` on each signal whose handler is one of ``untouched``."""
    for sig in _SIGNALS:
        if signal.getsignal(sig) in untouched:
            signal.signal(sig, _ended)


def install() -> None:
    if _is_the_command() and not _is_a_worker():
        _install((signal.default_int_handler, signal.SIG_DFL))  # not SIG_IGN (nohup)


def uninstall(terminate: object = None) -> None:
    """Back to Python's Ctrl-C handler (``KeyboardInterrupt``) where :func:`install` set ours,
    and ``terminate`` (``gentlegrasp.io._raise_terminated``) for SIGTERM / SIGHUP, so that
    they raise :class:`~gentlegrasp.errors.Terminated` wherever the command is (review 30
    D1: before, only inside an output folder's build, the rest of `run`, `detect` and `demo`
    died by the signal without a line); without ``terminate``, their default."""
    for sig in _SIGNALS:
        if signal.getsignal(sig) is _ended:
            back = signal.default_int_handler if sig == signal.SIGINT else terminate
            signal.signal(sig, back if back is not None else signal.SIG_DFL)


#: whether the command ends on a signal (:func:`ending_on_a_signal`)
_ending: int | None = None
#: the status of a command that ends with its result complete (:func:`exiting`)
_exit_status: int | None = None


def exiting(status: int, handlers: tuple[object, ...]) -> None:
    """The command's result is complete and it exits with ``status``: from here a first
    Ctrl-C / SIGTERM / SIGHUP (whose handler is one of ``handlers``, the command's) ends it at
    once with its line and 130 / 143 / 129, as during the command (review 30 D3: in the exit
    the defaults were back and it died by the signal, status -15 / -2, no line), and the last
    ``atexit`` function ends the process with ``status`` before the interpreter's teardown,
    where every Python handler is reset to the default (:func:`_last_at_exit`). Only in the
    command's own process and its main thread (the caller checks)."""
    global _exit_status
    _exit_status = status
    _install(handlers)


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
    """After every other ``atexit`` function, when the command ends on a signal, or with its
    result complete (:func:`exiting`): stdout / stderr flushed, then ``os._exit`` with the
    command's status, skipping the interpreter's finalization. That finalization (module
    teardown and ``__del__`` methods: 0.1 s and more
    with the simulators and torch loaded, and a simulator's GL teardown can hang) puts the
    default disposition back for every signal with a Python handler, so a repeat there ended
    the process by the signal (status -15 / -2 to a Python caller) instead of the line's 143 /
    130; ignoring the signals instead (the first fix) made a hang there unkillable but by
    SIGKILL (review 18 D1). Until here a repeat cuts the exit short with the status (a thread
    joined at shutdown, a plugin's ``atexit`` that hangs). The price: ``atexit`` functions
    registered before gentlegrasp was imported (a sitecustomize's, coverage's) do not run on
    such an exit. After a complete result the same holds (a first signal until here gives its
    line and 130 / 143 / 129, :func:`exiting`; in the teardown it died by the signal), and
    what the teardown would have finalized is not (``__del__`` of objects a plugin leaves to
    it; the commands close their files and stop their workers before) -- unless ``atexit``
    functions were registered before this module (:data:`_EARLIER_AT_EXIT`): then a success
    takes the normal teardown, so that they run."""
    status = _ending
    if status is None and _exit_status is not None and _EARLIER_AT_EXIT == 0:
        status = _exit_status
    if status is None:  # after a success with atexit functions registered before ours (a
        return  # sitecustomize's: subprocess coverage, review 32 D2), the normal teardown
    _flush_stdio()
    os._exit(status)


install()
#: ``atexit`` functions registered before this module (a sitecustomize's, e.g. coverage's
#: subprocess measurement): they would run after :func:`_last_at_exit`, so a success then
#: ends by the interpreter's teardown, not ``os._exit`` (review 32 D2)
_EARLIER_AT_EXIT = getattr(atexit, "_ncallbacks", lambda: 0)()
atexit.register(_last_at_exit)  # first registered: run last (atexit runs them in reverse)
