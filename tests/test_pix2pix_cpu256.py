"""The `cpu256` preset (issue 10 item 4) and the shipped training configs in configs/train/."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from gentlegrasp_pix2pix._cli import build_train_config
from gentlegrasp_pix2pix._config import model_config_from_preset
from gentlegrasp_pix2pix._networks import define_G

ROOT = Path(__file__).resolve().parents[1]


def test_cpu256_is_the_cpu_network_at_256_px() -> None:
    """Same layers and weight shapes as `cpu` (a 128 px checkpoint's weights fit it), working
    size 256, and a 256 x 256 input comes back 256 x 256 through the 2 x 2 bottleneck."""
    c128 = model_config_from_preset("cpu")
    c256 = model_config_from_preset("cpu256")
    assert (c256.size, c256.ngf, c256.ndf, c256.num_downs) == (256, 16, 16, 7)
    g128, g256 = define_G(c128), define_G(c256)
    shapes128 = {k: tuple(v.shape) for k, v in g128.state_dict().items()}
    shapes256 = {k: tuple(v.shape) for k, v in g256.state_dict().items()}
    assert shapes256 == shapes128
    g256.load_state_dict(g128.state_dict())  # strict: every key and shape matches
    g256.eval()
    with torch.no_grad():
        y = g256(torch.zeros(1, 1, 256, 256))
    assert y.shape == (1, 1, 256, 256)


@pytest.mark.parametrize(
    "name", sorted(p.name for p in (ROOT / "configs" / "train").glob("*.yaml"))
)
def test_shipped_train_configs_validate(name: str) -> None:
    """Every configs/train/*.yaml builds a TrainConfig the way `gentlegrasp train --config`
    does (preset -> file -> options); the 256 px one really is 256 px at batch 4."""
    cfg = build_train_config(
        config_file=ROOT / "configs" / "train" / name, preset=None, model_opts={}, train_opts={}
    )
    assert cfg.model.preprocess.contrast_mode == "height"
    if name == "cpu256_mixed.yaml":
        assert (cfg.model.preset, cfg.model.size, cfg.batch_size) == ("cpu256", 256, 4)
    if name == "depth_height.yaml":
        assert (cfg.model.preset, cfg.model.size) == ("cpu", 128)
