"""pix2pix networks (Isola et al. 2017), structured and named like pytorch-CycleGAN-and-pix2pix
``models/networks.py`` so its users recognise them: a U-Net generator built from nested
``UnetSkipConnectionBlock`` s, the PatchGAN ``NLayerDiscriminator`` and ``GANLoss``.

Tensors are NCHW float32; images are scaled to [-1, 1].
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Literal

import torch
from torch import nn
from torch.nn import init

from ._config import ModelConfig

__all__ = [
    "GANLoss",
    "ItemWeightedL1Loss",
    "NLayerDiscriminator",
    "UnetGenerator",
    "UnetSkipConnectionBlock",
    "define_D",
    "define_G",
    "get_norm_layer",
    "init_weights",
    "patchgan_receptive_field",
]

NormLayer = Callable[[int], nn.Module]


class Identity(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


def get_norm_layer(norm_type: Literal["batch", "instance", "none"] = "batch") -> NormLayer:
    """``batch``: BatchNorm2d (affine, running stats); ``instance``: InstanceNorm2d (no affine,
    no running stats, like the reference); ``none``: identity."""
    if norm_type == "batch":
        return functools.partial(nn.BatchNorm2d, affine=True, track_running_stats=True)
    if norm_type == "instance":
        return functools.partial(nn.InstanceNorm2d, affine=False, track_running_stats=False)
    if norm_type == "none":
        return lambda _c: Identity()
    raise ValueError(f"norm: expected 'batch', 'instance' or 'none', got {norm_type!r}")


def _uses_bias(norm_layer: NormLayer) -> bool:
    # BatchNorm has its own shift, so convs before it carry no bias (as in the reference);
    # instance norm (affine=False) and no norm need the conv bias.
    func = norm_layer.func if isinstance(norm_layer, functools.partial) else norm_layer
    return func is not nn.BatchNorm2d


class UnetSkipConnectionBlock(nn.Module):
    """One U-Net level with a skip connection::

        x ---------------------- identity ---------------------- cat -> (outer_nc*2 channels)
          |-- downsampling -- |submodule| -- upsampling --|

    Args:
        outer_nc: channels of this level's input (and of its up-convolution output).
        inner_nc: channels after the down-convolution.
        input_nc: input channels when they differ from ``outer_nc`` (outermost block).
        submodule: the next-inner block (None for the innermost).
        outermost / innermost: position in the U-Net.
        norm_layer: callable ``channels -> nn.Module``.
        use_dropout: Dropout(0.5) after the up-convolution of this (middle) block.
    """

    def __init__(
        self,
        outer_nc: int,
        inner_nc: int,
        input_nc: int | None = None,
        submodule: nn.Module | None = None,
        outermost: bool = False,
        innermost: bool = False,
        norm_layer: NormLayer = nn.BatchNorm2d,
        use_dropout: bool = False,
    ) -> None:
        super().__init__()
        self.outermost = outermost
        use_bias = _uses_bias(norm_layer)
        if input_nc is None:
            input_nc = outer_nc
        downconv = nn.Conv2d(input_nc, inner_nc, kernel_size=4, stride=2, padding=1, bias=use_bias)
        downrelu = nn.LeakyReLU(0.2, True)
        downnorm = norm_layer(inner_nc)
        uprelu = nn.ReLU(True)
        upnorm = norm_layer(outer_nc)

        layers: list[nn.Module]
        if outermost:
            upconv = nn.ConvTranspose2d(inner_nc * 2, outer_nc, kernel_size=4, stride=2, padding=1)
            assert submodule is not None
            layers = [downconv, submodule, uprelu, upconv, nn.Tanh()]
        elif innermost:
            upconv = nn.ConvTranspose2d(
                inner_nc, outer_nc, kernel_size=4, stride=2, padding=1, bias=use_bias
            )
            layers = [downrelu, downconv, uprelu, upconv, upnorm]
            if use_dropout:
                layers.append(nn.Dropout(0.5))
        else:
            upconv = nn.ConvTranspose2d(
                inner_nc * 2, outer_nc, kernel_size=4, stride=2, padding=1, bias=use_bias
            )
            assert submodule is not None
            layers = [downrelu, downconv, downnorm, submodule, uprelu, upconv, upnorm]
            if use_dropout:
                layers.append(nn.Dropout(0.5))
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.outermost:
            return self.model(x)
        return torch.cat([x, self.model(x)], 1)


class UnetGenerator(nn.Module):
    """U-Net generator: ``num_downs`` stride-2 4x4 convolutions down, as many transposed ones up.

    An image of side ``2 ** num_downs`` becomes 1x1 at the bottleneck (unet_256: num_downs 8).
    Channels: ngf, 2ngf, 4ngf, then 8ngf for the remaining ``num_downs - 4`` levels.

    Args:
        input_nc / output_nc: channels in / out; output passes through tanh ([-1, 1]).
        num_downs: number of down-samplings (>= 5).
        ngf: filters of the outermost layer.
        norm_layer: see :func:`get_norm_layer`.
        use_dropout: Dropout(0.5) in decoder blocks.
        dropout_scope: ``"inner"`` = the reference (the ``num_downs - 5`` middle 8ngf blocks);
            ``"all"`` = every decoder block except the outermost one (tanh output).
    """

    def __init__(
        self,
        input_nc: int,
        output_nc: int,
        num_downs: int,
        ngf: int = 64,
        norm_layer: NormLayer = nn.BatchNorm2d,
        use_dropout: bool = False,
        dropout_scope: Literal["inner", "all"] = "inner",
    ) -> None:
        super().__init__()
        if num_downs < 5:
            raise ValueError(f"num_downs: expected >= 5, got {num_downs}")
        all_drop = use_dropout and dropout_scope == "all"
        block = UnetSkipConnectionBlock(
            ngf * 8,
            ngf * 8,
            submodule=None,
            norm_layer=norm_layer,
            innermost=True,
            use_dropout=all_drop,
        )
        for _ in range(num_downs - 5):
            block = UnetSkipConnectionBlock(
                ngf * 8, ngf * 8, submodule=block, norm_layer=norm_layer, use_dropout=use_dropout
            )
        block = UnetSkipConnectionBlock(
            ngf * 4, ngf * 8, submodule=block, norm_layer=norm_layer, use_dropout=all_drop
        )
        block = UnetSkipConnectionBlock(
            ngf * 2, ngf * 4, submodule=block, norm_layer=norm_layer, use_dropout=all_drop
        )
        block = UnetSkipConnectionBlock(
            ngf, ngf * 2, submodule=block, norm_layer=norm_layer, use_dropout=all_drop
        )
        self.model = UnetSkipConnectionBlock(
            output_nc,
            ngf,
            input_nc=input_nc,
            submodule=block,
            outermost=True,
            norm_layer=norm_layer,
        )

    def forward(self, input: torch.Tensor) -> torch.Tensor:  # noqa: A002 - reference name
        return self.model(input)


class NLayerDiscriminator(nn.Module):
    """PatchGAN discriminator: one logit per overlapping patch (70x70 for ``n_layers=3``).

    Input: (N, input_nc, H, W) = cat(condition, image). Output: (N, 1, H', W') logits (no
    sigmoid: :class:`GANLoss` applies BCE-with-logits or least squares).
    """

    def __init__(
        self,
        input_nc: int,
        ndf: int = 64,
        n_layers: int = 3,
        norm_layer: NormLayer = nn.BatchNorm2d,
    ) -> None:
        super().__init__()
        use_bias = _uses_bias(norm_layer)
        kw, padw = 4, 1
        sequence: list[nn.Module] = [
            nn.Conv2d(input_nc, ndf, kernel_size=kw, stride=2, padding=padw),
            nn.LeakyReLU(0.2, True),
        ]
        nf_mult = 1
        for n in range(1, n_layers):
            nf_mult_prev, nf_mult = nf_mult, min(2**n, 8)
            sequence += [
                nn.Conv2d(
                    ndf * nf_mult_prev,
                    ndf * nf_mult,
                    kernel_size=kw,
                    stride=2,
                    padding=padw,
                    bias=use_bias,
                ),
                norm_layer(ndf * nf_mult),
                nn.LeakyReLU(0.2, True),
            ]
        nf_mult_prev, nf_mult = nf_mult, min(2**n_layers, 8)
        sequence += [
            nn.Conv2d(
                ndf * nf_mult_prev,
                ndf * nf_mult,
                kernel_size=kw,
                stride=1,
                padding=padw,
                bias=use_bias,
            ),
            norm_layer(ndf * nf_mult),
            nn.LeakyReLU(0.2, True),
            nn.Conv2d(ndf * nf_mult, 1, kernel_size=kw, stride=1, padding=padw),
        ]
        self.model = nn.Sequential(*sequence)

    def forward(self, input: torch.Tensor) -> torch.Tensor:  # noqa: A002 - reference name
        return self.model(input)


def patchgan_receptive_field(n_layers: int) -> int:
    """Receptive field (pixels) of one NLayerDiscriminator output: 4x4 convs, ``n_layers``
    with stride 2 then two with stride 1 (n_layers=3 -> 70)."""
    strides = [2] * n_layers + [1, 1]
    rf = 1
    for s in reversed(strides):
        rf = (rf - 1) * s + 4
    return rf


class GANLoss(nn.Module):
    """The adversarial objective for D logits: ``vanilla`` = BCE with logits (paper eq. 1),
    ``lsgan`` = least squares. ``loss(prediction, target_is_real)`` averages over patches."""

    def __init__(
        self,
        gan_mode: Literal["vanilla", "lsgan"] = "vanilla",
        target_real_label: float = 1.0,
        target_fake_label: float = 0.0,
    ) -> None:
        super().__init__()
        self.register_buffer("real_label", torch.tensor(target_real_label))
        self.register_buffer("fake_label", torch.tensor(target_fake_label))
        self.gan_mode = gan_mode
        if gan_mode == "vanilla":
            self.loss: nn.Module = nn.BCEWithLogitsLoss()
        elif gan_mode == "lsgan":
            self.loss = nn.MSELoss()
        else:
            raise ValueError(f"gan_mode: expected 'vanilla' or 'lsgan', got {gan_mode!r}")

    def get_target_tensor(self, prediction: torch.Tensor, target_is_real: bool) -> torch.Tensor:
        target = self.real_label if target_is_real else self.fake_label
        return target.expand_as(prediction)

    def forward(self, prediction: torch.Tensor, target_is_real: bool) -> torch.Tensor:
        return self.loss(prediction, self.get_target_tensor(prediction, target_is_real))


class ItemWeightedL1Loss(nn.Module):
    """L1 with the error on ground-truth item pixels counted ``item_weight`` times.

    ``loss(fake, real)`` on the [-1, 1] scale: ``mean(w * |fake - real|)`` over every pixel,
    ``w = item_weight`` where ``real > -1`` (target stiffness > 0: an item; the background is
    exactly -1) and 1 elsewhere. It is divided by the number of pixels, not by ``sum(w)``, so
    the background term is the same as in the plain L1 and only the item term grows.
    ``item_weight == 1`` computes ``nn.L1Loss()`` itself (bit-identical to pix2pix's loss).
    """

    def __init__(self, item_weight: float = 1.0) -> None:
        super().__init__()
        w = float(item_weight)
        if not math.isfinite(w) or w < 1.0:
            raise ValueError(f"item_weight: expected a finite number >= 1, got {item_weight!r}")
        self.item_weight = w
        self.plain = nn.L1Loss()

    def forward(self, fake: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
        if self.item_weight == 1.0:
            return self.plain(fake, real)
        err = (fake.float() - real.float()).abs()
        w = torch.where(real > -1.0, self.item_weight, 1.0)
        return (err * w).mean()


def init_weights(
    net: nn.Module,
    init_type: Literal["normal", "xavier", "kaiming", "orthogonal"] = "normal",
    init_gain: float = 0.02,
) -> None:
    """Initialise conv/linear weights (N(0, gain) by default, biases 0) and BatchNorm weights
    N(1, gain), biases 0, as the reference does. Uses the global torch RNG."""

    def init_func(m: nn.Module) -> None:
        classname = m.__class__.__name__
        weight = getattr(m, "weight", None)
        if weight is not None and ("Conv" in classname or "Linear" in classname):
            if init_type == "normal":
                init.normal_(weight.data, 0.0, init_gain)
            elif init_type == "xavier":
                init.xavier_normal_(weight.data, gain=init_gain)
            elif init_type == "kaiming":
                init.kaiming_normal_(weight.data, a=0, mode="fan_in")
            elif init_type == "orthogonal":
                init.orthogonal_(weight.data, gain=init_gain)
            else:
                raise ValueError(f"init_type: unknown {init_type!r}")
            if getattr(m, "bias", None) is not None:
                init.constant_(m.bias.data, 0.0)
        elif "BatchNorm2d" in classname and weight is not None:
            init.normal_(weight.data, 1.0, init_gain)
            init.constant_(m.bias.data, 0.0)

    net.apply(init_func)


def define_G(cfg: ModelConfig, *, init: bool = True) -> UnetGenerator:
    """The generator of a :class:`~gentlegrasp_pix2pix.ModelConfig` (initialised unless ``init``
    is False, e.g. before loading weights)."""
    net = UnetGenerator(
        cfg.input_nc,
        cfg.output_nc,
        cfg.num_downs,
        cfg.ngf,
        norm_layer=get_norm_layer(cfg.norm),
        use_dropout=cfg.use_dropout,
        dropout_scope=cfg.dropout_scope,
    )
    if init:
        init_weights(net, cfg.init_type, cfg.init_gain)
    return net


def define_D(cfg: ModelConfig, *, init: bool = True) -> NLayerDiscriminator:
    """The conditional PatchGAN of a ModelConfig: input_nc + output_nc channels in."""
    net = NLayerDiscriminator(
        cfg.input_nc + cfg.output_nc,
        cfg.ndf,
        cfg.n_layers_D,
        norm_layer=get_norm_layer(cfg.norm),
    )
    if init:
        init_weights(net, cfg.init_type, cfg.init_gain)
    return net
