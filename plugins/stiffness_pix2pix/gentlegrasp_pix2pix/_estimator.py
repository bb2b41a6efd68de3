"""The ``pix2stiffness`` stiffness estimator: Frame -> StiffnessMap (paper §3.1, §5)."""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, field_validator

from gentlegrasp.config import StrictModel
from gentlegrasp.types import Frame, StiffnessMap

from ._config import MAX_THREADS, ModelConfig, header_dtype_problem, parse_checkpoint_info

if TYPE_CHECKING:
    import torch

__all__ = ["DEFAULT_CHECKPOINT", "Pix2StiffnessConfig", "Pix2StiffnessEstimator"]

#: The shipped checkpoint the estimator uses when no ``checkpoint`` option is given.
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "weights" / "default.safetensors"
#: The largest ``batch_size`` option.
MAX_BATCH_SIZE = 1024


class Pix2StiffnessConfig(StrictModel):
    """Options of the ``pix2stiffness`` estimator.

    ``checkpoint``: a ``.safetensors`` file (or a training run folder, meaning its
    ``model.safetensors``); None = the shipped ``weights/default.safetensors``.
    ``resize``: ``resize`` = frames of any size are resized to the model's square working
    size and the map resized back; ``error`` = frames must already have that size.
    ``warmup``: run :meth:`Pix2StiffnessEstimator.estimate`'s steps once on a synthetic frame
    when the estimator is built, so torch's first-run costs (kernel choice, buffers) and the
    preprocessing's first calls are paid at build time, not by the first frame.
    ``threads``: torch's intra-op threads, set once when the estimator is built (for the whole
    process); None keeps the process's setting. On a shared or loaded machine 1 is often faster
    than several (their threads wait for each other).
    """

    checkpoint: str | None = Field(
        default=None,
        # what a run folder is read for, and the file read when unset (gentlegrasp.evaluation
        # identifies the input by them)
        json_schema_extra={
            "path": True,
            "folder_reads": ["model.safetensors"],
            "default_file": str(DEFAULT_CHECKPOINT),
        },
    )
    device: Literal["auto", "cpu", "cuda"] = "auto"
    batch_size: int = Field(default=8, ge=1, le=MAX_BATCH_SIZE)
    resize: Literal["resize", "error"] = "resize"
    warmup: bool = True
    threads: int | None = Field(default=None, ge=1, le=MAX_THREADS)

    @field_validator("checkpoint")
    @classmethod
    def _checkpoint_exists(cls, v: str | None) -> str | None:
        if v is not None:
            check_checkpoint_header(v)
        return v


#: Largest safetensors JSON header read when checking a checkpoint (the shipped one's is 12 kB).
_MAX_HEADER_BYTES = 16 << 20


def check_checkpoint_header(path: str | Path) -> Path:
    """Check, without torch, that ``path`` names a pix2stiffness checkpoint (see
    :func:`read_checkpoint_header`); returns the resolved file."""
    return read_checkpoint_header(path)[0]


def read_checkpoint_header(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """Check, without torch and without reading the tensors, that ``path`` names a
    pix2stiffness checkpoint: a ``.safetensors`` file (or a run folder holding
    ``model.safetensors``) whose header says format ``gentlegrasp.pix2stiffness/1``.

    Returns the resolved file and the header's ``__metadata__`` (its ``info`` checked by
    :func:`._config.parse_checkpoint_info`); raises ``ValueError`` naming the path and what is
    expected, so
    ``gentlegrasp validate`` catches what loading would refuse later. The tensors' dtypes are
    checked from the header (:func:`._config.header_dtype_problem`: an I32 or F64 weight is
    refused before torch is imported); their values (finite, in bounds) when the estimator
    loads them.
    """
    expected = "a .safetensors file written by `gentlegrasp train` or a run folder holding model.safetensors"
    if str(path).strip() == "":
        raise ValueError(f"empty path; expected {expected}, or leave it out for the shipped one")
    p = Path(path).expanduser()
    try:
        if p.is_dir():
            p = p / "model.safetensors"
        elif p.suffix == ".json":
            p = p.with_suffix(".safetensors")
        if not p.exists():
            raise ValueError(f"{p}: checkpoint not found; expected {expected}")
        if not p.is_file():
            raise ValueError(f"{p}: not a regular file; expected {expected}")
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(8)
            n = struct.unpack("<Q", head)[0] if len(head) == 8 else -1
            if not 2 <= n <= _MAX_HEADER_BYTES:
                raise ValueError(
                    f"{p}: not a readable safetensors checkpoint (truncated or corrupt?); "
                    f"expected {expected}"
                )
            raw = f.read(n)
    except OSError as e:
        raise ValueError(f"{p}: cannot read the checkpoint ({e.strerror or e})") from None
    from gentlegrasp.io import DuplicateKeyError, loads_json
    from gentlegrasp.validation import clip

    try:
        header = loads_json(raw.decode("utf-8")) if len(raw) == n else None
    except DuplicateKeyError as e:  # a tensor or metadata key twice: which one loads is unsaid
        raise ValueError(
            f"{p}: duplicate key {clip(repr(e.key))} in the checkpoint's safetensors header; "
            "each key may appear once"
        ) from None
    except (UnicodeDecodeError, ValueError, RecursionError):  # JSONDecodeError, digit limit
        header = None
    if isinstance(header, dict):  # the tensors' byte ranges must end where the file does
        ends = [
            t["data_offsets"][1]
            for k, t in header.items()
            if k != "__metadata__" and isinstance(t, dict) and len(t.get("data_offsets", ())) == 2
        ]
        if 8 + n + max(ends, default=0) != size:
            header = None
    if not isinstance(header, dict):
        raise ValueError(
            f"{p}: not a readable safetensors checkpoint (truncated or corrupt?); "
            f"expected {expected}"
        )
    meta = header.get("__metadata__")
    fmt = meta.get("format") if isinstance(meta, dict) else None
    if fmt != "gentlegrasp.pix2stiffness/1":
        raise ValueError(
            f"{p}: not a pix2stiffness checkpoint (metadata format {fmt!r}, expected "
            "'gentlegrasp.pix2stiffness/1')"
        )
    parse_checkpoint_info(meta.get("info"), p)  # what loading refuses in the metadata
    problem = header_dtype_problem(header, p)  # an I32 / F64 weight: refused before torch
    if problem is not None:
        raise problem
    return p, meta


def _fold_batchnorm(G: torch.nn.Module) -> torch.nn.Module:
    """Fold every eval-mode ``BatchNorm2d`` that directly follows a (transposed) convolution in
    an ``nn.Sequential`` of ``G`` into that convolution's weights and bias, in place (the
    normalisation becomes an identity): one layer less per block at inference, the same
    function up to float rounding. ``G`` must be in eval mode and is returned."""
    import torch
    from torch import nn

    for seq in G.modules():
        if not isinstance(seq, nn.Sequential):
            continue
        for i in range(len(seq) - 1):
            conv, bn = seq[i], seq[i + 1]
            if not (
                isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d))
                and conv.groups == 1
                and isinstance(bn, nn.BatchNorm2d)
                and not bn.training
                and bn.running_mean is not None
                and bn.running_var is not None
            ):
                continue
            with torch.no_grad():
                scale = torch.rsqrt(bn.running_var + bn.eps)
                if bn.weight is not None:
                    scale = scale * bn.weight
                shift = -bn.running_mean * scale
                if bn.bias is not None:
                    shift = shift + bn.bias
                # output channels: dim 0 of Conv2d weights, dim 1 of ConvTranspose2d weights
                dim = 1 if isinstance(conv, nn.ConvTranspose2d) else 0
                shape = [1, 1, 1, 1]
                shape[dim] = -1
                conv.weight.mul_(scale.view(shape))
                bias = conv.bias * scale + shift if conv.bias is not None else shift
                conv.bias = nn.Parameter(bias, requires_grad=False)
            seq[i + 1] = nn.Identity()
    return G


_NATIVE_LOCK = threading.Lock()
#: [forwards now inside _native_cpu_kernels, whether they switched oneDNN off]
_NATIVE_STATE: list[Any] = [0, False]


@contextmanager
def _native_cpu_kernels(torch: Any) -> Iterator[None]:
    """oneDNN off (``torch.backends.mkldnn.enabled``, a process-wide flag) while the block runs,
    thread-safe: concurrent forwards share one switch-off, and the flag is restored once, when
    the last of them ends, to what it was before the first (a user's ``enabled = False`` stays).
    """
    mk = torch.backends.mkldnn
    with _NATIVE_LOCK:
        if _NATIVE_STATE[0] == 0:
            _NATIVE_STATE[1] = bool(mk.enabled)
            if _NATIVE_STATE[1]:
                mk.enabled = False
        _NATIVE_STATE[0] += 1
    try:
        yield
    finally:
        with _NATIVE_LOCK:
            _NATIVE_STATE[0] -= 1
            if _NATIVE_STATE[0] == 0 and _NATIVE_STATE[1]:
                mk.enabled = True


class Pix2StiffnessEstimator:
    """Predicts S_pre in [0, 1] with a pix2pix generator loaded from a safetensors checkpoint.

    The frame's depth ((H, W) float32 metres, NaN = missing; give it raw or already inpainted,
    never contrast-emphasised) is inpainted and contrast-emphasised as stored in the
    checkpoint's config, exactly as during training; RGB is scaled to [0, 1].
    """

    def __init__(self, config: Pix2StiffnessConfig | None = None) -> None:
        import torch

        from ._checkpoint import load_checkpoint, load_state_into
        from ._networks import define_G
        from ._train import resolve_device

        self.config = config or Pix2StiffnessConfig()
        path = Path(self.config.checkpoint) if self.config.checkpoint else DEFAULT_CHECKPOINT
        if self.config.checkpoint is None and not path.is_file():
            raise ValueError(
                f"pix2stiffness: no checkpoint given and the shipped default {path} is missing. "
                "Train one with `gentlegrasp train --data DATASET --input depth --out RUN` and pass "
                "`checkpoint: RUN/model.safetensors` (or copy it and its .json to that path)."
            )
        ck = load_checkpoint(path)
        self.checkpoint_path = ck.path
        self.checkpoint_info = ck.info
        self.model_config: ModelConfig = ck.model_config
        self.device = resolve_device(self.config.device)
        if self.config.threads is not None:
            torch.set_num_threads(self.config.threads)
        G = define_G(self.model_config, init=False)
        load_state_into(G, ck.group("G"), source=ck.path, what="generator", prefix="G.")
        G = _fold_batchnorm(G.to(self.device).eval())
        self._cpu = self.device.type == "cpu"
        if self._cpu:  # faster convolutions on CPU, the same values (see _forward)
            G = G.to(memory_format=torch.channels_last)
        self.G = G
        self._torch = torch
        #: Seconds the warm-up took (0.0 without ``warmup``).
        self.warmup_s = 0.0
        if self.config.warmup:
            t = time.perf_counter()
            self._warm_up()
            self.warmup_s = time.perf_counter() - t

    def _warm_up(self) -> None:
        """One pass of :meth:`estimate`'s steps on a synthetic frame (a box on a table with a
        few missing pixels, 1.25 x the model size wide), values discarded and unchecked: the
        first real frame then finds torch's kernels chosen and buffers allocated and the
        inpainting / emphasis / resizing code paths (NumPy, LAPACK, OpenCV) loaded."""
        from gentlegrasp.types import CameraIntrinsics

        from ._data import resize_plane

        torch = self._torch
        S = self.size
        H, W = (S, S) if self.config.resize == "error" else (S, S * 5 // 4)
        depth = np.full((H, W), 0.5, np.float32)
        depth[H // 4 : H // 2, W // 4 : W // 2] = 0.45
        depth[H // 8, W // 8] = depth[H // 8, W // 8 + 1] = depth[-1, 3 * W // 4] = np.nan
        K = CameraIntrinsics(width=W, height=H, fx=float(S), fy=float(S), cx=W / 2, cy=H / 2)
        frame = Frame(
            rgb=np.zeros((H, W, 3), np.uint8), depth=depth, intrinsics=K, T_world_cam=np.eye(4)
        )
        x = self.prepare(frame)
        with torch.inference_mode():
            y = self._forward(torch.from_numpy(x[None]).to(self.device) * 2 - 1)
            resize_plane(y[0, 0].float().cpu().numpy(), (H, W))

    #: Largest CPU batch run with PyTorch's native convolutions instead of oneDNN's: for one
    #: frame (the per-frame pipeline) they are about 1.4x faster on the 2-core dev machine, for
    #: batches of 4 and more oneDNN is as fast or faster.
    NATIVE_CPU_MAX_BATCH = 2

    def _forward(self, xb: torch.Tensor) -> torch.Tensor:
        """The generator on one batch: (N, C, S, S) in [-1, 1] -> (N, 1, S, S); inference mode
        is the caller's. On CPU the weights are stored channels-last and batches of at most
        :attr:`NATIVE_CPU_MAX_BATCH` bypass oneDNN (``torch.backends.mkldnn``, thread-safe and restored
        afterwards): other kernels, the same arithmetic up to float rounding (the stiffness
        differs by < 1e-5 from the generator as loaded; tests/test_pix2pix_latency.py)."""
        if not self._cpu or len(xb) > self.NATIVE_CPU_MAX_BATCH:
            return self.G(xb)
        with _native_cpu_kernels(self._torch):
            return self.G(xb)

    # ----------------------------------------------------------------- building blocks
    @property
    def size(self) -> int:
        return self.model_config.size

    def prepare(self, frame: Frame) -> np.ndarray:
        """The network input of ``frame``: (C, S, S) float32 in [0, 1]."""
        from ._data import build_input, depth_to_unit

        cfg = self.model_config
        h, w = frame.shape
        if self.config.resize == "error" and (h, w) != (cfg.size, cfg.size):
            raise ValueError(
                f"pix2stiffness ({self.checkpoint_path.name}): frame is {w}x{h}, the model works at "
                f"{cfg.size}x{cfg.size} and resize is 'error' (set resize: resize)"
            )
        du = None
        if cfg.input in ("depth", "rgbd"):
            du = depth_to_unit(frame.depth, cfg.preprocess, name="frame.depth")
        return build_input(cfg, rgb=frame.rgb if cfg.input != "depth" else None, depth_unit=du)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Run the generator on a batch.

        Args:
            x: (N, C, S, S) float32 in [0, 1] (C = 1 depth, 3 rgb, 4 rgbd; S = model size).

        Returns:
            (N, S, S) float32 stiffness in [0, 1] (tanh output mapped by (y + 1) / 2).

        Raises:
            ValueError: on a wrong shape, a non-finite input, or a non-finite network output.
        """
        torch = self._torch
        cfg = self.model_config
        x = np.asarray(x, dtype=np.float32)
        want = (cfg.input_nc, cfg.size, cfg.size)
        if x.ndim != 4 or tuple(x.shape[1:]) != want:
            raise ValueError(
                f"pix2stiffness ({self.checkpoint_path.name}, input {cfg.input!r}): expected a batch "
                f"(N, {want[0]}, {want[1]}, {want[2]}), got {tuple(x.shape)}"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError("pix2stiffness: network input contains NaN or inf")
        outs = []
        with torch.inference_mode():
            for s in range(0, len(x), self.config.batch_size):
                xb = torch.from_numpy(x[s : s + self.config.batch_size]).to(self.device) * 2 - 1
                yb = self._forward(xb)[:, 0].float().cpu().numpy()
                if not np.all(np.isfinite(yb)):
                    raise ValueError(
                        f"{self.checkpoint_path}: the generator produced NaN/inf stiffness "
                        "(damaged or diverged weights)"
                    )
                outs.append(np.clip((yb + 1.0) * 0.5, 0.0, 1.0))
        return np.concatenate(outs, axis=0).astype(np.float32)

    # ----------------------------------------------------------------- Protocol
    def estimate(self, frame: Frame) -> StiffnessMap:
        """(H, W) float32 stiffness in [0, 1] for ``frame``, same H x W as the frame."""
        return self.estimate_batch([frame])[0]

    def estimate_batch(self, frames: Sequence[Frame]) -> list[StiffnessMap]:
        """:meth:`estimate` for several frames, run through the network ``batch_size`` at a time."""
        from ._data import resize_plane

        if not frames:
            return []
        x = np.stack([self.prepare(f) for f in frames])
        y = self.predict(x)
        maps = []
        for f, yi in zip(frames, y, strict=True):
            # clip's own float32 array (no second copy)
            v = np.clip(resize_plane(yi, f.shape), 0.0, 1.0).astype(np.float32, copy=False)
            maps.append(StiffnessMap(v, source="pix2stiffness"))
        return maps
