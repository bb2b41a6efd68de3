"""Data-parallel training (torchrun + DistributedDataParallel) and mixed precision on CUDA.

Data parallel: ``torchrun --nproc_per_node N -m gentlegrasp train ...`` starts N processes;
each sees torchrun's environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR``,
``MASTER_PORT``) and joins one process group (``gloo`` on CPU, ``nccl`` on CUDA). ``batch_size``
stays the **global** batch: every step takes the same ``batch_size`` samples of the same
``(seed, epoch)`` permutation as a single-process run, and rank r trains on its share of them
(:meth:`Distributed.shard`, a :class:`DistributedBatchSampler` of the run's own per-epoch order).
Each rank's loss is weighted by its share, so DDP's gradient average is the gradient of the
global batch mean, exactly, also for a last batch that does not divide evenly. What still
differs from one process: batch-norm statistics are per process (use ``norm: instance`` or
``none``, or a GPU with SyncBatchNorm, for the single-process numbers), dropout masks come from
each rank's own generator, and the float sums run in another order.

Mixed precision: on CUDA, ``amp: auto`` trains under ``torch.autocast`` in bfloat16 where the
GPU supports it, else float16 with a ``GradScaler``; the networks and inputs use the
channels-last memory layout (cuDNN's tensor-core convolutions prefer NHWC). The CPU path runs in
float32, NCHW, exactly as before.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ._launch import TORCHRUN_ENV, launched_by_torchrun

__all__ = [
    "AMP_MODES",
    "Distributed",
    "DistributedBatchSampler",
    "Precision",
    "TORCHRUN_ENV",
    "launched_by_torchrun",
    "resolve_precision",
]

AMP_MODES = ("auto", "off", "bf16", "fp16")


# ------------------------------------------------------------------------------ precision
@dataclass(frozen=True)
class Precision:
    """How the training step runs.

    Attributes:
        autocast: the ``torch.autocast`` dtype, None for plain float32.
        scaler: a ``GradScaler`` scales the losses (float16 only).
        channels_last: networks and inputs in ``torch.channels_last`` (NHWC) layout.
    """

    autocast: torch.dtype | None = None
    scaler: bool = False
    channels_last: bool = False

    @property
    def label(self) -> str:
        name = {None: "float32", torch.bfloat16: "bf16", torch.float16: "fp16"}[self.autocast]
        extra = " + GradScaler" if self.scaler else ""
        return f"{name}{extra}{', channels-last' if self.channels_last else ''}"


def resolve_precision(
    device_type: str,
    amp: str = "auto",
    channels_last: bool | None = None,
    *,
    bf16_supported: bool | None = None,
) -> Precision:
    """The training precision for ``device_type`` (``cpu`` or ``cuda``).

    Args:
        amp: ``auto`` (CUDA: bf16 if supported, else fp16 + scaler; CPU: float32), ``off``,
            ``bf16`` or ``fp16`` (both CUDA only).
        channels_last: None = on exactly when mixed precision is on (CUDA).
        bf16_supported: whether the GPU has bfloat16 (None: ask torch); tests pass it.

    Raises:
        ValueError: an unknown mode, or bf16 / fp16 / channels-last asked for on the CPU
            (the CPU path stays float32).
    """
    if amp not in AMP_MODES:
        raise ValueError(f"amp: expected one of {', '.join(AMP_MODES)}, got {amp!r}")
    if device_type != "cuda":
        if amp in ("bf16", "fp16"):
            raise ValueError(
                f"--amp {amp}: mixed precision needs --device cuda (the CPU trains in float32)"
            )
        if channels_last:
            raise ValueError("--channels-last: only with --device cuda (the CPU path is NCHW)")
        return Precision()
    if amp == "off":
        return Precision(channels_last=bool(channels_last))
    if amp == "auto":
        if bf16_supported is None:
            bf16_supported = bool(torch.cuda.is_bf16_supported())
        amp = "bf16" if bf16_supported else "fp16"
    dtype = torch.bfloat16 if amp == "bf16" else torch.float16
    return Precision(
        autocast=dtype,
        scaler=dtype is torch.float16,
        channels_last=True if channels_last is None else channels_last,
    )


# ------------------------------------------------------------------------------ data parallel
class DistributedBatchSampler(torch.utils.data.DistributedSampler):
    """A ``DistributedSampler`` whose per-epoch order is the single-process run's own
    permutation of ``(seed, epoch)``, cut into global batches of ``batch_size``; rank r yields
    its share of each batch (``np.array_split`` order). Call :meth:`set_epoch` every epoch."""

    def __init__(self, n: int, batch_size: int, *, seed: int, num_replicas: int, rank: int) -> None:
        super().__init__(range(n), num_replicas=num_replicas, rank=rank, shuffle=True, seed=seed)
        self.n, self.batch_size = n, batch_size

    def batches(self) -> list[np.ndarray]:
        """The global batches of this epoch, every rank's indices."""
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.n)
        return [order[i : i + self.batch_size] for i in range(0, self.n, self.batch_size)]

    def shard(self, batch: np.ndarray) -> tuple[np.ndarray, float]:
        """This rank's indices of a global ``batch`` and its share of the batch (0..1). A
        rank left without a sample (a last batch smaller than the world) gets the batch's
        first one with share 0, so that every rank still runs the step."""
        part = np.array_split(batch, self.num_replicas)[self.rank]
        if len(part) == 0:
            return batch[:1], 0.0
        return part, len(part) / len(batch)

    def __iter__(self) -> Iterator[int]:
        for b in self.batches():
            part, share = self.shard(b)
            if share > 0:
                yield from (int(i) for i in part)

    def __len__(self) -> int:
        return sum(len(self.shard(b)[0]) for b in self.batches() if self.shard(b)[1] > 0)


class Distributed:
    """This process's place in a torchrun job, and the few collectives training needs.

    ``Distributed.start(device)`` joins the process group (gloo for CPU, nccl for CUDA) unless
    the caller already did; :meth:`close` leaves it (only if it was joined here)."""

    def __init__(self, rank: int, world: int, local_rank: int, device: torch.device, owns: bool):
        self.rank, self.world, self.local_rank = rank, world, local_rank
        self.device = device
        self._owns = owns

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def start(cls, device: torch.device) -> Distributed:
        import torch.distributed as dist

        if not dist.is_initialized() and not launched_by_torchrun():
            raise ValueError(
                "--ddp: not started by torchrun; launch with "
                "`torchrun --nproc_per_node N -m gentlegrasp train ...`"
            )
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if device.type == "cuda":
            device = torch.device("cuda", local_rank)
            torch.cuda.set_device(device)
        owns = not dist.is_initialized()
        if owns:
            kw: dict[str, Any] = {"backend": "nccl" if device.type == "cuda" else "gloo"}
            if device.type == "cuda":
                kw["device_id"] = device
            dist.init_process_group(**kw)
        return cls(dist.get_rank(), dist.get_world_size(), local_rank, device, owns)

    def sampler(self, n: int, batch_size: int, seed: int) -> DistributedBatchSampler:
        return DistributedBatchSampler(
            n, batch_size, seed=seed, num_replicas=self.world, rank=self.rank
        )

    def wrap(self, module: torch.nn.Module, *, broadcast_buffers: bool) -> torch.nn.Module:
        """``module`` in DistributedDataParallel (parameters broadcast from rank 0)."""
        from torch.nn.parallel import DistributedDataParallel

        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(module, device_ids=ids, **_buffer_sync(broadcast_buffers))

    def sum(self, values: Sequence[float | torch.Tensor]) -> list[float]:
        """Element-wise sum of ``values`` over the ranks (one all-reduce)."""
        import torch.distributed as dist

        t = torch.tensor(
            [float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for v in values],
            dtype=torch.float64,
            device=self.device,
        )
        dist.all_reduce(t)
        return [float(x) for x in t.cpu()]

    def gather_bytes(self, t: torch.Tensor) -> list[torch.Tensor]:
        """Every rank's ``t`` (a uint8 CPU tensor of the same size on every rank)."""
        import torch.distributed as dist

        t = t.to(self.device)
        out = [torch.empty_like(t) for _ in range(self.world)]
        dist.all_gather(out, t)
        return [o.cpu() for o in out]

    def from_main(self, text: str | None) -> str | None:
        """Rank 0's ``text`` on every rank (one broadcast; the others' ``text`` is ignored)."""
        import torch.distributed as dist

        box = [text]
        dist.broadcast_object_list(box, src=0, device=self.device)
        return box[0]

    def barrier(self) -> None:
        import torch.distributed as dist

        dist.barrier()

    def close(self) -> None:
        import torch.distributed as dist

        if self._owns and dist.is_initialized():
            dist.destroy_process_group()


def _buffer_sync(sync: bool) -> dict[str, bool]:
    """DistributedDataParallel's keyword for syncing buffers from rank 0 in every forward:
    ``forward_sync_buffers`` where torch has it (it deprecates ``broadcast_buffers`` with a
    FutureWarning in every run), else ``broadcast_buffers``. The new flag also syncs the
    buffers once at wrapping where ``broadcast_buffers=False`` did not; every rank builds the
    networks from the same seed or checkpoint, so that copies identical values."""
    import inspect

    from torch.nn.parallel import DistributedDataParallel

    params = inspect.signature(DistributedDataParallel.__init__).parameters
    key = "forward_sync_buffers" if "forward_sync_buffers" in params else "broadcast_buffers"
    return {key: sync}


def rank_seed(seed: int, rank: int) -> int:
    """The torch seed of rank ``rank`` >= 1 (dropout masks of its own); rank 0 keeps ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(rank), 7]).generate_state(1)[0])
