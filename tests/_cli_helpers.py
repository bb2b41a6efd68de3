"""Run gentlegrasp's console entry point in-process or in a subprocess, for the CLI tests."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from gentlegrasp.cli import main

REPO = Path(__file__).resolve().parents[1]


def run_main(args: list[Any], capsys: Any) -> tuple[int, str, str]:
    """``main(args)`` in this process; returns (exit status, stdout, stderr). Any exception
    other than SystemExit escapes and fails the test with its traceback."""
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


def run_with_detect(args: list[Any], monkeypatch: Any, capsys: Any) -> tuple[int, str, str]:
    """:func:`run_main` with the fge plugin's ``detect`` on the root CLI (other tests may have
    loaded the root CLI against a registry without the fge plugin)."""
    from gentlegrasp.cli import cli
    from gentlegrasp_fge._detect import detect_command

    monkeypatch.setitem(cli.commands, "detect", detect_command)
    return run_main(args, capsys)


def detect_candidates(args: list[Any], out: Path, monkeypatch: Any, capsys: Any) -> dict:
    """``ARGS --out OUT`` (a ``detect`` command line) that must succeed; the ``candidates.json``
    it wrote."""
    code, _, err = run_with_detect([*args, "--out", out], monkeypatch, capsys)
    assert code == 0, err
    return json.loads((out / "candidates.json").read_text())


def error_line(code: int, out: str, err: str) -> str:
    """The one ``error:`` line (either case) of a rejected command (exit 2, no traceback)."""
    assert code == 2, f"exit {code}\nstdout: {out}\nstderr: {err}"
    assert "Traceback" not in out + err
    lines = [ln for ln in err.splitlines() if ln.lower().startswith("error:")]
    assert len(lines) == 1, err
    return lines[0]


def checkout_env(**extra: str) -> dict[str, str]:
    """``os.environ`` plus ``extra``, with this checkout's code (``core`` and every plugin
    folder) first on ``PYTHONPATH`` and the caller's ``PYTHONPATH`` after it: for subprocesses
    that must run the code under test."""
    env = dict(os.environ, **extra)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO / "core")]
        + [str(p) for p in sorted((REPO / "plugins").iterdir()) if p.is_dir()]
        + [env.get("PYTHONPATH", "")]
    )
    return env


def benchmark_script(name: str, argv: list[str]) -> subprocess.CompletedProcess[str]:
    """``benchmarks/NAME ARGV`` in a subprocess with this checkout's code on its path
    (:func:`checkout_env`), not raising on failure."""
    return subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / name), *argv],
        capture_output=True, text=True, timeout=120, check=False, env=checkout_env(),
    )  # fmt: skip


#: run by :func:`refused_before_torch`: the console entry point, then its exit status and
#: whether it imported torch
NO_TORCH_PROBE = """
import sys
from gentlegrasp.cli import main
try:
    main(sys.argv[1:])
except SystemExit as e:
    print("exit", e.code)
print("torch imported:", "torch" in sys.modules)
"""


def refused_before_torch(args: list[str]) -> subprocess.CompletedProcess:
    """``gentlegrasp ARGS`` in a fresh interpreter (this checkout's code), asserted to exit with
    status 2 without importing torch (checked by module, not by a timer); the finished process
    (``stderr``: its message)."""
    proc = subprocess.run(
        [sys.executable, "-c", NO_TORCH_PROBE, *args],
        capture_output=True,
        text=True,
        env=checkout_env(),
        timeout=120,
    )
    assert proc.stdout.splitlines() == ["exit 2", "torch imported: False"], proc
    return proc


#: The fake world's smallest `gentlegrasp run` config (the ``registry`` fixture's plugins).
FAKE_RUN_YAML = """\
backend: {type: fake}
sensor: {type: fake_cam, width: 64, height: 48}
estimator: {type: constant, value: 0.4}
scorer: {type: highest}
scene: {mode: table, seed: 1}
"""


#: A small `gentlegrasp run` pipeline: PyBullet, 96 x 96 SR305, oracle map, the re-rank scorer
#: compared with FGE, one executed grasp on an unknown item (shared by the demo and viewer tests).
RUN_PIPELINE_YAML = """
backend: {type: pybullet}
sensor: {type: sr305, width: 96, height: 96}
estimator: {type: ground_truth}
scorer: {type: stiffness_fge, contact_source: segmentation, single_score: graspability,
         rerank: mean_stiffness, rerank_pool: 10, orientations: 8}
compare:
  fge: {type: fge, contact_source: segmentation, orientations: 8}
scene: {mode: table, split: unknown, seed: 0}
execute: {enabled: true, force: 62.5}
"""


@contextlib.contextmanager
def reaped(p: subprocess.Popen) -> Any:
    """Run the block, then kill ``p`` if it is still running (a failed assertion must not leave
    a served viewer or a command behind)."""
    try:
        yield p
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate(timeout=10)


def on_a_terminal(
    argv: list[Any],
    env: dict[str, str],
    *,
    stdout_too: bool = False,
    cwd: Any = None,
    timeout: float = 300,
) -> tuple[int, str, str]:
    """Runs ``argv`` with stderr (and with ``stdout_too`` stdout) on a pseudo-terminal, else
    stdout a pipe: (status, stdout from the pipe or "", what the terminal showed). The terminal
    is read on a thread, so that neither side blocks the other."""
    import threading

    leader, follower = os.openpty()
    shown = bytearray()

    def read() -> None:
        try:
            while chunk := os.read(leader, 65536):
                shown.extend(chunk)
        except OSError:  # EIO: the other end is closed
            pass

    out = follower if stdout_too else subprocess.PIPE
    with subprocess.Popen(argv, stdout=out, stderr=follower, env=env, cwd=cwd) as p:
        os.close(follower)
        t = threading.Thread(target=read, daemon=True)
        t.start()
        stdout = "" if p.stdout is None else p.stdout.read().decode()
        code = p.wait(timeout=timeout)
        t.join(timeout=10)
    os.close(leader)
    return code, stdout, shown.decode(errors="replace")
