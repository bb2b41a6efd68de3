"""PNG integrity checks before a decoder sees the bytes: chunk lengths and CRCs, the image data's
inflated size against the header (decompression bombs), with one :class:`UserError` naming the
file. A leaf module (only :mod:`gentlegrasp.errors`), so that both :mod:`gentlegrasp.io`
(``read_png``) and :mod:`gentlegrasp.depthio` (the depth / RGB readers) use it without
importing each other."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

from .errors import UserError

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _label(what: str, path: Path) -> str:
    return f"{what} {path}" if what else str(path)


#: Image data a PNG may inflate to beyond what its header needs (bytes): libpng only warns
#: ("IDAT: Too much image data") and decodes such a file, so a few stray bytes from an odd
#: writer are accepted (review 27 D5); more is refused as a decompression bomb, and inflating
#: stops there.
PNG_INFLATE_SLACK = 64 * 1024


def _check_png_chunks(data: bytes, path: Path, what: str) -> bytes:
    """Walk a PNG's chunks (lengths, CRCs, an IDAT, the closing IEND) before libpng sees it, so
    that a truncated or corrupt file is one UserError (libpng would also print its own
    ``libpng error: ...`` line on stderr). Returns the bytes to decode: ``data``, or, where the
    image data inflates to at most :data:`PNG_INFLATE_SLACK` bytes more than the header needs,
    ``data`` with that image data cut to what it needs (libpng would print ``libpng warning:
    IDAT: Too much image data`` and decode the same pixels). A CRC error is libpng's rule: in a
    critical chunk (upper-case first letter: IHDR, PLTE, IDAT, IEND) it is refused, in an
    ancillary one (``tEXt``, ``pHYs``, ...) that chunk is left out of the bytes returned
    (libpng would print ``libpng warning: tEXt: CRC error``, drop it and decode the image;
    review 31 D2)."""
    pos, n, idat, spans, dropped = 8, len(data), [], [], []
    while True:
        if pos + 12 > n:
            raise UserError(
                f"{_label(what, path)}: broken PNG (truncated: the file ends after {n} bytes, "
                "before the IEND chunk)"
            )
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        ctype = data[pos + 4 : pos + 8]
        end = pos + 8 + length
        if length > 0x7FFFFFFF or end + 4 > n:
            raise UserError(
                f"{_label(what, path)}: broken PNG (truncated: chunk {ctype.decode('latin-1')!r} "
                f"at byte {pos} needs {length} bytes, the file ends after {n})"
            )
        (crc,) = struct.unpack(">I", data[end : end + 4])
        if zlib.crc32(data[pos + 4 : end]) != crc:
            if ctype[0] & 0x20:  # ancillary (lower-case first letter): dropped, as libpng does
                dropped.append((pos, end + 4))
                pos = end + 4
                continue
            raise UserError(
                f"{_label(what, path)}: broken PNG (CRC error in chunk "
                f"{ctype.decode('latin-1')!r} at byte {pos}: the file is corrupt)"
            )
        if ctype == b"IDAT":
            idat.append(memoryview(data)[pos + 8 : end])
            spans.append((pos, end + 4))
        pos = end + 4
        if ctype == b"IEND":
            break
    if not idat:
        raise UserError(f"{_label(what, path)}: broken PNG (no image data: no IDAT chunk)")
    need = _png_raw_size(data)
    got = _inflated_size(idat, need + PNG_INFLATE_SLACK + 1, path, what)
    W, H = struct.unpack(">II", data[16:24])
    if got < need:
        raise UserError(
            f"{_label(what, path)}: broken PNG (its image data holds {got} of the {need} bytes "
            f"its {W}x{H} header needs: truncated or corrupt)"
        )
    if got > need + PNG_INFLATE_SLACK:  # a decompression bomb, or a corrupt header
        raise UserError(
            f"{_label(what, path)}: broken PNG (its image data inflates to more than the {need} "
            f"bytes its {W}x{H} header needs plus {PNG_INFLATE_SLACK >> 10} KiB: corrupt, or a "
            "decompression bomb)"
        )
    edits = [(a, b, b"") for a, b in dropped]  # (start, end, bytes put in their place)
    if got > need:
        # consecutive IDATs (the PNG rule) replaced by one holding just the scanlines needed
        raw = zlib.decompressobj().decompress(b"".join(idat), need)
        z = zlib.compress(raw, 1)
        chunk = struct.pack(">I", len(z)) + b"IDAT" + z + struct.pack(">I", zlib.crc32(b"IDAT" + z))
        first, last = spans[0][0], spans[-1][1]
        edits = [e for e in edits if not first <= e[0] < last] + [(first, last, chunk)]
    if not edits:
        return data
    out, at = [], 0
    for a, b, put in sorted(edits):
        out += [data[at:a], put]
        at = b
    return b"".join(out) + data[at:]


_ADAM7 = (
    (0, 0, 8, 8),
    (4, 0, 8, 8),
    (0, 4, 4, 8),
    (2, 0, 4, 4),
    (0, 2, 2, 4),
    (1, 0, 2, 2),
    (0, 1, 1, 2),
)
_PNG_SAMPLES = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # samples per pixel (palette: one index)


def _png_raw_size(data: bytes) -> int:
    """Bytes of filtered scanlines a PNG's IHDR calls for (Adam7 interlacing included)."""
    W, H, bits, colour, _comp, _filt, interlace = struct.unpack(">IIBBBBB", data[16:29])
    bpp = _PNG_SAMPLES.get(colour, 4) * bits

    def size(w: int, h: int) -> int:
        return 0 if w == 0 or h == 0 else h * (1 + (w * bpp + 7) // 8)

    if interlace != 1:
        return size(W, H)
    return sum(
        size(max(0, -(-(W - x0) // dx)), max(0, -(-(H - y0) // dy))) for x0, y0, dx, dy in _ADAM7
    )


def _inflated_size(parts: list[memoryview], need: int, path: Path, what: str) -> int:
    """How many bytes the IDAT zlib stream inflates to, counted up to ``need`` (the caller asks
    for one byte more than it accepts, to tell "too much" from "at most"); the output is
    counted, not kept (64 KiB of input, at most 4 MiB of output at a time), and inflating stops
    at ``need``, so a decompression bomb costs no more than a genuine image of its header (plus
    :data:`PNG_INFLATE_SLACK`)."""
    z, got = zlib.decompressobj(), 0
    try:
        for part in parts:
            for off in range(0, len(part), 1 << 16):
                buf: Any = part[off : off + (1 << 16)]
                while buf:
                    got += len(z.decompress(buf, min(4 << 20, need - got)))
                    if got >= need or z.eof:
                        return got
                    buf = z.unconsumed_tail
        while not z.eof and got < need:  # output still held back by max_length
            out = z.decompress(b"", min(4 << 20, need - got))
            if not out:
                break
            got += len(out)
    except zlib.error as e:
        raise UserError(
            f"{_label(what, path)}: broken PNG (its compressed image data is corrupt: {e})"
        ) from None
    return got


def check_png_data(data: bytes, path: Path, what: str = "") -> bytes:
    """For a file whose bytes start with the PNG signature, :func:`_check_png_chunks` (a
    UserError naming ``what`` and ``path`` for a truncated or corrupt file, the bytes to decode
    otherwise); any other file's bytes unchanged, for the decoder to judge."""
    if len(data) < 33 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return data  # not a PNG, or no IHDR: OpenCV refuses it (its log lines silenced)
    return _check_png_chunks(data, path, what)
