"""Dataset-generator speed per backend: samples per second at 256x256 and 640x480 with 1 and 2
worker processes, plus the per-frame render time and the scene reset (drop + settle) time of
each backend, all measured in one run; with both backends also the depth and label
difference of the same saved scenes rendered in each.

    python benchmarks/bench_dataset.py                      # pybullet + mujoco, 4 scenes each
    python benchmarks/bench_dataset.py --scenes 6 --workers 1 2 --backends mujoco
    python benchmarks/bench_dataset.py --per-core --backends mujoco --scenes 60 --compare ../main
    python benchmarks/bench_dataset.py --per-core --backends mujoco --variant profile=fast

``--per-core`` measures instead samples per second of one pinned core (one process, every
thread pool at one thread; CPU seconds and wall seconds) for this checkout and each
``--compare`` source tree, in alternating runs (:mod:`_core_rate`), and writes
benchmarks/results/dataset_per_core.json.

Each configuration runs ``gentlegrasp.dataset.generate`` into a fresh temporary folder (bin
scenes of ``--items`` items), so the rate includes starting the worker processes and the
backend; model files are written to a shared cache before timing. Writes a table and
benchmarks/results/dataset.json (``--out``).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SIZES = {"256x256": (256, 256), "640x480": (640, 480)}


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("mujoco", "pybullet", "numpy", "opencv-python-headless"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "-"
    return out


def _cpu_model() -> str:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _core_rate import cpu_model

    return cpu_model()


def _warm_cache(cache: str) -> None:
    """Write every model file once (item meshes, URDFs) so no timed run pays for it."""
    from gentlegrasp.world import environment_urdf, item_names, item_urdf, robot_urdf

    robot_urdf(cache)
    for mode in ("table", "bin"):
        environment_urdf(mode, cache)
    for name in item_names():
        item_urdf(name, cache)  # also writes the OBJ meshes the MJCF uses


def bench_frames(backend: str, cache: str, items: int, repeats: int) -> dict[str, Any]:
    """Median reset (bin scene, drop + settle) and render times of one backend, in process."""
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.types import SceneSpec
    from gentlegrasp.world import sr305_intrinsics, stiffness_image

    be = get_registry().create("backends", backend, {"cache_dir": cache})
    try:
        resets = []
        for seed in range(repeats):
            t = time.perf_counter()
            be.reset(SceneSpec(mode="bin", split="train", num_items=items, seed=seed))
            resets.append(time.perf_counter() - t)
        T = be.observation_pose()
        out: dict[str, Any] = {"backend": backend, "reset_bin_ms": 1e3 * statistics.median(resets)}
        for label, (W, H) in SIZES.items():
            K = sr305_intrinsics(W, H)
            be.render(K, T)  # warm-up (GL context, buffers)
            ts, gt = [], []
            items = list(be.state().items)
            for _ in range(repeats):
                t = time.perf_counter()
                r = be.render(K, T)
                ts.append(time.perf_counter() - t)
                t = time.perf_counter()
                stiffness_image(r.depth, r.segmentation, K, T, items)
                gt.append(time.perf_counter() - t)
            out[f"render_{label}_ms"] = 1e3 * statistics.median(ts)
            out[f"stiffness_gt_{label}_ms"] = 1e3 * statistics.median(gt)
    finally:
        be.close()
    return out


def compare_backends(cache: str, items: int, scenes: int = 3) -> list[dict[str, Any]]:
    """Settle bin scenes in one backend, load them into the other, render both at 256x256:
    depth difference on pixels that are items in both, label agreement, item IoU."""
    import numpy as np

    from gentlegrasp.plugins import get_registry
    from gentlegrasp.types import SceneSpec
    from gentlegrasp.world import sr305_intrinsics

    reg = get_registry()
    be = {n: reg.create("backends", n, {"cache_dir": cache}) for n in ("pybullet", "mujoco")}
    K = sr305_intrinsics(256, 256)
    rows = []
    try:
        for src, dst in (("mujoco", "pybullet"), ("pybullet", "mujoco")):
            for seed in range(scenes):
                spec = SceneSpec(mode="bin", split="train", num_items=items, seed=seed)
                be[dst].reset(be[src].reset(spec))
                a, b = (be[n].render(K, be[n].observation_pose()) for n in ("pybullet", "mujoco"))
                both = (a.segmentation > 0) & (b.segmentation > 0)
                either = (a.segmentation > 0) | (b.segmentation > 0)
                diff = np.abs(a.depth - b.depth)[both]
                same = a.segmentation == b.segmentation
                rows.append(
                    {
                        "settled_in": src,
                        "seed": seed,
                        "item_px": int(both.sum()),
                        "median_abs_depth_diff_mm": float(np.median(diff) * 1e3),
                        "p99_abs_depth_diff_mm": float(np.percentile(diff, 99) * 1e3),
                        "label_agreement": float(same.mean()),
                        "item_iou": float((same & either).sum() / either.sum()),
                    }
                )
    finally:
        for b_ in be.values():
            b_.close()
    return rows


def _startup_s(args: Any, workers: int) -> float:
    """Seconds to start ``workers`` generator workers with their backend (no samples): the
    in-process backend for 1 worker, spawned processes for more (as ``generate`` does)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from gentlegrasp import dataset

    # profiling-only hook: generate's private worker initializer, timed without samples
    t = time.perf_counter()
    if workers == 1:
        dataset._worker_init(args)
        dataset._WORKER.pop("backend").close()
        return time.perf_counter() - t
    nap = 0.3  # each worker runs the initializer before its first task
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=dataset._worker_init,
        initargs=(args,),
    ) as pool:
        list(pool.map(time.sleep, [nap] * workers))
    return time.perf_counter() - t - nap


def bench_generate(
    backend: str, size: tuple[int, int], workers: int, scenes: int, items: int, cache: str
) -> dict[str, Any]:
    """Wall time of ``generate`` for ``scenes`` bin scenes into a fresh folder."""
    from gentlegrasp.dataset import GenerateArgs, generate

    W, H = size
    args = GenerateArgs(
        backend=backend,
        split="train",
        scenes=scenes,
        seed=0,
        size=W,
        height=H,
        mode="bin",
        items_per_scene=items,
        backend_options=(("cache_dir", cache),),
    )
    with tempfile.TemporaryDirectory(prefix="gg-bench-") as tmp:
        t = time.perf_counter()
        generate(args, Path(tmp) / "ds", workers=workers, progress=False)
        wall = time.perf_counter() - t
        n = len(list((Path(tmp) / "ds" / "samples").glob("[0-9]" * 6)))
    if n != scenes:
        raise RuntimeError(f"{backend} {W}x{H} x{workers}: {n} samples written, expected {scenes}")
    start = _startup_s(args, workers)
    return {
        "backend": backend,
        "size": f"{W}x{H}",
        "workers": workers,
        "scenes": scenes,
        "wall_s": wall,
        "samples_per_s": scenes / wall,
        "startup_s": start,
        "samples_per_s_after_startup": scenes / max(wall - start, 1e-3),
    }


def main(argv: list[str] | None = None) -> int:
    from _args import ArgumentParser

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", nargs="+", default=["pybullet", "mujoco"])
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--scenes", type=int, default=4, help="scenes per configuration")
    ap.add_argument("--items", type=int, default=4, help="items per bin scene")
    ap.add_argument("--repeats", type=int, default=5, help="renders/resets timed per backend")
    ap.add_argument("--out", default=None, help="JSON file (default benchmarks/results/...)")
    ap.add_argument("--per-core", action="store_true", help="samples/s of one pinned core")
    ap.add_argument("--compare", nargs="*", default=[], help="--per-core: other source trees")
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="--per-core: also this checkout with this backend option (JSON value), e.g. "
        "settle_timestep=0.004, or profile=fast (generate --profile); repeat for more variants",
    )
    ap.add_argument("--mode", default="bin", choices=["bin", "table", "mixed"])
    ap.add_argument("--size", type=int, default=256, help="--per-core: image size (px)")
    a = ap.parse_args(argv)
    if a.per_core:
        return _main_per_core(a)
    if a.variant or a.compare:  # were ignored: a run without the variant asked for
        ap.error("--variant and --compare apply only with --per-core")
    a.out = a.out or "benchmarks/results/dataset.json"
    if a.scenes < 1 or a.items < 1 or a.repeats < 1 or min(a.workers) < 1:
        ap.error("--scenes, --items, --repeats and --workers must be >= 1")

    from rich.console import Console
    from rich.table import Table

    from gentlegrasp.plugins import get_registry

    known = get_registry().names("backends")
    for b in a.backends:
        if b not in known:
            ap.error(f"--backends: unknown backend {b!r}; registered: {', '.join(known)}")
    console = Console()
    cache = tempfile.mkdtemp(prefix="gg-bench-cache-")
    _warm_cache(cache)
    frames = []
    for b in a.backends:
        console.print(f"[bold]{b}[/]: reset and render times ...")
        frames.append(bench_frames(b, cache, a.items, a.repeats))
    cross = []
    if {"pybullet", "mujoco"} <= set(a.backends):
        console.print("cross-backend renders of the same saved scenes ...")
        cross = compare_backends(cache, a.items)
    runs = []
    for b in a.backends:
        for s in a.sizes:
            for w in a.workers:
                console.print(f"[bold]{b}[/] {s}, {w} worker(s): generating {a.scenes} scenes ...")
                runs.append(bench_generate(b, SIZES[s], w, a.scenes, a.items, cache))

    t1 = Table(title=f"Dataset generator: bin scenes of {a.items} items, {a.scenes} per row")
    t1.caption = "start = worker + backend start-up (timed alone); net/s = scenes / (wall - start)"
    for col in ("backend", "size", "workers", "wall s", "samples/s", "vs 1w", "start s", "net/s"):
        t1.add_column(col, justify="right" if col not in ("backend", "size") else "left")
    base = {(r["backend"], r["size"]): r for r in runs if r["workers"] == 1}
    for r in runs:
        b1 = base.get((r["backend"], r["size"]))
        ratio = r["samples_per_s"] / b1["samples_per_s"] if b1 else float("nan")
        r["speedup_vs_1_worker"] = ratio
        t1.add_row(
            r["backend"],
            r["size"],
            str(r["workers"]),
            f"{r['wall_s']:.2f}",
            f"{r['samples_per_s']:.2f}",
            f"{ratio:.2f}x",
            f"{r['startup_s']:.2f}",
            f"{r['samples_per_s_after_startup']:.2f}",
        )
    t2 = Table(title=f"Per frame, in process (median of {a.repeats}, ms)")
    t2.caption = "ms; GT = ground-truth stiffness image (world.stiffness_image), part of render"
    cols = ["backend", "reset bin"]
    cols += [f"render {s}" for s in SIZES] + [f"GT {s}" for s in SIZES]
    for col in cols:
        t2.add_column(col, justify="left" if col == "backend" else "right")
    for f in frames:
        t2.add_row(
            f["backend"],
            f"{f['reset_bin_ms']:.1f}",
            *[f"{f[f'render_{s}_ms']:.1f}" for s in SIZES],
            *[f"{f[f'stiffness_gt_{s}_ms']:.1f}" for s in SIZES],
        )
    console.print(t1)
    console.print(t2)
    if cross:
        t3 = Table(title="Same saved scene rendered in PyBullet and MuJoCo (256x256)")
        t3.caption = "depth differences on pixels that are items in both renders"
        for col in ("settled in", "seed", "item px", "median mm", "p99 mm", "labels", "IoU"):
            t3.add_column(col, justify="left" if col == "settled in" else "right")
        for r in cross:
            t3.add_row(
                r["settled_in"],
                str(r["seed"]),
                str(r["item_px"]),
                f"{r['median_abs_depth_diff_mm']:.5f}",
                f"{r['p99_abs_depth_diff_mm']:.4f}",
                f"{100 * r['label_agreement']:.3f} %",
                f"{r['item_iou']:.4f}",
            )
        console.print(t3)
    result = {
        "benchmark": "dataset",
        "machine": {
            "cpu_model": _cpu_model(),
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
            **_versions(),
        },
        "args": vars(a),
        "generate": runs,
        "frames": frames,
        "cross_backend": cross,
        "notes": "samples/s include starting the worker processes and the backend; start-up "
        "is timed separately (same workers, no samples) and 'after start-up' subtracts it; "
        "render times include the ground-truth stiffness image (gentlegrasp.world."
        "stiffness_image), also timed alone",
    }
    from gentlegrasp.io import atomic_write_text

    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result, indent=1))
    console.print(f"wrote {out}")
    return 0


def _check_per_core_args(a: Any, options: dict[str, Any]) -> None:
    """Raise :class:`UserError` where ``generate`` would refuse a ``--per-core`` run of these
    arguments and variant ``options`` (the key ``profile`` is ``GenerateArgs.profile``)."""
    from gentlegrasp.dataset import FAST_BACKEND_OPTIONS, GenerateArgs, check_args
    from gentlegrasp.errors import UserError
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.validation import validate_model

    opts = dict(options)
    profile = opts.pop("profile", "default")
    what = "--variant " + ",".join(f"{k}={v!r}" for k, v in options.items()) if options else ""
    for backend in a.backends:
        args = GenerateArgs(
            backend=backend, split="train", scenes=a.scenes, size=a.size, mode=a.mode,
            items_per_scene=a.items, backend_options=tuple(sorted(opts.items())),
            profile=str(profile),
        )  # fmt: skip
        check_args(args, 1)
        if args.profile == "fast" and backend not in FAST_BACKEND_OPTIONS:
            raise UserError(f"{what}: --profile fast is defined for mujoco only, not {backend!r}")
        reg = get_registry().get("backends", backend, where="--backends")
        if reg.config is not None:
            validate_model(
                reg.config, args.backend_config(), where=f"{what}: backend" if what else "backend"
            )


def _main_per_core(a: Any) -> int:
    """``--per-core``: this checkout and the ``--compare`` trees, one pinned core each."""
    from rich.console import Console
    from rich.table import Table

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _core_rate import cpu_model, per_core
    from _machine import SPEED_PROBE_NOTE, speed_probe

    here = Path(__file__).resolve().parents[1]
    trees: list[tuple[Path, dict[str, Any]]] = [(here, {})]
    for v in a.variant:
        key, sep, val = v.partition("=")
        if not sep or not key or not val:
            print(f"error: --variant {v!r}: expected KEY=VALUE (VALUE as JSON)", file=sys.stderr)
            return 2
        try:
            parsed = json.loads(val)
        except ValueError:
            parsed = val  # a plain word: a string (profile=fast)
        trees.append((here, {key: parsed}))
    trees += [(Path(t).resolve(), {}) for t in a.compare]
    for t, _ in trees:
        if not (t / "core" / "gentlegrasp" / "__init__.py").is_file():
            print(f"error: --compare {t}: not a gentlegrasp source tree", file=sys.stderr)
            return 2
    from gentlegrasp.errors import UserError

    try:  # bad values fail here in one line, not as a child's traceback after the warm-up
        for opts in {json.dumps(o, sort_keys=True): o for _, o in trees}.values():
            _check_per_core_args(a, opts)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cache = tempfile.mkdtemp(prefix="gg-bench-cache-")
    _warm_cache(cache)
    probe_before = speed_probe()
    rows = per_core(
        trees,
        backends=a.backends,
        scenes=a.scenes,
        size=a.size,
        mode=a.mode,
        items=a.items,
        repeats=a.repeats,
        cache=cache,
    )
    cpu = cpu_model()
    probe_after = speed_probe()
    t = Table(
        title=f"generate, one pinned core: {a.mode} scenes of {a.items} items, "
        f"{a.size}x{a.size}, {a.scenes} scenes x {a.repeats} runs (median)"
    )
    t.caption = (
        f"CPU: {cpu}; samples/CPU-s = the rate of a core doing nothing else; machine speed "
        f"probe, CPU ms before / after: python {probe_before['python_cpu_ms']} / "
        f"{probe_after['python_cpu_ms']}, opencv {probe_before['opencv_cpu_ms']} / "
        f"{probe_after['opencv_cpu_ms']}"
    )
    for col in ("tree", "options", "backend", "CPU ms/sample", "samples/CPU-s", "samples/wall-s"):
        t.add_column(col, justify="left" if col in ("tree", "options", "backend") else "right")
    for r in rows:
        t.add_row(
            r["tree"],
            ", ".join(f"{k}={v}" for k, v in r["backend_options"].items()) or "-",
            r["backend"],
            f"{r['cpu_ms_per_sample']:.1f}",
            f"{r['per_cpu_s']:.2f}",
            f"{r['per_wall_s']:.2f}",
        )
    Console(width=max(120, Console().width)).print(t)
    result = {
        "benchmark": "dataset_per_core",
        "machine": {
            "cpu_model": cpu,
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "loadavg": list(os.getloadavg()),
            "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
            **_versions(),
            "speed_probe_before_after": [probe_before, probe_after],
            "speed_probe_note": SPEED_PROBE_NOTE,
        },
        "args": vars(a),
        "rows": rows,
    }
    from gentlegrasp.io import atomic_write_text

    out = Path(a.out or "benchmarks/results/dataset_per_core.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
