"""Run-folder report written after every training epoch (like pix2pix's ``web/index.html``).

* ``RUN/loss.png``: the losses of ``loss_log.csv`` against the global step — per step (thin)
  and per-epoch means (dots); left ``G_L1`` (already times lambda_L1), right ``G_GAN``,
  ``D_real``, ``D_fake``. Drawn with matplotlib's Agg canvas (no pyplot, no display).
* ``RUN/index.html``: the loss plot, a table of per-epoch mean losses, and every epoch's
  sample sheet ``samples/epoch_NNN.png`` (rows of input | estimate | ground truth), newest
  first. Relative links, so the folder can be copied and opened anywhere.

Both files are rewritten atomically from ``loss_log.csv`` and ``samples/``, so a resumed
run's report covers the whole run.
"""

from __future__ import annotations

import csv
import html
import io
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["epoch_means", "read_loss_log", "write_loss_plot", "write_run_report"]

LOSSES = ("G_GAN", "G_L1", "D_real", "D_fake")


def read_loss_log(path: Path) -> dict[str, np.ndarray]:
    """Columns of ``loss_log.csv`` as float arrays (``epoch``, ``step``, ``lr`` and losses)."""
    cols: dict[str, list[float]] = {k: [] for k in ("epoch", "step", "lr", *LOSSES)}
    if path.is_file():
        with path.open(newline="", encoding="utf-8") as f:
            for row in csv.DictReader(f):
                try:
                    vals = {k: float(row[k]) for k in cols}
                except (KeyError, TypeError, ValueError):
                    continue  # a partly written last row (crash)
                for k, v in vals.items():
                    cols[k].append(v)
    return {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}


def epoch_means(log: dict[str, np.ndarray]) -> list[dict[str, float]]:
    """Per epoch: ``{"epoch", "last_step", "G_GAN", "G_L1", "D_real", "D_fake"}`` means."""
    out = []
    for e in np.unique(log["epoch"]):
        sel = log["epoch"] == e
        row = {"epoch": float(e), "last_step": float(log["step"][sel].max())}
        row.update({k: float(log[k][sel].mean()) for k in LOSSES})
        out.append(row)
    return out


def write_loss_plot(log: dict[str, np.ndarray], path: Path, *, title: str = "") -> bool:
    """Draw the loss curves into ``path`` (PNG). False (nothing written) when the log is
    empty or matplotlib is not installed."""
    if len(log["step"]) == 0:
        return False
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return False
    from gentlegrasp.io import atomic_write_bytes

    fig = Figure(figsize=(10, 3.6), dpi=100)
    FigureCanvasAgg(fig)
    ax_l1, ax_gan = fig.subplots(1, 2)
    means = epoch_means(log)
    mx = [m["last_step"] for m in means]
    colors = {"G_L1": "C0", "G_GAN": "C1", "D_real": "C2", "D_fake": "C3"}
    for ax, names in ((ax_l1, ("G_L1",)), (ax_gan, ("G_GAN", "D_real", "D_fake"))):
        for k in names:
            ax.plot(log["step"], log[k], color=colors[k], lw=0.6, alpha=0.45)
            ax.plot(mx, [m[k] for m in means], "o-", color=colors[k], ms=3, lw=1.2, label=k)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax_l1.set_title("G_L1 (x lambda_L1), per step and epoch mean", fontsize=9)
    ax_gan.set_title("GAN losses", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return True


def _index_html(out: Path, title: str, means: list[dict[str, float]], has_plot: bool) -> str:
    sheets = sorted((out / "samples").glob("epoch_*.png"), reverse=True)
    by_epoch = {int(m["epoch"]): m for m in means}
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        "<style>body{font-family:sans-serif;margin:1em}td,th{padding:2px 8px;text-align:right}"
        "img{image-rendering:pixelated;max-width:100%}</style></head><body>",
        f"<h1>{e(title)}</h1>",
    ]
    if has_plot:
        parts.append('<p><img src="loss.png" alt="loss curves"></p>')
    if means:
        parts.append("<table><tr><th>epoch</th><th>last step</th>")
        parts.append("".join(f"<th>{k}</th>" for k in LOSSES) + "</tr>")
        for m in reversed(means):
            cells = "".join(f"<td>{m[k]:.4f}</td>" for k in LOSSES)
            parts.append(
                f"<tr><td>{int(m['epoch'])}</td><td>{int(m['last_step'])}</td>{cells}</tr>"
            )
        parts.append("</table>")
    parts.append("<h2>Samples: input | estimate | ground truth</h2>")
    for p in sheets:
        try:
            ep = int(p.stem.split("_")[1])
        except (IndexError, ValueError):
            continue
        m = by_epoch.get(ep)
        cap = f"epoch {ep}" + (f" (mean G_L1 {m['G_L1']:.4f})" if m else "")
        rel = f"samples/{p.name}"
        parts.append(
            f'<h3>{e(cap)}</h3><p><a href="{e(rel)}"><img src="{e(rel)}" '
            f'alt="{e(cap)}: input | estimate | ground truth"></a></p>'
        )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_run_report(
    out: Path, *, title: str = "", console: Any | None = None, plot: bool = True
) -> None:
    """Rewrite ``out/index.html`` (and with ``plot`` ``out/loss.png``) from
    ``out/loss_log.csv`` and ``out/samples/``. A plotting failure is reported (when
    ``console``) and never stops training."""
    from gentlegrasp.io import atomic_write_text

    out = Path(out)
    log = read_loss_log(out / "loss_log.csv")
    try:
        has_plot = (out / "loss.png").is_file()
        if plot:
            has_plot = write_loss_plot(log, out / "loss.png", title=title) or has_plot
    except Exception as exc:  # noqa: BLE001 - a report must never end a training run
        has_plot = (out / "loss.png").is_file()
        if console is not None:
            console.print(f"[yellow]note: could not draw {out / 'loss.png'}: {exc}[/]")
    atomic_write_text(out / "index.html", _index_html(out, title, epoch_means(log), has_plot))
