"""Perceive -> decide latency of configs/pipeline.yaml on a recorded depth file, per stage.

What a real cell does per frame: the ``files`` sensor decodes a 16-bit depth PNG (mm), the
pipeline fills the missing pixels (Oliveira's fast digital inpainting), pix2stiffness runs (its
own height emphasis, the network, the map resized back) and the stiffness-weighted FGE scorer
ranks the grasps (contact / collision images and templates, the FGE engine, then the candidates,
their mean of stiffness and the re-ranking). The estimator, scorer, preprocessing and gripper are
those of ``--config`` (default configs/pipeline.yaml); its backend and sensor are replaced by the
``files`` sensor replaying a noisy SR305 render of the config's scene (PyBullet, made once, not
timed) at each ``--sizes``. The pipeline itself (:class:`gentlegrasp.pipeline.Pipeline`) runs the
frames.

Every (threads, size) row runs in a fresh process, so nothing is warm from an earlier row:
``import`` = importing torch and gentlegrasp, ``build`` = ``Pipeline.from_config`` (checkpoint
load and, unless ``warmup: false``, the estimator's warm-up forward), ``cold`` = the first frame
after that, ``warm`` = the median of ``--iters`` further frames. Each stage and sub-stage is timed
in wall time and in CPU time of the process (all its threads; less inflated by other jobs on a
shared machine). ``decide`` = inpaint + estimate + score (perceive -> decide, the file read
excluded); ``run`` = ``Pipeline.run`` timed whole (the read, decide and the pipeline's own checks
of the map and candidates), and the targets are judged on ``run``. With ``--no-warmup`` each size also runs once more with the estimator's warm-up off, to
show what the first frame would pay without it; with ``--passive`` each multi-thread row runs
again with ``OMP_WAIT_POLICY=PASSIVE`` (torch's idle OpenMP threads sleep instead of spinning,
which on a loaded machine is what makes 2 threads slower than 1).

    python benchmarks/bench_pipeline.py                   # 256x256 and 640x480, 1 and 2 threads
    python benchmarks/bench_pipeline.py --sizes 640x480 --iters 30 --threads 1

Writes a table and benchmarks/results/pipeline.json (``--out``). Issue 11's targets on 2 cores:
warm ``run`` <= 20 ms at 256 x 256 and <= 80 ms at 640 x 480, cold (the first frame after
build) <= 300 ms.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: Stages, in pipeline order; a dotted name is a part of the stage before the dot.
STAGES = (
    "read",
    "inpaint",
    "estimate",
    "estimate.emphasis",
    "estimate.network",
    "estimate.post",
    "score",
    "score.prepare",
    "score.engine",
    "score.glue",
    "decide",
    "total",
    "run",
)
#: What each stage covers (printed under the table, saved in the JSON).
STAGE_HELP = {
    "read": "files sensor: decode the 16-bit PNG to metres",
    "inpaint": "pipeline preprocessing: Oliveira's fast digital inpainting of the missing pixels",
    "estimate": "pix2stiffness estimate()",
    "estimate.emphasis": "the estimator's input: (inpainting), height emphasis, resize to the "
    "model's working size",
    "estimate.network": "the generator's forward pass, tensor in and out",
    "estimate.post": "the map resized back to the frame, StiffnessMap",
    "score": "stiffness_fge score()",
    "score.prepare": "grasp heights, contact / collision images, templates",
    "score.engine": "the FGE engine (gentlegrasp_fge._engine.evaluate)",
    "score.glue": "the rest: candidates, poses, mean of stiffness, re-ranking",
    "decide": "perceive -> decide: inpaint + estimate + score",
    "total": "read + decide",
    "run": "Pipeline.run(execute=False) timed whole: read + decide + the pipeline's own checks "
    "(check_map, check_candidates, the call bookkeeping); the targets are judged on it",
}
#: Issue 11: warm perceive -> decide (ms) per frame size, and the first frame after start (ms),
#: judged on ``run`` (``Pipeline.run`` whole, the file read included); "first frame" is the
#: first after ``build``, which includes the estimator's warm-up forward (import and build are
#: reported apart; ``--no-warmup`` shows the first frame without the warm-up).
TARGETS_WARM_MS = {(256, 256): 20.0, (640, 480): 80.0}
TARGET_COLD_MS = 300.0


# ------------------------------------------------------------------------------ parent side
def perception_config(raw: dict[str, Any], depth_glob: str, intrinsics: Path) -> dict[str, Any]:
    """``raw`` (a pipeline config mapping) with its backend and sensor replaced by the ``files``
    sensor: perception only, nothing executed or drawn."""
    cfg = {k: v for k, v in raw.items() if k not in ("backend", "sensor", "scene", "execute")}
    cfg["backend"] = {"type": "none"}
    cfg["sensor"] = {"type": "files", "depth": depth_glob, "intrinsics": str(intrinsics)}
    cfg["execute"] = {"enabled": False}
    cfg["output"] = {**(raw.get("output") or {}), "images": False}
    return cfg


def make_recording(folder: Path, raw: dict[str, Any], W: int, H: int, frames: int) -> Path:
    """``frames`` copies of a noisy SR305 render of ``raw``'s scene (PyBullet) at ``W`` x ``H``
    as 16-bit PNGs (mm) plus ``intrinsics.json``, in ``folder``."""
    from gentlegrasp.config import validate_config
    from gentlegrasp.default_plugins.sensors import SR305Config, SR305Sensor
    from gentlegrasp.depthio import write_depth_png
    from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

    cfg = validate_config(raw, source="config")
    sensor_opts = dict(cfg.sensor.options) if cfg.sensor.type == "sr305" else {}
    sensor_opts.update(width=W, height=H)
    sensor = SR305Sensor(SR305Config(**sensor_opts))
    sc = cfg.scene
    from gentlegrasp.types import SceneSpec

    spec = SceneSpec(
        mode=sc.mode, items=tuple(sc.items), split=sc.split, num_items=sc.num_items, seed=sc.seed
    )
    with PyBulletBackend(PyBulletConfig()) as be:
        be.reset(spec)
        f = sensor.capture(be)
    folder.mkdir(parents=True, exist_ok=True)
    first = folder / "depth_0000.png"
    write_depth_png(first, f.depth)
    for k in range(1, frames):
        shutil.copyfile(first, folder / f"depth_{k:04d}.png")
    K = sensor.intrinsics
    (folder / "intrinsics.json").write_text(
        json.dumps(
            {"width": W, "height": H, "fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy}, indent=1
        )
    )
    return folder


def run_row(
    config: dict[str, Any],
    folder: Path,
    threads: int,
    iters: int,
    warmup: bool,
    passive: bool = False,
) -> dict[str, Any]:
    """One row in a fresh process (see :func:`child`); ``passive``: with
    ``OMP_WAIT_POLICY=PASSIVE`` (idle OpenMP threads sleep instead of spinning)."""
    cfg = perception_config(config, str(folder / "depth_*.png"), folder / "intrinsics.json")
    if not warmup:
        cfg["estimator"] = {**cfg["estimator"], "warmup": False}
    job = folder / f"job_{threads}_{int(warmup)}_{int(passive)}.json"
    job.write_text(json.dumps({"config": cfg, "threads": threads, "iters": iters}))
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = str(threads)
    if passive:
        env["OMP_WAIT_POLICY"] = "PASSIVE"
    load0 = os.getloadavg()[0]
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", str(job)],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"bench_pipeline: a row failed (threads {threads}):\n{proc.stderr}")
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["load_average"] = [round(load0, 2), round(os.getloadavg()[0], 2)]
    row["omp_wait_policy"] = env.get("OMP_WAIT_POLICY")
    return row


# ------------------------------------------------------------------------------- child side
def child(job_path: Path) -> None:
    """Import, build the pipeline, run ``iters + 1`` frames; print one JSON line."""
    t_import, c_import = time.perf_counter(), time.process_time()
    job = json.loads(job_path.read_text())
    import cv2
    import torch

    torch.set_num_threads(job["threads"])
    cv2.setNumThreads(job["threads"])
    import numpy as np

    from gentlegrasp.config import validate_config
    from gentlegrasp.pipeline import Pipeline
    from gentlegrasp_fge import _scorer  # profiling-only hook: the engine, timed where it is bound

    import_s = (time.perf_counter() - t_import, time.process_time() - c_import)
    wall: dict[str, float] = {}
    cpu: dict[str, float] = {}

    def timed(key: str, fn: Any) -> Any:
        def wrapper(*args: Any, **kw: Any) -> Any:
            s, cs = time.perf_counter(), time.process_time()
            try:
                return fn(*args, **kw)
            finally:
                wall[key] = wall.get(key, 0.0) + time.perf_counter() - s
                cpu[key] = cpu.get(key, 0.0) + time.process_time() - cs

        return wrapper

    cfg = validate_config(job["config"], source="bench_pipeline")
    t0, c0 = time.perf_counter(), time.process_time()
    pipe = Pipeline.from_config(cfg, source="bench_pipeline")
    build_s = (time.perf_counter() - t0, time.process_time() - c0)

    # stages: instance attributes shadow the methods the pipeline calls
    pipe.sensor.capture = timed("read", pipe.sensor.capture)
    pipe.preprocess = timed("inpaint", pipe.preprocess)
    est = pipe.estimator
    if est is not None:
        est.estimate = timed("estimate", est.estimate)
        if hasattr(est, "prepare") and hasattr(est, "predict"):  # pix2stiffness
            est.prepare = timed("estimate.emphasis", est.prepare)
            est.predict = timed("estimate.network", est.predict)
    pipe.scorer.score = timed("score", pipe.scorer.score)
    # the scorer's parts: class / module level (the re-ranking scores through a second scorer)
    _scorer.FGEScorer.prepare = timed("score.prepare", _scorer.FGEScorer.prepare)
    _scorer.evaluate = timed("score.engine", _scorer.evaluate)

    def frame() -> tuple[dict[str, float], dict[str, float]]:
        wall.clear()
        cpu.clear()
        s, cs = time.perf_counter(), time.process_time()
        res = pipe.run(execute=False)
        run_wall, run_cpu = time.perf_counter() - s, time.process_time() - cs
        if not res.candidates:
            raise SystemExit("bench_pipeline: no grasp found")
        out = []
        for d, whole in ((wall, run_wall), (cpu, run_cpu)):
            r = {k: d.get(k, 0.0) for k in STAGES if k not in ("decide", "total", "run")}
            if "estimate.emphasis" in d:
                r["estimate.post"] = r["estimate"] - r["estimate.emphasis"] - r["estimate.network"]
            r["score.glue"] = r["score"] - r["score.prepare"] - r["score.engine"]
            r["decide"] = r["inpaint"] + r["estimate"] + r["score"]
            r["total"] = r["read"] + r["decide"]
            r["run"] = whole
            out.append({k: round(v * 1e3, 3) for k, v in r.items()})
        return out[0], out[1]

    cold, cold_cpu = frame()
    runs = [frame() for _ in range(job["iters"])]
    from gentlegrasp.depthio import read_depth

    depth, _ = read_depth(pipe.sensor.depth_files[0])
    row = {
        "threads": job["threads"],
        "size": [int(depth.shape[1]), int(depth.shape[0])],
        "warmup": bool((job["config"].get("estimator") or {}).get("warmup", True)),
        "missing_pct": round(float(np.isnan(depth).mean() * 100), 2),
        "import_s": [round(v, 3) for v in import_s],
        "build_s": [round(v, 3) for v in build_s],
        "cold_ms": cold,
        "cold_cpu_ms": cold_cpu,
        "warm_ms": {k: round(statistics.median(r[0][k] for r in runs), 3) for k in cold},
        "warm_cpu_ms": {k: round(statistics.median(r[1][k] for r in runs), 3) for k in cold},
        "warm_decide_min_ms": round(min(r[0]["decide"] for r in runs), 3),
        "iters": job["iters"],
    }
    print(json.dumps(row))


# ------------------------------------------------------------------------------------- main
def _fmt(v: float | None) -> str:
    return f"{v:8.1f}" if v is not None else f"{'-':>8}"


def _thr(r: dict[str, Any]) -> str:
    """Threads, ``p`` appended when OpenMP waits passively."""
    return f"{r['threads']}{'p' if (r.get('omp_wait_policy') or '').upper() == 'PASSIVE' else ''}"


def print_table(rows: list[dict[str, Any]]) -> None:
    cols = list(STAGES)
    short = [s.replace("estimate.", "e.").replace("score.", "s.") for s in cols]
    print(f"{'thr':>4} {'size':>9} {'wu':>2} {'':8} " + " ".join(f"{s:>8}" for s in short))
    for r in rows:
        for kind in ("cold", "warm", "cold_cpu", "warm_cpu"):
            v = r[f"{kind}_ms"]
            print(
                f"{_thr(r):>4} {r['size'][0]:>4}x{r['size'][1]:<4} "
                f"{'y' if r['warmup'] else 'n':>2} {kind:8} "
                + " ".join(_fmt(v.get(s)) for s in cols)
            )
    print("stages: " + "; ".join(f"{k} = {v}" for k, v in STAGE_HELP.items()))


def verdicts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Issue 11's targets against each row's warm and cold ``Pipeline.run`` (wall and CPU;
    ``warm_decide_ms``: the sum of the stages alone, for comparison)."""
    out = []
    for r in rows:
        if not r["warmup"]:
            continue
        tw = TARGETS_WARM_MS.get(tuple(r["size"]))
        out.append(
            {
                "threads": _thr(r),
                "size": r["size"],
                "warm_target_ms": tw,
                "judged_on": "run",
                "warm_ms": r["warm_ms"]["run"],
                "warm_cpu_ms": r["warm_cpu_ms"]["run"],
                "warm_decide_ms": r["warm_ms"]["decide"],
                "warm_met_wall": None if tw is None else r["warm_ms"]["run"] <= tw,
                "warm_met_cpu": None if tw is None else r["warm_cpu_ms"]["run"] <= tw,
                "cold_target_ms": TARGET_COLD_MS,
                "cold_ms": r["cold_ms"]["run"],
                "cold_cpu_ms": r["cold_cpu_ms"]["run"],
                "cold_met_wall": r["cold_ms"]["run"] <= TARGET_COLD_MS,
                "build_s": r["build_s"][0],
                "load_average": r["load_average"],
            }
        )
    return out


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        child(Path(sys.argv[2]))
        return
    from _args import ArgumentParser, check_out_file

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "pipeline.yaml")
    ap.add_argument("--sizes", default="256x256,640x480", help="comma-separated WxH")
    ap.add_argument("--iters", type=int, default=15, help="warm frames per row (median)")
    ap.add_argument("--threads", default="1,2", help="comma-separated torch / OpenCV threads")
    ap.add_argument(
        "--no-warmup",
        action="store_true",
        help="also run each size with the estimator's warm-up off (first thread count)",
    )
    ap.add_argument(
        "--passive",
        action="store_true",
        help="also run each multi-thread row with OMP_WAIT_POLICY=PASSIVE (shown as e.g. 2p)",
    )
    ap.add_argument("--out", type=Path, default=HERE / "results" / "pipeline.json")
    a = ap.parse_args()
    try:
        sizes = [tuple(int(x) for x in s.lower().split("x")) for s in a.sizes.split(",")]
        threads = [int(t) for t in a.threads.split(",")]
        if (
            any(len(s) != 2 or min(s) < 16 or max(s) > 2048 for s in sizes)
            or min(threads) < 1
            or a.iters < 1
        ):
            raise ValueError
    except ValueError:
        _fail(
            f"--sizes {a.sizes!r} / --threads {a.threads!r} / --iters {a.iters}: expected e.g. "
            "--sizes 256x256,640x480 (16-2048 px, the sensor's range), --threads 1,2, --iters >= 1"
        )
    check_out_file(ap, a.out)  # before the rows (minutes)
    from _machine import SPEED_PROBE_NOTE, cpu_model, speed_probe

    probe_before = speed_probe()
    from gentlegrasp.config import load_config, load_yaml_file
    from gentlegrasp.errors import UserError

    try:  # a bad config fails here in one line, before any rendering
        load_config(a.config)
        raw = load_yaml_file(a.config, what="config file")
    except UserError as e:
        _fail(str(e))
    est_type = (raw.get("estimator") or {}).get("type")
    if a.no_warmup and est_type != "pix2stiffness":
        _fail(f"--no-warmup: {a.config}'s estimator is {est_type!r}; only pix2stiffness warms up")
    load0 = round(os.getloadavg()[0], 2)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folders = [make_recording(Path(tmp) / f"{W}x{H}", raw, W, H, a.iters + 1) for W, H in sizes]
        for n in threads:
            for folder in folders:
                rows.append(run_row(raw, folder, n, a.iters, warmup=True))
        if a.passive:
            for n in (t for t in threads if t > 1):
                for folder in folders:
                    rows.append(run_row(raw, folder, n, a.iters, warmup=True, passive=True))
        if a.no_warmup:
            for folder in folders:
                rows.append(run_row(raw, folder, threads[0], a.iters, warmup=False))
    load1 = round(os.getloadavg()[0], 2)
    print(f"perceive -> decide latency of {a.config.name}, ms (warm: median of {a.iters} frames)")
    print_table(rows)
    for r in rows:
        print(
            f"{_thr(r)} thr {r['size'][0]}x{r['size'][1]} warmup {r['warmup']}: import "
            f"{r['import_s'][0]:.2f} s, build {r['build_s'][0]:.2f} s wall / "
            f"{r['build_s'][1]:.2f} s CPU, load {r['load_average'][0]} -> {r['load_average'][1]}"
        )
    checks = verdicts(rows)
    for v in checks:
        w = (
            ""
            if v["warm_target_ms"] is None
            else f"warm Pipeline.run {v['warm_ms']:.1f} ms wall / {v['warm_cpu_ms']:.1f} ms CPU "
            f"(target <= {v['warm_target_ms']:g}: wall {'met' if v['warm_met_wall'] else 'NOT met'}"
            f", CPU {'met' if v['warm_met_cpu'] else 'NOT met'}); "
        )
        print(
            f"{v['threads']} thr {v['size'][0]}x{v['size'][1]}: {w}cold frame "
            f"{v['cold_ms']:.1f} ms wall / {v['cold_cpu_ms']:.1f} ms CPU (target <= "
            f"{TARGET_COLD_MS:g}: {'met' if v['cold_met_wall'] else 'NOT met'})"
        )
    doc = {
        "benchmark": "bench_pipeline",
        "machine": {
            "cpu": cpu_model(),
            "cpu_count": os.cpu_count(),
            "speed_probe_before_after": [probe_before, speed_probe()],
            "speed_probe_note": SPEED_PROBE_NOTE,
            "python": platform.python_version(),
        },
        "torch": _torch_version(),
        "config": str(a.config),
        "estimator": raw.get("estimator"),
        "scorer": raw.get("scorer"),
        "preprocess": raw.get("preprocess", {}),
        # other jobs on the machine inflate every number: the 1-minute load before and after
        "load_average": [load0, load1],
        "stages": STAGE_HELP,
        "targets": {
            "warm_decide_ms": {f"{w}x{h}": t for (w, h), t in TARGETS_WARM_MS.items()},
            "cold_frame_ms": TARGET_COLD_MS,
        },
        "verdicts": checks,
        "rows": rows,
    }
    from gentlegrasp.io import atomic_write_text

    atomic_write_text(a.out, json.dumps(doc, indent=1) + "\n")
    print(f"1-minute load average {load0} -> {load1} (other jobs inflate wall times)")
    print(f"wrote {a.out}")


def _fail(message: str) -> None:
    """One line on stderr, exit status 2 (bad input)."""
    print(f"bench_pipeline: {message}", file=sys.stderr)
    raise SystemExit(2)


def _torch_version() -> str:
    from importlib.metadata import version

    return version("torch")


if __name__ == "__main__":
    main()
