"""Options of the ``pybullet`` backend (no PyBullet import here: keeps ``--help`` fast)."""

from __future__ import annotations

import os
import re
import sys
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
        problem = display_problem() if self.gui else None
        if problem:  # PyBullet's X11 connect ends the process without a word (review 27 D2)
            raise ValueError(f"gui: true needs a display, and {problem}; use gui: false here")
        return self


def display_problem() -> str | None:
    """Why PyBullet's GUI could not open here (Linux: no ``DISPLAY`` / ``WAYLAND_DISPLAY``, or
    a local ``DISPLAY`` such as ``:99`` whose X server socket ``/tmp/.X11-unix/X99`` does not
    exist; review 28 D4), else None. A remote display (``host:0``) is taken as given. Checked
    with the options, so that ``validate`` and ``run`` refuse it alike (review 28 D5)."""
    if not sys.platform.startswith("linux"):
        return None
    display, wayland = os.environ.get("DISPLAY"), os.environ.get("WAYLAND_DISPLAY")
    if not display and not wayland:
        return "neither DISPLAY nor WAYLAND_DISPLAY is set"
    local = re.fullmatch(r"(?:unix)?:(\d+)(?:\.\d+)?", display or "")
    if local and not os.path.exists(f"/tmp/.X11-unix/X{local.group(1)}"):
        return f"DISPLAY {display} names no running X server (/tmp/.X11-unix/X{local.group(1)} is missing)"
    return None
