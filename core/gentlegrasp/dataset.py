"""Paired dataset generator (paper §3.1.1): drop items, settle, capture RGB / depth / stiffness.

Layout (``gentlegrasp.dataset/1``)::

    DIR/dataset.json              arguments and intrinsics; written first, checked on resume
    DIR/samples/000000/           one folder per scene, complete or absent:
        rgb.png                   (H, W, 3) uint8
        depth.png                 (H, W) uint16 mm, ideal render, 0 = missing
        depth_noisy.png           (H, W) uint16 mm, SR305 noise model, 0 = missing
        stiffness.png             (H, W) uint8 = round(255 * s), 0 on background
        seg.png                   (H, W) uint8 labels (uint16 past 255 items), 0 = background
        meta.json                 per-scene seed, camera pose, item poses, backend
    DIR/aligned/                  optional pix2pix A|B export

Each sample is written into ``samples/.tmp-NNNNNN-PID`` and renamed into place, so a run killed
at any moment (even SIGKILL) leaves only complete samples; running the same command again skips
them and finishes the rest. Every scene's seed is derived from ``(seed, index)`` alone, so the
dataset does not depend on the number of workers or on interruptions.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError
from .io import atomic_write_text, write_png
from .types import SceneSpec

__all__ = [
    "DATASET_FORMAT",
    "GenerateArgs",
    "generate",
    "iter_samples",
    "load_sample",
    "scene_seed",
]

DATASET_FORMAT = "gentlegrasp.dataset/1"
SAMPLE_FILES = ("rgb.png", "depth.png", "depth_noisy.png", "stiffness.png", "seg.png", "meta.json")
_ALLOWED_TOP = {"dataset.json", "samples", "aligned"}


@dataclass(frozen=True)
class GenerateArgs:
    backend: str
    split: str
    scenes: int
    seed: int = 0
    size: int = 256
    mode: str = "bin"
    items_per_scene: int = 4
    backend_options: tuple[tuple[str, Any], ...] = ()
    #: image height in pixels; None = ``size`` (square images). Width is always ``size``.
    height: int | None = None

    def identity(self) -> dict[str, Any]:
        """What must match for a resumed run to continue the same dataset."""
        d = asdict(self)
        d.pop("scenes")
        d["backend_options"] = dict(self.backend_options)
        return d


def scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index``: a function of ``(seed, index)`` only."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


def mm_u16(depth_m: np.ndarray) -> np.ndarray:
    """float32 metres (NaN = missing) -> uint16 millimetres (0 = missing)."""
    mm = np.round(np.nan_to_num(depth_m, nan=0.0) * 1000.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def stiffness_u8(s: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.nan_to_num(s, nan=0.0) * 255.0), 0, 255).astype(np.uint8)


def scene_spec_for(args: GenerateArgs, seed: int) -> SceneSpec:
    """The scene of one sample. ``mixed`` draws, from the scene's seed alone, a single item on
    the table (30 %) or 1..items_per_scene items dropped into the bin (70 %)."""
    if args.mode != "mixed":
        return SceneSpec(
            mode=args.mode, split=args.split, num_items=args.items_per_scene, seed=seed
        )
    rng = np.random.default_rng(seed)
    if rng.random() < 0.3:
        return SceneSpec(mode="table", split=args.split, num_items=1, seed=seed)
    n = int(rng.integers(1, args.items_per_scene + 1))
    return SceneSpec(mode="bin", split=args.split, num_items=n, seed=seed)


# ---------------------------------------------------------------------------------- workers
_WORKER: dict[str, Any] = {}


def _worker_init(args: GenerateArgs) -> None:
    from .plugins import get_registry

    reg = get_registry()
    _WORKER["args"] = args
    _WORKER["registry"] = reg
    _WORKER["backend"] = reg.create(
        "backends", args.backend, dict(args.backend_options), where="--backend"
    )


def _make_sample(index: int, out: str) -> int:
    args: GenerateArgs = _WORKER["args"]
    reg = _WORKER["registry"]
    backend = _WORKER["backend"]
    seed = scene_seed(args.seed, index)
    spec = scene_spec_for(args, seed)
    state = backend.reset(spec)
    sensor = reg.create(
        "sensors",
        "sr305",
        {"width": args.size, "height": args.height or args.size, "seed": seed},
        where="sensor",
    )
    frame = sensor.capture(backend)
    samples = Path(out) / "samples"
    final = samples / f"{index:06d}"
    tmp = samples / f".tmp-{index:06d}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    write_png(tmp / "rgb.png", frame.rgb)
    write_png(
        tmp / "depth.png",
        mm_u16(frame.depth_ideal if frame.depth_ideal is not None else frame.depth),
    )
    write_png(tmp / "depth_noisy.png", mm_u16(frame.depth))
    write_png(tmp / "stiffness.png", stiffness_u8(frame.stiffness_gt))
    seg = frame.segmentation
    write_png(tmp / "seg.png", seg.astype(np.uint8 if seg.max() < 256 else np.uint16))
    meta = {
        "index": index,
        "seed": seed,
        "backend": args.backend,
        "mode": state.mode,
        "split": args.split,
        "intrinsics": frame.intrinsics.to_dict(),
        "T_world_cam": frame.T_world_cam.tolist(),
        "items": [{"name": it.name, "pose": it.pose.tolist()} for it in state.items],
    }
    atomic_write_text(tmp / "meta.json", json.dumps(meta, indent=1))
    if final.exists():  # another worker finished it first: keep the one in place
        shutil.rmtree(tmp)
    else:
        os.replace(tmp, final)
    return index


# ---------------------------------------------------------------------------------- driver
def _check_out_dir(out: Path, args: GenerateArgs) -> None:
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    if not out.exists():
        return
    for leftover in out.glob(".dataset.json.*.tmp"):  # an interrupted atomic write
        leftover.unlink()
    entries = {p.name for p in out.iterdir()}
    info = out / "dataset.json"
    if not entries:
        return
    if "dataset.json" not in entries:
        raise UserError(
            f"{out}: folder is not empty and holds no dataset.json ({', '.join(sorted(entries)[:5])}...); "
            "refusing to write into a folder with foreign files. Choose a new or empty --out."
        )
    foreign = entries - _ALLOWED_TOP
    if foreign:
        raise UserError(
            f"{out}: holds foreign files next to the dataset: {', '.join(sorted(foreign))}"
        )
    try:
        existing = json.loads(info.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{info}: corrupt dataset.json ({e})") from None
    if existing.get("format") != DATASET_FORMAT:
        raise UserError(f"{info}: not a {DATASET_FORMAT} dataset")
    mismatch = {
        k: (existing.get("args", {}).get(k), v)
        for k, v in args.identity().items()
        if existing.get("args", {}).get(k) != v
    }
    if mismatch:
        desc = ", ".join(
            f"{k}: folder has {a!r}, command asks {b!r}" for k, (a, b) in mismatch.items()
        )
        raise UserError(
            f"{out}: holds a dataset made with other arguments ({desc}); use another --out"
        )


def generate(
    args: GenerateArgs, out: str | Path, *, workers: int = 1, progress: bool = True
) -> dict[str, Any]:
    """Generate (or finish) the dataset of ``args`` in ``out``; returns the dataset.json content."""
    from .plugins import get_registry

    if args.scenes < 1:
        raise UserError(f"--scenes: expected >= 1, got {args.scenes}")
    if workers < 1:
        raise UserError(f"--workers: expected >= 1, got {workers}")
    if args.size < 16 or args.size > 2048:
        raise UserError(f"--size: expected 16-2048 pixels, got {args.size}")
    if args.height is not None and not 16 <= args.height <= 2048:
        raise UserError(f"height: expected 16-2048 pixels, got {args.height}")
    reg = get_registry()
    reg.get("backends", args.backend, where="--backend")
    reg.get("sensors", "sr305", where="sensor")
    out = Path(out)
    _check_out_dir(out, args)
    samples = out / "samples"
    samples.mkdir(parents=True, exist_ok=True)
    for stale in samples.glob(".tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    info = {
        "format": DATASET_FORMAT,
        "args": args.identity(),
        "backend": args.backend,
        "split": args.split,
        "mode": args.mode,
        "size": [args.size, args.height or args.size],
        "seed": args.seed,
        "depth_scale_mm": 1.0,
        "stiffness_tones": 10,
        "created_by": "gentlegrasp generate",
    }
    info_path = out / "dataset.json"
    if info_path.exists():
        info["scenes"] = max(args.scenes, json.loads(info_path.read_text()).get("scenes", 0))
    else:
        info["scenes"] = args.scenes
    atomic_write_text(info_path, json.dumps(info, indent=1))
    todo = [i for i in range(args.scenes) if not (samples / f"{i:06d}" / "meta.json").exists()]
    done0 = args.scenes - len(todo)

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not progress,
    ) as bar:
        task = bar.add_task(f"{args.backend}/{args.split}", total=args.scenes, completed=done0)
        if workers == 1 or len(todo) <= 1:
            _worker_init(args)
            try:
                for i in todo:
                    _make_sample(i, str(out))
                    bar.advance(task)
            finally:
                _WORKER.pop("backend").close()
        else:
            with ProcessPoolExecutor(
                max_workers=workers,
                mp_context=get_context("spawn"),
                initializer=_worker_init,
                initargs=(args,),
            ) as pool:
                for _ in pool.map(_make_sample, todo, [str(out)] * len(todo), chunksize=1):
                    bar.advance(task)
    first = load_sample(samples / f"{0:06d}")
    info["intrinsics"] = first["meta"]["intrinsics"]
    atomic_write_text(info_path, json.dumps(info, indent=1))
    return info


def export_aligned(out: str | Path, *, input: str = "depth") -> Path:
    """Write pix2pix's aligned layout: ``aligned/NNNNNN.png`` = A (input) | B (stiffness), RGB."""
    from .io import read_png
    from .preprocess import contrast_emphasis, inpaint_depth

    out = Path(out)
    dst = out / "aligned"
    dst.mkdir(exist_ok=True)
    for d in iter_samples(out):
        if input == "depth":
            depth = read_png(d / "depth_noisy.png").astype(np.float32) / 1000.0
            depth[depth == 0] = np.nan
            a = (contrast_emphasis(inpaint_depth(depth)) * 255).astype(np.uint8)
            a = np.repeat(a[..., None], 3, axis=2)
        elif input == "rgb":
            a = read_png(d / "rgb.png")
        else:
            raise UserError(f"--export-aligned: expected 'depth' or 'rgb', got {input!r}")
        b = np.repeat(read_png(d / "stiffness.png")[..., None], 3, axis=2)
        write_png(dst / f"{d.name}.png", np.hstack([a, b]))
    return dst


def iter_samples(root: str | Path) -> Iterator[Path]:
    """Complete sample folders of a dataset, in index order."""
    root = Path(root)
    if not (root / "dataset.json").is_file():
        raise UserError(f"{root}: not a gentlegrasp dataset (no dataset.json)")
    for d in sorted((root / "samples").glob("[0-9]" * 6)):
        if (d / "meta.json").is_file():
            yield d


def load_sample(d: str | Path) -> dict[str, Any]:
    """Read one sample folder into arrays: depth in metres (NaN missing), stiffness in [0, 1]."""
    from .io import read_png

    d = Path(d)
    missing = [f for f in SAMPLE_FILES if not (d / f).is_file()]
    if missing:
        raise UserError(f"{d}: incomplete sample, missing {', '.join(missing)}")

    def depth(name: str) -> np.ndarray:
        m = read_png(d / name).astype(np.float32) / 1000.0
        m[m == 0] = np.nan
        return m

    return {
        "rgb": read_png(d / "rgb.png"),
        "depth": depth("depth.png"),
        "depth_noisy": depth("depth_noisy.png"),
        "stiffness": read_png(d / "stiffness.png").astype(np.float32) / 255.0,
        "segmentation": read_png(d / "seg.png").astype(np.int32),
        "meta": json.loads((d / "meta.json").read_text()),
    }
