"""Default sensor: the Intel RealSense SR305 on the UR5 wrist (ideal render + seeded noise)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..hookspecs import hookimpl
from ..types import CameraIntrinsics, Frame, RenderOutput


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

        if T_world_cam is None:
            T_world_cam = backend.observation_pose()
        T = np.asarray(T_world_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"sr305: T_world_cam must be a (4, 4) pose, got shape {T.shape}")
        K = self.intrinsics
        out = backend.render(K, T)
        if not isinstance(out, RenderOutput):
            raise TypeError(
                f"sr305: backend.render returned {type(out).__name__}, expected RenderOutput"
            )
        H, W = K.height, K.width
        for name in ("depth", "segmentation", "stiffness"):
            arr = getattr(out, name)
            if arr.shape != (H, W):
                raise ValueError(
                    f"sr305: backend render {name} has shape {arr.shape}, expected {(H, W)}"
                )
        if out.rgb.shape != (H, W, 3):
            raise ValueError(
                f"sr305: backend render rgb has shape {out.rgb.shape}, expected {(H, W, 3)}"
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


@hookimpl
def register_sensors(register) -> None:
    register(
        "sr305", SR305Sensor, config=SR305Config, description=SR305Sensor.__doc__.splitlines()[0]
    )
