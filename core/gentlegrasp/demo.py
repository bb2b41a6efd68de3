"""``gentlegrasp demo``: the paper's single-object evaluation (§4.2, Table 2, Figure 6).

For every unknown item, one scene with the item on a table: SR305 capture (noisy depth) ->
inpainting -> stiffness estimator (pix2stiffness by default) -> every scorer of the config (ours
``scorer`` plus the ``compare`` ones, e.g. FGE and the paper's eq-8 stiffness-FGE) -> the mean
of ground-truth stiffness under each chosen grasp (eqs 13-14) and, when executed, the
deformation rate (eq 15) and success. Prints a Table-2-like table and writes a Figure-6-like
picture.
"""

from __future__ import annotations

import contextlib
import json
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import Field

from ._progress import progress_bar, same_terminal
from ._viewer.layout import safe_name, write_scene_folder
from .config import PipelineConfig, StageConfig, load_yaml, validate_config, validate_model
from .errors import ConfigError, UserError
from .io import atomic_write_text, output_folder, write_png
from .pipeline import Pipeline, build_stage, check_out_dir, config_inputs, px_per_m, stage_who
from .plugins import Registry, get_registry
from .protocols import GraspScorer
from .truth import is_oracle, seen_truth
from .types import SceneSpec

__all__ = ["DemoConfig", "default_demo_config", "load_demo_config", "run_demo"]

OURS = "ours"
#: Grasp colours in the figure (RGB): ours red, then blue (FGE), yellow, magenta.
COLORS = [(255, 30, 30), (40, 90, 255), (255, 210, 0), (230, 0, 230)]


class DemoConfig(PipelineConfig):
    """A pipeline config plus the scorers ``scorer`` is compared with (label -> stage)."""

    compare: dict[str, StageConfig] = Field(default_factory=dict)


def default_demo_config() -> dict[str, Any]:
    """The embedded defaults (``gentlegrasp/configs/demo.yaml``)."""
    return yaml.safe_load(resources.files("gentlegrasp.configs").joinpath("demo.yaml").read_text())


def load_demo_config(
    path: str | Path | None, overrides: dict[str, Any], registry: Registry
) -> DemoConfig:
    """Load (or take the embedded) demo config, apply ``overrides`` per section, validate all."""
    from .evaluation._stages import _run_defaults

    data = default_demo_config() if path is None else load_yaml(path)
    source = "demo defaults" if path is None else str(path)
    if data is None:  # an empty file: the defaults of every section
        data = {}
    if not isinstance(data, dict):  # a list: "top level must be a mapping", as in `validate`
        validate_config(data, source=source, registry=registry)
    for section, value in overrides.items():
        data[section] = {**(data.get(section) or {}), **value} if isinstance(value, dict) else value
    compare = data.pop("compare", None)
    # Scorer presets (fge, eq8, rerank, stability) are shared with `gentlegrasp evaluate grasps`.
    if isinstance(data.get("scorer"), dict):
        data["scorer"] = expand_scorer_preset(data["scorer"])
    compare, bare = _compare_stages(compare, source, registry)
    validate_config(data, source=source, registry=registry)
    cfg = validate_model(DemoConfig, {**data, "compare": compare}, where=f"{source}: ")

    def with_run_values(stage: StageConfig, at: str, key: str) -> StageConfig:
        # the demo's run values for a scorer that asks for them (run_options), as `--scorer
        # NAME` gets them in `evaluate grasps` (review 39 D2: a bare registered name got the
        # plugin's default depth contacts where its preset got segmentation ones), for
        # `scorer:` as for every `compare:` entry (review 40 D1: `scorer: {type:
        # stiffness_fge}` beside `compare: {same: stiffness_fge}` ran two different scorers)
        reg = registry.get("grasp_scorers", stage.type, where=f"{source}: {key}")
        who = stage_who(reg, registry, f"{source}: {at}")
        options = {**_run_defaults(reg, who, DEMO_MODE, DEMO_CONTACTS), **stage.options}
        if reg.config is not None:
            validate_model(reg.config, options, where=f"{source}: {at}")
        return StageConfig(type=stage.type, **options)

    cfg = cfg.model_copy(update={"scorer": with_run_values(cfg.scorer, "scorer", "scorer.type")})
    for label, stage in list(cfg.compare.items()):
        key = f"compare.{label}" if label in bare else f"compare.{label}.type"
        cfg.compare[label] = with_run_values(stage, f"compare.{label}", key)
    if OURS in cfg.compare:
        raise validate_error(source, f"compare.{OURS}: the label {OURS!r} is reserved for `scorer`")
    unused = [k for k in ("items", "num_items") if k in cfg.scene.model_fields_set]
    if unused:  # the demo puts one item per scene, the --item ones or every item of the split
        raise validate_error(
            source,
            f"scene.{unused[0]}: the demo runs one scene per item and pose, of the `--item` "
            "items (default: every item of scene.split); drop it and give `--item NAME`",
        )
    return cfg  # type: ignore[return-value]


def _compare_stages(
    compare: Any, source: str, registry: Registry
) -> tuple[dict[Any, Any], set[Any]]:
    """A demo config's ``compare`` (None: empty) as ``{label: stage}`` with the presets expanded,
    and the labels given as a bare scorer name (``fge: fge``, as ``--scorer fge``: a registered
    scorer or a preset); an entry that is neither a stage mapping nor a name is refused."""
    from .presets import SCORER_PRESETS
    from .validation import short_repr

    if compare is None:
        return {}, set()
    what = (
        "a scorer stage {type: NAME, ...options} or a NAME alone (NAME: a registered scorer: "
        f"{', '.join(registry.names('grasp_scorers')) or '(none)'}; or a preset: "
        f"{', '.join(SCORER_PRESETS)})"
    )
    if not isinstance(compare, dict):
        raise validate_error(
            source,
            f"compare: expected a mapping of labels to scorers (LABEL: {what}), got "
            f"{type(compare).__name__} {short_repr(compare)}",
        )
    out: dict[Any, Any] = {}
    bare: set[Any] = set()
    for label, v in compare.items():
        if isinstance(v, str):
            bare.add(label)
            v = {"type": v}
        elif not isinstance(v, dict):
            raise validate_error(
                source, f"compare.{label}: expected {what}, got {type(v).__name__} {short_repr(v)}"
            )
        out[label] = expand_scorer_preset(v)
    return out, bare


#: The file that marks a folder as an earlier demo output (replaced as a whole).
DEMO_MARKERS = ("demo.json",)
#: What `gentlegrasp demo` writes into OUT: a rerun replaces OUT only when it holds nothing else.
DEMO_OWNS = ("demo.json", "figure6.png", "scenes/*/frame.npz", "scenes/*/*/result.json")

#: Most scenes per item ``--poses`` may ask for (each is a full simulation of every item).
MAX_POSES = 100


#: The run values (:data:`gentlegrasp.config.RUN_OPTIONS`) of the demo, the paper's §4.2
#: evaluation: single items, contact images from the segmentation image. The ``scorer:`` and
#: every ``compare:`` scorer get them where their stage does not set them: a preset, and a
#: registered scorer whose factory says ``run_options`` (as ``evaluate grasps --scorer NAME``
#: fills them in).
DEMO_MODE = "single"
DEMO_CONTACTS = "segmentation"


def expand_scorer_preset(stage: dict[str, Any]) -> dict[str, Any]:
    """``{type: PRESET, ...overrides}`` -> the preset's stage with the overrides applied
    (single mode; contact images from the segmentation unless the stage says otherwise). A
    ``type`` that is not a string is left to the config's validation (one line, review 39 D7:
    a list or mapping ended in a ``TypeError`` traceback)."""
    from .evaluation import SCORER_PRESETS, scorer_preset

    name = stage.get("type")
    if not isinstance(name, str) or name not in SCORER_PRESETS:
        return stage
    rest = {k: v for k, v in stage.items() if k != "type"}
    cs = rest.get("contact_source", DEMO_CONTACTS)
    return {**scorer_preset(name, mode=DEMO_MODE, contact_source=cs), **rest}


def validate_error(source: str, msg: str) -> Exception:
    from .errors import ConfigError

    return ConfigError(f"{source}: {msg}")


def run_demo(
    *,
    out: str | Path,
    config: str | Path | None = None,
    backend: str | None = None,
    items: list[str] | None = None,
    seed: int | None = None,
    execute: bool | None = None,
    checkpoint: str | None = None,
    poses: int = 1,
    registry: Registry | None = None,
    echo: Any = print,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the demo on ``poses`` scenes per item; returns what it writes to ``out/demo.json``.
    ``progress``: a bar on stderr, advanced per item and pose (the command's, on a terminal)."""
    from .world import item_names, validate_item_names

    reg = registry or get_registry()
    if backend is not None and backend.strip().lower() == "none":
        raise validate_error(
            "--backend none",
            "the demo simulates its scenes (ground-truth stiffness, grasp execution) and needs "
            f"a simulator backend ({', '.join(reg.names('backends')) or 'none installed'}); "
            "for recorded images use `gentlegrasp detect` or `gentlegrasp run` with a `files` "
            "sensor (docs/real_images.md)",
        )
    overrides: dict[str, Any] = {}
    options: dict[str, str] = {}  # config key -> the option that set it (for error messages)
    if backend is not None:
        overrides["backend"] = {"type": backend}
        options["backend.type"] = "--backend"
    if seed is not None:
        overrides["scene"] = {"seed": seed}
        options["scene.seed"] = "--seed"
    if execute is not None:
        overrides["execute"] = {"enabled": execute}
    if checkpoint is not None:
        if not str(checkpoint).strip():
            raise validate_error(
                "--checkpoint", "empty path; give a checkpoint file or leave the option out"
            )
        overrides["estimator"] = {"checkpoint": checkpoint}
        options["estimator.checkpoint"] = "--checkpoint"
    try:
        cfg = load_demo_config(config, overrides, reg)
    except ConfigError as exc:
        source = "demo defaults" if config is None else str(config)
        raise _name_option(exc, source, options) from None
    names = list(items) if items else item_names(cfg.scene.split)
    try:
        validate_item_names(names)
    except ValueError as exc:
        raise validate_error("--item", str(exc)) from None
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:  # one scene folder per item and pose: a repeat would overwrite the first
        raise validate_error(
            "--item",
            f"{', '.join(twice)} given more than once; give each item once "
            "(--poses N runs N scenes of each)",
        )
    if not 1 <= poses <= MAX_POSES:
        raise validate_error(
            "--poses", f"expected 1-{MAX_POSES} scenes per item (the paper used 7), got {poses}"
        )
    # before any simulation; OUT is built next to it and swapped in when the results are ready
    inputs = [config, *config_inputs(cfg)]
    out = check_out_dir(out, replaces=DEMO_MARKERS, owns=DEMO_OWNS, inputs=inputs)

    t_start = time.perf_counter()
    # eqs 13-14 are measured at the grasp the backend executes, executed or not
    pipe = Pipeline.from_config(cfg, registry=reg, source="demo", execute=True)
    scorers: dict[str, GraspScorer] = {OURS: pipe.scorer}
    try:
        for label, stage in cfg.compare.items():
            where = f"demo: compare.{label}"
            entry = reg.get("grasp_scorers", stage.type, where=f"{where}.type")
            who = pipe.who[_scorer_key(label)] = stage_who(entry, reg, f"compare.{label}")
            truth = seen_truth(entry.factory, who, "grasp_scorers", stage.options)
            pipe.calls.truth[_scorer_key(label)] = truth
            scorers[label] = build_stage(entry, stage.options, who=who, where=where)
    except BaseException:
        pipe.close()
        raise
    rows: list[dict[str, Any]] = []
    columns: list[list[np.ndarray]] = []
    # one swap at the end: an error or interrupt leaves OUT as it was (never scene folders of
    # this run next to demo.json of an earlier one), a rerun no stale scene folder
    with output_folder(out, markers=DEMO_MARKERS, owns=DEMO_OWNS, inputs=inputs) as tmp:
        bar = progress_bar(enabled=progress)
        say = echo
        if progress and same_terminal():  # each row above the bar, not into its line

            def say(line: str) -> None:
                from rich.text import Text  # plain: no markup read in an item's name

                bar.console.print(Text(line), highlight=False, soft_wrap=True)

        try:
            bar.start()
            task = bar.add_task("demo", total=poses * len(names))
            for k in range(poses):
                for i, name in enumerate(names):
                    bar.update(task, description=f"{name} (pose {k + 1}/{poses})")
                    t0 = time.perf_counter()
                    spec = SceneSpec(
                        mode=cfg.scene.mode, items=(name,), seed=cfg.scene.seed + i + 1000 * k
                    )
                    row, frame, frame_pp, S, chosen, picks = _one_scene(pipe, scorers, spec, cfg)
                    row.update(
                        item=name,
                        pose=k,
                        seed=spec.seed,
                        seconds=round(time.perf_counter() - t0, 3),
                    )
                    scene_dir = f"scenes/{safe_name(name)}-p{k}"
                    with _writing(out / scene_dir):
                        write_scene_folder(  # for `gentlegrasp view OUT`
                            tmp / scene_dir,
                            frame,
                            S,
                            picks,
                            pipe.gripper,
                            extra={"item": name, "pose": k},
                        )
                    row["scene_folder"] = scene_dir
                    rows.append(row)
                    if k == 0:
                        columns.append(
                            _figure_column(frame, frame_pp, S, chosen, pipe.gripper, name)
                        )
                    _echo_row(say, row)
                    bar.advance(task)
        finally:
            bar.stop()  # before the summary is printed
            pipe.close()
        result = _write_summary(tmp, out, pipe, scorers, names, rows, columns, poses, t_start)
    return result


@contextlib.contextmanager
def _writing(where: Path):
    """An ``OSError`` (disk full, permissions) while writing: a one-line ``UserError``."""
    try:
        yield
    except OSError as exc:
        raise UserError(
            f"--out {where}: writing the results failed ({exc.strerror or exc}); "
            "nothing was written"
        ) from None


def _name_option(exc: ConfigError, source: str, options: dict[str, str]) -> ConfigError:
    """``SOURCE: scene.seed: ...`` -> ``--seed: ...`` when an option set that key."""
    msg = str(exc)
    for key, option in options.items():
        if msg.startswith(f"{source}: {key}:"):
            return ConfigError(f"{option}:{msg[len(source) + len(key) + 3 :]}")
    return exc


def _write_summary(tmp, out, pipe, scorers, names, rows, columns, poses, t_start) -> dict[str, Any]:
    cfg = pipe.config
    summary = {label: _summarise([r["scorers"][label] for r in rows]) for label in scorers}
    per_item = {
        name: {
            label: _summarise([r["scorers"][label] for r in rows if r["item"] == name])
            for label in scorers
        }
        for name in names
    }
    fig = _assemble_figure(columns, cfg, list(scorers))
    with _writing(out / "figure6.png"):
        write_png(tmp / "figure6.png", fig)
    result = {
        "format": "gentlegrasp.demo/1",
        "config": cfg.model_dump(mode="json"),
        "poses": poses,
        "items": rows,
        "per_item": per_item,
        "summary": summary,
        # the stages handed the ground truth: "estimator", "scorer" (ours), "compare.LABEL"
        "oracle": [
            k if isinstance(k, str) else f"compare.{k[1]}"
            for k, st in [("estimator", pipe.estimator)]
            + [(_scorer_key(label), sc) for label, sc in scorers.items()]
            if is_oracle(pipe.calls.sees(k, st))
        ],
        "seconds": round(time.perf_counter() - t_start, 2),
        "figure": "figure6.png",
    }
    with _writing(out / "demo.json"):
        atomic_write_text(tmp / "demo.json", json.dumps(result, indent=1))
    return result


def _scorer_key(label: str) -> Any:
    """The key of scorer ``label`` in the pipeline's :class:`~gentlegrasp.pipeline.StageCalls`."""
    return "scorer" if label == OURS else ("compare", label)


def _one_scene(pipe: Pipeline, scorers: dict[str, GraspScorer], spec: SceneSpec, cfg: DemoConfig):
    """Build the scene, capture, estimate, and let every scorer grasp the same untouched scene.
    Every stage call is checked as in ``gentlegrasp run`` (a failure: its one-line error)."""
    from .evaluation import executed_grasp, grasp_mean_of_stiffness
    from .types import GraspOutcome

    calls, backend = pipe.calls, pipe.backend
    calls.reset("backend", backend, spec)
    frame = calls.capture("sensor", pipe.sensor, backend)
    frame_pp = pipe.preprocess(frame)
    est = pipe.estimator
    S = calls.estimate("estimator", est, frame_pp) if est is not None else None
    row: dict[str, Any] = {"scorers": {}}
    chosen = {}
    picks = {}
    for label, scorer in scorers.items():
        cands = calls.score(_scorer_key(label), scorer, frame_pp, S, pipe.gripper)
        c = cands[0] if cands else None
        res: dict[str, Any] = {"grasp": c.to_dict() if c else None, "mean_of_stiffness": None}
        if c is not None:
            done = executed_grasp(c, frame)  # eqs 13-14 at the grasp a backend executes
            res["mean_of_stiffness"] = grasp_mean_of_stiffness(done, frame, pipe.gripper)
        if c is not None and cfg.execute.enabled:
            calls.reset("backend", backend, spec)
            force = cfg.execute.force
            outcome = calls.call("backend", "backend.execute()", backend.execute, c, force=force)
            res["outcome"] = calls.expect("backend", "execute()", outcome, GraspOutcome).to_dict()
        row["scorers"][label] = res
        chosen[label] = c
        picks[label] = (cands[: cfg.output.top_k], res.get("outcome"))
    return row, frame, frame_pp, S, chosen, picks


def _fmt(x: float | None, spec: str = ".4f") -> str:
    return "n/a" if x is None else format(x, spec)


def _no_rate(outcome: dict[str, Any]) -> str:
    """Why an executed grasp has no deformation rate (eq 15; ``GraspOutcome.deformation_rate``)."""
    if outcome.get("reason") == "sim_unstable":
        return "no deformation rate: unstable simulation"
    if outcome.get("slipped_closing"):
        return "no deformation rate: slipped while closing"
    return "no deformation rate: no two-pad contact"


def _echo_row(echo: Any, row: dict[str, Any]) -> None:
    parts = []
    for label, r in row["scorers"].items():
        o = r.get("outcome") or {}
        dr = o.get("deformation_rate_pct")
        rate = _no_rate(o) if dr is None else f"{dr:.1f} %"  # was "(n/a %)" (review 22)
        tail = "" if "outcome" not in r else f" ({rate}{'' if o.get('success') else ', failed'})"
        parts.append(f"{label} {_fmt(r['mean_of_stiffness'])}{tail}")
    echo(f"{row['item']:>16}  mean of stiffness (deformation): " + "   ".join(parts))


def _mean(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return float(np.mean(v)) if v else None


def _summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    outcomes = [r["outcome"] for r in results if r.get("outcome") is not None]
    return {
        "mean_of_stiffness": _mean([r["mean_of_stiffness"] for r in results]),
        "deformation_rate_pct": _mean(
            [o["deformation_rate_pct"] for o in outcomes if o["success"]]
        ),
        "success_rate": _mean([float(o["success"]) for o in outcomes]) if outcomes else None,
        "grasps": len(results),
    }


def _figure_column(frame, frame_pp, S, chosen: dict, gripper, name: str) -> list[np.ndarray]:
    from . import viz

    top = viz.colorize_depth(frame_pp.depth)
    items = [(c, COLORS[k % len(COLORS)]) for k, c in enumerate(chosen.values()) if c is not None]
    items.reverse()  # ours drawn last, on top
    if items:
        top = viz.draw_grasps(
            top,
            [c for c, _ in items],
            px_per_m=[px_per_m(frame, c.depth) for c, _ in items],
            finger_width=gripper.finger_width,
            finger_thickness=gripper.finger_thickness,
            colors=[col for _, col in items],
        )
    mask = frame.segmentation > 0 if frame.segmentation is not None else None
    mid = viz.colorize_stiffness(S.values, mask) if S is not None else np.zeros_like(top)
    bot = (
        viz.colorize_stiffness(frame.stiffness_gt)
        if frame.stiffness_gt is not None
        else np.zeros_like(top)
    )
    return [viz.label(top, name), mid, bot]


def _assemble_figure(
    cols: list[list[np.ndarray]], cfg: DemoConfig, labels: list[str]
) -> np.ndarray:
    from . import viz

    names = ["red", "blue", "yellow", "magenta"]
    legend = ", ".join(f"{names[k % 4]}: {label}" for k, label in enumerate(labels))
    est = cfg.estimator.type if cfg.estimator else "no estimator"
    titles = [
        f"grasps on inpainted depth ({legend})",
        f"estimated stiffness ({est})",
        "ground-truth stiffness",
    ]
    rows = [viz.label(viz.panel_row([c[r] for c in cols]), t) for r, t in enumerate(titles)]
    width = max(r.shape[1] for r in rows)
    rows = [
        np.hstack([r, np.full((r.shape[0], width - r.shape[1], 3), 255, np.uint8)]) for r in rows
    ]
    return np.vstack(rows)
