"""Signalling a ``gentlegrasp`` command that runs worker processes, for the signal tests of
``evaluate grasps`` and ``generate``: the command is started as the installed console script
(argv[0] ``.../gentlegrasp``) in a session of its own, with a test plugin installed through a
dist-info entry point; the processes it leaves are found through ``/proc`` by session."""

from __future__ import annotations

import os
import signal
import subprocess
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from _cli_helpers import checkout_env

#: what the installed console script runs
LAUNCHER = """\
import sys
from gentlegrasp.cli import main
if __name__ == "__main__":
    sys.exit(main())
"""


def install_plugin(root: Path, module: str, source: str) -> dict[str, Path]:
    """``source`` as module ``module`` in ``root/site`` with a dist-info whose entry point
    registers it, and the console script in ``root/bin``: {"site", "command"}."""
    site = root / "site"
    site.mkdir()
    (site / f"{module}.py").write_text(textwrap.dedent(source))
    dist = module.replace("_", "-")
    info = site / f"{module}-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(f"[gentlegrasp]\n{module} = {module}\n")
    (info / "RECORD").write_text("")
    (root / "bin").mkdir()
    (root / "bin" / "gentlegrasp").write_text(LAUNCHER)
    return {"site": site, "command": root / "bin" / "gentlegrasp"}


def plugin_env(tools: dict[str, Path], **extra: str) -> dict[str, str]:
    """The environment of the command: this checkout's code, the test plugin, plugins on."""
    env = checkout_env(**extra)
    env["PYTHONPATH"] = os.pathsep.join([env["PYTHONPATH"], str(tools["site"])])
    env.pop("GENTLEGRASP_DISABLE_PLUGINS", None)
    return env


def session_processes(sid: int) -> dict[int, str]:
    """Live (non-zombie) processes of session ``sid``: {pid: start time}. The command is
    started in a session of its own, which its workers and the resource tracker keep even
    when they outlive it and are reparented."""
    found = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        # after the name: state, ppid, pgrp, session, ..., starttime (22nd field of stat)
        if fields[0] != "Z" and int(fields[3]) == sid:
            found[int(d.name)] = fields[19]
    return found


def kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL what is left of the command's session (only processes the test started, by id)."""
    for pid in session_processes(proc.pid):
        os.kill(pid, signal.SIGKILL)
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@dataclass
class Stopped:
    """What :func:`interrupt` saw: exit status (None: still running 15 s after the signal),
    seconds from the signal to the exit, the output, the live processes of the command's
    session 1 s after the exit, ``snapshot()`` taken at the exit, and whether the signal was
    sent a second time (``again``)."""

    rc: int | None
    took: float
    stdout: str
    stderr: str
    left: dict[int, str]
    at_exit: object
    resent: bool = False


def interrupt(
    argv: list[str],
    env: dict[str, str],
    logs_dir: Path,
    *,
    ready: Callable[[], bool],
    snapshot: Callable[[], object],
    signum: int,
    group: bool,
    again: Callable[[], bool] | None = None,
) -> Stopped:
    """Start ``argv``, wait (up to 240 s) until ``ready()``, send ``signum`` 0.3 s later (to
    the main process, or to its whole group as a Ctrl-C in a terminal does); with ``again``,
    send it once more as soon as ``again()`` holds (checked every 10 ms, up to 10 s)."""
    logs = [(logs_dir / "stdout").open("w+"), (logs_dir / "stderr").open("w+")]
    proc = subprocess.Popen(argv, stdout=logs[0], stderr=logs[1], env=env, start_new_session=True)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and proc.poll() is None and not ready():
            time.sleep(0.05)
        assert proc.poll() is None and ready(), (proc.poll(), read_logs(logs))
        time.sleep(0.3)  # into the slow call
        send = (lambda: os.killpg(proc.pid, signum)) if group else lambda: os.kill(proc.pid, signum)
        send()
        t0 = time.monotonic()
        resent = False
        while again is not None and proc.poll() is None and time.monotonic() - t0 < 10:
            if again():
                send()
                resent = True
                break
            time.sleep(0.01)
        try:
            rc = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            rc = None
        took = time.monotonic() - t0
        at_exit = snapshot()
        time.sleep(1.0)  # a worker left running would still be found; the tracker is gone
        left = session_processes(proc.pid)
        return Stopped(rc, took, *read_logs(logs), left, at_exit, resent)
    finally:
        kill_session(proc)
        for f in logs:
            f.close()


def read_logs(logs) -> tuple[str, str]:
    texts = []
    for f in logs:
        f.flush()
        f.seek(0)
        texts.append(f.read())
    return texts[0], texts[1]


def run_to_the_end(
    argv: list[str], env: dict[str, str], timeout: float = 240
) -> tuple[int, str, str, dict[int, str]]:
    """Run ``argv`` in its own session until it exits: its status, stdout, stderr and the
    processes of its session still alive a second later (none should be)."""
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
        time.sleep(1.0)
        left = session_processes(proc.pid)
    finally:
        kill_session(proc)
    return proc.returncode, stdout, stderr, left
