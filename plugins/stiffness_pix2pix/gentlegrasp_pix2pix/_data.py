"""Input preprocessing shared by training and inference, the dataset reader and augmentation.

Every network input is built by :func:`build_input` from an RGB image and/or a depth image in
metres (NaN = missing): depth -> inpainting -> contrast emphasis -> [0, 1] (paper §5), resized to
the model's working size. Training runs the very same functions on dataset PNGs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from gentlegrasp.io import loads_json

from ._config import AugmentConfig, ModelConfig, PreprocessOptions

__all__ = [
    "StiffnessDataset",
    "histogram_median",
    "build_input",
    "depth_to_unit",
    "resize_plane",
]

DATASET_FORMAT = "gentlegrasp.dataset/1"


def _inpaint(depth: np.ndarray, iterations: int) -> np.ndarray:
    from gentlegrasp.preprocess import inpaint_depth

    return inpaint_depth(depth, iterations=iterations)


def _contrast(depth: np.ndarray, opts: PreprocessOptions) -> np.ndarray:
    from gentlegrasp.preprocess import contrast_emphasis, height_emphasis

    if opts.contrast_mode == "height":
        return height_emphasis(depth, range_m=opts.height_range)
    return contrast_emphasis(depth)


def fill_depth(depth: np.ndarray, opts: PreprocessOptions, *, name: str = "depth") -> np.ndarray:
    """Inpaint the missing (NaN) pixels of ``depth`` ((H, W) float32 metres) when
    ``opts.inpaint``; an image with no valid pixel is an error naming ``name``."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) depth image, got shape {depth.shape}")
    if not np.isfinite(depth).any():
        raise ValueError(f"{name}: every depth pixel is missing (NaN); nothing to estimate from")
    return _inpaint(depth, opts.inpaint_iterations) if opts.inpaint else depth


def unit_from_filled(depth: np.ndarray, opts: PreprocessOptions) -> np.ndarray:
    """(H, W) metres (NaN allowed only if not inpainted) -> (H, W) float32 in [0, 1], near = 1."""
    if opts.contrast:
        return _contrast(depth, opts)
    out = (opts.depth_far - depth) / (opts.depth_far - opts.depth_near)
    return np.clip(np.nan_to_num(out, nan=0.0), 0.0, 1.0).astype(np.float32)


def depth_to_unit(depth: np.ndarray, opts: PreprocessOptions, *, name: str = "depth") -> np.ndarray:
    """Paper §5 preprocessing: (H, W) float32 metres, NaN = missing -> (H, W) float32 in [0, 1]."""
    return unit_from_filled(fill_depth(depth, opts, name=name), opts)


def resize_plane(img: np.ndarray, size: int | tuple[int, int]) -> np.ndarray:
    """Resize an (H, W) or (H, W, C) float image to ``size`` (side, or (H, W)): area averaging
    when shrinking, bilinear when enlarging; unchanged when already that size."""
    h, w = (size, size) if isinstance(size, int) else size
    if img.shape[:2] == (h, w):
        return img
    shrink = h * w < img.shape[0] * img.shape[1]
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    out = cv2.resize(img, (w, h), interpolation=interp)
    if img.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out


def build_input(
    cfg: ModelConfig,
    *,
    rgb: np.ndarray | None = None,
    depth_unit: np.ndarray | None = None,
    resize: bool = True,
) -> np.ndarray:
    """Stack the channels the model expects: (C, S, S) float32 in [0, 1].

    Args:
        cfg: the model config (``cfg.input`` picks depth (1), rgb (3) or rgbd (4) channels).
        rgb: (H, W, 3) uint8, needed for rgb/rgbd.
        depth_unit: (H, W) float32 in [0, 1] from :func:`depth_to_unit`, needed for depth/rgbd.
        resize: resize to (cfg.size, cfg.size); otherwise the native H x W is kept.
    """
    planes: list[np.ndarray] = []
    if cfg.input in ("rgb", "rgbd"):
        if rgb is None:
            raise ValueError(f"input {cfg.input!r} needs an RGB image")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb: expected (H, W, 3) uint8, got shape {rgb.shape}")
        planes.append(rgb.astype(np.float32) / 255.0)
    if cfg.input in ("depth", "rgbd"):
        if depth_unit is None:
            raise ValueError(f"input {cfg.input!r} needs a depth image")
        planes.append(depth_unit.astype(np.float32)[..., None])
    img = np.concatenate(planes, axis=2)
    if resize:
        img = resize_plane(img, cfg.size)
    return np.ascontiguousarray(img.transpose(2, 0, 1))


# --------------------------------------------------------------------------------- dataset
@dataclass
class _Raw:
    rgb: np.ndarray | None
    depth: np.ndarray | None  # metres, NaN missing, inpainted when preprocessing says so
    target: np.ndarray  # (H, W) uint8 0-255 (kept small in the cache)


def _read_png(path: Path, *, dtypes: tuple[type, ...], channels: int) -> np.ndarray:
    from gentlegrasp.io import read_png

    img = read_png(path)
    if img.dtype not in [np.dtype(d) for d in dtypes]:
        raise ValueError(
            f"{path}: expected {'/'.join(np.dtype(d).name for d in dtypes)} PNG, got {img.dtype}"
        )
    got = 1 if img.ndim == 2 else img.shape[2]
    if got != channels:
        raise ValueError(f"{path}: expected {channels} channel(s), got {got} (shape {img.shape})")
    return img


_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def png_header(path: Path, *, dtype: type, channels: int) -> tuple[int, int]:
    """``(width, height)`` of the PNG ``path`` from its header, after checking, without
    decoding, what :func:`_read_png` would refuse later: a missing file, a file that is not a
    PNG, one cut short (no IEND chunk at its end), another bit depth or channel count.
    Raises ``ValueError`` naming the file."""
    from gentlegrasp.depthio import png_channels, png_ihdr

    want = f"{np.dtype(dtype).name} PNG with {channels} channel(s)"
    try:
        with open(path, "rb") as f:
            head = f.read(33)
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 12))
            tail = f.read(12)
    except FileNotFoundError:
        raise ValueError(f"{path}: missing; expected a {want}") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder; expected a {want}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror or e})") from None
    ihdr = png_ihdr(head)
    if ihdr is None:
        raise ValueError(f"{path}: not a PNG file; expected a {want}")
    if tail != _PNG_IEND:
        raise ValueError(f"{path}: truncated PNG (no IEND chunk at its end); expected a {want}")
    width, height, bits, color = ihdr
    # what OpenCV's IMREAD_UNCHANGED gives: <= 8 bits -> uint8, 16 -> uint16
    got_dtype = np.uint16 if bits == 16 else np.uint8
    got_channels = png_channels(color)
    if got_dtype != dtype or got_channels != channels:
        raise ValueError(
            f"{path}: {bits}-bit PNG of colour type {color} ({np.dtype(got_dtype).name}, "
            f"{got_channels} channel(s)); expected a {want}"
        )
    if width == 0 or height == 0:
        raise ValueError(f"{path}: empty {width}x{height} image; expected a {want}")
    return width, height


def _check_meta(meta: dict, path: Path) -> None:
    """The fields of ``dataset.json`` that training reads or reports: types and ranges."""
    import math

    def bad(key: str, what: str) -> ValueError:
        return ValueError(f"{path}: {key!r} must be {what}, got {meta[key]!r}")

    def is_int(v: object) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    if "depth_scale_mm" in meta:
        v = meta["depth_scale_mm"]
        if not (is_int(v) or isinstance(v, float)) or not math.isfinite(v) or v <= 0:
            raise bad("depth_scale_mm", "a finite number > 0 (millimetres per depth PNG unit)")
    if "size" in meta:
        v = meta["size"]
        if not (isinstance(v, list) and len(v) == 2 and all(is_int(x) and x > 0 for x in v)):
            raise bad("size", "[width, height], two integers > 0")
    if "scenes" in meta and not (is_int(meta["scenes"]) and meta["scenes"] >= 0):
        raise bad("scenes", "an integer >= 0")
    if "seed" in meta and not is_int(meta["seed"]):
        raise bad("seed", "an integer")
    if "stiffness_tones" in meta and not (
        is_int(meta["stiffness_tones"]) and meta["stiffness_tones"] >= 1
    ):
        raise bad("stiffness_tones", "an integer >= 1")
    for key in ("split", "backend", "mode"):
        if key in meta and not isinstance(meta[key], str):
            raise bad(key, "a string")


def read_dataset_meta(root: str | Path) -> dict[str, Any]:
    """The checked ``dataset.json`` of a dataset folder; a ValueError naming the folder or file
    otherwise. Cheap (no samples read), so commands call it before loading a model."""
    root = Path(root)
    meta_path = root / "dataset.json"
    if not root.is_dir():
        raise ValueError(f"{root}: dataset folder not found")
    if not meta_path.is_file():
        raise ValueError(
            f"{meta_path}: {'not a regular file' if meta_path.exists() else 'missing'}; not a gentlegrasp dataset (expected format {DATASET_FORMAT!r})"
        )
    try:
        meta = loads_json(meta_path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError, a duplicate key, digit limit
        from gentlegrasp.validation import parse_error_text

        raise ValueError(f"{meta_path}: not valid JSON ({parse_error_text(e)})") from None
    if not isinstance(meta, dict) or meta.get("format") != DATASET_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise ValueError(f"{meta_path}: format {got!r}, expected {DATASET_FORMAT!r}")
    _check_meta(meta, meta_path)
    return meta


class StiffnessDataset:
    """Reads a ``gentlegrasp.dataset/1`` folder (see docs/pix2stiffness.md).

    Sample ``i`` yields ``(x, y)``: x (C, S, S) float32 in [0, 1] built by :func:`build_input`,
    y (1, S, S) float32 in [0, 1] from ``stiffness.png / 255`` (S = ``cfg.size``).
    Preprocessed inputs are cached in memory; augmentation draws from the generator passed in.

    Args:
        root: dataset folder (with ``dataset.json`` and ``samples/``).
        cfg: model config (input modality, size, preprocessing).
        depth_source: ``noisy`` (depth_noisy.png), ``ideal`` (depth.png) or ``auto`` (noisy if
            the first sample has it).
        max_samples: use only the first N samples (sorted by name).
    """

    def __init__(
        self,
        root: str | Path,
        cfg: ModelConfig,
        *,
        depth_source: str = "auto",
        max_samples: int | None = None,
        cache: bool = True,
    ) -> None:
        self.root = Path(root)
        self.cfg = cfg
        self.meta = read_dataset_meta(self.root)
        self.depth_scale_m = float(self.meta.get("depth_scale_mm", 1.0)) / 1000.0
        sdir = self.root / "samples"
        dirs = (
            sorted(p for p in sdir.iterdir() if p.is_dir() and not p.name.startswith("."))
            if sdir.is_dir()
            else []
        )
        if not dirs:
            raise ValueError(f"{sdir}: no samples found")
        self.n_found = len(dirs)  # sample folders present (before max_samples)
        if max_samples is not None:
            dirs = dirs[:max_samples]
        self.dirs = dirs
        if depth_source == "auto":
            depth_source = "noisy" if (dirs[0] / "depth_noisy.png").is_file() else "ideal"
        if depth_source not in ("noisy", "ideal"):
            raise ValueError(f"depth_source: expected auto, noisy or ideal, got {depth_source!r}")
        self.depth_source = depth_source
        self.depth_file = "depth_noisy.png" if depth_source == "noisy" else "depth.png"
        self._cache_enabled = cache
        self._raw: dict[int, _Raw] = {}
        self._base: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.dirs)

    def check_files(self, reads: Literal["model", "frame", "target"] = "model") -> None:
        """Check every used sample's PNGs from their headers (see :func:`png_header`), and
        that its depth / RGB image has the size of its stiffness.png: a bad file is reported
        before training or an evaluation starts, in about a millisecond per sample (nothing
        decoded, so OpenCV prints nothing either). ``reads``: the files read for the model's
        input (``cfg.input``: the ``depth_source`` PNG and / or rgb.png), for a Frame
        (``evaluate stiffness --estimator``: rgb.png, the ``depth_source`` PNG, and depth.png
        where it is there) or for the target alone; stiffness.png always."""
        for d in self.dirs:
            w, h = png_header(d / "stiffness.png", dtype=np.uint8, channels=1)
            others = []
            if reads == "frame" or (reads == "model" and self.uses_depth):
                others.append((self.depth_file, np.uint16, 1))
            if reads == "frame" or (reads == "model" and self.uses_rgb):
                others.append(("rgb.png", np.uint8, 3))
            if reads == "frame" and self.depth_file != "depth.png" and (d / "depth.png").exists():
                others.append(("depth.png", np.uint16, 1))
            for name, dtype, ch in others:
                ow, oh = png_header(d / name, dtype=dtype, channels=ch)
                if (ow, oh) != (w, h):
                    raise ValueError(
                        f"{d / name}: size {ow}x{oh} differs from stiffness.png {w}x{h}"
                    )

    def missing_note(self) -> str | None:
        """A note when ``dataset.json`` counts more scenes than ``samples/`` holds."""
        want = self.meta.get("scenes")
        if isinstance(want, int) and self.n_found < want:
            return (
                f"{self.root}/dataset.json lists {want} scenes but {self.root}/samples holds "
                f"{self.n_found} sample folders; training on the {len(self)} there"
            )
        return None

    def fingerprint(self) -> str:
        """SHA-256 (hex) identifying the data this dataset yields, without reading images:
        ``dataset.json``'s bytes (generator, split, seed, scene count, ...), then per used
        sample its folder name and the byte sizes of its target, depth and RGB files. A
        re-generated dataset of the same size but another seed or content differs; copying
        or moving the folder does not change it."""
        import hashlib

        h = hashlib.sha256()
        h.update((self.root / "dataset.json").read_bytes())
        files = ["stiffness.png"]
        if self.uses_depth:
            files.append(self.depth_file)
        if self.uses_rgb:
            files.append("rgb.png")
        for d in self.dirs:
            h.update(d.name.encode())
            for f in files:
                p = d / f
                h.update(f"{f}={p.stat().st_size if p.is_file() else -1};".encode())
        return h.hexdigest()

    def item_stiffness_histogram(self) -> np.ndarray:
        """(256,) int64 counts of ``stiffness.png`` values over every item pixel (value > 0)
        of every used sample, at the native resolution."""
        hist = np.zeros(256, np.int64)
        for i in range(len(self)):
            t = self._raw[i].target if i in self._raw else self.read_target(i)
            hist += np.bincount(t.ravel(), minlength=256)
        hist[0] = 0
        return hist

    @property
    def uses_depth(self) -> bool:
        return self.cfg.input in ("depth", "rgbd")

    @property
    def uses_rgb(self) -> bool:
        return self.cfg.input in ("rgb", "rgbd")

    def read_depth_m(self, i: int, *, file: str | None = None) -> np.ndarray:
        """Sample ``i``'s depth in metres, (H, W) float32, NaN where the PNG holds 0: of
        ``depth_source``'s PNG, or of the sample's ``file`` (e.g. ``depth.png``)."""
        path = self.dirs[i] / (file or self.depth_file)
        raw = _read_png(path, dtypes=(np.uint16,), channels=1)
        d = raw.astype(np.float32) * np.float32(self.depth_scale_m)
        d[raw == 0] = np.nan
        return d

    def read_target(self, i: int) -> np.ndarray:
        """Sample ``i``'s stiffness.png as (H, W) uint8 (0-255)."""
        return _read_png(self.dirs[i] / "stiffness.png", dtypes=(np.uint8,), channels=1)

    def read_rgb(self, i: int) -> np.ndarray:
        return _read_png(self.dirs[i] / "rgb.png", dtypes=(np.uint8,), channels=3)

    def _raw_sample(self, i: int) -> _Raw:
        if i in self._raw:
            return self._raw[i]
        target_u8 = self.read_target(i)
        rgb = self.read_rgb(i) if self.uses_rgb else None
        depth = None
        if self.uses_depth:
            depth = fill_depth(
                self.read_depth_m(i), self.cfg.preprocess, name=str(self.dirs[i] / self.depth_file)
            )
        for name, arr in (("rgb.png", rgb), (self.depth_file, depth)):
            if arr is not None and arr.shape[:2] != target_u8.shape:
                raise ValueError(
                    f"{self.dirs[i] / name}: size {arr.shape[1]}x{arr.shape[0]} differs from "
                    f"stiffness.png {target_u8.shape[1]}x{target_u8.shape[0]}"
                )
        raw = _Raw(rgb, depth, target_u8)
        if self._cache_enabled:
            self._raw[i] = raw
        return raw

    def base(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Un-augmented ``(x, y)`` of sample ``i`` (what inference would see)."""
        if i in self._base:
            return self._base[i]
        raw = self._raw_sample(i)
        du = unit_from_filled(raw.depth, self.cfg.preprocess) if raw.depth is not None else None
        x = build_input(self.cfg, rgb=raw.rgb, depth_unit=du)
        y = resize_plane(raw.target.astype(np.float32) / 255.0, self.cfg.size)[None].astype(
            np.float32
        )
        if self._cache_enabled:
            self._base[i] = (x, y)
        return x, y

    def get(
        self, i: int, rng: np.random.Generator | None, aug: AugmentConfig | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of sample ``i``, augmented with ``rng`` when both are given."""
        if rng is None or aug is None or not aug.enabled:
            return self.base(i)
        x, y = self.base(i)
        raw = self._raw_sample(i)
        # Draw every random number in a fixed order so results never depend on the options'
        # side effects (e.g. whether holes were punched).
        u_holes = rng.random()
        n_holes = int(rng.integers(1, max(aug.holes_max, 1) + 1))
        hole_params = rng.random((max(aug.holes_max, 1), 5))
        scale = 1.0 + aug.depth_scale * (2.0 * rng.random() - 1.0)
        offset = aug.depth_offset * (2.0 * rng.random() - 1.0)
        rgb_gain = 1.0 + aug.rgb_jitter * (2.0 * rng.random() - 1.0)
        rgb_bias = 0.5 * aug.rgb_jitter * (2.0 * rng.random() - 1.0)
        do_h, do_v = rng.random() < 0.5, rng.random() < 0.5
        k_rot = int(rng.integers(0, 4))

        x = x.copy()
        if self.uses_depth and raw.depth is not None:
            dch = x.shape[0] - 1
            if aug.holes_max > 0 and aug.holes_radius > 0 and u_holes < aug.holes_prob:
                d = raw.depth.copy()
                d[_hole_mask(d.shape, hole_params[:n_holes], aug.holes_radius)] = np.nan
                if np.isfinite(d).any():
                    du = unit_from_filled(fill_depth(d, self.cfg.preprocess), self.cfg.preprocess)
                    x[dch] = resize_plane(du, self.cfg.size)
            x[dch] = np.clip(x[dch] * scale + offset, 0.0, 1.0)
        if self.uses_rgb:
            x[:3] = np.clip((x[:3] - 0.5) * rgb_gain + 0.5 + rgb_bias, 0.0, 1.0)
        y = y.copy()
        if aug.hflip and do_h:
            x, y = x[:, :, ::-1], y[:, :, ::-1]
        if aug.vflip and do_v:
            x, y = x[:, ::-1, :], y[:, ::-1, :]
        if aug.rot90 and k_rot:
            x, y = np.rot90(x, k_rot, axes=(1, 2)), np.rot90(y, k_rot, axes=(1, 2))
        return np.ascontiguousarray(x, dtype=np.float32), np.ascontiguousarray(y, dtype=np.float32)


def histogram_median(hist: np.ndarray) -> float | None:
    """Median of the values ``0..len(hist)-1`` counted by ``hist`` (``np.median`` semantics:
    the mean of the two middle values for an even count); None when ``hist`` is all zeros."""
    hist = np.asarray(hist, dtype=np.int64)
    n = int(hist.sum())
    if n == 0:
        return None
    cum = np.cumsum(hist)
    lo = int(np.searchsorted(cum, (n - 1) // 2 + 1))  # value at 0-based position (n-1)//2
    hi = int(np.searchsorted(cum, n // 2 + 1))  # value at position n//2
    return 0.5 * (lo + hi)


def _hole_mask(shape: tuple[int, int], params: np.ndarray, radius: float) -> np.ndarray:
    """Boolean mask of elliptic holes; each row of ``params`` in [0,1)^5 = (cy, cx, ry, rx, angle)."""
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    side = min(h, w)
    for cy, cx, ry, rx, ang in params:
        axes = (max(1, int(round(rx * radius * side))), max(1, int(round(ry * radius * side))))
        cv2.ellipse(mask, (int(cx * w), int(cy * h)), axes, float(ang * 180.0), 0, 360, 1, -1)
    return mask.astype(bool)
