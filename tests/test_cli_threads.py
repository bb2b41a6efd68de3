"""The CLI makes idle OpenMP threads sleep (``OMP_WAIT_POLICY=PASSIVE``) unless the user chose."""

from __future__ import annotations

import os
import subprocess
import sys

from gentlegrasp import cli


def test_passive_policy_is_set_when_torch_is_not_loaded_yet(monkeypatch):
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.delitem(sys.modules, "torch", raising=False)
    cli._passive_omp_threads()
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"


def test_the_users_policy_is_kept(monkeypatch):
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    monkeypatch.delitem(sys.modules, "torch", raising=False)
    cli._passive_omp_threads()
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"


def test_main_sets_it_before_the_command_runs():
    """End to end in a fresh interpreter: the command main() dispatches to imports torch, as a
    plugin would; the variable is already PASSIVE at that import (not only after main returns)."""
    probe = (
        "import os, sys\n"
        "from gentlegrasp import cli\n"
        "seen = {}\n"
        "def command(*a, **k):\n"
        "    seen['policy'] = os.environ.get('OMP_WAIT_POLICY')\n"
        "    seen['torch_before'] = 'torch' in sys.modules\n"
        "    import torch  # noqa: F401\n"
        "    return 0\n"
        "cli.cli.main = command\n"
        "cli.main(['plugins'])\n"
        "print('POLICY', seen.get('policy'), 'TORCH_BEFORE', seen.get('torch_before'))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120
    )
    assert "POLICY PASSIVE TORCH_BEFORE False" in out.stdout, (
        out.stdout[-2000:] + out.stderr[-2000:]
    )
