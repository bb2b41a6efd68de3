"""``gentlegrasp train`` and ``gentlegrasp evaluate stiffness`` (heavy imports stay inside)."""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path
from typing import Any

import click

from gentlegrasp.errors import UserError
from gentlegrasp.io import is_temporary

from ._config import MAX_L1_ITEM_WEIGHT, MAX_LAMBDA_L1, MAX_LR, MAX_THREADS, PRESETS

DEFAULT_PRESET = "cpu"

#: What ``gentlegrasp train`` uses where neither the options nor a --config file say
#: otherwise (the reference's 200 epochs at batch 1 take hours on a CPU; this is 20 epochs at
#: batch 4: with the cpu preset about 18 ms/sample on 2 cores, so 1,000 scenes take ~6 min).
CLI_TRAIN_DEFAULTS: dict[str, Any] = {"n_epochs": 10, "n_epochs_decay": 10, "batch_size": 4}


def _number(
    kind: type,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
) -> Any:
    """A click callback parsing an int / finite float option; a bad value is a one-line
    :class:`UserError` (``--beta1: expected a finite number >= 0, got 'nan'``; with ``hi``:
    ``--threads: expected an integer 1-256, got '100000'``), exit status 2."""

    def callback(ctx: click.Context, param: click.Parameter, value: Any) -> Any:
        if value is None:
            return None
        name = param.opts[0] if param.opts else str(param.name)
        what = "an integer" if kind is int else "a finite number"
        if lo is not None and hi is not None and not lo_open:
            what += f" {lo:g}-{hi:g}"
        elif lo is not None:
            what += f" {'>' if lo_open else '>='} {lo:g}"
            if hi is not None:
                what += f" and <= {hi:g}"
        try:
            v = kind(value)
        except (TypeError, ValueError):
            raise UserError(f"{name}: expected {what}, got {value!r}") from None
        if kind is float and not math.isfinite(v):
            raise UserError(f"{name}: expected {what}, got {value!r}")
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            raise UserError(f"{name}: expected {what}, got {value!r}")
        return v

    return callback


def _int_opt(*decls: str, lo: int | None = None, hi: int | None = None, **kw: Any) -> Any:
    return click.option(*decls, type=str, metavar="N", callback=_number(int, lo=lo, hi=hi), **kw)


def _float_opt(
    *decls: str, lo: float | None = None, lo_open: bool = False, hi: float | None = None, **kw: Any
) -> Any:
    return click.option(
        *decls, type=str, metavar="X", callback=_number(float, lo=lo, lo_open=lo_open, hi=hi), **kw
    )


class _NonEmptyPath(click.Path):
    """click.Path refusing an empty value (``--out ""`` would otherwise mean this folder)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and not value.strip():
            self.fail("empty path", param, ctx)
        return super().convert(value, param, ctx)


def _user_errors(fn: Any) -> Any:
    import functools

    from pydantic import ValidationError

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except UserError:
            raise
        except ValidationError as e:  # an options model (e.g. the estimator's checkpoint)
            msgs = [str(err["msg"]).removeprefix("Value error, ") for err in e.errors()]
            raise UserError("; ".join(msgs)) from None
        except (ValueError, FileNotFoundError) as e:
            raise UserError(str(e)) from None

    return wrapper


def _load_config_file(path: Path) -> dict[str, Any]:
    from gentlegrasp.config import load_yaml

    data = load_yaml(path)  # YAML is a superset of JSON
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(
            f"{path}: expected a mapping of training options, got {type(data).__name__}"
        )
    for key, sub in (("model", None), ("augment", None), ("preprocess", "model")):
        holder = data if sub is None else data.get(sub)
        if isinstance(holder, dict) and key in holder and not isinstance(holder[key], dict):
            from gentlegrasp.validation import short_repr

            name = key if sub is None else f"{sub}.{key}"
            raise UserError(
                f"{path}: {name}: expected a mapping of options, got "
                f"{type(holder[key]).__name__} {short_repr(holder[key])}"
            )
    return data


def _deep_update(base: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in new.items():
        out[k] = (
            _deep_update(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out


def build_train_config(
    *,
    config_file: Path | None,
    preset: str | None,
    model_opts: dict[str, Any],
    train_opts: dict[str, Any],
    saved: dict[str, Any] | None = None,
) -> Any:
    """Layer: saved run config (resume) or preset defaults -> config file -> explicit options."""
    from gentlegrasp.config import validate_model

    from ._config import TrainConfig

    file_cfg = _load_config_file(config_file) if config_file else {}
    where = f"{config_file}: " if config_file else "train options: "
    file_preset = (file_cfg.get("model") or {}).get("preset")
    if file_preset is not None and not isinstance(file_preset, str):
        raise UserError(f"{config_file}: model.preset: expected a preset name, got {file_preset!r}")
    if preset is not None and file_preset is not None and file_preset != preset:
        raise UserError(
            f"--preset {preset} conflicts with {config_file}: model.preset {file_preset!r}; "
            "give the preset in one place"
        )
    if saved is not None:
        values = saved
    else:
        name = preset or file_preset or DEFAULT_PRESET
        if name not in PRESETS:
            raise UserError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
        values = {"model": {**PRESETS[name], "preset": name}, **CLI_TRAIN_DEFAULTS}
    values = _deep_update(values, file_cfg)
    if preset is not None and saved is None:
        values["model"]["preset"] = preset
    values = _deep_update(values, {"model": model_opts, **train_opts})
    m = values["model"]
    if "size" in model_opts and "num_downs" not in model_opts and saved is None:
        # fit num_downs to an explicitly requested size (largest power of two dividing it)
        nd = int(m.get("num_downs", 8))
        fit = int(math.log2(m["size"] & -m["size"])) if m["size"] > 0 else nd
        if fit < 5:
            lo = m["size"] // 32 * 32
            raise UserError(
                f"--size {m['size']}: must be a multiple of 2**5 = 32 (the U-Net has at least "
                f"5 levels), e.g. {max(lo, 32)} or {lo + 32}"
            )
        if fit < nd:
            m["num_downs"] = fit
            click.echo(
                f"note: --size {m['size']} is not a multiple of 2**{nd}; using num_downs {fit}",
                err=True,
            )
    return validate_model(TrainConfig, values, where=where)


#: What ``gentlegrasp train`` writes into a run folder (anything else there is foreign).
RUN_ENTRIES = frozenset(
    {
        "config.json",
        "loss_log.csv",
        "loss.png",
        "index.html",
        "samples",
        "checkpoints",
        "model.safetensors",
        "model.json",
        "tensorboard",
    }
)


def _is_main_rank() -> bool:
    """Whether this process writes the run folder (and prints the notes): the one process, or
    rank 0 of a torchrun job (:func:`._launch.writes_run_folder`)."""
    from ._launch import writes_run_folder

    return writes_run_folder()


def _no_cuda_possible() -> bool:
    """True where no CUDA (or ROCm) device can exist: Linux without a GPU driver's device
    nodes, or macOS; checked without importing torch."""
    import glob
    import sys

    if sys.platform == "darwin":
        return True
    if not sys.platform.startswith("linux"):
        return False
    return not (glob.glob("/dev/nvidia*") or Path("/dev/kfd").exists())


def _check_data_arg(data: Path) -> None:
    if data.is_dir():
        return
    if data.exists() or data.is_symlink():
        what = "a broken symbolic link" if not data.exists() else "a file"
        raise UserError(
            f"--data {data}: is {what}, not a dataset folder; give the folder that "
            "`gentlegrasp generate --out FOLDER` made (it holds dataset.json and samples/)"
        )
    raise UserError(
        f"--data {data}: dataset folder not found; make one with "
        f"`gentlegrasp generate --backend pybullet --scenes 1000 --out {data}`"
    )


def _check_out_apart_from_data(out: Path, data: Path) -> None:
    """``--out`` inside ``--data`` or ``--data`` inside ``--out`` (links resolved) is refused:
    a run folder in the dataset reads as a sample of it (the next ``train --data`` failed on
    ``samples/run/stiffness.png: missing``, ``generate`` refused the folder), and a dataset in
    the run folder is foreign to the run. ``--out`` the dataset itself is
    :func:`_check_train_out`'s (it holds dataset.json)."""
    from gentlegrasp.io import _inside, _realpath

    o, d = _realpath(out, "--out"), _realpath(data, "--data")
    if o == d:
        return
    if _inside(o, d):
        raise UserError(
            f"--out {out}: lies inside the dataset --data {data}; the run folder would be read "
            "as a sample of the dataset: choose an --out outside it"
        )
    if _inside(d, o):
        raise UserError(
            f"--data {data}: lies inside --out {out}, the run folder training writes into: "
            "choose an --out that does not hold the dataset"
        )
    for folder in _linked_sample_folders(Path(d) / "samples"):
        f = Path(folder)
        # only a dataset's samples folder is read as samples: one of plain folders (scans kept
        # in $HOME) is not damaged by a run folder in it (review 13)
        if f.name != "samples" or not (f.parent / "dataset.json").is_file():
            continue
        if not _inside(folder, d) and _inside(o, folder):
            ds = f.parent
            raise UserError(
                f"--out {out}: lies inside {folder}, the samples folder of the dataset {ds} "
                f"that --data {data} links its samples to; the run folder would be read as a "
                f"sample of {ds}: choose an --out outside it"
            )


def _linked_sample_folders(samples: Path) -> set[str]:
    """The folders (absolute, links resolved) that hold the samples of the ``samples`` folder
    of a dataset whose samples are symbolic links (``data/train_mixed``: ``samples/mj_000000 ->
    data/train_mj/samples/000000``), and ``samples`` itself resolved. One ``readlink`` and one
    ``lstat`` per link, one ``realpath`` per distinct target folder (3,200 links: ms)."""
    try:
        found = {os.path.realpath(samples)}
        with os.scandir(samples) as it:
            links = [e.path for e in it if e.is_symlink() and not e.name.startswith(".")]
    except OSError:  # no samples folder: the dataset check says so
        return set()
    resolved: dict[str, str] = {}  # a target's folder -> that folder resolved
    for link in links:
        try:
            target = os.path.join(os.path.dirname(link), os.readlink(link))
        except OSError:
            continue
        parent, name = os.path.split(target.rstrip(os.sep) or os.sep)
        if name in ("", ".", ".."):  # not NAME at the end: resolved as a whole
            sample = os.path.realpath(target)
        else:
            if parent not in resolved:  # `..` after a link is the link target's parent
                resolved[parent] = os.path.realpath(parent)
            sample = os.path.join(resolved[parent], name)
            if os.path.islink(sample):  # a link to a link: resolved all the way
                sample = os.path.realpath(sample)
        found.add(os.path.dirname(sample))
    return found


def _check_train_out(out: Path, *, resume: bool) -> Path | None:
    """Refuse an --out that training would damage; returns the checkpoint to resume from
    (``--resume`` on a run that has one), else None (a new run). Imports no torch.

    A new, empty, or never-checkpointed run folder starts a new run; a folder with anything
    but a run's files, a run without ``--resume``, or a finished run without its
    ``checkpoints/last.safetensors`` is refused: an existing run is never overwritten."""
    from gentlegrasp.pipeline import check_out_dir

    check_out_dir(out)  # a file, a broken link or an unwritable folder
    if not out.exists():
        return None
    try:
        entries = {p.name for p in out.iterdir() if not is_temporary(p.name)}
    except OSError as e:
        raise UserError(f"--out {out}: cannot list the folder ({e.strerror or e})") from None
    if not entries:
        return None
    if "dataset.json" in entries:
        raise UserError(
            f"--out {out}: holds a dataset (dataset.json), not a training run; training "
            "writes its run into a new or empty folder of its own: choose another --out"
        )
    foreign = sorted(entries - RUN_ENTRIES)
    if foreign or not entries & {"config.json", "model.safetensors", "checkpoints"}:
        shown = ", ".join((foreign or sorted(entries))[:5])
        more = len(foreign or entries) - 5
        raise UserError(
            f"--out {out}: not empty and not a training run (holds {shown}"
            f"{f' and {more} more' if more > 0 else ''}); choose a new or empty folder"
        )
    state = out / "checkpoints" / "last.safetensors"
    if state.is_file():
        if not resume:
            raise UserError(
                f"--out {out}: already holds a training run ({state}); pass --resume to "
                "continue it, or choose a new --out"
            )
        return state
    if (out / "model.safetensors").exists():
        raise UserError(
            f"--out {out}: holds a trained model ({out / 'model.safetensors'}) but no "
            f"{state} to {'resume from' if resume else 'continue from'}; an existing run is "
            "never overwritten: choose a new --out"
        )
    if _is_main_rank():
        click.echo(
            f"note: {out} holds a run that stopped before its first checkpoint; starting it again",
            err=True,
        )
    return None


def _read_train_state(state: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(train config, state)`` from a training checkpoint's header (no torch, no tensors)."""
    from ._config import saved_train_state
    from ._estimator import read_checkpoint_header

    try:
        _, meta = read_checkpoint_header(state)
        if meta.get("kind") != "train_state":
            raise ValueError(f"{state}: checkpoint kind {meta.get('kind')!r}, expected train_state")
        return saved_train_state(json.loads(meta["info"]), state)  # parsed and checked
    except ValueError as e:
        raise UserError(str(e)) from None


def _check_resume(
    state: Path, saved: Any, st: dict[str, Any], cfg: Any, ds: Any, out: Path
) -> None:
    """What :func:`train` would refuse on resume, checked before torch is imported."""
    from ._config import checked_train_config, config_differences

    try:
        saved_cfg = checked_train_config(saved, state)
    except ValueError as e:
        raise UserError(str(e)) from None
    diffs = config_differences(saved_cfg, cfg)
    if diffs:
        raise UserError(
            f"{state}: cannot resume with a different configuration: " + "; ".join(diffs)
        )
    if st["n_samples"] != len(ds):
        raise UserError(
            f"{state}: the run was trained on {st['n_samples']} samples, {ds.root} gives "
            f"{len(ds)}; resume on the same data"
        )
    saved_fp = st.get("data_fingerprint")
    fp = ds.fingerprint()
    if saved_fp is not None and saved_fp != fp:
        raise UserError(
            f"{state}: the run was trained on other data ({st.get('data')}, fingerprint "
            f"{str(saved_fp)[:12]}), {ds.root} has fingerprint {fp[:12]} (dataset.json or "
            "sample files differ); resume on the same data"
        )
    done, total = int(st["epoch"]), cfg.total_epochs
    if done >= total and (out / "model.safetensors").exists():
        raise UserError(
            f"--out {out}: the run is already trained for {done} epochs"
            f"{'' if done == total else f', more than the {total} asked for'}; to train "
            f"further pass --resume with --epochs above {done} (or --n-epochs / "
            "--n-epochs-decay), or choose a new --out"
        )


@click.command("train")
@click.option(
    "--data",
    "data",
    required=True,
    type=_NonEmptyPath(path_type=Path),
    help="dataset folder (gentlegrasp.dataset/1)",
)
@click.option(
    "--out",
    "out",
    required=True,
    type=_NonEmptyPath(path_type=Path),
    help="run folder to create or resume",
)
@click.option(
    "--input", "input_", type=click.Choice(["depth", "rgb", "rgbd"]), help="input modality [depth]"
)
@click.option(
    "--preset", type=click.Choice(sorted(PRESETS)), help=f"model preset [{DEFAULT_PRESET}]"
)
@click.option(
    "--config",
    "config_file",
    type=click.Path(path_type=Path),
    help="YAML/JSON file of TrainConfig options",
)
@_int_opt(
    "--epochs",
    lo=1,
    help="total epochs: half at lr, half decaying (sets n_epochs/n_epochs_decay) [20]",
)
@_int_opt("--n-epochs", lo=0, help="epochs at the initial learning rate")
@_int_opt("--n-epochs-decay", lo=0, help="epochs of linear decay to 0")
@_int_opt("--size", lo=32, help="square working resolution (multiple of 2**num_downs)")
@_int_opt("--batch-size", lo=1, help="[4]")
@_int_opt("--seed", lo=0, help="random seed [0]")
@_int_opt("--max-samples", lo=1, help="use only the first N samples")
@_int_opt("--ngf", lo=1)
@_int_opt("--ndf", lo=1)
@_int_opt("--num-downs", lo=5)
@_int_opt("--n-layers-D", "n_layers_D", lo=1)
@click.option("--norm", type=click.Choice(["batch", "instance", "none"]))
@click.option("--dropout/--no-dropout", "use_dropout", default=None)
@click.option("--gan-mode", type=click.Choice(["vanilla", "lsgan"]))
@_float_opt(
    "--lambda-L1", "lambda_L1", lo=0, hi=MAX_LAMBDA_L1, help="weight of the L1 term, 0-1e4 [100]"
)
@_float_opt(
    "--l1-item-weight",
    "l1_item_weight",
    lo=1,
    hi=MAX_L1_ITEM_WEIGHT,
    help="factor on the L1 of ground-truth item pixels, 1-1000 (the background keeps weight 1) [1]",
)
@_float_opt("--lr", lo=0, lo_open=True, hi=MAX_LR, help="Adam learning rate, at most 1 [2e-4]")
@_float_opt("--beta1", lo=0, help="Adam beta1, below 1 [0.5]")
@click.option("--depth-source", type=click.Choice(["auto", "noisy", "ideal"]))
@click.option("--augment/--no-augment", default=None, help="training augmentation [on]")
@_int_opt("--save-every", "save_every_steps", lo=1, help="also checkpoint every N steps")
@click.option("--resume", is_flag=True, help="continue the run in --out from its last checkpoint")
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True
)
@_int_opt("--threads", lo=1, hi=MAX_THREADS, help=f"torch CPU threads, 1-{MAX_THREADS}")
@click.option(
    "--amp",
    type=click.Choice(["auto", "off", "bf16", "fp16"]),
    default="auto",
    show_default=True,
    help="mixed precision on CUDA: auto = bf16 where the GPU has it, else fp16 with a "
    "GradScaler; the CPU always trains in float32",
)
@click.option(
    "--channels-last/--no-channels-last",
    "channels_last",
    default=None,
    help="NHWC layout of networks and inputs (CUDA only) [on with mixed precision]",
)
@click.option(
    "--ddp",
    is_flag=True,
    help="data-parallel over the processes of `torchrun --nproc_per_node N -m gentlegrasp "
    "train ...` (on by itself under torchrun); --batch-size is the global batch",
)
@click.option(
    "--export-dtype",
    type=click.Choice(["float32", "float16"]),
    default="float32",
    show_default=True,
    help="dtype of model.safetensors",
)
@click.option("--progress/--no-progress", default=True, show_default=True)
@_user_errors
def train_cmd(
    data: Path,
    out: Path,
    input_: str | None,
    preset: str | None,
    config_file: Path | None,
    epochs: int | None,
    n_epochs: int | None,
    n_epochs_decay: int | None,
    size: int | None,
    batch_size: int | None,
    seed: int | None,
    max_samples: int | None,
    ngf: int | None,
    ndf: int | None,
    num_downs: int | None,
    n_layers_D: int | None,
    norm: str | None,
    use_dropout: bool | None,
    gan_mode: str | None,
    lambda_L1: float | None,
    l1_item_weight: float | None,
    lr: float | None,
    beta1: float | None,
    depth_source: str | None,
    augment: bool | None,
    save_every_steps: int | None,
    resume: bool,
    device: str,
    threads: int | None,
    amp: str,
    channels_last: bool | None,
    ddp: bool,
    export_dtype: str,
    progress: bool,
) -> None:
    """Train pix2stiffness (pix2pix: U-Net G + 70x70 PatchGAN D, L_GAN + lambda_L1 * L1).

    Writes RUN/model.safetensors (generator, for `evaluate` and the estimator),
    RUN/checkpoints/last.safetensors (full state for --resume), RUN/loss_log.csv, the loss
    curves RUN/loss.png, per-epoch sample sheets RUN/samples/ and RUN/index.html showing both. Ctrl-C saves a checkpoint; run the same command with --resume to continue.
    Options given on the command line override the --config file, which overrides the preset.
    Without either, 20 epochs (10 at lr, 10 decaying) at batch 4; the plan and an estimate of
    the time are printed once the first steps are timed.
    """
    model_opts = {
        k: v
        for k, v in dict(
            input=input_,
            size=size,
            ngf=ngf,
            ndf=ndf,
            num_downs=num_downs,
            n_layers_D=n_layers_D,
            norm=norm,
            use_dropout=use_dropout,
        ).items()
        if v is not None
    }
    if epochs is not None:
        if n_epochs is not None or n_epochs_decay is not None:
            raise UserError(
                "--epochs sets n_epochs and n_epochs_decay; give either --epochs or those two"
            )
        n_epochs, n_epochs_decay = math.ceil(epochs / 2), epochs - math.ceil(epochs / 2)
    train_opts: dict[str, Any] = {
        k: v
        for k, v in dict(
            n_epochs=n_epochs,
            n_epochs_decay=n_epochs_decay,
            batch_size=batch_size,
            seed=seed,
            max_samples=max_samples,
            gan_mode=gan_mode,
            lambda_L1=lambda_L1,
            l1_item_weight=l1_item_weight,
            lr=lr,
            beta1=beta1,
            depth_source=depth_source,
            save_every_steps=save_every_steps,
        ).items()
        if v is not None
    }
    if augment is not None:
        train_opts["augment"] = {"enabled": augment}
    _check_data_arg(data)
    _check_out_apart_from_data(out, data)
    if device == "cuda" and _no_cuda_possible():
        raise UserError(
            "--device cuda: this machine has no NVIDIA/AMD GPU driver (no /dev/nvidia*, "
            "/dev/kfd); use --device auto or cpu"
        )
    # a second command on this --out (another train, a --resume of a run still training) is
    # refused before anything is read or written; rank 0 holds it until the run ends. SIGTERM /
    # SIGHUP before training starts end the command as elsewhere (lock released, exit 143 / 129);
    # once it trains they save a checkpoint as Ctrl-C does (_train._StopFlag)
    from gentlegrasp.io import _terminate_raises

    from ._launch import run_folder_lock

    with _terminate_raises(), run_folder_lock(out):
        state = _check_train_out(out, resume=resume)  # the run state to resume, or None
        saved = saved_st = None
        if state is not None:
            saved, saved_st = _read_train_state(state)
            if preset is not None and preset != saved["model"].get("preset"):
                raise UserError(
                    f"{state}: the run used preset {saved['model'].get('preset')!r}, not {preset!r}"
                )
        cfg = build_train_config(
            config_file=config_file,
            preset=preset,
            model_opts=model_opts,
            train_opts=train_opts,
            saved=saved,
        )
        from ._data import StiffnessDataset  # no torch: bad data is reported in about a second

        ds = StiffnessDataset(
            data, cfg.model, depth_source=cfg.depth_source, max_samples=cfg.max_samples, cache=False
        )
        ds.check_files()  # headers of every used PNG: a bad file fails before the run starts
        note = ds.missing_note()
        if note is not None and _is_main_rank():
            click.echo(f"note: {note}", err=True)
        if state is not None:
            _check_resume(state, saved, saved_st, cfg, ds, out)
        elif cfg.init_generator is not None:
            from ._estimator import check_checkpoint_header  # no torch: a bad path fails fast

            try:
                check_checkpoint_header(cfg.init_generator)
            except ValueError as e:
                raise UserError(f"init_generator: {e}") from None
        from ._train import train  # imports torch (seconds)

        try:
            result = train(
                data,
                out,
                cfg,
                resume=resume,
                device=device,
                threads=threads,
                progress=progress,
                export_dtype=export_dtype,
                ddp=True if ddp else None,
                amp=amp,
                channels_last=channels_last,
            )
        except OSError as exc:  # a checkpoint, the log or the model: a disk error, one line
            err = _train_write_failure(exc, out)
            if err is None:
                raise
            raise err from None
    if result.interrupted or result.stop_requested:  # also a request in the last step
        # 128 + the signal, as every command ends (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP): a
        # supervisor (systemd, Kubernetes, a batch queue) reads 143 as "stopped as asked"
        raise SystemExit(128 + (result.stop_signal or signal.SIGINT))


def _train_write_failure(exc: OSError, out: Path) -> UserError | None:
    """The one line of a write in the run folder ``out`` that failed (disk full, a folder
    turned read-only, a file in the way), saying what is kept and how to go on; None when
    ``exc`` is not about ``out`` (a dataset file that cannot be read)."""
    from gentlegrasp.io import write_failure

    if (out / "checkpoints" / "last.safetensors").is_file():
        kept, rerun = (
            "the last checkpoint is kept",
            "run the same command with --resume to continue",
        )
    else:
        kept, rerun = "no checkpoint was saved yet", "run the same command again"
    return write_failure(exc, out, kept=kept, rerun=rerun)


def _check_folder(path: Path) -> None:
    """A dataset folder's ``dataset.json`` (a file or a missing folder said in words)."""
    from ._data import read_dataset_meta

    if path.exists() and not path.is_dir():
        raise ValueError("is a file, not a dataset folder (one made by `gentlegrasp generate`)")
    if not path.is_dir():
        raise ValueError("dataset folder not found")
    read_dataset_meta(path)


def _check_option_value(option: str, value: Path, check: Any) -> Any:
    """``check(value)``; its ``ValueError`` as a one-line :class:`UserError` naming ``option``
    and ``value`` (``--checkpoint nowhere: checkpoint not found; expected ...``)."""
    try:
        return check(value)
    except ValueError as e:
        msg = str(e).removeprefix(f"{value}: ")
        raise UserError(f"{option} {value}: {msg}") from None


#: what ``evaluate stiffness`` writes into --out
METRICS_FILE = "stiffness_metrics.json"
#: ... and the same table as Markdown beside it
METRICS_MARKDOWN = "stiffness_metrics.md"


def _check_metrics_out(out: Path, data: Path, *, changed: bool = False) -> None:
    """``evaluate stiffness --out`` must be new, empty or an earlier output of the command
    (its ``stiffness_metrics.json`` alone), and not inside ``--data``: written into a dataset,
    the file made ``generate`` refuse that folder ("holds foreign files"). ``changed``: the
    check again before writing (the command holds the folder's lock, but a command that takes
    none may have written into it meanwhile)."""
    o, d = out.resolve(), data.resolve()
    if o == d or d in o.parents:
        raise UserError(
            f"--out {out}: inside the dataset --data {data}; the metrics would become a foreign "
            "file of the dataset; choose another --out"
        )
    if not out.is_dir():
        return
    foreign = sorted(
        p.name
        for p in out.iterdir()
        if p.name not in (METRICS_FILE, METRICS_MARKDOWN) and not is_temporary(p.name)
    )
    if foreign:
        what = (
            f"--out {out}: folder is not empty and is not an `evaluate stiffness` output "
            f"({', '.join(foreign[:5])}{', ...' if len(foreign) > 5 else ''})"
        )
        raise UserError(
            f"{what}: the files turned up while the command worked; nothing written (the table "
            "above is the result)"
            if changed
            else f"{what}; choose a new or empty folder, or one holding only {METRICS_FILE} "
            f"and {METRICS_MARKDOWN}"
        )


@click.group("evaluate")
def evaluate_group() -> None:
    """Evaluate components against ground truth."""


@click.command("stiffness")
@click.option(
    "--data",
    required=True,
    type=click.Path(path_type=Path),
    help="dataset folder (e.g. the unknown split)",
)
@click.option(
    "--checkpoint",
    "checkpoints",
    multiple=True,
    type=click.Path(path_type=Path),
    help="model .safetensors or run folder; repeat to compare (e.g. RGB vs depth) [the shipped "
    "default, unless --estimator is given]",
)
@click.option(
    "--estimator",
    "estimators",
    multiple=True,
    help="Repeatable: a registered stiffness estimator NAME (a third party's too, e.g. "
    "pix2stiffness, constant, ground_truth), a YAML file holding {type: NAME, ...options} (not "
    "inline YAML), or LABEL=either, as `evaluate grasps --estimator` takes them; each gets every "
    "sample as the Frame the pipeline gives it (the --depth-source depth, inpainted).",
)
@click.option(
    "--train-data",
    type=click.Path(path_type=Path),
    help="training dataset folder: its median item stiffness is the constant baseline "
    "[the median recorded in the checkpoint]",
)
@click.option(
    "--out",
    type=_NonEmptyPath(path_type=Path),
    default=Path("out/evaluate_stiffness"),
    show_default=True,
)
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True
)
@_int_opt("--batch-size", lo=1, default="8", show_default=True)
@_int_opt("--max-samples", lo=1)
@click.option(
    "--depth-source",
    type=click.Choice(["auto", "noisy", "ideal"]),
    help="for every row [checkpoints: the depth they were trained on; estimators: auto = "
    "depth_noisy.png if there, the sensor's depth in the pipeline]",
)
@_int_opt("--threads", lo=1, hi=MAX_THREADS, help=f"torch CPU threads, 1-{MAX_THREADS}")
@_user_errors
def evaluate_stiffness_cmd(
    data: Path,
    checkpoints: tuple[Path, ...],
    estimators: tuple[str, ...],
    train_data: Path | None,
    out: Path,
    device: str,
    batch_size: int,
    max_samples: int | None,
    depth_source: str | None,
    threads: int | None,
) -> None:
    """Table-1 metrics of checkpoints or any stiffness estimators, item-pixel metrics and
    baselines on the same data, in one table.

    RMSE is eq. 11, MSSIM eq. 12 (10x10 evenly divided regions, SSIM from each region's global
    statistics), SSIM the standard sliding-window one (Gaussian 11x11, sigma 1.5). "items"
    columns use only ground-truth item pixels (stiffness > 0): RMSE over them and the SSIM map
    averaged over them. Baseline rows: all zeros,
    and the training set's median item stiffness painted on the true item mask (from
    --train-data, else from the checkpoint's metadata). Repeat --checkpoint to compare runs.

    --estimator scores any registered estimator, a plugin's too: each sample becomes the Frame
    a simulated sensor gives the pipeline (rgb, the depth of --depth-source with NaN where
    missing, intrinsics and pose from meta.json / dataset.json; segmentation and ground-truth
    stiffness only for an oracle, whose factory says needs_ground_truth = True, labelled
    "(oracle)"), inpainted as the pipeline does, and estimate() is called on it. --device and
    --batch-size apply to --checkpoint; an estimator takes its own options (a YAML file).

    A --checkpoint row reads the depth its model was trained on, an --estimator row the
    --depth-source depth (by default the noisy one, which the pipeline's sensor gives). So a
    file p2s.yaml holding {type: pix2stiffness, checkpoint: RUN} scores what --checkpoint RUN
    scores only when both read the depth RUN was trained on: the default is the noisy one; for
    a model trained on the ideal depth give --depth-source ideal. Equal to the last bit with
    --batch-size 1 on the CPU, else up to float rounding. Every value has a bootstrap 95 %
    interval over the images (2000 resamples, the same for every column). Writes
    OUT/stiffness_metrics.json and the table as OUT/stiffness_metrics.md.
    """
    from gentlegrasp.io import _terminate_raises, out_lock
    from gentlegrasp.pipeline import check_out_dir

    from ._evaluate import check_data_folder

    check_data_folder(data)  # missing: says how to make it (`generate --split unknown`)
    check_out_dir(out)  # before the (minutes-long) evaluation
    # the lock the other commands take on OUT: a second command writing it now is refused.
    # SIGTERM / SIGHUP end the command as elsewhere (`terminated`, 143 / 129, the lock removed)
    with _terminate_raises(), out_lock(out, "--out"):
        _check_metrics_out(out, data)
        _evaluate_stiffness(data, checkpoints, estimators, train_data, out, device, batch_size,
                            max_samples, depth_source, threads)  # fmt: skip


def _evaluate_stiffness(
    data: Path,
    checkpoints: tuple[Path, ...],
    estimators: tuple[str, ...],
    train_data: Path | None,
    out: Path,
    device: str,
    batch_size: int,
    max_samples: int | None,
    depth_source: str | None,
    threads: int | None,
) -> None:
    """:func:`evaluate_stiffness_cmd` under its lock on ``out``."""
    from rich.console import Console
    from rich.table import Table

    from gentlegrasp.io import atomic_write_text, write_failure
    from gentlegrasp.truth import oracle_label
    from gentlegrasp.types import json_problem

    from ._config import ModelConfig, checked_model_config
    from ._estimator import DEFAULT_CHECKPOINT, MAX_BATCH_SIZE, read_checkpoint_header
    from ._evaluate import (
        METRIC_COLUMNS,
        PAPER_TABLE1,
        check_sample_files,
        evaluate_baselines,
        evaluate_checkpoint,
        evaluate_estimator,
        item_median_from_data,
        metric_cells,
        trained_depth_source,
    )

    if batch_size > MAX_BATCH_SIZE:  # the estimator's limit, named here with its option
        raise UserError(f"--batch-size: expected 1-{MAX_BATCH_SIZE}, got {batch_size}")
    from gentlegrasp.evaluation import check_labels, parse_stage
    from gentlegrasp.plugins import get_registry

    reg = get_registry()  # every --estimator resolved and validated before anything runs
    stages = [parse_stage(v, "stiffness_estimators", reg, option="--estimator") for v in estimators]
    check_labels("--estimator", stages)
    paths = list(checkpoints) or ([] if stages else [DEFAULT_CHECKPOINT])
    infos = []
    for ck in paths:  # every header before the first row runs (no torch; the tensors: on load)
        meta = _check_option_value("--checkpoint", ck, read_checkpoint_header)[1]
        infos.append(json.loads(meta["info"]))  # parsed and checked by the header's reader
    median, source = None, None
    if train_data is not None:  # its dataset.json, samples and median before any row runs
        _check_option_value("--train-data", train_data, _check_folder)
        median = _check_option_value("--train-data", train_data, item_median_from_data)
        source = f"median of --train-data {train_data}"
    # every row's sample files from their headers, as `train` does, before torch is imported
    for info in infos:
        src = trained_depth_source(info, depth_source)
        cfg = checked_model_config(info, "")
        check_sample_files(data, cfg, depth_source=src, max_samples=max_samples)
    if stages:
        src = depth_source or "auto"
        check_sample_files(
            data, ModelConfig(), depth_source=src, max_samples=max_samples, reads="frame"
        )
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    results = [
        evaluate_checkpoint(
            data,
            ck,
            device=device,
            batch_size=batch_size,
            max_samples=max_samples,
            depth_source=depth_source,
            progress=True,
        )
        for ck in paths
    ] + [
        evaluate_estimator(
            data,
            st,
            registry=reg,
            max_samples=max_samples,
            depth_source=depth_source,
            progress=True,
        )
        for st in stages
    ]
    if train_data is None:
        for r in results:
            if r["item_median"] is not None:
                median = r["item_median"]
                source = f"median recorded in {Path(r['checkpoint']).name}"
                break
    baselines = evaluate_baselines(data, item_median=median, max_samples=max_samples)

    title = (
        f"stiffness on {data} ({results[0]['n']} images, split "
        f"{results[0]['dataset_split']}); items = ground-truth pixels with s > 0"
    )
    first = "checkpoint / estimator / baseline" if stages else "checkpoint / baseline"
    head = [first, "input", *(f"{name} [95% CI]" for name, *_ in METRIC_COLUMNS)]
    rows: list[tuple[str, str, list[str], str]] = []  # (name, input, cells, rich style)
    for r in results:
        name = (
            oracle_label(r["estimator"], r["stage"]["oracle"])
            if r["kind"] == "estimator"
            else "/".join(Path(r["checkpoint"]).parts[-2:])
        )
        rows.append((name, r["input"], metric_cells(r["metrics"]), ""))
    for b in baselines:
        name = "baseline: all zeros"
        if b["baseline"] == "median_on_items":
            name = f"baseline: {b['value']:.3f} on true items"
        rows.append((name, "-", metric_cells(b["metrics"]), "cyan"))
    for name, v in PAPER_TABLE1.items():
        rows.append(("paper Table 1", name, metric_cells(v), "dim"))
    table = Table(title=title)
    for col in head:
        table.add_column(col, justify="left" if col in (first, "input") else "right")
    for name, inp, cells, style in rows:
        if style == "dim":
            name, inp = f"[dim]{name}[/]", f"[dim]{inp}[/]"
        if style:
            cells = [f"[{style}]{c}[/]" if c else c for c in cells]
        table.add_row(name, inp, *cells)
    console = Console()
    if not console.is_terminal:
        console = Console(width=190)  # logs and pipes: do not squeeze the table to 80 columns
    console.print(table)
    if median is None:
        why = "the checkpoint predates recording it" if paths else "no checkpoint records it"
        baseline_note = (
            f"note: no training-set median item stiffness ({why}); "
            "pass --train-data TRAIN_SPLIT for the constant-on-items baseline"
        )
    else:
        baseline_note = f"constant baseline {median:.3f} = {source}"
    click.echo(baseline_note)
    _check_metrics_out(out, data, changed=True)  # files of a command that takes no lock
    payload = {
        "results": results,
        "baselines": baselines,
        "item_median": {"value": median, "source": source},
    }
    path = out / METRICS_FILE
    problem = json_problem(payload, METRICS_FILE)  # strict JSON: no bare NaN in the file
    if problem is not None:
        raise UserError(f"{path}: not written: {problem} (the table above is the result)")
    oracles = any(r["kind"] == "estimator" and r["stage"]["oracle"] for r in results)
    md = _metrics_markdown(title, head, rows, oracles=oracles, note=baseline_note)
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(payload, indent=1, allow_nan=False) + "\n")
        atomic_write_text(out / METRICS_MARKDOWN, md)
    except OSError as exc:  # a disk error: one line; the table above holds the numbers
        err = write_failure(exc, out, kept="the table above is the result")
        if err is None:
            raise
        raise err from None
    click.echo(f"wrote {path} and {out / METRICS_MARKDOWN}")


def _metrics_markdown(
    title: str,
    head: list[str],
    rows: list[tuple[str, str, list[str], str]],
    *,
    oracles: bool,
    note: str,
) -> str:
    """``stiffness_metrics.md``: the terminal's table as Markdown (as `evaluate grasps` writes
    summary.md beside summary.json)."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    out = ["# gentlegrasp evaluate stiffness", "", f"{title}.", ""]
    out.append(
        "Values with bootstrap 95 % intervals over the images (scenes: 2000 resamples, seed 0, "
        "the same for every column); RMSE (eq. 11) on 0-255 and MSSIM (eq. 12) / SSIM means "
        "over the images, RMSE items over all item pixels, MSSIM items the SSIM map over the "
        "item pixels. No interval: fewer than 2 images (with item pixels); the paper's rows "
        "have none. stiffness_metrics.json holds every value and the definitions."
    )
    out += ["", line(head), "|" + "---|" * len(head)]
    out += [line([name, inp, *cells]) for name, inp, cells, _ in rows]
    if oracles:
        out += ["", "(oracle): the stage was handed the simulator's ground truth."]
    return "\n".join([*out, "", note, ""])


evaluate_group.add_command(evaluate_stiffness_cmd)


def register(cli: click.Group) -> None:
    """Add ``train`` to the root group and ``stiffness`` to the core's ``evaluate`` group (a
    root group without one, e.g. a bare group in a test, gets a new ``evaluate`` group)."""
    if "train" not in cli.commands:
        cli.add_command(train_cmd)
    group = cli.commands.get("evaluate")
    if group is None:
        group = click.Group("evaluate", help=evaluate_group.help)
        cli.add_command(group)
    if not isinstance(group, click.Group):
        raise click.ClickException("`evaluate` already exists and is not a command group")
    group.add_command(evaluate_stiffness_cmd)
