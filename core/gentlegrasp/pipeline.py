"""The pipeline: backend.reset -> sensor.capture -> preprocess -> estimator -> scorer -> execute.

It talks to the Protocols of :mod:`gentlegrasp.protocols` only and builds every stage by name
through the plugin registry, so any plugin can stand in for any stage.
"""

from __future__ import annotations

import dataclasses
import json
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import PipelineConfig
from .io import atomic_write_bytes, atomic_write_text, write_png
from .plugins import Registry, get_registry
from .preprocess import inpaint_depth
from .protocols import Backend, GraspScorer, Sensor, StiffnessEstimator
from .types import (
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    SceneSpec,
    SceneState,
    StiffnessMap,
)

__all__ = ["Pipeline", "PipelineResult"]


@dataclass
class PipelineResult:
    """Everything one run produced."""

    scene: SceneState
    frame: Frame
    frame_preprocessed: Frame
    stiffness: StiffnessMap | None
    candidates: list[GraspCandidate]
    outcome: GraspOutcome | None
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def chosen(self) -> GraspCandidate | None:
        return self.candidates[0] if self.candidates else None

    def to_dict(self, *, top_k: int = 5) -> dict[str, Any]:
        return {
            "format": "gentlegrasp.result/1",
            "scene": self.scene.to_dict(),
            "num_candidates": len(self.candidates),
            "candidates": [c.to_dict() for c in self.candidates[:top_k]],
            "chosen": self.chosen.to_dict() if self.chosen else None,
            "outcome": self.outcome.to_dict() if self.outcome else None,
            "timings_s": self.timings_s,
            "frame_meta": self.frame.meta,
        }


def _check(obj: Any, proto: type, section: str, name: str) -> Any:
    if not isinstance(obj, proto):
        missing = [m for m in dir(proto) if not m.startswith("_") and not hasattr(obj, m)]
        raise TypeError(
            f"{section} {name!r} built {type(obj).__name__}, which does not satisfy "
            f"{proto.__name__} (missing: {', '.join(missing) or '?'})"
        )
    return obj


class Pipeline:
    """A composed pipeline. Build with :meth:`from_config`; use as a context manager or call
    :meth:`close` to free the backend."""

    def __init__(
        self,
        *,
        backend: Backend,
        sensor: Sensor,
        estimator: StiffnessEstimator | None,
        scorer: GraspScorer,
        gripper: GripperSpec,
        config: PipelineConfig,
    ) -> None:
        self.backend, self.sensor, self.estimator, self.scorer = backend, sensor, estimator, scorer
        self.gripper, self.config = gripper, config

    @classmethod
    def from_config(
        cls, cfg: PipelineConfig, *, registry: Registry | None = None, source: str = "config"
    ) -> Pipeline:
        reg = registry or get_registry()

        def build(section: str, family: str, proto: type) -> Any:
            stage = getattr(cfg, section)
            obj = reg.create(family, stage.type, stage.options, where=f"{source}: {section}")
            return _check(obj, proto, section, stage.type)

        estimator = (
            build("estimator", "stiffness_estimators", StiffnessEstimator)
            if cfg.estimator
            else None
        )
        scorer = build("scorer", "grasp_scorers", GraspScorer)
        sensor = build("sensor", "sensors", Sensor)
        backend = build("backend", "backends", Backend)
        gripper = GripperSpec(**cfg.gripper.model_dump())
        return cls(
            backend=backend,
            sensor=sensor,
            estimator=estimator,
            scorer=scorer,
            gripper=gripper,
            config=cfg,
        )

    def __enter__(self) -> Pipeline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.backend.close()

    def scene_request(self) -> SceneSpec | SceneState:
        sc = self.config.scene
        if sc.load:
            return SceneState.load(sc.load)
        return SceneSpec(
            mode=sc.mode,
            items=tuple(sc.items),
            split=sc.split,
            num_items=sc.num_items,
            seed=sc.seed,
        )

    def preprocess(self, frame: Frame) -> Frame:
        pp = self.config.preprocess
        if not pp.inpaint:
            return frame
        return frame.replace(depth=inpaint_depth(frame.depth, iterations=pp.inpaint_iterations))

    def run(self, *, execute: bool | None = None) -> PipelineResult:
        timings: dict[str, float] = {}

        @contextmanager
        def timed(name: str):
            t = time.perf_counter()
            yield
            timings[name] = round(time.perf_counter() - t, 6)

        with timed("reset"):
            state = self.backend.reset(self.scene_request())
        with timed("capture"):
            frame = self.sensor.capture(self.backend)
        with timed("preprocess"):
            frame_pp = self.preprocess(frame)
        stiffness = None
        if self.estimator is not None:
            with timed("estimate"):
                stiffness = self.estimator.estimate(frame_pp)
            if stiffness.shape != frame.shape:
                raise ValueError(
                    f"estimator returned a {stiffness.shape} stiffness map for a {frame.shape} frame"
                )
        with timed("score"):
            cands = self.scorer.score(frame_pp, stiffness, self.gripper)
        outcome = None
        do_exec = self.config.execute.enabled if execute is None else execute
        if do_exec and cands:
            with timed("execute"):
                outcome = self.backend.execute(
                    cands[0], force=self.gripper.check_force(self.config.execute.force)
                )
        return PipelineResult(state, frame, frame_pp, stiffness, cands, outcome, timings)

    def write(self, result: PipelineResult, out_dir: str | Path) -> Path:
        """Write ``result.json`` and pictures into ``out_dir``; returns the JSON path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        d = result.to_dict(top_k=self.config.output.top_k)
        d["config"] = self.config.model_dump(mode="json")
        if self.config.output.images:
            d["images"] = write_result_images(
                result, out, self.gripper, top_k=self.config.output.top_k
            )
        d["frame"] = "frame.npz"
        write_frame(out / "frame.npz", result.frame, result.stiffness)
        d["gripper"] = dataclasses.asdict(self.gripper)
        path = out / "result.json"
        atomic_write_text(path, json.dumps(d, indent=1))
        return path


def write_frame(path: Path, frame: Frame, stiffness: StiffnessMap | None = None) -> None:
    """Save a frame's arrays (and the estimated stiffness) as a plain ``.npz`` (no pickles):
    ``rgb``, ``depth`` (m, NaN missing), ``K`` (3x3), ``size`` (W, H), ``T_world_cam`` and, when
    present, ``segmentation``, ``stiffness_gt``, ``stiffness``."""
    import io

    arrays = {
        "rgb": frame.rgb,
        "depth": frame.depth,
        "K": frame.intrinsics.matrix,
        "size": np.array([frame.intrinsics.width, frame.intrinsics.height]),
        "T_world_cam": frame.T_world_cam,
    }
    for name in ("segmentation", "stiffness_gt"):
        if getattr(frame, name) is not None:
            arrays[name] = getattr(frame, name)
    if stiffness is not None:
        arrays["stiffness"] = stiffness.values
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def px_per_m(frame: Frame, depth: float) -> float:
    """Image scale (pixels per metre) at camera depth ``depth``."""
    return float(frame.intrinsics.fx / max(depth, 1e-6))


def write_result_images(
    result: PipelineResult, out: Path, gripper: GripperSpec, *, top_k: int = 5
) -> dict[str, str]:
    from . import viz

    f = result.frame
    names: dict[str, str] = {}

    def put(name: str, img: np.ndarray) -> np.ndarray:
        write_png(out / f"{name}.png", img)
        names[name] = f"{name}.png"
        return img

    rgb = put("rgb", f.rgb)
    depth = put("depth", viz.colorize_depth(f.depth))
    panels, titles = [rgb, depth], ["RGB", "depth (SR305)"]
    if result.stiffness is not None:
        panels.append(
            put(
                "stiffness",
                viz.colorize_stiffness(
                    result.stiffness.values,
                    f.segmentation > 0 if f.segmentation is not None else None,
                ),
            )
        )
        titles.append(f"stiffness ({result.stiffness.source})")
    if f.stiffness_gt is not None:
        panels.append(put("stiffness_gt", viz.colorize_stiffness(f.stiffness_gt)))
        titles.append("stiffness (ground truth)")
    cands = result.candidates[:top_k]
    if cands:
        scales = [px_per_m(f, c.depth) for c in cands]
        g = viz.draw_grasps(
            viz.colorize_depth(result.frame_preprocessed.depth),
            cands,
            px_per_m=scales,
            finger_width=gripper.finger_width,
            finger_thickness=gripper.finger_thickness,
        )
        panels.append(put("grasps", g))
        titles.append("grasps (red = chosen)")
    put("overview", viz.panel_row(panels, titles))
    return names
