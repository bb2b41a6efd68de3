"""`evaluate stiffness`: item-pixel metrics against independent references (scikit-image,
plain NumPy on the PNGs), baselines, the bootstrap interval and the median's source."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from skimage.metrics import structural_similarity
from test_pix2pix_train import tiny_config, write_dataset

from gentlegrasp.io import read_png
from gentlegrasp_pix2pix import (
    bootstrap_mean,
    bootstrap_pooled_rmse,
    evaluate_baselines,
    evaluate_checkpoint,
    item_median_from_data,
    load_checkpoint,
    rmse_items,
    save_checkpoint,
    ssim_items,
    train,
)
from gentlegrasp_pix2pix import plugin as p2p_plugin

torch.set_num_threads(1)


def _pair(seed: int, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    r = np.random.default_rng(seed)
    gt = np.zeros(shape)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    for _ in range(4):
        cy, cx, rad = r.uniform(0, shape[0]), r.uniform(0, shape[1]), r.uniform(5, 15)
        gt[(yy - cy) ** 2 + (xx - cx) ** 2 < rad**2] = 25.5 * r.integers(1, 11)
    pred = np.clip(gt + r.normal(0, 25, shape), 0, 255)
    return gt, pred


def _sk_items(gt: np.ndarray, pred: np.ndarray, mask: np.ndarray) -> float:
    _, s = structural_similarity(
        gt,
        pred,
        data_range=255,
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        full=True,
    )
    r = 5  # (11 - 1) // 2: skimage's own crop for the mean
    return float(s[r:-r, r:-r][mask[r:-r, r:-r]].mean())


@pytest.mark.parametrize("shape", [(64, 64), (57, 83)])
def test_ssim_items_matches_skimage_full_map(shape: tuple[int, int]) -> None:
    gt, pred = _pair(4, shape)
    mask = gt > 0
    assert 0.05 < mask.mean() < 0.8
    assert ssim_items(gt, pred, mask) == pytest.approx(_sk_items(gt, pred, mask), abs=1e-10)
    # a map that is right on the items and wrong elsewhere scores 1 only away from the edges
    fixed = np.where(mask, gt, 255.0)
    assert ssim_items(gt, gt, mask) == pytest.approx(1.0)
    assert ssim_items(gt, fixed, mask) == pytest.approx(_sk_items(gt, fixed, mask), abs=1e-10)
    assert ssim_items(gt, pred, np.zeros_like(mask)) is None


def test_rmse_items_plain() -> None:
    gt, pred = _pair(5, (30, 40))
    mask = gt > 0
    want = np.sqrt(
        sum((a - b) ** 2 for a, b in zip(gt[mask], pred[mask], strict=True)) / mask.sum()
    )
    assert rmse_items(gt, pred, mask) == pytest.approx(want, rel=1e-12)


def test_bootstrap_interval_properties() -> None:
    r = np.random.default_rng(0)
    px = r.integers(50, 200, 30).astype(float)
    per_rmse = r.uniform(20, 60, 30)
    sq = per_rmse**2 * px
    point = np.sqrt(sq.sum() / px.sum())
    lo, hi = bootstrap_pooled_rmse(sq, px)
    assert lo < point < hi and per_rmse.min() <= lo and hi <= per_rmse.max()
    assert bootstrap_pooled_rmse(sq, px) == (lo, hi)  # seeded
    # four times the scenes: about half the width
    lo4, hi4 = bootstrap_pooled_rmse(np.tile(sq, 4), np.tile(px, 4))
    assert 0.35 < (hi4 - lo4) / (hi - lo) < 0.65
    # identical scenes: no spread
    a, b = bootstrap_pooled_rmse(np.full(5, 400.0), np.full(5, 4.0))
    assert a == pytest.approx(10.0) and b == pytest.approx(10.0)
    assert bootstrap_pooled_rmse(sq[:1], px[:1]) is None


def test_bootstrap_mean_against_numpy() -> None:
    """The whole-image metrics' intervals: the mean over the images resampled as for RMSE
    items (seed 0, 2000 resamples), written out in plain NumPy; None values (no item pixel)
    left out of each resample's mean."""
    r = np.random.default_rng(3)
    vals = r.uniform(0.2, 0.9, 12)
    idx = np.random.default_rng(0).integers(0, 12, (2000, 12))
    want = np.percentile(vals[idx].mean(axis=1), [2.5, 97.5])
    np.testing.assert_allclose(bootstrap_mean(list(vals)), want, rtol=1e-12)
    some = [None if k % 3 == 0 else float(v) for k, v in enumerate(vals)]
    ok = np.array([v is not None for v in some])
    means = [vals[i][ok[i]].mean() for i in idx if ok[i].any()]
    np.testing.assert_allclose(bootstrap_mean(some), np.percentile(means, [2.5, 97.5]), rtol=1e-12)
    assert bootstrap_mean([0.5]) is None and bootstrap_mean([0.5, None, None]) is None
    assert bootstrap_mean([0.5, 0.5, 0.5]) == pytest.approx([0.5, 0.5])


def _boot(stat, n: int) -> list[float]:
    """A bootstrap written another way than the module's: each of the 2000 resamples (seed 0,
    the documented draw: the same images for every metric) as a count per image; ``stat(w)``
    the resample's statistic from those counts (None: leave it out)."""
    draws = np.random.default_rng(0).integers(0, n, (2000, n))
    stats = []
    for row in draws:
        w = np.bincount(row, minlength=n).astype(np.float64)
        v = stat(w)
        if v is not None:
            stats.append(v)
    return [float(x) for x in np.percentile(stats, [2.5, 97.5])]


def _boot_mean(values: list[float | None]) -> list[float]:
    has = np.array([v is not None for v in values], np.float64)
    v = np.array([0.0 if x is None else x for x in values])

    def stat(w):
        return None if (w * has).sum() == 0 else float((w * has * v).sum() / (w * has).sum())

    return _boot(stat, len(values))


def test_the_intervals_of_a_real_evaluation_against_an_independent_bootstrap(tmp_path) -> None:
    """Review 31: the test above re-types the resampling on values it makes up, so it pins
    the helper, not what ``evaluate stiffness`` feeds it. Here the intervals come from
    ``evaluate_baselines`` on a dataset (one image without items: mssim_items None there), and
    each is checked against a bootstrap (counts per image) of per-image values computed from
    the PNGs here: RMSE in NumPy, SSIM and MSSIM items with scikit-image, MSSIM with the
    module's region metric; the pooled item RMSE from the squared errors. Every value lies in
    its interval."""
    from gentlegrasp.io import write_png
    from gentlegrasp_pix2pix import mssim_regions

    data = write_dataset(tmp_path / "d", n=7, seed=5)
    empty = data / "samples" / "000003" / "stiffness.png"  # an image with no item pixel
    write_png(empty, np.zeros_like(read_png(empty)))
    gts = _targets(data)
    assert not (gts[3] > 0).any() and all((g > 0).any() for k, g in enumerate(gts) if k != 3)
    med = 0.4
    zeros, const = evaluate_baselines(data, item_median=med)
    for rep, preds in (
        (zeros, [np.zeros_like(g) for g in gts]),
        (const, [np.where(g > 0, 255.0 * med, 0.0) for g in gts]),
    ):
        m = rep["metrics"]
        pairs = list(zip(gts, preds, strict=True))
        rmse = [float(np.sqrt(np.mean((g - q) ** 2))) for g, q in pairs]
        ssim = [
            float(
                structural_similarity(
                    g, q, data_range=255, gaussian_weights=True, sigma=1.5,
                    use_sample_covariance=False,
                )
            )
            for g, q in pairs
        ]  # fmt: skip
        items = [_sk_items(g, q, g > 0) if (g > 0).any() else None for g, q in pairs]
        mssim = [mssim_regions(g, q) for g, q in pairs]
        for key, per in (("rmse", rmse), ("ssim", ssim), ("mssim_items", items), ("mssim", mssim)):
            np.testing.assert_allclose(m[f"{key}_ci95"], _boot_mean(per), rtol=1e-9, err_msg=key)
            assert m[f"{key}_ci95"][0] <= m[key] <= m[f"{key}_ci95"][1], (rep["baseline"], key)
        sq = np.array([((g - q) ** 2)[g > 0].sum() for g, q in pairs])
        px = np.array([(g > 0).sum() for g in gts], np.float64)
        pooled = _boot(lambda w, sq=sq, px=px: float(np.sqrt((w * sq).sum() / (w * px).sum())), 7)
        np.testing.assert_allclose(m["rmse_items_ci95"], pooled, rtol=1e-9)
        assert m["rmse_items_ci95"][0] <= m["rmse_items"] <= m["rmse_items_ci95"][1]
    assert zeros["metrics"]["ssim_ci95"] != zeros["metrics"]["mssim_ci95"]


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("p2p_eval")
    train_data = write_dataset(root / "train", n=4, seed=0)
    test_data = write_dataset(root / "test", n=5, seed=7)
    run = root / "run"
    train(train_data, run, tiny_config(n_epochs=1, n_epochs_decay=0), device="cpu", progress=False)
    return {"root": root, "train": train_data, "test": test_data, "run": run}


def _targets(data: Path) -> list[np.ndarray]:
    return [
        read_png(d / "stiffness.png").astype(np.float64)
        for d in sorted((data / "samples").iterdir())
    ]


def test_baselines_against_plain_numpy(setup: dict[str, Path]) -> None:
    gts = _targets(setup["test"])
    med = 0.4
    zeros, const = evaluate_baselines(setup["test"], item_median=med)
    assert zeros["baseline"] == "zeros" and const["baseline"] == "median_on_items"
    items = np.concatenate([g[g > 0] for g in gts])
    assert zeros["metrics"]["rmse_items"] == pytest.approx(np.sqrt(np.mean(items**2)))
    assert zeros["metrics"]["rmse"] == pytest.approx(np.mean([np.sqrt(np.mean(g**2)) for g in gts]))
    assert const["metrics"]["rmse_items"] == pytest.approx(np.sqrt(np.mean((items - 102.0) ** 2)))
    painted = [np.where(g > 0, 102.0, 0.0) for g in gts]
    want = np.mean([_sk_items(g, p, g > 0) for g, p in zip(gts, painted, strict=True)])
    assert const["metrics"]["mssim_items"] == pytest.approx(want, abs=1e-10)
    lo, hi = const["metrics"]["rmse_items_ci95"]
    assert lo <= const["metrics"]["rmse_items"] <= hi
    assert [b["baseline"] for b in evaluate_baselines(setup["test"], item_median=None)] == ["zeros"]


def test_model_item_metrics_and_median(setup: dict[str, Path]) -> None:
    rep = evaluate_checkpoint(setup["test"], setup["run"], device="cpu")
    m = rep["metrics"]
    assert m["mssim_items"] is not None and m["rmse_items"] is not None
    assert m["rmse_items_ci95"][0] <= m["rmse_items"] <= m["rmse_items_ci95"][1]
    vals = np.concatenate([g[g > 0] for g in _targets(setup["train"])])
    want = float(np.median(vals)) / 255
    assert rep["item_median"] == pytest.approx(want, abs=1e-6)
    assert item_median_from_data(setup["train"]) == pytest.approx(want, abs=1e-9)


def _cli() -> click.Group:
    cli = click.Group("gentlegrasp")
    p2p_plugin.register_commands(cli)
    return cli


def test_cli_table_baselines_and_median_source(setup: dict[str, Path], tmp_path: Path) -> None:
    runner = CliRunner()
    base = ["evaluate", "stiffness", "--data", str(setup["test"]), "--device", "cpu"]
    ck = ["--checkpoint", str(setup["run"])]
    res = runner.invoke(_cli(), [*base, *ck, "--out", str(tmp_path / "a")])
    assert res.exit_code == 0, res.output
    for col in ("RMSE items [95% CI]", "MSSIM items", "baseline: all zeros", "on true items"):
        assert col in res.output, col
    assert "median recorded in model.safetensors" in res.output
    pa = json.loads((tmp_path / "a" / "stiffness_metrics.json").read_text())
    assert [b["baseline"] for b in pa["baselines"]] == ["zeros", "median_on_items"]
    # every column has its interval over the images, the zeros row's against plain NumPy
    gts = _targets(setup["test"])
    per = np.array([np.sqrt(np.mean(g**2)) for g in gts])
    idx = np.random.default_rng(0).integers(0, len(gts), (2000, len(gts)))
    zm = pa["baselines"][0]["metrics"]
    np.testing.assert_allclose(zm["rmse_ci95"], np.percentile(per[idx].mean(axis=1), [2.5, 97.5]))
    m = pa["results"][0]["metrics"]
    for key in ("rmse", "mssim", "ssim", "rmse_items", "mssim_items"):
        lo, hi = m[f"{key}_ci95"]
        assert lo <= m[key] <= hi, key
    # stiffness_metrics.md beside it: the terminal's table, the same values and intervals
    md = (tmp_path / "a" / "stiffness_metrics.md").read_text()
    assert "RMSE [95% CI] | MSSIM [95% CI] | SSIM [95% CI] | RMSE items [95% CI]" in md
    (zrow,) = [ln for ln in md.splitlines() if ln.startswith("| baseline: all zeros |")]
    cells = [c.strip() for c in zrow.strip("|").split("|")]
    lo, hi = zm["rmse_ci95"]
    assert cells[2] == f"{zm['rmse']:.2f} [{lo:.1f}, {hi:.1f}]"
    lo, hi = zm["ssim_ci95"]
    assert cells[4] == f"{zm['ssim']:.4f} [{lo:.4f}, {hi:.4f}]"
    assert "| paper Table 1 | depth | 32.91 | 0.8552 | - | - | - |" in md
    assert "median recorded in model.safetensors" in md and "stiffness_metrics.md" in res.output

    # --train-data wins over the checkpoint's metadata (here: the test split itself)
    res = runner.invoke(
        _cli(), [*base, *ck, "--train-data", str(setup["test"]), "--out", str(tmp_path / "b")]
    )
    assert res.exit_code == 0, res.output
    pb = json.loads((tmp_path / "b" / "stiffness_metrics.json").read_text())
    vals = np.concatenate([g[g > 0] for g in _targets(setup["test"])])
    assert pb["item_median"]["value"] == pytest.approx(float(np.median(vals)) / 255)
    assert pb["item_median"]["source"].startswith("median of --train-data")

    # a checkpoint without the recorded median: only the zeros baseline, and a hint
    ck_old = load_checkpoint(setup["run"] / "model.safetensors")
    info = json.loads(json.dumps(ck_old.info))
    del info["trained"]["item_stiffness_median"]
    old = save_checkpoint(tmp_path / "old.safetensors", ck_old.tensors, info, kind="model")
    res = runner.invoke(_cli(), [*base, "--checkpoint", str(old), "--out", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    assert "pass --train-data" in res.output
    pc = json.loads((tmp_path / "c" / "stiffness_metrics.json").read_text())
    assert [b["baseline"] for b in pc["baselines"]] == ["zeros"]
