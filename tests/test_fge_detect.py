"""``gentlegrasp detect`` end to end on tiny PNG files, and its error messages."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click
import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from gentlegrasp.errors import UserError
from gentlegrasp_fge import plugin
from gentlegrasp_fge._detect import detect_command

H, W = 96, 128


@pytest.fixture
def files(tmp_path):
    """A 16-bit depth PNG (mm) of a 100 x 30 mm bar on a table 500 mm away, its stiffness PNG
    (hard right end), intrinsics JSON and an 8-bit height map of the same scene."""
    depth = np.full((H, W), 500, np.uint16)
    depth[40:52, 30:100] = 460  # 70 x 12 px bar, 40 mm tall
    depth[2:4, 2:4] = 0  # missing pixels
    cv2.imwrite(str(tmp_path / "depth.png"), depth)
    stiff = np.zeros((H, W), np.uint8)
    stiff[40:52, 30:100] = 60
    stiff[40:52, 80:100] = 240
    cv2.imwrite(str(tmp_path / "stiff.png"), stiff)
    K = {"width": W, "height": H, "fx": 140.0, "fy": 140.0, "cx": (W - 1) / 2, "cy": (H - 1) / 2}
    (tmp_path / "K.json").write_text(json.dumps(K))
    height = np.zeros((H, W), np.uint8)
    height[40:52, 30:100] = 40  # 1 mm per level
    cv2.imwrite(str(tmp_path / "height.png"), height)
    return tmp_path


def invoke(args):
    return CliRunner().invoke(detect_command, [str(a) for a in args], catch_exceptions=True)


def test_detect_end_to_end(files):
    out = files / "out"
    r = invoke(["--depth", files / "depth.png", "--intrinsics", files / "K.json", "--out", out])
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert "best at row" in r.output
    doc = json.loads((out / "candidates.json").read_text())
    assert doc["format"] == "gentlegrasp.candidates/1" and doc["scorer"] == "fge"
    assert doc["missing_pixels"] == 4
    cands = doc["candidates"]
    assert len(cands) == 5
    best = cands[0]
    # closing across the horizontal bar, near its middle
    assert best["angle_deg"] == pytest.approx(90.0)
    assert abs(best["row"] - 45.5) <= 2 and 30 <= best["col"] <= 100
    assert len(best["pose_cam"]) == 4 and best["depth_m"] == pytest.approx(
        best["info"]["tip_depth_m"]
    )
    img = cv2.imread(str(out / "grasps.png"), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] % H == 0 and img.shape[1] % W == 0
    red = (img[..., 2] > 200) & (img[..., 1] < 60) & (img[..., 0] < 60)
    assert red.sum() > 20  # the best grasp is drawn in red


def test_detect_stiffness_px_per_m_and_height_map(files):
    out = files / "o2"
    r = invoke(
        [
            "--depth",
            files / "depth.png",
            "--scorer",
            "stiffness_fge",
            "--stiffness",
            files / "stiff.png",
            "--px-per-m",
            300,
            "--top-k",
            2,
            "--out",
            out,
        ]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    doc = json.loads((out / "candidates.json").read_text())
    assert len(doc["candidates"]) == 2
    assert doc["options"]["px_per_m"] == 300
    best = doc["candidates"][0]
    assert best["info"]["px_per_m"] == 300
    assert best["info"]["center_xy"][0] >= 75  # towards the hard end (cols 80-99), bar centre 65
    assert best["info"]["mean_stiffness"] > 0.7
    # the same scene as an 8-bit height map (1 mm / level), orthographic scale
    out3 = files / "o3"
    r = invoke(
        [
            "--depth",
            files / "height.png",
            "--height-scale",
            0.001,
            "--camera-height",
            0.5,
            "--px-per-m",
            300,
            "--out",
            out3,
        ]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    d3 = json.loads((out3 / "candidates.json").read_text())
    assert d3["candidates"][0]["angle_deg"] == pytest.approx(90.0)


def test_detect_empty_scene(files):
    flat = np.full((H, W), 500, np.uint16)
    cv2.imwrite(str(files / "flat.png"), flat)
    r = invoke(["--depth", files / "flat.png", "--px-per-m", 300, "--out", files / "e"])
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert "no grasp found" in r.output
    assert json.loads((files / "e" / "candidates.json").read_text())["candidates"] == []


@pytest.mark.parametrize(
    "make, args, message",
    [
        (None, ["--depth", "nope.png", "--px-per-m", 300], "file not found"),
        ("rgb", ["--depth", "rgb.png", "--px-per-m", 300], "different channels"),
        ("zeros", ["--depth", "zeros.png", "--px-per-m", 300], "no valid pixel"),
        (None, ["--depth", "height.png", "--px-per-m", 300], "needs --height-scale"),
        (None, ["--depth", "depth.png"], "--intrinsics FILE"),
        (None, ["--depth", "depth.png", "--px-per-m", 300, "--intrinsics", "K.json"], "not both"),
        ("badK", ["--depth", "depth.png", "--intrinsics", "badK.json"], "fx"),
        (
            "sizeK",
            ["--depth", "depth.png", "--intrinsics", "sizeK.json"],
            "intrinsics are for 64x64",
        ),
        (
            None,
            ["--depth", "depth.png", "--px-per-m", 300, "--scorer", "stiffness_fge"],
            "needs --stiffness",
        ),
        (
            "small",
            [
                "--depth",
                "depth.png",
                "--px-per-m",
                300,
                "--scorer",
                "stiffness_fge",
                "--stiffness",
                "small.png",
            ],
            "differs from the depth image",
        ),
        (
            "cfg",
            ["--depth", "depth.png", "--px-per-m", 300, "--config", "cfg.yaml"],
            "orientations",
        ),
    ],
)
def test_detect_bad_input(files, make, args, message):
    if make == "rgb":
        colour = np.zeros((H, W, 3), np.uint8)
        colour[..., 2] = 200  # a colour picture; a grey one saved as RGB is accepted
        cv2.imwrite(str(files / "rgb.png"), colour)
    elif make == "zeros":
        cv2.imwrite(str(files / "zeros.png"), np.zeros((H, W), np.uint16))
    elif make == "badK":
        (files / "badK.json").write_text(
            json.dumps({"width": W, "height": H, "fx": -1, "fy": 1, "cx": 1, "cy": 1})
        )
    elif make == "sizeK":
        (files / "sizeK.json").write_text(
            json.dumps({"width": 64, "height": 64, "fx": 1, "fy": 1, "cx": 1, "cy": 1})
        )
    elif make == "small":
        cv2.imwrite(str(files / "small.png"), np.zeros((10, 10), np.uint8))
    elif make == "cfg":
        (files / "cfg.yaml").write_text("orientations: 0\n")
    args = [
        files / a if isinstance(a, str) and a.endswith((".png", ".json", ".yaml")) else a
        for a in args
    ]
    r = invoke([*args, "--out", files / "bad"])
    assert r.exit_code != 0
    assert isinstance(r.exception, UserError), repr(r.exception)
    assert message in str(r.exception)


def test_detect_registers_on_the_root_cli(files):
    group = click.Group("gentlegrasp")
    plugin.register_commands(group)
    assert "detect" in group.commands
    r = CliRunner().invoke(
        group,
        [
            "detect",
            "--depth",
            str(files / "depth.png"),
            "--px-per-m",
            "300",
            "--config",
            str(files / "c.yaml"),
            "--out",
            str(files / "g"),
        ],
        catch_exceptions=True,
    )
    assert isinstance(r.exception, UserError) and "config file not found" in str(r.exception)
    (files / "c.yaml").write_text("orientations: 4\ngripper:\n  max_opening: 0.1\n")
    r = CliRunner().invoke(
        group,
        [
            "detect",
            "--depth",
            str(files / "depth.png"),
            "--px-per-m",
            "300",
            "--config",
            str(files / "c.yaml"),
            "--inpaint",
            "--out",
            str(files / "g"),
        ],
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    doc = json.loads((files / "g" / "candidates.json").read_text())
    assert doc["options"]["orientations"] == 4 and doc["gripper"]["max_opening"] == 0.1
    assert doc["inpainted"] is True
    assert all(math.isclose(c["opening_m"], 0.1) for c in doc["candidates"])


def test_gentlegrasp_main_exit_status(files, capsys, monkeypatch):
    """Through the real console entry point: a user error exits 2 with one clear line."""
    from gentlegrasp.cli import cli, main

    # other tests may have loaded the root CLI against a registry without this plugin
    monkeypatch.setitem(cli.commands, "detect", detect_command)

    with pytest.raises(SystemExit) as e:
        main(["detect", "--depth", str(files / "depth.png"), "--out", str(files / "m")])
    assert e.value.code == 2
    assert "give --intrinsics FILE" in capsys.readouterr().err
    main(
        [
            "detect",
            "--depth",
            str(files / "depth.png"),
            "--intrinsics",
            str(files / "K.json"),
            "--out",
            str(files / "m"),
        ]
    )
    assert (files / "m" / "candidates.json").is_file()


def test_draw_top_limits_the_picture_not_the_candidates(files):
    """--draw-top N: grasps.png shows the N best; candidates.json keeps top_k. The picture with
    0 drawn is the plain depth picture, with 1 it differs from it only where the best grasp is."""
    pics = {}
    (files / "o4.yaml").write_text("orientations: 4\n")
    for n in (0, 1, 5):
        r = invoke(
            ["--depth", files / "depth.png", "--intrinsics", files / "K.json", "--top-k", 5]
            + ["--config", files / "o4.yaml", "--draw-top", n, "--out", files / f"d{n}"]
        )
        assert r.exit_code == 0, r.output + repr(r.exception)
        doc = json.loads((files / f"d{n}" / "candidates.json").read_text())
        assert len(doc["candidates"]) == 5 and doc["drawn"] == n
        pics[n] = cv2.imread(str(files / f"d{n}" / "grasps.png"))
    grey = pics[0]
    assert np.array_equal(grey[..., 0], grey[..., 1]) and np.array_equal(grey[..., 1], grey[..., 2])
    assert not np.array_equal(pics[1], pics[0]) and not np.array_equal(pics[5], pics[1])
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--draw-top", -1, "--out", files / "x"]
    )
    assert r.exit_code == 2 and "--draw-top" in r.output


# ------------------------------------------------ templates in pixels, heights, margin, roi
def _doc(out):
    return json.loads((out / "candidates.json").read_text())


def test_detect_gripper_px_is_exact_at_any_scale(files):
    """--gripper-px sets the template sizes in pixels whatever the image scale: without
    intrinsics (nominal 1000 px/m), with --intrinsics (140 px focal at 0.5 m: 280 px/m) and with
    --px-per-m."""
    runs = {
        "nominal": [],
        "intrinsics": ["--intrinsics", files / "K.json"],
        "px": ["--px-per-m", 450],
    }
    scales = {}
    for name, extra in runs.items():
        out = files / f"gpx_{name}"
        r = invoke(["--depth", files / "depth.png", "--gripper-px", "31,7,3", *extra, "--out", out])
        assert r.exit_code == 0, r.output + repr(r.exception)
        doc = _doc(out)
        assert doc["gripper_px"] == [31, 7, 3]
        c = doc["candidates"][0]
        assert c["info"]["template_px"] == {"half_opening": 15, "half_width": 3, "thickness": 3}
        assert 40 <= c["row"] < 52 and 30 <= c["col"] < 100  # on the bar
        scales[name] = doc["options"]["px_per_m"]
    assert scales["nominal"] == 1000.0 and scales["px"] == 450.0
    assert scales["intrinsics"] == pytest.approx(140.0 / 0.5)


@pytest.mark.parametrize(
    "value",
    ["31,7", "31,7,3,1", "a,7,3", "0,7,3", "31,-7,3", "31.5,7,3", ""],
)
def test_detect_gripper_px_bad_values(files, value):
    r = invoke(["--depth", files / "depth.png", "--gripper-px", value, "--out", files / "bad"])
    assert r.exit_code != 0 and isinstance(r.exception, UserError), repr(r.exception)
    msg = str(r.exception)
    assert msg.startswith("--gripper-px") and "three whole numbers" in msg and "\n" not in msg
    assert not (files / "bad").exists()


def test_detect_gripper_px_mixed_with_metres(files):
    (files / "g.yaml").write_text("gripper:\n  max_opening: 0.1\n  grasp_depth: 0.01\n")
    (files / "s.yaml").write_text("opening: 0.05\n")
    for cfg, key in (("g.yaml", "max_opening"), ("s.yaml", "opening")):
        r = invoke(
            [
                "--depth",
                files / "depth.png",
                "--gripper-px",
                "31,7,3",
                "--config",
                files / cfg,
                "--out",
                files / "bad",
            ]
        )
        assert isinstance(r.exception, UserError), repr(r.exception)
        assert "in pixels" in str(r.exception) and key in str(r.exception)
    # grasp_depth (along the camera axis) may still come from the config
    (files / "d.yaml").write_text("gripper:\n  grasp_depth: 0.01\n")
    out = files / "ok"
    r = invoke(
        ["--depth", files / "depth.png", "--gripper-px", "31,7,3", "--config", files / "d.yaml"]
        + ["--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert _doc(out)["gripper"]["grasp_depth"] == 0.01


def test_detect_heights_in_mm_above_the_support(files):
    """The bar's top is 40 mm above the table (the support). A height is the fingertip level
    above the support; the pads reach grasp_depth (20 mm) above it, and contact needs the
    surface above the pads: at 10 mm (pads 10-30 mm) the bar is contact, at 25 and 30 mm (pads
    up to 45 / 50 mm) it is only a collision."""
    out = files / "h"
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--heights", "10,30,25"]
        + ["--top-k", 8, "--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    doc = _doc(out)
    assert doc["options"]["heights"] == [0.01, 0.03, 0.025]
    hs = {round(c["info"]["height"], 6) for c in doc["candidates"]}
    assert hs == {0.01}
    for c in doc["candidates"]:
        assert c["info"]["tip_depth_m"] == pytest.approx(0.5 - c["info"]["height"])
    # 10 mm alone: the same best grasp; 30 mm alone: nothing to grasp
    out1 = files / "h1"
    for value, want in (("10", doc["candidates"][0]), ("30", None)):
        r = invoke(
            ["--depth", files / "depth.png", "--px-per-m", 300, "--heights", value, "--out", out1]
        )
        assert r.exit_code == 0, r.output + repr(r.exception)
        cands = _doc(out1)["candidates"]
        key = ("row", "col", "angle_deg", "score", "depth_m")
        got = None if not cands else [cands[0][k] for k in key]
        assert got == (None if want is None else [want[k] for k in key])


@pytest.mark.parametrize(
    "value", ["0", "-5", "a,10", "10,10", ",".join(["5"] * 3), "nan", "", "1e9"]
)
def test_detect_heights_bad_values(files, value):
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--heights", value]
        + ["--out", files / "bad"]
    )
    assert isinstance(r.exception, UserError), repr(r.exception)
    assert str(r.exception).startswith("--heights") and "millimetres" in str(r.exception)


def test_detect_heights_any_number(files):
    levels = ",".join(str(5 + 2 * i) for i in range(12))  # 12 heights: two code planes
    out = files / "many"
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--heights", levels, "--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert len(_doc(out)["options"]["heights"]) == 12 and _doc(out)["candidates"]
    # 40 heights: six code planes, more than one warp takes (28 was the cap before)
    levels = ",".join(str(1 + 1.5 * i) for i in range(40))
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--heights", levels, "--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert len(_doc(out)["options"]["heights"]) == 40 and _doc(out)["candidates"]


def test_detect_heights_over_the_pixel_level_budget(files, monkeypatch):
    """More heights than the scorer's pixel-level budget: a UserError (one line, exit 2) naming
    the count, the frame and how many fit (the budget made small so the test stays fast)."""
    import gentlegrasp_fge._scorer as scorer

    H, W = cv2.imread(str(files / "depth.png"), cv2.IMREAD_UNCHANGED).shape[:2]
    monkeypatch.setattr(scorer, "MAX_PIXEL_LEVELS", H * W * 5)
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300]
        + ["--heights", ",".join(str(1 + i) for i in range(6)), "--out", files / "bad"]
    )
    assert isinstance(r.exception, UserError), r.output + repr(r.exception)  # exit 2
    msg = str(r.exception)
    assert msg.startswith("--heights") and "heights (6)" in msg and f"{W} x {H}" in msg
    assert "at most 5 heights" in msg


def test_detect_margin_and_roi_restrict_centres(files):
    out = files / "m"
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--margin", 47, "--top-k", 10]
        + ["--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    cands = _doc(out)["candidates"]
    assert cands and all(47 <= c["row"] < H - 47 and 47 <= c["col"] < W - 47 for c in cands)
    free = _doc(out)  # without the margin the grasps spread along the whole bar
    out2 = files / "r"
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--roi", "85,0,128,96", "--top-k", 10]
        + ["--out", out2]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    doc = _doc(out2)
    assert doc["options"]["roi"] == [85, 0, 128, 96]
    assert doc["candidates"] and all(c["col"] >= 85 for c in doc["candidates"])
    assert free["candidates"][0]["col"] < 85  # the region really changed the answer


@pytest.mark.parametrize(
    "args, message",
    [
        (["--margin", 48], "leaves no grasp centre in the 128x96 image"),
        (["--roi", "0,0,129,96"], "for this 128x96 image"),
        (["--roi", "10,10,5,20"], "0 <= x0 < x1 <= 128"),
        (["--roi", "1,2,3"], "x0,y0,x1,y1"),
        (["--roi", "a,0,5,5"], "x0,y0,x1,y1"),
        (["--roi", "0,0,10,10", "--margin", 10], "inside --roi"),
    ],
)
def test_detect_margin_roi_bad_values(files, args, message):
    r = invoke(["--depth", files / "depth.png", "--px-per-m", 300, *args, "--out", files / "bad"])
    assert isinstance(r.exception, UserError), repr(r.exception)
    assert message in str(r.exception) and "\n" not in str(r.exception)
    assert not (files / "bad").exists()


def test_detect_margin_negative_is_a_usage_error(files):
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--margin", -1, "--out", files / "b"]
    )
    assert r.exit_code == 2 and "--margin" in r.output


@pytest.mark.parametrize(
    "yaml, message",
    [
        ("heights: [0.01, 0.01]\n", "distinct"),
        ("heights: [0.01, -0.02]\n", "positive"),
        ("heights: [0.01]\nsupport_percentile: null\n", "support_percentile"),
        ("heights: [0.01]\ntip_depth: 0.45\n", "not both"),
        ("roi: [10, 10, 5, 20]\n", "0 <= x0 < x1"),
        ("roi: [0, 0, 500, 20]\n", "o.yaml: roi [0, 0, 500, 20]: expected x0,y0,x1,y1"),
        ("margin: -1\n", "margin"),
        ("threads: 0\n", "threads"),
    ],
)
def test_detect_config_heights_roi_threads_checked(files, yaml, message):
    """The same options from a --config file are checked too (one line, exit 2)."""
    (files / "o.yaml").write_text(yaml)
    r = invoke(
        ["--depth", files / "depth.png", "--px-per-m", 300, "--config", files / "o.yaml"]
        + ["--out", files / "bad"]
    )
    assert isinstance(r.exception, UserError), repr(r.exception)
    assert message in str(r.exception)
    assert not (files / "bad").exists()


# ------------------------------------------------ impossible hands, why no grasp, the scale
def test_detect_gripper_px_one_pixel_at_any_scale(files):
    """1 px sizes are the engine's minimum: 1 px / 103 px/m * 103 px/m rounds to just under
    1 px, which the engine used to refuse deep in the scorer."""
    out = files / "one"
    r = invoke(
        ["--depth", files / "depth.png", "--gripper-px", "1,1,1", "--px-per-m", 103, "--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    tpx = _doc(out)["candidates"][0]["info"]["template_px"]
    assert tpx == {"half_opening": 0, "half_width": 0, "thickness": 1}


def test_detect_gripper_px_hand_larger_than_the_image(files):
    """A hand that fits in the image at no orientation is refused before scoring; one that
    fits only diagonally is not."""
    for value in ("31,7,100", "31,130,3"):  # 231 px long in a 128 x 96 image; 131 px wide
        r = invoke(["--depth", files / "depth.png", "--gripper-px", value, "--out", files / "b"])
        assert isinstance(r.exception, UserError), repr(r.exception)
        msg = str(r.exception)
        assert msg.startswith(f"--gripper-px {value}: the hand") and "128x96" in msg, msg
        assert "\n" not in msg and not (files / "b").exists()
    # 151 px long: more than the width, less than the diagonal (160 px)
    r = invoke(["--depth", files / "depth.png", "--gripper-px", "141,1,5", "--out", files / "d"])
    assert r.exit_code == 0, r.output + repr(r.exception)
    # with missing: free the outside is free space: no refusal
    (files / "free.yaml").write_text("missing: free\n")
    r = invoke(
        ["--depth", files / "depth.png", "--gripper-px", "31,7,100", "--config"]
        + [files / "free.yaml", "--out", files / "f"]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)


def test_hand_fits_is_necessary_for_a_grasp():
    """hand_fits False -> the engine finds no grasp even with contact everywhere and no
    collision inside the image (its outside colliding); a hand well inside -> one."""
    from gentlegrasp_fge._engine import LevelSpec, encode_levels, evaluate
    from gentlegrasp_fge._templates import HandTemplates, hand_fits

    shape = (40, 60)
    for h, g, t, fits in (
        (10, 3, 2, True),
        (25, 3, 4, True),
        (5, 25, 1, True),
        (30, 3, 6, False),
        (5, 35, 1, False),
    ):
        T = HandTemplates(h, g, t, 8, 1000.0, 0.01)
        assert hand_fits(T, shape) is fits, (h, g, t)
        codes = encode_levels([np.ones(shape, bool)], [np.zeros(shape, bool)])
        peaks, _ = evaluate(codes, [LevelSpec(T)], top_k=1, outside_collision=True)
        assert bool(peaks) is fits, (h, g, t)


REAL = Path(__file__).parent / "data" / "real"


@pytest.mark.parametrize(
    "args, reason",
    [
        (["--heights", "0.01,0.02"], "the fingers collide everywhere"),  # metres typed as mm
        (["--heights", "100"], "no surface rises above the contact level"),
        (["--roi", "0,0,3,3"], "no grasp centre allowed by --roi / --margin keeps the whole hand"),
        (["--gripper-px", "5,11,4"], "the opening (5 px) is narrower than the items"),
    ],
)
def test_detect_says_why_no_grasp(tmp_path, args, reason):
    """The real 320 x 240 frame (a noisy table): each used to say "empty scene"."""
    out = tmp_path / "none"
    r = invoke(
        ["--depth", REAL / "depth_000.png", "--intrinsics", REAL / "intrinsics.json"]
        + [*args, "--out", out]
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    line = r.output.splitlines()[0]
    assert line.startswith("no grasp found") and reason in line, line
    assert "empty scene" not in line
    assert reason in _doc(out)["no_grasp_reason"]
    if "--heights" in args:
        assert "fingertip height(s) " + ", ".join(args[1].split(",")[::-1]) + " mm" in line


def test_detect_flat_scene_is_still_empty(files):
    flat = np.full((H, W), 500, np.uint16)
    cv2.imwrite(str(files / "flat.png"), flat)
    r = invoke(["--depth", files / "flat.png", "--px-per-m", 300, "--out", files / "e"])
    assert "(empty scene at this grasp height)" in r.output


def test_detect_gripper_px_opening_wider_than_the_gripper_warns(files, monkeypatch, capsys):
    """With an image scale, an opening wider than GripperSpec's stroke warns (stderr, one
    line) and still runs; without one the summary gives the opening in pixels."""
    from _cli_helpers import run_with_detect

    from gentlegrasp.types import GripperSpec

    d = files / "depth.png"
    stroke_px = GripperSpec().max_opening * 300
    wide = f"{int(stroke_px) + 3},7,3"  # 45 px at 300 px/m: 150 mm
    code, out, err = run_with_detect(
        ["detect", "--depth", d, "--px-per-m", 300, "--gripper-px", wide, "--out", files / "w"],
        monkeypatch,
        capsys,
    )
    assert code == 0, err
    warn = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warn) == 1 and "150 mm, wider than the 2F-140's 140 mm stroke" in warn[0], err
    assert "opening 150 mm" in out
    code, out, err = run_with_detect(
        ["detect", "--depth", d, "--px-per-m", 300, "--gripper-px", "31,7,3", "--out", files / "n"],
        monkeypatch,
        capsys,
    )
    assert code == 0 and "warning" not in err, err
    code, out, err = run_with_detect(
        ["detect", "--depth", d, "--gripper-px", "59,7,3", "--out", files / "m"],
        monkeypatch,
        capsys,
    )
    assert code == 0 and "warning" not in err, err  # nominal scale: mm are meaningless
    assert "opening 59 px (no image scale" in out and "mm," not in out.split("opening")[1][:40]


def test_detect_heights_refusals_are_short_and_name_the_config(files, monkeypatch):
    """Review 18 D4: the scorer's refusal of too many heights repeated the whole --heights
    value (42.7 KB for 6991 values); D7: heights from --config over the budget read as a
    plugin crash naming neither key nor file."""
    import gentlegrasp_fge._scorer as scorer

    H, W = cv2.imread(str(files / "depth.png"), cv2.IMREAD_UNCHANGED).shape[:2]
    monkeypatch.setattr(scorer, "MAX_PIXEL_LEVELS", H * W * 5)
    many = ",".join(f"{1 + 0.01 * i:.2f}" for i in range(400))
    r = invoke(["--depth", files / "depth.png", "--px-per-m", 300, "--heights", many]
               + ["--out", files / "bad"])  # fmt: skip
    assert isinstance(r.exception, UserError), repr(r.exception)
    msg = str(r.exception)
    assert len(msg) < 400 and "characters)" in msg and "heights (400)" in msg, msg
    cfg = files / "h.yaml"
    cfg.write_text("heights: [" + ", ".join(f"{0.001 * (1 + i)}" for i in range(6)) + "]\n")
    r = invoke(["--depth", files / "depth.png", "--px-per-m", 300, "--config", cfg]
               + ["--out", files / "bad2"])  # fmt: skip
    assert isinstance(r.exception, UserError), repr(r.exception)
    msg = str(r.exception)
    assert msg.startswith(f"{cfg}: heights (6)") and "at most 5 heights" in msg, msg
    nested = files / "p.yaml"  # a pipeline config's scorer section
    nested.write_text("scorer:\n  type: fge\n  " + cfg.read_text())
    r = invoke(["--depth", files / "depth.png", "--px-per-m", 300, "--config", nested]
               + ["--out", files / "bad3"])  # fmt: skip
    assert str(r.exception).startswith(f"{nested}: scorer: heights (6)"), r.exception


@pytest.mark.parametrize(
    "text, key",
    [
        ("orientations: -3\n", "orientations: Input should be greater than or equal to 1"),
        ("contact_source: segmentation\n", "contact_source: 'segmentation' needs"),
        ("roi: [0, 0, 5000, 10]\n", "roi [0, 0, 5000, 10]: expected x0,y0,x1,y1"),
    ],
)
def test_a_config_error_names_the_key_where_the_file_has_it(files, text, key):
    """A flat file of scorer options names ``FILE: key``; a pipeline config's ``scorer:``
    section ``FILE: scorer.key`` (review 19 D8: a flat file's keys were named ``scorer.key``,
    a key the file does not have)."""
    flat, nested = files / "flat.yaml", files / "nested.yaml"
    flat.write_text(text)
    nested.write_text("scorer:\n  type: fge\n  " + text)
    for cfg, want in ((flat, f"{flat}: {key}"), (nested, f"{nested}: scorer.{key}")):
        r = invoke(["--depth", files / "depth.png", "--px-per-m", 300, "--config", cfg]
                   + ["--out", files / "bad"])  # fmt: skip
        assert isinstance(r.exception, UserError), repr(r.exception)
        assert str(r.exception).startswith(want), (str(r.exception), want)


def test_the_no_grasp_line_names_few_heights_and_counts_many():
    """Review 18 D5: 5000 heights made a 34 KB no-grasp line, distinct heights printed alike."""
    from gentlegrasp_fge._detect import _at_heights

    tail = " mm above the support"
    assert _at_heights([0.01, 0.0125, 0.02]) == "at fingertip height(s) 10, 12.5, 20" + tail
    assert _at_heights([0.35, 0.34999]) == "at fingertip height(s) 350, 349.99" + tail
    line = _at_heights([0.3 + 1e-5 * i for i in range(5000)])
    assert line == "at 5000 fingertip heights, 300-349.99" + tail, line


def test_a_second_detect_on_the_same_out_is_refused_before_it_reads_anything(
    files, capsys, monkeypatch
):
    """Was (review 30 D7): `detect` took --out's lock only at the swap: two on one --out
    (`--scorer eq8`, then `--scorer fge` 0.3 s later) both printed `wrote ...` and exited 0,
    and OUT held the second one's only. Now the lock comes first (held here, as a running
    command holds it): one line, exit 2, the depth file never read, OUT as it was."""
    from _cli_helpers import error_line, run_with_detect

    import gentlegrasp_fge._detect as det
    from gentlegrasp.io import out_lock

    out = files / "m"
    args = ["detect", "--depth", files / "depth.png", "--intrinsics", files / "K.json"]
    code, _, err = run_with_detect([*args, "--out", out], monkeypatch, capsys)
    assert code == 0, err
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    read = []
    real = det.read_depth
    monkeypatch.setattr(det, "read_depth", lambda *a, **k: read.append(a) or real(*a, **k))
    with out_lock(out) as held:
        assert held
        line = error_line(
            *run_with_detect(
                [*args, "--scorer", "eq8", "--stiffness", files / "stiff.png", "--out", out],
                monkeypatch,
                capsys,
            )
        )
    assert line == (
        f"error: --out {out}: another gentlegrasp command is writing {out} (it holds "
        f"{files / '.m.lock'}); wait for it to finish or choose another folder"
    )
    assert read == [] and {p.name: p.read_bytes() for p in out.iterdir()} == before
    code, _, err = run_with_detect([*args, "--out", out], monkeypatch, capsys)  # free again
    assert code == 0 and len(read) == 1, err
    assert not (files / ".m.lock").exists()
