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


# ----------------------------------------------------------- valid PNGs of every kind (review 31)
def _png(ihdr: tuple[int, int, int, int, int], raw: bytes, extra: tuple = ()) -> bytes:
    """A PNG built by hand: IHDR (width, height, bit depth, colour type, interlace), the
    ``extra`` chunks (tag, data) before the image data, one IDAT holding ``raw`` (filtered
    scanlines), IEND."""
    w, h, bits, colour, interlace = ihdr
    head = _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, colour, 0, 0, interlace))
    body = b"".join(_chunk(t, d) for t, d in extra)
    return (
        b"\x89PNG\r\n\x1a\n"
        + head
        + body
        + _chunk(b"IDAT", zlib.compress(raw))
        + _chunk(b"IEND", b"")
    )


_ADAM7_PASSES = (
    (0, 0, 8, 8),
    (4, 0, 8, 8),
    (0, 4, 4, 8),
    (2, 0, 4, 4),
    (0, 2, 2, 4),
    (1, 0, 2, 2),
    (0, 1, 1, 2),
)  # (x0, y0, dx, dy) of the PNG spec's seven passes


def _rows(v: np.ndarray, bits: int) -> bytes:
    """Filter-0 scanlines of ``v`` (h, w, samples): big-endian samples, or packed high bits
    first below 8 bits."""
    out = []
    for r in v.reshape(v.shape[0], -1):
        if bits >= 8:
            line = r.astype(">u2" if bits == 16 else np.uint8).tobytes()
        else:
            packed = bytearray((len(r) * bits + 7) // 8)
            for c, x in enumerate(r):
                packed[c * bits // 8] |= int(x) << (8 - bits - c * bits % 8)
            line = bytes(packed)
        out.append(b"\x00" + line)
    return b"".join(out)


def _handmade(v: np.ndarray, bits: int, colour: int, interlace: int, extra: tuple = ()) -> bytes:
    """A PNG of the samples ``v`` (h, w[, c]) written by hand, Adam7-interlaced or not."""
    v = v.reshape(v.shape[0], v.shape[1], -1)
    h, w = v.shape[:2]
    if not interlace:
        raw = _rows(v, bits)
    else:
        subs = [v[y0::dy, x0::dx] for x0, y0, dx, dy in _ADAM7_PASSES]
        raw = b"".join(_rows(s, bits) for s in subs if s.size)
    return _png((w, h, bits, colour, interlace), raw, extra)


def _low_bit_grey(bits: int, w: int, h: int, interlace: int) -> tuple[bytes, np.ndarray]:
    """A grey PNG of ``bits`` (1, 2, 4) bits per pixel, with the 8-bit values libpng expands it
    to (v * 255 / (2**bits - 1))."""
    v = np.random.default_rng(bits).integers(0, 1 << bits, (h, w))
    return _handmade(v, bits, 0, interlace), (v * 255 // ((1 << bits) - 1)).astype(np.uint8)


def _pil(arr: np.ndarray, mode: str | None = None, **save) -> bytes:
    import io

    from PIL import Image

    im = Image.fromarray(arr)
    if mode:
        im = im.convert(mode)
    b = io.BytesIO()
    im.save(b, "PNG", **save)
    return b.getvalue()


def _valid_cases() -> dict:
    """name -> (PNG bytes, the pixels read_png must give, or None: those of plain cv2)."""
    rng = np.random.default_rng(31)
    g8 = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    g16 = rng.integers(0, 1 << 16, (37, 53), dtype=np.uint16)
    rgb = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    rgba = rng.integers(0, 256, (37, 53, 4), dtype=np.uint8)
    cases = {}
    # 37 x 11 and sizes below 8 x 8, where some of Adam7's passes are empty
    for w, h in [(37, 11), (13, 9), (5, 3), (1, 1)]:
        for il in (0, 1):
            for b in (1, 2, 4):
                cases[f"grey{b}bit_{w}x{h}_il{il}"] = _low_bit_grey(b, w, h, il)
            cases[f"grey8_{w}x{h}_il{il}"] = _handmade(g8[:h, :w], 8, 0, il), g8[:h, :w]
            cases[f"grey16_{w}x{h}_il{il}"] = _handmade(g16[:h, :w], 16, 0, il), g16[:h, :w]
            cases[f"rgb8_{w}x{h}_il{il}"] = _handmade(rgb[:h, :w], 8, 2, il), rgb[:h, :w]
            sub = rgba[:h, :w].astype(np.uint16) * 257
            cases[f"rgba16_{w}x{h}_il{il}"] = _handmade(sub, 16, 6, il), sub[..., :3]
    for bits in (1, 2, 4, 8):
        idx = (g8.astype(np.int64) % (1 << bits)).astype(np.uint8)
        colours = rng.integers(0, 256, (1 << bits, 3), dtype=np.uint8)
        for il in (0, 1):
            plte = ((b"PLTE", colours.tobytes()),)
            cases[f"palette{bits}_il{il}"] = _handmade(idx, bits, 3, il, plte), colours[idx]
    cases["rgba8_cv2"] = cv2.imencode(".png", rgba)[1].tobytes(), rgba[..., 2::-1]
    try:
        import PIL  # noqa: F401
    except ImportError:
        return cases
    cases |= {
        "pil_L": (_pil(g8), g8),
        "pil_RGB": (_pil(rgb), rgb),
        "pil_RGBA": (_pil(rgba), rgba[..., :3]),
        "pil_I16": (_pil(g16), g16),
        "pil_LA": (_pil(rgba, "LA"), None),
        "pil_1bit": (_pil(g8, "1"), None),
        "pil_optimize_dpi": (_pil(rgb, optimize=True, dpi=(300, 300)), rgb),
    }
    for bits in (1, 2, 4, 8):
        idx = (g8.astype(np.int64) % (1 << bits)).astype(np.uint8)
        colours = rng.integers(0, 256, (1 << bits, 3), dtype=np.uint8)
        for name, save in [("", {}), ("_trns", {"transparency": 0})]:
            cases[f"pil_palette{bits}{name}"] = (
                _pil_palette(idx, colours, bits=bits, **save),
                colours[idx],
            )
    return cases


def _pil_palette(idx: np.ndarray, colours: np.ndarray, **save) -> bytes:
    import io

    from PIL import Image

    im = Image.frombytes("P", idx.shape[::-1], idx.tobytes())
    im.putpalette(colours.tobytes())
    b = io.BytesIO()
    im.save(b, "PNG", **save)
    return b.getvalue()


VALID = _valid_cases()


@pytest.mark.parametrize("case", sorted(VALID))
def test_valid_png_reads_as_plain_cv2_decodes_it(tmp_path, capfd, case):
    """Interlaced, palette, low-bit, RGBA and PIL-written PNGs: read_png's checks (the image
    data's size from the header, Adam7 included) refuse none of them, print nothing, and give
    the pixels plain ``cv2.imdecode`` gives (and, where the test knows them, those written)."""
    from gentlegrasp._png import _png_raw_size
    from gentlegrasp.io import read_png

    data, want = VALID[case]
    p = tmp_path / "img.png"
    p.write_bytes(data)
    capfd.readouterr()
    got = read_png(p)
    assert capfd.readouterr() == ("", "")
    ref = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if ref.ndim == 3:
        ref = cv2.cvtColor(ref[..., :3], cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(got, ref)
    if want is not None:
        np.testing.assert_array_equal(got, want)
    # the size the check expects is exactly what the image data inflates to (no slack used)
    assert _png_raw_size(data) == len(zlib.decompress(b"".join(_idats(data))))


def _idats(data: bytes) -> list[bytes]:
    out, pos = [], 8
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        if data[pos + 4 : pos + 8] == b"IDAT":
            out.append(data[pos + 8 : pos + 8 + n])
        pos += 12 + n
    return out


# ------------------------------------------- CRC errors: libpng's critical / ancillary rule
def _bad_crc(data: bytes, tag: bytes) -> bytes:
    """``data`` with the first ``tag`` chunk's stored CRC flipped (its data untouched)."""
    i = data.index(tag) - 4
    (n,) = struct.unpack(">I", data[i : i + 4])
    out = bytearray(data)
    out[i + 8 + n] ^= 0x01
    return bytes(out)


def _g16_with(extra_before: tuple = (), extra_after: tuple = (), idat_slack: int = 0) -> bytes:
    """The 16-bit grey test image with ancillary chunks before / after its IDAT, and
    ``idat_slack`` zero bytes more image data than the header needs (accepted, cut)."""
    _, img = _png16()
    raw = _rows(img, 16) + b"\x00" * idat_slack
    h, w = img.shape
    head = _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0))
    return (
        b"\x89PNG\r\n\x1a\n"
        + head
        + b"".join(_chunk(t, d) for t, d in extra_before)
        + _chunk(b"IDAT", zlib.compress(raw))
        + b"".join(_chunk(t, d) for t, d in extra_after)
        + _chunk(b"IEND", b"")
    )


ANCILLARY = {
    "tEXt_before_idat": (_g16_with([(b"tEXt", b"Comment\x00hello")]), b"tEXt"),
    "pHYs_after_idat": (_g16_with((), [(b"pHYs", b"\x00\x00\x0b\x13" * 2 + b"\x01")]), b"pHYs"),
    # both edits at once: the bad chunk dropped and the image data cut to what it needs
    "tEXt_and_idat_slack": (
        _g16_with([(b"tEXt", b"a\x00b")], [(b"zTXt", b"k\x00\x00" + zlib.compress(b"v"))], 100),
        b"zTXt",
    ),
}


@pytest.mark.parametrize("case", sorted(ANCILLARY))
def test_bad_crc_in_an_ancillary_chunk_is_dropped_as_libpng_does(tmp_path, capfd, case):
    """libpng only warns on a bad CRC in an ancillary chunk (``libpng warning: tEXt: CRC
    error``) and decodes the image: read_png and read_depth give the image, drop that chunk
    (so nothing is printed) and keep the others (review 31 D2: it was refused)."""
    from gentlegrasp._png import check_png_data
    from gentlegrasp.depthio import read_depth
    from gentlegrasp.io import read_png

    good, tag = ANCILLARY[case]
    _, img = _png16()
    data = _bad_crc(good, tag)
    p = tmp_path / "depth.png"
    p.write_bytes(data)
    capfd.readouterr()
    np.testing.assert_array_equal(read_png(p), img)
    depth, _ = read_depth(p)
    np.testing.assert_allclose(depth, img * 0.001, rtol=1e-6)
    assert capfd.readouterr() == ("", "")  # libpng's warning would be on stderr
    kept = check_png_data(data, p)
    assert tag not in kept
    for other in (b"tEXt", b"pHYs", b"zTXt"):  # the chunks with a right CRC stay
        if other != tag and other in good:
            assert other in kept


@pytest.mark.parametrize("tag", [b"IHDR", b"PLTE", b"IDAT", b"IEND"], ids=bytes.decode)
def test_bad_crc_in_a_critical_chunk_is_refused(tmp_path, capfd, tag):
    from gentlegrasp.io import read_png

    if tag == b"PLTE":
        colours = np.arange(12, dtype=np.uint8).reshape(4, 3)
        idx = np.arange(20, dtype=np.uint8).reshape(4, 5) % 4
        good = _handmade(idx, 2, 3, 0, ((b"PLTE", colours.tobytes()),))
    else:
        good = _png16()[0]
    p = tmp_path / "img.png"
    p.write_bytes(good)
    read_png(p)  # undamaged: reads
    p.write_bytes(_bad_crc(good, tag))
    capfd.readouterr()
    with pytest.raises(ValueError) as e:
        read_png(p)
    assert capfd.readouterr() == ("", "")
    assert str(e.value).startswith(f"{p}: broken PNG (CRC error in chunk '{tag.decode()}' at byte ")
