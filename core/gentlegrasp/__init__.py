"""gentlegrasp: grasp deformable daily items without crushing them.

The public plugin API is :data:`hookimpl` plus the hooks in :mod:`gentlegrasp.hookspecs`; value
types live in :mod:`gentlegrasp.types`, the Protocols in :mod:`gentlegrasp.protocols`.
"""

from __future__ import annotations

# first: installs a one-line Ctrl-C handler while the command imports the rest (_startup.py)
from . import _startup  # noqa: F401  # isort: skip
from .errors import ConfigError, PluginError, UserError
from .hookspecs import hookimpl, hookspec
from .types import (
    CameraIntrinsics,
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    ItemPose,
    RenderOutput,
    SceneSpec,
    SceneState,
    StiffnessMap,
    grasp_pose_cam,
)

__version__ = "0.1.0"

__all__ = [
    "CameraIntrinsics",
    "ConfigError",
    "Frame",
    "GraspCandidate",
    "GraspOutcome",
    "GripperSpec",
    "ItemPose",
    "PluginError",
    "RenderOutput",
    "SceneSpec",
    "SceneState",
    "StiffnessMap",
    "UserError",
    "__version__",
    "grasp_pose_cam",
    "hookimpl",
    "hookspec",
]
