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
dataset does not depend on the number of workers or on interruptions. A write error (disk full,
read-only folder) stops the run with a :class:`UserError` and removes the half-written sample.
Worker processes die with the parent (``PR_SET_PDEATHSIG`` on Linux, plus a watchdog thread), so
a SIGKILLed ``generate --workers N`` leaves no process behind.

Ctrl-C, SIGTERM or SIGHUP (to the generating process alone or to its whole group) end the
command within about a second, whatever a worker is doing: the workers are ended and waited
for and the samples they were writing removed (nothing is written after the command has
ended), one line ``interrupted`` / ``terminated``, exit 130 / 143 (129), the complete samples
kept for a resume. The workers ignore Ctrl-C (the generating process handles it for them).
The pool is :mod:`gentlegrasp._workers`', shared with ``evaluate grasps``.

Profiles (``--profile``): ``default`` makes the reference dataset (pinned byte for byte by
tests/test_dataset_reference.py). ``fast`` (MuJoCo only) trades that for speed: the backend
options of :data:`FAST_BACKEND_OPTIONS` (longer settle steps, earlier rest checks, one
compiled model reused for every scene, the parked robot and resting items asleep while items
settle, the robot left out of the images: another, equally valid dataset of the same scene
distribution), RGB and depth PNGs with other filters and zlib strategies (:data:`FAST_PNG`: the
same pixels, other bytes) and no
``fsync`` per file; one ``syncfs`` of the dataset's filesystem at the end of the run instead.
A killed process still leaves only complete samples (the folder rename publishes them); what
is lost is durability against a power cut or an OS crash *during* the run, which may leave
the samples of the last seconds with empty files (docs/mujoco.md, "Data generation speed").
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._progress import progress_bar
from ._workers import max_local_workers, worker_pool
from .errors import UserError
from .io import (
    _signals_deferred,
    _terminate_raises,
    atomic_write_text,
    encode_png,
    loads_json,
    out_lock,
    write_failure,
    write_png,
)
from .types import SceneSpec

__all__ = [
    "DATASET_FORMAT",
    "FAST_BACKEND_OPTIONS",
    "PROFILES",
    "GenerateArgs",
    "check_args",
    "complete_samples",
    "generate",
    "iter_samples",
    "load_sample",
    "scene_seed",
]

DATASET_FORMAT = "gentlegrasp.dataset/1"
#: sample folders are named with 6 digits
MAX_SCENES = 1_000_000
#: the scene config's limit (``scene.num_items``)
MAX_ITEMS_PER_SCENE = 20
MODES = ("bin", "table", "mixed")
SPLITS = ("train", "unknown")
#: ``--profile`` values: the reference dataset, or the fast one (see the module notes)
PROFILES = ("default", "fast")
#: backend options of the fast profile, per backend that has one (explicit options win)
FAST_BACKEND_OPTIONS: dict[str, dict[str, Any]] = {
    "mujoco": {
        "settle_timestep": 0.004,
        "settle_check_interval": 0.02,
        "settle_rest_checks": 2,
        "reuse_model": True,
        "settle_sleep": True,
        "render_robot": False,
    },
}
#: revision of what the fast profile does (its options and file settings); a fast dataset of an
#: older revision is not resumed (its piles would differ from the new samples'): 2 = with
#: ``settle_sleep`` and the PNG settings of :data:`FAST_PNG`
FAST_PROFILE_VERSION = 2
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
    #: draw each scene's items from these catalog names instead of ``split`` (``--items``)
    items: tuple[str, ...] = ()
    #: one of :data:`PROFILES` (``--profile``): "default" or "fast" (see the module notes)
    profile: str = "default"

    def identity(self) -> dict[str, Any]:
        """What must match for a resumed run to continue the same dataset."""
        d = asdict(self)
        d.pop("scenes")
        d["backend_options"] = dict(self.backend_options)
        if self.items:
            d["items"] = list(self.items)
        else:  # datasets made before --items existed keep their identity
            d.pop("items")
        if self.profile == "default":  # and those made before --profile existed
            d.pop("profile")
        else:
            d["fast_profile"] = FAST_PROFILE_VERSION
        if self.backend == "mujoco":  # its RGB comes from the MJCF's lights (review 40 D2)
            from .world.mjcf import LIGHTING_REVISION

            d["mjcf_lighting"] = LIGHTING_REVISION
        return d

    def backend_config(self) -> dict[str, Any]:
        """The options the backend is made with: the profile's preset
        (:data:`FAST_BACKEND_OPTIONS`), then ``backend_options`` over it."""
        opts = dict(FAST_BACKEND_OPTIONS.get(self.backend, {})) if self.profile == "fast" else {}
        opts.update(dict(self.backend_options))
        return opts


def scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index``: a function of ``(seed, index)`` only."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


def mm_u16(depth_m: np.ndarray) -> np.ndarray:
    """float32 metres (NaN = missing) -> uint16 millimetres (0 = missing): the values of
    ``clip(round(nan_to_num(d) * 1000), 0, 65535)``, computed in place (infinities saturate
    alike: nan_to_num's largest float times 1000 overflows to infinity)."""
    return _scaled_uint(depth_m, 1000.0, 65535, np.uint16)


def stiffness_u8(s: np.ndarray) -> np.ndarray:
    """Scores in [0, 1] (NaN = background) -> uint8 ``round(255 s)`` (0 = background)."""
    return _scaled_uint(s, 255.0, 255, np.uint8)


def _scaled_uint(x: np.ndarray, scale: float, top: int, dtype: type) -> np.ndarray:
    """``clip(round(nan_to_num(x, nan=0) * scale), 0, top).astype(dtype)`` with one buffer."""
    v = np.multiply(x, scale)
    np.rint(v, out=v)
    v[np.isnan(v)] = 0
    np.clip(v, 0, top, out=v)
    return v.astype(dtype)


def scene_spec_for(args: GenerateArgs, seed: int) -> SceneSpec:
    """The scene of one sample. ``mixed`` draws, from the scene's seed alone, a single item on
    the table (30 %) or 1..items_per_scene items dropped into the bin (70 %)."""
    if args.mode != "mixed":
        mode, n = args.mode, args.items_per_scene
    else:
        rng = np.random.default_rng(seed)
        if rng.random() < 0.3:
            mode, n = "table", 1
        else:
            mode, n = "bin", int(rng.integers(1, args.items_per_scene + 1))
    return SceneSpec(
        mode=mode, split=args.split, num_items=n, seed=seed, items=_draw_items(args, seed, n)
    )


def _draw_items(args: GenerateArgs, seed: int, n: int) -> tuple[str, ...]:
    """``n`` names from ``args.items`` (without replacement while the list allows), from the
    scene's seed alone; () without ``--items`` (the scene draws from its split)."""
    if not args.items:
        return ()
    rng = np.random.default_rng([seed, 1])
    idx = rng.choice(len(args.items), size=n, replace=n > len(args.items))
    return tuple(args.items[int(i)] for i in idx)


# ---------------------------------------------------------------------------------- workers
_WORKER: dict[str, Any] = {}


def _pool_worker_init(args: GenerateArgs) -> None:
    """Initializer of a pool worker (after :mod:`gentlegrasp._workers`' signal part): build
    the backend and close it when the worker exits (before interpreter teardown, which the
    simulators' finalizers do not survive quietly)."""
    import atexit

    _worker_init(args)
    atexit.register(_close_worker_backend)


def _close_worker_backend() -> None:
    backend = _WORKER.pop("backend", None)
    if backend is not None:
        with contextlib.suppress(Exception):
            backend.close()


#: Mesa's llvmpipe rasteriser threads in a process that renders for ``generate`` (unless the
#: user set ``LP_NUM_THREADS``): 0 = rasterise in the calling thread
GENERATE_LP_NUM_THREADS = "0"


def _one_core_rendering() -> None:
    """Let Mesa's software rasteriser (llvmpipe) draw in the calling thread
    (``LP_NUM_THREADS=0``) unless the user chose a thread count.

    A generator process is one worker per core: with Mesa's default (one rasteriser thread per
    CPU of the process, here and in every other worker) each frame is handed to helper threads
    that compete for the same cores; drawing in the calling thread saved 0.1-0.9 CPU ms per
    256 x 256 frame on one core in two measurements, same pixels (docs/mujoco.md, "Data
    generation speed"). Mesa reads the variable when a process makes its first GL context, so
    this runs before the backend is made; it changes nothing in a process that has already
    drawn (its rasteriser keeps its threads) and nothing for a GPU driver. The in-process run
    (one worker) removes the variable again when it ends if the user had not set it."""
    os.environ.setdefault("LP_NUM_THREADS", GENERATE_LP_NUM_THREADS)


def _worker_init(args: GenerateArgs) -> None:
    """Make this process's backend (in process, a pool worker or a Ray actor), after
    :func:`_one_core_rendering`."""
    from .plugins import get_registry

    _one_core_rendering()
    reg = get_registry()
    _WORKER["args"] = args
    _WORKER["registry"] = reg
    _WORKER.pop("calls", None)  # named for this run's backend (_stage_calls)
    _WORKER["backend"] = reg.create(
        "backends", args.backend, args.backend_config(), where="--backend"
    )


def complete_samples(out: str | Path, scenes: int) -> int:
    """How many of samples ``0 .. scenes - 1`` of dataset folder ``out`` are complete."""
    return sum(_complete_sample(Path(out) / "samples" / f"{i:06d}") for i in range(scenes))


def _complete_sample(d: Path) -> bool:
    """Whether sample folder ``d`` holds every file of :data:`SAMPLE_FILES`, none of them empty
    (a sample missing one, e.g. deleted by hand, or with an empty file, as a power cut during a
    ``--profile fast`` run leaves them, is made again on resume instead of being counted as
    done; no sample file is ever empty)."""
    for f in SAMPLE_FILES:
        try:
            st = (d / f).stat()
        except OSError:
            return False
        if not stat.S_ISREG(st.st_mode) or st.st_size == 0:
            return False
    return True


def _stage_calls() -> Any:
    """This process's :class:`~gentlegrasp.pipeline.StageCalls` (made once): the calls and
    checks of `run`, so a plugin backend's failure or bad return is one line naming it."""
    calls = _WORKER.get("calls")
    if calls is None:
        from .pipeline import StageCalls, stage_who

        reg, args = _WORKER["registry"], _WORKER["args"]
        calls = _WORKER["calls"] = StageCalls(
            {
                "backend": stage_who(reg.get("backends", args.backend, where="--backend"), reg),
                "sensor": stage_who(reg.get("sensors", "sr305", where="sensor"), reg),
            }
        )
    return calls


def _make_sample(index: int, out: str) -> int:
    args: GenerateArgs = _WORKER["args"]
    reg = _WORKER["registry"]
    backend = _WORKER["backend"]
    seed = scene_seed(args.seed, index)
    spec = scene_spec_for(args, seed)
    calls = _stage_calls()
    state = calls.reset("backend", backend, spec)
    sensor = reg.create(
        "sensors",
        "sr305",
        {"width": args.size, "height": args.height or args.size, "seed": seed},
        where="sensor",
    )
    frame = calls.capture("sensor", sensor, backend)
    _publish_sample(
        Path(out), index, lambda tmp: _write_sample(tmp, frame, state, args, index, seed)
    )
    return index


def _publish_sample(out: Path, index: int, fill: Callable[[Path], None]) -> None:
    """Make sample ``index`` of the dataset in ``out``: ``fill(tmp)`` writes its files into
    ``samples/.tmp-NNNNNN-PID``, which is then renamed into place (a kill leaves the sample
    absent, never half-written). A complete sample already in place (another worker finished
    it first) is kept; a damaged one (a file deleted since) is replaced."""
    samples = out / "samples"
    final = samples / f"{index:06d}"
    tmp = samples / f".tmp-{index:06d}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        fill(tmp)
        if _complete_sample(final):
            shutil.rmtree(tmp)
        else:
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _write_new(path: Path, data: bytes) -> None:
    """Write a new file and flush it to disk (``fsync``). No temporary file of its own: it lies
    in the sample's temporary folder, which becomes visible only by the rename at the end."""
    with open(path, "xb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _write_new_unsynced(path: Path, data: bytes) -> None:
    """:func:`_write_new` without the ``fsync`` (the fast profile: one ``syncfs`` per run)."""
    with open(path, "xb") as f:
        f.write(data)


def _sync_filesystem(path: Path) -> None:
    """Flush the filesystem holding ``path`` to disk (Linux ``syncfs``; ``os.sync`` elsewhere):
    the fast profile's one flush per run instead of an ``fsync`` per file. A failed flush (a
    write-back error such as EIO; Linux >= 5.8 reports them) raises ``OSError``."""
    fd = os.open(path, os.O_RDONLY)
    try:
        syncfs = getattr(ctypes.CDLL(None, use_errno=True), "syncfs", None)
        if syncfs is None:
            os.sync()
        elif syncfs(fd) != 0:
            err = ctypes.get_errno()
            if err in (errno.ENOSYS, errno.EINVAL):  # no syncfs here: the whole system
                os.sync()
            else:
                raise OSError(err, os.strerror(err), str(path))
    finally:
        os.close(fd)


#: PNG row filter and zlib strategy (OpenCV's ``IMWRITE_PNG_FILTER_*`` and
#: ``IMWRITE_PNG_STRATEGY_*``) of the fast profile's RGB and depth files: the same pixels (PNG is
#: lossless), fewer CPU ms and smaller files than OpenCV's defaults (30 fast samples at 256 x
#: 256: RGB 0.88 -> 0.78 ms and 26.7 -> 22.8 kB, depth 0.62 -> 0.42 ms and 16.0 -> 9.8 kB, noisy
#: depth 1.35 -> 1.18 ms and 44.9 -> 43.8 kB); stiffness and labels gain nothing and keep them
FAST_PNG = {
    "rgb.png": ("NONE", "FILTERED"),
    "depth.png": ("NONE", "FILTERED"),
    "depth_noisy.png": ("UP", "HUFFMAN_ONLY"),
}


def _png(name: str, image: np.ndarray, profile: str) -> bytes:
    """The PNG bytes of sample file ``name`` ((H, W) or RGB (H, W, 3)):
    :func:`~gentlegrasp.io.encode_png` (OpenCV's defaults), or in the fast profile the row
    filter and zlib strategy of :data:`FAST_PNG`."""
    choice = FAST_PNG.get(name) if profile == "fast" else None
    if choice is None:
        return encode_png(image)
    import cv2

    params = [cv2.IMWRITE_PNG_FILTER, getattr(cv2, f"IMWRITE_PNG_FILTER_{choice[0]}")]
    params += [cv2.IMWRITE_PNG_STRATEGY, getattr(cv2, f"IMWRITE_PNG_STRATEGY_{choice[1]}")]
    return encode_png(image, params)


def _write_sample(
    tmp: Path, frame: Any, state: Any, args: GenerateArgs, index: int, seed: int
) -> None:
    """Write one sample's files into its temporary folder ``tmp`` (each ``fsync``ed, except in
    the fast profile)."""
    write = _write_new_unsynced if args.profile == "fast" else _write_new
    write(tmp / "rgb.png", _png("rgb.png", frame.rgb, args.profile))
    ideal = frame.depth_ideal if frame.depth_ideal is not None else frame.depth
    write(tmp / "depth.png", _png("depth.png", mm_u16(ideal), args.profile))
    write(tmp / "depth_noisy.png", _png("depth_noisy.png", mm_u16(frame.depth), args.profile))
    write(tmp / "stiffness.png", encode_png(stiffness_u8(frame.stiffness_gt)))
    seg = frame.segmentation
    write(tmp / "seg.png", encode_png(seg.astype(np.uint8 if seg.max() < 256 else np.uint16)))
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
    write(tmp / "meta.json", json.dumps(meta, indent=1).encode("utf-8"))


# ---------------------------------------------------------------------------------- Ray
def _ray_sample_files(index: int) -> dict[str, bytes]:
    """Worker side of ``generate --ray``: make sample ``index`` with :func:`_make_sample`
    itself into a private temporary folder and return its files, name -> bytes."""
    with tempfile.TemporaryDirectory(prefix="gentlegrasp-ray-") as tmp:
        _make_sample(index, tmp)
        d = Path(tmp) / "samples" / f"{index:06d}"
        return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


def _write_ray_sample(out: Path, index: int, files: dict[str, bytes]) -> None:
    """Driver side of ``generate --ray``: write a returned sample as :func:`_make_sample`
    does (:func:`_publish_sample`)."""
    from .io import atomic_write_bytes

    def fill(tmp: Path) -> None:
        for name, data in files.items():
            if "/" in name or name.startswith("."):
                raise ValueError(f"unexpected sample file name {name!r} from a Ray worker")
            atomic_write_bytes(tmp / name, data)

    _publish_sample(out, index, fill)


# ---------------------------------------------------------------------------------- driver
_JSON_TYPES = {dict: "object", list: "array", str: "string", int: "number", float: "number",
               bool: "boolean", type(None): "null"}  # fmt: skip


def _json_type(x: Any) -> str:
    return _JSON_TYPES.get(type(x), type(x).__name__)


#: Largest dataset.json read (a real one is about 1 kB).
MAX_INFO_BYTES = 1 << 20


def _read_info(info: Path) -> dict[str, Any]:
    """The content of an existing ``dataset.json``; a :class:`UserError` naming the file if it
    is unreadable, not JSON, or not a ``gentlegrasp.dataset/1`` object."""
    try:
        st = info.stat()
        if not stat.S_ISDIR(st.st_mode) and not stat.S_ISREG(st.st_mode):  # a FIFO blocks
            raise UserError(
                f"{info}: not a regular file (a device or pipe?), expected dataset.json"
            )
        if st.st_size > MAX_INFO_BYTES:
            raise UserError(
                f"{info}: {st.st_size} bytes is too large for a dataset.json "
                f"(at most {MAX_INFO_BYTES}); not a gentlegrasp dataset"
            )
        existing = loads_json(info.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError, a duplicate key, digit limit
        from .validation import parse_error_text

        raise UserError(f"{info}: corrupt dataset.json ({parse_error_text(e)})") from None
    except OSError as e:
        raise UserError(f"{info}: cannot read dataset.json ({e.strerror or e})") from None
    if not isinstance(existing, dict):
        raise UserError(
            f"{info}: expected a JSON object with 'format': {DATASET_FORMAT!r} and 'args', "
            f"got a JSON {_json_type(existing)}"
        )
    if existing.get("format") != DATASET_FORMAT:
        raise UserError(
            f"{info}: not a {DATASET_FORMAT} dataset (format: {existing.get('format')!r})"
        )
    if not isinstance(existing.get("args"), dict):
        raise UserError(
            f"{info}: 'args' must be an object of the generating arguments, "
            f"got a JSON {_json_type(existing.get('args'))}"
        )
    scenes = existing.get("scenes", 0)
    if not isinstance(scenes, int) or isinstance(scenes, bool) or scenes < 0:
        raise UserError(f"{info}: 'scenes' must be an integer >= 0, got {scenes!r}")
    return existing


#: The command-line option of each :meth:`GenerateArgs.identity` key, for messages (as
#: ``evaluate grasps`` names its options, review 22); ``height`` and ``backend_options`` are
#: arguments of the Python API only and keep their names.
ARG_OPTIONS = {
    "backend": "--backend",
    "split": "--split",
    "seed": "--seed",
    "size": "--size",
    "mode": "--mode",
    "items_per_scene": "--items-per-scene",
    "items": "--items",
    "profile": "--profile",
}

#: The identity keys that no option sets: revisions of this code that a dataset records, so
#: that one made by another gentlegrasp is not resumed (review 41 D4: such a refusal says so,
#: not "other arguments"). Each: its name in words, what the new samples would differ in, and
#: the argument (key, value) under which it is recorded; when that argument differs too, the
#: revision is left out of the message (a pybullet folder has no MuJoCo lighting to compare).
VERSION_KEYS = {
    "fast_profile": ("the fast profile's version", "its piles", ("profile", "fast")),
    "mjcf_lighting": ("the MuJoCo lighting revision", "its RGB", ("backend", "mujoco")),
}


def _json_value(stored: dict[str, Any], key: str) -> str:
    """``stored[key]`` as JSON for a message (``none`` where the key is absent), cut at 200."""
    if key not in stored:
        return "none"
    text = json.dumps(stored[key])
    return text if len(text) <= 200 else text[:200] + "..."


def _check_out_dir(out: Path, args: GenerateArgs) -> dict[str, Any] | None:
    """Check that ``out`` is new, empty, or a dataset of the same arguments; returns the
    existing ``dataset.json`` content (None for a new or empty folder)."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if not out.exists():
        return None
    try:
        for leftover in out.glob(".dataset.json.*.tmp"):  # an interrupted atomic write
            leftover.unlink()
        entries = {p.name for p in out.iterdir()}
    except OSError as e:
        raise UserError(f"--out {out}: cannot use the folder ({e.strerror or e})") from None
    info = out / "dataset.json"
    if not entries:
        return None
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
    existing = _read_info(info)
    stored, want = existing["args"], args.identity()
    stored = {**stored, "profile": stored.get("profile", "default")}  # absent = default
    want = {**want, "profile": args.profile}
    # absent = null, as before; and a folder made with --items is not resumed without it
    # (identity() leaves the key out then: the scenes would be drawn from the split instead)
    keys = [*want, *(["items"] if "items" not in want else [])]
    differ = [k for k in keys if stored.get(k) != want.get(k)]
    arguments = [k for k in differ if k not in VERSION_KEYS]
    versions = [k for k in differ if k in VERSION_KEYS and VERSION_KEYS[k][2][0] not in arguments]
    if not arguments and not versions:
        return existing
    parts = []
    if arguments:
        desc = ", ".join(
            f"{ARG_OPTIONS.get(k, k)}: folder has {_json_value(stored, k)}, "
            f"command asks {_json_value(want, k)}"
            for k in arguments
        )
        parts.append(f"holds a dataset made with other arguments ({desc})")
    if versions:
        desc = "; ".join(
            f"{VERSION_KEYS[k][0]}: folder {_json_value(stored, k)}, "
            f"this version {_json_value(want, k)}, so {VERSION_KEYS[k][1]} would differ"
            for k in versions
        )
        by = "by" if arguments else "was made by"
        parts.append(f"{by} another gentlegrasp version ({desc})")
    if not versions:
        way_out = "use another --out"
    elif arguments:
        way_out = (
            "finish it with the gentlegrasp that began it and the folder's arguments, "
            "or use another --out"
        )
    else:
        way_out = "finish it with the gentlegrasp that began it, or use another --out"
    raise UserError(f"{out}: {' and '.join(parts)}; {way_out}")


def _item_hashes(
    out: Path,
    args: GenerateArgs,
    existing: dict[str, Any] | None,
    samples: Path,
    todo: list[int],
    scenes: int,
) -> dict[str, str] | None:
    """The ``item_hashes`` of ``dataset.json``: :meth:`Item.content_hash` of each item the
    scenes draw from (``--items``, else the split's), once per run. A resume whose items
    changed since samples were made is refused (review 42 D4: ``items add --force`` between
    an interrupted run and its resume mixed two items of one name); one with nothing left to
    make keeps its record. A folder with samples but without the key (made before review 42)
    resumes as before and stays without it (None): nothing to compare, and its samples'
    items are unknown (nor do its ``dataset.json`` bytes, which ``train`` fingerprints,
    change on a re-run that makes nothing)."""
    from .world.catalog import item_hashes, item_refusal

    if args.items:
        names, pool = list(args.items), "--items"
    else:
        from .world.catalog import item_names

        names, pool = item_names(args.split), f"--split {args.split}"
    if existing is None:
        return item_hashes(names)
    have = existing.get("item_hashes")
    if have is not None and not todo:
        return have
    # todo lists the incomplete samples below --scenes, so the others are complete; only the
    # samples an earlier, larger run made beyond it are looked at
    made = len(todo) < args.scenes or any(
        _complete_sample(samples / f"{i:06d}") for i in range(args.scenes, scenes)
    )
    if not made:
        return item_hashes(names)
    if have is None:
        return None
    want = item_hashes(names)
    refusal = item_refusal(have, want, pool=pool, into="dataset")
    if refusal is None:
        return want
    raise UserError(f"{out}: {refusal}")


def check_args(args: GenerateArgs, workers: int) -> None:
    """Range checks of every argument, each a one-line :class:`UserError` naming the option."""

    def integer(x: Any) -> bool:
        return isinstance(x, (int, np.integer)) and not isinstance(x, bool)

    if not integer(args.scenes) or not 1 <= args.scenes <= MAX_SCENES:
        raise UserError(f"--scenes: expected 1-{MAX_SCENES}, got {args.scenes!r}")
    max_workers = max_local_workers()
    if not integer(workers) or not 1 <= workers <= max_workers:
        raise UserError(f"--workers: expected 1-{max_workers}, got {workers!r}")
    if not integer(args.seed) or args.seed < 0:
        raise UserError(f"--seed: expected an integer >= 0, got {args.seed!r}")
    if not integer(args.size) or not 16 <= args.size <= 2048:
        raise UserError(f"--size: expected 16-2048 pixels, got {args.size!r}")
    if args.height is not None and (not integer(args.height) or not 16 <= args.height <= 2048):
        raise UserError(f"height: expected 16-2048 pixels, got {args.height!r}")
    if not integer(args.items_per_scene) or not 1 <= args.items_per_scene <= MAX_ITEMS_PER_SCENE:
        raise UserError(
            f"--items-per-scene: expected 1-{MAX_ITEMS_PER_SCENE} (the scene limit), "
            f"got {args.items_per_scene!r}"
        )
    if args.mode not in MODES:
        raise UserError(f"--mode: expected one of {', '.join(MODES)}, got {args.mode!r}")
    if args.split not in SPLITS:
        raise UserError(f"--split: expected one of {', '.join(SPLITS)}, got {args.split!r}")
    if args.profile not in PROFILES:
        raise UserError(f"--profile: expected one of {', '.join(PROFILES)}, got {args.profile!r}")
    if args.items:
        from .world.catalog import validate_item_names

        try:
            validate_item_names(args.items)
        except ValueError as e:
            raise UserError(f"--items: {e}") from None


def _prepare_out(out: Path) -> Path:
    """Create ``out/samples`` and prove it writable (root ignores mode bits, so try it), then
    remove what an interrupted run left; returns the samples folder."""
    samples = out / "samples"
    try:
        samples.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".tmp-probe-", dir=samples)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        where = f"{e.filename}: " if e.filename and str(e.filename) != str(out) else ""
        raise UserError(
            f"--out {out}: cannot write there ({where}{e.strerror or e}); choose a writable folder"
        ) from None
    _remove_partial(samples)
    return samples


def _remove_partial(samples: Path) -> None:
    """Remove half-written samples (``.tmp-*``) that an interrupted or failed run left."""
    for stale in samples.glob(".tmp-*"):
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                stale.unlink()


def _os_error(e: OSError, out: Path) -> UserError:
    """A one-line error for an OSError met while generating (disk full, folder turned
    read-only, a file the backend could not read)."""
    err = write_failure(e, out, kept="the complete samples are kept", what="the dataset")
    if err is not None:
        return err
    return UserError(f"{e.filename}: {e.strerror or e}" if e.filename else str(e))


def _run_pool(args: GenerateArgs, out: Path, todo: list[int], workers: int, advance: Any) -> None:
    """Make the samples ``todo`` in ``workers`` spawned processes that die with this one. On
    an error the queued samples are cancelled and the running ones finish before it
    propagates; on an interruption (Ctrl-C, SIGTERM) the workers are ended at once and waited
    for (:func:`gentlegrasp._workers.worker_pool`), then the samples they were writing are
    removed."""
    try:
        with worker_pool(workers, _pool_worker_init, (args,), _make_sample, todo, str(out)) as run:
            pool, futures = run
            for fut in futures:
                try:
                    fut.result()
                except BrokenProcessPool:
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise _dead_worker(todo, futures, workers) from None
                advance()
    except BaseException:
        # the workers are gone: what an ended or dead one was writing is removed
        with _signals_deferred():
            _remove_partial(out / "samples")
        raise


def _dead_worker(todo: list[int], futures: list[Any], workers: int) -> UserError:
    """The error of a pool broken by a worker that died (its futures all settled)."""
    # the scenes that were running then: the first unfinished ones (scenes finish out of
    # order, and a worker may have taken one more from the call queue)
    ok = [f.done() and not f.cancelled() and f.exception() is None for f in futures]
    cand = [str(i) for i, good in zip(todo, ok, strict=True) if not good][: workers + 1]
    which = f"scene {cand[0]}" if len(cand) == 1 else f"one of scenes {', '.join(cand)}"
    return UserError(
        f"generate: a worker process died abruptly (killed, out of memory or a "
        f"simulator crash) while making {which}; the complete samples are kept: "
        "run the same command again to finish, with --workers 1 to see the scene's "
        "own error",
        exit_code=1,  # not the input's fault
    )


def generate(
    args: GenerateArgs,
    out: str | Path,
    *,
    workers: int | None = 1,
    progress: bool = True,
    ray: str | None = None,
) -> dict[str, Any]:
    """Generate (or finish) the dataset of ``args`` in ``out``; returns the dataset.json content.

    Args:
        workers: local worker processes; with ``ray``, Ray actors (None: every CPU of the
            local Ray or of the cluster). None without ``ray`` means 1.
        ray: run the scenes as Ray tasks: ``"local"`` starts a private local Ray of
            ``workers`` CPUs, anything else is a cluster address (``HOST:PORT``, ``auto``,
            ``ray://HOST:10001``). The driver writes every sample, so the files are the local
            run's byte for byte and no shared filesystem is needed (docs/scaling.md).

    Raises :class:`UserError` (one line naming the option, file or value) on bad arguments, a
    folder that is foreign, of other arguments or not writable, and on write errors such as a
    full disk; nothing half-written is left visible then.

    Meanwhile, in the main thread, SIGTERM / SIGHUP raise
    :class:`~gentlegrasp.errors.Terminated` (as Ctrl-C raises ``KeyboardInterrupt``), so the
    workers are ended and the half-written samples removed before it propagates."""
    with _terminate_raises():
        return _generate(args, out, workers, progress, ray)


def _generate(
    args: GenerateArgs, out: str | Path, workers: int | None, progress: bool, ray: str | None
) -> dict[str, Any]:
    from .plugins import get_registry

    if ray is not None:
        from ._ray import import_ray

        import_ray()  # the missing extra is reported before anything is written
        if workers is not None and (
            not isinstance(workers, (int, np.integer)) or isinstance(workers, bool) or workers < 1
        ):  # a cluster may have any number of CPUs: no upper bound
            raise UserError(f"--workers: expected an integer >= 1, got {workers!r}")
    elif workers is None:
        workers = 1
    check_args(args, 1 if ray is not None else workers)
    reg = get_registry()
    reg.get("backends", args.backend, where="--backend")
    if args.profile == "fast" and args.backend not in FAST_BACKEND_OPTIONS:
        raise UserError(
            f"--profile fast: defined for --backend {', '.join(FAST_BACKEND_OPTIONS)} only, "
            f"got --backend {args.backend!r}"
        )
    reg.get("sensors", "sr305", where="sensor")
    out = Path(out)
    # the lock `train` / `evaluate` take on --out, before the folder is looked at: a second
    # command on the same --out at the same time is refused at once (review 30 D6: two
    # `generate` both made every sample, or one found the other's `samples/` and the folder
    # was left without dataset.json); then the Ray session, if any: before anything is written
    stack = contextlib.ExitStack()
    stack.enter_context(out_lock(out, "--out"))
    try:
        existing = _check_out_dir(out, args)
        session = _open_ray(stack, ray, workers, out, args)
        samples = _prepare_out(out)
    except BaseException:
        stack.close()
        raise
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
    info["scenes"] = max(args.scenes, existing.get("scenes", 0) if existing else 0)
    info_path = out / "dataset.json"
    synced = False
    try:
        todo = [i for i in range(args.scenes) if not _complete_sample(samples / f"{i:06d}")]
        done0 = args.scenes - len(todo)
        hashes = _item_hashes(out, args, existing, samples, todo, info["scenes"])
        if hashes is not None:
            info["item_hashes"] = hashes
        atomic_write_text(info_path, json.dumps(info, indent=1))

        with progress_bar(enabled=progress) as bar:
            task = bar.add_task(f"{args.backend}/{args.split}", total=args.scenes, completed=done0)
            if session is not None and todo:
                from . import _ray

                def write(index: int, files: dict[str, bytes]) -> None:
                    _write_ray_sample(out, index, files)
                    bar.advance(task)

                _ray.ray_map(
                    session,
                    init=_worker_init,
                    init_args=(args,),
                    work=_ray_sample_files,
                    items=todo,
                    actors=workers or _ray.cluster_cpus(session),
                    on_result=write,
                    close=_close_worker_backend,
                )
            elif ray is not None:
                pass  # nothing left to make: no Ray started
            elif workers == 1 or len(todo) <= 1:
                # in the caller's process: its environment is given back as it was (the
                # variable is read once, when this process makes its first GL context)
                lp_unset = "LP_NUM_THREADS" not in os.environ
                try:
                    _worker_init(args)
                    try:
                        for i in todo:
                            _make_sample(i, str(out))
                            bar.advance(task)
                    finally:
                        _WORKER.pop("backend").close()
                finally:
                    if lp_unset:
                        os.environ.pop("LP_NUM_THREADS", None)
            else:
                _run_pool(args, out, todo, workers, lambda: bar.advance(task))
        if args.profile == "fast":  # written without fsync: on disk before dataset.json is
            try:
                _sync_filesystem(samples)
            except OSError as e:
                raise UserError(
                    f"--out {out}: flushing the samples to disk failed ({e.strerror or e}); "
                    "some may be damaged: check the disk, then make them again (a new --out)"
                ) from None
        first = load_sample(samples / f"{0:06d}")
        info["intrinsics"] = first["meta"]["intrinsics"]
        atomic_write_text(info_path, json.dumps(info, indent=1))
        synced = True
    except OSError as e:
        _remove_partial(samples)
        raise _os_error(e, out) from None
    finally:
        stack.close()
        if args.profile == "fast" and not synced:  # stopped early: flush what was written
            with contextlib.suppress(OSError):
                _sync_filesystem(samples)
    return info


def _open_ray(
    stack: contextlib.ExitStack, ray: str | None, workers: int | None, out: Path, args: Any
) -> Any:
    """The ``ray`` module connected for ``generate --ray`` (closed with ``stack``), or None
    without ``--ray`` or when every sample is already there (no Ray is started then)."""
    if ray is None or all(
        _complete_sample(out / "samples" / f"{i:06d}") for i in range(args.scenes)
    ):
        return None
    from ._ray import ray_session

    return stack.enter_context(ray_session(None if ray == "local" else ray, num_cpus=workers))


def export_aligned(out: str | Path, *, input: str = "depth") -> Path:
    """Write pix2pix's aligned layout: ``aligned/NNNNNN.png`` = A (input) | B (stiffness), RGB.
    A write error (``aligned`` a file, not writable, disk full) is a one-line UserError; each
    image is written atomically."""
    out = Path(out)
    dst = out / "aligned"
    if input not in ("depth", "rgb"):
        raise UserError(f"--export-aligned: expected 'depth' or 'rgb', got {input!r}")
    try:
        dst.mkdir(exist_ok=True)
        _export_aligned_into(out, dst, input)
    except OSError as e:
        name = e.filename or dst
        raise UserError(
            f"--export-aligned: cannot write {name} ({e.strerror or e}); the dataset itself "
            "is complete, run the same command again once the folder is writable"
        ) from None
    return dst


def _export_aligned_into(out: Path, dst: Path, input: str) -> None:
    from .io import read_png
    from .preprocess import contrast_emphasis, inpaint_depth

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

    try:
        meta = loads_json((d / "meta.json").read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError, a duplicate key, digit limit
        from .validation import parse_error_text

        raise UserError(
            f"{d / 'meta.json'}: corrupt sample metadata ({parse_error_text(e)})"
        ) from None
    return {
        "rgb": read_png(d / "rgb.png"),
        "depth": depth("depth.png"),
        "depth_noisy": depth("depth_noisy.png"),
        "stiffness": read_png(d / "stiffness.png").astype(np.float32) / 255.0,
        "segmentation": read_png(d / "seg.png").astype(np.int32),
        "meta": meta,
    }
