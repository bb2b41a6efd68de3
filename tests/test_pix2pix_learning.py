"""Training really learns (overfits a tiny set), stops on non-finite losses without damaging
the run, and refuses to resume on other data."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from test_pix2pix_train import losses, tiny_config, write_dataset

import gentlegrasp_pix2pix._train as train_mod
from gentlegrasp.io import read_png
from gentlegrasp.types import CameraIntrinsics, Frame
from gentlegrasp_pix2pix import (
    Pix2StiffnessConfig,
    Pix2StiffnessEstimator,
    StiffnessDataset,
    TrainConfig,
    load_checkpoint,
    model_config_from_preset,
    train,
)

torch.set_num_threads(1)

#: The L1 term must fall at least this much between the first and the last epoch (measured:
#: 89.4 -> 9.5, a factor 9.4; without the optimizer step it stays at ~89).
OVERFIT_FACTOR = 4.0


def test_overfits_a_tiny_set(tmp_path: Path) -> None:
    """4 samples, no augmentation or dropout, 15 epochs at lr 2e-3: the logged L1 falls by
    OVERFIT_FACTOR, and the saved generator (eval mode, loaded from model.safetensors) maps
    each training input close to its stiffness.png, read here straight from the PNG."""
    data = write_dataset(tmp_path / "data", n=4)
    model = model_config_from_preset("tiny", input="depth", use_dropout=False)
    cfg = TrainConfig(
        model=model,
        n_epochs=15,
        n_epochs_decay=0,
        batch_size=1,
        lr=2e-3,
        seed=0,
        sample_images=0,
        augment={"enabled": False},
    )
    l1: list[float] = []
    train(
        data,
        tmp_path / "run",
        cfg,
        device="cpu",
        progress=False,
        verbose=False,
        on_step=lambda _s, loss: l1.append(loss["G_L1"]),
    )
    assert len(l1) == 60
    first, last = float(np.mean(l1[:4])), float(np.mean(l1[-4:]))
    assert first / last >= OVERFIT_FACTOR, (first, last)

    est = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(tmp_path / "run")))
    ds = StiffnessDataset(data, model)
    errs, flat = [], []
    for i in range(4):
        depth = ds.read_depth_m(i)
        h, w = depth.shape
        frame = Frame(
            rgb=np.zeros((h, w, 3), np.uint8),
            depth=depth,
            intrinsics=CameraIntrinsics.from_fov(w, h, 60.0, 60.0),
            T_world_cam=np.eye(4),
        )
        gt = read_png(data / "samples" / f"{i:06d}" / "stiffness.png").astype(np.float64) / 255
        pred = est.estimate(frame).values
        errs.append(np.abs(pred - gt).mean())
        flat.append(np.abs(gt - gt.mean()).mean())  # best-ish constant map
    # learned well below a flat map; the untrained generator is at ~0.45 (first L1 / 200)
    assert np.mean(errs) < 0.5 * np.mean(flat), (errs, flat)
    assert np.mean(errs) < first / 200 / OVERFIT_FACTOR


def test_nonfinite_loss_stops_a_new_run_and_removes_it(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "data", n=3)
    out = tmp_path / "run"
    with pytest.raises(train_mod.NonFiniteLossError, match=r"step 1 .*G_L1 = inf.*removed"):
        # lambda_L1 is bounded (1e4) since review 23; a config past the bound (unvalidated)
        # still reaches the loss check, the guard for a run that diverges within the bounds
        cfg = tiny_config().model_copy(update={"lambda_L1": 1e39})
        train(data, out, cfg, device="cpu", progress=False)
    assert not out.exists()


def test_nonfinite_loss_mid_run_keeps_last_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = write_dataset(tmp_path / "data", n=6)
    out = tmp_path / "run"
    calls = {"n": 0}
    real = torch.nn.L1Loss

    class PoisonedL1(real):  # type: ignore[misc, valid-type]
        def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            calls["n"] += 1
            out = super().forward(a, b)
            return out * float("nan") if calls["n"] == 5 else out

    monkeypatch.setattr(train_mod.torch.nn, "L1Loss", PoisonedL1)
    with pytest.raises(train_mod.NonFiniteLossError, match=r"step 5 \(epoch 2, iteration 2\)"):
        train(data, out, tiny_config(), device="cpu", progress=False)
    monkeypatch.undo()
    state = load_checkpoint(out / "checkpoints" / "last.safetensors")
    assert state.info["state"]["step"] == 3  # end of epoch 1, untouched
    assert all(
        bool(torch.isfinite(t).all()) for t in state.tensors.values() if t.is_floating_point()
    )
    assert [r[2] for r in losses(out)] == ["1", "2", "3", "4"]  # step 5 never logged
    # resuming continues from the good checkpoint and finishes
    res = train(data, out, tiny_config(), resume=True, device="cpu", progress=False)
    assert res.steps == 6 and [r[2] for r in losses(out)] == [str(i) for i in range(1, 7)]


def test_resume_refuses_other_data_of_the_same_size(tmp_path: Path) -> None:
    a = write_dataset(tmp_path / "a", n=3, seed=0)
    b = write_dataset(tmp_path / "b", n=3, seed=1)
    out = tmp_path / "run"
    cfg = tiny_config(n_epochs=1, n_epochs_decay=0)
    train(a, out, cfg, device="cpu", progress=False)
    more = tiny_config(n_epochs=1, n_epochs_decay=1)
    with pytest.raises(ValueError, match=r"trained on other data .*resume on the same data"):
        train(b, out, more, resume=True, device="cpu", progress=False)
    # a moved copy of the same data is the same data
    shutil.copytree(a, tmp_path / "a_moved")
    res = train(tmp_path / "a_moved", out, more, resume=True, device="cpu", progress=False)
    assert res.epochs_done == 2
    fp = load_checkpoint(out / "model.safetensors").info["trained"]["data_fingerprint"]
    assert fp == StiffnessDataset(a, cfg.model).fingerprint()
    # one changed target file (another size) changes the fingerprint
    tgt = tmp_path / "a_moved" / "samples" / "000001" / "stiffness.png"
    tgt.write_bytes(tgt.read_bytes() + b"\0")
    assert StiffnessDataset(tmp_path / "a_moved", cfg.model).fingerprint() != fp


def test_item_stiffness_median_recorded(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "data", n=3)
    out = tmp_path / "run"
    train(data, out, tiny_config(n_epochs=1, n_epochs_decay=0), device="cpu", progress=False)
    vals = np.concatenate(
        [read_png(data / "samples" / f"{i:06d}" / "stiffness.png").ravel() for i in range(3)]
    )
    want = float(np.median(vals[vals > 0])) / 255
    got = load_checkpoint(out / "model.safetensors").info["trained"]["item_stiffness_median"]
    assert got == pytest.approx(want, abs=1e-6)


def test_diverged_weights_are_never_saved(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A finite loss can still give an absurd update; the checkpoint writer refuses it."""
    data = write_dataset(tmp_path / "data", n=2)
    real = torch.optim.Adam

    class Exploding(real):  # type: ignore[misc, valid-type]
        def step(self, closure=None):  # type: ignore[no-untyped-def]
            out = super().step(closure)
            with torch.no_grad():
                self.param_groups[0]["params"][0].view(-1)[0] = 1e30
            return out

    monkeypatch.setattr(train_mod.torch.optim, "Adam", Exploding)
    out = tmp_path / "run"
    with pytest.raises(train_mod.NonFiniteLossError, match=r"after step 1: .*magnitude 1e\+30"):
        train(data, out, tiny_config(batch_size=2), device="cpu", progress=False)
    assert not out.exists()
