"""Config values and YAML errors (review 17 D11, D12): a quoted number is refused where a number
is expected (like a boolean), NaN is "not a finite number" (not "less than 125"), a model validator's message
gets the key path (``scorer.heights:``), contradictory scene keys are refused, and a YAML syntax
error names where the unclosed quote or bracket starts."""

from __future__ import annotations

from pathlib import Path

import pytest
from _cli_helpers import REPO, RUN_PIPELINE_YAML, error_line, run_main
from pydantic import ValidationError
from test_config_bool_numbers import NUMBER_FIELDS, SCORER, SENSOR

from gentlegrasp.config import load_yaml_text
from gentlegrasp.errors import ConfigError

PIPELINE = (REPO / "configs" / "pipeline.yaml").read_text()


@pytest.mark.parametrize(
    "model, name, kind", NUMBER_FIELDS, ids=[f"{m.__name__}.{n}" for m, n, _ in NUMBER_FIELDS]
)
def test_a_quoted_number_for_a_number_field_is_refused(model, name, kind):
    with pytest.raises(ValidationError) as e:
        model.model_validate({name: "3"})
    mine = [err for err in e.value.errors() if err["loc"] == (name,)]
    assert len(mine) == 1, e.value.errors()
    assert f"expected {kind}, got the string '3'" in mine[0]["msg"]


def test_unquoted_yaml_11_text_numbers_keep_working():
    """PyYAML (YAML 1.1) reads an unquoted `1e-4` as text; only a string that YAML reads as a
    number when unquoted was quoted, and only that is refused (`nms_radius: 1e-4` still works;
    the catalog's own hint for such text stays, tests/test_catalog_files.py)."""
    from gentlegrasp_fge._options import FGEOptions

    got = load_yaml_text("a: 1e-4\nb: '0.0001'\nc: '1_000'\nd: '.5'\n", where="x")
    assert got == {"a": "1e-4", "b": "0.0001", "c": "1_000", "d": ".5"}
    assert FGEOptions.model_validate({"nms_radius": got["a"]}).nms_radius == 1e-4
    for quoted in ("b", "c", "d"):
        with pytest.raises(ValidationError, match=f"got the string '{got[quoted]}'"):
            FGEOptions.model_validate({"nms_radius": got[quoted]})


def test_text_fields_still_take_digits():
    from gentlegrasp.config import SceneConfig, StageConfig

    assert StageConfig.model_validate({"type": "123"}).type == "123"
    assert SceneConfig.model_validate({"load": "2024.json"}).load == "2024.json"


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("width: 256", 'width: "256"', "sensor.width: expected an integer, got the string '256'; write the number without quotes" + SENSOR),
        ("force: 62.5", "force: '62.5'", "execute.force: expected a number, got the string '62.5'; write the number without quotes"),
        ("rerank_pool: 10}", 'rerank_pool: 10, heights: [0.01, "0.02"]}', "scorer.heights: expected a number at [1], got the string '0.02'; write the number without quotes" + SCORER),
        ("force: 62.5", "force: .nan", "execute.force: expected a finite number (got nan)"),
        ("force: 62.5", "force: -.inf", "execute.force: Input should be greater than or equal to 10 (got -inf)"),
        ("rerank_pool: 10}", "rerank_pool: 10, heights: [0.01, .inf]}", "scorer.heights: expected positive metres, at most 10, got inf" + SCORER),
        ("rerank_pool: 10}", "rerank_pool: 10, roi: [5, 5, 1, 1]}", "scorer.roi: expected x0, y0, x1, y1 with 0 <= x0 < x1 and 0 <= y0 < y1, got [5, 5, 1, 1]" + SCORER),
        # review 35 D7: an empty roi (x0 == x1 or y0 == y1) is refused as such, not later as a margin
        ("rerank_pool: 10}", "rerank_pool: 10, roi: [10, 10, 10, 20]}", "scorer.roi: expected x0, y0, x1, y1 with 0 <= x0 < x1 and 0 <= y0 < y1, got [10, 10, 10, 20]" + SCORER),
        ("rerank_pool: 10}", "rerank_pool: 10, roi: [10, 10, 20, 10]}", "scorer.roi: expected x0, y0, x1, y1 with 0 <= x0 < x1 and 0 <= y0 < y1, got [10, 10, 20, 10]" + SCORER),
        ("[snack_box], seed: 0}", "[snack_box], seed: 0, num_items: 3}", "scene.num_items: 3 items are drawn from scene.split only when scene.items is empty; scene.items lists 1, so drop one of them"),
        ("split: unknown", "split: train", "scene.split: 'train' only chooses the items drawn when scene.items is empty, and scene.items lists 'snack_box' of split 'unknown'; drop scene.split or scene.items"),
        ("items: [snack_box]", "load: scene.json", "scene.load: a saved scene file brings its own items; scene.split would be ignored, drop it"),
    ],
)  # fmt: skip
def test_validate_names_the_key_and_what_is_wrong(tmp_path: Path, capsys, old, new, expected):
    assert old in PIPELINE
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(PIPELINE.replace(old, new, 1))
    code, out, err = run_main(["validate", cfg], capsys)
    assert code == 2
    assert error_line(code, out, err) == f"error: {cfg}: {expected}"


def test_consistent_scene_keys_still_validate(tmp_path: Path, capsys):
    cfg = tmp_path / "cfg.yaml"
    for scene in (
        "{mode: table, split: unknown, items: [snack_box], seed: 0}",  # split of the item
        "{items: [snack_box], num_items: 1}",
        "{split: train, num_items: 3}",
    ):
        cfg.write_text(
            PIPELINE.replace("{mode: table, split: unknown, items: [snack_box], seed: 0}", scene)
        )
        assert run_main(["validate", cfg], capsys)[0] == 0, scene


@pytest.mark.parametrize(
    "text, expected",
    [
        ('backend: {type: "pybullet}\nsensor: {type: sr305}\n', "f.yaml: YAML syntax error at line 1, column 17 (while scanning a quoted scalar that starts there): found unexpected end of stream at line 3, column 1"),
        ("backend: {type: pybullet\nsensor: {type: sr305}\n", "f.yaml: YAML syntax error at line 1, column 10 (while parsing a flow mapping that starts there): did not find expected ',' or '}' at line 2, column 7"),
        ("a: [1, 2\nb: 3\n", "f.yaml: YAML syntax error at line 1, column 4 (while parsing a flow sequence that starts there): did not find expected ',' or ']' at line 2, column 2"),
        ("a: b: c\n", "f.yaml: YAML syntax error at line 1, column 5: mapping values are not allowed"),
    ],
)  # fmt: skip
def test_yaml_error_names_where_the_construct_starts(text, expected):
    with pytest.raises(ConfigError) as e:
        load_yaml_text(text, where="f.yaml")
    assert str(e.value).startswith(expected), str(e.value)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("- backend\n- sensor\n", "top level must be a mapping of sections"),
        (RUN_PIPELINE_YAML.replace("seed: 0}", "seed: 0, items: [snack_box]}"), "scene.items: the demo runs one scene per item and pose"),
        (RUN_PIPELINE_YAML.replace("seed: 0}", "seed: 0, num_items: 2}"), "scene.num_items: the demo runs one scene per item and pose"),
    ],
)  # fmt: skip
def test_demo_config_errors(tmp_path: Path, text, expected):
    from gentlegrasp.demo import load_demo_config
    from gentlegrasp.plugins import get_registry

    cfg = tmp_path / "demo.yaml"
    cfg.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_demo_config(cfg, {}, get_registry())
    assert str(e.value).startswith(f"{cfg}: {expected}"), str(e.value)


def test_demo_config_in_the_docs_validates(tmp_path: Path):
    """README's `demo --config` example is a config the demo takes."""
    from gentlegrasp.demo import load_demo_config
    from gentlegrasp.plugins import get_registry

    readme = (REPO / "README.md").read_text()
    start = readme.index("```yaml\n# gentlegrasp demo --config") + len("```yaml\n")
    block = readme[start : readme.index("```", start)]
    cfg = tmp_path / "demo.yaml"
    cfg.write_text(block)
    got = load_demo_config(cfg, {}, get_registry())
    assert set(got.compare) == {"fge", "paper"}


def test_a_key_of_a_nested_section_at_the_top_says_where_it_goes(tmp_path: Path, capsys):
    from gentlegrasp.validation import validate_model
    from gentlegrasp_pix2pix._config import TrainConfig

    with pytest.raises(ConfigError) as e:
        validate_model(TrainConfig, {"ngf": 8}, where="train.yaml: ")
    assert str(e.value).startswith(
        "train.yaml: ngf: unknown option; 'ngf' is an option of 'model': write `model: {ngf: ...}`."
    )
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(PIPELINE + "seed: 3\n")
    line = error_line(*run_main(["validate", cfg], capsys))
    assert line.startswith(
        f"error: {cfg}: seed: unknown option; 'seed' is an option of 'scene': write "
        "`scene: {seed: ...}`. Allowed: backend, sensor,"
    )
    cfg.write_text(PIPELINE + "type: fge\n")  # in several sections: no single one is named
    line = error_line(*run_main(["validate", cfg], capsys))
    assert "'type' is an option of backend, sensor, estimator, scorer: put it inside one" in line
    cfg.write_text(PIPELINE + "scorr: {type: fge}\n")  # a typo keeps its did-you-mean
    assert "did you mean 'scorer'?" in error_line(*run_main(["validate", cfg], capsys))


def test_a_candidate_row_or_col_must_be_whole():
    """review 17 D13: `row = 56.7` set after construction was written as 56 to result.json."""
    import numpy as np

    from gentlegrasp import GraspCandidate
    from gentlegrasp.errors import StageError
    from gentlegrasp.pipeline import StageCalls
    from gentlegrasp.types import CameraIntrinsics, Frame

    with pytest.raises(
        ValueError, match=r"GraspCandidate.col: expected a whole pixel index, got 3.5"
    ):
        GraspCandidate(row=1, col=3.5, angle=0.0, opening=0.05, depth=0.4, score=1.0)
    for whole in (7, np.int64(7), 7.0, np.float32(7.0)):  # whole values of any numeric type
        assert GraspCandidate(row=whole, col=2, angle=0.0, opening=0.05, depth=0.4, score=1.0)
    n = 16
    K = CameraIntrinsics(n, n, 20.0, 20.0, n / 2, n / 2)
    frame = Frame(np.zeros((n, n, 3), np.uint8), np.full((n, n), 0.5, np.float32), K, np.eye(4))
    c = GraspCandidate(row=5, col=6, angle=0.0, opening=0.05, depth=0.4, score=1.0)
    object.__setattr__(c, "row", 5.7)  # changed after construction, as a plugin may
    with pytest.raises(StageError) as e:
        StageCalls({"scorer": "scorer 'x'"}).check_candidates("scorer", [c], frame, executed=False)
    assert e.value.exit_code == 1
    assert str(e.value) == (
        "scorer 'x': score() returned candidate 0 with an invalid field: GraspCandidate.row: "
        "expected a whole pixel index, got 5.7 (round it)"
    )


def test_detect_estimator_takes_a_yaml_file(tmp_path: Path, monkeypatch, capsys):
    """review 17 D13: `detect --estimator FILE.yaml` as `evaluate grasps` takes it."""
    import json

    import numpy as np
    from _cli_helpers import run_with_detect

    data = REPO / "tests" / "data" / "real"
    base = ["detect", "--depth", data / "depth_000.png", "--intrinsics", data / "intrinsics.json"]
    est = tmp_path / "const3.yaml"
    est.write_text("type: constant\nvalue: 0.3\n")
    out = tmp_path / "o"
    args = [*base, "--estimator", est, "--scorer", "stiffness_fge", "--out", out]
    code, stdout, err = run_with_detect(args, monkeypatch, capsys)
    assert code == 0, stdout + err
    assert np.all(np.load(out / "stiffness.npy") == np.float32(0.3))
    assert json.loads((out / "candidates.json").read_text())["estimator"] == str(est)
    est.write_text("type: constant\nvalu: 0.3\n")
    code, _, err = run_with_detect(args[:-1] + [tmp_path / "o2"], monkeypatch, capsys)
    assert code == 2
    assert f"error: {est}: valu: unknown option; did you mean 'value'?" in err


@pytest.mark.parametrize("command", ["validate", "run"])
def test_validate_and_run_name_every_stage_with_bad_options_and_its_plugin(
    tmp_path: Path, capsys, command
):
    """Review 29: only the first stage's bad option was named (one round per stage to fix a
    config), and an option error named the key but not the stage's plugin."""
    cfg = tmp_path / "cfg.yaml"
    text = PIPELINE.replace("seed: 0}", "seed: -1}", 1).replace("rerank_pool: 10}", "top_k: 0}")
    cfg.write_text(text.replace("{type: pix2stiffness}", "{type: pix2stiffness, device: tpu}"))
    out = tmp_path / "out"
    args = [command, cfg] + (["--out", out] if command == "run" else [])
    line = error_line(*run_main(args, capsys))
    estimator = " (estimator 'pix2stiffness', plugin pix2pix (gentlegrasp 0.1.0))"
    assert line.startswith(f"error: {cfg}: sensor.seed: ")
    assert SENSOR + "; estimator.device: " in line, line
    assert estimator + "; scorer.top_k: " in line and line.endswith(SCORER), line
    assert line.count(str(cfg)) == 1 and not out.exists()


def test_evaluate_names_the_stage_and_plugin_of_a_bad_option_in_a_yaml(tmp_path: Path, capsys):
    """Review 29: `evaluate grasps --estimator FILE` / `--scorer FILE` said only
    ``FILE: level: ...``; now the stage and its plugin too, as `validate` and `detect` do."""
    (tmp_path / "e.yaml").write_text("{type: constant, value: 2}")
    (tmp_path / "s.yaml").write_text("{type: fge, top_k: 0}")
    base = ["evaluate", "grasps", "--backend", "pybullet", "--scenes", "1", "--size", "64"]
    base += ["--out", tmp_path / "out"]
    for args, file, owner in (
        (
            ["--scorer", "fge", "--estimator", tmp_path / "e.yaml"],
            "e.yaml",
            "estimator 'constant', plugin ",
        ),
        (["--scorer", tmp_path / "s.yaml"], "s.yaml", "scorer 'fge', plugin fge (gentlegrasp "),
    ):
        line = error_line(*run_main([*base, *args], capsys))
        assert line.startswith(f"error: {tmp_path / file}: "), line
        assert f") ({owner}" in line and line.endswith(")"), line
    assert not (tmp_path / "out").exists()
