"""The pix2pix objective of one training step (paper eqs 1-3) against a recomputation from the
definitions, and the training target scale (review 21 D1, D8).

The step is run by ``train()`` itself on a fixed batch of two samples (no augmentation, no
dropout, so the batch and G's output are deterministic). ``torch.optim.Adam`` is replaced by a
subclass that records the networks' first weights and the gradients each ``step()`` is given;
the test rebuilds G and D from those weights and recomputes, with
``torch.nn.functional.binary_cross_entropy_with_logits`` and ``l1_loss`` on a target read with
cv2 from stiffness.png:

* D's loss ``0.5 * (BCE(D(x, G(x)), 0) + BCE(D(x, s), 1))`` (docs/pix2stiffness.md, "Losses"):
  the logged D_fake / D_real and D's gradient (halved, conditioned on x, G(x) detached);
* G's loss ``BCE(D'(x, G(x)), 1) + lambda_L1 * |G(x) - s|_1`` with D' = D after its Adam step:
  the logged G_GAN / G_L1 and G's gradient, whose GAN part must raise D's logit on fake pairs.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from test_pix2pix_train import write_dataset

from gentlegrasp_pix2pix import StiffnessDataset, TrainConfig, model_config_from_preset, train
from gentlegrasp_pix2pix._config import AugmentConfig
from gentlegrasp_pix2pix._networks import define_D, define_G

torch.set_num_threads(1)

_ADAM = torch.optim.Adam  # the real one, for the reference step of D
#: Not 1, so that a step that drops lambda_L1 is seen (review 27 D6: with 1.0 it passed); small
#: enough that the GAN part of G's gradient stays of a size with the L1 part, and is seen too.
LAMBDA = 3.0


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("p2p_losses") / "data", n=2)


def _config() -> TrainConfig:
    model = model_config_from_preset("tiny", input="depth", use_dropout=False)
    return TrainConfig(
        model=model,
        n_epochs=1,
        n_epochs_decay=0,
        batch_size=2,
        seed=5,
        lambda_L1=LAMBDA,
        sample_images=0,
        augment=AugmentConfig(enabled=False),
    )


def _target_from_png(path: Path, size: int) -> np.ndarray:
    """stiffness.png as the model's target in [0, 1]: 8-bit grey / 255, resized to the model
    size (docs: area averaging when shrinking, bilinear when enlarging); never the identity
    here (the dataset's images are 40 px, the models 32 or 64 px)."""
    u8 = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert u8 is not None and u8.dtype == np.uint8 and u8.ndim == 2, path
    assert u8.shape != (size, size), "the resize must be exercised"
    interp = cv2.INTER_AREA if size < u8.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(u8.astype(np.float32) / 255.0, (size, size), interpolation=interp)


@pytest.mark.parametrize("size", [32, 64], ids=["shrunk", "enlarged"])
def test_target_is_the_png_over_255(dataset: Path, size: int) -> None:
    """D8: the training target is stiffness.png / 255 (tone 10 = 255 -> 1.0; /256 would be
    off by up to 0.0039), resized to the model size, from base() and from get() without
    augmentation."""
    cfg = model_config_from_preset("tiny", input="depth", size=size)
    ds = StiffnessDataset(dataset, cfg)
    for i in range(len(ds)):
        png = dataset / "samples" / f"{i:06d}" / "stiffness.png"
        want = _target_from_png(png, cfg.size)
        for y in (
            ds.base(i)[1],
            ds.get(i, None, None)[1],
            ds.get(i, np.random.default_rng(0), AugmentConfig(enabled=False))[1],
        ):
            assert y.shape == (1, cfg.size, cfg.size) and y.dtype == np.float32
            np.testing.assert_allclose(y[0], want, rtol=0, atol=1e-6)


def _recording_adam(made: list) -> type:
    class RecordingAdam(_ADAM):
        def __init__(self, params: Any, *args: Any, **kwargs: Any) -> None:
            params = list(params)
            super().__init__(params, *args, **kwargs)
            self.first = [p.detach().clone() for p in params]
            self.grads: list[list[torch.Tensor]] = []
            made.append(self)

        def step(self, closure: Any = None) -> Any:
            ps = [p for g in self.param_groups for p in g["params"]]
            self.grads.append(
                [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in ps]
            )
            return super().step(closure)

    return RecordingAdam


def _net_with(net: torch.nn.Module, weights: list[torch.Tensor]) -> torch.nn.Module:
    ps = list(net.parameters())
    assert [p.shape for p in ps] == [w.shape for w in weights]
    with torch.no_grad():
        for p, w in zip(ps, weights, strict=True):
            p.copy_(w)
    return net.train()


def _flat(ts: list[torch.Tensor] | tuple[torch.Tensor, ...]) -> torch.Tensor:
    return torch.cat([t.reshape(-1) for t in ts]).double()


def _rel(a: list[torch.Tensor], b: list[torch.Tensor] | tuple[torch.Tensor, ...]) -> float:
    fa, fb = _flat(a), _flat(b)
    return float((fa - fb).norm() / fb.norm())


def test_one_step_losses_and_gradients_match_the_definitions(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """D1: eq 1 (D conditioned on x, real -> 1, generated -> 0, halved, G(x) detached) and
    eq 3 (G's non-saturating GAN term against the updated D, + lambda * L1) of one step."""
    made: list = []
    monkeypatch.setattr(torch.optim, "Adam", _recording_adam(made))
    # the run's report (loss.png: the matplotlib import, seconds) is not what this test checks
    monkeypatch.setattr("gentlegrasp_pix2pix._report.write_run_report", lambda *a, **k: None)
    logged: list[dict[str, float]] = []
    config = _config()
    res = train(
        dataset,
        tmp_path / "run",
        config,
        device="cpu",
        progress=False,
        verbose=False,
        on_step=lambda _step, losses: logged.append(losses),
    )
    assert res.steps == 1 and len(logged) == 1
    opt_G, opt_D = made  # created in this order, checked by the shapes below
    assert len(opt_G.grads) == 1 and len(opt_D.grads) == 1
    mcfg = config.model
    G0 = _net_with(define_G(mcfg, init=False), opt_G.first)
    D0 = _net_with(define_D(mcfg, init=False), opt_D.first)

    ds = StiffnessDataset(dataset, mcfg)
    x = torch.from_numpy(np.stack([ds.base(i)[0] for i in range(2)])) * 2 - 1
    s = [_target_from_png(dataset / "samples" / f"{i:06d}" / "stiffness.png", 32) for i in (0, 1)]
    s = torch.from_numpy(np.stack(s)[:, None]) * 2 - 1
    assert x.shape == (2, 1, 32, 32) and s.shape == (2, 1, 32, 32)

    # D's step: eq 1, halved
    fake = G0(x)
    logit_fake = D0(torch.cat([x, fake.detach()], 1))
    logit_real = D0(torch.cat([x, s], 1))
    d_fake = F.binary_cross_entropy_with_logits(logit_fake, torch.zeros_like(logit_fake))
    d_real = F.binary_cross_entropy_with_logits(logit_real, torch.ones_like(logit_real))
    grad_D = torch.autograd.grad(0.5 * (d_fake + d_real), list(D0.parameters()), retain_graph=True)
    D1 = copy.deepcopy(D0)
    opt = _ADAM(D1.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    for p, g in zip(D1.parameters(), grad_D, strict=True):
        p.grad = g.clone()
    opt.step()
    for p in D1.parameters():
        p.requires_grad_(False)

    # G's step: eq 3 against D after its update
    logit_g = D1(torch.cat([x, fake], 1))
    g_gan = F.binary_cross_entropy_with_logits(logit_g, torch.ones_like(logit_g))
    g_l1 = LAMBDA * F.l1_loss(fake, s)
    G_params = list(G0.parameters())
    grad_G = torch.autograd.grad(g_gan + g_l1, G_params, retain_graph=True)
    grad_G_l1 = torch.autograd.grad(g_l1, G_params, retain_graph=True)
    grad_G_logit = torch.autograd.grad(logit_g.mean(), G_params)

    want = {"D_fake": d_fake, "D_real": d_real, "G_GAN": g_gan, "G_L1": g_l1}
    for k, v in want.items():
        assert logged[0][k] == pytest.approx(float(v.detach()), rel=1e-5, abs=0), k
    # the GAN part of the gradient G was given raises D's logit on fake pairs
    gan_part = [a - b for a, b in zip(opt_G.grads[0], grad_G_l1, strict=True)]
    assert float(_flat(gan_part) @ _flat(grad_G_logit)) < 0
    # and D's gradient raises D(x, s) - D(x, G(x)) (both at D's first weights)
    grad_D_margin = torch.autograd.grad(
        logit_real.mean() - logit_fake.mean(), list(D0.parameters())
    )
    assert float(_flat(opt_D.grads[0]) @ _flat(grad_D_margin)) < 0
    assert _rel(opt_D.grads[0], grad_D) < 1e-4
    assert _rel(opt_G.grads[0], grad_G) < 1e-4
