"""Samples per second per core of ``gentlegrasp generate``, for one or more source trees in one
run (``bench_dataset.py --per-core``).

Each measurement is a fresh Python process pinned to one CPU (``sched_setaffinity``) with every
thread pool at one thread (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS``).
Mesa's ``LP_NUM_THREADS`` is removed from the child's environment, not set: one core with
nothing else running is measured as ``generate`` runs there by itself (this tree's generator sets
0, rasterising in the calling thread; Mesa's own default on a process pinned to one CPU is also
0). Setting it to 1, as this benchmark did before, added a rasteriser thread that shares the one
core (about 0.9 CPU ms more per frame), for every tree alike; each row records the value the
child ran with (``lp_num_threads``). It imports gentlegrasp from the tree given (``PYTHONPATH``), makes
one warm-up scene (imports, GL context, caches), then times ``generate`` of ``--scenes`` scenes
with one worker. Two rates come back:

* ``per_cpu_s``: samples per CPU-second of the process (all its threads): the rate of one core
  that does nothing else. On a shared machine this is the fair number.
* ``per_wall_s``: samples per second of wall time on the pinned core, which other jobs share.

Trees are measured in turns (A B A B ...) so a change of load hits both alike.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from _machine import cpu_model  # noqa: F401 - re-exported for bench_dataset

#: the import roots of a source tree (as the project's README sets PYTHONPATH)
ROOTS = (
    "core",
    "plugins/stiffness_pix2pix",
    "plugins/grasp_fge",
    "plugins/backend_pybullet",
    "plugins/backend_mujoco",
)

CHILD = r"""
import json, os, sys, tempfile, time
from pathlib import Path
cpu, backend, scenes, size, mode, items, cache, extra = sys.argv[1:9]
os.sched_setaffinity(0, {int(cpu)})
import gentlegrasp
from gentlegrasp.dataset import GenerateArgs, generate
extra = json.loads(extra)
prof = {"profile": extra.pop("profile")} if "profile" in extra else {}
opts = (("cache_dir", cache),) + tuple(sorted(extra.items()))
def args(n, seed):
    return GenerateArgs(backend=backend, split="train", scenes=n, seed=seed, size=int(size),
                        mode=mode, items_per_scene=int(items), backend_options=opts, **prof)
with tempfile.TemporaryDirectory(prefix="gg-core-") as tmp:
    generate(args(1, 99), Path(tmp) / "warm", progress=False)
    w, c = time.perf_counter(), time.process_time()
    generate(args(int(scenes), 0), Path(tmp) / "ds", progress=False)
    w, c = time.perf_counter() - w, time.process_time() - c
print(json.dumps({"code": str(Path(gentlegrasp.__file__).parents[2]), "wall_s": w, "cpu_s": c,
                  "lp_num_threads": os.environ.get("LP_NUM_THREADS")}))
"""


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(tree / r) for r in ROOTS)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    env.pop("LP_NUM_THREADS", None)  # the generator's own choice (see the module notes)
    return env


def measure(
    tree: Path,
    *,
    backend: str,
    scenes: int,
    size: int,
    mode: str,
    items: int,
    cache: str,
    cpu: int,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One pinned child process: wall and CPU seconds for ``scenes`` samples from ``tree``
    (``options``: extra backend options; the key ``profile`` is ``GenerateArgs.profile``)."""
    cmd = [sys.executable, "-c", CHILD, str(cpu), backend, str(scenes), str(size), mode]
    cmd += [str(items), cache, json.dumps(options or {})]
    r = subprocess.run(cmd, env=_env(tree), capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"{tree}: generate failed ({r.returncode}): {r.stderr.strip()[-800:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if Path(out["code"]).resolve() != tree.resolve():
        raise RuntimeError(f"{tree}: the child imported gentlegrasp from {out['code']}")
    return out


def per_core(
    trees: list[tuple[Path, dict[str, Any]]],
    *,
    backends: list[str],
    scenes: int,
    size: int,
    mode: str,
    items: int,
    repeats: int,
    cache: str | None = None,
) -> list[dict[str, Any]]:
    """Median per-core rates of each (tree, backend options) and backend over ``repeats``
    alternating runs."""
    cache = cache or tempfile.mkdtemp(prefix="gg-core-cache-")
    cpu = sorted(os.sched_getaffinity(0))[-1]
    rows = []
    for backend in backends:
        runs: list[list[dict[str, Any]]] = [[] for _ in trees]
        for _ in range(repeats):
            for k, (t, opts) in enumerate(trees):
                runs[k].append(
                    measure(
                        t,
                        backend=backend,
                        scenes=scenes,
                        size=size,
                        mode=mode,
                        items=items,
                        cache=cache,
                        cpu=cpu,
                        options=opts,
                    )
                )
        for (t, opts), rs in zip(trees, runs, strict=True):
            rows.append(
                {
                    "tree": str(t),
                    "backend_options": opts,
                    "backend": backend,
                    "size": f"{size}x{size}",
                    "mode": mode,
                    "items_per_scene": items,
                    "scenes": scenes,
                    "repeats": repeats,
                    "cpu_ms_per_sample": 1e3 * statistics.median(r["cpu_s"] for r in rs) / scenes,
                    "per_cpu_s": scenes / statistics.median(r["cpu_s"] for r in rs),
                    "per_wall_s": scenes / statistics.median(r["wall_s"] for r in rs),
                    "cpu_s_runs": [r["cpu_s"] for r in rs],
                    "wall_s_runs": [r["wall_s"] for r in rs],
                    "lp_num_threads": sorted({str(r.get("lp_num_threads")) for r in rs}),
                }
            )
    return rows
