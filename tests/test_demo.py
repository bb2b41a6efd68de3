"""`gentlegrasp demo` end to end on one item with the oracle estimator (fast, no checkpoint)."""

from __future__ import annotations

import json

import pytest

from gentlegrasp.demo import run_demo
from gentlegrasp.errors import ConfigError, UserError
from gentlegrasp.io import read_png

CFG = """
backend: {type: pybullet}
sensor: {type: sr305, width: 96, height: 96}
estimator: {type: ground_truth}
scorer: {type: stiffness_fge, contact_source: segmentation, single_score: graspability,
         rerank: mean_stiffness, rerank_pool: 10, orientations: 8}
compare:
  fge: {type: fge, contact_source: segmentation, orientations: 8}
scene: {mode: table, split: unknown, seed: 0}
execute: {enabled: true, force: 62.5}
"""


def test_demo_writes_table_numbers_and_figure(tmp_path):
    cfg = tmp_path / "demo.yaml"
    cfg.write_text(CFG)
    lines: list[str] = []
    res = run_demo(out=tmp_path / "out", config=cfg, items=["vitamin_bottle"], echo=lines.append)
    assert set(res["summary"]) == {"ours", "fge"}
    row = res["items"][0]
    for label in ("ours", "fge"):
        r = row["scorers"][label]
        assert 0.0 < r["mean_of_stiffness"] <= 1.0
        assert "outcome" in r and r["outcome"]["force_n"] == 62.5
    # with the oracle map, re-ranking FGE's pool by stiffness cannot do worse than FGE's best
    assert (
        row["scorers"]["ours"]["mean_of_stiffness"]
        >= row["scorers"]["fge"]["mean_of_stiffness"] - 1e-9
    )
    saved = json.loads((tmp_path / "out" / "demo.json").read_text())
    assert saved["summary"] == res["summary"]
    fig = read_png(tmp_path / "out" / "figure6.png")
    assert fig.ndim == 3 and fig.shape[0] > 3 * 96  # three rows: grasps, estimate, ground truth
    assert "vitamin_bottle" in lines[0]


def test_demo_rejects_bad_input(tmp_path):
    cfg = tmp_path / "demo.yaml"
    cfg.write_text(CFG.replace("fge: {type: fge", "fge: {type: fgee"))
    with pytest.raises(
        ConfigError, match=r"compare.fge.type: unknown grasp scorer 'fgee'; did you mean 'fge'"
    ):
        run_demo(out=tmp_path / "o", config=cfg)
    cfg.write_text(CFG)
    with pytest.raises((ValueError, UserError), match="vitamin_botle"):
        run_demo(out=tmp_path / "o", config=cfg, items=["vitamin_botle"])
