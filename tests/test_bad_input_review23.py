"""Review 23 D8 / D10: the FGE scorers' image scale checked before ``detect``'s estimator, with
a message for the case at hand (too-near depth pixels and ``--intrinsics``, ``--heights``,
``tip_depth``, ``--gripper-px``); upper bounds on the FGE options' metres; a 5,000-digit
integer in a YAML / JSON file or a flag as one short line without Python's advice; an OBJ with
1e308 vertices refused without numpy warnings."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import error_line, run_main, run_with_detect

from gentlegrasp.config import validate_model
from gentlegrasp.errors import ConfigError

H, W = 120, 160
#: focal length (px): gaussian_sigma 0.04 m is at most 300 px at a grasp level >= 32 mm away
F = 240.0


@pytest.fixture
def d(tmp_path) -> Path:
    p = tmp_path / "in"
    p.mkdir()
    depth = np.full((H, W), 0.6, np.float32)
    depth[40:80, 50:110] = 0.55  # a box on the table
    np.save(p / "depth.npy", depth)
    near = depth.copy()
    near[5:9, 60:70] = 1e-6  # 4 x 10 pixels at 1 um: the grasp level at 1 um + 20 + 10 mm
    np.save(p / "near.npy", near)
    K = {"width": W, "height": H, "fx": F, "fy": F, "cx": 79.5, "cy": 59.5}
    (p / "K.json").write_text(json.dumps(K))
    return p


@pytest.fixture
def no_estimator(monkeypatch):
    """The estimator may not be built: the image scale is refused before it (it took 5 s)."""
    import gentlegrasp_fge._detect as det

    def refuse(*a, **k):
        raise AssertionError("the estimator was built before the image scale was checked")

    monkeypatch.setattr(det, "_build_estimator", refuse)


def _detect(d, tmp_path, monkeypatch, capsys, *args) -> str:
    argv = ["detect", "--depth", d / "near.npy", "--intrinsics", d / "K.json", *args]
    return error_line(*run_with_detect([*argv, "--out", tmp_path / "o"], monkeypatch, capsys))


def test_scale_too_fine_near_pixels_before_the_estimator(
    d, tmp_path, monkeypatch, capsys, no_estimator
):
    """(a) the line names --depth, the 40 too-near pixels and the nearest, and --intrinsics;
    no px/m advice (no px/m can be given with --intrinsics); before the estimator."""
    line = _detect(
        d, tmp_path, monkeypatch, capsys, "--estimator", "constant", "--scorer", "stiffness_fge"
    )
    assert f"--depth {d / 'near.npy'}: 40 pixels nearer than" in line, line
    assert "the nearest 1e-06 m, at row 5, col 60" in line, line
    assert f"--intrinsics {d / 'K.json'} (240 px)" in line and "gaussian_sigma 0.04 m" in line
    assert "px/m" not in line and "failed in" not in line, line
    assert not (tmp_path / "o").exists()
    # the bound it gives is the one that works: just deeper than it runs, just nearer fails
    near = float(line.split("expected depth of at least ")[1].split(" m")[0])
    for z, ok in ((near * 1.01, True), (near * 0.99, False)):
        depth = np.load(d / "near.npy")
        depth[depth < 0.01] = z
        np.save(d / "near.npy", depth)
        code, _, err = run_with_detect(
            ["detect", "--depth", d / "near.npy", "--intrinsics", d / "K.json"]
            + ["--out", tmp_path / f"o{ok}"],
            monkeypatch,
            capsys,
        )
        assert (code == 0) == ok, (z, err)


def test_scale_too_fine_with_inpaint_and_stability(d, tmp_path, monkeypatch, capsys, no_estimator):
    for args in (["--inpaint"], ["--scorer", "stability", "--estimator", "constant"]):
        line = _detect(d, tmp_path, monkeypatch, capsys, *args)
        assert "40 pixels nearer than" in line and "px/m" not in line, (args, line)


def test_scale_too_fine_names_heights_tip_depth_and_gripper_px(d, tmp_path, monkeypatch, capsys):
    base = ["detect", "--depth", d / "depth.npy", "--out", tmp_path / "o"]
    K = ["--intrinsics", d / "K.json"]
    # --heights 570 mm above the 0.6 m table: the level 0.6 - 0.57 - 0.01 = 0.02 m (< 0.032)
    line = error_line(*run_with_detect([*base, *K, "--heights", "570"], monkeypatch, capsys))
    assert line.startswith("error: --heights 570: 570 mm above the support"), line
    assert "expected heights below" in line and "px/m" not in line, line
    h_max = float(line.split("expected heights below ")[1].split(" mm")[0])
    code, _, err = run_with_detect([*base, *K, "--heights", str(h_max - 1)], monkeypatch, capsys)
    assert code == 0, err
    cfg = tmp_path / "tip.yaml"
    cfg.write_text("tip_depth: 0.012\n")
    line = error_line(*run_with_detect([*base, *K, "--config", cfg], monkeypatch, capsys))
    assert line.startswith(f"error: {cfg}: tip_depth 0.012 puts the grasp level"), line
    assert "expected tip_depth at least" in line and "px/m" not in line, line
    cfg.write_text("gaussian_sigma: 0.5\n")
    line = error_line(
        *run_with_detect([*base, "--gripper-px", "21,5,3", "--config", cfg], monkeypatch, capsys)
    )
    assert "--gripper-px 21,5,3: at its image scale 1000 px/m (nominal" in line, line
    assert "give --px-per-m at most 600" in line, line


def test_the_scorers_own_message_for_the_intrinsics_scale(d):
    """`run` / `evaluate grasps` get the scorer's line: with the intrinsics' scale it names
    the grasp level and the nearest depth, not a px/m limit that cannot be set there."""
    from gentlegrasp.types import CameraIntrinsics, Frame, GripperSpec
    from gentlegrasp_fge import FGEScorer

    depth = np.load(d / "near.npy")
    K = CameraIntrinsics(W, H, F, F, 79.5, 59.5)
    frame = Frame(np.zeros((H, W, 3), np.uint8), depth, K, np.eye(4))
    with pytest.raises(ValueError) as e:
        FGEScorer().score(frame, None, GripperSpec())
    msg = str(e.value)
    assert "the grasp level 0.03 m from the camera (the nearest depth is 1e-06 m)" in msg, msg
    assert "at least 0.032 m from the camera" in msg and "px/m," not in msg, msg
    tip, ppm = FGEScorer().scale_excess(frame, GripperSpec())
    assert ppm == pytest.approx(F / (tip - 0.01)) and 0.04 * ppm > 300


@pytest.mark.parametrize(
    "key, value",
    [
        ("gaussian_sigma", 1e308),
        ("gaussian_sigma", float("inf")),
        ("opening", 1e308),
        ("nms_radius", 2.0),
        ("height_below_top", 1e308),
        ("support_clearance", 1e308),
        ("clutter_step", 1e308),
        ("clutter_min_area", 1e308),
        ("tip_depth", 1e308),
        ("heights", [0.01, 1e308]),
        ("pool_nms_radius", 1e308),
        ("pad_depth", 1e308),
        ("torque_ref", 1e308),
        ("max_torque_arm", 1e308),
        ("min_clearance", 1e308),
    ],
)
def test_metre_options_have_an_upper_bound(key, value):
    """(b) refused at option validation, naming the key (1e308 passed, then the scorer said
    "gaussian_sigma 1e+308 m inf px ... use at most 3e-306 px/m")."""
    from gentlegrasp_fge._options import StiffnessStabilityOptions

    with pytest.raises(ConfigError, match=rf"sc\.yaml: scorer\.{key}: .*(less than|at most)"):
        validate_model(StiffnessStabilityOptions, {key: value}, where="sc.yaml: scorer")


#: Review 27 D7: each metre option's bound, with the largest value it accepts (1 m lengths,
#: 100 m camera depth, 10 m heights); the value just above it is refused.
METRE_BOUNDS = [
    ("gaussian_sigma", 1.0),
    ("opening", 1.0),
    ("nms_radius", 1.0),
    ("height_below_top", 1.0),
    ("support_clearance", 1.0),
    ("clutter_step", 1.0),
    ("clutter_min_area", 1.0),
    ("tip_depth", 100.0),
    ("heights", 10.0),
    ("pool_nms_radius", 1.0),
    ("pad_depth", 1.0),
    ("torque_ref", 1.0),
    ("max_torque_arm", 1.0),
    ("min_clearance", 1.0),
]


@pytest.mark.parametrize("key, bound", METRE_BOUNDS, ids=[k for k, _ in METRE_BOUNDS])
def test_metre_options_accept_values_up_to_their_bound(key, bound):
    """A bound that is too strict (review 27's D1 / D3 class) fails here: 0.9 x the bound (an
    opening of 0.9 m) and the bound itself are accepted, 1.001 x the bound is refused."""
    from gentlegrasp_fge._options import StiffnessStabilityOptions

    def opts(v: float):
        value = [0.01, v] if key == "heights" else v
        return validate_model(StiffnessStabilityOptions, {key: value}, where="sc.yaml: scorer")

    for v in (0.9 * bound, bound):
        got = getattr(opts(v), key)
        assert (got[-1] if key == "heights" else got) == v
    with pytest.raises(ConfigError, match=rf"sc\.yaml: scorer\.{key}: .*(less than|at most)"):
        opts(bound * 1.001)


def test_gaussian_sigma_1e308_in_a_detect_config(d, tmp_path, monkeypatch, capsys):
    cfg = tmp_path / "big.yaml"
    cfg.write_text("gaussian_sigma: 1e+308\n")
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.npy", "--intrinsics", d / "K.json"]
            + ["--config", cfg, "--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    assert "gaussian_sigma" in line and "less than or equal to 1" in line, line


DIGITS = "9" * 5000


def test_a_5000_digit_integer_in_yaml_and_json(d, tmp_path, monkeypatch, capsys):
    """D10: one line naming the file and the digits, without Python's advice."""
    cfg = tmp_path / "big.yaml"
    cfg.write_text(f"top_k: {DIGITS}\n")
    line = error_line(*run_main(["validate", cfg], capsys))
    assert f"{cfg}: invalid value in the config file: an integer of 5000 digits" in line, line
    K = json.loads((d / "K.json").read_text())
    text = json.dumps(K).replace(f'"width": {W}', f'"width": {DIGITS}')
    (d / "K.json").write_text(text)
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.npy", "--intrinsics", d / "K.json"]
            + ["--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    assert "K.json: invalid value in the camera intrinsics JSON" in line, line
    assert "an integer of 5000 digits; expected at most 4300 digits" in line, line
    for ln in (line,):
        assert "set_int_max_str_digits" not in ln and len(ln) < 300, ln


@pytest.mark.parametrize(
    "flag, value",
    [
        ("--margin", DIGITS),
        ("--px-per-m", DIGITS),
        ("--gripper-px", DIGITS + ",3,3"),
        ("--roi", "0,0," + DIGITS + ",3"),
    ],
)
def test_a_5000_digit_flag_value_is_cut(d, tmp_path, monkeypatch, capsys, flag, value):
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.npy", "--intrinsics", d / "K.json"]
            + [flag, value, "--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    assert flag in line and re.search(r"\.\.\. \(50\d\d characters\)", line), line
    assert len(line) < 400, line


@pytest.mark.parametrize("bad", ["1e308", "nan", "-1e308"])
def test_obj_with_huge_vertices_no_numpy_warning(tmp_path, capsys, bad):
    """D10: an OBJ vertex of 1e308 gave two numpy RuntimeWarning lines (rounding the
    vertices overflowed), then "not consistently wound"; NaN said "not watertight"."""
    obj = tmp_path / "bad.obj"
    obj.write_text(
        f"v 0 0 0\nv 0.05 0 0\nv 0 {bad} 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    )
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        line = error_line(
            *run_main(
                ["items", "add", obj, "--name", "bad", "--stiffness", "50", "--mass", "0.1"]
                + ["--out", tmp_path / "items"],
                capsys,
            )
        )
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)], seen
    assert f"{obj}: vertex 3 (0, {float(bad):g}, 0) is not allowed" in line, line
    assert "finite coordinates within +-1e+09 file units" in line, line
    assert not (tmp_path / "items" / "bad").exists()
