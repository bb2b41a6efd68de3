"""``gentlegrasp train`` and ``gentlegrasp evaluate stiffness`` (heavy imports stay inside)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click

from gentlegrasp.errors import UserError

from ._config import PRESETS

DEFAULT_PRESET = "cpu"


def _user_errors(fn: Any) -> Any:
    import functools

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except UserError:
            raise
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
    if saved is not None:
        values = saved
    else:
        name = preset or (file_cfg.get("model") or {}).get("preset") or DEFAULT_PRESET
        if name not in PRESETS:
            raise UserError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
        values = {"model": {**PRESETS[name], "preset": name}}
    values = _deep_update(values, file_cfg)
    if preset is not None and saved is None:
        values["model"]["preset"] = preset
    values = _deep_update(values, {"model": model_opts, **train_opts})
    m = values["model"]
    if "size" in model_opts and "num_downs" not in model_opts and saved is None:
        # fit num_downs to an explicitly requested size (largest power of two dividing it)
        nd = int(m.get("num_downs", 8))
        fit = int(math.log2(m["size"] & -m["size"])) if m["size"] > 0 else nd
        if fit < nd:
            m["num_downs"] = fit
            click.echo(
                f"note: --size {m['size']} is not a multiple of 2**{nd}; using num_downs {fit}",
                err=True,
            )
    return validate_model(TrainConfig, values, where=where)


@click.command("train")
@click.option(
    "--data",
    "data",
    required=True,
    type=click.Path(path_type=Path),
    help="dataset folder (gentlegrasp.dataset/1)",
)
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path),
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
@click.option(
    "--epochs",
    type=click.IntRange(min=1),
    help="total epochs: half at lr, half decaying (sets n_epochs/n_epochs_decay)",
)
@click.option("--n-epochs", type=click.IntRange(min=0), help="epochs at the initial learning rate")
@click.option("--n-epochs-decay", type=click.IntRange(min=0), help="epochs of linear decay to 0")
@click.option(
    "--size",
    type=click.IntRange(min=32),
    help="square working resolution (multiple of 2**num_downs)",
)
@click.option("--batch-size", type=click.IntRange(min=1))
@click.option("--seed", type=int)
@click.option("--max-samples", type=click.IntRange(min=1), help="use only the first N samples")
@click.option("--ngf", type=click.IntRange(min=1))
@click.option("--ndf", type=click.IntRange(min=1))
@click.option("--num-downs", type=click.IntRange(min=5))
@click.option("--n-layers-D", "n_layers_D", type=click.IntRange(min=1))
@click.option("--norm", type=click.Choice(["batch", "instance", "none"]))
@click.option("--dropout/--no-dropout", "use_dropout", default=None)
@click.option("--gan-mode", type=click.Choice(["vanilla", "lsgan"]))
@click.option("--lambda-L1", "lambda_L1", type=float)
@click.option("--lr", type=float)
@click.option("--beta1", type=float)
@click.option("--depth-source", type=click.Choice(["auto", "noisy", "ideal"]))
@click.option("--augment/--no-augment", default=None, help="training augmentation [on]")
@click.option(
    "--save-every",
    "save_every_steps",
    type=click.IntRange(min=1),
    help="also checkpoint every N steps",
)
@click.option("--resume", is_flag=True, help="continue the run in --out from its last checkpoint")
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True
)
@click.option("--threads", type=click.IntRange(min=1), help="torch CPU threads")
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
    lr: float | None,
    beta1: float | None,
    depth_source: str | None,
    augment: bool | None,
    save_every_steps: int | None,
    resume: bool,
    device: str,
    threads: int | None,
    export_dtype: str,
    progress: bool,
) -> None:
    """Train pix2stiffness (pix2pix: U-Net G + 70x70 PatchGAN D, L_GAN + lambda_L1 * L1).

    Writes RUN/model.safetensors (generator, for `evaluate` and the estimator),
    RUN/checkpoints/last.safetensors (full state for --resume), RUN/loss_log.csv and
    RUN/samples/. Ctrl-C saves a checkpoint; run the same command with --resume to continue.
    Options given on the command line override the --config file, which overrides the preset.
    """
    from ._checkpoint import load_checkpoint
    from ._train import train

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
            lr=lr,
            beta1=beta1,
            depth_source=depth_source,
            save_every_steps=save_every_steps,
        ).items()
        if v is not None
    }
    if augment is not None:
        train_opts["augment"] = {"enabled": augment}
    saved = None
    state = out / "checkpoints" / "last.safetensors"
    if resume and state.exists():
        saved = load_checkpoint(state, kinds=("train_state",)).info["train"]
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
    result = train(
        data,
        out,
        cfg,
        resume=resume,
        device=device,
        threads=threads,
        progress=progress,
        export_dtype=export_dtype,
    )
    if result.interrupted:
        raise SystemExit(130)


@click.group("evaluate")
def evaluate_group() -> None:
    """Evaluate components against ground truth."""


@evaluate_group.command("stiffness")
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
    help="model .safetensors or run folder; repeat to compare (e.g. RGB vs depth) [shipped default]",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("out/evaluate_stiffness"),
    show_default=True,
)
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True
)
@click.option("--batch-size", type=click.IntRange(min=1), default=8, show_default=True)
@click.option("--max-samples", type=click.IntRange(min=1))
@click.option("--depth-source", type=click.Choice(["auto", "noisy", "ideal"]), help="[as trained]")
@click.option("--threads", type=click.IntRange(min=1), help="torch CPU threads")
@_user_errors
def evaluate_stiffness_cmd(
    data: Path,
    checkpoints: tuple[Path, ...],
    out: Path,
    device: str,
    batch_size: int,
    max_samples: int | None,
    depth_source: str | None,
    threads: int | None,
) -> None:
    """Table-1 metrics of a checkpoint: RMSE on 0-255, MSSIM over 100 regions, SSIM.

    RMSE is eq. 11, MSSIM eq. 12 (10x10 evenly divided regions, SSIM from each region's global
    statistics), SSIM the standard sliding-window one (Gaussian 11x11, sigma 1.5). Repeat
    --checkpoint to compare runs (e.g. RGB vs depth). Writes OUT/stiffness_metrics.json.
    """
    from rich.console import Console
    from rich.table import Table

    from gentlegrasp.io import atomic_write_text

    from ._estimator import DEFAULT_CHECKPOINT
    from ._evaluate import PAPER_TABLE1, evaluate_checkpoint

    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    paths = list(checkpoints) or [DEFAULT_CHECKPOINT]
    results = []
    for ck in paths:
        results.append(
            evaluate_checkpoint(
                data,
                ck,
                device=device,
                batch_size=batch_size,
                max_samples=max_samples,
                depth_source=depth_source,
                progress=True,
            )
        )
    table = Table(
        title=f"pix2stiffness on {data} ({results[0]['n']} images, split {results[0]['dataset_split']})"
    )
    for col in (
        "checkpoint",
        "input",
        "RMSE (0-255)",
        "MSSIM (N=100)",
        "SSIM (11x11 Gauss)",
        "RMSE items",
    ):
        table.add_column(col, justify="left" if col in ("checkpoint", "input") else "right")
    for r in results:
        m = r["metrics"]
        table.add_row(
            "/".join(Path(r["checkpoint"]).parts[-2:]),
            r["input"],
            f"{m['rmse']:.2f}",
            f"{m['mssim']:.4f}",
            f"{m['ssim']:.4f}",
            "-" if m["rmse_items"] is None else f"{m['rmse_items']:.2f}",
        )
    for name, v in PAPER_TABLE1.items():
        table.add_row(
            "[dim]paper Table 1[/]",
            f"[dim]{name}[/]",
            f"[dim]{v['rmse']:.2f}[/]",
            f"[dim]{v['mssim']:.4f}[/]",
            "",
            "",
        )
    console = Console()
    if not console.is_terminal:
        console = Console(width=120)  # logs and pipes: do not squeeze the table to 80 columns
    console.print(table)
    out.mkdir(parents=True, exist_ok=True)
    payload: Any = results[0] if len(results) == 1 else {"results": results}
    path = out / "stiffness_metrics.json"
    atomic_write_text(path, json.dumps(payload, indent=1) + "\n")
    click.echo(f"wrote {path}")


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
