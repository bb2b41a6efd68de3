"""What each plugin family must provide. The pipeline talks to these Protocols only."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .types import (
    CameraIntrinsics,
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    RenderOutput,
    SceneSpec,
    SceneState,
    StiffnessMap,
)

__all__ = ["Backend", "GraspScorer", "Sensor", "StiffnessEstimator"]


@runtime_checkable
class Backend(Protocol):
    """A world with a UR5 + 2F-140 + wrist SR305 and items (a simulator or a real cell)."""

    def reset(self, scene: SceneSpec | SceneState) -> SceneState:
        """Build the scene (drop and settle items, or load saved poses) and return its state."""
        ...

    def observation_pose(self) -> np.ndarray:
        """Move the arm to its observation pose; return the wrist camera pose T_world_cam (4x4)."""
        ...

    def render(self, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray) -> RenderOutput:
        """Render an ideal RGB, depth (m), segmentation and ground-truth stiffness image."""
        ...

    def execute(self, grasp: GraspCandidate, *, force: float) -> GraspOutcome:
        """Approach ``grasp.pose_world``, close at a constant ``force`` (N), lift, report."""
        ...

    def close(self) -> None:
        """Free the simulator or robot connection."""
        ...


@runtime_checkable
class Sensor(Protocol):
    """A depth camera: captures a Frame from a backend at the backend's observation pose."""

    intrinsics: CameraIntrinsics

    def capture(self, backend: Backend, T_world_cam: np.ndarray | None = None) -> Frame:
        """Capture a frame; ``T_world_cam`` defaults to ``backend.observation_pose()``."""
        ...


@runtime_checkable
class StiffnessEstimator(Protocol):
    """Estimates a per-pixel stiffness map in [0, 1] from a frame."""

    def estimate(self, frame: Frame) -> StiffnessMap: ...


@runtime_checkable
class GraspScorer(Protocol):
    """Ranks 4-DoF grasp candidates, best first."""

    def score(
        self, frame: Frame, stiffness: StiffnessMap | None, gripper: GripperSpec
    ) -> list[GraspCandidate]: ...
