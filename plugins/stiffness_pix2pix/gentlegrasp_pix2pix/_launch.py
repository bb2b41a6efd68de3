"""How this process was launched (torchrun or not), without importing torch: the command line
decides from it which process writes the run folder, and so takes its lock, before torch is
imported (``_dist`` re-exports these)."""

from __future__ import annotations

import os
from collections.abc import Mapping

__all__ = ["TORCHRUN_ENV", "launched_by_torchrun", "writes_run_folder"]

#: torchrun's variables that a worker process needs
TORCHRUN_ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def launched_by_torchrun(env: Mapping[str, str] | None = None) -> bool:
    """Whether this process runs under torchrun (all of :data:`TORCHRUN_ENV` are set)."""
    env = os.environ if env is None else env
    return all(k in env for k in TORCHRUN_ENV)


def writes_run_folder(env: Mapping[str, str] | None = None) -> bool:
    """Whether this process writes the run folder: a process not started by torchrun (it
    trains alone; ``--ddp`` outside torchrun is refused before anything is written), or the
    global rank 0 of a torchrun job (training joins the process group exactly when launched by
    torchrun, and its rank 0 is torchrun's ``RANK`` 0). The other ranks only train."""
    env = os.environ if env is None else env
    return not launched_by_torchrun(env) or env["RANK"] == "0"
