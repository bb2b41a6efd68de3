"""`evaluate grasps` stops at once on Ctrl-C / SIGTERM, also while a plugin is slow in a worker.

The command is started as the console script (argv[0] ``.../gentlegrasp``, as installed) with a
third-party estimator, installed through a dist-info entry point, whose second call in a
process sleeps two minutes. Before: SIGINT to the main process alone left it waiting for that
call; SIGTERM killed it (status -15, no line) and left the workers (one later wrote its scene
after the command had ended) and the resource tracker running; a Ctrl-C to the whole group
printed ``interrupted`` three times (each worker too); with one worker SIGTERM gave -15.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from _cli_helpers import checkout_env
from _signal_helpers import install_plugin, interrupt, plugin_env, run_to_the_end

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")

SLOW_PLUGIN = """
    import atexit
    import multiprocessing
    import os
    import signal
    import time

    import numpy as np
    from gentlegrasp import StiffnessMap, hookimpl

    if os.environ.get("GG_TEST_SLOW_EXIT") and multiprocessing.parent_process() is None:
        atexit.register(time.sleep, 30)  # an exit that hangs: only the repeat ends it


    def _hold_term(signum, frame):
        open(os.path.join(os.environ["GG_TEST_SLOW_DIR"], f"termed-{os.getpid()}"), "w").close()


    class SlowFlat:
        '''A flat map; with GG_TEST_SLOW_DIR set, every call after a process's first writes
        DIR/sleeping-PID and sleeps for two minutes (with GG_TEST_HOLD_TERM set, a SIGTERM
        meanwhile only writes DIR/termed-PID); with GG_TEST_DIE set, it kills its own process
        instead.'''

        calls = 0

        def __init__(self, config=None):
            pass

        def estimate(self, frame):
            SlowFlat.calls += 1
            if os.environ.get("GG_TEST_DIE") and SlowFlat.calls > 1:
                os.kill(os.getpid(), 9)
            where = os.environ.get("GG_TEST_SLOW_DIR")
            if where and SlowFlat.calls > 1:
                if os.environ.get("GG_TEST_HOLD_TERM"):
                    signal.signal(signal.SIGTERM, _hold_term)
                open(os.path.join(where, f"sleeping-{os.getpid()}"), "w").close()
                time.sleep(120)
            return StiffnessMap(np.full(frame.depth.shape, 0.5, np.float32), source="slow")


    @hookimpl
    def register_stiffness_estimators(register):
        register("slow_flat", SlowFlat, description="flat map, slow after the first call")
"""


@pytest.fixture(scope="module")
def tools(tmp_path_factory) -> dict[str, Path]:
    return install_plugin(tmp_path_factory.mktemp("evsig"), "gg_slow_eval", SLOW_PLUGIN)


def _argv(tools: dict[str, Path], out: Path, workers: int, module: bool = False) -> list[str]:
    """The command line: the console script, or ``python -m gentlegrasp`` with ``module``."""
    run = ["-m", "gentlegrasp"] if module else [str(tools["command"])]
    return [
        sys.executable, *run, "evaluate", "grasps", "--backend", "pybullet",
        "--scenes", "3", "--size", "128", "--scorer", "eq8", "--estimator", "slow_flat",
        "--workers", str(workers), "--no-progress", "--out", str(out),
    ]  # fmt: skip


def _scenes(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "scenes").glob("*"))}


def _interrupt(
    tools, tmp_path, *, workers: int, signum: int, group: bool, again=None, module=False, **env
):
    """Start the command, wait until its finished scenes are on disk and a worker sleeps in the
    plugin, send ``signum`` (to the main process or its group; ``again``: see
    :func:`_signal_helpers.interrupt`); returns what that saw (``at_exit``: the scene files)
    and out."""
    out, slow = tmp_path / "ev", tmp_path / "slow"
    slow.mkdir()
    finished = 2 if workers == 2 else 1  # each worker's first scene is fast
    got = interrupt(
        _argv(tools, out, workers, module),
        plugin_env(tools, GG_TEST_SLOW_DIR=str(slow), **env),
        tmp_path,
        ready=lambda: (
            len(list((out / "scenes").glob("*.json"))) >= finished and any(slow.glob("sleeping-*"))
        ),
        snapshot=lambda: _scenes(out),
        signum=signum,
        group=group,
        again=again,
    )
    if again is not None:
        assert got.resent, (got.rc, got.stderr)  # the second signal was sent
    return got.rc, got.took, got.stdout, got.stderr, got.left, got.at_exit, out


@pytest.mark.parametrize(
    "signum, group, status, line",
    [
        (signal.SIGINT, False, 130, "interrupted"),
        (signal.SIGTERM, False, 143, "terminated"),
        (signal.SIGINT, True, 130, "interrupted"),
    ],
    ids=["sigint-main", "sigterm-main", "ctrl-c-group"],
)
def test_two_workers_stop_at_once_and_keep_the_finished_scenes(
    tools, tmp_path, signum, group, status, line
):
    rc, took, stdout, stderr, left, at_exit, out = _interrupt(
        tools, tmp_path, workers=2, signum=signum, group=group
    )
    assert rc == status, (rc, stdout, stderr)
    assert took < 3.0
    assert stderr == f"{line}\n", stderr  # once: not also from each worker, no traceback
    assert "Traceback" not in stdout
    assert left == {}, "a worker or the resource tracker outlived the command"
    done = sorted(n for n in at_exit if n.endswith(".json"))
    assert len(done) == 2 and not any(n.startswith(".") for n in at_exit), at_exit
    assert _scenes(out) == at_exit  # nothing written after the command ended
    if signum == signal.SIGINT and not group:
        # the same command without the slow plugin continues where it stopped
        r = subprocess.run(
            _argv(tools, out, 2), capture_output=True, text=True, env=plugin_env(tools), timeout=240
        )
        assert r.returncode == 0, r.stderr
        assert "resuming, 2/3 scenes already done" in r.stdout
        now = _scenes(out)
        assert {n: now[n] for n in at_exit} == at_exit  # kept, not redone
        summary = json.loads((out / "summary.json").read_text())
        assert summary["args"]["scenes"] == 3
        assert len((out / "attempts.jsonl").read_text().splitlines()) == 3


def test_one_worker_sigterm_is_one_line_and_143(tools, tmp_path):
    rc, took, stdout, stderr, left, at_exit, _ = _interrupt(
        tools, tmp_path, workers=1, signum=signal.SIGTERM, group=False
    )
    assert (rc, stderr) == (143, "terminated\n"), (rc, stdout, stderr)
    assert took < 3.0 and left == {}
    assert sorted(n for n in at_exit if n.endswith(".json")) == ["000000.json"]


@pytest.mark.parametrize("when", ["stopping-workers", "exiting", "exiting-python-m"])
@pytest.mark.parametrize(
    "signum, group, status, line",
    [(signal.SIGTERM, False, 143, "terminated"), (signal.SIGINT, True, 130, "interrupted")],
    ids=["sigterm-main", "ctrl-c-group"],
)
def test_a_second_signal_while_it_stops_keeps_the_status_and_the_line(
    tools, tmp_path, signum, group, status, line, when
):
    """The same signal again while the workers are being ended (a worker that ignores SIGTERM:
    the 0.5 s before SIGKILL) or while the main process exits after its line (slowly: a plugin's
    ``atexit`` that would take 30 s: the repeat ends it at once, with the status), started as
    the console script or as ``python -m gentlegrasp``. Before, the
    one while exiting ended it by the signal (status -15; for Ctrl-C a ``KeyboardInterrupt``
    traceback from the exit, or -2)."""
    if when == "stopping-workers":
        env = {"GG_TEST_HOLD_TERM": "1"}
        again = lambda: any((tmp_path / "slow").glob("termed-*"))  # noqa: E731
    else:
        env = {"GG_TEST_SLOW_EXIT": "1"}
        again = lambda: f"{line}\n" in (tmp_path / "stderr").read_text()  # noqa: E731
    rc, took, stdout, stderr, left, at_exit, out = _interrupt(
        tools, tmp_path, workers=2, signum=signum, group=group, again=again,
        module=when == "exiting-python-m", **env,
    )  # fmt: skip
    assert (rc, stderr) == (status, f"{line}\n"), (rc, stdout, stderr)
    assert took < 4.0 and left == {}
    assert len([n for n in at_exit if n.endswith(".json")]) == 2
    assert _scenes(out) == at_exit


def test_a_worker_that_dies_is_one_line_and_the_others_are_ended(tools, tmp_path):
    """Before: a BrokenProcessPool traceback."""
    out = tmp_path / "ev"
    rc, stdout, stderr, left = run_to_the_end(
        _argv(tools, out, 2), plugin_env(tools, GG_TEST_DIE="1")
    )
    assert rc == 1, (stdout, stderr)
    assert stderr.startswith("error: evaluate grasps: a worker process died abruptly"), stderr
    assert len(stderr.splitlines()) == 1 and "Traceback" not in stdout + stderr
    assert left == {}
    assert 1 <= len(list((out / "scenes").glob("*.json"))) <= 2  # the finished ones, kept


#: imported by a worker while it starts (unpickling its initializer), where it sends its own
#: process SIGINT: a Ctrl-C that lands during a worker's imports, without a timing race
CTRL_C_AT_START = """
    import os
    import signal

    if os.environ["GG_TEST_MAIN_PID"] != str(os.getpid()):  # in a starting worker
        os.kill(os.getpid(), signal.SIGINT)


    def init():
        pass


    def work(i):
        return i * i
"""

POOL = """
import os
import sys

if __name__ == "__main__":
    os.environ["GG_TEST_MAIN_PID"] = str(os.getpid())
    import gg_ctrl_c_at_start as m
    from gentlegrasp._workers import worker_pool

    with worker_pool(2, m.init, (), m.work, range(4)) as (_, futures):
        print([f.result() for f in futures])
"""


def test_a_ctrl_c_while_a_worker_starts_is_not_its_traceback(tmp_path):
    """Before: multiprocessing's resource tracker, started by the first worker, unblocked
    SIGINT in the main thread, so that worker started with it open: a Ctrl-C during its
    imports was a ``KeyboardInterrupt`` traceback from ``spawn_main`` and a broken pool."""
    (tmp_path / "gg_ctrl_c_at_start.py").write_text(textwrap.dedent(CTRL_C_AT_START))
    (tmp_path / "pool.py").write_text(POOL)
    env = checkout_env()
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env["PYTHONPATH"]])
    rc, stdout, stderr, left = run_to_the_end([sys.executable, str(tmp_path / "pool.py")], env)
    assert (rc, stdout, stderr) == (0, "[0, 1, 4, 9]\n", ""), (rc, stdout, stderr)
    assert left == {}
