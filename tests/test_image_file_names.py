"""Image files whose names are not valid UTF-8, and broken PNGs (hostile CLI review, f1 item 1).

OpenCV's Python binding crashes the process (segmentation fault, exit 139) when it is given a
file name that is not valid UTF-8 (``cv2.imread`` / ``cv2.haveImageReader``): every reader of a
user's image file reads the bytes with Python and decodes them from memory. The crash cases run
in a subprocess, so that a crash fails the test instead of killing pytest.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import textwrap
import zlib

import cv2
import numpy as np
import pytest
from _cli_helpers import checkout_env

H, W = 48, 64
BAD = b"\xff"  # not valid UTF-8 in any position


def _run(code: str, *args: bytes) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter, with ``args`` (bytes: file names) as ``sys.argv[1:]``."""
    return subprocess.run(
        [sys.executable, "-X", "faulthandler", "-c", textwrap.dedent(code), *args],
        env=checkout_env(),
        capture_output=True,
        timeout=120,
    )


def _png(path: bytes, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    with open(path, "wb") as f:
        f.write(buf.tobytes())


@pytest.fixture
def bad_dir(tmp_path) -> bytes:
    """``tmp/dirÿ/`` (the name is not UTF-8) holding depth, stiffness, colour and intrinsics
    files whose names are not UTF-8 either."""
    root = os.fsencode(tmp_path) + b"/dir" + BAD
    try:
        os.mkdir(root)
    except (OSError, UnicodeError):
        pytest.skip("this file system does not take file names that are not UTF-8")
    depth = np.full((H, W), 500, np.uint16)
    depth[20:28, 15:50] = 460
    _png(root + b"/depth_" + BAD + b".png", depth)
    _png(root + b"/stiff_" + BAD + b".png", np.full((H, W), 128, np.uint8))
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 1] = 90
    _png(root + b"/rgb_" + BAD + b".png", rgb)
    K = {"width": W, "height": H, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}
    with open(root + b"/K.json", "w") as f:
        json.dump(K, f)
    return root


def test_detect_reads_files_whose_names_are_not_utf8(bad_dir):
    """--depth, --stiffness and --rgb in a folder and with names that are not UTF-8: detect
    runs (it used to crash in cv2.imread), and the output names the files."""
    r = _run(
        """
        import json, os, sys
        from gentlegrasp.cli import main
        d, s, c, k, o = (os.fsdecode(a) for a in map(os.fsencode, sys.argv[1:]))
        try:
            main(["detect", "--depth", d, "--scorer", "stiffness_fge", "--stiffness", s,
                  "--rgb", c, "--intrinsics", k, "--out", o])
        except SystemExit as e:
            assert not e.code, e.code
        doc = json.load(open(os.path.join(o, "candidates.json")))
        assert doc["depth_file"] == d and doc["stiffness_file"] == s and doc["rgb_file"] == c
        assert doc["candidates"], doc
        print("OK", len(doc["candidates"]))
        """,
        bad_dir + b"/depth_" + BAD + b".png",
        bad_dir + b"/stiff_" + BAD + b".png",
        bad_dir + b"/rgb_" + BAD + b".png",
        bad_dir + b"/K.json",
        bad_dir + b"/out_" + BAD,
    )
    assert r.returncode == 0, (r.returncode, r.stderr.decode(errors="replace")[-2000:])
    assert b"OK" in r.stdout


def test_files_sensor_and_viewer_read_names_that_are_not_utf8(bad_dir):
    """The ``files`` sensor over a folder holding ``depth_ÿ.png`` (a name YAML cannot spell,
    found by listing the folder), and the viewer on a detect output whose ``depth_file`` has
    such a name: both read the depth (both used to crash)."""
    r = _run(
        """
        import json, os, sys
        from pathlib import Path
        import numpy as np
        from gentlegrasp.default_plugins.sensors import FilesConfig, FilesSensor
        from gentlegrasp._viewer.sources import load_detect
        root, out = (os.fsdecode(a) for a in map(os.fsencode, sys.argv[1:]))
        sensor = FilesSensor(FilesConfig(depth=root, intrinsics=os.path.join(root, "K.json")))
        frame = sensor.capture()
        assert frame.depth.shape == (48, 64), frame.depth.shape
        assert abs(float(np.nanmax(frame.depth)) - 0.5) < 1e-6
        depth_file = os.path.join(root, os.fsdecode(b"depth_\\xff.png"))
        os.makedirs(out)
        K = {"width": 64, "height": 48, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}
        doc = {"format": "gentlegrasp.candidates/1", "scorer": "fge",
               "depth_file": depth_file, "depth_kind": "16-bit depth x 0.001 m, 0 = missing",
               "intrinsics": K, "candidates": []}
        Path(out, "candidates.json").write_text(json.dumps(doc))
        scene = load_detect(Path(out))
        assert scene.note.startswith("depth from "), scene.note
        assert abs(float(np.nanmax(scene.arrays["depth"])) - 0.5) < 1e-6
        print("OK")
        """,
        bad_dir,
        bad_dir + b"/view_out",
    )
    assert r.returncode == 0, (r.returncode, r.stderr.decode(errors="replace")[-2000:])
    assert b"OK" in r.stdout


def _depth_png_bytes() -> bytes:
    depth = np.full((H, W), 500, np.uint16)
    depth[::3] = np.arange(W, dtype=np.uint16) * 7  # some entropy: the IDAT is not tiny
    ok, buf = cv2.imencode(".png", depth)
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize(
    "cut, expected",
    [
        (lambda b: b[:200], "truncated"),  # ends inside the IDAT chunk
        (lambda b: b[:-12], "truncated"),  # ends before IEND
        (lambda b: b[:-20] + bytes([b[-20] ^ 1]) + b[-19:], "CRC error"),  # a flipped IDAT bit
    ],
    ids=["inside_idat", "no_iend", "crc"],
)
def test_broken_png_is_one_error_line(tmp_path, capfd, cut, expected):
    """A PNG that holds less (or other) data than its header claims is one UserError, and
    libpng prints nothing on stderr (it used to add ``libpng error: Not enough image data``)."""
    from gentlegrasp.depthio import read_depth, read_rgb
    from gentlegrasp.errors import UserError

    p = tmp_path / "broken.png"
    p.write_bytes(cut(_depth_png_bytes()))
    capfd.readouterr()
    for reader in (read_depth, read_rgb):
        with pytest.raises(UserError, match=expected) as e:
            reader(p)
        assert str(p) in str(e.value)
    out, err = capfd.readouterr()
    assert "libpng" not in out + err and err == "", err


def _hand_png(width, height, raw, *, interlace=0, bits=8) -> bytes:
    """A grey PNG written by hand (not by OpenCV): IHDR, one IDAT holding ``raw``, IEND."""

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", width, height, bits, 0, 0, 0, interlace)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


def _adam7_raw(width: int, height: int, value: int) -> bytes:
    """Filtered scanlines of an 8-bit grey Adam7 image, pass by pass (PNG spec, §8.2)."""
    out = b""
    for x0, y0, dx, dy in (
        (0, 0, 8, 8),
        (4, 0, 8, 8),
        (0, 4, 4, 8),
        (2, 0, 4, 4),
        (0, 2, 2, 4),
        (1, 0, 2, 2),
        (0, 1, 1, 2),
    ):
        cols = len(range(x0, width, dx))
        rows = len(range(y0, height, dy))
        if cols and rows:
            out += (b"\x00" + bytes([value]) * cols) * rows
    return out


@pytest.mark.parametrize("interlace", [0, 1], ids=["plain", "adam7"])
def test_png_with_less_data_than_its_header_is_one_error_line(tmp_path, capfd, interlace):
    """Complete chunks and CRCs but fewer pixels than the header's size (the review's case:
    libpng printed ``libpng error: Not enough image data``): one UserError, nothing on stderr;
    the same file with all its data reads, so the size the check expects is libpng's."""
    from gentlegrasp.depthio import read_depth
    from gentlegrasp.errors import UserError

    Wd, Hd = 13, 11
    raw = _adam7_raw(Wd, Hd, 40) if interlace else (b"\x00" + bytes([40]) * Wd) * Hd
    good = tmp_path / "good.png"
    good.write_bytes(_hand_png(Wd, Hd, raw, interlace=interlace))
    depth, _ = read_depth(good, height_scale=0.001)
    np.testing.assert_allclose(depth, np.full((Hd, Wd), 1.0 - 0.04), rtol=1e-6)
    short = tmp_path / "short.png"
    short.write_bytes(_hand_png(Wd, Hd, raw[:-1], interlace=interlace))
    capfd.readouterr()
    with pytest.raises(UserError, match=rf"holds {len(raw) - 1} of the {len(raw)} bytes"):
        read_depth(short, height_scale=0.001)
    out, err = capfd.readouterr()
    assert "libpng" not in out + err and err == "", err


@pytest.mark.parametrize("interlace", [0, 1], ids=["plain", "adam7"])
def test_png_with_more_data_than_its_header(tmp_path, capfd, interlace):
    """Review 27 D5: up to PNG_INFLATE_SLACK (64 KiB) more image data than the header needs is
    read as libpng reads it (it warns ``IDAT: Too much image data`` and decodes the first
    scanlines; here nothing is printed), one byte beyond that is refused in one line."""
    from gentlegrasp.depthio import PNG_INFLATE_SLACK, read_depth, read_rgb
    from gentlegrasp.errors import UserError

    assert PNG_INFLATE_SLACK == 64 * 1024
    Wd, Hd = 13, 11
    raw = _adam7_raw(Wd, Hd, 40) if interlace else (b"\x00" + bytes([40]) * Wd) * Hd
    good = tmp_path / "good.png"
    good.write_bytes(_hand_png(Wd, Hd, raw, interlace=interlace))
    want = {r: r(good, **kw) for r, kw in ((read_depth, {"height_scale": 0.001}), (read_rgb, {}))}
    capfd.readouterr()
    for extra in (1, 64 * 1024):  # a stray trailing byte; at the slack
        long = tmp_path / f"long{extra}.png"
        long.write_bytes(_hand_png(Wd, Hd, raw + b"\x07" * extra, interlace=interlace))
        np.testing.assert_array_equal(read_depth(long, height_scale=0.001)[0], want[read_depth][0])
        np.testing.assert_array_equal(read_rgb(long), want[read_rgb])
    bomb = tmp_path / "over.png"
    bomb.write_bytes(_hand_png(Wd, Hd, raw + bytes(64 * 1024 + 1), interlace=interlace))
    for reader, kw in ((read_depth, {"height_scale": 0.001}), (read_rgb, {})):
        with pytest.raises(
            UserError,
            match=rf"inflates to more than the {len(raw)} bytes its 13x11 header needs "
            "plus 64 KiB",
        ):
            reader(bomb, **kw)
    out, err = capfd.readouterr()
    assert "libpng" not in out + err and err == "", err


def test_png_decompression_bomb_is_refused_quickly(tmp_path, capfd):
    """Review 23 D1: a 2000x2000 16-bit header (8 MB of scanlines) over a 1 GiB IDAT stream
    (1 MB file) took libpng 3 s to inflate, 23 s for 8 GiB; the chunk check stops after 8 MB."""
    import time

    from gentlegrasp.depthio import read_depth
    from gentlegrasp.errors import UserError

    c = zlib.compressobj(9)
    block = bytes(1 << 24)
    z = b"".join(c.compress(block) for _ in range(64)) + c.flush()

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", 2000, 2000, 16, 0, 0, 0, 0)
    p = tmp_path / "bomb.png"
    p.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", z) + chunk(b"IEND", b"")
    )
    capfd.readouterr()
    t0 = time.perf_counter()
    with pytest.raises(UserError, match=r"inflates to more than the 8002000 bytes its 2000x2000"):
        read_depth(p)
    assert time.perf_counter() - t0 < 1.0
    out, err = capfd.readouterr()
    assert "libpng" not in out + err and err == "", err


def test_intact_png_still_decodes(tmp_path):
    """Positive control: the chunk walk accepts OpenCV's own PNGs (8 / 16 bit, grey / RGB)."""
    from gentlegrasp.depthio import read_depth, read_rgb

    p = tmp_path / "d.png"
    p.write_bytes(_depth_png_bytes())
    depth, _ = read_depth(p)
    ref = cv2.imdecode(np.frombuffer(p.read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(depth, np.where(ref > 0, ref * 0.001, np.nan), rtol=1e-6)
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), np.uint8)
    q = tmp_path / "c.png"
    _png(os.fsencode(q), rgb)
    np.testing.assert_array_equal(read_rgb(q), rgb[..., ::-1])
