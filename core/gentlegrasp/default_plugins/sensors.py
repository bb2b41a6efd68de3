"""Default sensors: the Intel RealSense SR305 on the UR5 wrist (ideal render + seeded noise),
and ``files``, which replays recorded depth images (no simulator needed)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, model_validator

from .._validate import check_pose
from ..config import StrictModel
from ..errors import BackendFault
from ..hookspecs import hookimpl
from ..types import CameraIntrinsics, Frame, RenderOutput


def _from_backend(step: str, fn: Any, *args: Any) -> Any:
    """``fn(*args)``, a call into the backend: its exception becomes a
    :class:`~gentlegrasp.errors.BackendFault` (the backend's failure, not the sensor's)."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 - reported naming the backend's plugin
        raise BackendFault(f"backend.{step}", cause=exc) from exc


class SR305Config(StrictModel):
    """Options of the ``sr305`` sensor."""

    width: int = Field(default=640, ge=16, le=2048, description="output image width (px)")
    height: int = Field(default=480, ge=16, le=2048, description="output image height (px)")
    noise: bool = Field(default=True, description="apply the SR305 depth-noise model")
    noise_scale: float = Field(default=1.0, ge=0.0, le=10.0, description="multiplies the noise std")
    seed: int = Field(
        default=0,
        ge=0,
        le=2**32 - 1,
        description="seed of the noise (capture k uses (seed, k)); 0 to 2**32 - 1 like "
        "scene.seed (a negative one silently aliased seed + 2**32)",
    )


class SR305Sensor:
    """Intel RealSense SR305 depth camera (640x480, 69 x 54 deg, 0.2-1.5 m) with noise model.

    ``capture(backend)`` asks the backend for an ideal render at the wrist camera's pose
    (``backend.observation_pose()`` unless a pose is given), at this sensor's resolution with the
    SR305's intrinsics resized to it, then applies :func:`gentlegrasp.world.apply_depth_noise`
    (seeded: the k-th capture of a sensor uses the seed sequence ``(seed, k)``).
    """

    #: Renders through the backend: a pipeline with this sensor needs a simulator.
    needs_backend = True

    def __init__(self, config: SR305Config | None = None) -> None:
        from ..world.camera import sr305_intrinsics

        self.config = config or SR305Config()
        self.intrinsics: CameraIntrinsics = sr305_intrinsics(self.config.width, self.config.height)
        self._captures = 0

    def capture(self, backend: Any, T_world_cam: np.ndarray | None = None) -> Frame:
        """Capture a :class:`~gentlegrasp.types.Frame`: depth (noisy, m, NaN = missing),
        ``depth_ideal``, RGB, segmentation, ground-truth stiffness and ``meta``."""
        from dataclasses import replace

        from ..world.camera import SR305_RANGE_M, DepthNoiseParams, apply_depth_noise

        # what the backend does wrong is the backend's fault: a BackendFault, which the
        # core's stage calls report naming the backend's plugin, not this sensor (review 17)
        if T_world_cam is None:  # the wrist camera's pose, from the backend
            pose = _from_backend("observation_pose()", backend.observation_pose)
            try:
                T = check_pose("T", np.asarray(pose, dtype=np.float64))
            except (TypeError, ValueError) as exc:
                why = str(exc).removeprefix("T: ")
                raise BackendFault(
                    "backend.observation_pose()",
                    f"observation_pose() returned an invalid pose ({why})",
                ) from None
        else:
            T = np.asarray(T_world_cam, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"sr305: T_world_cam must be a (4, 4) pose, got shape {T.shape}")
        K = self.intrinsics
        out = _from_backend("render()", backend.render, K, T)
        if not isinstance(out, RenderOutput):
            raise BackendFault(
                "backend.render()",
                f"render() returned {type(out).__name__}, expected RenderOutput",
            )
        H, W = K.height, K.width
        for name, want in (
            ("depth", (H, W)),
            ("segmentation", (H, W)),
            ("stiffness", (H, W)),
            ("rgb", (H, W, 3)),
        ):
            arr = getattr(out, name)
            if not isinstance(arr, np.ndarray) or arr.shape != want:
                got = f"shape {arr.shape}" if isinstance(arr, np.ndarray) else type(arr).__name__
                raise BackendFault(
                    "backend.render()",
                    f"render() returned {name} of {got}, expected an array of shape {want} (the "
                    "sensor's intrinsics)",
                )
        ideal = out.depth.astype(np.float32)
        k = self._captures
        self._captures += 1
        cfg = self.config
        if cfg.noise:
            base = DepthNoiseParams()
            params = replace(
                base, sigma0=base.sigma0 * cfg.noise_scale, sigma2=base.sigma2 * cfg.noise_scale
            )
            rng = np.random.default_rng([cfg.seed & 0xFFFFFFFF, k])
            depth = apply_depth_noise(ideal, K, rng, params)
        else:
            near, far = SR305_RANGE_M
            depth = ideal.copy()
            with np.errstate(invalid="ignore"):
                depth[(depth < near) | (depth > far)] = np.nan
        seg = out.segmentation.astype(np.int32)
        meta = {
            "sensor": "sr305",
            "seed": cfg.seed,
            "capture": k,
            "noise": cfg.noise,
            "noise_scale": cfg.noise_scale,
            "range_m": list(SR305_RANGE_M),
        }
        name = getattr(backend, "name", None)
        if name:
            meta["backend"] = str(name)
        return Frame(
            rgb=np.ascontiguousarray(out.rgb, dtype=np.uint8),
            depth=depth,
            intrinsics=K,
            T_world_cam=T,
            segmentation=seg,
            stiffness_gt=np.clip(out.stiffness.astype(np.float32), 0.0, 1.0),
            depth_ideal=ideal,
            meta=meta,
        )


# ----------------------------------------------------------------------------- files
def _expand(pattern: str, *, key: str) -> list[Path]:
    """The files a ``files`` sensor option names, sorted by name: one file, a glob pattern, or
    a folder (its image files, see :data:`gentlegrasp.depthio.DEPTH_SUFFIXES`; only those with
    ``depth`` (or, for ``rgb``, ``rgb``) in their name when some have it). A name holding glob
    characters that exists as it is (``cam[1].png``) is that file, not a pattern."""
    import glob

    from ..depthio import DEPTH_SUFFIXES

    p = Path(pattern).expanduser()
    # a name with [ ] ? * is a pattern unless a file or folder of that very name exists (as
    # evaluate's input identity reads it: gentlegrasp.evaluation.input_identity)
    if any(ch in pattern for ch in "*?[") and not os.path.lexists(p):
        found = sorted(Path(f) for f in glob.glob(str(p), recursive=True) if Path(f).is_file())
        if not found:
            raise ValueError(f"{key}: the pattern {pattern!r} matches no file")
        return found
    if p.is_dir():
        suffixes = _RGB_SUFFIXES if key == "rgb" else DEPTH_SUFFIXES
        found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in suffixes)
        # a recording folder often holds colour and depth images side by side: when some names
        # say which is which, keep those
        tag = "rgb" if key == "rgb" else "depth"
        named = [f for f in found if tag in f.name.lower()]
        found = named or found
        if not found:
            raise ValueError(f"{key}: the folder {pattern!r} holds no image file")
        return found
    if not os.path.lexists(p):
        raise ValueError(
            f"{key}: {pattern!r}: file not found (expected a file, a glob or a folder)"
        )
    from ..errors import UserError
    from ..io import check_input_file

    try:  # a broken link or link loop, a device or pipe: the wording of every input reader
        check_input_file(p, what="colour image file" if key == "rgb" else "depth image file")
    except UserError as e:
        raise ValueError(f"{key}: {e}") from None
    return [p]


_RGB_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


#: Largest camera position accepted in a ``files`` sensor's ``pose`` (metres, per axis): 1e308
#: made every point inf; a site or map frame (UTM-like coordinates, a mobile manipulator's
#: map) puts the camera kilometres from its origin (review 27 D4: +-1000 m refused them).
MAX_POSE_TRANSLATION_M = 1e6


class FilesConfig(StrictModel):
    """Options of the ``files`` sensor. Relative paths are relative to the working folder."""

    depth: str = Field(
        json_schema_extra={"path": True, "glob": True},  # an input: never inside a run's --out
        description="depth image file, glob pattern (e.g. 'rec/depth_*.png') or folder; frames "
        "are replayed in file-name order",
    )
    intrinsics: str = Field(
        json_schema_extra={"path": True},
        description="camera intrinsics JSON {width, height, fx, fy, cx, cy}",
    )
    rgb: str | None = Field(
        default=None,
        json_schema_extra={"path": True, "glob": True},
        description="colour images (file, glob or folder), one per depth image",
    )
    depth_scale: float = Field(
        default=0.001,
        gt=0.0,
        le=1e3,
        allow_inf_nan=False,
        description="metres per unit of integer depth",
    )
    pose: list[list[float]] | None = Field(
        default=None,
        description="camera pose T_world_cam, a 4x4 rigid transform, translation within +-1e6 m "
        "(default: identity)",
    )

    @model_validator(mode="after")
    def _check(self) -> FilesConfig:
        from ..depthio import read_intrinsics
        from ..errors import UserError

        depth = _expand(self.depth, key="depth")
        if self.rgb is not None:
            rgb = _expand(self.rgb, key="rgb")
            if len(rgb) != len(depth):
                raise ValueError(
                    f"rgb: {len(rgb)} colour image(s) for {len(depth)} depth image(s); expected "
                    "one per depth image"
                )
        try:
            read_intrinsics(self.intrinsics, what="intrinsics")
        except UserError as e:
            raise ValueError(str(e)) from None
        if self.pose is not None:
            T = np.asarray(self.pose, dtype=np.float64)
            if T.shape != (4, 4) or not np.isfinite(T).all():
                raise ValueError(
                    f"pose: expected a 4x4 matrix of finite numbers, got shape {T.shape}"
                )
            R = T[:3, :3]
            if not (np.allclose(R.T @ R, np.eye(3), atol=1e-4) and np.allclose(T[3], [0, 0, 0, 1])):
                raise ValueError(
                    "pose: expected a rigid transform (orthonormal rotation, last row 0 0 0 1)"
                )
            t = T[:3, 3]
            if np.abs(t).max() > MAX_POSE_TRANSLATION_M:
                raise ValueError(
                    f"pose: translation {t.tolist()} m is not allowed; expected each of x, y, z "
                    f"within +-{MAX_POSE_TRANSLATION_M:g} m"
                )
        return self


class FilesSensor:
    """Replays recorded depth images (16-bit PNG mm, .npy / .npz / TIFF metres) with intrinsics.

    No simulator is needed (``capture`` ignores the backend, which may be None): the k-th call
    returns the k-th file in name order, read by :func:`gentlegrasp.depthio.read_depth`, with
    the optional matching RGB image, the intrinsics of the JSON (which must match every image's
    size) and the configured camera pose. ``Frame.meta`` names the files. Frames carry no
    segmentation or ground-truth stiffness.
    """

    #: This sensor works without a simulator backend (``backend: {type: none}``).
    needs_backend = False
    #: Its frames are recordings, not views of the backend's scene: refused with a backend.
    recorded = True

    def __init__(self, config: FilesConfig) -> None:
        from ..depthio import read_intrinsics

        self.config = config
        self.depth_files = _expand(config.depth, key="depth")
        self.rgb_files = _expand(config.rgb, key="rgb") if config.rgb is not None else None
        self.intrinsics: CameraIntrinsics = read_intrinsics(config.intrinsics, what="intrinsics")
        self.pose = (
            np.asarray(config.pose, dtype=np.float64) if config.pose is not None else np.eye(4)
        )
        self._captures = 0

    def __len__(self) -> int:
        """Number of frames (depth files)."""
        return len(self.depth_files)

    def capture(self, backend: Any = None, T_world_cam: np.ndarray | None = None) -> Frame:
        """The next recorded frame: depth (H, W) float32 m (NaN = missing), RGB (H, W, 3) uint8
        (zeros without ``rgb``), the intrinsics and ``T_world_cam`` (argument, else the config's
        ``pose``). Raises ValueError when every file has been replayed."""
        from ..depthio import read_depth, read_rgb
        from ..errors import UserError

        k = self._captures
        if k >= len(self.depth_files):
            raise ValueError(
                f"files: all {len(self.depth_files)} frame(s) of {self.config.depth!r} were replayed"
            )
        self._captures += 1
        path = self.depth_files[k]
        try:
            depth, kind = read_depth(path, what="sensor.depth", depth_scale=self.config.depth_scale)
            H, W = depth.shape
            K = self.intrinsics
            if (K.width, K.height) != (W, H):
                raise UserError(
                    f"sensor.intrinsics {self.config.intrinsics}: intrinsics are for "
                    f"{K.width}x{K.height} but {path} is {W}x{H}"
                )
            rgb_path = self.rgb_files[k] if self.rgb_files is not None else None
            rgb = (
                read_rgb(rgb_path, what="sensor.rgb", expect=(H, W))
                if rgb_path is not None
                else np.zeros((H, W, 3), np.uint8)
            )
        except UserError as e:
            raise ValueError(str(e)) from None
        T = self.pose if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"files: T_world_cam must be a (4, 4) pose, got shape {T.shape}")
        meta = {
            "sensor": "files",
            "capture": k,
            "frames": len(self.depth_files),
            "depth_file": str(path),
            "depth_kind": kind,
            "rgb_file": None if rgb_path is None else str(rgb_path),
        }
        return Frame(rgb=rgb, depth=depth, intrinsics=K, T_world_cam=T.copy(), meta=meta)


@hookimpl
def register_sensors(register) -> None:
    register(
        "sr305", SR305Sensor, config=SR305Config, description=SR305Sensor.__doc__.splitlines()[0]
    )
    register(
        "files", FilesSensor, config=FilesConfig, description=FilesSensor.__doc__.splitlines()[0]
    )
