"""Review 42 D6 and D8: CameraIntrinsics stores its width / height as Python ints, so a NumPy
int (which docs/plugins.md allows) never reaches ``json.dumps`` through ``to_dict()``; and the
intrinsics messages for JSON files show JSON values and name the right cause."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli_helpers import run_main
from _viewer_helpers import detect_doc, write_detect_input

from gentlegrasp import CameraIntrinsics
from gentlegrasp.errors import UserError

K = {"width": 64, "height": 48, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}


@pytest.mark.parametrize("t", [np.int64, np.int32, np.uint16])
def test_a_numpy_int_size_is_stored_as_a_python_int(t):
    k = CameraIntrinsics(t(64), t(48), 80.0, 80.0, 31.5, 23.5)
    assert type(k.width) is int and type(k.height) is int
    assert json.loads(json.dumps(k.to_dict())) == K  # was: int64 is not JSON serializable
    assert CameraIntrinsics.from_dict({**K, "width": t(64)}).to_dict() == K


def test_run_with_a_sensor_giving_numpy_sizes_writes_its_output(tmp_path, monkeypatch, capsys):
    """``gentlegrasp run`` with a sensor whose intrinsics carry NumPy ints (a third-party sensor
    may build them so): it crashed with a traceback in ``write_into``."""
    import gentlegrasp.world.camera as cam

    orig = cam.sr305_intrinsics

    def np_intrinsics(width=640, height=480):
        k = orig(width, height)
        return CameraIntrinsics(np.int64(k.width), np.int64(k.height), k.fx, k.fy, k.cx, k.cy)

    monkeypatch.setattr(cam, "sr305_intrinsics", np_intrinsics)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        "backend:   {type: pybullet}\n"
        "sensor:    {type: sr305, width: 32, height: 32, seed: 0}\n"
        "estimator: {type: constant}\n"
        "scorer:    {type: fge}\n"
        "scene:     {mode: table, split: unknown, items: [snack_box], seed: 0}\n"
        "execute:   {enabled: false}\n"
        "output:    {images: false, top_k: 5}\n"
    )
    out = tmp_path / "o"
    code, _, err = run_main(["run", cfg, "--out", out], capsys)
    assert code == 0, err
    k = json.loads((out / "intrinsics.json").read_text())
    assert k["width"] == k["height"] == 32 and type(k["width"]) is int


@pytest.mark.parametrize(
    ("value", "want"),
    [
        (True, 'width: expected a positive whole number of pixels (an int), got true'),
        ("64", 'width: expected a positive whole number of pixels (an int), got "64"'),
        (-(10**30), "width: expected a positive whole number of pixels (an int), got "
         "-10000000000... (31 digits)"),
    ],
)  # fmt: skip
def test_from_dict_shows_the_json_value(value, want):
    """Review 42 D8: the values of a JSON file are shown as JSON (true, "64", null), not as
    Python's repr (True, '64', None); the constructor keeps Python's."""
    with pytest.raises(ValueError) as e:
        CameraIntrinsics.from_dict({**K, "width": value})
    assert str(e.value) == f"CameraIntrinsics.{want}"
    with pytest.raises(
        ValueError, match=r"^CameraIntrinsics\.cx: expected a finite number, got null$"
    ):
        CameraIntrinsics.from_dict({**K, "cx": None})
    with pytest.raises(
        ValueError, match=r"^CameraIntrinsics\.cx: expected a finite number, got None$"
    ):
        CameraIntrinsics(64, 48, 80.0, 80.0, None, 23.5)


@pytest.mark.parametrize(("value", "kind"), [(None, "null"), ([], "an array"), ("K", "a string")])
def test_the_viewer_says_what_candidates_json_intrinsics_is(tmp_path, value, kind):
    """Review 42 D8: ``"intrinsics": null`` or ``[]`` was taken as ``{}`` (``or {}``) and
    reported as "missing key 'width'"."""
    from gentlegrasp._viewer.sources import open_folder

    src, out = write_detect_input(tmp_path)
    doc = detect_doc(src, "fge")
    doc["intrinsics"] = value
    (out / "candidates.json").write_text(json.dumps(doc))
    with pytest.raises(UserError) as e:
        open_folder(out)
    assert str(e.value) == (
        f"{out / 'candidates.json'}: intrinsics: CameraIntrinsics: expected a mapping of width, "
        f"height, fx, fy, cx, cy, got {kind}"
    )
    assert e.value.exit_code == 2
    del doc["intrinsics"]
    (out / "candidates.json").write_text(json.dumps(doc))
    with pytest.raises(UserError, match=r"candidates.json: no 'intrinsics' \(a detect output"):
        open_folder(out)
