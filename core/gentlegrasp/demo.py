"""``gentlegrasp demo``: the paper's single-object evaluation (§4.2, Table 2, Figure 6).

For every unknown item, one scene with the item on a table: SR305 capture (noisy depth) ->
inpainting -> stiffness estimator (pix2stiffness by default) -> the proposed scorer
(``stiffness_fge``) and the baseline (``fge``) -> the mean of ground-truth stiffness under each
chosen grasp (eqs 13-14), optionally the deformation rate when the grasp is executed (eq 15).
Prints a Table-2-like table and writes a Figure-6-like picture.
"""

from __future__ import annotations

import json
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .config import PipelineConfig, StageConfig, load_yaml, validate_config, validate_model
from .io import atomic_write_text, write_png
from .metrics import mean_of_stiffness
from .pipeline import Pipeline, px_per_m
from .plugins import Registry, get_registry
from .protocols import GraspScorer
from .types import SceneSpec

__all__ = ["DemoConfig", "default_demo_config", "run_demo"]


class DemoConfig(PipelineConfig):
    """A pipeline config plus the ``baseline`` scorer it is compared with."""

    baseline: StageConfig


def default_demo_config() -> dict[str, Any]:
    text = resources.files("gentlegrasp.configs").joinpath("demo.yaml").read_text()
    import yaml

    return yaml.safe_load(text)


def load_demo_config(
    path: str | Path | None, overrides: dict[str, Any], registry: Registry
) -> DemoConfig:
    data = default_demo_config() if path is None else load_yaml(path)
    source = "demo defaults" if path is None else str(path)
    if not isinstance(data, dict):
        data = {}
    for section, value in overrides.items():
        data[section] = {**data.get(section, {}), **value} if isinstance(value, dict) else value
    baseline = data.pop("baseline", {"type": "fge"})
    validate_config(data, source=source, registry=registry)
    cfg = validate_model(DemoConfig, {**data, "baseline": baseline}, where=f"{source}: ")
    registry.get("grasp_scorers", cfg.baseline.type, where=f"{source}: baseline.type")
    return cfg  # type: ignore[return-value]


def run_demo(
    *,
    out: str | Path,
    config: str | Path | None = None,
    backend: str | None = None,
    items: list[str] | None = None,
    seed: int | None = None,
    execute: bool | None = None,
    checkpoint: str | None = None,
    registry: Registry | None = None,
    echo: Any = print,
) -> dict[str, Any]:
    """Run the demo; returns the summary written to ``out/demo.json``."""
    from .world import item_names, validate_item_names

    reg = registry or get_registry()
    overrides: dict[str, Any] = {}
    if backend:
        overrides["backend"] = {"type": backend}
    if seed is not None:
        overrides["scene"] = {"seed": seed}
    if execute is not None:
        overrides["execute"] = {"enabled": execute}
    if checkpoint:
        overrides["estimator"] = {"checkpoint": checkpoint}
    cfg = load_demo_config(config, overrides, reg)
    names = list(items) if items else item_names(cfg.scene.split)
    validate_item_names(names)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    t_start = time.perf_counter()
    rows: list[dict[str, Any]] = []
    figure_cols: list[list[np.ndarray]] = []
    pipe = Pipeline.from_config(cfg, registry=reg, source="demo")
    baseline: GraspScorer = reg.create(
        "grasp_scorers", cfg.baseline.type, cfg.baseline.options, where="demo: baseline"
    )
    try:
        for i, name in enumerate(names):
            t0 = time.perf_counter()
            pipe.backend.reset(
                SceneSpec(mode=cfg.scene.mode, items=(name,), seed=cfg.scene.seed + i)
            )
            frame = pipe.sensor.capture(pipe.backend)
            frame_pp = pipe.preprocess(frame)
            S = pipe.estimator.estimate(frame_pp) if pipe.estimator is not None else None
            chosen = {}
            for label, scorer in (("proposed", pipe.scorer), ("baseline", baseline)):
                cands = scorer.score(frame_pp, S, pipe.gripper)
                c = cands[0] if cands else None
                row: dict[str, Any] = {
                    "grasp": c.to_dict() if c else None,
                    "mean_of_stiffness": None,
                }
                if c is not None and frame.stiffness_gt is not None:
                    row["mean_of_stiffness"] = mean_of_stiffness(
                        c,
                        frame.stiffness_gt,
                        px_per_m=px_per_m(frame, c.depth),
                        finger_width=pipe.gripper.finger_width,
                    )
                if c is not None and cfg.execute.enabled:
                    pipe.backend.reset(
                        SceneSpec(mode=cfg.scene.mode, items=(name,), seed=cfg.scene.seed + i)
                    )
                    o = pipe.backend.execute(c, force=cfg.execute.force)
                    row["outcome"] = o.to_dict()
                chosen[label] = (c, row)
            rows.append(
                {
                    "item": name,
                    "proposed": chosen["proposed"][1],
                    "baseline": chosen["baseline"][1],
                    "seconds": round(time.perf_counter() - t0, 3),
                }
            )
            figure_cols.append(
                _figure_column(
                    frame,
                    frame_pp,
                    S,
                    chosen["proposed"][0],
                    chosen["baseline"][0],
                    pipe.gripper,
                    name,
                )
            )
            _echo_row(echo, rows[-1])
    finally:
        pipe.close()

    summary = _summarise(rows)
    est_name = cfg.estimator.type if cfg.estimator else "no estimator"
    fig = _assemble_figure(figure_cols, est_name, cfg.scorer.type, cfg.baseline.type)
    write_png(out / "figure6.png", fig)
    result = {
        "format": "gentlegrasp.demo/1",
        "config": cfg.model_dump(mode="json"),
        "items": rows,
        "summary": summary,
        "seconds": round(time.perf_counter() - t_start, 2),
        "figure": "figure6.png",
    }
    atomic_write_text(out / "demo.json", json.dumps(result, indent=1))
    return result


def _fmt(x: float | None, spec: str = ".4f") -> str:
    return "n/a" if x is None else format(x, spec)


def _echo_row(echo: Any, row: dict[str, Any]) -> None:
    p, b = row["proposed"], row["baseline"]
    msg = f"{row['item']:>14}: mean of stiffness  proposed {_fmt(p['mean_of_stiffness'])}  fge {_fmt(b['mean_of_stiffness'])}"
    if "outcome" in p or "outcome" in b:
        dp = (p.get("outcome") or {}).get("deformation_rate_pct")
        db = (b.get("outcome") or {}).get("deformation_rate_pct")
        msg += f"   deformation rate  proposed {_fmt(dp, '.2f')} %  fge {_fmt(db, '.2f')} %"
    echo(msg)


def _mean(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return float(np.mean(v)) if v else None


def _summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for label in ("proposed", "baseline"):
        out[label] = {
            "mean_of_stiffness": _mean([r[label]["mean_of_stiffness"] for r in rows]),
            "deformation_rate_pct": _mean(
                [(r[label].get("outcome") or {}).get("deformation_rate_pct") for r in rows]
            ),
            "success_rate": _mean(
                [
                    float(r[label]["outcome"]["success"])
                    for r in rows
                    if r[label].get("outcome") is not None
                ]
            ),
        }
    return out


def _figure_column(frame, frame_pp, S, c_prop, c_base, gripper, name: str) -> list[np.ndarray]:
    from . import viz

    top = viz.colorize_depth(frame_pp.depth)
    cands, colors = [], []
    if c_base is not None:
        cands.append(c_base)
        colors.append((40, 90, 255))  # blue = FGE
    if c_prop is not None:
        cands.append(c_prop)
        colors.append((255, 30, 30))  # red = proposed
    if cands:
        top = viz.draw_grasps(
            top,
            cands,
            px_per_m=[px_per_m(frame, c.depth) for c in cands],
            finger_width=gripper.finger_width,
            finger_thickness=gripper.finger_thickness,
            colors=colors,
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
    cols: list[list[np.ndarray]], estimator: str, scorer: str, baseline: str
) -> np.ndarray:
    from . import viz

    rows = []
    titles = [
        f"grasps on inpainted depth (red: {scorer}, blue: {baseline})",
        f"estimated stiffness ({estimator})",
        "ground-truth stiffness",
    ]
    for r, title in enumerate(titles):
        row = viz.panel_row([c[r] for c in cols])
        rows.append(viz.label(row, title))
    width = max(r.shape[1] for r in rows)
    rows = [
        np.hstack([r, np.full((r.shape[0], width - r.shape[1], 3), 255, np.uint8)]) for r in rows
    ]
    return np.vstack(rows)
