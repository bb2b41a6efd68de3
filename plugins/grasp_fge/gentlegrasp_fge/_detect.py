"""``gentlegrasp detect``: grasps from a depth image file, no simulator needed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from gentlegrasp.errors import UserError

__all__ = ["detect_command", "run_detect"]


def _read_png(path: Path, what: str):
    from gentlegrasp.io import read_png

    try:
        img = read_png(path)
    except ValueError as e:
        raise UserError(f"--{what}: {e}") from None
    if img.ndim != 2:
        raise UserError(
            f"--{what} {path}: expected a single-channel (grey) PNG, got {img.shape[2]} channels"
        )
    return img


def _load_depth(
    path: Path, *, depth_scale: float, height_scale: float | None, camera_height: float
):
    import numpy as np

    img = _read_png(path, "depth")
    if img.dtype == np.uint16:
        if height_scale is not None:
            raise UserError(
                f"--depth {path}: a 16-bit PNG is a depth image in --depth-scale units; drop --height-scale"
            )
        depth = img.astype(np.float32) * np.float32(depth_scale)
        depth[img == 0] = np.nan
        kind = f"16-bit depth x {depth_scale} m, 0 = missing"
    elif img.dtype == np.uint8:
        if height_scale is None:
            raise UserError(
                f"--depth {path}: an 8-bit PNG is read as a height map and needs --height-scale "
                "(metres per grey level); for depth use a 16-bit PNG in millimetres"
            )
        depth = (
            np.float32(camera_height) - img.astype(np.float32) * np.float32(height_scale)
        ).astype(np.float32)
        if (depth <= 0).any():
            raise UserError(
                f"--depth {path}: heights up to {img.max() * height_scale:.4g} m reach the camera at "
                f"--camera-height {camera_height} m; raise --camera-height"
            )
        kind = f"8-bit height map x {height_scale} m, camera {camera_height} m above level 0"
    else:
        raise UserError(f"--depth {path}: expected an 8- or 16-bit PNG, got dtype {img.dtype}")
    if not np.isfinite(depth).any():
        raise UserError(f"--depth {path}: no valid pixel (every pixel is 0 = missing)")
    return depth, kind


def _load_intrinsics(path: Path | None, px_per_m: float | None, shape, depth):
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
        try:
            data = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise UserError(f"--intrinsics {path}: file not found") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise UserError(f"--intrinsics {path}: not valid JSON ({e})") from None
        if not isinstance(data, dict):
            raise UserError(
                f"--intrinsics {path}: expected a JSON object {{width,height,fx,fy,cx,cy}}"
            )
        try:
            K = CameraIntrinsics.from_dict(data)
        except (ValueError, TypeError) as e:
            raise UserError(f"--intrinsics {path}: {e}") from None
        if (K.height, K.width) != (H, W):
            raise UserError(
                f"--intrinsics {path}: intrinsics are for {K.width}x{K.height} but the depth image is {W}x{H}"
            )
        return K
    z = float(np.nanmedian(depth))
    return CameraIntrinsics(W, H, px_per_m * z, px_per_m * z, (W - 1) / 2.0, (H - 1) / 2.0)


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

    Returns the JSON document written. Raises :class:`UserError` for bad input.
    """
    import numpy as np

    from gentlegrasp.config import GripperConfig, validate_model
    from gentlegrasp.io import atomic_write_text, write_png
    from gentlegrasp.types import Frame, GripperSpec, StiffnessMap

    from ._draw import depth_to_rgb, draw_grasps
    from ._options import FGEOptions, StiffnessFGEOptions
    from ._scorer import FGEScorer, StiffnessFGEScorer

    d, depth_kind = _load_depth(
        Path(depth), depth_scale=depth_scale, height_scale=height_scale, camera_height=camera_height
    )
    H, W = d.shape
    K = _load_intrinsics(intrinsics, px_per_m, (H, W), d)
    n_missing = int(np.isnan(d).sum())
    if inpaint and n_missing:
        from gentlegrasp.preprocess import inpaint_depth

        d = inpaint_depth(d)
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
        simg = _read_png(Path(stiffness), "stiffness")
        if simg.shape != (H, W):
            raise UserError(
                f"--stiffness {stiffness}: shape {simg.shape[1]}x{simg.shape[0]} differs from the depth image {W}x{H}"
            )
        full = 255.0 if simg.dtype == np.uint8 else 65535.0
        S = StiffnessMap(
            (simg.astype(np.float32) / np.float32(full)).astype(np.float32), source=str(stiffness)
        )
    elif scorer == "stiffness_fge":
        raise UserError(
            "--scorer stiffness_fge needs --stiffness FILE (8-bit PNG, stiffness = value / 255)"
        )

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

    out = Path(out)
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
    atomic_write_text(out / "candidates.json", json.dumps(doc, indent=1))
    write_png(picture, draw_grasps(depth_to_rgb(d), cands))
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
    help="stiffness PNG of the same size, 8-bit (value / 255)",
)
@click.option(
    "--intrinsics",
    type=click.Path(path_type=Path),
    default=None,
    help="camera intrinsics JSON {width, height, fx, fy, cx, cy}",
)
@click.option(
    "--px-per-m",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="fixed image scale in pixels per metre (instead of --intrinsics)",
)
@click.option(
    "--config",
    type=click.Path(path_type=Path),
    default=None,
    help="YAML of scorer options (and an optional 'gripper' section)",
)
@click.option(
    "--depth-scale",
    type=click.FloatRange(min=0, min_open=True),
    default=0.001,
    show_default=True,
    help="metres per unit of a 16-bit depth PNG",
)
@click.option(
    "--height-scale",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="metres per grey level of an 8-bit height map",
)
@click.option(
    "--camera-height",
    type=click.FloatRange(min=0, min_open=True),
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
@click.option("--out", type=click.Path(path_type=Path), required=True, help="output folder")
def detect_command(**kwargs: Any) -> None:
    """Detect grasps in a depth image file; writes candidates.json and grasps.png to --out."""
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
