"""``gentlegrasp detect`` end to end on tiny PNG files, and its error messages."""

from __future__ import annotations

import json
import math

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
