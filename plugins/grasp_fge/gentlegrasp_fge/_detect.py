"""``gentlegrasp detect``: grasps from a depth image file, no simulator needed.

Every input is checked before the heavy work and a bad one raises :class:`UserError` naming the
option, file and what is allowed: image sizes come from the PNG header before decoding (at most
:data:`MAX_PIXELS` pixels), the ``--intrinsics`` JSON is schema-checked (integer sizes, finite
positive focal lengths), float options must be finite, and ``--out`` must be a writable folder.
Nothing is written unless the run succeeds (``grasps.png`` first, ``candidates.json`` last).
"""

from __future__ import annotations

import json
import math
import os
import struct
from pathlib import Path
from typing import Any

import click

from gentlegrasp.errors import UserError

__all__ = ["MAX_PIXELS", "MAX_INTRINSICS_BYTES", "detect_command", "read_png_header", "run_detect"]

#: Largest image ``detect`` accepts, in pixels (8 MP, e.g. 3840 x 2160 or 4096 x 2048). A
#: 3840 x 2160 depth PNG takes about 2 s and 0.45 GB; cost grows with the pixel count.
MAX_PIXELS = 8 * 1024 * 1024
#: Largest image scale (pixels per metre, ``--px-per-m`` or ``fx``, ``fy``) accepted.
MAX_PX_PER_M = 1e9
#: An intrinsics JSON is six numbers; anything much larger is not one.
MAX_INTRINSICS_BYTES = 64 * 1024

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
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
)


class PositiveFinite(click.ParamType):
    """A float option that must be finite and > 0 (click's FloatRange lets nan and inf pass)."""

    name = "positive number"

    def __init__(self, max: float = math.inf) -> None:
        self.max = max

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        if isinstance(value, float) and math.isfinite(value) and 0 < value <= self.max:
            return value
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number; expected a positive finite number", param, ctx)
        if not (math.isfinite(x) and x > 0):
            self.fail(f"{value!r} is not allowed; expected a positive finite number", param, ctx)
        if x > self.max:
            self.fail(f"{value!r} is not allowed; expected at most {self.max:g}", param, ctx)
        return x


class _OutPath(click.Path):
    """click.Path refusing an empty value (``--out ""`` would mean the current folder)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and not value.strip():
            self.fail("empty path; expected an output folder (new or existing)", param, ctx)
        return super().convert(value, param, ctx)


def read_png_header(path: Path, what: str) -> tuple[int, int, int, int, str]:
    """``(width, height, bit_depth, channels, colour_name)`` from a PNG's IHDR chunk, without
    decoding the pixels. Raises UserError naming ``--what`` for a missing file, a folder, or a
    file that is not a PNG (naming its real format when it is a common one)."""
    if not path.exists():
        raise UserError(f"--{what} {path}: file not found")
    if not path.is_file():
        kind = "is a folder" if path.is_dir() else "is not a regular file (a device or pipe?)"
        raise UserError(f"--{what} {path}: {kind}, expected a PNG file")
    try:
        with open(path, "rb") as f:
            head = f.read(33)
    except OSError as e:
        raise UserError(f"--{what} {path}: cannot read ({e.strerror})") from None
    if not head.startswith(_PNG_SIGNATURE):
        kind = next((name for magic, name in _MAGIC if head.startswith(magic)), None)
        got = (
            f"a {kind} file"
            if kind
            else ("an empty file" if not head else "a file that is not an image")
        )
        raise UserError(f"--{what} {path}: expected a PNG file, got {got}")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise UserError(f"--{what} {path}: broken PNG (no IHDR header)")
    width, height, bit_depth, colour = struct.unpack(">IIBB", head[16:26])
    if width == 0 or height == 0 or colour not in _PNG_COLOUR:
        raise UserError(
            f"--{what} {path}: broken PNG header ({width}x{height}, colour type {colour})"
        )
    channels, name = _PNG_COLOUR[colour]
    return width, height, bit_depth, channels, name


def _read_png(path: Path, what: str, *, expect: tuple[int, int] | None = None):
    """Decode a single-channel 8- or 16-bit PNG after checking its header: size at most
    :data:`MAX_PIXELS` (and ``expect == (H, W)`` when given), one channel, 8 or 16 bits."""
    import cv2
    import numpy as np

    W, H, bits, channels, colour = read_png_header(path, what)
    if W * H > MAX_PIXELS:
        raise UserError(
            f"--{what} {path}: {W}x{H} is {W * H} pixels, above the limit of {MAX_PIXELS} "
            "(8 MP, e.g. 3840x2160); downscale the image (and the intrinsics or --px-per-m with it)"
        )
    if expect is not None and expect != (H, W):
        raise UserError(
            f"--{what} {path}: {W}x{H} differs from the depth image {expect[1]}x{expect[0]}; "
            "expected the same size"
        )
    if channels != 1:
        raise UserError(
            f"--{what} {path}: expected a single-channel (grey) PNG, got {colour} "
            f"({channels} channels)"
        )
    if bits not in (8, 16):
        raise UserError(f"--{what} {path}: expected an 8- or 16-bit grey PNG, got {bits}-bit")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.shape[:2] != (H, W):
        raise UserError(f"--{what} {path}: broken PNG (the pixel data cannot be decoded)")
    if img.ndim != 2:  # e.g. a grey PNG with a transparency chunk
        raise UserError(
            f"--{what} {path}: expected a single-channel (grey) PNG, got {img.shape[2]} channels"
        )
    expected = np.uint16 if bits == 16 else np.uint8
    if img.dtype != expected:
        raise UserError(f"--{what} {path}: expected an 8- or 16-bit grey PNG, got {img.dtype}")
    return img


def _load_depth(
    path: Path, *, depth_scale: float, height_scale: float | None, camera_height: float
):
    """(H, W) float32 depth in metres (NaN = missing) and a description of how it was read."""
    import numpy as np

    img = _read_png(path, "depth")
    if img.dtype == np.uint16:
        if height_scale is not None:
            raise UserError(
                f"--depth {path}: a 16-bit PNG is a depth image in --depth-scale units; drop --height-scale"
            )
        with np.errstate(over="ignore", invalid="ignore"):
            depth = (img.astype(np.float64) * depth_scale).astype(np.float32)
        if not np.isfinite(depth).all() or (depth[img > 0] <= 0).any():
            raise UserError(
                f"--depth-scale {depth_scale}: depth {int(img.max())} x {depth_scale} m is out of "
                "float32 range; expected metres per unit, e.g. 0.001"
            )
        depth[img == 0] = np.nan
        kind = f"16-bit depth x {depth_scale} m, 0 = missing"
    else:
        if height_scale is None:
            raise UserError(
                f"--depth {path}: an 8-bit PNG is read as a height map and needs --height-scale "
                "(metres per grey level); for depth use a 16-bit PNG in millimetres"
            )
        with np.errstate(over="ignore", invalid="ignore"):
            depth = (camera_height - img.astype(np.float64) * height_scale).astype(np.float32)
        if not np.isfinite(depth).all():
            raise UserError(
                f"--height-scale {height_scale} / --camera-height {camera_height}: heights overflow"
            )
        if (depth <= 0).any():
            raise UserError(
                f"--depth {path}: heights up to {img.max() * height_scale:.4g} m reach the camera at "
                f"--camera-height {camera_height} m; raise --camera-height"
            )
        kind = f"8-bit height map x {height_scale} m, camera {camera_height} m above level 0"
    if not np.isfinite(depth).any():
        raise UserError(f"--depth {path}: no valid pixel (every pixel is 0 = missing)")
    return depth, kind


_INTRINSICS_KEYS = ("width", "height", "fx", "fy", "cx", "cy")


def _check_intrinsics(
    data: dict[str, Any], where: str
) -> tuple[int, int, float, float, float, float]:
    """Schema of the ``--intrinsics`` JSON: ``width`` / ``height`` whole numbers of pixels
    (1 ... 1e6), ``fx`` / ``fy`` positive finite pixels, ``cx`` / ``cy`` finite pixels; no other
    keys. Raises UserError naming the first bad key, its value and what is allowed."""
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
        number = isinstance(v, (int, float)) and not isinstance(v, bool)
        if k in ("width", "height"):
            if not (number and isinstance(v, int) and 1 <= v <= 1_000_000):
                raise UserError(
                    f"{where}: {k} {v!r} is not allowed; expected a whole number of pixels, 1 to 1000000"
                )
        elif k in ("fx", "fy"):
            if not (number and math.isfinite(v) and 0 < v <= MAX_PX_PER_M):
                raise UserError(
                    f"{where}: {k} {v!r} is not allowed; expected a focal length in pixels, "
                    f"above 0 and at most {MAX_PX_PER_M:g}"
                )
        elif not (number and math.isfinite(v)):
            raise UserError(
                f"{where}: {k} {v!r} is not allowed; expected a finite number of pixels"
            )
        vals.append(v)
    w, h, fx, fy, cx, cy = vals
    return int(w), int(h), float(fx), float(fy), float(cx), float(cy)


def _read_intrinsics(path: Path):
    """Parse and schema-check an intrinsics JSON file; returns :class:`CameraIntrinsics`."""
    from gentlegrasp.types import CameraIntrinsics

    if not path.exists():
        raise UserError(f"--intrinsics {path}: file not found")
    if not path.is_file():
        kind = "is a folder" if path.is_dir() else "is not a regular file (a device or pipe?)"
        raise UserError(f"--intrinsics {path}: {kind}, expected a JSON file")
    try:
        size = path.stat().st_size
        if size > MAX_INTRINSICS_BYTES:
            raise UserError(
                f"--intrinsics {path}: {size} bytes is too large for an intrinsics JSON "
                f"(at most {MAX_INTRINSICS_BYTES} bytes)"
            )
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise UserError(f"--intrinsics {path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise UserError(f"--intrinsics {path}: not a text file (expected JSON)") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise UserError(f"--intrinsics {path}: not valid JSON ({e})") from None
    except RecursionError:
        raise UserError(f"--intrinsics {path}: JSON nested too deeply") from None
    if not isinstance(data, dict):
        raise UserError(
            f"--intrinsics {path}: expected a JSON object {{width, height, fx, fy, cx, cy}}, "
            f"got a {type(data).__name__}"
        )
    return CameraIntrinsics(*_check_intrinsics(data, f"--intrinsics {path}"))


def _intrinsics(path: Path | None, px_per_m: float | None, shape, depth):
    import numpy as np

    from gentlegrasp.types import CameraIntrinsics

    H, W = shape
    if path is not None and px_per_m is not None:
        raise UserError("give either --intrinsics FILE or --px-per-m N, not both")
    if path is None and px_per_m is None:
        raise UserError(
            "the image scale is unknown: give --intrinsics FILE (JSON {width,height,fx,fy,cx,cy}) or --px-per-m N"
        )
    if path is not None:
        K = _read_intrinsics(Path(path))
        if (K.height, K.width) != (H, W):
            raise UserError(
                f"--intrinsics {path}: intrinsics are for {K.width}x{K.height} but the depth image is {W}x{H}"
            )
        return K
    z = float(np.nanmedian(depth))
    f = px_per_m * z
    if not (math.isfinite(f) and f > 0):
        raise UserError(f"--px-per-m {px_per_m}: focal length {f} px at depth {z} m is not usable")
    return CameraIntrinsics(W, H, f, f, (W - 1) / 2.0, (H - 1) / 2.0)


def _check_out(out: Path) -> None:
    """``--out`` must be a folder we can write, or a path whose nearest existing parent is one.
    Creates nothing."""
    p = out
    while not p.exists() and not p.is_symlink():
        if p.parent == p:
            break
        p = p.parent
    if p.is_symlink() and not p.exists():
        raise UserError(f"--out {out}: {p} is a broken symbolic link; expected a folder")
    if not p.is_dir():
        what = "is a file" if p == out else f"is inside {p}, which is a file"
        raise UserError(f"--out {out}: {what}; expected a folder (new or existing)")
    if not os.access(p, os.W_OK | os.X_OK):
        where = "" if p == out else f" (its parent {p})"
        raise UserError(f"--out {out}: folder{where} is not writable")


def _load_config(path: Path | None, scorer: str) -> tuple[dict[str, Any], dict[str, Any]]:
    if path is None:
        return {}, {}
    from gentlegrasp.config import load_yaml

    data = load_yaml(path) or {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a mapping of scorer options, got {type(data).__name__}")
    data = dict(data)
    gripper = data.pop("gripper", None) or {}
    if "scorer" in data and isinstance(data["scorer"], dict):  # a pipeline config
        stage = dict(data["scorer"])
        typ = stage.pop("type", scorer)
        if typ != scorer:
            raise UserError(f"{path}: scorer.type is {typ!r} but --scorer is {scorer!r}")
        data = stage
    return data, gripper


def run_detect(
    *,
    depth: Path,
    out: Path,
    scorer: str = "fge",
    stiffness: Path | None = None,
    intrinsics: Path | None = None,
    px_per_m: float | None = None,
    config: Path | None = None,
    depth_scale: float = 0.001,
    height_scale: float | None = None,
    camera_height: float = 1.0,
    top_k: int | None = None,
    inpaint: bool = False,
) -> dict[str, Any]:
    """Run a scorer on image files; writes ``out/candidates.json`` and ``out/grasps.png``.

    Returns the JSON document written. Raises :class:`UserError` for bad input, before any
    heavy work and before anything is written.
    """
    import numpy as np

    from gentlegrasp.config import GripperConfig, validate_model
    from gentlegrasp.io import atomic_write_bytes, atomic_write_text
    from gentlegrasp.types import Frame, GripperSpec, StiffnessMap

    from ._options import FGEOptions, StiffnessFGEOptions

    for name, v in (
        ("--px-per-m", px_per_m),
        ("--depth-scale", depth_scale),
        ("--height-scale", height_scale),
        ("--camera-height", camera_height),
    ):  # the Python API gets the same checks as the command line
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise UserError(f"{name} {v!r}: expected a positive finite number")
    if px_per_m is not None and px_per_m > MAX_PX_PER_M:
        raise UserError(f"--px-per-m {px_per_m!r}: expected at most {MAX_PX_PER_M:g}")
    out = Path(out)
    _check_out(out)
    if stiffness is None and scorer == "stiffness_fge":
        raise UserError(
            "--scorer stiffness_fge needs --stiffness FILE (8-bit PNG, stiffness = value / 255)"
        )
    d, depth_kind = _load_depth(
        Path(depth), depth_scale=depth_scale, height_scale=height_scale, camera_height=camera_height
    )
    H, W = d.shape
    K = _intrinsics(intrinsics, px_per_m, (H, W), d)
    opts, gripper_opts = _load_config(config, scorer)
    if px_per_m is not None:
        opts.setdefault("px_per_m", px_per_m)
    if top_k is not None:
        opts["top_k"] = top_k
    model = StiffnessFGEOptions if scorer == "stiffness_fge" else FGEOptions
    where = f"{config}: scorer" if config is not None else "options"
    options = validate_model(model, opts, where=where)
    gwhere = f"{config}: gripper" if config is not None else "gripper"
    g = validate_model(GripperConfig, gripper_opts, where=gwhere)
    try:
        gripper = GripperSpec(**g.model_dump())
    except ValueError as e:
        raise UserError(f"{gwhere}: {e}") from None

    S = None
    if stiffness is not None:
        simg = _read_png(Path(stiffness), "stiffness", expect=(H, W))
        full = 255.0 if simg.dtype == np.uint8 else 65535.0
        S = StiffnessMap(
            (simg.astype(np.float32) / np.float32(full)).astype(np.float32), source=str(stiffness)
        )

    # the heavy part: all inputs are valid from here on
    import cv2

    from ._draw import depth_to_rgb, draw_grasps
    from ._scorer import FGEScorer, StiffnessFGEScorer

    n_missing = int(np.isnan(d).sum())
    if inpaint and n_missing:
        from gentlegrasp.preprocess import inpaint_depth

        d = inpaint_depth(d)
    frame = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=d,
        intrinsics=K,
        T_world_cam=np.eye(4),
        meta={"source": str(depth)},
    )
    sc = StiffnessFGEScorer(options) if scorer == "stiffness_fge" else FGEScorer(options)
    try:
        cands = sc.score(frame, S, gripper)
    except ValueError as e:
        raise UserError(f"{scorer}: {e}") from None

    picture = out / "grasps.png"
    doc = {
        "format": "gentlegrasp.candidates/1",
        "scorer": scorer,
        "depth_file": str(depth),
        "depth_kind": depth_kind,
        "missing_pixels": n_missing,
        "inpainted": bool(inpaint and n_missing),
        "stiffness_file": None if stiffness is None else str(stiffness),
        "intrinsics": K.to_dict(),
        "options": options.model_dump(),
        "gripper": g.model_dump(),
        "picture": str(picture),
        "candidates": [c.to_dict() for c in cands],
    }
    text = json.dumps(doc, indent=1)
    ok, png = cv2.imencode(
        ".png", cv2.cvtColor(draw_grasps(depth_to_rgb(d), cands), cv2.COLOR_RGB2BGR)
    )
    if not ok:
        raise RuntimeError("could not encode grasps.png")
    try:
        out.mkdir(parents=True, exist_ok=True)
        # the picture first, the JSON (which names it) last: a failure leaves no JSON behind
        atomic_write_bytes(picture, png.tobytes())
        atomic_write_text(out / "candidates.json", text)
    except OSError as e:
        raise UserError(f"--out {out}: cannot write ({e.strerror or e})") from None
    return doc


@click.command("detect")
@click.option(
    "--depth",
    "depth",
    type=click.Path(path_type=Path),
    required=True,
    help="16-bit depth PNG in millimetres (0 = missing), or an 8-bit height map with --height-scale",
)
@click.option(
    "--scorer", type=click.Choice(["fge", "stiffness_fge"]), default="fge", show_default=True
)
@click.option(
    "--stiffness",
    type=click.Path(path_type=Path),
    default=None,
    help="grey PNG of the same size: 8-bit (value / 255) or 16-bit (value / 65535)",
)
@click.option(
    "--intrinsics",
    type=click.Path(path_type=Path),
    default=None,
    help="camera intrinsics JSON {width, height, fx, fy, cx, cy}",
)
@click.option(
    "--px-per-m",
    type=PositiveFinite(max=MAX_PX_PER_M),
    default=None,
    help="fixed image scale in pixels per metre (instead of --intrinsics), at most 1e9",
)
@click.option(
    "--config",
    type=click.Path(path_type=Path),
    default=None,
    help="YAML of scorer options (and an optional 'gripper' section)",
)
@click.option(
    "--depth-scale",
    type=PositiveFinite(),
    default=0.001,
    show_default=True,
    help="metres per unit of a 16-bit depth PNG",
)
@click.option(
    "--height-scale",
    type=PositiveFinite(),
    default=None,
    help="metres per grey level of an 8-bit height map",
)
@click.option(
    "--camera-height",
    type=PositiveFinite(),
    default=1.0,
    show_default=True,
    help="camera distance to height 0 of an 8-bit height map, metres",
)
@click.option(
    "--top-k",
    type=click.IntRange(min=1),
    default=None,
    help="number of grasps (default: the scorer's top_k)",
)
@click.option(
    "--inpaint", is_flag=True, help="fill missing depth first (paper §5 fast digital inpainting)"
)
@click.option("--out", type=_OutPath(path_type=Path), required=True, help="output folder")
def detect_command(**kwargs: Any) -> None:
    """Detect grasps in a depth image file (at most 8 MP); writes candidates.json and grasps.png
    to --out."""
    doc = run_detect(**kwargs)
    cands = doc["candidates"]
    if not cands:
        click.echo(f"no grasp found in {kwargs['depth']} (empty scene at this grasp height)")
    else:
        b = cands[0]
        click.echo(
            f"{len(cands)} grasp(s); best at row {b['row']}, col {b['col']}, angle {b['angle_deg']:.1f} deg, "
            f"opening {b['opening_m'] * 1000:.0f} mm, depth {b['depth_m']:.3f} m, score {b['score']:.4f}"
        )
    click.echo(f"wrote {Path(kwargs['out']) / 'candidates.json'} and {doc['picture']}")
