"""How this process was launched (torchrun or not), without importing torch: the command line
decides from it which process writes the run folder, and so takes its lock, before torch is
imported (``_dist`` re-exports these)."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path

__all__ = ["TORCHRUN_ENV", "launched_by_torchrun", "run_folder_lock", "writes_run_folder"]

#: torchrun's variables that a worker process needs
TORCHRUN_ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def launched_by_torchrun(env: Mapping[str, str] | None = None) -> bool:
    """Whether this process runs under torchrun (all of :data:`TORCHRUN_ENV` are set)."""
    env = os.environ if env is None else env
    return all(k in env for k in TORCHRUN_ENV)


def writes_run_folder(env: Mapping[str, str] | None = None) -> bool:
    """Whether this process writes the run folder, as the command line knows it before torch
    is imported: a process not started by torchrun (the command trains alone; its ``--ddp``
    outside torchrun is refused before anything is written), or the global rank 0 of a
    torchrun job (the command joins the process group exactly when launched by torchrun, and
    its rank 0 is torchrun's ``RANK`` 0). The other ranks only train. ``train(ddp=True)`` in a
    process group its caller set up (``mp.spawn`` + ``init_process_group``, no torchrun
    variables) learns the rank from the group instead (:func:`._train.train`)."""
    env = os.environ if env is None else env
    return not launched_by_torchrun(env) or env["RANK"] == "0"


#: the run folders whose lock this thread holds (resolved paths), for :func:`run_folder_lock`
_held = threading.local()


@contextlib.contextmanager
def run_folder_lock(out: str | Path, *, writes: bool | None = None) -> Iterator[None]:
    """The lock the other commands take on ``out`` (``.OUT.lock``, :func:`gentlegrasp.io.out_lock`),
    held by the process that writes the run folder (:func:`writes_run_folder`) until the run
    ends (a Ctrl-C's checkpoint included): a second ``train`` (the command or the API, in
    another process) or any command writing OUT meanwhile is refused with the one-line
    ``UserError`` ("another gentlegrasp command is writing OUT"). The other ranks of a torchrun
    job write nothing and take none (rank 0 holds it for them). Taken again in the thread that
    holds it (the command line takes it before its checks, then calls ``train()``), the inner
    one is the outer one: a second ``flock`` of the same file would refuse the command itself.
    ``writes``: whether this process writes the run (None: :func:`writes_run_folder`; ``train()``
    passes its process group's answer, rank 0)."""
    if not (writes_run_folder() if writes is None else writes):
        yield
        return
    from gentlegrasp.io import _folder_target, out_lock

    key = str(_folder_target(out, "--out"))  # a one-line error where the cwd is gone
    held: set[str] = _held.__dict__.setdefault("paths", set())
    if key in held:
        yield
        return
    with out_lock(out, "--out"):
        held.add(key)
        try:
            yield
        finally:
            held.discard(key)
