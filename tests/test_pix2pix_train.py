"""pix2stiffness training, exact resume, checkpoints, estimator, evaluation and bad input,
on a tiny synthetic dataset written in the gentlegrasp.dataset/1 format."""

from __future__ import annotations

import csv
import json
import os
import signal
from pathlib import Path

import click
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from gentlegrasp.errors import UserError
from gentlegrasp.io import write_png
from gentlegrasp.types import CameraIntrinsics, Frame
from gentlegrasp_pix2pix import (
    Pix2StiffnessConfig,
    Pix2StiffnessEstimator,
    StiffnessDataset,
    TrainConfig,
    evaluate_checkpoint,
    load_checkpoint,
    model_config_from_preset,
    mssim_regions,
    rmse_255,
    train,
)
from gentlegrasp_pix2pix import plugin as p2p_plugin

torch.set_num_threads(1)

H = W = 40  # native size differs from the model size (32) so resizing is exercised


def write_dataset(root: Path, n: int = 6, seed: int = 0) -> Path:
    """Discs on a table: depth 600 mm background, items nearer; stiffness by disc."""
    r = np.random.default_rng(seed)
    (root / "samples").mkdir(parents=True)
    intr = CameraIntrinsics.from_fov(W, H, 60.0, 60.0)
    (root / "dataset.json").write_text(
        json.dumps(
            {
                "format": "gentlegrasp.dataset/1",
                "backend": "synthetic",
                "split": "train",
                "size": [W, H],
                "scenes": n,
                "seed": seed,
                "mode": "table",
                "intrinsics": intr.to_dict(),
                "depth_scale_mm": 1.0,
                "stiffness_tones": 10,
                "created_by": "tests/test_pix2pix_train.py",
            }
        )
    )
    yy, xx = np.mgrid[:H, :W]
    for i in range(n):
        depth = np.full((H, W), 600, np.uint16)
        stiff = np.zeros((H, W), np.uint8)
        seg = np.zeros((H, W), np.uint8)
        rgb = np.full((H, W, 3), 200, np.uint8)
        for k in range(2):
            cy, cx, rad = r.uniform(8, 32), r.uniform(8, 32), r.uniform(4, 9)
            m = (yy - cy) ** 2 + (xx - cx) ** 2 < rad**2
            depth[m] = 600 - int(rad * 6)
            tone = int(r.integers(1, 11))
            stiff[m] = round(255 * tone / 10)
            seg[m] = k + 1
            rgb[m] = r.integers(0, 255, 3)
        noisy = (depth.astype(np.int32) + r.integers(-2, 3, (H, W))).astype(np.uint16)
        noisy[r.random((H, W)) < 0.05] = 0  # missing returns
        d = root / "samples" / f"{i:06d}"
        d.mkdir()
        write_png(d / "rgb.png", rgb)
        write_png(d / "depth.png", depth)
        write_png(d / "depth_noisy.png", noisy)
        write_png(d / "stiffness.png", stiff)
        write_png(d / "seg.png", seg)
        (d / "meta.json").write_text(json.dumps({"index": i, "seed": seed + i}))
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("p2p") / "data")


def tiny_config(**train_kw: object) -> TrainConfig:
    model = model_config_from_preset(
        "tiny", input="depth", dropout_scope="all"
    )  # dropout draws RNG
    kw = {"n_epochs": 1, "n_epochs_decay": 1, "batch_size": 2, "seed": 3, "sample_images": 2}
    kw.update(train_kw)
    return TrainConfig(model=model, **kw)


def losses(run: Path) -> list[list[str]]:
    with (run / "loss_log.csv").open() as f:
        rows = list(csv.DictReader(f))
    return [
        [r[k] for k in ("epoch", "iter", "step", "lr", "G_GAN", "G_L1", "D_real", "D_fake")]
        for r in rows
    ]


@pytest.fixture(scope="module")
def full_run(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("p2p") / "full"
    res = train(dataset, out, tiny_config(), device="cpu", progress=False)
    assert not res.interrupted and res.steps == 6 and res.epochs_done == 2
    return out


def test_dataset_reader(dataset: Path) -> None:
    cfg = model_config_from_preset("tiny", input="rgbd")
    ds = StiffnessDataset(dataset, cfg)
    assert len(ds) == 6 and ds.depth_source == "noisy"
    x, y = ds.base(0)
    assert x.shape == (4, 32, 32) and y.shape == (1, 32, 32)
    assert x.dtype == np.float32 and x.min() >= 0 and x.max() <= 1
    # near items are bright after contrast emphasis, the table dark
    gt = ds.read_target(0)
    assert gt.max() > 0
    xa, ya = ds.get(0, np.random.default_rng(0), tiny_config().augment)
    assert xa.shape == x.shape and ya.shape == y.shape
    # geometric augmentation moves input and target together: item pixels stay aligned
    depth_ch, tgt = xa[3], ya[0]
    assert depth_ch[tgt > 0.05].mean() > depth_ch[tgt == 0].mean() + 0.3


def test_training_writes_run(full_run: Path) -> None:
    rows = losses(full_run)
    assert [r[2] for r in rows] == [str(i) for i in range(1, 7)]
    # linear decay: epoch 1 at lr, epoch 2 at lr * (1 - 1/2)
    assert float(rows[0][3]) == pytest.approx(2e-4) and float(rows[-1][3]) == pytest.approx(1e-4)
    assert all(np.isfinite(float(v)) for r in rows for v in r[4:])
    for name in (
        "model.safetensors",
        "model.json",
        "checkpoints/last.safetensors",
        "checkpoints/last.json",
        "config.json",
        "samples/epoch_001.png",
        "samples/epoch_002.png",
    ):
        assert (full_run / name).is_file(), name
    side = json.loads((full_run / "model.json").read_text())
    assert side["format"] == "gentlegrasp.pix2stiffness/1" and side["model"]["ngf"] == 4
    from gentlegrasp.io import read_png

    assert read_png(full_run / "samples" / "epoch_002.png").shape == (2 * 32, 3 * 32, 3)
    # no pickles anywhere in the run
    for f in full_run.rglob("*"):
        if f.is_file():
            assert not f.read_bytes().startswith(b"\x80"), f


def test_both_optimizers_step_with_the_decayed_lr(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Review 35 D1: the rate each Adam step uses, G's and D's, not only the one logged."""
    used: dict[str, list[float]] = {"G": [], "D": []}

    class RecordingAdam(torch.optim.Adam):
        def step(self, closure: object = None) -> object:
            first = self.param_groups[0]["params"][0]
            # G's first conv reads the 1-channel depth input, D's the 2-channel (input, output) pair
            net = {1: "G", 2: "D"}[first.shape[1]]
            used[net].append(self.param_groups[0]["lr"])
            return super().step(closure)

    monkeypatch.setattr(torch.optim, "Adam", RecordingAdam)
    monkeypatch.setattr("gentlegrasp_pix2pix._report.write_run_report", lambda *a, **k: None)
    config = tiny_config(n_epochs=1, n_epochs_decay=2, sample_images=0)
    res = train(dataset, tmp_path / "run", config, device="cpu", progress=False, verbose=False)
    assert res.steps == 9  # 6 samples at batch 2: 3 steps per epoch, 3 epochs
    # lr 2e-4 for 1 epoch, then 2e-4 * (1 - 1/3) and 2e-4 * (1 - 2/3): written out by hand
    want = [2e-4] * 3 + [2e-4 * 2 / 3] * 3 + [2e-4 / 3] * 3
    assert used["G"] == pytest.approx(want, rel=1e-12)
    assert used["D"] == pytest.approx(want, rel=1e-12)
    # loss_log.csv's lr column is the rate the step used
    assert [float(r[3]) for r in losses(tmp_path / "run")] == pytest.approx(want, rel=1e-12)


def test_interrupt_and_resume_reproduces_losses(
    dataset: Path, full_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "resumed"

    def interrupt_at_4(step: int, _losses: dict[str, float]) -> None:
        if step == 4:  # epoch 2, iteration 1 of 3: mid-epoch
            os.kill(os.getpid(), signal.SIGINT)

    first = train(dataset, out, tiny_config(), device="cpu", progress=False, on_step=interrupt_at_4)
    assert first.interrupted and first.steps == 4
    st = load_checkpoint(out / "checkpoints" / "last.safetensors", kinds=("train_state",))
    assert st.info["state"]["step"] == 4 and st.info["state"]["batch"] == 1
    with pytest.raises(ValueError, match="--resume"):
        train(dataset, out, tiny_config(), device="cpu", progress=False)
    with pytest.raises(ValueError, match="lambda_L1: 100.0 -> 10.0"):
        train(dataset, out, tiny_config(lambda_L1=10.0), resume=True, device="cpu", progress=False)
    second = train(dataset, out, tiny_config(), resume=True, device="cpu", progress=False)
    assert not second.interrupted and second.steps == 6
    assert losses(out) == losses(full_run)
    a = load_checkpoint(out / "model.safetensors").group("G")
    b = load_checkpoint(full_run / "model.safetensors").group("G")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # the same files byte for byte (review 30 D11: the header's metadata order varied, so an
    # evaluation manifest's recorded sha256 refused the retrained model)
    for name in ("model.safetensors", "model.json"):
        assert (out / name).read_bytes() == (full_run / name).read_bytes(), name


def _frame(depth_m: np.ndarray, rgb: np.ndarray | None = None) -> Frame:
    h, w = depth_m.shape
    return Frame(
        rgb=rgb if rgb is not None else np.zeros((h, w, 3), np.uint8),
        depth=depth_m.astype(np.float32),
        intrinsics=CameraIntrinsics.from_fov(w, h, 60.0, 60.0),
        T_world_cam=np.eye(4),
    )


def test_estimator_matches_evaluation_and_shapes(dataset: Path, full_run: Path) -> None:
    est = Pix2StiffnessEstimator(
        Pix2StiffnessConfig(checkpoint=str(full_run / "model.safetensors"), device="cpu")
    )
    ds = StiffnessDataset(dataset, est.model_config)
    depth = ds.read_depth_m(0)
    assert np.isnan(depth).any()  # the noisy depth has missing pixels
    smap = est.estimate(_frame(depth))
    assert smap.values.shape == (H, W) and smap.values.dtype == np.float32
    assert smap.values.min() >= 0 and smap.values.max() <= 1 and smap.source == "pix2stiffness"
    # the evaluation path (dataset preprocessing) and the frame path agree
    report = evaluate_checkpoint(dataset, full_run, device="cpu")
    gt = ds.read_target(0).astype(np.float64)
    assert report["per_sample"][0]["rmse"] == pytest.approx(
        rmse_255(gt, smap.values * 255.0), rel=1e-5
    )
    assert report["per_sample"][0]["mssim"] == pytest.approx(
        mssim_regions(gt, smap.values * 255.0), rel=1e-5
    )
    assert report["n"] == 6 and set(report["metrics"]) >= {"rmse", "mssim", "ssim", "rmse_pooled"}
    # batch = one by one (eval mode), any frame size, non-square
    frames = [_frame(ds.read_depth_m(i)) for i in range(3)] + [
        _frame(np.full((30, 50), 0.5, np.float32))
    ]
    batch = est.estimate_batch(frames)
    assert [m.shape for m in batch] == [(H, W)] * 3 + [(30, 50)]
    assert np.allclose(batch[0].values, smap.values, atol=1e-6)


def test_registered_estimator_and_cli(dataset: Path, full_run: Path, tmp_path: Path) -> None:
    got: dict[str, tuple] = {}
    p2p_plugin.register_stiffness_estimators(
        lambda name, factory, config=None, description="": got.update({name: (factory, config)})
    )
    factory, config_model = got["pix2stiffness"]
    est = factory(config_model(checkpoint=str(full_run), device="cpu", batch_size=2))
    assert est.estimate(_frame(np.full((H, W), 0.55, np.float32))).shape == (H, W)

    cli = click.Group("gentlegrasp")
    p2p_plugin.register_commands(cli)
    runner = CliRunner()
    run = tmp_path / "cli_run"
    res = runner.invoke(
        cli,
        [
            "train",
            "--data",
            str(dataset),
            "--out",
            str(run),
            "--preset",
            "tiny",
            "--epochs",
            "1",
            "--batch-size",
            "3",
            "--max-samples",
            "3",
            "--no-progress",
            "--device",
            "cpu",
            "--export-dtype",
            "float16",
        ],
    )
    assert res.exit_code == 0, res.output
    assert len(losses(run)) == 1
    assert (
        load_checkpoint(run / "model.safetensors").group("G")["model.model.0.weight"].dtype
        == torch.float16
    )
    # resume of a finished run with more epochs continues (lr schedule re-paced)
    res = runner.invoke(
        cli,
        [
            "train",
            "--data",
            str(dataset),
            "--out",
            str(run),
            "--resume",
            "--epochs",
            "2",
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert [r[2] for r in losses(run)] == ["1", "2"]
    res = runner.invoke(
        cli,
        [
            "train",
            "--data",
            str(dataset),
            "--out",
            str(run),
            "--resume",
            "--ngf",
            "8",
            "--no-progress",
        ],
    )
    assert isinstance(res.exception, UserError) and "model.ngf: 4 -> 8" in str(res.exception)

    ev = tmp_path / "ev"
    res = runner.invoke(
        cli,
        [
            "evaluate",
            "stiffness",
            "--data",
            str(dataset),
            "--checkpoint",
            str(run / "model.safetensors"),
            "--checkpoint",
            str(full_run),
            "--out",
            str(ev),
            "--device",
            "cpu",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "RMSE" in res.output and "MSSIM" in res.output
    payload = json.loads((ev / "stiffness_metrics.json").read_text())
    assert (
        len(payload["results"]) == 2 and [b["baseline"] for b in payload["baselines"]][0] == "zeros"
    )
    assert payload["results"][1]["metrics"]["rmse"] == pytest.approx(
        evaluate_checkpoint(dataset, full_run, device="cpu")["metrics"]["rmse"]
    )


def test_bad_inputs(
    dataset: Path, full_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    good = full_run / "model.safetensors"
    data = good.read_bytes()
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        ValueError, match=r"trunc\.safetensors: not a readable safetensors checkpoint"
    ):
        Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(trunc)))
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x80\x04not a checkpoint")
    with pytest.raises(ValueError, match="junk.safetensors"):
        load_checkpoint(junk)
    with pytest.raises(ValueError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "missing.safetensors")
    # a checkpoint whose stored config is another configuration than its tensors
    from gentlegrasp_pix2pix import save_checkpoint

    ck = load_checkpoint(good)
    info = dict(ck.info)
    info["model"] = {**info["model"], "ngf": 8}
    other = tmp_path / "other.safetensors"
    save_checkpoint(other, ck.tensors, info, kind="model")
    with pytest.raises(
        ValueError, match=r"other\.safetensors: generator weights do not match.*shape mismatch"
    ):
        Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(other)))
    # through the registered factory a bad checkpoint is a user error (no traceback)
    from gentlegrasp.errors import ConfigError

    got: dict[str, tuple] = {}
    p2p_plugin.register_stiffness_estimators(
        lambda name, factory, config=None, description="": got.update({name: (factory, config)})
    )
    factory, config_model = got["pix2stiffness"]
    # the options model refuses it already (what `gentlegrasp validate` reports) ...
    with pytest.raises(ValueError, match=r"trunc\.safetensors: not a readable safetensors"):
        config_model(checkpoint=str(trunc))
    # ... and the factory too, for options built without validation
    with pytest.raises(ConfigError, match="trunc.safetensors"):
        factory(
            config_model.model_construct(
                **{**config_model().model_dump(), "checkpoint": str(trunc)}
            )
        )
    # frames: resize policy, NaN depth, wrong channel count
    est = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(good), resize="error"))
    with pytest.raises(ValueError, match="frame is 40x40, the model works at 32x32"):
        est.estimate(_frame(np.full((H, W), 0.5, np.float32)))
    est = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(good)))
    with pytest.raises(ValueError, match="every depth pixel is missing"):
        est.estimate(_frame(np.full((H, W), np.nan, np.float32)))
    with pytest.raises(
        ValueError, match=r"expected a batch \(N, 1, 32, 32\), got \(1, 3, 32, 32\)"
    ):
        est.predict(np.zeros((1, 3, 32, 32), np.float32))
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA GPU"):
            Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(good), device="cuda"))
    # no shipped default: a clear message on how to train one
    import gentlegrasp_pix2pix._estimator as est_mod

    monkeypatch.setattr(est_mod, "DEFAULT_CHECKPOINT", tmp_path / "weights" / "default.safetensors")
    with pytest.raises(ValueError, match="gentlegrasp train --data"):
        Pix2StiffnessEstimator(Pix2StiffnessConfig())
    # dataset errors name the file
    bad = tmp_path / "bad"
    (bad / "samples").mkdir(parents=True)
    (bad / "dataset.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match=r"dataset\.json: format 'other'"):
        StiffnessDataset(bad, model_config_from_preset("tiny"))


def test_sources_never_unpickle() -> None:
    import gentlegrasp_pix2pix

    pkg = Path(gentlegrasp_pix2pix.__file__).parent
    for f in pkg.rglob("*.py"):
        text = f.read_text()
        assert (
            "import pickle" not in text and "pickle.load" not in text and "torch.save(" not in text
        ), f
        assert "torch.load(" not in text or "weights_only=True" in text, f


def test_crash_then_resume_from_periodic_checkpoint(
    dataset: Path, full_run: Path, tmp_path: Path
) -> None:
    """A hard crash (no interrupt handling) loses at most the steps since the last periodic
    checkpoint; the log rows written after it are dropped on resume."""
    out = tmp_path / "crashed"

    def crash_at_5(step: int, _losses: dict[str, float]) -> None:
        if step == 5:
            raise RuntimeError("simulated crash")

    with pytest.raises(RuntimeError, match="simulated crash"):
        train(
            dataset,
            out,
            tiny_config(save_every_steps=2),
            device="cpu",
            progress=False,
            on_step=crash_at_5,
        )
    assert len(losses(out)) == 5
    assert load_checkpoint(out / "checkpoints" / "last.safetensors").info["state"]["step"] == 4
    train(dataset, out, tiny_config(save_every_steps=2), resume=True, device="cpu", progress=False)
    assert losses(out) == losses(full_run)
