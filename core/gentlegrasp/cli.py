"""The ``gentlegrasp`` command line. Core commands: ``plugins``, ``validate``, ``run``,
``evaluate grasps``, ...; plugins add
more through the ``register_commands`` hook (``train``, ``evaluate``, ``detect``, ``generate``,
``demo``, ...)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shlex
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any, NoReturn

import click

from . import _startup
from ._ray import ray_option
from .errors import Terminated, UserError
from .io import _END_SIGNALS, _raise_terminated
from .plugins import DISABLE_ENV, FAMILIES, PluginRecord, get_registry, warn_failed_plugins
from .validation import shorten

__all__ = ["cli", "main"]


class _Group(click.Group):
    """Loads plugin commands on first use, so ``--help`` lists them (again when the registry
    was replaced, e.g. by a test's registry, so that no earlier one's commands are missing)."""

    _loaded_from: object = None

    def _ensure(self) -> None:
        reg = get_registry()
        if self._loaded_from is not reg:
            self._loaded_from = reg
            reg.add_commands(self)
            _guard_plugin_commands(self, reg)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._ensure()
        return super().list_commands(ctx)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        self._ensure()
        return super().get_command(ctx, name)

    def invoke(self, ctx: click.Context) -> Any:
        # click reports an EOFError as "aborted", exit 130, like Ctrl-C; from a command it is
        # a cut file that some reader did not name (a 0-byte .npz raises it inside NumPy)
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:  # past click, which would print an empty line first
            raise _Interrupted from exc
        except EOFError as e:
            raise UserError(
                f"unexpected end of a file while reading it ({e or 'EOFError'}): a file this "
                "command reads is empty or cut short; rerun with GENTLEGRASP_TRACEBACK=1 to see "
                "which"
            ) from e


#: What a plugin's command may raise as it is: click's own exits and errors (usage, Ctrl-C as
#: ``Abort``), a :class:`UserError` (its one line, its exit status) and the EOFError that
#: :meth:`_Group.invoke` turns into one line.
_COMMAND_PASSES = (
    UserError,
    click.exceptions.ClickException,
    click.exceptions.Exit,
    click.exceptions.Abort,
    EOFError,
)


def _guard_plugin_commands(group: click.Group, reg: Any) -> None:
    """Wrap the callback of every command a plugin added (``register_commands``; its record's
    ``commands``, ``"NAME"`` or ``"GROUP NAME"``): an exception in it becomes the one line
    that a stage's failure is (:func:`gentlegrasp.pipeline._stage_failure`) naming the command
    and the plugin, ``error: command 'NAME' (plugin P (DIST VERSION)) failed in FUNCTION():
    ...``, exit 2 for a ``ValueError`` / ``OSError``, 1 (with the hint) for anything else
    (review 17: a traceback). What :data:`_COMMAND_PASSES` lists, Ctrl-C, SIGTERM and
    ``SystemExit`` pass as they are, and so does an ``OSError`` on stdout or of a deleted
    current folder, which :func:`main` reports itself. Wrapped once (a later registry finds
    the callback marked)."""
    for rec in reg.records.values():
        for path in rec.commands:
            cmd: Any = group
            for part in path.split():
                cmd = getattr(cmd, "commands", {}).get(part)
            fn = getattr(cmd, "callback", None)
            if fn is None or getattr(fn, "_gentlegrasp_plugin", None) is not None:
                continue
            cmd.callback = _guarded(fn, f"command {path!r} (plugin {rec.label})")


def _guarded(fn: Any, who: str) -> Any:
    """``fn`` (a plugin command's callback), its failures reported as :func:`_guard_plugin_commands`
    says."""
    import functools

    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except _COMMAND_PASSES:
            raise
        except Exception as exc:  # noqa: BLE001 - reported with the plugin's name
            if isinstance(exc, OSError) and (_on_stdout(exc) or _cwd_gone()):
                raise
            from .pipeline import _stage_failure

            raise _stage_failure(who, f"{getattr(fn, '__name__', 'its command')}()", exc) from exc

    call._gentlegrasp_plugin = who  # type: ignore[attr-defined]
    return call


class _Interrupted(BaseException):
    """Ctrl-C in a command, on its way to :func:`main` (one line ``interrupted``, status 130)."""


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="gentlegrasp")
def cli() -> None:
    """gentlegrasp: grasp deformable daily items without crushing them.

    Compose pipelines from a YAML config (backend, sensor, estimator, scorer), run them, and use
    the plugin commands below. `gentlegrasp demo` runs the main job on embedded defaults.
    """


class _PathParam(click.Path):
    """click.Path that refuses what ``os.stat`` cannot take (a NUL byte) with a usage error."""

    def convert(self, value: object, param: click.Parameter | None, ctx: click.Context | None):
        if isinstance(value, str) and "\x00" in value:
            self.fail("path contains a NUL byte", param, ctx)
        if isinstance(value, str) and not value.strip():
            self.fail("empty path", param, ctx)
        return super().convert(value, param, ctx)


@cli.command("plugins")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def plugins_cmd(as_json: bool) -> None:
    """List plugins, what each registered (with descriptions), and any load errors.

    Exits with status 1 when a plugin failed to load or shares a name with another plugin.
    """
    reg = get_registry()
    cli_group = click.get_current_context().find_root().command
    if isinstance(cli_group, _Group):
        cli_group._ensure()
    records = sorted(reg.records.values(), key=lambda r: (not r.builtin, r.name))
    if as_json:
        click.echo(json.dumps({"plugins": [r.to_dict() for r in records]}, indent=1))
    elif sys.stdout.isatty():
        _plugins_table(records)
    else:  # plain lines: nothing cut, easy to grep
        for r in records:
            for line in _plugin_lines(r):
                click.echo(line)
    if not as_json:
        for fam in FAMILIES:
            click.echo(f"{fam}: {', '.join(reg.names(fam)) or '(none)'}")
    failed = [r for r in records if r.failed]
    if failed:
        click.echo(
            f"error: {len(failed)} plugin(s) failed or conflict: "
            f"{', '.join(r.label for r in failed)}; skip one with {DISABLE_ENV}=NAME",
            err=True,
        )
        raise click.exceptions.Exit(1)


def _plugin_lines(r: PluginRecord) -> list[str]:
    d = r.to_dict()
    dist = " ".join(x for x in (r.distribution, r.version) if x) or "-"
    lines = [f"{r.name}  [{d['status']}]  {dist}  ({r.module})"]
    for fam, names in d["registered"].items():
        for n in names:
            desc = d["descriptions"].get(fam, {}).get(n, "")
            lines.append(f"    {fam[:-1]} {n}" + (f": {desc}" if desc else ""))
    lines += [f"    command {c}" for c in d["commands"]]
    if r.error:
        lines.append(f"    error: {r.error}")
    lines += [f"    conflict: {c}" for c in r.conflicts]
    lines += [f"    warning: {w}" for w in r.warnings]
    return lines


def _plugins_table(records: list[PluginRecord]) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="gentlegrasp plugins")
    for col in ("plugin", "distribution", "status", "registered"):
        table.add_column(col, overflow="fold")
    for r in records:
        d = r.to_dict()
        regd = [
            f"{fam[:-1]} [bold]{escape(n)}[/]"
            + (
                f": {escape(d['descriptions'][fam][n])}"
                if d["descriptions"].get(fam, {}).get(n)
                else ""
            )
            for fam, names in d["registered"].items()
            for n in names
        ]
        regd += [f"command [bold]{escape(c)}[/]" for c in d["commands"]]
        colour = {"ok": "green", "disabled": "yellow", "warning": "yellow"}.get(d["status"], "red")
        status = [f"[{colour}]{d['status']}[/]"]
        status += [escape(x) for x in ([r.error] if r.error else []) + r.conflicts + r.warnings]
        dist = " ".join(x for x in (r.distribution, r.version) if x) or "-"
        table.add_row(escape(r.name), escape(dist), "\n".join(status), "\n".join(regd) or "-")
    Console().print(table)


@cli.command("validate")
@click.argument("config", type=_PathParam(path_type=Path))
def validate_cmd(config: Path) -> None:
    """Check a pipeline CONFIG (YAML) without running it: stage names (unknown or registered by
    two plugins) and every option, the scene's items or saved scene file, the gripper's ranges
    (no wider than the backend's, where it executes) and the grip force."""
    from .config import load_config
    from .pipeline import check_config_gripper

    cfg = load_config(config)
    check_config_gripper(cfg, source=str(config))  # as `run` does (review 22)
    stages = ", ".join(
        f"{s}={getattr(cfg, s).type}"
        for s in ("backend", "sensor", "estimator", "scorer")
        if getattr(cfg, s)
    )
    if cfg.backend is None:
        stages += (
            "; perception only, no simulator: no grasp execution, ground-truth stiffness, "
            "segmentation or simulated sensor"
        )
    click.echo(f"{config}: ok ({stages})")
    warn_failed_plugins()


@cli.command("run")
@click.argument("config", type=_PathParam(path_type=Path))
@click.option(
    "--out", "out_dir", type=_PathParam(path_type=Path), required=True, help="Output folder."
)
@click.option("--no-execute", is_flag=True, help="Plan the grasp but do not execute it.")
@click.option(
    "--view",
    "view",
    is_flag=True,
    help="Serve the viewer on 127.0.0.1 while the pipeline runs (each stage shown as it "
    "finishes) and keep serving the result until Ctrl-C.",
)
@click.option(
    "--view-port",
    type=click.IntRange(0, 65535),
    default=8080,
    show_default=True,
    help="Port of --view (0 = any free port; a taken one moves to the next free one).",
)
def run_cmd(config: Path, out_dir: Path, no_execute: bool, view: bool, view_port: int) -> None:
    """Run the pipeline of CONFIG and write OUT/result.json, OUT/frame.npz, OUT/depth_mm.png,
    OUT/intrinsics.json (for `detect --intrinsics`) and pictures. A sensor that replays several recorded frames (``files``, no backend) writes
    them to OUT/frame_000/, OUT/frame_001/, ...

    Each step prints its time as it finishes; browse the result with `gentlegrasp view OUT`
    (or watch it happen with --view).
    """
    from .config import load_config
    from .io import out_lock, output_folder
    from .pipeline import (
        RUN_MARKERS,
        RUN_OWNS,
        Pipeline,
        check_declared_gripper,
        check_out_dir,
        config_inputs,
    )

    cfg = load_config(config)
    execute = False if no_execute else None
    # a gripper wider than the backend's is refused before `running` (as `validate` does);
    # a backend whose factory declares no gripper is checked once built, `running` after it
    checked = check_declared_gripper(cfg, source=str(config), execute=execute)
    # before any simulation: OUT is replaced as a whole, so it must hold nothing but an earlier
    # output of `run`, and no input (the config, the files it names) may lie inside it
    inputs = [config, *config_inputs(cfg)]
    check_out_dir(out_dir, replaces=RUN_MARKERS, owns=RUN_OWNS, inputs=inputs)
    t0 = time.perf_counter()

    live = None

    def progress(step: str, seconds: float) -> None:
        click.echo(f"  {step:<10} {seconds:7.2f} s")
        if live is not None:
            live.progress(step, seconds)

    # OUT is built next to it and replaces it in one swap at the end: an error or an interrupt
    # leaves the old OUT as it was, a rerun no stale file of the earlier one. Its lock first: a
    # second command on the same OUT is refused at once, before this one prints `running` and
    # builds its pipeline (review 30 D7: it ran the whole pipeline, then was refused at the swap)
    with contextlib.ExitStack() as stack:
        locked = stack.enter_context(out_lock(out_dir))
        if checked:
            click.echo(f"{config}: running")
        pipe = stack.enter_context(Pipeline.from_config(cfg, source=str(config), execute=execute))
        tmp = stack.enter_context(
            output_folder(out_dir, markers=RUN_MARKERS, owns=RUN_OWNS, inputs=inputs, locked=locked)
        )
        if not checked:
            click.echo(f"{config}: running")
        for k in pipe.oracles:  # result.json's "oracle" records them
            click.echo(f"note: {pipe.who[k]} is handed the ground truth: an oracle, not a method")
        if view:
            from ._viewer.live import LiveView

            live = LiveView(pipe.gripper, port=view_port, out=out_dir, scorer=cfg.scorer.type)
            click.echo(f"gentlegrasp viewer: {live.url}  (shows each stage as it finishes)")
        n = pipe.num_frames
        for i in range(n):
            if n > 1:  # a recorded sequence: OUT/frame_000/, OUT/frame_001/, ...
                click.echo(f"frame {i + 1}/{n}")
            result = pipe.run(
                execute=False if no_execute else None,
                progress=progress,
                observe=None if live is None else live.observe,
            )
            sub = f"frame_{i:03d}" if n > 1 else ""
            try:
                pipe.write_into(result, tmp / sub if sub else tmp)
            except OSError as exc:  # disk full, permissions changed meanwhile: nothing was left
                raise UserError(
                    f"--out {out_dir / sub if sub else out_dir}: writing the results failed "
                    f"({exc.strerror or exc}); nothing was written"
                ) from exc
            _echo_result(result)
    path = out_dir / (f"frame_{n - 1:03d}/result.json" if n > 1 else "result.json")
    click.echo(f"wrote {path} in {time.perf_counter() - t0:.1f} s")
    if n > 1:
        out_view = out_dir / "frame_000"
        click.echo(f"{n} frames in {out_dir}/frame_000 ... frame_{n - 1:03d}")
    else:
        out_view = out_dir
    warn_failed_plugins()
    if live is not None:
        from .io import _terminate_raises
        from .viewer import wait_forever

        # it serves until stopped: SIGTERM / SIGHUP end it with `terminated` (143 / 129) as they
        # do before `wrote ...` (here they killed it without a line)
        with _terminate_raises():
            live.show_folder(out_view)
            click.echo(f"gentlegrasp viewer: {live.url}  (the result; Ctrl-C to stop)")
            wait_forever(live.server)
    else:
        click.echo(f"view it: gentlegrasp view {shlex.quote(str(out_view))}")


def _echo_result(result: Any) -> None:
    src = result.frame.meta.get("depth_file")
    c = result.chosen
    if c is None:
        click.echo("no grasp candidate found" + (f" in {src}" if src else ""))
    else:
        click.echo(
            f"chosen grasp: pixel ({c.row}, {c.col}), angle {c.to_dict()['angle_deg']:.1f} deg, "
            f"opening {c.opening * 1000:.1f} mm, score {c.score:.4f}"
        )
    if result.outcome is not None:
        o = result.outcome
        dr = o.deformation_rate
        click.echo(
            f"outcome: success={o.success}, deformation rate "
            f"{'n/a' if dr is None else f'{dr:.2f} %'}"
        )


@cli.command("view")
@click.argument("folder", type=_PathParam(path_type=Path))
@click.option(
    "--host",
    default="127.0.0.1",
    show_default=True,
    help="IP address to bind (local only by default; another one warns: no authentication).",
)
@click.option(
    "--port",
    type=click.IntRange(0, 65535),
    default=8080,
    show_default=True,
    help="TCP port (0 = any free port); if taken, the next free one is used, with a warning.",
)
def view_cmd(folder: Path, host: str, port: int) -> None:
    """Browse the output FOLDER of `run`, `demo`, `detect` or an evaluation in the browser.

    The 3D scene (point cloud, every candidate as a 2F-140 gripper), the stiffness maps and
    the outcome; see docs/viewer.md. Local only (127.0.0.1) unless --host says otherwise.
    """
    from .io import _terminate_raises
    from .viewer import serve

    with _terminate_raises():  # SIGTERM / SIGHUP: `terminated`, not a death without a line
        serve(folder, host=host, port=port)


@cli.command("generate")
@click.option("--backend", required=True, help="Simulator backend, e.g. pybullet or mujoco.")
@click.option(
    "--split", type=click.Choice(["train", "unknown"]), default="train", show_default=True
)
@click.option(
    "--scenes",
    type=int,
    required=True,
    help="Number of scenes (one sample each). Rerun on the same --out to finish or extend it; "
    "a smaller number there makes only the first N, and the last line says how many of the "
    "recorded samples the folder holds.",
)
@click.option("--out", "out_dir", type=_PathParam(path_type=Path), required=True)
@ray_option
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--size", type=int, default=256, show_default=True, help="Square image size in pixels."
)
@click.option(
    "--mode",
    type=click.Choice(["bin", "table", "mixed"]),
    default="bin",
    show_default=True,
    help="bin: items dropped into the bin; table: items on a table; mixed: 30 % single items on the table, 70 % bin scenes of 1..N items.",
)
@click.option(
    "--items-per-scene",
    type=int,
    default=4,
    show_default=True,
    help="Items per scene, 1-20 (mixed: at most this many).",
)
@click.option("--no-progress", is_flag=True, help="Do not show the progress bar.")
@click.option(
    "--profile",
    type=click.Choice(["default", "fast"]),
    default="default",
    show_default=True,
    help="default: the reference dataset; fast (mujoco): about 2x the samples per CPU-second, "
    "another dataset of the same scenes' distribution, no fsync per file (docs/mujoco.md).",
)
@click.option(
    "--items",
    "item_list",
    multiple=True,
    help="Draw the items from these catalog names (comma-separated or repeated) instead of "
    "--split; any registered item (`gentlegrasp items`).",
)
@click.option(
    "--export-aligned",
    type=click.Choice(["depth", "rgb"]),
    default=None,
    help="Also write pix2pix's aligned A|B images (A = this input, B = stiffness).",
)
def generate_cmd(
    backend: str,
    split: str,
    scenes: int,
    out_dir: Path,
    workers: int | None,
    ray: str | None,
    seed: int,
    size: int,
    mode: str,
    items_per_scene: int,
    no_progress: bool,
    export_aligned: str | None,
    item_list: tuple[str, ...] = (),
    profile: str = "default",
) -> None:
    """Generate a paired RGB / depth / stiffness dataset (paper §3.1.1). Resumable: run the same
    command again after an interruption and it finishes the missing samples. Bad arguments, a
    folder that is not writable and a full disk end with a one-line error (exit 2) and leave
    only complete samples."""
    from .dataset import GenerateArgs, complete_samples, generate
    from .dataset import export_aligned as export

    names = tuple(n.strip() for raw in item_list for n in raw.split(","))
    if "" in names:  # `--items ""` or `--items a,,b` was dropped and --split used instead
        bad = next(raw for raw in item_list if "" in (n.strip() for n in raw.split(",")))
        raise UserError(
            f"--items: empty item name in {bad!r}; give catalog names separated by commas "
            "(`gentlegrasp items` lists them), or leave --items out to draw from --split"
        )
    args = GenerateArgs(
        backend=backend,
        split=split,
        scenes=scenes,
        seed=seed,
        size=size,
        mode=mode,
        items_per_scene=items_per_scene,
        items=names,
        profile=profile,
    )
    info = generate(args, out_dir, workers=workers, progress=not no_progress, ray=ray)
    what = f"({backend}, {split}, {size}x{size})"
    have = complete_samples(out_dir, info["scenes"]) if info["scenes"] > scenes else scenes
    if have < info["scenes"]:  # a smaller --scenes on a folder that records more (review 32 D5)
        click.echo(
            f"{out_dir}: {have} of the {info['scenes']} samples its dataset.json records {what}; "
            f"run the same command with --scenes {info['scenes']} to make the other "
            f"{info['scenes'] - have}"
        )
    else:
        click.echo(f"{out_dir}: {info['scenes']} samples {what}")
    if export_aligned:
        click.echo(f"aligned A|B images in {export(out_dir, input=export_aligned)}")


@cli.command("demo")
@click.option(
    "--out", "out_dir", type=_PathParam(path_type=Path), default=Path("out/demo"), show_default=True
)
@click.option(
    "--config",
    type=_PathParam(path_type=Path),
    default=None,
    help="Demo config (YAML); default: embedded.",
)
@click.option("--backend", default=None, help="Override the simulator backend (pybullet, mujoco).")
@click.option(
    "--item", "items", multiple=True, help="Items to use (repeatable); default: all unknown items."
)
@click.option("--seed", type=int, default=None)
@click.option(
    "--checkpoint", default=None, help="pix2stiffness checkpoint (default: the shipped one)."
)
@click.option(
    "--execute/--no-execute", default=None, help="Execute the grasps to measure deformation."
)
@click.option(
    "--poses",
    type=int,
    default=1,
    show_default=True,
    help="Scenes (random poses) per item; the paper used 7.",
)
@click.option("--no-progress", is_flag=True, help="No progress bar (it is drawn on stderr).")
def demo_cmd(
    out_dir: Path,
    config: Path | None,
    backend: str | None,
    items: tuple[str, ...],
    seed: int | None,
    checkpoint: str | None,
    execute: bool | None,
    poses: int,
    no_progress: bool,
) -> None:
    """The main job: the paper's Table 2 / Figure 6 on the unknown items, proposed vs FGE."""
    from .demo import OURS, run_demo

    res = run_demo(
        out=out_dir,
        config=config,
        backend=backend,
        items=list(items) or None,
        seed=seed,
        execute=execute,
        checkpoint=checkpoint,
        poses=poses,
        echo=click.echo,
        progress=not no_progress,
    )
    from rich.console import Console
    from rich.table import Table

    from .truth import oracle_label

    labels = list(res["summary"])
    oracle = res["oracle"]
    shown = {
        k: oracle_label(k, ("scorer" if k == OURS else f"compare.{k}") in oracle) for k in labels
    }
    est = (
        f"; estimator {res['config']['estimator']['type']} (oracle)"
        if "estimator" in oracle
        else ""
    )
    t2 = Table(title=f"Table 2: mean of stiffness (eqs 13-14), {res['poses']} pose(s)/item{est}")
    t2.add_column("item")
    for label in labels:
        t2.add_column(shown[label], justify="right")
    for name, per in res["per_item"].items():
        t2.add_row(name, *[_f(per[label]["mean_of_stiffness"]) for label in labels])
    t2.add_row(
        "[bold]mean[/]",
        *[f"[bold]{_f(res['summary'][label]['mean_of_stiffness'])}[/]" for label in labels],
    )
    t2.caption = "paper Table 2 (simulation): FGE 0.6220, proposed 0.7374"
    t3 = Table(title="Grasps executed: deformation rate (eq 15) and success")
    t3.add_column("scorer")
    t3.add_column("deformation rate %", justify="right")
    t3.add_column("success", justify="right")
    for label in labels:
        sm = res["summary"][label]
        t3.add_row(
            shown[label], _f(sm["deformation_rate_pct"], ".2f"), _f(sm["success_rate"], ".0%")
        )
    console = Console(width=120)
    console.print(t2)
    if any(res["summary"][label]["success_rate"] is not None for label in labels):
        console.print(t3)
    click.echo(
        f"finished in {res['seconds']:.1f} s; picture: {out_dir / res['figure']}, numbers: {out_dir / 'demo.json'}"
    )


@cli.group("items", invoke_without_command=True)
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option(
    "--split", type=click.Choice(["train", "unknown"]), default=None, help="Only one split."
)
@click.pass_context
def items_cmd(ctx: click.Context, as_json: bool, split: str | None) -> None:
    """List the catalog items (shipped, $GENTLEGRASP_ITEMS, the user folder, plugins) with
    their split and source. `gentlegrasp items add MESH ...` adds your own mesh."""
    if ctx.invoked_subcommand is not None:
        return
    from .world.catalog import get_item, item_names

    try:
        names = item_names(split)
    except ValueError as e:
        raise UserError(str(e)) from None
    rows = []
    for n in names:
        it = get_item(n)
        geometry = type(it.shape).__name__.removesuffix("Shape").lower()
        rows.append(
            {
                "name": n,
                "split": it.split,
                "category": it.category,
                "geometry": geometry,
                "mass_kg": round(float(it.mass), 6),
                "title": it.title,
                "source": it.source,
            }
        )
    if as_json:
        click.echo(json.dumps({"items": rows}, indent=1))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"gentlegrasp items ({len(rows)})")
    for col in ("name", "split", "category", "geometry", "mass kg", "source"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["name"], r["split"], r["category"], r["geometry"], f"{r['mass_kg']:g}", r["source"]
        )
    Console().print(table)


def _parse_stiffness(text: str) -> dict:
    """--stiffness: a reading (uniform), a YAML file, or an inline YAML mapping; files and
    inline text go through the bounded loader of pipeline configs (size, nesting, aliases,
    duplicate keys)."""
    from .config import load_yaml_file, load_yaml_text
    from .validation import short_repr

    try:
        return {"default": float(text)} if text.strip() else {}
    except ValueError:
        pass
    p = Path(text)
    try:
        is_path = p.suffix.lower() in (".yaml", ".yml") or p.exists()
    except (OSError, ValueError):  # a long inline mapping: "File name too long"
        is_path = False
    if is_path:
        data = load_yaml_file(p, what="--stiffness file")
    else:
        data = load_yaml_text(text, where="--stiffness", what="--stiffness mapping")
    if not isinstance(data, dict):
        raise UserError(
            f"--stiffness: expected a reading 0-100, a YAML file or a mapping like "
            f"'{{default: 30, regions: [{{band: [0, 0.01], hardness: 80}}]}}', got {short_repr(text)}"
        )
    return data


@items_cmd.command("add")
@click.argument("mesh", type=click.Path(path_type=Path))
@click.option("--name", required=True, help="Item name: lower-case letters, digits, '_'.")
@click.option(
    "--stiffness",
    "stiffness",
    required=True,
    help="Shore-like hardness annotation: a reading 0-100 for the whole item, a YAML file, or "
    "an inline mapping, e.g. '{default: 30, regions: [{band: [0, 0.01], hardness: 80}]}' "
    "(docs/catalog.md).",
)
@click.option(
    "--split", type=click.Choice(["train", "unknown"]), default="unknown", show_default=True
)
@click.option(
    "--category", type=click.Choice(["bottle", "box", "other"]), default="other", show_default=True
)
@click.option("--mass", type=float, default=None, help="Mass in kg (or give --density).")
@click.option("--density", type=float, default=None, help="Density in kg/m^3 (uniform solid).")
@click.option("--units", type=click.Choice(["m", "cm", "mm", "in"]), default="m", show_default=True)
@click.option(
    "--up", type=click.Choice(["z", "y", "-y", "x", "-x", "-z"]), default="z", show_default=True
)
@click.option("--colour", default="b0bec5", show_default=True, help="Body colour, hex RRGGBB.")
@click.option("--title", default="", help="Human-readable title.")
@click.option(
    "--decomposition",
    type=click.Choice(["auto", "hull", "coacd"]),
    default="auto",
    show_default=True,
    help="Collision pieces: auto = the convex hull if it adds < 3 % volume, else CoACD.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Catalog folder (default: the user folder, found automatically).",
)
@click.option("--force", is_flag=True, help="Replace an existing item folder.")
def items_add_cmd(
    mesh: Path,
    name: str,
    stiffness: str,
    split: str,
    category: str,
    mass: float | None,
    density: float | None,
    units: str,
    up: str,
    colour: str,
    title: str,
    decomposition: str,
    out_dir: Path | None,
    force: bool,
) -> None:
    """Turn MESH (OBJ / STL / PLY / GLB) into a catalog item for both backends: checks it is
    watertight and of a graspable size in the given units, computes convex collision pieces and
    the mass (--mass, or --density x volume), and writes OUT/NAME/item.yaml."""
    import re

    from .world.catalog import CATALOG, item_names, reload_items, user_items_dir
    from .world.mesh_import import add_mesh_item

    if not re.fullmatch(r"[a-z][a-z0-9_]{0,63}", name):
        raise UserError(
            f"--name: use lower-case letters, digits and '_' (start with a letter), got {name!r}"
        )
    if (mass is None) == (density is None):
        raise UserError("--mass / --density: give exactly one (kg, or kg/m^3)")
    item_names()  # load every source, so that a clash is caught
    out = out_dir if out_dir is not None else user_items_dir()
    from .pipeline import check_out_dir

    # before the mesh work: a file, a path under a file or an unwritable folder is one line
    check_out_dir(out, option="--out" if out_dir is not None else "the user item folder")
    if name in CATALOG and not (
        force
        and (out / name / "item.yaml").resolve()
        == Path(CATALOG[name].source.split(": ", 1)[-1]).resolve()
    ):
        raise UserError(f"--name: {name!r} is already an item ({CATALOG[name].source})")
    dest = add_mesh_item(
        mesh,
        name=name,
        hardness=_parse_stiffness(stiffness),
        out_dir=out,
        split=split,
        category=category,
        mass=mass,
        density=density,
        units=units,
        up=up,
        colour=colour,
        title=title,
        decomposition=decomposition,
        force=force,
    )
    n_pieces = len(list(dest.glob("collision_*.obj")))
    click.echo(f"{dest / 'item.yaml'}: item {name!r} ({split}, {n_pieces} convex collision pieces)")
    if out_dir is not None:
        reload_items()
        if name not in CATALOG:
            click.echo(
                f"note: {out_dir} is not searched; add it to $GENTLEGRASP_ITEMS to use {name!r}"
            )


# `evaluate` is the core's group: `evaluate grasps` lives here, plugins add their own
# sub-commands to it (the pix2pix plugin adds `evaluate stiffness`).
from .evaluation._cli import evaluate_group  # noqa: E402

cli.add_command(evaluate_group)


def _f(x: float | None, spec: str = ".4f") -> str:
    return "n/a" if x is None else format(x, spec)


def _one_line(msg: str) -> str:
    msg = " ".join(str(msg).split())
    return msg[6:].lstrip() if msg.lower().startswith("error:") else msg


def _passive_omp_threads() -> None:
    """Let idle OpenMP threads sleep instead of spin (``OMP_WAIT_POLICY=PASSIVE``) unless the user
    chose a policy. torch reads the variable once, when it loads, so this runs before any command
    imports it. Spinning threads that find no free core made 2-thread training take 1-11 s per step
    instead of 0.6-2.3 s on the shared 2-core machine, and inference 110-500 ms instead of 46 ms
    (docs/real_images.md#latency); set ``OMP_WAIT_POLICY=ACTIVE`` on a dedicated machine."""
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _on_stdout(exc: OSError) -> bool:
    """Whether ``exc`` came from writing to stdout (``> /dev/full``, a closed pipe): the frame
    that raised it wrote to ``sys.stdout`` (click's ``echo(file=...)``, rich's ``self.file``)."""
    if exc.filename is not None or exc.__traceback__ is None:
        return False
    tb = exc.__traceback__
    while tb.tb_next is not None:
        tb = tb.tb_next
    local = tb.tb_frame.f_locals
    stdout = {id(s) for s in (sys.stdout, sys.__stdout__, getattr(sys.stdout, "buffer", None))}
    used = (local.get("file"), getattr(local.get("self"), "file", None), local.get("self"))
    return any(u is not None and id(u) in stdout for u in used)


class _Guarded:
    """``sys.stdout`` / ``sys.stderr`` for the length of :func:`main`: a write or flush that
    fails (a closed pipe, ``> /dev/full``) is recorded in ``error`` instead of raised, and the
    stream's descriptor is pointed at ``/dev/null``, so that the command finishes its work
    (review 30 D8: ``run ... | head -1`` lost the whole run, ``generate > /dev/full`` blamed
    the disk of --out) and :func:`main` reports it at the end. Everything else is the
    stream's own."""

    def __init__(self, stream: Any, fd: int) -> None:
        # a descriptor closed before the start (``gentlegrasp >&-``) leaves Python's stream
        # None: every write then raised AttributeError, a traceback. It is reported as a lost
        # stream at its first write, and the descriptor goes to /dev/null meanwhile, so that no
        # file the command opens later takes it (where a library's C-level print would land)
        self._closed = stream is None
        self._stream = _devnull_stream(fd) if stream is None else stream
        self.error: OSError | None = None

    def write(self, text: str) -> int:
        if not isinstance(text, str):  # as the stream would (click probes it with b"")
            return self._stream.write(text)
        if self._closed:
            if text and self.error is None:
                self.error = OSError(errno.EBADF, os.strerror(errno.EBADF))
            return len(text)
        if self.error is None:
            try:
                return self._stream.write(text)
            except OSError as exc:
                self._lost(exc)
        return len(text)

    def flush(self) -> None:
        if self.error is None:
            try:
                self._stream.flush()
            except OSError as exc:
                self._lost(exc)

    def _lost(self, exc: OSError) -> None:
        self.error = exc
        _to_devnull(self._stream)  # the buffered rest goes there, not raised at exit

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


@contextlib.contextmanager
def _guarded_streams() -> Any:
    """:class:`_Guarded` stdout and stderr in place while the block runs (the old ones put
    back after); yields them."""
    saved = sys.stdout, sys.stderr
    out, err = _Guarded(sys.stdout, 1), _Guarded(sys.stderr, 2)
    sys.stdout, sys.stderr = out, err  # type: ignore[assignment]
    try:
        yield out, err
    finally:
        if sys.stdout is out:
            sys.stdout = saved[0]
        if sys.stderr is err:
            sys.stderr = saved[1]


def _lost_output(out: _Guarded, err: _Guarded) -> None:
    """After a command that finished: a stdout that went away ends it now, its work done and
    written: a closed pipe (``| head -1``) with 141, the status of a broken pipe (128 +
    SIGPIPE), as the shell gives a program the pipe ended; any other error (a full disk
    behind ``> FILE``) with one line and status 1. A lost stderr alike, without the line."""
    for stream in (out, err):
        with contextlib.suppress(Exception):
            stream.flush()
    exc = out.error or err.error
    if exc is None:
        return
    if exc.errno == errno.EPIPE:
        sys.exit(128 + getattr(signal, "SIGPIPE", 13))
    if out.error is not None:
        click.echo(_stdout_line(exc), err=True)
    sys.exit(1)


def _stdout_error(exc: OSError) -> NoReturn:
    """One line on stderr, exit 1; stdout goes to /dev/null so that Python does not report the
    unwritable stream again at exit."""
    _to_devnull(sys.stdout)
    click.echo(_stdout_line(exc), err=True)
    sys.exit(1)


def _devnull_stream(fd: int) -> Any:
    """A text stream on /dev/null for the standard descriptor ``fd`` that was closed at start:
    on ``fd`` itself when it is still free, else on a descriptor of its own."""
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.fstat(fd)
    except OSError:  # still closed: /dev/null takes it
        os.dup2(null, fd)
        os.close(null)
        null = fd
    return open(null, "w", closefd=null != fd)  # noqa: SIM115 (lives as long as the process)


def _to_devnull(stream: Any) -> None:
    """Point ``stream``'s descriptor at ``/dev/null`` (what is still buffered goes there, not
    into an error at exit); a stream without one is left as it is."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, stream.fileno())
        os.close(fd)


def _stdout_line(exc: OSError) -> str:
    return f"error: cannot write the output to stdout ({exc.strerror or exc})"


def _error(msg: str) -> None:
    """Print the one-line ``error: ...``; under torchrun also into the worker's error file
    (``$TORCHELASTIC_ERROR_FILE``), so torchrun's failure summary names it instead of
    "To enable traceback see: ..."."""
    line = f"error: {msg}"
    click.echo(line, err=True)
    path = os.environ.get("TORCHELASTIC_ERROR_FILE")
    if path:
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            info = {"py_callstack": line, "timestamp": str(int(time.time()))}  # its format
            Path(path).write_text(json.dumps({"message": {"message": line, "extraInfo": info}}))
        except OSError:
            pass  # the summary then falls back to torchrun's own text


def main(argv: list[str] | None = None) -> None:
    """Console entry point: user errors print one line ``error: ...`` on stderr and exit with
    status 2 (1 for a plugin fault that is not the input's); no traceback unless
    ``GENTLEGRASP_TRACEBACK=1``."""
    with _guarded_streams() as streams:
        _main(argv, streams)


def _main(argv: list[str] | None, streams: tuple[_Guarded, _Guarded]) -> None:
    """:func:`main` with its streams guarded (``streams``: :func:`_guarded_streams`)."""
    try:
        # Ctrl-C raises KeyboardInterrupt again, SIGTERM / SIGHUP Terminated, through the whole
        # command (in its own process; before, SIGTERM / SIGHUP only while an output folder was
        # built or a worker pool ran), both handled below
        _startup.uninstall(_raise_terminated)
        _passive_omp_threads()
        try:
            rc = cli.main(args=argv, prog_name="gentlegrasp", standalone_mode=False)
        except OSError as exc:
            if not _on_stdout(exc):
                raise
            _stdout_error(exc)
        if isinstance(rc, int) and not isinstance(rc, bool) and rc != 0:
            sys.exit(rc)  # click returns ctx.exit(code) instead of raising in this mode
        _lost_output(*streams)  # a full disk or closed pipe on stdout shows here, not at exit
        _exiting_complete()
    except click.exceptions.Exit as e:
        if e.exit_code == 0:
            _lost_output(*streams)
        sys.exit(e.exit_code)
    except click.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.UsageError as e:
        if isinstance(e, getattr(click.exceptions, "NoArgsIsHelpError", ())) and e.ctx:
            click.echo(e.ctx.get_help())  # a bare group (`gentlegrasp`, `gentlegrasp evaluate`)
            _lost_output(*streams)  # a full or closed stdout, as after `--help` (review 32 D3)
            sys.exit(0)
        where = f" (see: {e.ctx.command_path} --help)" if e.ctx is not None else ""
        # click echoes the value whole: a 5,000-digit --margin made a 5 KB line (review 23 D10)
        msg = " ".join(shorten(w) for w in _one_line(e.format_message()).split(" "))
        _error(f"{msg}{where}")
        sys.exit(2)
    except click.ClickException as e:
        _error(_one_line(e.format_message()))
        sys.exit(e.exit_code)
    except UserError as e:
        if os.environ.get("GENTLEGRASP_TRACEBACK"):
            traceback.print_exception(e)
        _error(_one_line(str(e)))
        sys.exit(e.exit_code)
    except (KeyboardInterrupt, _Interrupted):
        _ending_on_a_signal(130)
        click.echo("interrupted", err=True)
        sys.exit(130)
    except Terminated as e:
        _ending_on_a_signal(e.exit_code)
        click.echo("terminated", err=True)
        sys.exit(e.exit_code)
    except FileNotFoundError:
        if not _cwd_gone():
            raise
        # a relative path (abspath, Path.resolve) needs the current folder, deleted meanwhile
        _error("the current folder no longer exists (deleted?); cd to an existing folder")
        sys.exit(2)


def _exiting_complete() -> None:
    """The command succeeded, its output is complete: a first Ctrl-C / SIGTERM / SIGHUP in the
    exit that follows (the worker pools' threads joined, ``atexit`` functions, the
    interpreter's teardown) ends it at once with ``interrupted`` / ``terminated`` and 130 /
    143 / 129, as one during the command does, where it died by the signal (review 30 D3:
    status -15 / -2, no line; a slow exit made it likely, 1.9 s of ``train``'s). Only in the
    process started to run the command (:func:`gentlegrasp._startup.launched_as_command`;
    :func:`gentlegrasp._startup.exiting`)."""
    if _startup.launched_as_command():  # not a host that called main() (review 32 D1)
        ours = (signal.default_int_handler, _raise_terminated, signal.SIG_DFL)
        _startup.exiting(0, ours)


def _ending_on_a_signal(status: int) -> None:
    """The command ends on Ctrl-C / SIGTERM / SIGHUP with ``status``: from here a repeat
    (Ctrl-C pressed again, a second ``kill``) ends the process at once *with that status*
    (stdout / stderr flushed, then ``os._exit``), where it raised again in the exit (a
    traceback) or, once the default was back, ended it by the signal (status -2 / -15 to a
    Python caller, not 130 / 143). A repeat still ends an exit that hangs (a thread joined at
    shutdown, a plugin's ``atexit``); the last ``atexit`` function ends the process with the
    status (:func:`gentlegrasp._startup._last_at_exit`: the interpreter's teardown would put
    the defaults back, and can hang). Only in the command's own process (the console script,
    ``python -m gentlegrasp``), not for a program that calls :func:`main`."""
    if not _startup.launched_as_command():  # a host that called main() keeps its exit (review 33)
        return

    def again(signum: int, frame: object) -> None:
        _startup._flush_stdio()  # a closed or broken stream: exit anyway
        os._exit(status)

    for sig in _END_SIGNALS:
        signal.signal(sig, again)
    _startup.ending_on_a_signal(status)  # and the last atexit function exits with it


def _cwd_gone() -> bool:
    try:
        os.getcwd()
    except FileNotFoundError:
        return True
    return False


if __name__ == "__main__":
    main()
