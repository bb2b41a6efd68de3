"""``gentlegrasp.io.read_png`` (dataset samples: ``train``, ``evaluate stiffness``, the
dataset export) on a PNG whose header is fine but whose image data is damaged: libpng printed
``libpng error: Not enough image data`` / ``... invalid code lengths set`` and OpenCV
``[ WARN:0@0.1] global grfmt_png.cpp:792 ... PNG input buffer is incomplete`` on stderr
before the project's own line. Now the one ``ValueError`` naming the file is all there is, and
OpenCV's log level is what it was before."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def _png16() -> tuple[bytes, np.ndarray]:
    img = (np.arange(48 * 64, dtype=np.uint16).reshape(48, 64) * 13) ^ 0x5A5A
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes(), img


def _with_idat(data: bytes, idat: bytes) -> bytes:
    """``data`` (one IDAT, as OpenCV writes a small image) with that IDAT's payload replaced
    by ``idat`` and its CRC made right: only the image data is damaged."""
    i = data.index(b"IDAT") - 4
    (n,) = struct.unpack(">I", data[i : i + 4])
    return data[:i] + _chunk(b"IDAT", idat) + data[i + 12 + n :]


def _idat(data: bytes) -> bytes:
    i = data.index(b"IDAT") - 4
    (n,) = struct.unpack(">I", data[i : i + 4])
    return data[i + 8 : i + 8 + n]


def _flipped(b: bytes) -> bytes:
    out = bytearray(b)
    for k in range(10, len(out), 7):
        out[k] ^= 0xFF
    return bytes(out)


CASES = {
    # a third of the compressed data, CRC right: "libpng error: Not enough image data"
    "idat_cut": (lambda d: _with_idat(d, _idat(d)[: len(_idat(d)) // 3]), "holds 1"),
    # bytes flipped inside the IDAT, CRC right: "libpng error: IDAT: invalid code lengths set"
    "idat_flipped": (
        lambda d: _with_idat(d, _flipped(_idat(d))),
        "compressed image data is corrupt",
    ),
    # the file cut inside the IDAT chunk
    "file_cut": (lambda d: d[: len(d) // 2], "truncated"),
    # only the signature: OpenCV's "[ WARN:...] PNG input buffer is incomplete" + "[ERROR:...]"
    "signature_only": (lambda d: d[:8], "not a readable image"),
    # signature and IHDR, nothing after: OpenCV's "[ WARN:...]" line
    "header_only": (lambda d: d[:33], "truncated"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_damaged_png_data_is_one_line_and_nothing_on_stderr(tmp_path, capfd, case):
    from gentlegrasp.io import read_png

    good, img = _png16()
    ok = tmp_path / "ok.png"
    ok.write_bytes(good)
    np.testing.assert_array_equal(read_png(ok), img)  # the undamaged file reads as written
    damage, expected = CASES[case]
    p = tmp_path / "depth.png"
    p.write_bytes(damage(good))
    level = cv2.utils.logging.getLogLevel()
    capfd.readouterr()
    with pytest.raises(ValueError) as e:
        read_png(p)
    out, err = capfd.readouterr()
    assert out + err == "", err  # neither libpng's nor OpenCV's lines
    msg = str(e.value)
    assert msg.startswith(f"{p}: ") and expected in msg and "\n" not in msg, msg
    assert cv2.utils.logging.getLogLevel() == level


def test_opencv_log_level_is_restored_and_a_users_own_level_kept(tmp_path):
    from gentlegrasp.io import decode_image

    log = cv2.utils.logging
    before = log.getLogLevel()
    try:
        log.setLogLevel(log.LOG_LEVEL_INFO)
        assert decode_image(b"\x89PNG\r\n\x1a\n") is None
        assert log.getLogLevel() == log.LOG_LEVEL_INFO
        log.setLogLevel(log.LOG_LEVEL_ERROR)
        assert decode_image(_png16()[0]) is not None
        assert log.getLogLevel() == log.LOG_LEVEL_ERROR
    finally:
        log.setLogLevel(before)
