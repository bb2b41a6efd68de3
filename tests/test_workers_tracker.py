"""multiprocessing's resource tracker, started by gentlegrasp._workers, stays quiet when a
command's exit is cut short (os._exit after a repeated signal) while its pool's queues still
hold their semaphores, and still cleans them up."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

CORE = str(Path(__file__).resolve().parents[1] / "core")

PROBE = textwrap.dedent(
    """
    import os, sys
    from multiprocessing import get_context, resource_tracker
    from gentlegrasp import _workers
    if sys.argv[1] == "workers":
        _workers.start_resource_tracker()
    else:
        resource_tracker.ensure_running()
    q = get_context("spawn").Queue()  # its lock: a named semaphore the tracker records
    print(q._rlock._semlock.name, flush=True)
    os._exit(0)  # no release, as after a repeated Ctrl-C
    """
)


def _run(how: str) -> tuple[str, str]:
    env = dict(os.environ, PYTHONPATH=CORE + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # the tracker inherits stderr: communicate() returns once it has cleaned up and ended
    p = subprocess.run(
        [sys.executable, "-c", PROBE, how], capture_output=True, text=True, env=env, timeout=60
    )
    assert p.returncode == 0, p.stderr
    return p.stdout.strip(), p.stderr


def test_the_tracker_reports_a_leak_without_the_filter():
    """The probe's premise (the reference): a tracker started plainly prints the warning."""
    _, err = _run("plain")
    assert "leaked semaphore" in err


def test_the_workers_tracker_is_quiet_and_still_cleans_up():
    name, err = _run("workers")
    assert err == ""
    assert name and not Path("/dev/shm", "sem." + name.lstrip("/")).exists()
    # the filter was given for the tracker's start only
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from gentlegrasp import _workers; "
            "_workers.start_resource_tracker(); print(sys.warnoptions)",
        ],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=CORE),
        timeout=60,
    )
    assert out.stdout.strip() == "[]", out
