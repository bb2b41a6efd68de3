"""Every config shipped in configs/ (and the demo's embedded defaults) validates against the
installed plugins."""

from __future__ import annotations

from pathlib import Path

import pytest

from gentlegrasp.config import load_config
from gentlegrasp.demo import default_demo_config, load_demo_config
from gentlegrasp.plugins import get_registry

CONFIGS = sorted((Path(__file__).parent.parent / "configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_config_validates(path):
    cfg = load_config(path, get_registry())
    assert cfg.scorer.type in get_registry().names("grasp_scorers")


def test_demo_defaults_validate():
    cfg = load_demo_config(None, {}, get_registry())
    assert cfg.estimator.type == "pix2stiffness" and cfg.compare["fge"].type == "fge"
    assert default_demo_config()["scene"]["split"] == "unknown"
