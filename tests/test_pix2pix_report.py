"""What a training run shows and leaves behind: the progress bar fits 80 columns, the plan
and an ETA are printed, loss.png / index.html / per-epoch sample sheets are written, and the
CLI's defaults finish in reasonable time."""

from __future__ import annotations

import csv
import importlib.util
import io
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from rich.console import Console
from test_pix2pix_train import tiny_config, write_dataset

from gentlegrasp.io import read_png
from gentlegrasp_pix2pix import train
from gentlegrasp_pix2pix._cli import build_train_config

torch.set_num_threads(1)

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("p2p_report")
    data = write_dataset(root / "data", n=6)
    buf = io.StringIO()
    console = Console(file=buf, width=80, force_terminal=True, color_system=None)
    out = root / "run"
    train(data, out, tiny_config(), device="cpu", progress=True, console=console)
    return out, ANSI.sub("", buf.getvalue())


def test_progress_fits_80_columns_and_eta_is_printed(run: tuple[Path, str]) -> None:
    _, text = run
    lines = [ln for chunk in text.split("\n") for ln in chunk.split("\r") if ln.strip()]
    assert all(len(ln) <= 80 for ln in lines), [ln for ln in lines if len(ln) > 80]
    bars = [ln for ln in lines if "6/6" in ln]
    assert bars, lines
    # the whole bar survives: epoch, count, elapsed, eta and loss, nothing ellipsised
    assert re.search(r"ep 2/2 .*6/6 0:00:\d\d eta 0:00:00 L1 \d", bars[-1]), bars[-1]
    assert "…" not in bars[-1]
    assert "training 6 samples x 2 epochs at batch 2 = 6 steps on cpu" in text
    # each epoch's summary is one unwrapped line
    for ep in (1, 2):
        assert any(
            re.fullmatch(
                rf"epoch {ep}/2 lr \S+ G_GAN \S+ G_L1 \S+ D_real \S+ D_fake \S+ \d+\.\ds", ln
            )
            for ln in lines
        ), lines
    assert re.search(r"about \d+ ms/step: estimated .* for the remaining 3 steps", text), text


def test_loss_plot_index_and_sheets(run: tuple[Path, str]) -> None:
    out, _ = run
    png = read_png(out / "loss.png")
    assert png.shape[:2] == (360, 1000) and png.std() > 5  # drawn, not blank
    html = (out / "index.html").read_text()
    links = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert "loss.png" in links and "samples/epoch_001.png" in links
    assert all((out / ln).is_file() for ln in links), links
    # newest epoch first, with the epoch means of loss_log.csv
    assert html.index("samples/epoch_002.png") < html.index("samples/epoch_001.png")
    with (out / "loss_log.csv").open() as f:
        rows = list(csv.DictReader(f))
    for ep in ("1", "2"):
        mean = np.mean([float(r["G_L1"]) for r in rows if r["epoch"] == ep])
        assert f"<td>{mean:.4f}</td>" in html
    sheet = read_png(out / "samples" / "epoch_002.png")
    assert sheet.shape == (2 * 32, 3 * 32, 3)  # 2 rows of input | estimate | ground truth
    if importlib.util.find_spec("tensorboard") is None:
        assert not (out / "tensorboard").exists()  # optional: skipped silently


def test_cli_defaults_finish_in_reasonable_time(tmp_path: Path) -> None:
    cfg = build_train_config(config_file=None, preset=None, model_opts={}, train_opts={})
    assert (cfg.n_epochs, cfg.n_epochs_decay, cfg.batch_size) == (10, 10, 4)
    assert cfg.model.preset == "cpu"
    f = tmp_path / "c.yaml"
    f.write_text("batch_size: 1\nn_epochs: 3\n")
    cfg = build_train_config(config_file=f, preset=None, model_opts={}, train_opts={})
    assert (cfg.n_epochs, cfg.n_epochs_decay, cfg.batch_size) == (3, 10, 1)
    cfg = build_train_config(
        config_file=f, preset=None, model_opts={}, train_opts={"batch_size": 8}
    )
    assert cfg.batch_size == 8
