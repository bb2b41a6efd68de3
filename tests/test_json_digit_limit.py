"""A JSON file holding an integer longer than Python's digit limit (4300): ``json.loads``
raises a plain ``ValueError`` (not ``JSONDecodeError``) advising
``sys.set_int_max_str_digits()``; ``generate`` on such a dataset.json ended in a traceback,
``train`` / ``evaluate stiffness`` printed the interpreter's advice without the file. Each
reader now says which file and what is allowed, in one line (exit 2)."""

from __future__ import annotations

import json

import pytest
from _cli_helpers import error_line, run_main

BIG = "9" * 5000
WANT = "an integer of 5000 digits; expected at most 4300 digits"


@pytest.fixture
def big_dataset(tmp_path):
    d = tmp_path / "ds"
    d.mkdir()
    (d / "dataset.json").write_text('{"format": "gentlegrasp.dataset/1", "scenes": ' + BIG + "}")
    return d


def test_generate_names_the_dataset_json(big_dataset, capsys):
    argv = ["generate", "--backend", "pybullet", "--scenes", "1", "--out", big_dataset]
    line = error_line(*run_main(argv, capsys))
    assert line == f"error: {big_dataset / 'dataset.json'}: corrupt dataset.json ({WANT})"


@pytest.mark.parametrize(
    "argv", [["train", "--preset", "tiny", "--out", "RUN"], ["evaluate", "stiffness"]]
)
def test_train_and_evaluate_name_the_dataset_json(big_dataset, tmp_path, capsys, argv):
    argv = [str(tmp_path / "run") if a == "RUN" else a for a in argv]
    line = error_line(*run_main([*argv, "--data", big_dataset], capsys))
    assert line == f"error: {big_dataset / 'dataset.json'}: not valid JSON ({WANT})"


def test_a_saved_scene_file_names_itself(tmp_path):
    from gentlegrasp.types import SceneState

    p = tmp_path / "scene.json"
    p.write_text(json.dumps({"format": "x"})[:-1] + ', "n": ' + BIG + "}")
    with pytest.raises(ValueError) as e:
        SceneState.load(p)
    assert str(e.value) == f"{p}: corrupt scene file ({WANT})"
