"""What each plugin family must provide. The pipeline talks to these Protocols only."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import StageError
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

__all__ = [
    "Backend",
    "GraspScorer",
    "Sensor",
    "StiffnessEstimator",
    "known_missing",
    "missing_members",
    "protocol_members",
    "unsatisfied",
]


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


def protocol_members(proto: type) -> list[str]:
    """The public members a Protocol asks for, in declaration order: its methods and its
    annotation-only attributes (``Sensor.intrinsics``), which ``dir(proto)`` does not show."""
    names: dict[str, None] = {}
    for klass in reversed(proto.__mro__):
        if klass is object or not getattr(klass, "_is_protocol", False) or klass is Protocol:
            continue
        for n in (*klass.__dict__.get("__annotations__", {}), *klass.__dict__):
            if not n.startswith("_"):
                names[n] = None
    return list(names)


def missing_members(proto: type, obj: object) -> list[str]:
    """The members of ``proto`` (see :func:`protocol_members`) that ``obj`` lacks."""
    return [m for m in protocol_members(proto) if not hasattr(obj, m)]


def known_missing(proto: type, factory: object) -> list[str]:
    """The members of ``proto`` that what ``factory`` builds lacks, as far as that is certain
    without calling it: only for a class whose instances cannot gain attributes (no
    ``__init__``, ``__new__``, ``__getattr__`` or metaclass of its own), so that every
    instance attribute is a class attribute; else ``[]`` (``__init__`` may set them)."""
    if not isinstance(factory, type) or type(factory) is not type:
        return []
    if (
        factory.__init__ is not object.__init__  # type: ignore[misc]
        or factory.__new__ is not object.__new__
        or factory.__getattribute__ is not object.__getattribute__
        or hasattr(factory, "__getattr__")
    ):
        return []
    return missing_members(proto, factory)


def unsatisfied(who: str, what: str, proto: type, missing: Sequence[str]) -> StageError:
    """The error for a stage whose object does not satisfy ``proto``: ``who`` is
    ``"section 'name' (plugin P (DIST VERSION))"``, ``what`` says what was built (``"the factory
    built Synthetic"``); a bug in the plugin, exit status 1 (``run`` and ``validate`` alike)."""
    return StageError(
        f"{who}: {what}, which does not satisfy {proto.__name__} "
        f"(missing: {', '.join(missing) or '?'}; see docs/plugins.md, Hooks)",
        exit_code=1,
    )
