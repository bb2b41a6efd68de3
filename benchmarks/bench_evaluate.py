"""`gentlegrasp evaluate grasps` speed: wall time per attempt in single mode with 1 and 2 worker
processes, and of one small clutter episode, per backend, all measured in one run.

    python benchmarks/bench_evaluate.py                       # pybullet + mujoco
    python benchmarks/bench_evaluate.py --backends pybullet --scenes 7 --workers 1 2

Each configuration runs ``gentlegrasp.evaluation.run_evaluation`` into a fresh temporary folder
(single: ``--scenes`` scenes, scorers fge and eq8, estimator pix2stiffness, 256 x 256; clutter:
one bin of ``--bin-items`` items, fge and rerank). The wall time includes starting the worker
processes (torch import, checkpoint load). The summaries of 1 and 2 workers are compared (they
must be identical). Writes a table and benchmarks/results/evaluate.json (``--out``); the load
average at the start is recorded, since other jobs on the machine slow every number.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any


def _args(backend: str, mode: str, scenes: int, bin_items: int) -> Any:
    """The run's ``EvalArgs`` (``UserError`` / ``ConfigError`` for a bad value)."""
    from gentlegrasp.evaluation import build_args

    scorers = ["fge", "eq8"] if mode == "single" else ["fge", "rerank"]
    return build_args(
        backend=backend,
        scorers=scorers,
        estimators=["pix2stiffness"],
        mode=mode,
        scenes=scenes,
        num_items=bin_items,
    )


def _run(backend: str, mode: str, scenes: int, workers: int, bin_items: int) -> dict[str, Any]:
    from gentlegrasp.evaluation import run_evaluation

    args = _args(backend, mode, scenes, bin_items)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_evaluation(
            args, Path(tmp) / "ev", workers=workers, progress=False, echo=lambda *_: None
        )
        wall = time.perf_counter() - t0
        run = json.loads((Path(tmp) / "ev" / "run.json").read_text())["runs"][-1]
        text = (Path(tmp) / "ev" / "summary.json").read_text()
    return {
        "backend": backend,
        "mode": mode,
        "scenes": scenes,
        "workers": workers,
        "attempts": summary["attempts"],
        "wall_s": round(wall, 2),
        "s_per_attempt": round(wall / max(1, summary["attempts"]), 3),
        "scene_wall_s": run["wall_s"],
        "cpu_s": run["cpu_s"],
        "cpu_s_per_attempt": run["cpu_s_per_attempt"],
        "summary": text,
    }


def main() -> None:
    from _args import ArgumentParser, check_backends, check_out_file, positive, user_errors

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", nargs="+", default=["pybullet", "mujoco"])
    ap.add_argument("--scenes", type=positive, default=7)
    ap.add_argument("--workers", type=positive, nargs="+", default=[1, 2])
    ap.add_argument("--bin-items", type=positive, default=4)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "evaluate.json")
    a = ap.parse_args()
    check_backends(ap, a.backends, "--backends")
    check_out_file(ap, a.out)
    with user_errors(ap.prog):
        for be in a.backends:  # every configuration's values, before the first run
            _args(be, "single", a.scenes, a.bin_items)
            _args(be, "clutter", 1, a.bin_items)
        _main(a)


def _main(a: Any) -> None:
    from gentlegrasp.io import atomic_write_text

    os.environ.setdefault("MUJOCO_GL", "egl")
    rows = []
    load = os.getloadavg()[0]
    for be in a.backends:
        for w in a.workers:
            rows.append(_run(be, "single", a.scenes, w, a.bin_items))
            print(f"{be:9s} single  workers {w}: {rows[-1]['attempts']:3d} attempts, "
                  f"{rows[-1]['wall_s']:7.1f} s, {rows[-1]['s_per_attempt']:.2f} s/attempt, "
                  f"{rows[-1]['cpu_s_per_attempt']:.2f} CPU s/attempt", flush=True)  # fmt: skip
        rows.append(_run(be, "clutter", 1, 1, a.bin_items))
        print(f"{be:9s} clutter workers 1: {rows[-1]['attempts']:3d} attempts, "
              f"{rows[-1]['wall_s']:7.1f} s, {rows[-1]['s_per_attempt']:.2f} s/attempt", flush=True)  # fmt: skip
    for be in a.backends:
        single = [r for r in rows if r["backend"] == be and r["mode"] == "single"]
        same = len({r["summary"] for r in single}) == 1
        print(f"{be}: summaries identical across workers {a.workers}: {same}")
        if len(single) >= 2:
            print(f"{be}: speed-up {single[-1]['workers']} vs {single[0]['workers']} workers: "
                  f"{single[0]['wall_s'] / single[-1]['wall_s']:.2f}x")  # fmt: skip
        for r in single:
            r["summary_identical_across_workers"] = same
    for r in rows:
        r.pop("summary")
    atomic_write_text(
        a.out,
        json.dumps(
            {
                "benchmark": "evaluate",
                "cpus": os.cpu_count(),
                "load_average_1min_at_start": round(load, 2),
                "python": platform.python_version(),
                "rows": rows,
            },
            indent=1,
        )
        + "\n",
    )
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
