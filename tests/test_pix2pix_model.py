"""pix2stiffness networks against the reference pytorch-CycleGAN-and-pix2pix architecture."""

from __future__ import annotations

import pytest
import torch

from gentlegrasp_pix2pix import (
    PRESETS,
    GANLoss,
    ModelConfig,
    NLayerDiscriminator,
    UnetGenerator,
    define_D,
    define_G,
    get_norm_layer,
    init_weights,
    model_config_from_preset,
    patchgan_receptive_field,
)

torch.set_num_threads(1)


def _n_params(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def _conv(cin: int, cout: int, bias: bool) -> int:
    return cin * cout * 16 + (cout if bias else 0)  # 4x4 kernels (conv and transposed conv alike)


def reference_unet_params(input_nc: int, output_nc: int, num_downs: int, ngf: int) -> int:
    """Hand count of the reference UnetGenerator with BatchNorm (convs before BN have no bias).

    Levels outermost -> innermost: channels (outer_nc, inner_nc); every level has a bias-free
    down conv input->inner and an up conv 2*inner->outer (innermost: inner->outer), which has a
    bias only at the outermost level; BN(inner) after the down conv except at the outermost and
    innermost levels, BN(outer) after the up conv except at the outermost.
    """
    levels = [(output_nc, ngf), (ngf, 2 * ngf), (2 * ngf, 4 * ngf), (4 * ngf, 8 * ngf)]
    levels += [(8 * ngf, 8 * ngf)] * (num_downs - 4)
    total = 0
    for i, (outer, inner) in enumerate(levels):
        outermost, innermost = i == 0, i == len(levels) - 1
        cin = input_nc if outermost else outer
        total += _conv(cin, inner, bias=False)  # every down conv is followed by BN or is outermost
        up_in = inner if innermost else 2 * inner
        total += _conv(up_in, outer, bias=outermost)  # only the last (tanh) up conv has a bias
        if not outermost and not innermost:
            total += 2 * inner
        if not outermost:
            total += 2 * outer
    return total


def reference_patchgan_params(input_nc: int, ndf: int, n_layers: int) -> int:
    total = _conv(input_nc, ndf, True)
    mult = 1
    for n in range(1, n_layers + 1):
        prev, mult = mult, min(2**n, 8)
        total += _conv(ndf * prev, ndf * mult, False) + 2 * ndf * mult
    return total + _conv(ndf * mult, 1, True)


def test_unet_256_parameter_count_matches_reference() -> None:
    G = UnetGenerator(3, 3, 8, 64, norm_layer=get_norm_layer("batch"), use_dropout=True)
    expected = reference_unet_params(3, 3, 8, 64)
    assert _n_params(G) == expected
    # the reference prints "[Network G] Total number of parameters : 54.414 M" for unet_256
    assert round(expected / 1e6, 3) == 54.414


def test_patchgan_parameter_count_matches_reference() -> None:
    D = NLayerDiscriminator(6, 64, 3, norm_layer=get_norm_layer("batch"))
    expected = reference_patchgan_params(6, 64, 3)
    assert _n_params(D) == expected
    assert round(expected / 1e6, 3) == 2.769  # the reference's netD 'basic' for pix2pix RGB->RGB


@pytest.mark.parametrize("num_downs,ngf,cin", [(5, 4, 1), (7, 8, 4), (6, 2, 3)])
def test_unet_counts_and_shapes(num_downs: int, ngf: int, cin: int) -> None:
    G = UnetGenerator(cin, 1, num_downs, ngf, norm_layer=get_norm_layer("batch"), use_dropout=True)
    assert _n_params(G) == reference_unet_params(cin, 1, num_downs, ngf)
    side = 2**num_downs
    with torch.no_grad():
        y = G(torch.zeros(2, cin, side, side))
    assert y.shape == (2, 1, side, side)
    assert float(y.abs().max()) <= 1.0  # tanh


def test_skip_connections_and_dropout_placement() -> None:
    G = UnetGenerator(1, 1, 8, 4, norm_layer=get_norm_layer("batch"), use_dropout=True)
    drops = [m for m in G.modules() if isinstance(m, torch.nn.Dropout)]
    assert len(drops) == 3  # reference: the num_downs - 5 middle ngf*8 blocks
    G_all = UnetGenerator(
        1, 1, 7, 4, norm_layer=get_norm_layer("batch"), use_dropout=True, dropout_scope="all"
    )
    assert (
        len([m for m in G_all.modules() if isinstance(m, torch.nn.Dropout)]) == 6
    )  # all but outermost
    # a skip connection: the outermost up-conv sees 2*ngf channels (down features + inner output)
    ups = [m for m in G.modules() if isinstance(m, torch.nn.ConvTranspose2d)]
    assert ups[-1].in_channels == 8 and ups[-1].out_channels == 1


def test_patchgan_receptive_field_is_70() -> None:
    assert patchgan_receptive_field(3) == 70
    # empirical: gradient support of one interior output logit on the input
    D = NLayerDiscriminator(2, 2, 3, norm_layer=get_norm_layer("none"))
    for p in D.parameters():
        torch.nn.init.constant_(p, 0.05)
    x = torch.zeros(1, 2, 160, 160, requires_grad=True)
    out = D(x)
    out[0, 0, out.shape[2] // 2, out.shape[3] // 2].backward()
    nz = (x.grad[0].abs().sum(0) > 0).nonzero()
    assert int(nz[:, 0].max() - nz[:, 0].min() + 1) == 70
    assert int(nz[:, 1].max() - nz[:, 1].min() + 1) == 70


def test_norm_options_and_bias() -> None:
    for norm, bias in (("batch", False), ("instance", True), ("none", True)):
        G = UnetGenerator(1, 1, 5, 4, norm_layer=get_norm_layer(norm))
        inner_convs = [m for m in G.modules() if isinstance(m, torch.nn.Conv2d)][1:]
        assert all((c.bias is not None) == bias for c in inner_convs), norm
        G(torch.zeros(1, 1, 32, 32))


def test_gan_loss_modes() -> None:
    logits = torch.tensor([[-2.0, 0.5], [1.0, 3.0]])
    v = GANLoss("vanilla")
    want_real = torch.nn.functional.softplus(-logits).mean()  # -log(sigmoid(x))
    want_fake = torch.nn.functional.softplus(logits).mean()  # -log(1 - sigmoid(x))
    assert torch.allclose(v(logits, True), want_real)
    assert torch.allclose(v(logits, False), want_fake)
    ls = GANLoss("lsgan")
    assert torch.allclose(ls(logits, True), ((logits - 1) ** 2).mean())
    assert torch.allclose(ls(logits, False), (logits**2).mean())


def test_init_weights_normal() -> None:
    torch.manual_seed(0)
    G = UnetGenerator(1, 1, 7, 16, norm_layer=get_norm_layer("batch"))
    init_weights(G, "normal", 0.02)
    w = torch.cat(
        [
            m.weight.detach().flatten()
            for m in G.modules()
            if isinstance(m, torch.nn.Conv2d | torch.nn.ConvTranspose2d)
        ]
    )
    assert abs(float(w.std()) - 0.02) < 0.001 and abs(float(w.mean())) < 0.001
    bn = torch.cat([m.weight.detach() for m in G.modules() if isinstance(m, torch.nn.BatchNorm2d)])
    assert abs(float(bn.mean()) - 1.0) < 0.01


def test_presets_and_configs() -> None:
    for name in PRESETS:
        cfg = model_config_from_preset(name)
        assert cfg.preset == name
        G, D = define_G(cfg), define_D(cfg)
        assert D.model[0].in_channels == cfg.input_nc + 1
        assert G.model.model[0].in_channels == cfg.input_nc
    p = model_config_from_preset("paper")
    assert p.num_downs == 7 and p.size == 256 and p.dropout_scope == "all"
    u = model_config_from_preset("unet_256", input="rgbd")
    assert (u.ngf, u.num_downs, u.input_nc) == (64, 8, 4)
    with pytest.raises(ValueError, match="multiple of 2\\*\\*num_downs"):
        ModelConfig(size=96, num_downs=7)
    with pytest.raises(ValueError, match="unknown pix2stiffness preset"):
        model_config_from_preset("nope")
