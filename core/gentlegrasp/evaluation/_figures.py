"""Figures of an evaluation run (matplotlib, Agg): Figure-8-like per-item deformation bars and a
Figure-6-like sheet of grasps on depth, estimated and ground-truth stiffness."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure6", "figure8"]

#: Grasp colours (RGB 0-255), one per scorer in order.
COLORS = [(255, 30, 30), (40, 90, 255), (255, 210, 0), (230, 0, 230), (0, 200, 200), (255, 130, 0)]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    import io

    from ..io import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(path, buf.getvalue())


def figure8(summary: dict[str, Any], path: str | Path) -> Path:
    """Per-item deformation rate (eq 15, non-slipping contacts) of every (scorer, estimator),
    bars with bootstrap 95 % whiskers (none where the summary has no interval: fewer than 2
    scenes), plus the overall mean (like the paper's Figure 8)."""
    plt = _plt()
    configs = summary["configs"]
    items = sorted({it for c in configs for it in c["per_item"]}) + ["all"]
    n = max(1, len(configs))
    width = 0.8 / n
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(items) + 2), 4.2))
    cmap = plt.get_cmap("tab10")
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
            color=cmap(k % 10),
            label=f"{c['scorer']} / {c['estimator']}",
        )
    ax.set_xticks(x)
    ax.set_xticklabels(items, rotation=30, ha="right")
    ax.set_ylabel("deformation rate (eq 15), %")
    ax.set_title(
        f"Deformation per item ({summary['mode']}, {summary['scenes']} scenes)\n"
        "95 % interval over scenes (no whisker: fewer than 2 scenes)",
        fontsize=10,
    )
    ax.legend(fontsize=8)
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
) -> Path:
    """A sheet with one column per scene: the chosen grasp of every scorer (first estimator)
    drawn on the inpainted depth, then every estimator's stiffness map, then the ground truth.

    Each entry of ``scenes``: ``{"scene": int, "title": str, "images": {depth, segmentation,
    stiffness_gt, est/LABEL, fx}, "grasps": {scorer: grasp record or None}}``.
    """
    from .. import viz
    from ..types import GraspCandidate

    plt = _plt()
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
            colors.append(COLORS[k % len(COLORS)])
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
    names = ["red", "blue", "yellow", "magenta", "cyan", "orange"]
    legend = ", ".join(f"{names[k % len(names)]}: {s}" for k, s in enumerate(scorers))
    ylabels = [f"grasps on depth\n({estimators[0]})"] + [f"est. ({e})" for e in estimators]
    ylabels.append("ground truth")
    for i in range(rows):
        for j in range(cols):
            axes[i, j].set_xticks([])
            axes[i, j].set_yticks([])
        axes[i, 0].set_ylabel(ylabels[i], fontsize=8)
    fig.suptitle(f"Chosen grasps ({legend})", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    _save(fig, path)
    plt.close(fig)
    return path
