"""stdout that goes away, and where the progress bars go (review 30 D8 / D9).

A closed pipe (``| head -1``) or a full disk behind ``> FILE`` on stdout must not lose the
work: the command finishes writing its results, then exits 141 (a broken pipe: 128 + SIGPIPE)
or with ``error: cannot write the output to stdout (...)``, status 1, and never blames
``--out`` for stdout's error. Every command draws its progress bar on stderr; stdout holds the
results alone; ``demo`` shows its progress per item and pose on a terminal."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), **extra}


def _cmd(*argv: str) -> list[str]:
    return [sys.executable, "-m", "gentlegrasp", *argv]


def _head_1(argv: list[str], timeout: float = 300) -> tuple[int, str, str]:
    """``argv | head -1``: the first line read, then the pipe closed."""
    with subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), cwd=ROOT
    ) as p:
        first = p.stdout.readline().decode()
        p.stdout.close()
        err = p.stderr.read().decode()
        return p.wait(timeout=timeout), first, err


def test_run_into_a_closed_pipe_finishes_its_output(tmp_path):
    """Before: exit 1, nothing on stderr, no output folder (the whole run lost)."""
    out = tmp_path / "r"
    code, first, err = _head_1(_cmd("run", "configs/pipeline.yaml", "--out", str(out)))
    assert first == "configs/pipeline.yaml: running\n"
    assert code == 141, err
    assert "Traceback" not in err and "error" not in err, err
    result = json.loads((out / "result.json").read_text())
    assert result["chosen"] is not None and (out / "frame.npz").is_file()


def test_demo_into_a_closed_pipe_finishes_its_output(tmp_path):
    """Before: exit 1, nothing on stderr, no demo folder."""
    out = tmp_path / "d"
    argv = _cmd("demo", "--item", "snack_box", "--poses", "1", "--seed", "1", "--out", str(out))
    code, first, err = _head_1(argv)
    assert "snack_box" in first
    assert code == 141, err
    assert "Traceback" not in err and "error" not in err, err
    assert json.loads((out / "demo.json").read_text())["summary"]
    assert (out / "figure6.png").is_file()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_generate_with_stdout_full_does_not_blame_the_disk(tmp_path):
    """Before: ``error: --out X: cannot write the dataset (No space left on device); the
    complete samples are kept, run the same command again to finish``, exit 2, while the dataset
    was complete."""
    out = tmp_path / "g"
    with open("/dev/full", "w") as full:
        r = subprocess.run(
            _cmd("generate", "--backend", "pybullet", "--scenes", "2", "--size", "32",
                 "--out", str(out)),
            stdout=full, stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT, timeout=300,
        )  # fmt: skip
    assert r.returncode == 1, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines[-1] == "error: cannot write the output to stdout (No space left on device)"
    assert "--out" not in r.stderr, r.stderr
    assert sorted(os.listdir(out / "samples")) == ["000000", "000001"]
    assert json.loads((out / "dataset.json").read_text())["intrinsics"]


def test_generate_in_a_pipe_writes_the_results_alone(tmp_path):
    """Before: the bar's final frame was a stdout line in a pipe, among the results."""
    out = tmp_path / "g"
    r = subprocess.run(
        _cmd("generate", "--backend", "pybullet", "--scenes", "2", "--size", "32", "--out",
             str(out)),
        capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [f"{out}: 2 samples (pybullet, train, 32x32)"], r.stdout
    assert r.stderr == "", r.stderr  # no bar where stderr is no terminal either


def _on_a_terminal_stderr(argv: list[str], timeout: float = 300) -> tuple[int, str, str]:
    """Runs ``argv`` with stderr on a pseudo-terminal and stdout a pipe: (status, stdout,
    what the terminal showed)."""
    from _cli_helpers import on_a_terminal

    env = _env(TERM="xterm", COLUMNS="120")
    return on_a_terminal(argv, env, cwd=ROOT, timeout=timeout)


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_demo_shows_progress_per_item_and_pose_on_a_terminal(tmp_path):
    """Before: nothing until the first item's poses were done (``--poses 7``: minutes)."""
    argv = _cmd("demo", "--item", "snack_box", "--item", "flask_bottle", "--poses", "2",
                "--seed", "1", "--no-execute", "--out", str(tmp_path / "d"))  # fmt: skip
    code, stdout, shown = _on_a_terminal_stderr(argv)
    assert code == 0, shown
    for label in ("snack_box (pose 1/2)", "flask_bottle (pose 1/2)", "(pose 2/2)", "4/4"):
        assert label in shown, (label, shown[-2000:])
    assert "\x1b[" not in stdout and "pose 1/2" not in stdout, stdout  # the results alone
    assert stdout.count("mean of stiffness (deformation)") == 4, stdout


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_generate_draws_its_bar_on_stderr(tmp_path):
    out = tmp_path / "g"
    argv = _cmd("generate", "--backend", "pybullet", "--scenes", "2", "--size", "32", "--out",
                str(out))  # fmt: skip
    code, stdout, shown = _on_a_terminal_stderr(argv)
    assert code == 0, shown
    assert "pybullet/train" in shown and "2/2" in shown, shown
    assert stdout.splitlines() == [f"{out}: 2 samples (pybullet, train, 32x32)"], stdout


@pytest.mark.parametrize(
    "argv", [(), ("--help",), ("items",), ("validate", "configs/pipeline.yaml")]
)
def test_a_stdout_closed_at_start_is_one_line_not_a_traceback(argv):
    """``gentlegrasp >&-``: Python starts with ``sys.stdout`` None; every write raised
    AttributeError (a 40-line traceback). Now the lost output is the same line as a full disk,
    status 1."""
    code = (
        "import os, sys; os.close(1); "
        f"os.execv(sys.executable, [sys.executable, '-m', 'gentlegrasp', *{list(argv)!r}])"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT,
        timeout=120,
    )  # fmt: skip
    assert "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1] == (
        "error: cannot write the output to stdout (Bad file descriptor)"
    ), r.stderr
    assert r.returncode == 1


def test_a_file_opened_after_a_closed_stdout_does_not_get_its_descriptor(tmp_path):
    """With descriptor 1 closed at start, the first file the command opens would be given it,
    and a C library's print (pybullet's banner) would land in that file. The guard puts
    /dev/null on it first."""
    code = (
        "import os, sys; os.close(1); sys.stdout = None\n"
        "from gentlegrasp import cli\n"
        "with cli._guarded_streams():\n"
        f"    f = open({str(tmp_path / 'x')!r}, 'w')\n"
        "    print(f.fileno(), os.readlink('/proc/self/fd/1'), file=sys.stderr)\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT,
        timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    fd, target = r.stderr.split()
    assert int(fd) != 1 and target == os.devnull
