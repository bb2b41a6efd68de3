"""pix2stiffness training (pix2pix objective, paper eqs 1-3) with exact resume.

Run folder layout::

    RUN/config.json                 the TrainConfig (what was asked for)
    RUN/loss_log.csv                one row per step: epoch, iter, step, lr, G_GAN, G_L1, D_real, D_fake, sec
    RUN/samples/epoch_NNN.png       rows of input | estimate | ground truth (per epoch)
    RUN/loss.png                    loss curves (per step and per-epoch means), redrawn after
                                    an epoch at most every 30 s and after the last one
    RUN/index.html                  the loss curves and every epoch's sample sheet, newest first
    RUN/checkpoints/last.safetensors (+ .json)  full training state for --resume
    RUN/model.safetensors (+ .json) generator only: what the estimator and evaluate load
    RUN/tensorboard/                only when tensorboard is importable

Determinism: data order is a permutation drawn from ``(seed, epoch)``, each sample's
augmentation from ``(seed, epoch, index)``, so both depend on nothing carried between steps;
the torch generator (dropout) and numpy / Python global states are saved in every checkpoint.
On CPU, an interrupted-and-resumed run therefore reproduces the uninterrupted run's losses.

Under torchrun (or ``ddp=True``) the same loop runs data-parallel: ``batch_size`` is the global
batch, each rank trains on its share of the same batches, and rank 0 alone writes the run
folder; on CUDA it trains in mixed precision (see :mod:`._dist`).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gentlegrasp.errors import Terminated, UserError
from gentlegrasp.io import _END_SIGNALS, _signals_deferred

from ._checkpoint import (
    check_finite_tensors,
    load_checkpoint,
    load_optimizer_tensors,
    load_state_into,
    optimizer_tensors,
    save_checkpoint,
)
from ._config import TrainConfig, checked_train_config, config_differences, saved_train_state
from ._data import StiffnessDataset
from ._dist import Distributed, Precision, launched_by_torchrun, rank_seed, resolve_precision
from ._launch import run_folder_lock
from ._networks import GANLoss, ItemWeightedL1Loss, define_D, define_G

__all__ = [
    "NonFiniteLossError",
    "TrainResult",
    "config_differences",
    "format_duration",
    "lr_factor",
    "resolve_device",
    "train",
]

LOG_FIELDS = ["epoch", "iter", "step", "lr", "G_GAN", "G_L1", "D_real", "D_fake", "sec"]
LOSS_NAMES = ["G_GAN", "G_L1", "D_real", "D_fake"]
#: loss.png is redrawn after an epoch only if this many seconds passed since the last drawing
#: (drawing takes ~0.3 s), and always after the last epoch; index.html after every epoch.
PLOT_INTERVAL_S = 30.0


class NonFiniteLossError(ValueError):
    """A loss became NaN or inf; training stopped before that update was applied."""


def format_duration(seconds: float) -> str:
    """``3 h 05 min`` / ``12 min 30 s`` / ``45 s``."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600} h {(s % 3600) // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


def _check_losses(losses: dict[str, torch.Tensor], *, step: int, epoch: int, it: int) -> None:
    bad = {k: float(v.detach()) for k, v in losses.items() if not bool(torch.isfinite(v).all())}
    if bad:
        what = ", ".join(f"{k} = {v}" for k, v in bad.items())
        raise NonFiniteLossError(
            f"training stopped at step {step} (epoch {epoch}, iteration {it}): loss {what} is "
            "not finite, so this update was not applied; lower --lr / --lambda-L1 or check the "
            "data"
        )


def _saved_train_state(ck: Any, path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(train, state)`` of a training-state checkpoint, checked for shape (readable errors)."""
    return saved_train_state(ck.info, path)


@dataclass
class TrainResult:
    """What a call to :func:`train` did."""

    out: Path
    steps: int  # global steps completed in total (including earlier runs)
    epochs_done: int
    interrupted: bool
    seconds: float  # wall time of this call
    model_path: Path
    state_path: Path
    last_losses: dict[str, float] = field(default_factory=dict)
    #: a stop was requested (Ctrl-C, SIGTERM, SIGHUP), also one in the last step, after which
    #: the run is complete (``interrupted`` False) and the command still exits 128 + signal
    stop_requested: bool = False
    #: the signal that requested it (None: none, or another rank's request under DDP)
    stop_signal: int | None = None


def resolve_device(device: str) -> torch.device:
    """``auto`` -> cuda if available else cpu; ``cuda`` without a GPU is a clear error."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but torch sees no CUDA GPU (use 'auto' or 'cpu')")
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device: expected auto, cpu or cuda, got {device!r}")
    return torch.device(device)


def lr_factor(epoch: int, n_epochs: int, n_epochs_decay: int) -> float:
    """The reference's linear policy (epoch 0-based): constant for ``n_epochs`` epochs, then
    linearly to 1/(n_epochs_decay+1) over ``n_epochs_decay`` epochs."""
    return 1.0 - max(0, epoch + 1 - n_epochs) / float(n_epochs_decay + 1)


class _StopFlag:
    """SIGINT / SIGTERM / SIGHUP (a closed terminal or ssh session), the signals that end every
    command (:data:`gentlegrasp.io._END_SIGNALS`), set a flag (the current step finishes, then a
    checkpoint is saved); a second signal ends the command at once, as that signal ends every
    command: KeyboardInterrupt for SIGINT (`interrupted`, 130), :class:`Terminated` for SIGTERM
    / SIGHUP (`terminated`, 143 / 129; review 39 D4: it was KeyboardInterrupt, 130, for all).
    A signal that is ignored (``nohup``, ``trap '' HUP``) stays ignored."""

    def __init__(self, console: Any) -> None:
        self.requested = False
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        self._console = console

    def _handler(self, signum: int, _frame: Any) -> None:
        if self.requested:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            raise Terminated(signum)
        self.requested = True
        self.signum = signum
        if self._console is not None:
            with contextlib.suppress(OSError):  # a terminal closed (SIGHUP): save all the same
                self._console.print(
                    "[yellow]interrupt: finishing this step and saving a checkpoint "
                    "(again to abort)[/]"
                )

    def __enter__(self) -> _StopFlag:
        if threading.current_thread() is threading.main_thread():
            for s in _END_SIGNALS:
                if signal.getsignal(s) != signal.SIG_IGN:  # nohup / trap '' HUP: left ignored
                    self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def _rng_info() -> dict[str, Any]:
    np_state = np.random.get_state()
    return {
        "numpy": {
            "kind": np_state[0],
            "keys": [int(v) for v in np_state[1]],
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "python": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
    }


def _restore_rng(info: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    torch.set_rng_state(tensors["rng.torch"])
    if "rng.cuda" in tensors and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensors["rng.cuda"])
    n = info["numpy"]
    np.random.set_state(
        (
            n["kind"],
            np.array(n["keys"], dtype=np.uint32),
            n["pos"],
            n["has_gauss"],
            n["cached_gaussian"],
        )
    )
    p = info["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))


def _sample_png(
    G: torch.nn.Module, ds: StiffnessDataset, n: int, device: torch.device
) -> np.ndarray | None:
    if n <= 0:
        return None
    rows = []
    was_training = G.training
    G.eval()
    with torch.no_grad():
        for i in range(min(n, len(ds))):
            x, y = ds.base(i)
            pred = G(torch.from_numpy(x)[None].to(device) * 2 - 1)[0, 0].float().cpu().numpy()
            pred = (pred + 1) / 2
            vis_in = (
                x[:3].transpose(1, 2, 0) if ds.uses_rgb else np.repeat(x[-1][..., None], 3, axis=2)
            )
            gray = lambda a: np.repeat(np.clip(a, 0, 1)[..., None], 3, axis=2)  # noqa: E731
            rows.append(np.concatenate([vis_in, gray(pred), gray(y[0])], axis=1))
    G.train(was_training)
    return (np.concatenate(rows, axis=0) * 255 + 0.5).astype(np.uint8)


def _fmt(v: float) -> str:
    return repr(float(v))


def train(
    data: str | Path,
    out: str | Path,
    config: TrainConfig,
    *,
    resume: bool = False,
    device: str = "auto",
    threads: int | None = None,
    progress: bool = True,
    verbose: bool = True,
    export_dtype: str = "float32",
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    console: Any | None = None,
    ddp: bool | None = None,
    amp: str = "auto",
    channels_last: bool | None = None,
) -> TrainResult:
    """Train pix2stiffness on a dataset folder; write the run into ``out``.

    Args:
        data: dataset folder (format ``gentlegrasp.dataset/1``).
        out: run folder (created). Without ``resume`` it must not hold a checkpoint yet, and
            never a model.safetensors without its checkpoint (a run is never overwritten).
        config: the full training configuration. With ``resume`` it must match the saved one
            except for n_epochs, n_epochs_decay, save_every_steps and sample_images.
        resume: continue from ``out/checkpoints/last.safetensors`` (starts fresh if absent).
        device: auto, cpu or cuda.
        threads: torch intra-op threads (None: leave torch's setting).
        progress: show a rich progress bar.
        verbose: print per-epoch summary lines (stderr).
        export_dtype: dtype of the generator weights in ``model.safetensors`` (float32 or
            float16; loading casts back to float32).
        on_step: called as ``on_step(global_step, losses)`` after every step (tests use it).
        console: a ``rich.console.Console`` for messages and the progress bar (default: a
            new one on stderr when ``verbose``).
        ddp: data-parallel over the processes of a torchrun job (None: exactly when started
            by torchrun). ``batch_size`` is the global batch; rank 0 writes every file.
        amp: mixed precision on CUDA: auto (bf16 where supported, else fp16 with a
            GradScaler), off, bf16 or fp16. The CPU always trains in float32.
        channels_last: NHWC layout of networks and inputs (None: with mixed precision).

    Returns:
        :class:`TrainResult`. Ctrl-C / SIGTERM / SIGHUP finish the current step, save a checkpoint
        and return with ``interrupted=True`` (``stop_requested`` too; in the last step, where the
        run is then complete, ``stop_requested`` alone).

    Raises:
        NonFiniteLossError: a loss became NaN/inf; the update was not applied and the last
            checkpoint (end of the previous epoch or ``save_every_steps``) is left as it was.
        ValueError: bad data, configuration, or a checkpoint that does not fit (``--resume``
            on another dataset: its fingerprint, see :meth:`StiffnessDataset.fingerprint`).
        gentlegrasp.errors.UserError: another process (a ``train()``, a command) writes ``out``
            now: it holds ``.OUT.lock`` (:func:`._launch.run_folder_lock`), which ``train()``
            takes in the process that writes the run (the one process, or rank 0 of the
            process group: torchrun's or one the caller set up) and holds to the end. With
            ``ddp`` every rank raises rank 0's refusal (the same line).
    """
    t_start = time.perf_counter()
    if export_dtype not in ("float32", "float16"):
        raise ValueError(f"export_dtype: expected float32 or float16, got {export_dtype!r}")
    dev = resolve_device(device)
    prec = resolve_precision(dev.type, amp, channels_last)
    dist_ctx = None
    if ddp or (ddp is None and launched_by_torchrun()):
        dist_ctx = Distributed.start(dev)
        dev = dist_ctx.device
    try:
        with contextlib.ExitStack() as held:
            _lock_out(out, dist_ctx, held)
            return _train(
                data, out, config, resume=resume, dev=dev, threads=threads, progress=progress,
                verbose=verbose, export_dtype=export_dtype, on_step=on_step, console=console,
                dist_ctx=dist_ctx, prec=prec, t_start=t_start,
            )  # fmt: skip
    finally:
        if dist_ctx is not None:
            dist_ctx.close()


def _lock_out(out: str | Path, dist_ctx: Distributed | None, held: contextlib.ExitStack) -> None:
    """Take the lock of OUT in the process that writes the run (the one process, or rank 0 of
    the group: the command's own lock, when it holds it already) into ``held``: a second
    ``train()`` or command on OUT in another process is refused before anything is written,
    and the run holds it to its end. In a group, rank 0's outcome reaches every rank (one
    broadcast, before any collective of the training): a refusal of rank 0 is raised on every
    rank (the others would wait for it in their first collective)."""
    if dist_ctx is None:
        held.enter_context(run_folder_lock(out, writes=True))
        return
    refusal: Exception | None = None
    if dist_ctx.is_main:
        try:
            held.enter_context(run_folder_lock(out, writes=True))
        except Exception as e:  # noqa: BLE001 (given to the other ranks, then raised)
            refusal = e
    line = dist_ctx.from_main(None if refusal is None else str(refusal) or type(refusal).__name__)
    if refusal is not None:
        raise refusal
    if line is not None:
        raise UserError(line)


def _train(
    data: str | Path,
    out: str | Path,
    config: TrainConfig,
    *,
    resume: bool,
    dev: torch.device,
    threads: int | None,
    progress: bool,
    verbose: bool,
    export_dtype: str,
    on_step: Callable[[int, dict[str, float]], None] | None,
    console: Any | None,
    dist_ctx: Distributed | None,
    prec: Precision,
    t_start: float,
) -> TrainResult:
    """The body of :func:`train` on a resolved device, process group and precision."""
    from gentlegrasp.io import atomic_write_text, write_png

    main = dist_ctx is None or dist_ctx.is_main
    out = Path(out)
    ckpt_dir = out / "checkpoints"
    state_path = ckpt_dir / "last.safetensors"
    model_path = out / "model.safetensors"
    log_path = out / "loss_log.csv"
    if state_path.exists() and not resume:
        raise ValueError(
            f"{out}: already holds a training run ({state_path}); pass --resume or choose a new --out"
        )
    if model_path.exists() and not state_path.exists():
        raise ValueError(
            f"{out}: holds a trained model ({model_path}) but no {state_path} to resume from; "
            "an existing run is never overwritten: choose a new --out"
        )
    if threads is not None:
        torch.set_num_threads(threads)

    from rich.console import Console

    from ._data import histogram_median
    from ._report import write_run_report

    if console is None and verbose:
        console = Console(stderr=True)
    if not verbose or not main:  # rank 0 alone prints
        console = None

    mcfg = config.model
    ds = StiffnessDataset(
        data, mcfg, depth_source=config.depth_source, max_samples=config.max_samples
    )
    n = len(ds)
    bs = config.batch_size
    n_batches = math.ceil(n / bs)
    fingerprint = ds.fingerprint()

    # --- networks (initialised from the seed), losses, optimisers
    torch.manual_seed(config.seed)
    np.random.seed(config.seed % 2**32)
    random.seed(config.seed)
    G = define_G(mcfg).to(dev)
    D = define_D(mcfg).to(dev)
    criterion_gan = GANLoss(config.gan_mode).to(dev)
    criterion_l1 = ItemWeightedL1Loss(config.l1_item_weight)  # 1: torch.nn.L1Loss itself
    opt_G = torch.optim.Adam(G.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    opt_D = torch.optim.Adam(D.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    if prec.channels_last:
        G = G.to(memory_format=torch.channels_last)
        D = D.to(memory_format=torch.channels_last)
    scaler = torch.amp.GradScaler("cuda") if prec.scaler else None
    world = 1 if dist_ctx is None else dist_ctx.world
    if dist_ctx is not None and dist_ctx.rank > 0:  # dropout masks of its own
        torch.manual_seed(rank_seed(config.seed, dist_ctx.rank))

    epoch, batch_i, step = 0, 0, 0
    init_info: dict[str, Any] | None = None  # where the generator's first weights came from
    if config.init_generator is not None and not (resume and state_path.exists()):
        try:
            init_ck = load_checkpoint(config.init_generator)
        except ValueError as e:
            raise ValueError(f"init_generator: {e}") from None
        net = ("input", "ngf", "num_downs", "norm")  # what the weights' shapes depend on
        have = {k: getattr(init_ck.model_config, k) for k in net}
        want = {k: getattr(config.model, k) for k in net}
        if have != want:
            raise ValueError(
                f"init_generator: {init_ck.path}: a generator of another network "
                f"({', '.join(f'{k} {have[k]!r}' for k in net if have[k] != want[k])}) than "
                f"this run's ({', '.join(f'{k} {want[k]!r}' for k in net if have[k] != want[k])}"
                "); only the size may differ"
            )
        load_state_into(G, init_ck.group("G"), source=init_ck.path, what="generator", prefix="G.")
        init_info = {
            "path": str(init_ck.path.resolve()),
            "sha256": hashlib.sha256(init_ck.path.read_bytes()).hexdigest(),
            "size": init_ck.model_config.size,
        }
    if resume and state_path.exists():
        ck = load_checkpoint(state_path, kinds=("train_state",))
        train_info, st = _saved_train_state(ck, state_path)
        saved_cfg = checked_train_config(train_info, state_path)
        diffs = config_differences(saved_cfg, config)
        if diffs:
            raise ValueError(
                f"{state_path}: cannot resume with a different configuration: " + "; ".join(diffs)
            )
        if st["n_samples"] != n:
            raise ValueError(
                f"{state_path}: the run was trained on {st['n_samples']} samples, {data} gives {n}; "
                "resume on the same data"
            )
        saved_fp = st.get("data_fingerprint")
        if saved_fp is not None and saved_fp != fingerprint:
            raise ValueError(
                f"{state_path}: the run was trained on other data ({st.get('data')}, fingerprint "
                f"{str(saved_fp)[:12]}), {data} has fingerprint {fingerprint[:12]} (dataset.json "
                "or sample files differ); resume on the same data"
            )
        load_state_into(G, ck.group("G"), source=state_path, what="generator", prefix="G.")
        load_state_into(D, ck.group("D"), source=state_path, what="discriminator", prefix="D.")
        load_optimizer_tensors(
            opt_G, ck.group("optimizer_G"), source=state_path, what="optimizer_G"
        )
        load_optimizer_tensors(
            opt_D, ck.group("optimizer_D"), source=state_path, what="optimizer_D"
        )
        _restore_rng(st["rng"], ck.tensors)
        epoch, batch_i, step = int(st["epoch"]), int(st["batch"]), int(st["step"])
        init_info = st.get("init_generator")
        if dist_ctx is not None and dist_ctx.rank > 0:
            own = ck.tensors.get(f"rng.torch.rank{dist_ctx.rank}")
            if own is not None:
                torch.set_rng_state(own)
            else:  # saved by fewer processes: a fresh stream of this rank and step
                torch.manual_seed(rank_seed(config.seed * 1_000_003 + step, dist_ctx.rank))
        if scaler is not None and isinstance(st.get("amp_scaler"), dict):
            scaler.load_state_dict(st["amp_scaler"])
        if epoch > config.total_epochs and model_path.exists():
            raise ValueError(
                f"{out}: the run is already trained for {epoch} epochs, more than the "
                f"{config.total_epochs} asked for; pass a larger --epochs to continue it"
            )
        if console and epoch >= config.total_epochs:
            console.print(
                f"{out}: already trained for {epoch} of {config.total_epochs} epochs; "
                "pass a larger --epochs (or --n-epochs/--n-epochs-decay) to continue"
            )
        elif console:
            console.print(f"resuming {out} at epoch {epoch + 1}, iteration {batch_i}, step {step}")
        if main:
            _truncate_log(log_path, step)
    elif resume and console:
        console.print(f"no checkpoint in {ckpt_dir}; starting a new run")

    created_out = not out.exists()
    was_empty = created_out or not any(out.iterdir())  # everything in it will be this call's
    if main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(
            out / "config.json",
            json.dumps(config.model_dump(mode="json"), indent=1, allow_nan=False) + "\n",
        )
        if step == 0 and log_path.exists():
            log_path.unlink()

    tb = None
    try:
        if main:
            from torch.utils.tensorboard import SummaryWriter  # type: ignore[attr-defined]

            tb = SummaryWriter(str(out / "tensorboard"), purge_step=step if step else None)
    except Exception:  # noqa: BLE001 - tensorboard is optional
        tb = None

    def check_weights() -> None:
        """Never write diverged weights: a finite loss can still give an inf or absurd update
        (the same bounds as loading, :func:`check_finite_tensors`)."""
        tensors = {f"G.{k}": v for k, v in G.state_dict().items()}
        tensors.update({f"D.{k}": v for k, v in D.state_dict().items()})
        try:
            check_finite_tensors(tensors, source=out)
        except ValueError as e:
            raise NonFiniteLossError(
                f"training stopped after step {step}: {e}; lower --lr or check the data"
            ) from None

    def save_state() -> None:
        check_weights()
        ranks_rng: dict[str, torch.Tensor] = {}
        if dist_ctx is not None:  # a collective: every rank takes part, rank 0 writes
            for r, t in enumerate(dist_ctx.gather_bytes(torch.get_rng_state())):
                if r:
                    ranks_rng[f"rng.torch.rank{r}"] = t
            if dev.type == "cuda":
                for r, t in enumerate(dist_ctx.gather_bytes(torch.cuda.get_rng_state())):
                    if r:
                        ranks_rng[f"rng.cuda.rank{r}"] = t
        if not main:
            return
        tensors: dict[str, torch.Tensor] = dict(ranks_rng)
        tensors.update({f"G.{k}": v for k, v in G.state_dict().items()})
        tensors.update({f"D.{k}": v for k, v in D.state_dict().items()})
        tensors.update(optimizer_tensors(opt_G, "optimizer_G"))
        tensors.update(optimizer_tensors(opt_D, "optimizer_D"))
        tensors["rng.torch"] = torch.get_rng_state()
        if dev.type == "cuda":
            tensors["rng.cuda"] = torch.cuda.get_rng_state()
        info = {
            "model": mcfg.model_dump(mode="json"),
            "train": config.model_dump(mode="json"),
            "state": {
                "epoch": epoch,
                "batch": batch_i,
                "step": step,
                "n_samples": n,
                "data": str(Path(data).resolve()),
                "data_fingerprint": fingerprint,
                "rng": _rng_info(),
                "world_size": world,
                "init_generator": init_info,
                **({"amp_scaler": scaler.state_dict()} if scaler is not None else {}),
            },
        }
        save_checkpoint(state_path, tensors, info, kind="train_state")

    item_median_u8 = histogram_median(ds.item_stiffness_histogram())

    def save_model() -> None:
        check_weights()
        if not main:
            return
        dt = torch.float16 if export_dtype == "float16" else torch.float32
        tensors = {
            f"G.{k}": (v.to(dt) if v.is_floating_point() else v) for k, v in G.state_dict().items()
        }
        info = {
            "model": mcfg.model_dump(mode="json"),
            "trained": {
                "epochs_done": epoch,
                "step": step,
                "n_samples": n,
                "data": str(Path(data).resolve()),
                "data_fingerprint": fingerprint,
                "item_stiffness_median": (
                    None if item_median_u8 is None else round(item_median_u8 / 255.0, 6)
                ),
                "dataset_meta": {
                    k: ds.meta.get(k)
                    for k in ("backend", "split", "mode", "size", "scenes", "seed")
                },
                "depth_source": ds.depth_source,
                "gan_mode": config.gan_mode,
                "lambda_L1": config.lambda_L1,
                "l1_item_weight": config.l1_item_weight,
                "batch_size": bs,
                "dtype": export_dtype,
                "init_generator": init_info,
            },
        }
        save_checkpoint(model_path, tensors, info, kind="model")

    log_file = (
        log_path.open("a", newline="", encoding="utf-8")
        if main
        else open(os.devnull, "w", newline="", encoding="utf-8")  # noqa: SIM115
    )
    writer = csv.writer(log_file)
    if main and log_path.stat().st_size == 0:
        writer.writerow(LOG_FIELDS)
        log_file.flush()

    prog = None
    task = None
    total_steps = config.total_epochs * n_batches
    if progress and console is not None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        prog = Progress(
            TextColumn("[bold]train[/] {task.description}"),
            BarColumn(bar_width=12 if console.width <= 100 else 30),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("eta"),
            TimeRemainingColumn(),
            TextColumn("{task.fields[loss]}"),
            console=console,
            transient=False,
            expand=False,
        )
        task = prog.add_task(
            f"ep {epoch + 1}/{config.total_epochs}", total=total_steps, completed=step, loss=""
        )
    if console is not None:
        on = dev.type if dist_ctx is None else f"{world} {dev.type} processes (DDP)"
        console.print(
            f"training {n} samples x {config.total_epochs} epochs at batch {bs} = {total_steps} "
            f"steps on {on} ({total_steps - step} to go)"
            + (f"; {prec.label}" if dev.type == "cuda" else "")
        )
    t_plot = time.perf_counter()
    eta_at = step + 3  # estimate the time from steps 2..3 of this call (step 1 warms up)
    t_eta: float | None = None

    interrupted = False
    last: dict[str, float] = {}
    G.train()
    D.train()
    # what the step calls: the networks themselves, or their DDP wrappers (D is called twice
    # before its backward, so its buffers are not broadcast; its statistics are never used)
    G_run, D_run = G, D
    sampler = None
    if dist_ctx is not None:
        G_run = dist_ctx.wrap(G, broadcast_buffers=True)
        D_run = dist_ctx.wrap(D, broadcast_buffers=False)
        sampler = dist_ctx.sampler(n, bs, config.seed)
    autocast = (
        (lambda: torch.autocast(device_type=dev.type, dtype=prec.autocast))
        if prec.autocast is not None
        else contextlib.nullcontext
    )

    def backward(loss: torch.Tensor, opt: torch.optim.Optimizer) -> None:
        if scaler is None:
            loss.backward()
            opt.step()
        else:
            scaler.scale(loss).backward()
            scaler.step(opt)

    halt = False  # the stop request, the same on every rank
    failed: BaseException | None = None
    stop = _StopFlag(console)
    try:
        if prog is not None:  # inside the try: a signal from here on ends the bar's line
            prog.start()
        with stop:
            while epoch < config.total_epochs:
                lr = config.lr * lr_factor(epoch, config.n_epochs, config.n_epochs_decay)
                for opt in (opt_G, opt_D):
                    for g in opt.param_groups:
                        g["lr"] = lr
                order = np.random.default_rng([config.seed, epoch]).permutation(n)
                if sampler is not None:  # the same order, each rank's share of each batch
                    sampler.set_epoch(epoch)
                    batches = sampler.batches()
                epoch_sums = dict.fromkeys(LOSS_NAMES, 0.0)
                epoch_count = 0
                t_epoch = time.perf_counter()
                while batch_i < n_batches:
                    t0 = time.perf_counter()
                    idx = order[batch_i * bs : (batch_i + 1) * bs]
                    share = 1.0  # this rank's part of the global batch
                    if sampler is not None:
                        idx, share = sampler.shard(batches[batch_i])
                    xs, ys = [], []
                    for i in idx:
                        rng = np.random.default_rng([config.seed, epoch, int(i), 1])
                        x, y = ds.get(int(i), rng, config.augment)
                        xs.append(x)
                        ys.append(y)
                    real_A = torch.from_numpy(np.stack(xs)).to(dev) * 2 - 1
                    real_B = torch.from_numpy(np.stack(ys)).to(dev) * 2 - 1
                    if prec.channels_last:
                        real_A = real_A.contiguous(memory_format=torch.channels_last)
                        real_B = real_B.contiguous(memory_format=torch.channels_last)

                    with autocast():
                        fake_B = G_run(real_A)
                    where = {"step": step + 1, "epoch": epoch + 1, "it": batch_i + 1}
                    # D: real pairs -> 1, generated pairs -> 0
                    for p in D.parameters():
                        p.requires_grad_(True)
                    opt_D.zero_grad(set_to_none=True)
                    with autocast():
                        loss_D_fake = criterion_gan(
                            D_run(torch.cat([real_A, fake_B.detach()], 1)), False
                        )
                        loss_D_real = criterion_gan(D_run(torch.cat([real_A, real_B], 1)), True)
                    seen_D = {"D_fake": loss_D_fake, "D_real": loss_D_real}
                    if dist_ctx is not None:  # the global batch's losses, on every rank
                        summed = dist_ctx.sum([v * share for v in seen_D.values()])
                        seen_D = dict(zip(seen_D, summed, strict=True))
                    _check_losses({k: torch.as_tensor(v) for k, v in seen_D.items()}, **where)
                    loss_D = (loss_D_fake + loss_D_real) * 0.5
                    backward(loss_D if dist_ctx is None else loss_D * (share * world), opt_D)
                    # G: fool D + lambda * L1 (through D itself: no gradient of D is wanted)
                    for p in D.parameters():
                        p.requires_grad_(False)
                    opt_G.zero_grad(set_to_none=True)
                    with autocast():
                        loss_G_GAN = criterion_gan(D(torch.cat([real_A, fake_B], 1)), True)
                        loss_G_L1 = criterion_l1(fake_B, real_B) * config.lambda_L1
                    seen_G = {"G_GAN": loss_G_GAN, "G_L1": loss_G_L1}
                    if dist_ctx is not None:  # + the stop request of any rank
                        *vals, stops = dist_ctx.sum(
                            [v * share for v in seen_G.values()] + [float(stop.requested)]
                        )
                        seen_G = dict(zip(seen_G, vals, strict=True))
                        halt = stops > 0
                    _check_losses({k: torch.as_tensor(v) for k, v in seen_G.items()}, **where)
                    loss_G = loss_G_GAN + loss_G_L1
                    backward(loss_G if dist_ctx is None else loss_G * (share * world), opt_G)
                    if scaler is not None:
                        scaler.update()

                    batch_i += 1
                    step += 1
                    last = {
                        k: float(v.detach()) if isinstance(v, torch.Tensor) else float(v)
                        for k, v in {**seen_G, **seen_D}.items()
                    }
                    for k in LOSS_NAMES:
                        epoch_sums[k] += last[k]
                    epoch_count += 1
                    writer.writerow(  # the lr this step's updates used (G's; D's is the same)
                        [epoch + 1, batch_i, step, _fmt(opt_G.param_groups[0]["lr"])]
                        + [_fmt(last[k]) for k in LOSS_NAMES]
                        + [f"{time.perf_counter() - t0:.4f}"]
                    )
                    log_file.flush()
                    if tb is not None:
                        for k, v in last.items():
                            tb.add_scalar(f"loss/{k}", v, step)
                    if prog is not None:
                        prog.update(
                            task,
                            completed=step,
                            description=f"ep {epoch + 1}/{config.total_epochs}",
                            loss=f"L1 {last['G_L1']:.3g}",
                        )
                    if console is not None and step == eta_at - 2:
                        t_eta = time.perf_counter()
                    if console is not None and step == eta_at and t_eta is not None:
                        per_step = (time.perf_counter() - t_eta) / 2
                        console.print(
                            f"about {per_step * 1000:.0f} ms/step: estimated "
                            f"{format_duration(per_step * (total_steps - step))} for the "
                            f"remaining {total_steps - step} steps"
                        )
                    if on_step is not None:
                        on_step(step, dict(last))
                    if dist_ctx is None:
                        halt = stop.requested
                    if halt:
                        break
                    if (
                        config.save_every_steps
                        and step % config.save_every_steps == 0
                        and batch_i < n_batches
                    ):
                        save_state()
                if halt and batch_i < n_batches:
                    save_state()
                    interrupted = True
                    break
                # epoch complete
                epoch += 1
                batch_i = 0
                save_state()
                save_model()
                img = _sample_png(G, ds, config.sample_images, dev) if main else None
                if img is not None:
                    write_png(out / "samples" / f"epoch_{epoch:03d}.png", img)
                log_file.flush()
                if dist_ctx is None:  # one process: a request made while saving counts now
                    halt = stop.requested
                final = epoch >= config.total_epochs or halt
                plot = final or time.perf_counter() - t_plot >= PLOT_INTERVAL_S
                if main:
                    write_run_report(
                        out, title=f"pix2stiffness {out.name}", console=console, plot=plot
                    )
                if plot:
                    t_plot = time.perf_counter()
                if console is not None and epoch_count:
                    # one line that fits 80 columns: epoch, lr, mean losses, seconds
                    means = " ".join(
                        f"{k} {epoch_sums[k] / epoch_count:{'.4g' if k == 'G_L1' else '.3f'}}"
                        for k in LOSS_NAMES
                    )
                    lr_s = f"{lr:.1e}".replace("e-0", "e-").replace("e+0", "e+")
                    console.print(
                        f"epoch {epoch}/{config.total_epochs} lr {lr_s} {means} "
                        f"{time.perf_counter() - t_epoch:.1f}s",
                        overflow="ellipsis",
                        no_wrap=True,
                    )
                if dist_ctx is None:
                    halt = stop.requested
                if halt:
                    interrupted = epoch < config.total_epochs
                    break
    except ValueError as e:  # a non-finite loss, or a sample file that cannot be read
        failed = e
    finally:
        if prog is not None:
            # a signal while the bar stops (it joins its refresh thread) waits until the bar's
            # line is ended: `terminated` was glued to it (review 30 D9: `... L1 53.8terminated`)
            with _signals_deferred():
                prog.stop()
        log_file.close()
        if tb is not None:
            tb.close()
    if failed is not None:
        kind = NonFiniteLossError if isinstance(failed, NonFiniteLossError) else ValueError
        if was_empty and not state_path.exists() and main:
            import shutil

            # this call made everything in it; nothing worth keeping, no half-made run left
            if created_out:
                shutil.rmtree(out, ignore_errors=True)
                raise kind(f"{failed} (removed the new run folder {out})") from None
            for p in out.iterdir():
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
            raise kind(f"{failed} (emptied the run folder {out} again)") from None
        if kind is ValueError:
            raise failed
        raise NonFiniteLossError(
            f"{failed}; the last checkpoint {state_path} is left as it was"
            if state_path.exists()
            else str(failed)
        ) from None
    if main and not model_path.exists() and step > 0:
        save_model()
    if dist_ctx is not None:
        dist_ctx.barrier()  # the files are written before any rank returns
    result = TrainResult(
        out=out,
        steps=step,
        epochs_done=epoch,
        interrupted=interrupted,
        seconds=time.perf_counter() - t_start,
        model_path=model_path,
        state_path=state_path,
        last_losses=last,
        # a request in the last step (or while its epoch was saved) stops nothing: the run is
        # complete, but it is reported, exit 128 + signal (review 30 D10: `done: ...`, exit 0)
        stop_requested=halt or stop.requested,
        stop_signal=stop.signum,
    )
    if console is not None:
        # as the command ends for that signal elsewhere: SIGTERM / SIGHUP `terminated`, Ctrl-C
        # (or another rank's request) `interrupted` (review 39 D4)
        ended = "terminated" if stop.signum in (signal.SIGTERM, signal.SIGHUP) else "interrupted"
        if interrupted:
            console.print(
                f"[yellow]{ended}[/] after step {step}; checkpoint {state_path}. "
                "Continue with the same command plus --resume."
            )
        elif result.stop_requested:
            console.print(
                f"[yellow]{ended}[/] after the last step ({step}): the training is "
                f"complete, {result.seconds:.1f} s; generator weights {model_path}"
            )
        else:
            console.print(
                f"done: {step} steps, {result.seconds:.1f} s; generator weights {model_path}"
            )
    return result


def _truncate_log(log_path: Path, step: int) -> None:
    """Drop log rows past ``step`` (written after the checkpoint being resumed)."""
    from gentlegrasp.io import atomic_write_text

    if not log_path.exists():
        return
    with log_path.open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    head, body = rows[0], rows[1:]
    keep = [r for r in body if r and r[2].isdigit() and int(r[2]) <= step]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(head)
    w.writerows(keep)
    atomic_write_text(log_path, buf.getvalue())
