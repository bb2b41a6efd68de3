"""Entry point of gentlegrasp_pix2pix: the ``pix2stiffness`` estimator and the ``train`` /
``evaluate stiffness`` commands. Torch is imported only when one of them is used."""

from __future__ import annotations

from typing import Any

from gentlegrasp import hookimpl


def _make_estimator(config: Any) -> Any:
    """pix2pix stiffness map from depth / RGB / RGB-D (paper §3.1), safetensors checkpoint."""
    from gentlegrasp.errors import ConfigError

    from ._estimator import Pix2StiffnessEstimator

    try:
        return Pix2StiffnessEstimator(config)
    except ValueError as e:  # bad checkpoint / device: a user error, shown without traceback
        raise ConfigError(str(e)) from None


@hookimpl
def register_stiffness_estimators(register: Any) -> None:
    from ._estimator import Pix2StiffnessConfig

    register(
        "pix2stiffness",
        _make_estimator,
        config=Pix2StiffnessConfig,
        description="pix2pix (U-Net + PatchGAN) stiffness map from depth, RGB or RGB-D",
    )


@hookimpl
def register_commands(cli: Any) -> None:
    from ._cli import register

    register(cli)
