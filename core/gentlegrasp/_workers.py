"""Local worker processes of ``generate --workers N`` and ``evaluate grasps --workers N``.

:func:`worker_pool` starts them (spawned, with SIGINT blocked while they start and ignored once
they run: the main process handles Ctrl-C for them, so a Ctrl-C to the whole group prints one
``interrupted``), makes them die with the main process even when it is SIGKILLed
(:func:`die_with_parent`), and on an interruption (``KeyboardInterrupt``,
:class:`~gentlegrasp.errors.Terminated`) ends them at once and waits for them
(:func:`stop_workers`), so nothing they run writes after the command has ended. On an error
(a plugin's, a dead worker) the queued items are cancelled and the running ones finish.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

from .io import _signals_deferred


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def max_local_workers() -> int:
    """The most local worker processes ``--workers`` takes: 64, or the CPU count where more
    (each is a process with its own simulator and models: 100,000 would start as many)."""
    return max(64, os.cpu_count() or 1)


def _watch_parent(parent_pid: int, period_s: float = 0.5) -> None:
    """Exit this process as soon as ``parent_pid`` is no longer its parent (it died)."""
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        threading.Event().wait(period_s)


def die_with_parent(parent_pid: int) -> None:
    """Make this worker process end when the main process dies, even by SIGKILL.

    On Linux the kernel sends SIGKILL (``prctl(PR_SET_PDEATHSIG)``); a daemon thread that polls
    ``os.getppid()`` every 0.5 s covers other systems and the race of a parent that died before
    the ``prctl`` call. Once the workers are gone, multiprocessing's resource tracker sees its
    pipe close and exits too."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def _start_worker(parent_pid: int, init: Callable[..., None], init_args: tuple[Any, ...]) -> None:
    """Initializer of a pool worker: die with the main process, ignore Ctrl-C (it came blocked
    from :func:`sigint_blocked`, so one during the start is dropped here, not a
    ``KeyboardInterrupt`` or a second ``interrupted``), then ``init(*init_args)``."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    init(*init_args)


@contextlib.contextmanager
def sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread while it starts worker processes, which inherit the mask
    (as multiprocessing's resource tracker is started): a Ctrl-C to the whole process group
    while a worker imports is then not handled there. This process still gets it, through
    another thread or when the block ends; its handler is not changed, so none is lost.

    multiprocessing's resource tracker is started first: its start (by the first spawned
    worker otherwise) blocks SIGINT and then *unblocks* it in the calling thread, which undid
    this block, and the workers started with SIGINT open (a Ctrl-C during their imports was
    a ``KeyboardInterrupt`` traceback from each)."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX
        yield
        return
    start_resource_tracker()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


#: the resource tracker's warning after a process that held semaphores (the pool's queues)
#: ended without releasing them, which it then does itself
_TRACKER_LEAK_WARNING = "ignore:resource_tracker:UserWarning"


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (if it is not running) without its warning
    about leaked semaphores. The tracker outlives this process and cleans up what it left;
    when a repeated Ctrl-C / SIGTERM cuts the exit short (``os._exit``, see
    ``gentlegrasp.cli``), the pool's queues still hold their semaphores and the tracker printed
    ``resource_tracker: There appear to be 5 leaked semaphore objects to clean up at shutdown``
    and a source line after the command's one line. The tracker takes this interpreter's
    ``-W`` options (``sys.warnoptions``) when it starts, so the filter is given for its start
    only."""
    from multiprocessing import resource_tracker

    added = _TRACKER_LEAK_WARNING not in sys.warnoptions
    if added:
        sys.warnoptions.append(_TRACKER_LEAK_WARNING)
    try:
        resource_tracker.ensure_running()
    finally:
        if added:
            sys.warnoptions.remove(_TRACKER_LEAK_WARNING)


def stop_workers(pool: ProcessPoolExecutor, grace_s: float = 0.5) -> None:
    """End ``pool`` now, on an interruption: the queued items are cancelled and the worker
    processes are sent SIGTERM (SIGKILL to those still alive after ``grace_s``) and waited
    for, instead of ``shutdown``'s wait for the running items, which a slow plugin can make
    minutes long. The items they ran are lost; the finished ones are on disk. A second
    Ctrl-C / SIGTERM meanwhile is held back until the workers are gone. (``_processes`` is the
    executor's own table of its workers, CPython 3.10-3.14.)"""
    with _signals_deferred():
        _end_processes(pool, grace_s)


def _end_processes(pool: ProcessPoolExecutor, grace_s: float) -> None:
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            with contextlib.suppress(Exception):
                p.kill()
            p.join()
    pool.shutdown(wait=True)  # the executor's thread, which notices the ended workers


@contextlib.contextmanager
def worker_pool(
    workers: int,
    init: Callable[..., None],
    init_args: tuple[Any, ...],
    work: Callable[..., Any],
    items: Iterable[Any],
    *work_args: Any,
) -> Iterator[tuple[ProcessPoolExecutor, list[Future]]]:
    """``workers`` spawned processes, each made with ``init(*init_args)`` (module-level, so
    they pickle), running ``work(item, *work_args)`` for every item; yields the pool and the
    futures, in the order of ``items``. Leaving the block normally waits for the pool; on an
    error the queued items are cancelled and the running ones finish (an interruption
    meanwhile ends them); on an interruption the workers are ended at once
    (:func:`stop_workers`)."""
    pool = None
    try:
        with sigint_blocked():
            pool = ProcessPoolExecutor(
                max_workers=workers,
                mp_context=get_context("spawn"),
                initializer=_start_worker,
                initargs=(os.getpid(), init, init_args),
            )
            # the spawn context starts the workers in submit(), here, in this thread
            futures = [pool.submit(work, item, *work_args) for item in items]
        yield pool, futures
    except Exception:
        if pool is not None:
            try:
                pool.shutdown(wait=True, cancel_futures=True)
            except BaseException:
                stop_workers(pool)
                raise
        raise
    except BaseException:  # Ctrl-C, SIGTERM (Terminated): at once
        if pool is not None:
            stop_workers(pool)
        raise
    pool.shutdown(wait=True)
