"""YAML pipeline configs, validated with pydantic; every error names the file, key path, value
and what is allowed, and never shows a traceback."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from .errors import ConfigError
from .validation import StrictModel, format_validation_error, validate_model

__all__ = [
    "ExecuteConfig",
    "OutputConfig",
    "PipelineConfig",
    "PreprocessConfig",
    "SceneConfig",
    "StageConfig",
    "format_validation_error",
    "load_config",
    "load_yaml",
    "validate_model",
]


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
    mode: Literal["table", "bin"] = "table"
    items: list[str] = Field(default_factory=list)
    split: Literal["train", "unknown"] = "unknown"
    num_items: int = Field(default=1, ge=1, le=20)
    seed: int = 0
    load: str | None = Field(default=None, description="saved scene JSON to load instead")


class ExecuteConfig(StrictModel):
    enabled: bool = True
    force: float = Field(default=62.5, ge=10.0, le=125.0, description="grip force in N")


class OutputConfig(StrictModel):
    images: bool = True
    top_k: int = Field(default=5, ge=1, le=100)


class GripperConfig(StrictModel):
    max_opening: float = Field(default=0.140, gt=0)
    min_opening: float = Field(default=0.0, ge=0)
    finger_width: float = Field(default=0.027, gt=0)
    finger_thickness: float = Field(default=0.010, gt=0)
    finger_length: float = Field(default=0.065, gt=0)
    grasp_depth: float = Field(default=0.020, gt=0)
    force_min: float = Field(default=10.0, gt=0)
    force_max: float = Field(default=125.0, gt=0)


class PipelineConfig(StrictModel):
    """The whole pipeline: one stage per family plus scene, preprocessing and output settings."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    backend: StageConfig
    sensor: StageConfig
    estimator: StageConfig | None = None
    scorer: StageConfig
    scene: SceneConfig = Field(default_factory=SceneConfig)
    preprocess: PreprocessConfig = Field(default_factory=PreprocessConfig)
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    execute: ExecuteConfig = Field(default_factory=ExecuteConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file; a missing file or a syntax error raises ConfigError naming the file."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: config file not found")
    if p.is_dir():
        raise ConfigError(f"{p}: is a directory, expected a YAML config file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (expected YAML)") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{p}: YAML syntax error{at}: {problem}") from None


def load_config(path: str | Path, registry: Any = None) -> PipelineConfig:
    """Load and fully validate a pipeline config (stage names and their options).

    ``registry`` defaults to the process-wide plugin registry.
    """
    data = load_yaml(path)
    return validate_config(data, source=str(path), registry=registry)


def validate_config(data: Any, *, source: str = "<config>", registry: Any = None) -> PipelineConfig:
    from .plugins import get_registry

    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: top level must be a mapping of sections, got {type(data).__name__}"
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
    _check_scene_items(cfg, source)
    return cfg


def _check_scene_items(cfg: PipelineConfig, source: str) -> None:
    """Every ``scene.items`` name is a catalog item (shipped, files, user folder, plugins)."""
    from .world.catalog import get_item

    for i, name in enumerate(cfg.scene.items):
        try:
            get_item(name)
        except ValueError as e:
            raise ConfigError(f"{source}: scene.items[{i}]: {e}") from None


_STAGE_FAMILIES = {
    "backend": "backends",
    "sensor": "sensors",
    "estimator": "stiffness_estimators",
    "scorer": "grasp_scorers",
}
