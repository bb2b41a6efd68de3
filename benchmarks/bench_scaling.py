"""Scaling on this machine: dataset generation at 1 and 2 local worker processes vs a local Ray
of 2 CPUs, and pix2stiffness training in 1 process vs 2 torchrun (DDP, gloo) processes; on a
GPU (when torch sees one) also the training rate there, mixed precision on.

    python benchmarks/bench_scaling.py                      # pybullet, 12 scenes at 256 px
    python benchmarks/bench_scaling.py --backend mujoco --scenes 24 --train-steps 12

Generation: every configuration runs ``gentlegrasp.dataset.generate`` into a fresh folder
after one untimed warm-up scene (model files cached); the rate includes starting the worker
processes (and, for Ray, its actors), and Ray's own start-up is timed apart. The three
datasets are compared file by file (they must be identical).

Training: ``gentlegrasp train`` on the generated samples (resized to the preset's size) as a
subprocess, 1 process with 1 and with 2 torch threads, and ``torchrun --nproc_per_node 2``
with 1 thread each, at the same global batch; the rate is the global batch over the median
step time of rank 0's loss log (``sec``), first two steps left out (warm-up).

Writes a table and benchmarks/results/scaling.json (``--out``).
"""

from __future__ import annotations

import csv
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

from _machine import cpu_model


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def bench_generate(backend: str, scenes: int, size: int, work: Path) -> dict[str, Any]:
    """Samples/s of generate: local 1 and 2 workers, Ray with 2 actors on a local Ray."""
    # benchmark-only: Ray started beforehand so that its start is timed apart (private helper;
    # users get the same through generate(ray="local"))
    from gentlegrasp._ray import ray_session
    from gentlegrasp.dataset import GenerateArgs, generate

    def args(n: int) -> GenerateArgs:
        return GenerateArgs(backend=backend, split="train", scenes=n, size=size, mode="mixed")

    generate(args(1), work / "warmup", progress=False)  # model files, imports: untimed
    rows: list[dict[str, Any]] = []
    for label, workers, ray in (("local, 1 worker", 1, None), ("local, 2 workers", 2, None)):
        t = time.perf_counter()
        generate(args(scenes), work / f"gen_{workers}", workers=workers, progress=False, ray=ray)
        wall = time.perf_counter() - t
        rows.append({"config": label, "workers": workers, "wall_s": round(wall, 2),
                     "samples_per_s": round(scenes / wall, 2)})  # fmt: skip
    t = time.perf_counter()
    with ray_session(None, num_cpus=2):
        start = time.perf_counter() - t
        t = time.perf_counter()
        generate(args(scenes), work / "gen_ray", workers=2, progress=False, ray="local")
        wall = time.perf_counter() - t
    rows.append({"config": "Ray (local, 2 CPUs), 2 actors", "workers": 2, "wall_s": round(wall, 2),
                 "samples_per_s": round(scenes / wall, 2), "ray_start_s": round(start, 2),
                 "samples_per_s_incl_ray_start": round(scenes / (wall + start), 2)})  # fmt: skip
    ref = _tree(work / "gen_1")
    identical = all(_tree(work / d) == ref for d in ("gen_2", "gen_ray"))
    return {"backend": backend, "scenes": scenes, "size": size, "rows": rows,
            "identical_files": identical}  # fmt: skip


def _step_rate(run: Path, batch: int) -> dict[str, Any]:
    with (run / "loss_log.csv").open() as f:
        secs = [float(r["sec"]) for r in csv.DictReader(f)]
    steady = secs[2:] or secs
    med = statistics.median(steady)
    return {"steps": len(secs), "median_step_s": round(med, 4),
            "samples_per_s": round(batch / med, 2)}  # fmt: skip


def bench_train(
    data: Path, work: Path, *, preset: str, batch: int, steps: int, gpu: bool
) -> list[dict[str, Any]]:
    """Training samples/s: 1 process (1 and 2 threads) vs 2 DDP processes of 1 thread."""
    n = len(list((data / "samples").glob("[0-9]*")))
    epochs = max(1, -(-steps * batch // n))
    common = ["train", "--data", str(data), "--preset", preset, "--batch-size", str(batch),
              "--n-epochs", str(epochs), "--n-epochs-decay", "0", "--no-progress"]  # fmt: skip
    py = [sys.executable, "-m", "gentlegrasp"]
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone",
                "--nproc_per_node", "2", "-m", "gentlegrasp"]  # fmt: skip
    runs = [
        ("1 process, 1 thread", py, ["--device", "cpu", "--threads", "1"], 1),
        ("1 process, 2 threads", py, ["--device", "cpu", "--threads", "2"], 1),
        ("2 DDP processes (gloo), 1 thread each", torchrun,
         ["--device", "cpu", "--threads", "1"], 2),
    ]  # fmt: skip
    if gpu:
        runs.append(("1 GPU process, AMP auto", py, ["--device", "cuda"], 1))
    rows = []
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for label, launcher, extra, procs in runs:
        out = work / f"train_{len(rows)}"
        t = time.perf_counter()
        p = subprocess.run([*launcher, *common, "--out", str(out), *extra], env=env,
                           capture_output=True, text=True)  # fmt: skip
        if p.returncode != 0:
            raise SystemExit(f"{label}: failed\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
        rows.append({"config": label, "processes": procs, "wall_s": round(time.perf_counter() - t, 2),
                     **_step_rate(out, batch)})  # fmt: skip
    return rows


def main() -> None:
    from _args import ArgumentParser, check_backends, check_out_file, int_range, positive

    from gentlegrasp_pix2pix import PRESETS

    ap = ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--scenes", type=positive, default=12)
    ap.add_argument("--size", type=int_range(16, 2048), default=256)
    ap.add_argument(
        "--preset", default="cpu", choices=sorted(PRESETS), help="training model preset"
    )
    ap.add_argument(
        "--batch",
        type=int_range(2, 1024),
        default=4,
        help="global training batch (split over 2 DDP processes: at least 2)",
    )
    ap.add_argument("--train-steps", type=positive, default=10)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/scaling.json"))
    a = ap.parse_args()
    check_backends(ap, [a.backend])
    check_out_file(ap, a.out)
    from gentlegrasp.dataset import GenerateArgs, check_args
    from gentlegrasp.errors import UserError

    try:  # generate's own range checks, before Ray or any worker starts
        check_args(GenerateArgs(backend=a.backend, split="train", scenes=a.scenes, size=a.size), 2)
    except UserError as e:
        ap.error(str(e))

    import torch

    gpu = torch.cuda.is_available()
    load0 = os.getloadavg()[0]  # a shared machine: other work skews every rate
    work = Path(tempfile.mkdtemp(prefix="gg-bench-scaling-"))
    try:
        gen = bench_generate(a.backend, a.scenes, a.size, work)
        train = bench_train(work / "gen_1", work, preset=a.preset, batch=a.batch,
                            steps=a.train_steps, gpu=gpu)  # fmt: skip
    finally:
        shutil.rmtree(work, ignore_errors=True)
    import ray

    result = {
        "command": "python benchmarks/bench_scaling.py " + " ".join(sys.argv[1:]),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "gpu": torch.cuda.get_device_name(0) if gpu else None,
        "load_average_1min": {"start": round(load0, 2), "end": round(os.getloadavg()[0], 2)},
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "ray": ray.__version__,
        },  # fmt: skip
        "generate": gen,
        "train": {"preset": a.preset, "global_batch": a.batch, "rows": train},
    }
    from gentlegrasp.io import atomic_write_text

    atomic_write_text(a.out, json.dumps(result, indent=1) + "\n")
    print(f"CPU: {result['cpu']} ({result['cpu_count']} logical); GPU: {result['gpu'] or 'none'}; "
          f"load average {result['load_average_1min']}")  # fmt: skip
    print(f"\ngenerate ({gen['backend']}, {gen['scenes']} scenes, {gen['size']} px; files "
          f"identical: {gen['identical_files']})")  # fmt: skip
    print(f"| {'configuration':<34} | samples/s | wall s | note |")
    print(f"|{'-' * 36}|-----------|--------|------|")
    for r in gen["rows"]:
        note = (f"Ray start {r['ray_start_s']} s apart; {r['samples_per_s_incl_ray_start']}/s "
                "with it") if "ray_start_s" in r else ""  # fmt: skip
        print(f"| {r['config']:<34} | {r['samples_per_s']:>9} | {r['wall_s']:>6} | {note} |")
    print(f"\ntrain (preset {a.preset}, global batch {a.batch})")
    print(f"| {'configuration':<40} | samples/s | median step s |")
    print(f"|{'-' * 42}|-----------|---------------|")
    for r in train:
        print(f"| {r['config']:<40} | {r['samples_per_s']:>9} | {r['median_step_s']:>13} |")
    print(f"\nwrote {a.out}")


if __name__ == "__main__":
    main()
