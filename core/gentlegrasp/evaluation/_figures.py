"""Figures of an evaluation run (matplotlib, Agg): Figure-8-like per-item deformation bars and a
Figure-6-like sheet of grasps on depth, estimated and ground-truth stiffness."""

from __future__ import annotations

import math
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure6", "figure8"]

#: Legend entries per column before the legend of figure8 / figure6 takes another column.
LEGEND_ROWS = 20
#: The legends' line under an oracle's label, as the tables explain it.
ORACLE_NOTE = "(oracle): handed the simulator's ground truth"


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    import io

    from ..io import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")  # the legend beside the plot
    atomic_write_bytes(path, buf.getvalue())


def figure8(summary: dict[str, Any], path: str | Path) -> Path:
    """Per-item deformation rate (eq 15, non-slipping contacts) of every (scorer, estimator),
    bars with bootstrap 95 % whiskers (none where the summary has no interval: fewer than 2
    scenes), plus the overall mean (like the paper's Figure 8)."""
    from .._palette import distinct_colours
    from ._summary import config_label

    plt = _plt()
    configs = summary["configs"]
    items = sorted({it for c in configs for it in c["per_item"]}) + ["all"]
    n = max(1, len(configs))
    width = 0.8 / n
    fig, ax = plt.subplots(figsize=(max(6.0, (0.6 + 0.12 * n) * len(items) + 1), 4.2))
    palette = distinct_colours(len(configs))
    x = np.arange(len(items))
    for k, c in enumerate(configs):
        vals, lo, hi = [], [], []
        for it in items:
            e = (c["overall"] if it == "all" else c["per_item"].get(it, {})).get(
                "deformation_rate_pct"
            )
            v = None if not e else e["value"]
            vals.append(np.nan if v is None else v)
            ok = v is not None and e["lo"] is not None  # no interval: no whisker
            lo.append(v - e["lo"] if ok else np.nan)
            hi.append(e["hi"] - v if ok else np.nan)
        ax.bar(
            x - 0.4 + width * (k + 0.5),
            vals,
            width,
            yerr=[lo, hi],
            capsize=2,
            color=np.array(palette[k][1]) / 255.0,
            edgecolor="0.25",  # the pale colours (white, mint) against the white paper
            linewidth=0.4,
            label=f"{config_label(c, 'scorer')} / {config_label(c, 'estimator')}",
        )
    ax.set_xticks(x)
    ax.set_xticklabels(items, rotation=30, ha="right")
    ax.set_ylabel("deformation rate (eq 15), %")
    ax.set_title(
        f"Deformation per item ({summary['mode']}, {summary['scenes']} scenes)\n"
        "95 % interval over scenes (no whisker: fewer than 2 scenes)",
        fontsize=10,
    )
    title = "scorer / estimator"
    if any(c.get("oracle") for c in configs):
        title += f"\n{ORACLE_NOTE}"
    ax.legend(  # outside the axes: over the bars it hid them (review 29 D6)
        fontsize=8,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0.0,
        ncol=math.ceil(n / LEGEND_ROWS),
        title=title,
        title_fontsize=8,
    )
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    _save(fig, path)
    plt.close(fig)
    return path


def figure6(
    scenes: list[dict[str, Any]],
    path: str | Path,
    *,
    scorers: list[str],
    estimators: list[str],
    finger_width: float,
    finger_thickness: float,
    oracle_scorers: Collection[str] = (),
    oracle_estimators: Collection[str] = (),
) -> Path:
    """A sheet with one column per scene: the chosen grasp of every scorer (first estimator)
    drawn on the inpainted depth, then every estimator's stiffness map, then the ground truth.

    Each entry of ``scenes``: ``{"scene": int, "title": str, "images": {depth, segmentation,
    stiffness_gt, est/LABEL, fx}, "grasps": {scorer: grasp record or None}}``. Each scorer has
    its colour of :func:`gentlegrasp._palette.distinct_colours`, named in the legend below the
    sheet; the labels of ``oracle_scorers`` / ``oracle_estimators`` (the stages handed the
    ground truth) are marked ``(oracle)`` as in the tables.
    """
    from matplotlib.patches import Patch

    from .. import viz
    from .._palette import distinct_colours
    from ..truth import oracle_label
    from ..types import GraspCandidate

    plt = _plt()
    palette = distinct_colours(len(scorers))
    rows = 2 + len(estimators)
    cols = max(1, len(scenes))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows), squeeze=False)
    for j, sc in enumerate(scenes):
        im = sc["images"]
        top = viz.colorize_depth(im["depth"])
        cands, colors, scales = [], [], []
        for k, label in enumerate(scorers):
            g = sc["grasps"].get(label)
            if not g:
                continue
            cands.append(
                GraspCandidate(
                    g["row"],
                    g["col"],
                    math.radians(g["angle_deg"]) % math.pi,
                    g["opening_mm"] / 1000.0,
                    g["depth_m"],
                    0.0,
                )  # fmt: skip
            )
            colors.append(palette[k][1])
            scales.append(float(im["fx"]) / max(g["depth_m"], 1e-6))
        if cands:
            top = viz.draw_grasps(
                top,
                cands[::-1],
                px_per_m=scales[::-1],
                finger_width=finger_width,
                finger_thickness=finger_thickness,
                colors=colors[::-1],
            )
        mask = im["segmentation"] > 0 if "segmentation" in im else None
        panels = [top]
        for est in estimators:
            key = f"est/{est}"
            panels.append(
                viz.colorize_stiffness(im[key], mask) if key in im else np.zeros_like(top)
            )
        gt = im.get("stiffness_gt")
        panels.append(viz.colorize_stiffness(gt) if gt is not None else np.zeros_like(top))
        for i, p in enumerate(panels):
            axes[i, j].imshow(p)
        axes[0, j].set_title(sc["title"], fontsize=8)
    est = [oracle_label(e, e in oracle_estimators) for e in estimators]
    ylabels = [f"grasps on depth\n({est[0]})"] + [f"est. ({e})" for e in est]
    ylabels.append("ground truth")
    for i in range(rows):
        for j in range(cols):
            axes[i, j].set_xticks([])
            axes[i, j].set_yticks([])
        axes[i, 0].set_ylabel(ylabels[i], fontsize=8)
    fig.suptitle("Chosen grasps (legend below: each scorer's colour)", fontsize=9)
    fig.tight_layout()
    handles = [
        Patch(
            facecolor=np.array(palette[k][1]) / 255.0,
            edgecolor="0.25",
            label=f"{oracle_label(s, s in oracle_scorers)} ({palette[k][0]})",
        )
        for k, s in enumerate(scorers)
    ]
    oracles = any(s in oracle_scorers for s in scorers) or any(
        e in oracle_estimators for e in estimators
    )
    fig.legend(  # below the sheet, any number of scorers (review 29 D6: 6 colour names cycled)
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=max(1, min(len(handles), 2 * cols, 6)),
        fontsize=8,
        title=f"scorer (colour){'; ' + ORACLE_NOTE if oracles else ''}",
        title_fontsize=8,
    )
    path = Path(path)
    _save(fig, path)
    plt.close(fig)
    return path
