"""`generate --workers N` stops at once on Ctrl-C / SIGTERM / SIGHUP, also while a worker is slow.

The command is started as the console script with a third-party backend (PyBullet, installed
through a dist-info entry point) whose second ``reset`` in a process sleeps two minutes.
Before: SIGTERM or SIGHUP to the main process killed it (status -15 / -1, no line, a
resource_tracker "leaked semaphore objects" warning; the workers died through
``_die_with_parent`` and left their half-written sample folders); SIGINT waited for the
sleeping worker; with one worker SIGTERM gave -15.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _signal_helpers import install_plugin, interrupt, plugin_env, run_to_the_end

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")

SLOW_BACKEND = """
    import atexit
    import multiprocessing
    import os
    import time

    from gentlegrasp import hookimpl
    from gentlegrasp_pybullet._backend import PyBulletBackend
    from gentlegrasp_pybullet._config import PyBulletConfig

    if os.environ.get("GG_TEST_SLOW_EXIT") and multiprocessing.parent_process() is None:
        atexit.register(time.sleep, 1.5)  # the main process takes its time to exit


    class _SlowTeardown:
        '''Deleted in the interpreter's module teardown, after the atexit functions: takes
        0.4 s there (torch's and the simulators' teardown takes 0.1 s and more) and writes
        $GG_TEST_SLOW_TEARDOWN (a file) first, so a test sees whether the teardown ran.'''

        def __init__(self):
            self.sleep = time.sleep  # the module's globals may be gone by then
            self.mark = os.environ["GG_TEST_SLOW_TEARDOWN"]

        def __del__(self):
            with open(self.mark, "w") as f:
                f.write("ran")
            self.sleep(0.4)


    if os.environ.get("GG_TEST_SLOW_TEARDOWN") and multiprocessing.parent_process() is None:
        _slow_teardown = _SlowTeardown()


    class SlowPyBullet(PyBulletBackend):
        '''PyBullet; with GG_TEST_SLOW_DIR set, every reset after a process's first writes
        DIR/sleeping-PID and sleeps for two minutes; with GG_TEST_DIE set, it kills its own
        process instead.'''

        resets = 0

        def reset(self, scene):
            SlowPyBullet.resets += 1
            if os.environ.get("GG_TEST_DIE") and SlowPyBullet.resets > 1:
                os.kill(os.getpid(), 9)
            where = os.environ.get("GG_TEST_SLOW_DIR")
            if where and SlowPyBullet.resets > 1:
                open(os.path.join(where, f"sleeping-{os.getpid()}"), "w").close()
                time.sleep(120)
            return super().reset(scene)


    def _make(config):
        return SlowPyBullet(config)


    @hookimpl
    def register_backends(register):
        register("slow_pybullet", _make, config=PyBulletConfig, description="slow PyBullet")
"""


@pytest.fixture(scope="module")
def tools(tmp_path_factory) -> dict[str, Path]:
    return install_plugin(tmp_path_factory.mktemp("gensig"), "gg_slow_backend", SLOW_BACKEND)


def _argv(tools: dict[str, Path], out: Path, workers: int) -> list[str]:
    return [
        sys.executable, str(tools["command"]), "generate", "--backend", "slow_pybullet",
        "--scenes", "3", "--size", "128", "--items-per-scene", "2",
        "--workers", str(workers), "--no-progress", "--out", str(out),
    ]  # fmt: skip


def _samples(out: Path) -> dict[str, dict[str, bytes]]:
    """Every entry of ``samples/`` (hidden ones too), with its files' bytes."""
    d = out / "samples"
    if not d.is_dir():
        return {}
    return {
        p.name: {f.name: f.read_bytes() for f in sorted(p.iterdir())} if p.is_dir() else {}
        for p in sorted(d.iterdir())
    }


def _interrupt(tools, tmp_path, *, workers: int, signum: int, group: bool, again=None, **env):
    out, slow = tmp_path / "ds", tmp_path / "slow"
    slow.mkdir()
    finished = 2 if workers == 2 else 1  # each worker's first scene is fast

    def ready() -> bool:
        done = [n for n in _names(out) if not n.startswith(".")]
        return len(done) >= finished and any(slow.iterdir())

    got = interrupt(
        _argv(tools, out, workers),
        plugin_env(tools, GG_TEST_SLOW_DIR=str(slow), **env),
        tmp_path,
        ready=ready,
        snapshot=lambda: _samples(out),
        signum=signum,
        group=group,
        again=again,
    )
    return got, out


def _names(out: Path) -> list[str]:
    try:
        return [p.name for p in (out / "samples").iterdir()]
    except FileNotFoundError:
        return []


@pytest.mark.parametrize(
    "signum, group, status, line",
    [
        (signal.SIGINT, False, 130, "interrupted"),
        (signal.SIGTERM, False, 143, "terminated"),
        (signal.SIGHUP, False, 129, "terminated"),
        (signal.SIGINT, True, 130, "interrupted"),
    ],
    ids=["sigint-main", "sigterm-main", "sighup-main", "ctrl-c-group"],
)
def test_two_workers_stop_at_once_and_keep_the_finished_samples(
    tools, tmp_path, signum, group, status, line
):
    got, out = _interrupt(tools, tmp_path, workers=2, signum=signum, group=group)
    assert got.rc == status, (got.rc, got.stdout, got.stderr)
    assert got.took < 3.0
    # once: not also from each worker; no traceback, no resource_tracker warning
    assert got.stderr == f"{line}\n", got.stderr
    assert "Traceback" not in got.stdout
    assert got.left == {}, "a worker or the resource tracker outlived the command"
    at_exit = got.at_exit
    # the first scene of each worker (which ones depends on the order they start), no .tmp-*
    assert len(at_exit) == 2 and set(at_exit) < {"000000", "000001", "000002"}, sorted(at_exit)
    assert all(len(files) == 6 for files in at_exit.values())
    assert _samples(out) == at_exit  # nothing written after the command ended
    if signum == signal.SIGINT and not group:
        # the same command without the slow backend finishes the missing sample only
        r = subprocess.run(
            _argv(tools, out, 2), capture_output=True, text=True, env=plugin_env(tools), timeout=240
        )
        assert r.returncode == 0, r.stderr
        now = _samples(out)
        assert sorted(now) == ["000000", "000001", "000002"]
        assert {n: now[n] for n in at_exit} == at_exit  # kept, not redone
        assert json.loads((out / "dataset.json").read_text())["scenes"] == 3


def test_one_worker_sigterm_is_one_line_and_143(tools, tmp_path):
    got, _ = _interrupt(tools, tmp_path, workers=1, signum=signal.SIGTERM, group=False)
    assert (got.rc, got.stderr) == (143, "terminated\n"), (got.rc, got.stdout, got.stderr)
    assert got.took < 3.0 and got.left == {}
    assert sorted(got.at_exit) == ["000000"]


def test_a_second_sighup_while_it_exits_keeps_129_and_one_line(tools, tmp_path):
    """The main process exits slowly after its line (a plugin's ``atexit``) and is sent SIGHUP
    again meanwhile. Before: ended by the signal (status -1)."""
    got, out = _interrupt(
        tools, tmp_path, workers=2, signum=signal.SIGHUP, group=False,
        again=lambda: "terminated\n" in (tmp_path / "stderr").read_text(),
        GG_TEST_SLOW_EXIT="1",
    )  # fmt: skip
    assert got.resent
    assert (got.rc, got.stderr) == (129, "terminated\n"), (got.rc, got.stdout, got.stderr)
    assert got.took < 4.0 and got.left == {}
    assert len(got.at_exit) == 2 and _samples(out) == got.at_exit


@pytest.mark.parametrize(
    "signum, delay, status, line",
    [
        (signal.SIGTERM, 0.02, 143, "terminated"),
        (signal.SIGTERM, 0.1, 143, "terminated"),
        (signal.SIGINT, 0.05, 130, "interrupted"),
        (signal.SIGINT, 0.25, 130, "interrupted"),
    ],
)
def test_a_second_signal_soon_after_the_first_keeps_the_status_and_the_line(
    tools, tmp_path, signum, delay, status, line
):
    """The signal sent again ``delay`` s after the first (a second Ctrl-C / ``kill``), while the
    command ends or after. Before: 0.02-0.25 s later it died by the signal (status -15 / -2)
    after its line, in the interpreter's teardown (0.12 s with PyBullet here; made 0.4 s long
    by the plugin), which puts the default disposition back for Python handlers; with the
    signals ignored there instead (the first fix), a teardown that hangs was unkillable but by
    SIGKILL (review 18 D1). Now the last atexit function ends the process with the status:
    the teardown never runs (the plugin's mark is not written), the status and line stay."""
    sent = []

    def again() -> bool:  # first called right after the first signal
        sent.append(time.monotonic())
        return sent[-1] - sent[0] >= delay

    got, out = _interrupt(
        tools, tmp_path, workers=1, signum=signum, group=False, again=again,
        GG_TEST_SLOW_TEARDOWN=str(tmp_path / "teardown-ran"),
    )  # fmt: skip
    assert (got.rc, got.stderr) == (status, f"{line}\n"), (got.rc, got.stdout, got.stderr)
    assert not (tmp_path / "teardown-ran").exists()  # ended before the interpreter's teardown
    assert got.left == {}
    # the finished sample, whole, and nothing half-written (no .tmp-*)
    assert sorted(got.at_exit) == ["000000"] and len(got.at_exit["000000"]) == 6
    assert _samples(out) == got.at_exit


def test_a_worker_that_dies_is_one_line_and_the_others_are_ended(tools, tmp_path):
    out = tmp_path / "ds"
    rc, stdout, stderr, left = run_to_the_end(
        _argv(tools, out, 2), plugin_env(tools, GG_TEST_DIE="1")
    )
    assert rc == 1, (stdout, stderr)
    assert stderr.startswith("error: generate: a worker process died abruptly"), stderr
    assert len(stderr.splitlines()) == 1 and "Traceback" not in stdout + stderr
    assert left == {}
    names = _names(out)
    assert not [n for n in names if n.startswith(".")], names
    assert 1 <= len(names) <= 2  # the finished ones, kept
