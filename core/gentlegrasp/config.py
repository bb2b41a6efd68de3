"""YAML pipeline configs, validated with pydantic; every error names the file, key path, value
and what is allowed, and never shows a traceback.

Input files are read through :func:`load_yaml_file` / :func:`load_json_file`, which bound what a
hostile file can cost: at most :data:`MAX_FILE_BYTES` bytes are read, nesting deeper than
:data:`MAX_DEPTH` and alias expansion beyond :data:`MAX_NODES` nodes are refused, duplicate
mapping keys are errors, and values echoed in messages are truncated.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .errors import ConfigError
from .io import MAX_DEPTH, MAX_FILE_BYTES, load_json_file, read_text_file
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
    "ExecuteConfig",
    "GripperConfig",
    "OutputConfig",
    "PipelineConfig",
    "PreprocessConfig",
    "SceneConfig",
    "StageConfig",
    "format_validation_error",
    "load_config",
    "load_json_file",
    "load_yaml",
    "load_yaml_file",
    "read_text_file",
    "clip",
    "short_repr",
    "validate_config",
    "validate_model",
]

#: Most YAML nodes after alias expansion ("billion laughs" protection).
MAX_NODES = 100_000


# ---------------------------------------------------------------------------- bounded file input
# libyaml's parser when present: the pure-Python one needs ~20 s for a 1 MiB list of numbers.
_SafeLoader: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _StrictLoader(_SafeLoader):  # type: ignore[misc, valid-type]
    """SafeLoader that refuses duplicate mapping keys (YAML says keys are unique; PyYAML keeps
    the last silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:
                continue  # unhashable key: SafeLoader reports it below
            if first is not None:
                m = key_node.start_mark
                raise ConfigError(
                    f"{getattr(self, 'gg_path', '<yaml>')}: duplicate key {short_repr(key)} at "
                    f"line {m.line + 1} (first given at line {first.start_mark.line + 1}); "
                    "each key may appear once"
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)


def _yaml_error(p: str, exc: yaml.YAMLError, text: str = "") -> ConfigError:
    mark = getattr(exc, "problem_mark", None)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    if isinstance(exc, yaml.reader.ReaderError):  # a forbidden character: no mark, a position
        line = text[: exc.position].count("\n") + 1
        col = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        at = f" at line {line}, column {col}"
        return ConfigError(
            f"{p}: YAML syntax error{at}: unacceptable character {exc.character!r} "
            "(control characters are not allowed)"
        )
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    context = getattr(exc, "context", None)
    what = f"{problem} ({context})" if context else str(problem)
    return ConfigError(f"{p}: YAML syntax error{at}: {clip(what, 240)}")


def _check_events(p: str, text: str) -> None:
    """Refuse nesting deeper than MAX_DEPTH (the composer recurses per level) and more than
    MAX_NODES values, before anything is composed (the parser itself is iterative)."""
    depth = nodes = 0
    for ev in yaml.parse(text, Loader=_StrictLoader):
        if isinstance(ev, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                m = ev.start_mark
                raise ConfigError(
                    f"{p}: nested deeper than {MAX_DEPTH} levels at line {m.line + 1}, "
                    f"column {m.column + 1}"
                )
        elif isinstance(ev, yaml.CollectionEndEvent):
            depth -= 1
            continue
        elif not isinstance(ev, yaml.NodeEvent):
            continue
        nodes += 1
        if nodes > MAX_NODES:
            raise ConfigError(f"{p}: more than {MAX_NODES} values; this is not a config file")


def _check_expansion(p: str, root: yaml.Node) -> None:
    """Refuse recursive aliases and documents that alias-expand beyond MAX_NODES nodes."""
    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        nid = id(node)
        children: list[yaml.Node]
        if isinstance(node, yaml.MappingNode):
            children = [n for kv in node.value for n in kv]
        elif isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        else:
            children = []
        if done:
            active.discard(nid)
            total = 1 + sum(size[id(c)] for c in children)
            if total > MAX_NODES:
                m = node.start_mark
                raise ConfigError(
                    f"{p}: expands to more than {MAX_NODES} values through aliases "
                    f"(at line {m.line + 1}); write the values out or use fewer aliases"
                )
            size[nid] = total
            continue
        if nid in size:
            continue
        active.add(nid)
        stack.append((node, True))
        for c in children:
            if id(c) in active:
                m = c.start_mark
                raise ConfigError(f"{p}: recursive alias at line {m.line + 1}")
            if id(c) not in size:
                stack.append((c, False))


def load_yaml_file(path: str | Path, *, what: str = "config file") -> Any:
    """Read one YAML document safely and return plain Python data (``None`` when empty).

    Bounded: at most :data:`MAX_FILE_BYTES` bytes, :data:`MAX_DEPTH` levels of nesting and
    :data:`MAX_NODES` nodes after alias expansion; duplicate keys are refused. Every problem is
    a one-line :class:`ConfigError` naming the file (and line where known). ``what`` names the
    kind of file in messages (e.g. ``"detect config"``).
    """
    p = str(path)
    text = read_text_file(path, what=what)
    try:
        _check_events(p, text)
        loader = _StrictLoader(text)
        loader.gg_path = p  # type: ignore[attr-defined]
        try:
            root = loader.get_single_node()
            if root is None:
                return None
            _check_expansion(p, root)
            return loader.construct_document(root)
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise _yaml_error(p, exc, text) from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply (at most {MAX_DEPTH} levels)") from None
    except (ValueError, OverflowError, TypeError) as exc:  # e.g. an int of 5000 digits, bad date
        raise ConfigError(f"{p}: invalid value in the {what}: {clip(str(exc))}") from None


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
    items: list[str] = Field(default_factory=list, max_length=20)
    split: Literal["train", "unknown"] = "unknown"
    num_items: int = Field(default=1, ge=1, le=20)
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    load: str | None = Field(default=None, description="saved scene JSON to load instead")

    @field_validator("items")
    @classmethod
    def _known_items(cls, items: list[str]) -> list[str]:
        from .world.catalog import item_names

        known = item_names()  # shipped, item files, the user folder and plugins' item sets
        for i, name in enumerate(items):
            if name not in known:
                close = difflib.get_close_matches(name[:100], known, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else "."
                raise ValueError(
                    f"unknown catalog item {short_repr(name)} (entry {i}){hint} "
                    f"Known items: {', '.join(known)}. (`gentlegrasp items` lists them.)"
                )
        return items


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
    cfg = validate_model(PipelineConfig, data, where=f"{source}: ")
    reg = registry if registry is not None else get_registry()
    for section, family in _STAGE_FAMILIES.items():
        stage: StageConfig | None = getattr(cfg, section)
        if stage is None:
            continue
        entry = reg.get(family, stage.type, where=f"{source}: {section}.type")
        if entry.config is not None:
            validate_model(entry.config, stage.options, where=f"{source}: {section}")
        elif stage.options:
            raise ConfigError(
                f"{source}: {section}: {stage.type!r} takes no options, got {sorted(stage.options)}"
            )
    if cfg.backend is None:
        _check_without_backend(cfg, source, reg)
    g, force = cfg.gripper, cfg.execute.force
    if not g.force_min <= force <= g.force_max:
        raise ConfigError(
            f"{source}: execute.force: {force} N is outside the gripper's force range "
            f"{g.force_min}-{g.force_max} N (gripper.force_min / gripper.force_max)"
        )
    if cfg.scene.load is not None:
        check_scene_file(cfg.scene.load, where=f"{source}: scene.load")
    return cfg


def _check_without_backend(cfg: PipelineConfig, source: str, reg: Any) -> None:
    """A config without a simulator (perception only) cannot execute grasps, render through
    the backend (sensor ``sr305``), use ground-truth stiffness or segmentation (stages whose
    factory sets ``needs_backend = True``, or scorer options set to ``'segmentation'``)."""
    how = "(no backend: perception only; give a simulator backend, e.g. `backend: {type: pybullet}`"
    if cfg.execute.enabled:
        raise ConfigError(
            f"{source}: execute.enabled: executing a grasp needs a simulator backend; without "
            "one (perception only) set `execute: {enabled: false}`"
        )
    for section, family in (("sensor", "sensors"), ("estimator", "stiffness_estimators")):
        stage = getattr(cfg, section)
        if stage is None:
            continue
        entry = reg.get(family, stage.type, where=f"{source}: {section}.type")
        if getattr(entry.factory, "needs_backend", section == "sensor"):
            alt = (
                "use sensor `files` to replay recorded images"
                if section == "sensor"
                else "use an estimator that works on images, e.g. pix2stiffness"
            )
            raise ConfigError(
                f"{source}: {section}.type: {stage.type!r} needs a simulator backend {how}, "
                f"or {alt})"
            )
    for key, value in cfg.scorer.options.items():
        if value == "segmentation":
            raise ConfigError(
                f"{source}: scorer.{key}: 'segmentation' needs the simulator's segmentation "
                f"image {how}, or set scorer.{key}: depth / all)"
            )


def check_scene_file(path: str | Path, *, where: str) -> Any:
    """Check a saved scene file (``gentlegrasp.scene/1``) without building a simulator: a
    readable, bounded JSON file with a known mode, at least one item, catalog item names and
    4x4 rigid poses. Returns the :class:`~gentlegrasp.types.SceneState`."""
    from .types import SceneState
    from .world.scene import check_scene_state

    try:
        data = load_json_file(path, what="scene file (gentlegrasp.scene/1 JSON)")
        state = SceneState.from_dict(data, source=str(path))
        check_scene_state(state, source=str(path))
    except (ConfigError, ValueError) as exc:
        raise ConfigError(f"{where}: {clip(str(exc), 300)}") from None
    return state


_STAGE_FAMILIES = {
    "backend": "backends",
    "sensor": "sensors",
    "estimator": "stiffness_estimators",
    "scorer": "grasp_scorers",
}
