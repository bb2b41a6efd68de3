"""Options of the ``mujoco`` backend (no MuJoCo import here: keeps ``--help`` fast)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from gentlegrasp.config import StrictModel


class MuJoCoConfig(StrictModel):
    """Options of the ``mujoco`` backend.

    Step counts are in physics steps of ``timestep`` seconds (the defaults cover the same
    simulated time as the PyBullet backend's: 3 s to settle, 3 s to close).
    """

    timestep: float = Field(default=0.002, gt=0.0, le=0.005, description="physics step (s)")
    solver_iterations: int = Field(
        default=50, ge=5, le=1000, description="MuJoCo constraint solver iterations per step"
    )
    settle_steps: int = Field(
        default=1500, ge=0, le=50000, description="most steps to let dropped items come to rest"
    )
    settle_timestep: float | None = Field(
        default=None,
        gt=0.0,
        le=0.005,
        description="physics step (s) while dropped items settle; None = timestep. A larger "
        "one (0.004) settles in about half the CPU time but the items come to rest elsewhere: "
        "another dataset (docs/mujoco.md, 'Data generation speed')",
    )
    settle_velocity: float = Field(
        default=0.01, gt=0.0, description="items count as settled below this speed (m/s)"
    )
    settle_check_interval: float = Field(
        default=0.1,
        gt=0.0,
        le=1.0,
        description="simulated time (s) between two rest checks while items settle (from "
        "0.2 s on); a shorter one (0.02) stops sooner after the items come to rest but gives "
        "another dataset (docs/mujoco.md, 'Data generation speed')",
    )
    settle_rest_checks: int = Field(
        default=1,
        ge=1,
        le=100,
        description="rest checks in a row the items must pass to count as settled (2 with a "
        "short settle_check_interval: an item that only slowed down for a moment does not end "
        "the settling)",
    )
    reuse_model: bool = Field(
        default=False,
        description="one compiled model per mode and split holding every item of the split; "
        "a scene moves its items in and parks the others (no new MjModel per scene): another "
        "dataset (docs/mujoco.md, 'Data generation speed')",
    )
    settle_sleep: bool = Field(
        default=False,
        description="with reuse_model: while dropped items settle, the parked robot and the "
        "items that came to rest may sleep (MuJoCo's sleeping islands: skipped until touched); "
        "all are woken after. About 20 % fewer CPU ms per settle, but the solver sees other "
        "constraint sets and resting velocities are zeroed, so the items come to rest "
        "elsewhere: another dataset (docs/mujoco.md, 'Data generation speed')",
    )
    render_robot: bool = Field(
        default=True,
        description="draw the robot in rendered images; False leaves it out (the wrist "
        "camera at the observation pose does not see it: the dataset's fast profile)",
    )
    observation_height: float = Field(
        default=0.5, gt=0.2, lt=1.5, description="camera height above the table (m), SR305 range"
    )
    noslip_iterations: int = Field(
        default=10,
        ge=0,
        le=1000,
        description="MuJoCo noslip iterations while grasping (hard friction: no creep of a "
        "held item; 0 = off)",
    )
    close_steps: int = Field(default=1500, ge=10, le=50000, description="most steps for closing")
    lift_height: float = Field(default=0.15, ge=0.0, le=0.4, description="lift after closing (m)")
    render: Literal["offscreen"] = Field(
        default="offscreen",
        description="MuJoCo's offscreen OpenGL renderer (headless; the only mode so far)",
    )
    gl: Literal["auto", "egl", "osmesa", "glfw"] = Field(
        default="auto",
        description="OpenGL platform: 'auto' = $MUJOCO_GL, else 'egl' (headless); "
        "'osmesa' = software; 'glfw' needs a display",
    )
    cache_dir: str | None = Field(default=None, description="folder for generated model files")

    @model_validator(mode="after")
    def _robot_sleep_needs_reuse(self) -> MuJoCoConfig:
        if self.settle_sleep and not self.reuse_model:
            raise ValueError(
                "settle_sleep: true needs reuse_model: true (sleeping is enabled in the "
                "reused model only)"
            )
        return self
