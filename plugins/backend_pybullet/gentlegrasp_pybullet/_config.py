"""Options of the ``pybullet`` backend (no PyBullet import here: keeps ``--help`` fast)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from gentlegrasp.config import StrictModel


class PyBulletConfig(StrictModel):
    """Options of the ``pybullet`` backend."""

    gui: bool = Field(default=False, description="open the PyBullet GUI (needs a display)")
    renderer: Literal["tiny", "opengl"] = Field(
        default="tiny", description="TinyRenderer (CPU, headless) or the OpenGL renderer (GUI only)"
    )
    time_step: float = Field(default=1.0 / 240.0, gt=0.0, le=0.01, description="physics step (s)")
    solver_iterations: int = Field(default=100, ge=10, le=1000)
    settle_steps: int = Field(
        default=720, ge=0, le=20000, description="most steps to let dropped items come to rest"
    )
    settle_velocity: float = Field(
        default=0.01, gt=0.0, description="items count as settled below this speed (m/s)"
    )
    observation_height: float = Field(
        default=0.5, gt=0.2, lt=1.5, description="camera height above the table (m), SR305 range"
    )
    close_steps: int = Field(default=720, ge=10, le=20000, description="most steps for closing")
    lift_height: float = Field(default=0.15, ge=0.0, le=0.4, description="lift after closing (m)")
    cache_dir: str | None = Field(default=None, description="folder for generated model files")

    @model_validator(mode="after")
    def _check_renderer(self) -> PyBulletConfig:
        # here, not in the backend, so that `validate` (which does not build a backend that
        # declares its gripper, review 27 D2) refuses it too
        if self.renderer == "opengl" and not self.gui:
            raise ValueError(
                "renderer: 'opengl' needs gui: true (headless runs use renderer 'tiny')"
            )
        return self
