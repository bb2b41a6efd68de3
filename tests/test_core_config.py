"""Bad configs give one clear message naming file, key path, value and what is allowed, and exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import gentlegrasp.plugins as plugins_mod
from gentlegrasp.cli import main
from gentlegrasp.config import load_config

GOOD = """
backend: {type: fake}
sensor: {type: fake_cam, width: 64, height: 48}
estimator: {type: constant, value: 0.4}
scorer: {type: highest}
scene: {mode: table, seed: 1}
execute: {force: 62.5}
"""


@pytest.fixture(autouse=True)
def _use_fake_registry(registry, monkeypatch):
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(text)
    return p


def _exit_and_stderr(capsys, *args: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_good_config_validates(tmp_path, capsys, registry):
    p = _write(tmp_path, GOOD)
    cfg = load_config(p, registry)
    assert cfg.estimator.options == {"value": 0.4}
    main(["validate", str(p)])
    assert (
        "ok (backend=fake, sensor=fake_cam, estimator=constant, scorer=highest)"
        in capsys.readouterr().out
    )


BAD = [
    # (yaml text, expected substrings of the message)
    (
        GOOD.replace("type: constant", "type: constnt"),
        [
            "estimator.type",
            "unknown stiffness estimator 'constnt'",
            "did you mean 'constant'",
            "ground_truth",
        ],
    ),
    (
        GOOD.replace("value: 0.4", "valeu: 0.4"),
        ["cfg.yaml: estimator.valeu", "unknown option", "did you mean 'value'", "Allowed: value"],
    ),
    (
        GOOD.replace("value: 0.4", "value: lots"),
        ["cfg.yaml: estimator.value", "valid number", "'lots'"],
    ),
    (
        GOOD.replace("value: 0.4", "value: 3"),
        ["cfg.yaml: estimator.value", "less than or equal to 1", "got 3"],
    ),
    (GOOD.replace("width: 64", "width: [1]"), ["cfg.yaml: sensor.width", "valid integer"]),
    (
        GOOD.replace("mode: table", "mode: floor"),
        ["cfg.yaml: scene.mode", "'table' or 'bin'", "'floor'"],
    ),
    (
        GOOD.replace("force: 62.5", "force: 500"),
        ["cfg.yaml: execute.force", "less than or equal to 125"],
    ),
    (GOOD + "scorr: {type: x}\n", ["cfg.yaml: scorr", "unknown option", "did you mean 'scorer'"]),
    (
        GOOD.replace("scorer: {type: highest}", ""),
        ["cfg.yaml: scorer", "required option is missing"],
    ),
    (
        GOOD.replace("backend: {type: fake}", "backend: {type: fake"),
        ["cfg.yaml: YAML syntax error at line"],
    ),
    ("- just\n- a list\n", ["top level must be a mapping"]),
    (
        GOOD.replace("type: highest", "type: highest, depth: 3"),
        ["scorer", "'highest' takes no options"],
    ),
]


@pytest.mark.parametrize("text, expected", BAD)
def test_bad_config_corpus(tmp_path, capsys, text, expected):
    p = _write(tmp_path, text)
    code, _, err = _exit_and_stderr(capsys, "validate", str(p))
    assert code == 2
    assert "Traceback" not in err
    for s in expected:
        assert s in err, f"{s!r} not in {err!r}"


def test_missing_file_and_directory(tmp_path, capsys):
    code, _, err = _exit_and_stderr(capsys, "validate", str(tmp_path / "absent.yaml"))
    assert code == 2 and "absent.yaml: config file not found" in err
    code, _, err = _exit_and_stderr(capsys, "run", str(tmp_path), "--out", str(tmp_path / "o"))
    assert code == 2 and "is a directory" in err


def test_run_writes_result_and_images(tmp_path, capsys):
    p = _write(tmp_path, GOOD)
    out = tmp_path / "out"
    main(["run", str(p), "--out", str(out)])
    printed = capsys.readouterr().out
    assert "chosen grasp" in printed and "deformation rate 5.00 %" in printed
    res = json.loads((out / "result.json").read_text())
    assert res["format"] == "gentlegrasp.result/1"
    assert set(res["timings_s"]) == {
        "reset",
        "capture",
        "preprocess",
        "estimate",
        "score",
        "execute",
    }
    assert res["outcome"]["deformation_rate_pct"] == pytest.approx(5.0)
    for name in ("rgb", "depth", "stiffness", "stiffness_gt", "grasps", "overview"):
        assert (out / f"{name}.png").stat().st_size > 0
