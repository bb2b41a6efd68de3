"""Review 41 D6: ``CameraIntrinsics.from_dict`` ran ``int()`` / ``float()`` before the
constructor: a width of 64.9 became 64, "64" and fx "250" were taken, and fx "abc" failed with
"could not convert string to float: 'abc'", naming no key. It now passes the values as they
are, so it is as strict as the constructor, and width / height are whole numbers as
``depthio.check_intrinsics`` (``--intrinsics``) has them: an int, not a float (even 64.0, which
check_intrinsics refuses too) nor a bool. Every error names the key; the viewer's and
``evaluate stiffness``'s lines name the file (test_pix2pix_evaluate_estimator.py for the
latter)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _viewer_helpers import detect_doc, write_detect_input

from gentlegrasp import CameraIntrinsics
from gentlegrasp.depthio import check_intrinsics
from gentlegrasp.errors import UserError

K = {"width": 64, "height": 48, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}
WHOLE = "expected a positive whole number of pixels (an int), got"


def test_a_good_mapping_gives_the_same_intrinsics_as_the_constructor():
    k = CameraIntrinsics.from_dict({**K, "fx": 80, "note": "other keys are ignored"})
    assert k == CameraIntrinsics(64, 48, 80.0, 80.0, 31.5, 23.5) and type(k.fx) is float
    assert CameraIntrinsics.from_dict(k.to_dict()) == k
    assert CameraIntrinsics.from_dict({**K, "width": np.int64(64)}).width == 64


@pytest.mark.parametrize(
    ("key", "value", "want"),
    [
        ("width", 64.9, f"width: {WHOLE} 64.9"),  # was truncated to 64
        ("width", 64.0, f"width: {WHOLE} 64.0"),
        ("height", "48", f'height: {WHOLE} "48"'),  # was taken; JSON since review 42 D8
        ("height", True, f"height: {WHOLE} true"),
        ("width", 0, f"width: {WHOLE} 0"),
        pytest.param("width", -(10**400), f"width: {WHOLE} -10000000000... (401 digits)", id="w"),
        ("fx", "250", 'fx: expected a positive finite number, got "250"'),  # was taken
        ("fx", "abc", 'fx: expected a positive finite number, got "abc"'),  # named no key
        ("fy", None, "fy: expected a positive finite number, got null"),
        ("cx", [31.5], "cx: expected a finite number, got [31.5]"),
        pytest.param(
            "cy",
            -(10**400),
            "cy: expected a finite number, got -10000000000... (401 digits)",
            id="cy",
        ),
    ],
)
def test_from_dict_is_as_strict_as_the_constructor_and_names_the_key(key, value, want):
    with pytest.raises(ValueError) as e:
        CameraIntrinsics.from_dict({**K, key: value})
    assert str(e.value) == f"CameraIntrinsics.{want}"
    args = [{**K, key: value}[k] for k in K]
    with pytest.raises(ValueError) as c:
        CameraIntrinsics(*args)
    # the constructor's own message, with the value as Python writes it (from_dict's is the
    # JSON file's spelling: review 42 D8)
    json_shown = want.split(" got ")[-1]
    py_shown = {'"48"': "'48'", "true": "True", '"250"': "'250'", '"abc"': "'abc'", "null": "None"}
    py = want[: -len(json_shown)] + py_shown.get(json_shown, json_shown)
    assert str(c.value) == f"CameraIntrinsics.{py}"


@pytest.mark.parametrize("value", [64.0, 64.9, True, "64"])
def test_width_is_refused_where_check_intrinsics_refuses_it(value):
    """The reference: what ``--intrinsics`` allows for a width."""
    with pytest.raises(UserError, match="expected a whole number of pixels"):
        check_intrinsics({**K, "width": value}, "K.json")
    with pytest.raises(ValueError, match=r"CameraIntrinsics\.width: expected a positive whole"):
        CameraIntrinsics.from_dict({**K, "width": value})


@pytest.mark.parametrize(
    ("d", "want"),
    [
        ({k: v for k, v in K.items() if k != "fy"}, "CameraIntrinsics: missing key 'fy'"),
        (
            [64, 48],
            "CameraIntrinsics: expected a mapping of width, height, fx, fy, cx, cy, got an array",
        ),
        (
            "K.json",
            "CameraIntrinsics: expected a mapping of width, height, fx, fy, cx, cy, got a string",
        ),
        (None, "CameraIntrinsics: expected a mapping of width, height, fx, fy, cx, cy, got null"),
    ],
)
def test_a_missing_key_or_not_a_mapping_is_said(d, want):
    with pytest.raises(ValueError) as e:
        CameraIntrinsics.from_dict(d)
    assert str(e.value) == want


@pytest.mark.parametrize(
    ("key", "value", "want"),
    [
        ("width", 32.9, f"width: {WHOLE} 32.9"),
        ("fx", "30", 'fx: expected a positive finite number, got "30"'),
        ("fx", "abc", 'fx: expected a positive finite number, got "abc"'),
        ("width", True, f"width: {WHOLE} true"),  # True before review 42 D8
        ("fx", None, "fx: expected a positive finite number, got null"),
    ],
)
def test_the_viewer_names_candidates_json_and_the_key(tmp_path, key, value, want):
    """``gentlegrasp view`` of a detect output: one UserError (exit 2) naming the file."""
    from gentlegrasp._viewer.sources import open_folder

    src, out = write_detect_input(tmp_path)
    doc = detect_doc(src, "fge")
    doc["intrinsics"][key] = value
    (out / "candidates.json").write_text(json.dumps(doc))
    with pytest.raises(UserError) as e:
        open_folder(out)
    assert str(e.value) == f"{out / 'candidates.json'}: intrinsics: CameraIntrinsics.{want}"
    assert e.value.exit_code == 2
