"""Hostile-input corpus for ``gentlegrasp detect`` and ``gentlegrasp view`` (issue 8).

Every case goes through the real console entry point (:func:`gentlegrasp.cli.main`) and must
give exit status 2, exactly one ``error:`` line naming the option / file / key, no traceback, and
leave nothing behind in ``--out``. The cases that used to hang (``view`` with a bad port or host)
run in a subprocess with a timeout.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from _cli_helpers import detect_candidates, error_line, run_with_detect

REPO = Path(__file__).resolve().parents[1]
H, W = 48, 64
GRIPPER = {
    "max_opening": 0.14,
    "min_opening": 0.0,
    "finger_width": 0.027,
    "finger_thickness": 0.01,
    "finger_length": 0.065,
    "grasp_depth": 0.02,
    "force_min": 10.0,
    "force_max": 125.0,
}


# ----------------------------------------------------------------------------- helpers
def png_bytes(
    width: int,
    height: int,
    bit_depth: int,
    colour: int,
    rows: bytes | None = None,
    *,
    palette: bool = False,
) -> bytes:
    """A PNG written by hand (independent of OpenCV): IHDR, optional PLTE, IDAT, IEND.
    ``rows=None`` writes the header only (no pixel data), as a hostile file would."""

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    out = b"\x89PNG\r\n\x1a\n" + chunk(
        b"IHDR", struct.pack(">IIBBBBB", width, height, bit_depth, colour, 0, 0, 0)
    )
    if palette:
        out += chunk(b"PLTE", bytes(range(3)) * 2)
    if rows is not None:
        out += chunk(b"IDAT", zlib.compress(rows))
    return out + chunk(b"IEND", b"")


def raw_rows(width: int, height: int, bytes_per_pixel: float, value: int = 0) -> bytes:
    """Unfiltered scanlines (filter byte 0) of constant bytes."""
    n = int(np.ceil(width * bytes_per_pixel))
    return (b"\x00" + bytes([value]) * n) * height


@pytest.fixture(scope="module")
def d(tmp_path_factory) -> Path:
    """A folder of good and bad detect inputs."""
    p = tmp_path_factory.mktemp("hostile")
    depth = np.full((H, W), 500, np.uint16)
    depth[20:28, 15:50] = 460
    cv2.imwrite(str(p / "depth.png"), depth)
    height = np.zeros((H, W), np.uint8)
    height[20:28, 15:50] = 40
    cv2.imwrite(str(p / "height.png"), height)
    cv2.imwrite(str(p / "zeros.png"), np.zeros((H, W), np.uint16))
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 1] = 90  # a colour picture (a grey one saved as RGB has 3 equal channels)
    cv2.imwrite(str(p / "rgb.png"), rgb)
    cv2.imwrite(str(p / "rgba.png"), np.full((H, W, 4), 500, np.uint16))
    cv2.imwrite(str(p / "small.png"), np.zeros((10, 10), np.uint8))
    cv2.imwrite(str(p / "float.tiff"), np.full((H, W), 3.5, np.float32))
    (p / "broken.tiff").write_bytes(b"II*\x00" + b"\x00" * 60)  # TIFF magic, no image
    cv2.imwrite(str(p / "depth.jpg"), np.full((H, W), 128, np.uint8))
    (p / "grey_alpha.png").write_bytes(png_bytes(W, H, 8, 4, raw_rows(W, H, 2, 200)))
    (p / "palette.png").write_bytes(png_bytes(W, H, 8, 3, raw_rows(W, H, 1), palette=True))
    (p / "one_bit.png").write_bytes(png_bytes(W, H, 1, 0, raw_rows(W, H, 1 / 8, 255)))
    (p / "huge.png").write_bytes(png_bytes(10000, 10000, 16, 0))  # header only: 100 MP
    (p / "wide.png").write_bytes(png_bytes(100000, 100, 8, 0))
    (p / "zero_size.png").write_bytes(png_bytes(0, 10, 8, 0))
    (p / "truncated.png").write_bytes((p / "depth.png").read_bytes()[:60])
    (p / "empty.png").write_bytes(b"")
    (p / "noise.png").write_bytes(bytes(range(256)) * 4)
    (p / "a_folder.png").mkdir()
    (p / "loop_a.png").symlink_to("loop_b.png")  # a link loop
    (p / "loop_b.png").symlink_to("loop_a.png")
    os.mkfifo(p / "fifo.png")
    K = {"width": W, "height": H, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}
    (p / "K.json").write_text(json.dumps(K))
    bad_k = {
        "K_width_inf.json": '{"width": 1e400, "height": 48, "fx": 80, "fy": 80, "cx": 1, "cy": 1}',
        "K_width_frac.json": json.dumps({**K, "width": 64.7}),
        "K_width_bool.json": json.dumps({**K, "width": True}),
        "K_fx_str.json": json.dumps({**K, "fx": "80"}),
        "K_fx_zero.json": json.dumps({**K, "fx": 0}),
        "K_fx_huge.json": json.dumps({**K, "fx": 1e300}),
        "K_cy_nan.json": '{"width": 64, "height": 48, "fx": 80, "fy": 80, "cx": 1, "cy": NaN}',
        # review 23 D3 / D8 (c): a principal point far outside the image, a vanishing focal length
        "K_cx_huge.json": json.dumps({**K, "cx": 1e308}),
        "K_cy_far.json": json.dumps({**K, "cy": -1e6 - 0.5}),
        "K_fx_tiny.json": json.dumps({**K, "fx": 1e-300, "fy": 1e-300}),
        "K_fy_below.json": json.dumps({**K, "fy": H / 1000 * 0.99}),
        # review 23 D9: a key given twice (json keeps the last silently; YAML refuses it)
        "K_dup.json": json.dumps(K)[:-1] + ', "fx": 1}',
        "K_unknown.json": json.dumps({**K, "fxx": 1}),
        "K_missing.json": json.dumps({k: v for k, v in K.items() if k != "cy"}),
        "K_list.json": json.dumps([K]),
        "K_deep.json": "[" * 20000 + "]" * 20000,
        "K_big.json": json.dumps({**K, "pad": "x" * 200_000}),
        "K_bad.json": "{width: 64",
    }
    for name, text in bad_k.items():
        (p / name).write_text(text)
    (p / "K_binary.json").write_bytes(b"\xff\xfe\x00\x01garbage")
    (p / "a_file").write_text("not a folder")
    return p


def listing(p: Path) -> list[str]:
    return sorted(str(q.relative_to(p)) for q in p.rglob("*")) if p.is_dir() else []


# ----------------------------------------------------------------------------- detect
D = "{d}/depth.png"
DETECT_CASES = [
    # option values: nan / inf pass click's FloatRange; NaN scales used to read as "every pixel is 0"
    ("px_nan", ["--depth", D, "--px-per-m", "nan"], ["--px-per-m", "nan"]),
    ("px_inf", ["--depth", D, "--px-per-m", "inf"], ["--px-per-m", "inf"]),
    ("px_neg_inf", ["--depth", D, "--px-per-m", "-inf"], ["--px-per-m"]),
    ("px_huge", ["--depth", D, "--px-per-m", "1e300"], ["--px-per-m", "at most"]),
    ("px_word", ["--depth", D, "--px-per-m", "lots"], ["--px-per-m"]),
    (
        "depth_scale_nan",
        ["--depth", D, "--px-per-m", 300, "--depth-scale", "nan"],
        ["--depth-scale"],
    ),
    (
        "depth_scale_overflow",
        ["--depth", D, "--px-per-m", 300, "--depth-scale", "1e300"],
        ["--depth-scale", "1e+300"],
    ),
    (
        "depth_scale_underflow",
        ["--depth", D, "--px-per-m", 300, "--depth-scale", "1e-300"],
        ["--depth-scale"],
    ),
    (
        "height_scale_inf",
        ["--depth", "{d}/height.png", "--px-per-m", 300, "--height-scale", "inf"],
        ["--height-scale"],
    ),
    (
        "camera_height_nan",
        ["--depth", "{d}/height.png", "--px-per-m", 300, "--height-scale", 0.001]
        + ["--camera-height", "nan"],
        ["--camera-height"],
    ),
    ("top_k_zero", ["--depth", D, "--px-per-m", 300, "--top-k", 0], ["--top-k"]),
    ("top_k_huge", ["--depth", D, "--px-per-m", 300, "--top-k", 10**9], ["top_k"]),
    # --intrinsics
    ("K_folder", ["--depth", D, "--intrinsics", "{d}"], ["--intrinsics", "is a directory"]),
    (
        "K_missing_file",
        ["--depth", D, "--intrinsics", "{d}/nope.json"],
        ["--intrinsics", "not found"],
    ),
    (
        "K_width_inf",
        ["--depth", D, "--intrinsics", "{d}/K_width_inf.json"],
        ["width", "whole number"],
    ),
    ("K_width_frac", ["--depth", D, "--intrinsics", "{d}/K_width_frac.json"], ["width", "64.7"]),
    ("K_width_bool", ["--depth", D, "--intrinsics", "{d}/K_width_bool.json"], ["width", "True"]),
    ("K_fx_str", ["--depth", D, "--intrinsics", "{d}/K_fx_str.json"], ["fx", "'80'"]),
    ("K_fx_zero", ["--depth", D, "--intrinsics", "{d}/K_fx_zero.json"], ["fx", "focal length"]),
    ("K_fx_huge", ["--depth", D, "--intrinsics", "{d}/K_fx_huge.json"], ["fx", "at most"]),
    ("K_cy_nan", ["--depth", D, "--intrinsics", "{d}/K_cy_nan.json"], ["cy", "finite"]),
    ("K_cx_huge", ["--depth", D, "--intrinsics", "{d}/K_cx_huge.json"], ["cx", "+-1e+06"]),
    ("K_cy_far", ["--depth", D, "--intrinsics", "{d}/K_cy_far.json"], ["cy -1000000.5", "+-1e+06"]),
    ("K_fx_tiny", ["--depth", D, "--intrinsics", "{d}/K_fx_tiny.json"], ["fx 1e-300", "0.064"]),
    ("K_fy_below", ["--depth", D, "--intrinsics", "{d}/K_fy_below.json"], ["fy", "0.048"]),
    (
        "K_dup",
        ["--depth", D, "--intrinsics", "{d}/K_dup.json"],
        ["K_dup.json", "duplicate key 'fx'"],
    ),
    ("K_unknown", ["--depth", D, "--intrinsics", "{d}/K_unknown.json"], ["'fxx'", "allowed"]),
    ("K_missing_key", ["--depth", D, "--intrinsics", "{d}/K_missing.json"], ["missing key 'cy'"]),
    ("K_list", ["--depth", D, "--intrinsics", "{d}/K_list.json"], ["JSON object", "list"]),
    ("K_deep", ["--depth", D, "--intrinsics", "{d}/K_deep.json"], ["K_deep.json", "nested"]),
    ("K_big", ["--depth", D, "--intrinsics", "{d}/K_big.json"], ["K_big.json", "larger than"]),
    ("K_bad_json", ["--depth", D, "--intrinsics", "{d}/K_bad.json"], ["K_bad.json", "JSON"]),
    ("K_binary", ["--depth", D, "--intrinsics", "{d}/K_binary.json"], ["K_binary.json", "text"]),
    # --depth files
    ("depth_missing", ["--depth", "{d}/nope.png", "--px-per-m", 300], ["--depth", "not found"]),
    (
        "depth_folder",
        ["--depth", "{d}/a_folder.png", "--px-per-m", 300],
        ["--depth", "is a directory, expected a depth image file"],
    ),
    # review 23 D9: the wording of every input reader (it said "file not found" for a loop)
    (
        "depth_loop",
        ["--depth", "{d}/loop_a.png", "--px-per-m", 300],
        ["--depth", "a broken symbolic link (or a link loop), expected a depth image file"],
    ),
    (
        "depth_fifo",
        ["--depth", "{d}/fifo.png", "--px-per-m", 300],
        ["--depth", "not a regular file (a device or pipe?), expected a depth image file"],
    ),
    (
        "rgb_fifo",
        ["--depth", D, "--px-per-m", 300, "--rgb", "{d}/fifo.png"],
        ["--rgb", "not a regular file (a device or pipe?), expected a colour image file"],
    ),
    ("depth_empty", ["--depth", "{d}/empty.png", "--px-per-m", 300], ["--depth", "an empty file"]),
    ("depth_noise", ["--depth", "{d}/noise.png", "--px-per-m", 300], ["--depth", "not an image"]),
    ("depth_jpeg", ["--depth", "{d}/depth.jpg", "--px-per-m", 300], ["--depth", "JPEG"]),
    ("depth_tiff", ["--depth", "{d}/broken.tiff", "--px-per-m", 300], ["--depth", "broken TIFF"]),
    ("depth_truncated", ["--depth", "{d}/truncated.png", "--px-per-m", 300], ["--depth", "broken"]),
    ("depth_zero_size", ["--depth", "{d}/zero_size.png", "--px-per-m", 300], ["--depth", "0x10"]),
    (
        "depth_huge",
        ["--depth", "{d}/huge.png", "--px-per-m", 300],
        ["--depth", "10000x10000", "limit"],
    ),
    ("depth_wide", ["--depth", "{d}/wide.png", "--px-per-m", 300], ["--depth", "limit"]),
    ("depth_rgb", ["--depth", "{d}/rgb.png", "--px-per-m", 300], ["--depth", "RGB (3 channels)"]),
    (
        "depth_rgba",
        ["--depth", "{d}/rgba.png", "--px-per-m", 300],
        ["--depth", "RGBA (4 channels)"],
    ),
    (
        "depth_grey_alpha",
        ["--depth", "{d}/grey_alpha.png", "--px-per-m", 300],
        ["--depth", "grey + alpha (2 channels)"],
    ),
    (
        "depth_palette",
        ["--depth", "{d}/palette.png", "--px-per-m", 300],
        ["--depth", "palette (indexed colour)"],
    ),
    ("depth_1bit", ["--depth", "{d}/one_bit.png", "--px-per-m", 300], ["--depth", "1-bit"]),
    ("depth_all_missing", ["--depth", "{d}/zeros.png", "--px-per-m", 300], ["no valid pixel"]),
    # --stiffness
    (
        "stiffness_float_tiff",
        ["--depth", D, "--px-per-m", 300, "--scorer", "stiffness_fge", "--stiffness"]
        + ["{d}/float.tiff"],
        ["--stiffness", "TIFF"],
    ),
    (
        "stiffness_size",
        ["--depth", D, "--px-per-m", 300, "--stiffness", "{d}/small.png"],
        ["--stiffness", "10x10", "64x48"],
    ),
    (
        "stiffness_huge",
        ["--depth", D, "--px-per-m", 300, "--stiffness", "{d}/huge.png"],
        ["--stiffness", "limit"],
    ),
    # --out
    (
        "out_is_file",
        ["--depth", D, "--px-per-m", 300, "--out", "{d}/a_file"],
        ["--out", "is a file"],
    ),
    (
        "out_under_file",
        ["--depth", D, "--px-per-m", 300, "--out", "{d}/a_file/sub"],
        ["--out", "which is a file"],
    ),
]


@pytest.mark.parametrize(
    "args, names", [c[1:] for c in DETECT_CASES], ids=[c[0] for c in DETECT_CASES]
)
def test_detect_rejects_hostile_input(d, tmp_path, monkeypatch, capsys, args, names):
    args = [a.format(d=d) if isinstance(a, str) else a for a in args]
    out = tmp_path / "out"
    if "--out" not in args:
        args += ["--out", out]
    before = {p: p.read_bytes() for p in d.iterdir() if p.is_file()}
    line = error_line(*run_with_detect(["detect", *args], monkeypatch, capsys))
    for name in names:
        assert name in line, line
    assert "every pixel is 0" not in line or "zeros" in str(args)
    assert not out.exists(), listing(out)  # nothing created, nothing half-written
    assert {p: p.read_bytes() for p in d.iterdir() if p.is_file()} == before


@pytest.mark.parametrize(
    "over",
    [
        # review 27 D3: a 128 px crop at the right edge of a 3840x2160 sensor, a 1280x32 strip
        # from the bottom of a 720p frame: cx / cy many image sizes away (+-10 x width refused them)
        {"width": 128, "height": 128, "fx": 1380.0, "fy": 1380.0, "cx": 1920 - 3712, "cy": 80},
        {"width": 1280, "height": 32, "fx": 900.0, "fy": 900.0, "cx": 640, "cy": 360 - 688},
        {"cx": 1e6, "cy": -1e6},  # at the bound
        {"cx": 999_999.5, "cy": 64 * 10.5},  # just inside, and beyond 10 x the image
        {"fx": 64 * 1e-3, "fy": 1e9},  # the focal-length bounds themselves
    ],
    ids=["crop_4k", "strip_720p", "c_at_bound", "c_inside", "f_bounds"],
)
def test_intrinsics_accept_values_inside_the_bounds(over):
    """Review 27 D7: each intrinsics bound also accepts the values just inside it."""
    from gentlegrasp.depthio import check_intrinsics

    data = {"width": 64, "height": 48, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5, **over}
    got = check_intrinsics(data, "K.json")
    assert [getattr(got, k) for k in data] == list(data.values())


@pytest.mark.parametrize(
    "key, value",
    [("cx", 1e6 + 0.5), ("cy", -1e6 - 0.5), ("fx", 64e-3 * 0.999), ("fy", 1e9 * 1.001)],
)
def test_intrinsics_refuse_values_just_outside_the_bounds(key, value):
    from gentlegrasp.depthio import check_intrinsics
    from gentlegrasp.errors import UserError

    data = {"width": 64, "height": 48, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}
    with pytest.raises(UserError, match=rf"K\.json: {key} {value!r} is not allowed"):
        check_intrinsics({**data, key: value}, "K.json")


def test_detect_checks_the_header_before_decoding(d, tmp_path, monkeypatch, capsys):
    """The 100 MP image is refused from its PNG header alone: the decoder is never called."""

    def no_decode(*a, **k):
        raise AssertionError("OpenCV's decoder called on an oversized image")

    monkeypatch.setattr(cv2, "imread", no_decode)
    monkeypatch.setattr(cv2, "imdecode", no_decode)
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "huge.png", "--px-per-m", 300, "--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    assert "above the limit of 8388608" in line


def test_detect_out_not_writable(d, tmp_path, monkeypatch, capsys):
    """--out in a folder where no new folder can be made (the output is built next to OUT) is
    refused before any work (simulated by refusing ``mkdtemp`` there, so also as root) and the
    folder is left as it was. (Before, ``os.access(OUT)`` was checked: the wrong folder.)"""
    import tempfile

    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "keep.txt").write_text("x")
    real_mkdtemp = tempfile.mkdtemp

    def mkdtemp(*a, dir=None, **k):
        if dir is not None and Path(dir) == ro:
            raise PermissionError(13, "Permission denied")
        return real_mkdtemp(*a, dir=dir, **k)

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.png", "--px-per-m", 300, "--out", ro / "o"],
            monkeypatch,
            capsys,
        )
    )
    assert f"--out {ro / 'o'}: cannot write in {ro} (Permission denied)" in line, line
    assert listing(ro) == ["keep.txt"]


def test_detect_out_read_only_for_real(d, unwritable, monkeypatch, capsys):
    """A folder nobody may write into (chattr +i, so also as root): refused, nothing created."""
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.png", "--px-per-m", 300, "--out", unwritable / "sub"],
            monkeypatch,
            capsys,
        )
    )
    assert f"--out {unwritable / 'sub'}: cannot write in {unwritable}" in line, line
    assert listing(unwritable) == []


def test_detect_reads_hand_written_16_bit_pngs(d, tmp_path, monkeypatch, capsys):
    """Positive control for the corpus: the hand-written PNG writer makes files detect reads
    (so the channel / bit-depth cases fail for the stated reason), and a 16-bit stiffness
    map is value / 65535."""
    depth = np.full((H, W), 500, ">u2")
    depth[20:28, 15:50] = 460
    rows = b"".join(b"\x00" + r.tobytes() for r in depth)
    (tmp_path / "hand.png").write_bytes(png_bytes(W, H, 16, 0, rows))
    stiff = np.full((H, W), 13107, ">u2")  # 13107 / 65535 = 0.2
    (tmp_path / "stiff16.png").write_bytes(
        png_bytes(W, H, 16, 0, b"".join(b"\x00" + r.tobytes() for r in stiff))
    )
    doc = detect_candidates(
        ["detect", "--depth", tmp_path / "hand.png", "--intrinsics", d / "K.json"]
        + ["--scorer", "stiffness_fge", "--stiffness", tmp_path / "stiff16.png"],
        tmp_path / "o",
        monkeypatch,
        capsys,
    )
    assert doc["intrinsics"]["width"] == W and doc["missing_pixels"] == 0
    assert doc["candidates"] and doc["candidates"][0]["info"]["mean_stiffness"] == pytest.approx(
        0.2
    )
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["candidates.json", "grasps.png"]


# ----------------------------------------------------------------------------- view
def write_result(folder: Path, result: object = None, **arrays: np.ndarray) -> Path:
    """A minimal result folder written with plain json / numpy (not the code under test)."""
    folder.mkdir(parents=True, exist_ok=True)
    if result is None:
        result = good_result()
    (folder / "result.json").write_text(
        json.dumps(result) if not isinstance(result, str) else result
    )
    a = good_arrays()
    a.update(arrays)
    np.savez_compressed(folder / "frame.npz", **{k: v for k, v in a.items() if v is not None})
    return folder


def good_result() -> dict:
    cand = {
        "row": 24,
        "col": 32,
        "angle_rad": 0.0,
        "angle_deg": 0.0,
        "opening_m": 0.05,
        "depth_m": 0.45,
        "score": 0.9,
        "pose_world": np.eye(4).tolist(),
        "info": {"mean_stiffness": 0.5},
    }
    return {"format": "gentlegrasp.result/1", "gripper": dict(GRIPPER), "candidates": [cand]}


def good_arrays() -> dict[str, np.ndarray]:
    return {
        "rgb": np.zeros((H, W, 3), np.uint8),
        "depth": np.full((H, W), 0.5, np.float32),
        "K": np.array([[80.0, 0, 31.5], [0, 80.0, 23.5], [0, 0, 1]]),
        "size": np.array([W, H]),
        "T_world_cam": np.eye(4),
    }


def _cand(**kw):
    r = good_result()
    r["candidates"][0].update(kw)
    return r


def _drop(key):
    r = good_result()
    del r["candidates"][0][key]
    return r


def _huge_npz(folder: Path) -> None:
    """frame.npz whose depth header claims 100000 x 100000 float32 (40 GB), with no data."""
    from numpy.lib import format as npy

    buf = __import__("io").BytesIO()
    npy.write_array_header_1_0(
        buf, {"descr": "<f4", "fortran_order": False, "shape": (100000, 100000)}
    )
    with zipfile.ZipFile(folder / "frame.npz", "a") as zf:
        zf.writestr("depth.npy", b"\x93NUMPY\x01\x00" + buf.getvalue()[8:])


VIEW_CASES = [
    ("result_list", dict(result=[good_result()]), ["result.json", "JSON object"]),
    ("result_not_json", dict(result="{oops"), ["result.json", "not valid JSON"]),
    ("result_deep", dict(result="[" * 20000 + "]" * 20000), ["result.json", "nested"]),
    ("result_no_format", dict(result={"candidates": []}), ["result.json", "format"]),
    (
        "gripper_unknown_key",
        dict(result={**good_result(), "gripper": {**GRIPPER, "fingr_width": 1}}),
        ["result.json", "gripper.fingr_width", "unknown key"],
    ),
    (
        "gripper_inconsistent",
        dict(result={**good_result(), "gripper": {**GRIPPER, "min_opening": 0.5}}),
        ["result.json", "gripper", "min_opening"],
    ),
    (
        "gripper_string",
        dict(result={**good_result(), "gripper": {**GRIPPER, "max_opening": "wide"}}),
        ["result.json", "gripper.max_opening"],
    ),
    (
        "candidate_no_score",
        dict(result=_drop("score")),
        ["result.json", "candidates[0].score", "missing"],
    ),
    ("candidate_no_opening", dict(result=_drop("opening_m")), ["candidates[0].opening_m"]),
    ("candidate_score_str", dict(result=_cand(score="high")), ["candidates[0].score", "'high'"]),
    ("candidate_nan", dict(result=_cand(opening_m=float("nan"))), ["candidates[0].opening_m"]),
    (
        "candidate_pose_3x3",
        dict(result=_cand(pose_world=np.eye(3).tolist())),
        ["pose_world", "4x4"],
    ),
    (
        "candidate_pose_scaled",
        dict(result=_cand(pose_world=(2 * np.eye(4)).tolist())),
        ["pose_world", "rigid"],
    ),
    (
        "candidate_not_object",
        dict(result={**good_result(), "candidates": [1]}),
        ["candidates[0]", "JSON object"],
    ),
    ("candidates_not_list", dict(result={**good_result(), "candidates": 5}), ["candidates"]),
    ("depth_3d", dict(depth=np.zeros((H, W, 2), np.float32)), ["frame.npz", "'depth'", "(H, W)"]),
    ("depth_str", dict(depth=np.full((H, W), "x")), ["frame.npz", "'depth'"]),
    ("K_1d", dict(K=np.ones(9)), ["frame.npz", "'K'", "(3, 3)"]),
    ("K_nan", dict(K=np.full((3, 3), np.nan)), ["frame.npz", "'K'", "finite"]),
    ("T_2x2", dict(T_world_cam=np.eye(2)), ["frame.npz", "'T_world_cam'", "(4, 4)"]),
    ("T_not_rigid", dict(T_world_cam=np.ones((4, 4))), ["frame.npz", "'T_world_cam'", "rigid"]),
    ("size_mismatch", dict(size=np.array([10, 10])), ["frame.npz", "'size'", "(64, 48)"]),
    ("rgb_mismatch", dict(rgb=np.zeros((10, 10, 3), np.uint8)), ["frame.npz", "'rgb'"]),
    ("rgb_float", dict(rgb=np.zeros((H, W, 3))), ["frame.npz", "'rgb'", "uint8"]),
    ("stiffness_mismatch", dict(stiffness=np.zeros((5, 5))), ["frame.npz", "'stiffness'"]),
    ("missing_depth", dict(depth=None), ["frame.npz", "missing arrays", "depth"]),
    ("object_array", dict(stiffness=np.array([{"a": 1}], dtype=object)), ["frame.npz", "objects"]),
]


@pytest.mark.parametrize("spec, names", [c[1:] for c in VIEW_CASES], ids=[c[0] for c in VIEW_CASES])
def test_view_rejects_malformed_results(tmp_path, monkeypatch, capsys, spec, names):
    folder = write_result(tmp_path / "run", **spec)
    before = listing(folder)
    line = error_line(*run_with_detect(["view", folder, "--port", "0"], monkeypatch, capsys))
    for name in names:
        assert name in line, line
    assert listing(folder) == before


@pytest.mark.parametrize(
    "make, names",
    [
        ("garbage_npz", ["frame.npz", "unreadable"]),
        ("huge_npz", ["frame.npz", "too large"]),
        ("no_folder", ["nope: does not exist"]),  # was "not a folder"
        ("no_result", ["result.json", "not found"]),
        ("result_folder", ["result.json: not a regular file"]),  # was "not found"
        ("result_fifo", ["result.json: not a regular file"]),
    ],
)
def test_view_rejects_broken_files(tmp_path, monkeypatch, capsys, make, names):
    folder = write_result(tmp_path / "run")
    if make == "garbage_npz":
        (folder / "frame.npz").write_bytes(b"PK\x03\x04 not really a zip")
    elif make == "huge_npz":
        (folder / "frame.npz").unlink()
        np.savez(folder / "frame.npz", **{k: v for k, v in good_arrays().items() if k != "depth"})
        _huge_npz(folder)
    elif make == "no_folder":
        folder = tmp_path / "nope"
    elif make == "no_result":
        (folder / "result.json").unlink()
    elif make == "result_folder":
        (folder / "result.json").unlink()
        (folder / "result.json").mkdir()
    elif make == "result_fifo":
        (folder / "result.json").unlink()
        os.mkfifo(folder / "result.json")
    line = error_line(*run_with_detect(["view", folder], monkeypatch, capsys))
    for name in names:
        assert name in line, line


def test_view_accepts_the_hand_written_result(tmp_path):
    """Positive control for the view corpus: the unmodified folder loads."""
    from gentlegrasp.viewer import load_result

    data = load_result(write_result(tmp_path / "run"))
    assert data.gripper.max_opening == 0.14 and data.arrays["depth"].shape == (H, W)
    assert data.result["candidates"][0]["score"] == 0.9


def test_view_serves_a_candidate_without_a_pose(tmp_path):
    """A candidate without ``pose_world`` (allowed by the schema) is listed but not drawn."""
    from gentlegrasp.viewer import build_scene, load_result, serve

    r = good_result()
    r["candidates"].append({k: v for k, v in r["candidates"][0].items() if k != "pose_world"})
    folder = write_result(tmp_path / "run", result=r)
    server = serve(folder, port=0, block=False)
    try:
        handles = build_scene(server, load_result(folder))
    finally:
        server.stop()
    assert len(handles["grasps"]) == 1 and len(handles["pick"].options) == 2


def _env() -> dict[str, str]:
    paths = ["core"] + [
        f"plugins/{p}"
        for p in ("stiffness_pix2pix", "grasp_fge", "backend_pybullet", "backend_mujoco")
    ]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO / p) for p in paths] + [env.get("PYTHONPATH", "")]
    )
    return env


@pytest.mark.parametrize(
    "opts, names",
    [
        (["--port", "99999"], ["--port", "99999"]),
        (["--port", "-1"], ["--port", "-1"]),
        (["--host", "256.1.1.1"], ["--host", "256.1.1.1", "IP address"]),
        (["--host", "not a host"], ["--host", "not a host"]),
        (["--host", ""], ["--host"]),
        (["--host", "192.0.2.1"], ["--host", "192.0.2.1", "cannot listen"]),  # TEST-NET-1
    ],
    ids=["port_99999", "port_minus_1", "host_256", "host_words", "host_empty", "host_not_here"],
)
def test_view_bad_host_or_port_exits_instead_of_hanging(tmp_path, opts, names):
    folder = write_result(tmp_path / "run")
    try:
        r = subprocess.run(
            [sys.executable, "-m", "gentlegrasp.cli", "view", str(folder), *opts],
            capture_output=True,
            text=True,
            timeout=60,
            env=_env(),
            cwd=tmp_path,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"`gentlegrasp view {' '.join(opts)}` hung: {e.stderr!r}")
    line = error_line(r.returncode, r.stdout, r.stderr)
    for name in names:
        assert name in line, line


def test_view_warns_when_not_loopback_and_when_the_port_moved(tmp_path, capsys):
    from gentlegrasp.viewer import serve

    folder = write_result(tmp_path / "run")
    server = serve(folder, host="127.0.0.1", port=0, block=False)
    server.stop()
    assert "warning" not in capsys.readouterr().err
    server = serve(folder, host="0.0.0.0", port=0, block=False)
    server.stop()
    err = capsys.readouterr().err
    assert "warning: --host 0.0.0.0" in err and "NO authentication" in err
    with socket.socket() as busy:  # a listening socket holds the port for the whole check
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        server = serve(folder, host="127.0.0.1", port=taken, block=False)
        try:
            moved = server.get_port()
        finally:
            server.stop()
    err = capsys.readouterr().err
    assert moved != taken
    assert f"warning: port {taken} is in use; the viewer moved to port {moved}" in err


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ["--depth", "/dev/zero", "--px-per-m", 300],
            "--depth /dev/zero: not a regular file (a device or pipe?), expected a depth image file",
        ),
        (
            ["--intrinsics", "/dev/null"],
            "/dev/null: not a regular file (a device or pipe?), expected a camera intrinsics JSON (--intrinsics)",
        ),
    ],
    ids=["depth-device", "intrinsics-device"],
)
def test_detect_device_files_are_not_called_folders(d, tmp_path, monkeypatch, capsys, args, needle):
    """A device (or pipe) was reported as "is a folder", which it is not."""
    if "--depth" not in args:
        args = ["--depth", d / "depth.png", *args]
    line = error_line(
        *run_with_detect(["detect", *args, "--out", tmp_path / "o"], monkeypatch, capsys)
    )
    assert needle in line and "folder" not in line
    assert not (tmp_path / "o").exists()


def test_detect_empty_out_is_refused(d, tmp_path, monkeypatch, capsys):
    """`--out ""` is the current folder for pathlib: detect wrote its results there."""
    monkeypatch.chdir(tmp_path)
    args = ["detect", "--depth", d / "depth.png", "--px-per-m", 300, "--out", ""]
    line = error_line(*run_with_detect(args, monkeypatch, capsys))
    assert "Invalid value for '--out': empty path" in line and listing(tmp_path) == []
