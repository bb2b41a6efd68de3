"""Review 31 D3: an option error's stage / plugin suffix came after the message's own group,
``... Allowed: depth, ..., pose. (also missing: sensor.intrinsics) (sensor 'files', plugin
...)``, and ``detect --config FILE`` named no stage at all. Now what the options belong to ends
the message's one parenthesised group (``(also missing: ...; sensor 'files', plugin ...)``),
with no ``. (`` after an ``Allowed:`` list, in ``validate``, ``evaluate grasps --scorer FILE``
and ``detect --config FILE`` alike."""

from __future__ import annotations

from importlib.metadata import version
from pathlib import Path

import pytest
from _cli_helpers import error_line, run_main

REAL = Path(__file__).parent / "data" / "real"
VER = version("gentlegrasp")
FGE = f"scorer 'fge', plugin fge (gentlegrasp {VER})"


def _config(tmp_path: Path, sensor: str, scorer: str = "{type: fge}") -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(
        f"sensor: {sensor}\nestimator: {{type: constant}}\nscorer: {scorer}\n"
        "execute: {enabled: false}\n"
    )
    return p


def _one_group(line: str, group: str) -> None:
    """``line`` ends with `` (GROUP)``, holds no ``. (`` and no second suffix group."""
    assert line.endswith(f" ({group})"), line
    assert ". (" not in line, line
    assert line.count("(also missing") + line.count("more invalid") <= 1, line
    assert line.count(", plugin ") == 1, line


def test_validate_folds_the_stage_into_the_also_missing_group(tmp_path, capsys):
    # 'path' for 'depth' (the did-you-mean), and intrinsics forgotten: the review's case
    cfg = _config(tmp_path, f"{{type: files, path: {REAL / 'depth_000.png'}}}")
    line = error_line(*run_main(["validate", cfg], capsys))
    assert line.startswith(f"error: {cfg}: sensor.path: unknown option; did you mean 'depth'? "), (
        line
    )
    _one_group(
        line, f"also missing: sensor.intrinsics; sensor 'files', plugin gentlegrasp.sensors "
        f"(gentlegrasp {VER})"
    )  # fmt: skip
    assert "Allowed: " in line and ", intrinsics, " in line  # the list itself is still there


def test_validate_folds_the_stage_into_the_more_invalid_group(tmp_path, capsys):
    sensor = (
        f"{{type: files, depth: {REAL / 'depth_000.png'}, intrinsics: {REAL / 'intrinsics.json'}}}"
    )
    cfg = _config(tmp_path, sensor, "{type: fge, mode: banana, top_k: -3}")
    line = error_line(*run_main(["validate", cfg], capsys))
    assert line == (
        f"error: {cfg}: scorer.mode: Input should be 'single' or 'clutter' (got 'banana') "
        f"(and 1 more invalid: scorer.top_k; {FGE})"
    )


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            "type: fge\nmode: banana\ntop_k: -3\n",
            "mode: Input should be 'single' or 'clutter' (got 'banana') (and 1 more invalid: "
            f"top_k; {FGE})",
        ),
        (
            "type: fge\nmode: banana\n",
            f"mode: Input should be 'single' or 'clutter' (got 'banana') ({FGE})",
        ),
    ],
    ids=["two_bad", "one_bad"],
)
def test_detect_config_names_the_stage_as_evaluate_does(tmp_path, capsys, text, expected):
    """The same scorer file refused by ``detect --config`` and ``evaluate grasps --scorer``:
    the same message after the file, naming the scorer and its plugin in one group."""
    sc = tmp_path / "sc.yaml"
    sc.write_text(text)
    detect = error_line(
        *run_main(
            ["detect", "--depth", REAL / "depth_000.png", "--intrinsics", REAL / "intrinsics.json",
             "--config", sc, "--out", tmp_path / "od"],
            capsys,
        )
    )  # fmt: skip
    assert detect == f"error: {sc}: {expected}"
    assert not (tmp_path / "od").exists()
    evaluate = error_line(
        *run_main(
            ["evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scenes", "1",
             "--scorer", sc, "--estimator", "constant", "--no-progress", "--out", tmp_path / "ev"],
            capsys,
        )
    )  # fmt: skip
    assert evaluate == detect


def test_detect_unknown_option_no_dot_before_the_group(tmp_path, capsys):
    sc = tmp_path / "sc.yaml"
    sc.write_text("modee: single\n")
    line = error_line(
        *run_main(
            ["detect", "--depth", REAL / "depth_000.png", "--intrinsics", REAL / "intrinsics.json",
             "--config", sc, "--out", tmp_path / "od"],
            capsys,
        )
    )  # fmt: skip
    assert line.startswith(f"error: {sc}: modee: unknown option; did you mean 'mode'? Allowed: ")
    _one_group(line, FGE)
    assert line.endswith(f", px_per_m ({FGE})"), line
