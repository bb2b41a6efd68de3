"""A key given twice in one JSON object: ``json.loads`` keeps the last one silently, so a hand-
edited dataset.json, evaluation manifest or scene record, scene file, checkpoint header or its
``info`` metadata was taken with whichever value came last (only intrinsics JSON refused it).
Every reader of a JSON file a user may have written or edited now refuses it in one line naming
the file and the key (exit 2 from the commands), as YAML files' duplicate keys are."""

from __future__ import annotations

import json
import struct

import pytest
from _cli_helpers import error_line, run_main

DUP = "each key may appear once"


def test_loads_json_refuses_a_key_given_twice_at_any_depth():
    from gentlegrasp.io import DuplicateKeyError, loads_json, unique_json_object

    assert loads_json('{"a": 1, "b": {"a": 2}, "c": [{"a": 3}, {"a": 4}]}') == {
        "a": 1,
        "b": {"a": 2},
        "c": [{"a": 3}, {"a": 4}],
    }
    for text, key in (
        ('{"a": 1, "a": 2}', "a"),
        ('{"x": {"fx": 1, "fy": 2, "fx": 3}}', "fx"),
        ('[{"ok": 1}, {"k": 1, "j": 2, "k": 1}]', "k"),  # the same value twice too
    ):
        with pytest.raises(DuplicateKeyError) as e:
            loads_json(text)
        assert e.value.key == key
        assert str(e.value) == f"duplicate key {key!r}; {DUP}"
    assert unique_json_object([("a", 1), ("b", 2)]) == {"a": 1, "b": 2}


@pytest.fixture
def dup_dataset(tmp_path):
    d = tmp_path / "ds"
    d.mkdir()
    (d / "dataset.json").write_text(
        '{"format": "gentlegrasp.dataset/1", "scenes": 4, "scenes": 400}'
    )
    return d


def test_generate_refuses_a_dataset_json_with_a_duplicate_key(dup_dataset, capsys):
    argv = ["generate", "--backend", "pybullet", "--scenes", "1", "--out", dup_dataset]
    line = error_line(*run_main(argv, capsys))
    want = f"corrupt dataset.json (duplicate key 'scenes'; {DUP})"
    assert line == f"error: {dup_dataset / 'dataset.json'}: {want}"


@pytest.mark.parametrize(
    "argv", [["train", "--preset", "tiny", "--out", "RUN"], ["evaluate", "stiffness"]]
)
def test_train_and_evaluate_refuse_a_dataset_json_with_a_duplicate_key(
    dup_dataset, tmp_path, capsys, argv
):
    argv = [str(tmp_path / "run") if a == "RUN" else a for a in argv]
    line = error_line(*run_main([*argv, "--data", dup_dataset], capsys))
    want = f"not valid JSON (duplicate key 'scenes'; {DUP})"
    assert line == f"error: {dup_dataset / 'dataset.json'}: {want}"


def test_a_sample_meta_json_with_a_duplicate_key_is_named(tmp_path):
    import numpy as np

    from gentlegrasp.dataset import SAMPLE_FILES, load_sample
    from gentlegrasp.errors import UserError
    from gentlegrasp.io import write_png

    d = tmp_path / "000000"
    d.mkdir()
    for name in SAMPLE_FILES[:-1]:
        shape = (4, 4, 3) if name == "rgb.png" else (4, 4)
        dtype = np.uint16 if name.startswith("depth") else np.uint8
        write_png(d / name, np.ones(shape, dtype))
    (d / "meta.json").write_text('{"seed": 1, "items": [], "seed": 2}')
    with pytest.raises(UserError) as e:
        load_sample(d)
    assert (
        str(e.value) == f"{d / 'meta.json'}: corrupt sample metadata (duplicate key 'seed'; {DUP})"
    )


def test_evaluate_grasps_refuses_a_manifest_with_a_duplicate_key(tmp_path, capsys):
    out = tmp_path / "e"
    out.mkdir()
    args = {"scenes": 1}
    (out / "manifest.json").write_text(
        '{"format": "gentlegrasp.evaluate/1", "args": ' + json.dumps(args) + ', "args": {}}'
    )
    argv = [
        "evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scenes", "1",
        "--scorer", "fge", "--estimator", "ground_truth", "--size", "96", "--no-progress",
        "--out", out,
    ]  # fmt: skip
    line = error_line(*run_main(argv, capsys))
    assert line == f"error: {out / 'manifest.json'}: corrupt manifest (duplicate key 'args'; {DUP})"
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"]  # nothing written


def test_a_scene_record_with_a_duplicate_key_is_a_damaged_scene(tmp_path):
    from gentlegrasp.errors import UserError
    from gentlegrasp.evaluation import _runner

    (tmp_path / "scenes").mkdir()
    rec = tmp_path / "scenes" / "000000.json"
    rec.write_text('{"attempts": [], "episodes": [], "items": [], "attempts": []}')
    with pytest.raises(UserError) as e:
        _runner._read_scene(tmp_path, 0)
    assert str(e.value).startswith(
        f"{rec}: damaged scene file (DuplicateKeyError: duplicate key 'attempts'; {DUP}); "
        f"delete {rec}"
    )


def test_scene_files_refuse_a_duplicate_key(tmp_path):
    from gentlegrasp.errors import ConfigError
    from gentlegrasp.types import SceneState
    from gentlegrasp.world.scene import check_scene_file

    p = tmp_path / "scene.json"
    p.write_text('{"format": "gentlegrasp.scene/1", "mode": "table", "mode": "bin", "items": []}')
    with pytest.raises(ValueError) as e:
        SceneState.load(p)
    assert str(e.value) == f"{p}: corrupt scene file (duplicate key 'mode'; {DUP})"
    with pytest.raises(ConfigError) as e:
        check_scene_file(p)
    assert str(e.value) == (
        f"{p}: duplicate key 'mode' in the scene file (gentlegrasp.scene/1 JSON); {DUP}"
    )


def test_the_viewer_refuses_a_result_json_with_a_duplicate_key(tmp_path):
    from gentlegrasp._viewer.files import _read_json_object
    from gentlegrasp.errors import ConfigError

    rj = tmp_path / "result.json"
    rj.write_text('{"candidates": [{"row": 1, "col": 2, "row": 3}]}')
    with pytest.raises(ConfigError) as e:
        _read_json_object(rj)
    assert str(e.value) == f"{rj}: duplicate key 'row' in the gentlegrasp result JSON; {DUP}"


def _raw_checkpoint(path, header_text: str, data: bytes) -> None:
    """A safetensors file whose header is ``header_text`` as written (duplicates kept)."""
    raw = header_text.encode()
    path.write_bytes(struct.pack("<Q", len(raw)) + raw + data)


def _header(info: str, *, extra: str = "") -> str:
    meta = json.dumps({"format": "gentlegrasp.pix2stiffness/1", "kind": "model", "info": info})
    tensor = '"G.w": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}'
    return "{" + f'"__metadata__": {meta}, {tensor}{extra}' + "}"


def test_checkpoint_header_and_info_refuse_a_duplicate_key(tmp_path):
    from gentlegrasp_pix2pix._estimator import read_checkpoint_header

    model = {"ngf": 8, "ndf": 8}
    good = json.dumps({"model": model})
    p = tmp_path / "ok.safetensors"
    _raw_checkpoint(p, _header(good), b"\0\0\0\0")
    assert read_checkpoint_header(p)[0] == p  # the builder makes a readable checkpoint

    twice = tmp_path / "tensor_twice.safetensors"
    extra = ', "G.w": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}'
    _raw_checkpoint(twice, _header(good, extra=extra), b"\0\0\0\0")
    with pytest.raises(ValueError) as e:
        read_checkpoint_header(twice)
    assert str(e.value) == (
        f"{twice}: duplicate key 'G.w' in the checkpoint's safetensors header; {DUP}"
    )

    info = tmp_path / "info_twice.safetensors"
    bad_info = good[:-1] + ', "model": {"ngf": 64}}'
    _raw_checkpoint(info, _header(bad_info), b"\0\0\0\0")
    with pytest.raises(ValueError) as e:
        read_checkpoint_header(info)
    assert str(e.value) == f"{info}: corrupt checkpoint metadata (duplicate key 'model'; {DUP})"
