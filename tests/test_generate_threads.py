"""``generate`` lets Mesa's llvmpipe rasterise in the calling thread (``LP_NUM_THREADS=0``) in the
processes that render, unless the user chose a thread count."""

from __future__ import annotations

import os
import subprocess
import sys
import types

import pytest

from gentlegrasp import dataset, plugins
from gentlegrasp.dataset import GenerateArgs


class _Registry:
    """Records ``LP_NUM_THREADS`` when the backend is made (the GL context comes after)."""

    def __init__(self) -> None:
        self.seen: list[str | None] = []

    def create(self, kind: str, name: str, config: dict, where: str = "") -> object:
        self.seen.append(os.environ.get("LP_NUM_THREADS"))
        return types.SimpleNamespace(close=lambda: None)


@pytest.fixture
def registry(monkeypatch):
    reg = _Registry()
    monkeypatch.setattr(plugins, "get_registry", lambda: reg)
    yield reg
    dataset._WORKER.clear()


def test_worker_init_sets_zero_before_the_backend_is_made(monkeypatch, registry):
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    dataset._worker_init(GenerateArgs(backend="mujoco", split="train", scenes=1))
    assert registry.seen == ["0"]


def test_the_users_thread_count_is_kept(monkeypatch, registry):
    monkeypatch.setenv("LP_NUM_THREADS", "3")
    dataset._worker_init(GenerateArgs(backend="mujoco", split="train", scenes=1))
    assert registry.seen == ["3"]


#: renders one frame (through generate, or through a backend made directly) and prints the
#: names of this process's threads: llvmpipe's rasteriser threads are named llvmpipe-N
_PROBE = r"""
import sys, tempfile
from pathlib import Path
via = sys.argv[1]
if via == "generate":
    from gentlegrasp.dataset import GenerateArgs, generate
    with tempfile.TemporaryDirectory() as tmp:
        generate(GenerateArgs(backend="mujoco", split="train", scenes=1, size=32, mode="table",
                              items_per_scene=1), Path(tmp) / "ds", progress=False)
else:
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.types import SceneSpec
    from gentlegrasp.world import sr305_intrinsics
    be = get_registry().create("backends", "mujoco", {})
    be.reset(SceneSpec(mode="table", split="train", num_items=1, seed=0))
    be.render(sr305_intrinsics(32, 32), be.observation_pose())
import os
names = [Path(p, "comm").read_text().strip() for p in Path("/proc/self/task").iterdir()]
print("LP", os.environ.get("LP_NUM_THREADS"), "RASTERISERS",
      sum(n.startswith("llvmpipe") for n in names))
"""


def _rasterisers(via: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
    env["MUJOCO_GL"] = "egl"
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, via], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="Mesa uses no threads on one CPU")
def test_generate_renders_without_rasteriser_threads_end_to_end():
    """In a fresh interpreter with the variable unset: a backend made directly gets Mesa's
    default (one rasteriser thread per CPU, the control), the same frame drawn by generate none
    (the variable reached Mesa before its first GL context), and the caller's environment is
    as before once generate returns (the variable does not leak into what it starts later)."""
    lp, n = _rasterisers("direct").split()[1::2]
    assert lp == "None" and int(n) >= 2
    assert _rasterisers("generate") == "LP None RASTERISERS 0"
