"""Reading depth images, RGB images and camera intrinsics from files (real or recorded cameras).

One reader for every place that takes a depth file: the ``files`` sensor and ``gentlegrasp
detect``. Formats (chosen by the file's content, not only its name):

- PNG, 16-bit grey (1 channel, or 3 equal channels): depth in ``depth_scale`` metres per unit
  (default millimetres), 0 = missing;
- PNG, 8-bit grey (1 or 3 equal channels): a height map, ``height_scale`` metres per grey level
  above a level ``camera_height`` metres below the camera (needs ``height_scale``);
- ``.npy`` / ``.npz`` (the array named ``depth``, or the only one): float = metres, an integer
  array = ``depth_scale`` units; NaN, inf and values <= 0 are missing; never unpickled;
- TIFF (``.tif`` / ``.tiff``): float = metres, 16-bit = ``depth_scale`` units;
- OpenEXR (``.exr``): float metres, when the installed OpenCV was built with OpenEXR.

Every problem raises :class:`~gentlegrasp.errors.UserError` naming the option (``what``), the
file and what is allowed; sizes are checked from the file header before any pixel is decoded
(at most :data:`MAX_PIXELS`).
"""

from __future__ import annotations

import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ._png import (  # noqa: F401  (check_png_data, PNG_INFLATE_SLACK: public here too)
    _PNG_SIGNATURE,
    PNG_INFLATE_SLACK,
    _check_png_chunks,
    _label,
    check_png_data,
)
from ._validate import is_finite_number, number_text
from .errors import UserError, a_or_an
from .types import CameraIntrinsics

__all__ = [
    "DEPTH_SUFFIXES",
    "MAX_IMAGE_FILE_BYTES",
    "MAX_INTRINSICS_BYTES",
    "MAX_PIXELS",
    "MAX_PRINCIPAL_PX",
    "MAX_PX_PER_M",
    "MIN_FOCAL_PER_PX",
    "PNG_INFLATE_SLACK",
    "check_intrinsics",
    "file_stat",
    "read_depth",
    "read_intrinsics",
    "png_channels",
    "png_ihdr",
    "read_png_header",
    "read_rgb",
    "write_depth_png",
]

#: Largest image accepted, in pixels (8 MP, e.g. 3840 x 2160 or 4096 x 2048).
MAX_PIXELS = 8 * 1024 * 1024
#: Largest focal length / image scale accepted (pixels, or pixels per metre).
MAX_PX_PER_M = 1e9
#: Smallest focal length accepted, per pixel of image width (fx) / height (fy): 1 / 1000, a
#: field of view of 179.8 degrees; below it, projections blow up (fx = 1e-300 put points at 1e300 m).
MIN_FOCAL_PER_PX = 1e-3
#: Largest principal point offset accepted, in pixels (|cx|, |cy|; the width / height limit):
#: absolute, not per pixel of the image, since a small crop of a large sensor keeps the
#: sensor's centre, many crop widths away (review 27 D3: a 128 px crop at the right edge of a
#: 3840 px sensor has cx = -1792); it still stops cx = 1e308.
MAX_PRINCIPAL_PX = 1e6
#: An intrinsics JSON is six numbers; anything much larger is not one.
MAX_INTRINSICS_BYTES = 64 * 1024
#: File name endings the ``files`` sensor takes as depth images in a folder.
DEPTH_SUFFIXES = (".png", ".npy", ".npz", ".tif", ".tiff", ".exr")

_PNG_COLOUR = {
    0: (1, "grey"),
    2: (3, "RGB"),
    3: (3, "palette (indexed colour)"),
    4: (2, "grey + alpha"),
    6: (4, "RGBA"),
}
_MAGIC = (
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"\xff\xd8\xff", "JPEG"),
    (b"BM", "BMP"),
    (b"GIF8", "GIF"),
    (b"RIFF", "WebP"),
    (b"\x93NUMPY", "NumPy .npy"),
    (b"PK\x03\x04", "zip / .npz"),
    (b"v/1\x01", "OpenEXR"),
)


def file_stat(path: str | Path) -> dict[str, int] | None:
    """``{size, mtime_ns}`` of an input file (None where it cannot be stat'ed): what ``detect``
    records of its depth input (``depth_stat``) and ``view`` compares with the file now."""
    try:
        st = Path(path).stat()
    except OSError:
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _head(path: Path, what: str, n: int = 64, expected: str = "file") -> bytes:
    from .io import check_input_file

    try:  # the file-kind wording of every input reader: missing, a broken link or link loop,
        check_input_file(path, what=expected)  # a directory, a device or pipe
    except UserError as e:
        raise UserError(f"{what} {e}") from None
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as e:
        raise UserError(f"{_label(what, path)}: cannot read ({e.strerror})") from None


def _kind(head: bytes) -> str | None:
    if head.startswith(_PNG_SIGNATURE):
        return "PNG"
    return next((name for magic, name in _MAGIC if head.startswith(magic)), None)


def _check_size(path: Path, what: str, W: int, H: int) -> None:
    if W * H > MAX_PIXELS:
        raise UserError(
            f"{_label(what, path)}: {W}x{H} is {W * H} pixels, above the limit of {MAX_PIXELS} "
            "(8 MP, e.g. 3840x2160); downscale the image (and the intrinsics or --px-per-m with it)"
        )


#: Largest image file read (bytes): an uncompressed 8 MP image of 8 bytes per pixel, plus room
#: for metadata. Files are read whole by Python and decoded from memory (see
#: :func:`gentlegrasp.io.decode_image`).
MAX_IMAGE_FILE_BYTES = MAX_PIXELS * 8 + (16 << 20)


def _read_bytes(path: Path, what: str) -> bytes:
    """The whole file, at most :data:`MAX_IMAGE_FILE_BYTES`; UserError naming ``what``."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_IMAGE_FILE_BYTES + 1)
    except OSError as e:
        raise UserError(f"{_label(what, path)}: cannot read ({e.strerror})") from None
    if len(data) > MAX_IMAGE_FILE_BYTES:
        raise UserError(
            f"{_label(what, path)}: larger than the {MAX_IMAGE_FILE_BYTES >> 20} MiB allowed for "
            "an image file of at most 8 MP"
        )
    return data


def _decode_png(path: Path, what: str, flags: int) -> np.ndarray | None:
    from .io import decode_image

    data = _read_bytes(path, what)
    return decode_image(_check_png_chunks(data, path, what), flags)


def _what_file(kind: str | None, head: bytes) -> str:
    """What a file of the wrong kind is, for "expected ..., got ...": ``a JPEG file`` (its
    :func:`_kind` from the first bytes ``head``), ``an empty file`` or ``a file that is not an
    image``."""
    if kind:
        return f"{a_or_an(kind)} file"
    return "an empty file" if not head else "a file that is not an image"


def png_ihdr(head: bytes) -> tuple[int, int, int, int] | None:
    """``(width, height, bit_depth, colour_type)`` from a PNG's first 33 bytes (signature and
    IHDR chunk); None when they are not those."""
    if len(head) < 33 or not head.startswith(_PNG_SIGNATURE) or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">IIBB", head[16:26])


def png_channels(colour_type: int) -> int:
    """Channels OpenCV decodes a PNG of ``colour_type`` to (``IMREAD_UNCHANGED``; palette as
    RGB), 0 for a type PNG does not define."""
    return _PNG_COLOUR.get(colour_type, (0, ""))[0]


def read_png_header(path: Path, what: str) -> tuple[int, int, int, int, str]:
    """``(width, height, bit_depth, channels, colour_name)`` from a PNG's IHDR chunk, without
    decoding the pixels. ``what`` names the option in messages (e.g. ``"--depth"``). Raises
    UserError for a missing file, a folder, or a file that is not a PNG (naming its real format
    when it is a common one)."""
    path = Path(path)
    head = _head(path, what, 33, "PNG file")
    if not head.startswith(_PNG_SIGNATURE):
        got = _what_file(_kind(head), head)
        raise UserError(f"{_label(what, path)}: expected a PNG file, got {got}")
    ihdr = png_ihdr(head)
    if ihdr is None:
        raise UserError(f"{_label(what, path)}: broken PNG (no IHDR header)")
    width, height, bit_depth, colour = ihdr
    if width == 0 or height == 0 or colour not in _PNG_COLOUR:
        raise UserError(
            f"{_label(what, path)}: broken PNG header ({width}x{height}, colour type {colour})"
        )
    channels, name = _PNG_COLOUR[colour]
    return width, height, bit_depth, channels, name


def read_grey_png(
    path: Path,
    what: str,
    *,
    expect: tuple[int, int] | None = None,
    kind: str = "depth image",
) -> np.ndarray:
    """Decode a grey 8- or 16-bit PNG: one channel, or three equal channels (a grey picture
    saved as RGB). Size at most :data:`MAX_PIXELS` and ``== expect`` (H, W) when given.
    ``kind`` names what the file should be in messages (e.g. ``"grey stiffness image"``).

    Returns (H, W) uint8 or uint16."""
    import cv2

    path = Path(path)
    W, H, bits, channels, colour = read_png_header(path, what)
    _check_size(path, what, W, H)
    if expect is not None and expect != (H, W):
        raise UserError(
            f"{_label(what, path)}: {W}x{H} differs from the depth image {expect[1]}x{expect[0]}; "
            "expected the same size"
        )
    grey_rule = "expected a grey PNG (1 channel, or 3 equal channels)"
    if channels not in (1, 3) or colour.startswith("palette"):
        raise UserError(f"{_label(what, path)}: {grey_rule}, got {colour} ({channels} channels)")
    if bits not in (8, 16):
        raise UserError(f"{_label(what, path)}: expected an 8- or 16-bit grey PNG, got {bits}-bit")
    img = _decode_png(path, what, cv2.IMREAD_UNCHANGED)
    if img is None or img.shape[:2] != (H, W):
        raise UserError(f"{_label(what, path)}: broken PNG (the pixel data cannot be decoded)")
    if img.ndim == 3:
        if img.shape[2] != 3:  # e.g. a grey PNG with a transparency chunk
            raise UserError(f"{_label(what, path)}: {grey_rule}, got {img.shape[2]} channels")
        if not (
            np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 0], img[..., 2])
        ):
            raise UserError(
                f"{_label(what, path)}: {grey_rule}, got {colour} (3 channels) with different "
                f"channels (a colour picture, not {a_or_an(kind)})"
            )
        img = np.ascontiguousarray(img[..., 0])
    expected = np.uint16 if bits == 16 else np.uint8
    if img.dtype != expected:
        raise UserError(f"{_label(what, path)}: expected an 8- or 16-bit grey PNG, got {img.dtype}")
    return img


def _tiff_size(path: Path, what: str) -> tuple[int, int]:
    """(width, height) from the first IFD of a TIFF, without decoding pixels."""
    try:
        with open(path, "rb") as f:
            data = f.read(1 << 20)
    except OSError as e:
        raise UserError(f"{_label(what, path)}: cannot read ({e.strerror})") from None
    bo = "<" if data[:2] == b"II" else ">"
    broken = UserError(f"{_label(what, path)}: broken TIFF (no readable image header)")
    try:
        (ifd,) = struct.unpack(bo + "I", data[4:8])
        (n,) = struct.unpack(bo + "H", data[ifd : ifd + 2])
        size: dict[int, int] = {}
        for i in range(n):
            e = data[ifd + 2 + 12 * i : ifd + 14 + 12 * i]
            tag, typ, _count = struct.unpack(bo + "HHI", e[:8])
            if tag in (256, 257):
                size[tag] = struct.unpack(
                    bo + ("H" if typ == 3 else "I"), e[8:10] if typ == 3 else e[8:12]
                )[0]
    except struct.error:
        raise broken from None
    if 256 not in size or 257 not in size or not size[256] or not size[257]:
        raise broken
    return size[256], size[257]


def _npy_header(f: Any, path: Path, what: str) -> tuple[tuple[int, ...], np.dtype]:
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    except (ValueError, OSError, SyntaxError) as e:
        raise UserError(f"{_label(what, path)}: broken .npy header ({e})") from None
    return tuple(shape), np.dtype(dtype)


def _check_array_meta(path: Path, what: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
    if len(shape) == 3 and shape[2] == 1:
        shape = shape[:2]
    if len(shape) != 2 or 0 in shape:
        raise UserError(f"{_label(what, path)}: expected an (H, W) depth array, got shape {shape}")
    if dtype.kind not in "fui" or dtype.itemsize > 8:
        raise UserError(
            f"{_label(what, path)}: expected a float (metres) or integer (depth-scale units) "
            f"array, got dtype {dtype}"
        )
    _check_size(path, what, shape[1], shape[0])


def _read_npy(path: Path, what: str) -> np.ndarray:
    with open(path, "rb") as f:
        shape, dtype = _npy_header(f, path, what)
    _check_array_meta(path, what, shape, dtype)
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise UserError(f"{_label(what, path)}: broken .npy file ({e})") from None


def _read_npz(path: Path, what: str) -> np.ndarray:
    try:
        with zipfile.ZipFile(path) as z:
            names = [n[:-4] for n in z.namelist() if n.endswith(".npy")]
            if not names:
                raise UserError(f"{_label(what, path)}: the .npz holds no array")
            if "depth" in names:
                name = "depth"
            elif len(names) == 1:
                name = names[0]
            else:
                raise UserError(
                    f"{_label(what, path)}: the .npz holds {len(names)} arrays "
                    f"({', '.join(sorted(names)[:6])}) and none is named 'depth'"
                )
            with z.open(name + ".npy") as f:
                shape, dtype = _npy_header(f, path, what)
            _check_array_meta(path, what, shape, dtype)
    except zipfile.BadZipFile:
        raise UserError(f"{_label(what, path)}: broken .npz (not a readable zip)") from None
    try:
        with np.load(path, allow_pickle=False) as z:
            return z[name]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise UserError(f"{_label(what, path)}: broken .npz file ({e})") from None


def _read_cv2(path: Path, what: str, kind: str) -> np.ndarray:
    import cv2

    from .io import decode_image

    if kind == "TIFF":
        _check_size(path, what, *_tiff_size(path, what))
    img = decode_image(_read_bytes(path, what), cv2.IMREAD_UNCHANGED)
    if img is None and kind == "OpenEXR" and not _have_exr():
        raise UserError(
            f"{_label(what, path)}: this OpenCV build cannot read {kind} files; save the depth "
            "as .npy (float metres), a float .tiff or a 16-bit PNG (millimetres)"
        )
    if img is None:
        raise UserError(f"{_label(what, path)}: broken {kind} (the pixel data cannot be decoded)")
    if img.ndim == 3:
        if img.shape[2] == 1 or all(
            np.array_equal(img[..., 0], img[..., c]) for c in range(1, img.shape[2])
        ):
            img = np.ascontiguousarray(img[..., 0])
        else:
            raise UserError(
                f"{_label(what, path)}: expected a single-channel depth {kind}, got "
                f"{img.shape[2]} different channels"
            )
    _check_size(path, what, img.shape[1], img.shape[0])
    return img


def _have_exr() -> bool:
    """Whether this OpenCV decodes OpenEXR (asked with a tiny EXR of its own, never the user's
    file name: OpenCV crashes on a name that is not valid UTF-8)."""
    import cv2

    from .io import decode_image

    try:
        ok, buf = cv2.imencode(".exr", np.zeros((1, 1), np.float32))
    except cv2.error:
        return False
    return bool(ok) and decode_image(buf.tobytes(), cv2.IMREAD_UNCHANGED) is not None


def _to_metres(
    raw: np.ndarray, path: Path, what: str, depth_scale: float, source: str
) -> tuple[np.ndarray, str]:
    """Float arrays are metres; integer arrays are ``depth_scale`` metres per unit."""
    raw = np.asarray(raw)
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[..., 0]
    if raw.dtype.kind == "f":
        with np.errstate(over="ignore", invalid="ignore"):
            depth = raw.astype(np.float32)
        kind = f"{source} float metres, NaN / inf / <= 0 = missing"
    elif raw.dtype.kind in "ui":
        with np.errstate(over="ignore", invalid="ignore"):  # the float64 product, in float32
            depth = np.multiply(raw, depth_scale, dtype=np.float64).astype(np.float32)
        if not np.isfinite(depth).all():
            raise UserError(
                f"--depth-scale {depth_scale}: depth {raw.max()} x {depth_scale} m is out of "
                "float32 range; expected metres per unit, e.g. 0.001"
            )
        kind = f"{source} {raw.dtype.itemsize * 8}-bit depth x {depth_scale} m, 0 = missing"
    else:
        raise UserError(f"{_label(what, path)}: unsupported dtype {raw.dtype}")
    with np.errstate(invalid="ignore"):  # (integer depth is finite here)
        missing = depth <= 0 if raw.dtype.kind in "ui" else ~np.isfinite(depth) | (depth <= 0)
    if missing.all():
        raise UserError(f"{_label(what, path)}: {_no_valid_pixel(raw, depth, depth_scale)}")
    depth[missing] = np.nan
    return np.ascontiguousarray(depth), kind


def _no_valid_pixel(raw: np.ndarray, depth: np.ndarray, depth_scale: float) -> str:
    """Why an array holds no valid depth: how many pixels are NaN, infinite, negative, zero in
    the file (``raw``), and how many valid values the conversion to float32 metres (``depth``;
    x ``depth_scale`` for integers) made infinite or 0. The counts add up to every pixel."""
    n = raw.size
    with np.errstate(invalid="ignore"):
        if raw.dtype.kind == "f":
            valid = np.isfinite(raw) & (raw > 0)
            counts = {
                "NaN": int(np.isnan(raw).sum()),
                "infinite": int(np.isinf(raw).sum()),
                "negative": int((raw < 0).sum()),
                "0": int((raw == 0).sum()),
                "too large for float32 (inf after the conversion)": int(
                    (valid & np.isinf(depth)).sum()
                ),
                "too small for float32 (0 after the conversion)": int((valid & (depth == 0)).sum()),
            }
            allowed = "depth in metres > 0 (NaN, inf, 0 and negative values mark missing pixels)"
        else:
            valid = raw > 0
            counts = {
                "negative": int((raw < 0).sum()),
                "0": int((raw == 0).sum()),
                f"positive but 0 m in float32 after x --depth-scale {depth_scale}": int(
                    (valid & ~(depth > 0)).sum()
                ),
            }
            allowed = "depth in --depth-scale units > 0 (0 = missing)"
    if counts["0"] == n:
        return f"no valid pixel (every pixel is 0 = missing); expected {allowed}"
    got = ", ".join(f"{c} {k}" for k, c in counts.items() if c)
    return f"no valid pixel: of {n} pixels, {got}; expected {allowed}"


def read_depth(
    path: str | Path,
    *,
    what: str = "--depth",
    depth_scale: float = 0.001,
    height_scale: float | None = None,
    camera_height: float = 1.0,
) -> tuple[np.ndarray, str]:
    """Read a depth image file (see the module docstring for the formats).

    Args:
        path: the file.
        what: the option / config key named in error messages, e.g. ``"--depth"``.
        depth_scale: metres per unit of an integer depth image (16-bit PNG: 0.001 = mm).
        height_scale: metres per grey level of an 8-bit height-map PNG (required for one).
        camera_height: metres from the camera to height 0 of an 8-bit height map.

    Returns:
        ``(depth, kind)``: (H, W) float32 metres with NaN = missing, and a one-line description
        of how the file was read.
    """
    path = Path(path)
    for name, v in (("--depth-scale", depth_scale), ("--camera-height", camera_height)):
        if not (is_finite_number(v) and v > 0):
            raise UserError(f"{name} {number_text(v)}: expected a positive finite number")
    head = _head(path, what, 64, "depth image file")
    kind = _kind(head)
    if kind == "PNG":
        img = read_grey_png(path, what)
        if img.dtype == np.uint16:
            if height_scale is not None:
                raise UserError(
                    f"{_label(what, path)}: a 16-bit PNG is a depth image in --depth-scale units; "
                    "drop --height-scale"
                )
            depth, desc = _to_metres(img, path, what, depth_scale, "16-bit PNG:")
            # a non-zero value that came out non-positive or NaN: _to_metres made every such
            # pixel NaN, so a NaN where the file is not 0 (one pass, no copies)
            bad = np.isnan(depth)
            bad &= img > 0
            if bad.any():
                raise UserError(
                    f"--depth-scale {depth_scale}: depth {int(img.max())} x {depth_scale} m is "
                    "out of float32 range; expected metres per unit, e.g. 0.001"
                )
            desc = f"16-bit depth x {depth_scale} m, 0 = missing"
        else:
            if height_scale is None:
                raise UserError(
                    f"{_label(what, path)}: an 8-bit PNG is read as a height map and needs "
                    "--height-scale (metres per grey level); for depth use a 16-bit PNG in "
                    "millimetres, a .npy in metres or a float TIFF"
                )
            if not (is_finite_number(height_scale) and height_scale > 0):
                raise UserError(
                    f"--height-scale {number_text(height_scale)}: expected a positive finite number"
                )
            with np.errstate(over="ignore", invalid="ignore"):
                depth = (camera_height - img.astype(np.float64) * height_scale).astype(np.float32)
            if not np.isfinite(depth).all():
                raise UserError(
                    f"--height-scale {height_scale} / --camera-height {camera_height}: heights overflow"
                )
            if (depth <= 0).any():
                raise UserError(
                    f"{_label(what, path)}: heights up to {img.max() * height_scale:.4g} m reach the "
                    f"camera at --camera-height {camera_height} m; raise --camera-height"
                )
            desc = f"8-bit height map x {height_scale} m, camera {camera_height} m above level 0"
    elif height_scale is not None:
        raise UserError(
            f"{_label(what, path)}: --height-scale is for 8-bit height-map PNGs only; this is a "
            f"{kind or 'depth'} file"
        )
    elif kind == "NumPy .npy":
        depth, desc = _to_metres(_read_npy(path, what), path, what, depth_scale, ".npy:")
    elif kind == "zip / .npz":
        depth, desc = _to_metres(_read_npz(path, what), path, what, depth_scale, ".npz:")
    elif kind in ("TIFF", "OpenEXR"):
        depth, desc = _to_metres(_read_cv2(path, what, kind), path, what, depth_scale, f"{kind}:")
    else:
        got = _what_file(kind, head)
        raise UserError(
            f"{_label(what, path)}: expected a depth image (16-bit or 8-bit grey PNG, .npy / .npz, "
            f"TIFF or OpenEXR), got {got}"
        )
    if not np.isfinite(depth).any():
        raise UserError(f"{_label(what, path)}: no valid pixel (every pixel is 0 = missing)")
    return depth, desc


def read_rgb(
    path: str | Path, *, what: str = "--rgb", expect: tuple[int, int] | None = None
) -> np.ndarray:
    """Read a colour image (PNG / JPEG / ...) as (H, W, 3) uint8 RGB; grey images are
    replicated to 3 channels. ``expect`` (H, W): the depth image's size, which it must match."""
    import cv2

    path = Path(path)
    head = _head(path, what, 64, "colour image file")
    kind = _kind(head)
    if kind == "PNG":
        W, H, *_ = read_png_header(path, what)
        _check_size(path, what, W, H)
    elif kind not in ("JPEG", "BMP", "TIFF", "WebP"):
        got = _what_file(kind, head)
        raise UserError(f"{_label(what, path)}: expected a colour image (PNG or JPEG), got {got}")
    if kind == "PNG":
        img = _decode_png(path, what, cv2.IMREAD_COLOR)
    else:
        from .io import decode_image

        img = decode_image(_read_bytes(path, what), cv2.IMREAD_COLOR)
    if img is None:
        raise UserError(f"{_label(what, path)}: broken {kind} (the pixel data cannot be decoded)")
    if img.dtype != np.uint8:
        img = (img / 257).astype(np.uint8)
    H, W = img.shape[:2]
    _check_size(path, what, W, H)
    if expect is not None and expect != (H, W):
        raise UserError(
            f"{_label(what, path)}: {W}x{H} differs from the depth image {expect[1]}x{expect[0]}; "
            "expected the same size"
        )
    return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))


_INTRINSICS_KEYS = ("width", "height", "fx", "fy", "cx", "cy")


def check_intrinsics(data: dict[str, Any], where: str) -> CameraIntrinsics:
    """Schema of an intrinsics JSON: ``width`` / ``height`` whole numbers of pixels
    (1 ... 1e6); ``fx`` / ``fy`` pixels from :data:`MIN_FOCAL_PER_PX` x the width / height to
    :data:`MAX_PX_PER_M`; ``cx`` / ``cy`` pixels within +-:data:`MAX_PRINCIPAL_PX` (negative
    or beyond the image for a crop); no other keys. Raises UserError naming the first bad key, its value and what is
    allowed."""
    unknown = [k for k in data if k not in _INTRINSICS_KEYS]
    if unknown:
        raise UserError(
            f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(_INTRINSICS_KEYS)}"
        )
    missing = [k for k in _INTRINSICS_KEYS if k not in data]
    if missing:
        raise UserError(
            f"{where}: missing key {missing[0]!r} (needs {', '.join(_INTRINSICS_KEYS)})"
        )
    vals: list[Any] = []
    for k in _INTRINSICS_KEYS:
        v = data[k]
        number = is_finite_number(v)  # not NaN / inf, nor an int beyond float range
        if k in ("width", "height"):
            if not (number and isinstance(v, int) and 1 <= v <= 1_000_000):
                raise UserError(
                    f"{where}: {k} {number_text(v)} is not allowed; expected a whole number of pixels, 1 to 1000000"
                )
        elif k in ("fx", "fy"):  # fx scales with the width, fy with the height (checked above)
            size_key = "width" if k == "fx" else "height"
            lo = data[size_key] * MIN_FOCAL_PER_PX
            if not (number and lo <= v <= MAX_PX_PER_M):
                raise UserError(
                    f"{where}: {k} {number_text(v)} is not allowed; expected a focal length in pixels, "
                    f"at least {size_key} x {MIN_FOCAL_PER_PX:g} = {lo:g} (a field of view "
                    f"under 179.8 degrees) and at most {MAX_PX_PER_M:g}"
                )
        elif not (number and abs(v) <= MAX_PRINCIPAL_PX):  # cx / cy
            raise UserError(
                f"{where}: {k} {number_text(v)} is not allowed; expected a finite principal point "
                f"in pixels, within +-{MAX_PRINCIPAL_PX:g}"
            )
        vals.append(v)
    w, h, fx, fy, cx, cy = vals
    return CameraIntrinsics(int(w), int(h), float(fx), float(fy), float(cx), float(cy))


def read_intrinsics(path: str | Path, *, what: str = "--intrinsics") -> CameraIntrinsics:
    """Parse and schema-check an intrinsics JSON file ``{width, height, fx, fy, cx, cy}``.

    The file is read by the bounded :func:`gentlegrasp.io.load_json_file` (size capped at
    ``MAX_INTRINSICS_BYTES``, nesting depth capped), so every error names the file and ``what``.
    """
    from .io import load_json_file

    path = Path(path)
    where = _label(what, path)
    data = load_json_file(
        path,
        what=f"camera intrinsics JSON ({what})",
        max_bytes=MAX_INTRINSICS_BYTES,
    )
    if not isinstance(data, dict):
        raise UserError(
            f"{where}: expected a JSON object {{width, height, fx, fy, cx, cy}}, "
            f"got a {type(data).__name__}"
        )
    return check_intrinsics(data, where)


def write_depth_png(path: str | Path, depth: np.ndarray) -> None:
    """Write (H, W) float metres as a 16-bit PNG in millimetres (0 = missing / out of range),
    the format ``gentlegrasp detect --depth`` and the ``files`` sensor read by default."""
    import cv2

    from .io import atomic_write_bytes

    d = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        mm = np.where(np.isfinite(d) & (d > 0), np.rint(d * 1000.0), 0.0)
    mm = np.clip(mm, 0, 65535).astype(np.uint16)
    ok, buf = cv2.imencode(".png", mm)
    if not ok:
        raise RuntimeError(f"could not encode {path}")
    atomic_write_bytes(Path(path), buf.tobytes())
