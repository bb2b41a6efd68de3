"""Perception latency on a recorded depth file: read -> inpaint -> estimate -> score.

What a real cell does per frame with the ``files`` sensor (or ``gentlegrasp detect
--estimator pix2stiffness --scorer stiffness_fge --inpaint``): decode a 16-bit depth PNG (mm),
fill missing pixels (Oliveira's fast digital inpainting), run pix2stiffness (its own height
emphasis + the shipped network) and the stiffness-weighted FGE scorer. The input is a noisy
SR305 render from the PyBullet backend (made once, not timed), saved as a PNG.

Cold = the first frame after building the stages (weights loaded, nothing warm); warm = the
median of ``--iters`` further frames; each stage in wall time and in CPU time of the process
(all its threads; less inflated by other jobs on a shared machine). Threads: ``--threads`` (torch and OpenCV), default 2
then 1 (on a loaded machine a 2-thread run can be slower than 1 thread).

    python benchmarks/bench_pipeline.py                   # 640x480 and 256x256, 2 and 1 threads
    python benchmarks/bench_pipeline.py --sizes 640x480 --iters 20

Writes a table and benchmarks/results/pipeline.json (``--out``). Issue 15's target: warm
<= 150 ms at 640x480 on 2 cores (issue 11: <= 80 ms at 640x480, <= 20 ms at 256x256).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from _machine import cpu_model

from gentlegrasp.depthio import read_depth, write_depth_png
from gentlegrasp.plugins import get_registry
from gentlegrasp.preprocess import inpaint_depth
from gentlegrasp.types import Frame, GripperSpec

STAGES = ("read", "inpaint", "estimate", "score")
SCORER = {"single_score": "graspability", "rerank": "mean_stiffness", "rerank_pool": 10}


def make_file(folder: Path, W: int, H: int) -> tuple[Path, Any]:
    """A noisy SR305 render (PyBullet, one unknown item on a table) saved as a 16-bit PNG."""
    from gentlegrasp.default_plugins.sensors import SR305Config, SR305Sensor
    from gentlegrasp.types import SceneSpec
    from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

    sensor = SR305Sensor(SR305Config(width=W, height=H, seed=0))
    with PyBulletBackend(PyBulletConfig()) as be:
        be.reset(SceneSpec(mode="table", items=("snack_box",), seed=0))
        f = sensor.capture(be)
    path = folder / f"depth_{W}x{H}.png"
    write_depth_png(path, f.depth)
    return path, sensor.intrinsics


def bench(path: Path, K: Any, iters: int) -> dict[str, Any]:
    reg = get_registry()
    t0 = time.perf_counter()
    est = reg.get("stiffness_estimators", "pix2stiffness").build({})
    sc = reg.get("grasp_scorers", "stiffness_fge").build(dict(SCORER))
    build_s = time.perf_counter() - t0
    gripper = GripperSpec()

    def frame_once() -> tuple[dict[str, float], dict[str, float]]:
        """Wall and CPU (process) seconds per stage of one frame."""
        t: dict[str, float] = {}
        c: dict[str, float] = {}

        def stage(name: str, fn: Any, *args: Any) -> Any:
            s, cs = time.perf_counter(), time.process_time()
            out = fn(*args)
            t[name] = time.perf_counter() - s
            c[name] = time.process_time() - cs
            return out

        depth, _ = stage("read", read_depth, path)
        filled = stage("inpaint", inpaint_depth, depth)
        frame = Frame(
            rgb=np.zeros((*depth.shape, 3), np.uint8),
            depth=filled,
            intrinsics=K,
            T_world_cam=np.eye(4),
        )
        S = stage("estimate", est.estimate, frame)
        cands = stage("score", sc.score, frame, S, gripper)
        assert cands, "no grasp found"
        t["total"] = sum(t[k] for k in STAGES)
        c["total"] = sum(c[k] for k in STAGES)
        return t, c

    cold, cold_cpu = frame_once()
    runs = [frame_once() for _ in range(iters)]
    warm = [r[0] for r in runs]
    warm_cpu = [r[1] for r in runs]
    med = {k: statistics.median(w[k] for w in warm) for k in (*STAGES, "total")}
    med_cpu = {k: statistics.median(w[k] for w in warm_cpu) for k in (*STAGES, "total")}
    depth, _ = read_depth(path)
    return {
        "file": path.name,
        "size": [int(depth.shape[1]), int(depth.shape[0])],
        "missing_pct": round(float(np.isnan(depth).mean() * 100), 2),
        "build_s": round(build_s, 4),
        "cold_ms": {k: round(v * 1e3, 2) for k, v in cold.items()},
        "warm_ms": {k: round(v * 1e3, 2) for k, v in med.items()},
        "warm_total_min_ms": round(min(w["total"] for w in warm) * 1e3, 2),
        # CPU time of this process (all its threads): less inflated by other jobs than wall time
        "cold_cpu_ms": {k: round(v * 1e3, 2) for k, v in cold_cpu.items()},
        "warm_cpu_ms": {k: round(v * 1e3, 2) for k, v in med_cpu.items()},
        "iters": iters,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="640x480,256x256", help="comma-separated WxH")
    ap.add_argument("--iters", type=int, default=15)
    ap.add_argument(
        "--threads", default="2,1", help="comma-separated torch / OpenCV thread counts to run"
    )
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent / "results" / "pipeline.json"
    )
    a = ap.parse_args()
    threads = [int(t) for t in a.threads.split(",")]
    load0 = round(os.getloadavg()[0], 2)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for spec in a.sizes.split(","):
            W, H = (int(x) for x in spec.lower().split("x"))
            files.append(make_file(Path(tmp), W, H))
        for n in threads:
            torch.set_num_threads(n)
            cv2.setNumThreads(n)
            for path, K in files:
                rows.append({"threads": n, **bench(path, K, a.iters)})
    print(f"perception latency, median of {a.iters} warm frames (ms)")
    print(f"{'thr':>3} {'size':>9} {'':8} " + " ".join(f"{s:>9}" for s in (*STAGES, "total")))
    for r in rows:
        for kind in ("cold", "warm", "cold_cpu", "warm_cpu"):
            v = r[f"{kind}_ms"]
            print(
                f"{r['threads']:>3} {r['size'][0]:>4}x{r['size'][1]:<4} {kind:8} "
                + " ".join(f"{v[s]:9.1f}" for s in (*STAGES, "total"))
            )
    doc = {
        "benchmark": "bench_pipeline",
        "machine": {
            "cpu": cpu_model(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
        },
        "torch": torch.__version__,
        # other jobs on the machine inflate every number: the 1-minute load before and after
        "load_average": [load0, round(os.getloadavg()[0], 2)],
        "scorer": {"type": "stiffness_fge", **SCORER},
        "estimator": "pix2stiffness (shipped checkpoint)",
        "rows": rows,
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"1-minute load average {load0} -> {doc['load_average'][1]} (other jobs inflate times)")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
