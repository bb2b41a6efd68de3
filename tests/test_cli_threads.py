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


def test_main_sets_it_before_a_command_imports_torch(tmp_path):
    """End to end in a fresh interpreter: after main() has run a command, the variable is
    PASSIVE at the moment torch first loads (here: the probe's own import, as a plugin would)."""
    probe = (
        "import os, sys, builtins\n"
        "seen = {}\n"
        "real = builtins.__import__\n"
        "def hook(name, *a, **k):\n"
        "    if name == 'torch' and 'torch' not in sys.modules:\n"
        "        seen['policy'] = os.environ.get('OMP_WAIT_POLICY')\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = hook\n"
        "from gentlegrasp.cli import main\n"
        "try:\n"
        "    main(['plugins'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "import torch\n"
        "print('POLICY', seen.get('policy', 'torch was loaded before main'))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120
    )
    assert "POLICY PASSIVE" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]
