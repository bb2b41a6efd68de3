"""``gentlegrasp detect --scorer PRESET`` (eq8, rerank, stability) expands the preset as
``evaluate grasps``, ``demo``, ``validate`` and ``run`` do, on the README's sample depth PNG."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml
from _cli_helpers import REPO, detect_candidates, error_line, run_with_detect
from click.testing import CliRunner

from gentlegrasp_fge._detect import detect_command

REAL = REPO / "tests" / "data" / "real"
#: Each preset written out (docs/evaluation.md), one grasp with contacts from the depth.
WRITTEN_OUT = {
    "eq8": {"type": "stiffness_fge", "single_score": "g_st", "clutter_score": "g_st"},
    "rerank": {
        "type": "stiffness_fge",
        "single_score": "graspability",
        "rerank": "mean_stiffness",
        "rerank_pool": 10,
        "clutter_score": "mean_stiffness",
    },
    "stability": {"type": "stiffness_stability"},
}


@pytest.fixture(scope="module")
def stiffness(tmp_path_factory):
    """A stiffness PNG the size of the sample depth: soft left, hard right (so the rankings
    of the presets differ)."""
    h, w = cv2.imread(str(REAL / "depth_000.png"), cv2.IMREAD_UNCHANGED).shape
    path = tmp_path_factory.mktemp("stiff") / "stiffness.png"
    ramp = np.linspace(20, 240, w).astype(np.uint8)
    cv2.imwrite(str(path), np.tile(ramp, (h, 1)))
    return path


def _args(stiffness, *more):
    depth, K = REAL / "depth_000.png", REAL / "intrinsics.json"
    return ["detect", "--depth", depth, "--intrinsics", K, "--stiffness", stiffness, *more]


@pytest.mark.parametrize("preset", sorted(WRITTEN_OUT))
def test_a_preset_is_its_scorer_with_the_preset_options(
    preset, stiffness, tmp_path, monkeypatch, capsys
):
    got = detect_candidates(
        _args(stiffness, "--scorer", preset), tmp_path / "a", monkeypatch, capsys
    )
    stage = dict(WRITTEN_OUT[preset])
    stype = stage.pop("type")
    cfg = tmp_path / "preset.yaml"
    cfg.write_text(yaml.safe_dump({**stage, "mode": "single", "contact_source": "depth"}))
    args = _args(stiffness, "--scorer", stype, "--config", cfg)
    ref = detect_candidates(args, tmp_path / "b", monkeypatch, capsys)
    assert got["scorer"] == preset
    assert got["options"] == ref["options"]
    assert got["candidates"] and got["candidates"] == ref["candidates"]


def test_rerank_differs_from_eq8_and_config_overrides_the_preset(
    stiffness, tmp_path, monkeypatch, capsys
):
    eq8 = detect_candidates(
        _args(stiffness, "--scorer", "eq8"), tmp_path / "e", monkeypatch, capsys
    )
    rr = detect_candidates(
        _args(stiffness, "--scorer", "rerank"), tmp_path / "r", monkeypatch, capsys
    )
    assert rr["options"]["rerank"] == "mean_stiffness" and eq8["options"]["single_score"] == "g_st"
    assert [c["score"] for c in rr["candidates"]] != [c["score"] for c in eq8["candidates"]]
    cfg = tmp_path / "pool.yaml"
    cfg.write_text("rerank_pool: 3\n")
    args = _args(stiffness, "--scorer", "rerank", "--config", cfg)
    doc = detect_candidates(args, tmp_path / "p", monkeypatch, capsys)
    assert doc["options"]["rerank_pool"] == 3 and doc["options"]["rerank"] == "mean_stiffness"


def test_a_pipeline_config_of_the_presets_scorer_type(stiffness, tmp_path, monkeypatch, capsys):
    """``--scorer rerank --config configs/pipeline.yaml`` (``scorer.type: stiffness_fge``, the
    preset's own scorer) is taken, its options over the preset's (review 9 defect 9); a type
    that is neither the name given nor the preset's scorer is still refused, naming both."""
    cfg = tmp_path / "pipe.yaml"
    pipe = yaml.safe_load((REPO / "configs" / "pipeline.yaml").read_text())
    assert pipe["scorer"]["type"] == "stiffness_fge"
    pipe["scorer"]["rerank_pool"] = 4
    cfg.write_text(yaml.safe_dump(pipe))
    args = _args(stiffness, "--scorer", "rerank", "--config", cfg)
    doc = detect_candidates(args, tmp_path / "p", monkeypatch, capsys)
    assert doc["scorer"] == "rerank"
    assert doc["options"]["rerank_pool"] == 4 and doc["options"]["rerank"] == "mean_stiffness"
    assert doc["options"]["contact_source"] == "depth"
    pipe["scorer"]["type"] = "stiffness_stability"
    cfg.write_text(yaml.safe_dump(pipe))
    args = _args(stiffness, "--scorer", "rerank", "--config", cfg, "--out", tmp_path / "q")
    line = error_line(*run_with_detect(args, monkeypatch, capsys))
    assert "scorer.type is 'stiffness_stability' but --scorer is 'rerank'" in line
    assert "expected 'rerank' or 'stiffness_fge'" in line
    assert not (tmp_path / "q").exists()


def test_a_scorer_file_with_type_as_evaluate_grasps_takes(stiffness, tmp_path, monkeypatch, capsys):
    """Review 29 D9: ``{type: NAME, ...options}`` (evaluate grasps' --scorer file) is taken when
    its type is --scorer (or the preset's scorer), and without --scorer its type chooses the
    scorer; another type, or a type that is no name, is refused naming the forms --config
    takes."""
    cfg = tmp_path / "mine.yaml"
    cfg.write_text("type: stiffness_fge\ntop_k: 3\n")
    doc = detect_candidates(
        _args(stiffness, "--scorer", "stiffness_fge", "--config", cfg),
        tmp_path / "a",
        monkeypatch,
        capsys,
    )
    assert doc["scorer"] == "stiffness_fge" and doc["options"]["top_k"] == 3
    assert len(doc["candidates"]) == 3
    cfg.write_text("type: rerank\nrerank_pool: 4\n")  # a preset, without --scorer
    doc = detect_candidates(_args(stiffness, "--config", cfg), tmp_path / "b", monkeypatch, capsys)
    ref = detect_candidates(
        _args(stiffness, "--scorer", "rerank", "--config", cfg), tmp_path / "c", monkeypatch, capsys
    )
    assert doc["scorer"] == "rerank" and doc["options"]["rerank_pool"] == 4
    assert doc["options"] == ref["options"] and doc["candidates"] == ref["candidates"]
    assert doc["options"]["rerank"] == "mean_stiffness"  # the preset's, under the file's
    cfg.write_text("type: stiffness_stability\n")
    doc = detect_candidates(_args(stiffness, "--config", cfg), tmp_path / "d", monkeypatch, capsys)
    assert doc["scorer"] == "stiffness_stability"  # the file's type chose the scorer
    line = error_line(
        *run_with_detect(
            _args(stiffness, "--scorer", "fge", "--config", cfg, "--out", tmp_path / "e"),
            monkeypatch,
            capsys,
        )
    )
    assert line.startswith(f"error: {cfg}: type is 'stiffness_stability' but --scorer is 'fge'")
    assert "expected 'fge' (without --scorer the file's type chooses the scorer); " in line
    assert "a scorer file {type: NAME, ...options} as `evaluate grasps --scorer`" in line
    cfg.write_text("type: 3\n")
    line = error_line(
        *run_with_detect(
            _args(stiffness, "--config", cfg, "--out", tmp_path / "f"), monkeypatch, capsys
        )
    )
    assert line.startswith(f"error: {cfg}: type: expected the name of a grasp scorer, got 3; ")
    assert "a scorer file {type: NAME, ...options}" in line and "scorer: section" in line
    cfg.write_text("type: nosuchscorer\n")
    line = error_line(
        *run_with_detect(
            _args(stiffness, "--config", cfg, "--out", tmp_path / "g"), monkeypatch, capsys
        )
    )
    assert f"{cfg}: type" in line and "unknown grasp scorer 'nosuchscorer'" in line
    assert not any((tmp_path / x).exists() for x in "efg")


def test_a_stiffness_preset_without_stiffness_and_an_unknown_name(tmp_path, monkeypatch, capsys):
    base = ["detect", "--depth", REAL / "depth_000.png", "--intrinsics", REAL / "intrinsics.json"]
    line = error_line(
        *run_with_detect(
            [*base, "--scorer", "rerank", "--out", tmp_path / "o"], monkeypatch, capsys
        )
    )
    assert line.startswith("error: --scorer rerank needs --stiffness FILE")
    line = error_line(
        *run_with_detect(
            [*base, "--scorer", "rerankk", "--out", tmp_path / "o"], monkeypatch, capsys
        )
    )
    assert (
        "unknown grasp scorer 'rerankk'" in line and "Presets: fge, eq8, rerank, stability" in line
    )
    assert not (tmp_path / "o").exists()


def test_detect_help_lists_the_presets():
    r = CliRunner().invoke(detect_command, ["--help"], terminal_width=200)
    assert r.exit_code == 0
    assert "a preset (fge, eq8, rerank, stability" in " ".join(r.output.split())


def test_plugins_md_names_the_options_detect_fills_by_name():
    """Review 29 D10: docs/plugins.md (the plugin author's page) says which scorer options
    detect's flags set by name: every pair of detect's table, in the detect paragraph."""
    from gentlegrasp_fge._detect import _CLI_OPTIONS

    text = " ".join((REPO / "docs" / "plugins.md").read_text().split())
    para = text[text.index("`gentlegrasp detect` (docs/fge.md), unlike") :][:1500]
    assert "by name" in para
    for key, flag in _CLI_OPTIONS.items():
        assert f"`{flag}" in para and f"`{key}`" in para, (flag, key)
