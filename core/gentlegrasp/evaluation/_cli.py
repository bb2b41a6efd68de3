"""The ``evaluate`` command group of the core and its ``grasps`` command."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from .._ray import ray_option
from ..errors import UserError, a_or_an, joined

__all__ = ["MAX_CAP", "build_args", "evaluate_group", "grasps_cmd"]

#: The most attempts of one clutter episode (``--cap``): 10 x the 20 items a bin holds at most.
#: Every attempt captures and estimates, even a ``no_grasp`` one, so 10^8 ran for ever.
MAX_CAP = 200


@click.group("evaluate")
def evaluate_group() -> None:
    """Evaluate grasps (`evaluate grasps`) and, from plugins, stiffness estimators (the
    pix2pix plugin's `evaluate stiffness`: checkpoints or any registered estimator)."""


def build_args(
    *,
    backend: str,
    scorers: tuple[str, ...] | list[str],
    estimators: tuple[str, ...] | list[str],
    mode: str = "single",
    scenes: int = 7,
    seed: int = 0,
    split: str | None = "unknown",
    items: tuple[str, ...] | list[str] = (),
    num_items: int = 8,
    cap: int | None = None,
    contact_source: str | None = None,
    size: int = 256,
    force: float = 62.5,
    inpaint_iterations: int = 100,
    registry=None,
):
    """Validate the command's values and resolve every stage (nothing runs, nothing is written).

    Raises :class:`~gentlegrasp.errors.UserError` (or ``ConfigError``) naming the option; prints
    the warnings of :func:`~gentlegrasp.evaluation._stages.run_option_warnings` on stderr."""
    from ..dataset import MAX_SCENES
    from ..plugins import get_registry
    from ..world import get_item, validate_item_names
    from ._runner import EvalArgs
    from ._stages import StageSpec, check_labels, parse_stage, run_option_warnings, value_label

    reg = registry or get_registry()
    if mode not in ("single", "clutter"):
        raise UserError(f"--mode: expected 'single' or 'clutter', got {mode!r}")
    if not 1 <= scenes <= MAX_SCENES:
        raise UserError(f"--scenes: expected 1-{MAX_SCENES}, got {scenes}")
    if seed < 0:
        raise UserError(f"--seed: expected an integer >= 0, got {seed}")
    if not 16 <= size <= 2048:
        raise UserError(f"--size: expected 16-2048 pixels, got {size}")
    if not 10.0 <= force <= 125.0:
        raise UserError(f"--force: expected 10-125 N (the 2F-140's range), got {force}")
    if inpaint_iterations < 0:
        raise UserError(f"--inpaint-iterations: expected >= 0, got {inpaint_iterations}")
    if not scorers:
        raise UserError("--scorer: give at least one (e.g. --scorer fge --scorer rerank)")
    cs = contact_source or ("segmentation" if mode == "single" else "depth")
    if cs not in ("segmentation", "depth"):
        raise UserError(f"--contact-source: expected 'segmentation' or 'depth', got {cs!r}")
    names: tuple[str, ...] = ()
    if items:
        try:
            names = tuple(validate_item_names(list(items)))
        except ValueError as e:
            raise UserError(f"--item: {e}") from None
        # the split the run is reported as (review 19 D7: a train item under the default
        # --split unknown ran as 'unknown', where a config with the same is refused)
        own = {n: get_item(n).split for n in names}
        if split is None:
            splits = set(own.values())
            split = splits.pop() if len(splits) == 1 else "unknown"
        else:
            wrong = next((n for n in names if own[n] != split), None)
            if wrong is not None:
                raise UserError(
                    f"--split {split}: --item {wrong} is {a_or_an(own[wrong])} item; give --split "
                    f"{own[wrong]}, or leave --split out (the items' own split is used)"
                )
    split = "unknown" if split is None else split
    if mode == "clutter":
        if not 1 <= num_items <= 20:
            raise UserError(f"--bin-items: expected 1-20 items per bin, got {num_items}")
        if names:
            num_items = len(names)
        if cap is not None and not 1 <= cap <= MAX_CAP:
            raise UserError(f"--cap: expected 1-{MAX_CAP} attempts per episode, got {cap}")
        cap = min(3 * num_items, MAX_CAP) if cap is None else cap
    else:
        cap = 3 * num_items if cap is None else cap
    # every --scorer / --estimator / --backend value is checked and all their errors are
    # reported in one line, as validate does for a config's stages (before: the first only), a
    # label given twice among them (review 41 D3: it was reported only on the next run)
    errors: list[UserError] = []

    def parsed(value: str, family: str, **kw: Any) -> StageSpec | None:
        try:
            return parse_stage(value, family, reg, **kw)
        except UserError as e:
            errors.append(e)
            return None

    def labelled(
        option: str, values: Sequence[str], stages: list[StageSpec | None]
    ) -> tuple[StageSpec, ...]:
        try:  # a value that did not parse has its label too (review 42 D7: a=fge a=fgx)
            check_labels(
                option, [st or value_label(v) for v, st in zip(values, stages, strict=True)]
            )
        except UserError as e:
            errors.append(e)
        return tuple(st for st in stages if st is not None)

    frame = (size, size)  # the SR305 capture of --size
    sc = labelled(
        "--scorer",
        scorers,
        [
            parsed(v, "grasp_scorers", option="--scorer", mode=mode, contact_source=cs, frame=frame)
            for v in scorers
        ],
    )
    estimators = estimators or ("pix2stiffness",)
    es = labelled(
        "--estimator",
        estimators,
        [parsed(v, "stiffness_estimators", option="--estimator") for v in estimators],
    )
    be = parsed(backend, "backends", option="--backend")
    if errors:
        raise joined(errors)
    assert be is not None
    for w in run_option_warnings(sc, reg, mode=mode, contact_source=cs):
        click.echo(f"warning: {w}", err=True)
    return EvalArgs(
        backend=be,
        scorers=sc,
        estimators=es,
        mode=mode,
        scenes=scenes,
        seed=seed,
        split=split,
        items=names,
        num_items=num_items,
        cap=cap,
        contact_source=cs,
        size=size,
        force=force,
        inpaint_iterations=inpaint_iterations,
    )


@evaluate_group.command("grasps")
@click.option("--backend", required=True, help="Backend name (pybullet, mujoco) or YAML file.")
@click.option(
    "--scorer",
    "scorers",
    multiple=True,
    required=True,
    help="Repeatable. A preset (fge, eq8, rerank, stability), a registered scorer, the path of a "
    "YAML file holding {type: NAME, ...options} (not inline YAML), or LABEL=any of these. The "
    "first is the paired reference.",
)
@click.option(
    "--estimator",
    "estimators",
    multiple=True,
    help="Repeatable: pix2stiffness (default), ground_truth (oracle), constant (blind), a "
    "registered estimator, the path of a YAML file {type: NAME, ...options} (not inline YAML), or "
    "LABEL=any of these.",
)
@click.option(
    "--mode", type=click.Choice(["single", "clutter"]), default="single", show_default=True
)
@click.option(
    "--scenes", type=int, default=7, show_default=True, help="Scenes (clutter: episodes)."
)
@click.option("--seed", type=int, default=0, show_default=True)
@ray_option
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True)
@click.option(
    "--split",
    type=click.Choice(["train", "unknown"]),
    default=None,
    help="Catalog split of the items [the --item items' own split, else unknown].",
)
@click.option(
    "--item",
    "items",
    multiple=True,
    help="Single: items cycled over the scenes (default: all of --split); clutter: the bin's items.",
)
@click.option(
    "--bin-items", "num_items", type=int, default=None, help="Clutter: items per bin [8]."
)
@click.option(
    "--cap", type=int, default=None, help=f"Clutter: attempts per episode, 1-{MAX_CAP} [3 x items]."
)
@click.option(
    "--contact-source",
    type=click.Choice(["segmentation", "depth"]),
    default=None,
    help="Contact images from the segmentation (Table 2, the paper's §4.2) or from depth "
    "[single: segmentation, clutter: depth].",
)
@click.option("--size", type=int, default=256, show_default=True, help="Image size, pixels.")
@click.option("--force", type=float, default=62.5, show_default=True, help="Grip force, N.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def grasps_cmd(
    backend: str,
    scorers: tuple[str, ...],
    estimators: tuple[str, ...],
    mode: str,
    scenes: int,
    seed: int,
    workers: int | None,
    ray: str | None,
    out_dir: Path,
    split: str | None,
    items: tuple[str, ...],
    num_items: int,
    cap: int | None,
    contact_source: str | None,
    size: int,
    force: float,
    no_progress: bool,
) -> None:
    """Paired grasp evaluation (Tables 2-4, Figures 6 and 8): every scorer and estimator on the
    same seeded scenes; writes attempts.jsonl, summary.json/.md/.csv and figures into OUT.
    Resumable: the same command continues an interrupted run."""
    from ._runner import check_workers, run_evaluation

    check_workers(workers, ray)
    if mode == "single":  # one item per scene, one attempt per (scorer, estimator)
        for opt, value in (("--bin-items", num_items), ("--cap", cap)):
            if value is not None:
                raise UserError(
                    f"{opt}: only for --mode clutter (single mode grasps one item per scene "
                    "once); drop it or add --mode clutter"
                )
    from ..plugins import warn_failed_plugins

    warn_failed_plugins()  # as validate / run do (review 19 D8)
    args = build_args(
        backend=backend,
        scorers=scorers,
        estimators=estimators,
        mode=mode,
        scenes=scenes,
        seed=seed,
        split=split,
        items=items,
        num_items=8 if num_items is None else num_items,
        cap=cap,
        contact_source=contact_source,
        size=size,
        force=force,
    )
    summary = run_evaluation(
        args, out_dir, workers=workers, progress=not no_progress, echo=click.echo, ray=ray
    )
    from rich.console import Console

    from ._summary import console_tables

    Console(width=160).print(*console_tables(summary))
    click.echo(
        f"wrote {out_dir / 'summary.md'} (and .json, .csv), {out_dir / 'attempts.jsonl'}, figures"
    )
