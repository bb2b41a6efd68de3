"""YAML pipeline configs, validated with pydantic; every error names the file, key path, value
and what is allowed, and never shows a traceback.

Input files are read through :func:`load_yaml_file` / :func:`load_json_file`, which bound what a
hostile file can cost: at most :data:`MAX_FILE_BYTES` bytes are read, nesting deeper than
:data:`MAX_DEPTH` and alias expansion beyond :data:`MAX_NODES` nodes are refused, duplicate
mapping keys are errors, and values echoed in messages are truncated.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ._yaml import MAX_NODES, load_yaml_file, load_yaml_text
from .errors import ConfigError, StageError, UserError, joined
from .io import MAX_DEPTH, MAX_FILE_BYTES, load_json_file, read_text_file
from .types import MAX_SCENE_ITEMS
from .validation import (
    StrictModel,
    clip,
    format_validation_error,
    short_repr,
    validate_model,
)

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "MAX_SCENE_ITEMS",
    "ExecuteConfig",
    "GripperConfig",
    "OutputConfig",
    "PipelineConfig",
    "PreprocessConfig",
    "RUN_OPTIONS",
    "SceneConfig",
    "StageConfig",
    "check_protocol",
    "format_validation_error",
    "load_config",
    "load_json_file",
    "load_yaml",
    "load_yaml_file",
    "load_yaml_text",
    "options_owner",
    "read_text_file",
    "run_options",
    "clip",
    "short_repr",
    "validate_config",
    "validate_model",
]


def load_yaml(path: str | Path) -> Any:
    """Read a YAML config file (see :func:`load_yaml_file`)."""
    return load_yaml_file(path)


class StageConfig(BaseModel):
    """``{type: NAME, ...options}``; the options are validated by the plugin's own model."""

    model_config = ConfigDict(extra="allow", frozen=True)
    type: str

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class PreprocessConfig(StrictModel):
    """Paper §5, first half: fast digital inpainting of missing depth before the estimator and
    scorer see the frame (contrast emphasis is the estimator's own input normalisation)."""

    inpaint: bool = True
    inpaint_iterations: int = Field(default=100, ge=1, le=10000)


class SceneConfig(StrictModel):
    """Which scene the backend builds: catalog ``items`` (or ``num_items`` drawn from ``split``),
    or a saved scene file ``load``."""

    mode: Literal["table", "bin"] = "table"
    items: list[str] = Field(default_factory=list, max_length=MAX_SCENE_ITEMS)
    split: Literal["train", "unknown"] = "unknown"
    num_items: int = Field(default=1, ge=1, le=MAX_SCENE_ITEMS)
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    load: str | None = Field(default=None, description="saved scene JSON to load instead")

    @field_validator("items")
    @classmethod
    def _known_items(cls, items: list[str]) -> list[str]:
        from .world.catalog import check_item_name

        for i, name in enumerate(items):
            check_item_name(name, f" (entry {i})")
        return items

    @model_validator(mode="after")
    def _no_ignored_keys(self) -> SceneConfig:
        """Refuse keys that the rest of the section makes meaningless (they were ignored without
        a word): ``num_items`` / ``split`` only choose the items drawn when ``items`` is empty
        (a ``split`` that is each listed item's own is accepted), and a saved scene file
        (``load``) brings its own items."""
        given = self.model_fields_set
        if self.load is not None:  # (its mode and seed are the file's too; `mode: bin` beside
            # it is tolerated, as configs long wrote the section's usual keys next to `load`)
            ignored = [k for k in ("items", "num_items", "split") if k in given]
            if ignored:
                raise ValueError(
                    f"load: a saved scene file brings its own items; "
                    f"{', '.join(f'scene.{k}' for k in ignored)} would be ignored, drop "
                    f"{'it' if len(ignored) == 1 else 'them'}"
                )
            return self
        if not self.items:
            return self
        if "num_items" in given and self.num_items != len(self.items):
            raise ValueError(
                f"num_items: {self.num_items} items are drawn from scene.split only when "
                f"scene.items is empty; scene.items lists {len(self.items)}, so drop one of them"
            )
        if "split" in given:
            from .world.catalog import get_item

            other = [n for n in self.items if get_item(n).split != self.split]
            if other:
                raise ValueError(
                    f"split: {self.split!r} only chooses the items drawn when scene.items is "
                    f"empty, and scene.items lists {other[0]!r} of split "
                    f"{get_item(other[0]).split!r}; drop scene.split or scene.items"
                )
        return self


class ExecuteConfig(StrictModel):
    enabled: bool = True
    force: float = Field(default=62.5, ge=10.0, le=125.0, description="grip force in N")


class OutputConfig(StrictModel):
    images: bool = True
    top_k: int = Field(default=5, ge=1, le=100)


class GripperConfig(StrictModel):
    """A parallel gripper in metres and newtons (defaults: Robotiq 2F-140)."""

    max_opening: float = Field(default=0.140, gt=0, le=1.0)
    min_opening: float = Field(default=0.0, ge=0)
    finger_width: float = Field(default=0.027, gt=0, le=1.0)
    finger_thickness: float = Field(default=0.010, gt=0, le=1.0)
    finger_length: float = Field(default=0.065, gt=0, le=1.0)
    grasp_depth: float = Field(default=0.020, gt=0, le=1.0)
    force_min: float = Field(default=10.0, gt=0, allow_inf_nan=False)
    force_max: float = Field(default=125.0, gt=0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _ranges(self) -> GripperConfig:
        if self.min_opening >= self.max_opening:
            raise ValueError(
                f"min_opening ({self.min_opening} m) must be smaller than max_opening "
                f"({self.max_opening} m)"
            )
        if self.force_min > self.force_max:
            raise ValueError(
                f"force_min ({self.force_min} N) must not exceed force_max ({self.force_max} N)"
            )
        return self


class PipelineConfig(StrictModel):
    """The whole pipeline: one stage per family plus scene, preprocessing and output settings."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    #: None (or ``{type: none}``): perception only, no simulator (``execute.enabled: false``).
    backend: StageConfig | None = None
    sensor: StageConfig
    estimator: StageConfig | None = None
    scorer: StageConfig
    scene: SceneConfig = Field(default_factory=SceneConfig)
    preprocess: PreprocessConfig = Field(default_factory=PreprocessConfig)
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    execute: ExecuteConfig = Field(default_factory=ExecuteConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)

    @field_validator("backend", mode="before")
    @classmethod
    def _no_backend(cls, v: Any) -> Any:
        if isinstance(v, dict) and v.get("type") == "none":
            if len(v) > 1:
                raise ValueError(
                    f"backend type 'none' takes no options, got {sorted(k for k in v if k != 'type')}"
                )
            return None
        return v


def load_config(path: str | Path, registry: Any = None) -> PipelineConfig:
    """Load and fully validate a pipeline config: stage names and their options, the scene
    (catalog items, a saved scene file), the gripper's ranges and the grip force.

    ``registry`` defaults to the process-wide plugin registry.
    """
    data = load_yaml_file(path, what="config file")
    return validate_config(data, source=str(path), registry=registry)


def validate_config(data: Any, *, source: str = "<config>", registry: Any = None) -> PipelineConfig:
    """Validate config ``data`` (a mapping) as :func:`load_config` does; ``source`` names it."""
    from .plugins import get_registry

    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: top level must be a mapping of sections "
            f"(backend, sensor, estimator, scorer, ...), got {type(data).__name__}"
        )
    cfg = _expand_preset(validate_model(PipelineConfig, data, where=f"{source}: "))
    reg = registry if registry is not None else get_registry()
    errors: list[UserError] = []  # every stage's, in one line (review 29: only the first's)
    for section, family in _STAGE_FAMILIES.items():
        stage: StageConfig | None = getattr(cfg, section)
        if stage is not None:
            try:
                _check_stage(section, family, stage, source, reg)
            except UserError as e:
                errors.append(e)
    if errors:
        raise joined(errors, source)
    if cfg.backend is None:
        _check_without_backend(cfg, source, reg)
    else:
        sensor = reg.get("sensors", cfg.sensor.type, where=f"{source}: sensor.type")
        if getattr(sensor.factory, "recorded", False):
            raise ConfigError(
                f"{source}: sensor.type: {cfg.sensor.type!r} replays recorded images, which do not "
                f"show the scene of backend {cfg.backend.type!r} (a grasp planned on them would be "
                "executed in an unrelated scene); for recorded images set `backend: {type: none}` "
                "and `execute: {enabled: false}`, with the simulator use a simulated sensor, e.g. "
                "`sensor: {type: sr305}`"
            )
    scorer = reg.get("grasp_scorers", cfg.scorer.type, where=f"{source}: scorer.type")
    if cfg.estimator is None and getattr(scorer.factory, "needs_stiffness", False):
        raise ConfigError(
            f"{source}: scorer.type: {cfg.scorer.type!r} ranks grasps by a stiffness map, and the "
            "config has no estimator; add one (e.g. `estimator: {type: pix2stiffness}`, or "
            "`{type: ground_truth}` in simulation) or use the stiffness-blind scorer 'fge'"
        )
    g, force = cfg.gripper, cfg.execute.force
    if not g.force_min <= force <= g.force_max:
        raise ConfigError(
            f"{source}: execute.force: {force} N is outside the gripper's force range "
            f"{g.force_min}-{g.force_max} N (gripper.force_min / gripper.force_max)"
        )
    if cfg.scene.load is not None:
        check_scene_file(cfg.scene.load, where=f"{source}: scene.load")
    return cfg


#: The options that ``evaluate grasps`` fills in from the run, for a scorer that asks for them.
RUN_OPTIONS = ("mode", "contact_source")


def run_options(reg: Any, who: str) -> frozenset[str]:
    """The names of :data:`RUN_OPTIONS` that scorer ``reg``'s factory asks for with its
    ``run_options`` attribute: a tuple / list / set of them, or one of them as a string (like
    ``__slots__``); absent is none. Anything else is refused as the plugin's bug (exit status 1,
    as a factory that cannot satisfy its Protocol): ``who`` names the stage. (``evaluate
    grasps`` fills them in; ``validate`` and ``run`` check them, review 29.)"""
    value = getattr(reg.factory, "run_options", ())
    names = (value,) if isinstance(value, str) else value
    if isinstance(names, list | tuple | set | frozenset) and all(
        isinstance(n, str) and n in RUN_OPTIONS for n in names
    ):
        return frozenset(names)
    raise StageError(
        f"{who}: its factory's run_options = {value!r} is not one of "
        f"{', '.join(map(repr, RUN_OPTIONS))} or a tuple of them, e.g. run_options = "
        f"{RUN_OPTIONS!r} (docs/plugins.md)"[:400],
        exit_code=1,
    )


def options_owner(entry: Any, registry: Any) -> str:
    """What an option error names as the stage whose options they are, as ``detect`` names
    the scorer of an option: ``estimator 'mine', plugin mine (gentlegrasp-mine 0.1.0)`` (review
    29: ``validate``, ``run`` and ``evaluate``'s YAML files named only the key), for
    :func:`validate_model`'s ``owner``, which puts it in the message's one parenthesised group
    (review 31 D3)."""
    kind = _FAMILY_SECTION.get(entry.family, entry.family)
    return f"{kind} {entry.name!r}, {registry.describe(entry)}"


def _check_stage(section: str, family: str, stage: StageConfig, source: str, reg: Any) -> None:
    """The config's stage ``section``: a registered type, its options (the error names the
    stage and its plugin, as ``detect`` names the scorer of an option: ``(estimator 'NAME',
    plugin P (DIST VERSION))``) and what its factory declares, checked by the functions the
    commands use: its Protocol (:func:`check_protocol`), ``needs_ground_truth``
    (:func:`gentlegrasp.truth.needs_ground_truth`) and a scorer's ``run_options`` (as
    ``evaluate grasps`` reads them): a bad declaration is the plugin's bug, exit status 1."""
    from .truth import needs_ground_truth

    entry = reg.get(family, stage.type, where=f"{source}: {section}.type")
    owner = options_owner(entry, reg)
    if entry.config is not None:
        validate_model(entry.config, stage.options, where=f"{source}: {section}", owner=owner)
    elif stage.options:
        raise ConfigError(
            f"{source}: {section}: {stage.type!r} takes no options, got "
            f"{sorted(stage.options)} ({owner})"
        )
    who = f"{source}: {section} {stage.type!r} ({reg.describe(entry)})"
    check_protocol(family, entry, who)
    needs_ground_truth(entry.factory, who)
    if family == "grasp_scorers":
        run_options(entry, who)


def _expand_preset(cfg: PipelineConfig) -> PipelineConfig:
    """``scorer: {type: PRESET, ...}`` for a reserved preset name (``eq8``, ``rerank``,
    ``stability``; see :func:`gentlegrasp.plugins.reserved_name`) -> the preset's scorer with
    the preset's options, overridden by the given ones, as in ``evaluate grasps`` and ``demo``.
    ``mode`` and ``contact_source`` stay the scorer's own defaults unless given (one grasp,
    as in any config)."""
    from .plugins import reserved_name
    from .presets import SCORER_PRESETS

    name = cfg.scorer.type
    if not reserved_name("grasp_scorers", name):
        return cfg
    stage = StageConfig.model_validate({**SCORER_PRESETS[name], **cfg.scorer.options})
    return cfg.model_copy(update={"scorer": stage})


def check_protocol(family: str, entry: Any, who: str) -> None:
    """Refuse a stage of ``family`` whose factory is a class that certainly lacks a member of
    the family's Protocol (:func:`gentlegrasp.protocols.known_missing`): ``run`` would refuse
    what it builds, with the same message (``who``: the stage and its plugin) and exit status 1."""
    from . import protocols

    proto = {
        "backends": protocols.Backend,
        "sensors": protocols.Sensor,
        "stiffness_estimators": protocols.StiffnessEstimator,
        "grasp_scorers": protocols.GraspScorer,
    }.get(family)
    missing = protocols.known_missing(proto, entry.factory) if proto is not None else []
    if missing:
        what = f"its factory is the class {entry.factory.__name__}"
        raise protocols.unsatisfied(who, what, proto, missing)


def _check_without_backend(cfg: PipelineConfig, source: str, reg: Any) -> None:
    """A config without a simulator (perception only) cannot execute grasps, render through
    the backend (sensor ``sr305``), use ground-truth stiffness or segmentation (stages, a
    sensor, estimator or scorer, whose factory sets ``needs_backend = True``, an oracle: an estimator or scorer whose factory says
    ``needs_ground_truth = True``, or scorer options set to ``'segmentation'``)."""
    from .truth import needs_ground_truth

    how = "(no backend: perception only; give a simulator backend, e.g. `backend: {type: pybullet}`"
    if cfg.execute.enabled:
        raise ConfigError(
            f"{source}: execute.enabled: executing a grasp needs a simulator backend; without "
            "one (perception only) set `execute: {enabled: false}`"
        )
    alts = {
        "sensor": "use sensor `files` to replay recorded images",
        "estimator": "use an estimator that works on images, e.g. pix2stiffness",
        "scorer": "use a scorer that works on images, e.g. fge",
    }
    for section, family in (
        ("sensor", "sensors"),
        ("estimator", "stiffness_estimators"),
        ("scorer", "grasp_scorers"),  # a scorer's declaration too (was not read: left alone)
    ):
        stage = getattr(cfg, section)
        if stage is None:
            continue
        entry = reg.get(family, stage.type, where=f"{source}: {section}.type")
        if getattr(entry.factory, "needs_backend", section == "sensor"):
            alt = alts[section]
            raise ConfigError(
                f"{source}: {section}.type: {stage.type!r} needs a simulator backend {how}, "
                f"or {alt})"
            )
    for section, family in (("estimator", "stiffness_estimators"), ("scorer", "grasp_scorers")):
        stage = getattr(cfg, section)
        entry = None if stage is None else reg.get(family, stage.type, where=section)
        if entry is not None and needs_ground_truth(entry.factory, section):  # review 29
            alt = "an estimator that works on images, e.g. pix2stiffness"
            raise ConfigError(
                f"{source}: {section}.type: {stage.type!r} is an oracle (its factory says "
                "needs_ground_truth = True) and the ground truth comes from the simulator "
                f"{how}, or use {alt if section == 'estimator' else 'a scorer, e.g. fge'})"
            )
    for key, value in cfg.scorer.options.items():
        if value == "segmentation":
            raise ConfigError(
                f"{source}: scorer.{key}: 'segmentation' needs the simulator's segmentation "
                f"image {how}, or set scorer.{key}: depth / all)"
            )


def check_scene_file(path: str | Path, *, where: str = "") -> Any:
    """Check a saved scene file like an inline scene section; see
    :func:`gentlegrasp.world.scene.check_scene_file`."""
    from .world.scene import check_scene_file as check

    return check(path, where=where)


_STAGE_FAMILIES = {
    "backend": "backends",
    "sensor": "sensors",
    "estimator": "stiffness_estimators",
    "scorer": "grasp_scorers",
}
#: family -> the config section, which is how messages name a stage of it ("estimator", ...)
_FAMILY_SECTION = {family: section for section, family in _STAGE_FAMILIES.items()}
