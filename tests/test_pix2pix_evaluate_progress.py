"""`evaluate stiffness` shows its progress bars on a terminal only: with stdout a pipe (``| cat``,
a CI log) each transient bar left an empty line (rich's ``Progress.stop`` ends a
non-interactive display with one), as ``generate`` / ``evaluate grasps`` do not. The bars are
drawn on stderr, as every command's are (review 30 D9); stdout holds the table alone."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from _cli_helpers import checkout_env, on_a_terminal
from test_pix2pix_train import write_dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("evprog")
    (root / "low.yaml").write_text("type: constant\nvalue: 0.2\n")
    return write_dataset(root / "data", n=4)


def _argv(data: Path, out: Path) -> list[str]:
    low = data.parent / "low.yaml"  # two estimators: two progress bars
    return [sys.executable, "-m", "gentlegrasp.cli", "evaluate", "stiffness", "--data", str(data),
            "--out", str(out), "--device", "cpu", "--estimator", "constant", "--estimator",
            str(low)]  # fmt: skip


def test_no_empty_line_when_stdout_is_a_pipe(data, tmp_path):
    proc = subprocess.run(
        _argv(data, tmp_path / "o"), capture_output=True, text=True, env=checkout_env(), timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].strip().startswith(f"stiffness on {data}"), proc.stdout[:300]
    assert "" not in [ln.strip() for ln in lines], proc.stdout
    assert "\x1b[" not in proc.stdout  # no cursor movement either
    assert (tmp_path / "o" / "stiffness_metrics.json").is_file()


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_the_bars_still_show_on_a_terminal(data, tmp_path):
    env = checkout_env(TERM="xterm", COLUMNS="120")
    code, _, shown = on_a_terminal(_argv(data, tmp_path / "o"), env, stdout_too=True)
    assert code == 0, shown
    assert "evaluate constant" in shown and "evaluate low" in shown


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_the_bars_go_to_stderr_and_stdout_keeps_the_table(data, tmp_path):
    """stderr a terminal, stdout a pipe: the bars on the terminal, none of them in the pipe."""
    env = checkout_env(TERM="xterm", COLUMNS="120")
    code, stdout, shown = on_a_terminal(_argv(data, tmp_path / "o"), env)
    assert code == 0, shown
    assert "evaluate constant" in shown and "evaluate low" in shown
    assert "evaluate constant" not in stdout and "\x1b[" not in stdout, stdout
    assert stdout.startswith(f"stiffness on {data}") or f"stiffness on {data}" in stdout
