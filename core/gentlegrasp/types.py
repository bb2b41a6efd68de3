"""Value objects that travel between pipeline stages.

Every array documents its shape, dtype and units; constructors validate and raise ``ValueError``
naming the field, what was expected and what arrived. Poses are 4x4 float64 homogeneous
transforms ``T_a_b`` that map points in frame ``b`` to frame ``a``. Camera frames follow the
OpenCV convention: x right, y down, z forward (depth = z in metres).
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import (
    check_array,
    check_pose,
    check_positive,
    check_range,
    finite_float,
    json_kind,
    json_text,
    number_text,
    poses_ok,
)

__all__ = [
    "CameraIntrinsics",
    "Frame",
    "GraspCandidate",
    "GraspOutcome",
    "GripperSpec",
    "ItemPose",
    "CLOSED_M",
    "CLOSURE_FACTOR",
    "CLOSURE_SLACK_M",
    "OUTCOME_REASONS",
    "RenderOutput",
    "SLIP_ROTATION_RAD",
    "SLIP_TRANSLATION_M",
    "SceneSpec",
    "SceneState",
    "StiffnessMap",
    "grasp_candidates",
    "grasp_pose_cam",
    "grasp_poses_cam",
    "unexplained_closure",
]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a ``width`` x ``height`` image (pixels); principal point (cx, cy)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name, v in _checked_intrinsics(self.__dict__, number_text).items():
            object.__setattr__(self, name, v)

    @classmethod
    def from_fov(
        cls, width: int, height: int, hfov_deg: float, vfov_deg: float
    ) -> CameraIntrinsics:
        """Intrinsics from horizontal/vertical field of view in degrees, centred principal point."""
        fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        fy = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
        return cls(width, height, fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 float64 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view in degrees."""
        return (
            math.degrees(2 * math.atan(self.width / (2 * self.fx))),
            math.degrees(2 * math.atan(self.height / (2 * self.fy))),
        )

    def resized(self, width: int, height: int) -> CameraIntrinsics:
        """Intrinsics of the same camera after resizing the image to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )

    def to_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraIntrinsics:
        """The intrinsics of a ``to_dict()`` mapping (a meta.json's or candidates.json's
        ``intrinsics``), as strict as the constructor: the values are passed as they are (no
        ``int()`` / ``float()`` that truncated 64.9 or took "250": review 41 D6), and every
        ``ValueError`` names the key. Other keys are ignored."""
        keys = _INTRINSICS_KEYS
        if not isinstance(d, Mapping):
            raise ValueError(
                f"CameraIntrinsics: expected a mapping of {', '.join(keys)}, got {json_kind(d)}"
            )
        missing = [k for k in keys if k not in d]
        if missing:
            raise ValueError(f"CameraIntrinsics: missing key {missing[0]!r}")
        # the values shown as the JSON file holds them (true, "64", null: review 42 D8)
        return cls(**_checked_intrinsics({k: d[k] for k in keys}, json_text))


_INTRINSICS_KEYS = ("width", "height", "fx", "fy", "cx", "cy")


def _checked_intrinsics(d: Mapping[str, Any], show: Any) -> dict[str, Any]:
    """The six intrinsics of ``d`` as stored (width / height Python ints, the rest floats), or
    a ``ValueError`` naming the first bad one, its value written by ``show`` (Python's repr
    for the constructor, JSON for :meth:`CameraIntrinsics.from_dict`)."""
    out: dict[str, Any] = {}
    for name in ("width", "height"):
        v = d[name]
        # an int (NumPy's too), not a bool; not a float, even 64.0, as check_intrinsics
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v <= 0:
            raise ValueError(
                f"CameraIntrinsics.{name}: expected a positive whole number of pixels "
                f"(an int), got {show(v)}"
            )
        # stored as a Python int, as fx is stored as a float, so that a NumPy int never
        # reaches json.dumps through to_dict() (review 42 D6)
        out[name] = int(v)
    # any real number float() takes (a 0-d array from np.load, Decimal, Fraction: review 39
    # D3), stored as a float; not a bool, str, NaN, inf or an int beyond float range
    for name in ("fx", "fy"):
        out[name] = check_positive(f"CameraIntrinsics.{name}", d[name], show)
    for name in ("cx", "cy"):
        f = finite_float(d[name])
        if f is None:
            raise ValueError(
                f"CameraIntrinsics.{name}: expected a finite number, got {show(d[name])}"
            )
        out[name] = f
    return out


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera observation.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32 depth along the optical axis in metres; NaN marks missing pixels.
        intrinsics: camera intrinsics with ``width == W`` and ``height == H``.
        T_world_cam: (4, 4) float64 camera pose in the world frame.
        segmentation: optional (H, W) int32 item labels; 0 = background (table, bin, robot),
            ``i + 1`` = the i-th item of the scene.
        stiffness_gt: optional (H, W) float32 ground-truth stiffness in [0, 1] of the surface
            point seen (0 on background), carried from simulation for oracles and metrics.
        depth_ideal: optional (H, W) float32 noise-free depth in metres (simulation only).
        meta: a dict of free-form JSON-serialisable metadata (backend, seed, item names, ...).
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray
    segmentation: np.ndarray | None = None
    stiffness_gt: np.ndarray | None = None
    depth_ideal: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        H, W = self.intrinsics.height, self.intrinsics.width
        check_array("Frame.rgb", self.rgb, shape=(H, W, 3), dtype=np.uint8)
        check_array("Frame.depth", self.depth, shape=(H, W), dtype=np.float32)
        # the smallest and largest non-NaN depth (NaN when all are NaN), two passes without a
        # copy of the finite pixels; an infinite pixel makes one of them infinite
        d = self.depth
        lo = np.fmin.reduce(d, axis=None) if d.size else np.float32(np.nan)
        hi = np.fmax.reduce(d, axis=None) if d.size else np.float32(np.nan)
        if np.isinf(lo) or np.isinf(hi):
            raise ValueError("Frame.depth: contains inf; mark missing pixels with NaN")
        if lo < 0:
            raise ValueError(f"Frame.depth: depth must be >= 0 m, got minimum {lo:.4g}")
        check_pose("Frame.T_world_cam", self.T_world_cam)
        if self.segmentation is not None:
            check_array("Frame.segmentation", self.segmentation, shape=(H, W), dtype=np.int32)
        if self.stiffness_gt is not None:
            check_array("Frame.stiffness_gt", self.stiffness_gt, shape=(H, W), dtype=np.float32)
            check_range("Frame.stiffness_gt", self.stiffness_gt, 0.0, 1.0)
        if self.depth_ideal is not None:
            check_array("Frame.depth_ideal", self.depth_ideal, shape=(H, W), dtype=np.float32)
        if not isinstance(self.meta, dict):
            raise ValueError(f"Frame.meta: expected a dict, got {type(self.meta).__name__}")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return (self.intrinsics.height, self.intrinsics.width)

    def replace(self, **changes: Any) -> Frame:
        """A copy with some fields replaced (validated again)."""
        values = {k: getattr(self, k) for k in self.__dataclass_fields__}
        values.update(changes)
        return Frame(**values)

    def read_only(self) -> Frame:
        """This frame with read-only views of its arrays (:func:`read_only_view`): the same
        data, not copied nor validated again. What the core hands a stage, so that a write into
        ``depth`` / ``rgb`` / ``segmentation`` ... raises instead of changing the core's frame."""
        return _with_read_only_arrays(self)


@dataclass(frozen=True, eq=False)
class StiffnessMap:
    """Per-pixel stiffness score.

    Attributes:
        values: (H, W) float32 in [0, 1]; larger = harder to deform. NaN is not allowed.
        source: name of the estimator that produced it.
    """

    values: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        v = check_array("StiffnessMap.values", self.values, shape=(None, None), dtype=np.float32)
        if v.size:  # min / max propagate NaN and show an inf: two passes, no temporaries
            lo, hi = v.min(), v.max()
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ValueError("StiffnessMap.values: contains NaN or inf")
            if lo < 0.0 or hi > 1.0:  # its message (the values are finite here)
                check_range("StiffnessMap.values", v, 0.0, 1.0)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.values.shape)  # type: ignore[return-value]

    def read_only(self) -> StiffnessMap:
        """This map with a read-only view of ``values`` (as :meth:`Frame.read_only`)."""
        return _with_read_only_arrays(self)


def read_only_view(a: Any) -> Any:
    """A writable ndarray ``a`` as a read-only view of the same data (``a.view()``, no copy);
    anything else unchanged. A stage can still call ``setflags(write=True)`` on the view: the
    trusted-plugin limit (docs/plugins.md)."""
    if isinstance(a, np.ndarray) and a.flags.writeable:
        a = a.view()
        a.setflags(write=False)
    return a


def _with_read_only_arrays(obj: Any) -> Any:
    """A shallow copy of the frozen dataclass ``obj`` whose ndarray fields are
    :func:`read_only_view`s (``__post_init__`` is not run again: nothing changed)."""
    new = copy.copy(obj)
    for k in obj.__dataclass_fields__:
        object.__setattr__(new, k, read_only_view(getattr(obj, k)))
    return new


@dataclass(frozen=True)
class GripperSpec:
    """A parallel two-finger gripper, in metres and newtons.

    Defaults are the Robotiq 2F-140: 0-140 mm stroke, 10-125 N grip force; the fingertip pads are
    modelled as boxes ``finger_width`` wide (across the closing direction) and
    ``finger_thickness`` thick (along it). ``grasp_depth`` is how far the pads reach below the
    level they descend to when the fingers close.
    """

    max_opening: float = 0.140
    min_opening: float = 0.0
    finger_width: float = 0.027
    finger_thickness: float = 0.010
    finger_length: float = 0.065
    grasp_depth: float = 0.020
    force_min: float = 10.0
    force_max: float = 125.0

    def __post_init__(self) -> None:
        for name in (
            "max_opening",
            "finger_width",
            "finger_thickness",
            "finger_length",
            "grasp_depth",
        ):
            check_positive(f"GripperSpec.{name}", float(getattr(self, name)))
        if not 0 <= self.min_opening < self.max_opening:
            raise ValueError(
                f"GripperSpec.min_opening: expected 0 <= min_opening < max_opening ({self.max_opening}), got {self.min_opening}"
            )
        if not 0 < self.force_min <= self.force_max:
            raise ValueError(
                f"GripperSpec.force_min/force_max: expected 0 < min <= max, got {self.force_min}, {self.force_max}"
            )

    def check_force(self, force: float) -> float:
        if not self.force_min <= force <= self.force_max:
            raise ValueError(
                f"grip force: expected {self.force_min}-{self.force_max} N for this gripper, got {force}"
            )
        return float(force)


def _whole_index(v: Any) -> bool:
    """Whether ``v`` may stand as a pixel index: not a finite float with a fraction (NaN and
    other types are left to the later checks)."""
    return not (
        isinstance(v, float | np.floating) and math.isfinite(v) and not float(v).is_integer()
    )


@dataclass(frozen=True, eq=False)
class GraspCandidate:
    """A 4-DoF top-down grasp found in an image.

    Attributes:
        row, col: pixel of the grasp centre (image row, column).
        angle: rotation of the closing direction in the image plane, radians in [0, pi), measured
            from the image +x (column) axis towards +y (row).
        opening: finger opening before closing, metres.
        depth: camera depth of the fingertip level, metres.
        score: the scorer's value (larger is better).
        pose_cam: (4, 4) float64 gripper pose in the camera frame (z = approach direction,
            x = closing direction), or None when the frame had no intrinsics.
        pose_world: (4, 4) float64 gripper pose in the world frame; required of a scorer's
            candidates wherever a backend may execute them (``evaluate grasps``, ``demo``, a
            ``run`` that executes; :func:`grasp_pose_cam` builds it), optional in a
            perception-only ``run`` and in ``detect``.
        info: extra scorer-specific numbers: a dict of JSON values (finite numbers, strings,
            booleans, None, lists, dicts; NumPy arrays and scalars are written as lists and
            numbers), checked after ``score()`` returns (:func:`json_problem`).
    """

    row: int
    col: int
    angle: float
    opening: float
    depth: float
    score: float
    pose_cam: np.ndarray | None = None
    pose_world: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("row", "col"):  # pixel indices: 56.7 was kept as 56 in result.json
            v = getattr(self, name)
            if not _whole_index(v):
                raise ValueError(
                    f"GraspCandidate.{name}: expected a whole pixel index, got {v!r} (round it)"
                )
        if not math.isfinite(self.score):
            raise ValueError(f"GraspCandidate.score: expected a finite number, got {self.score}")
        if not 0 <= self.angle < math.pi + 1e-9:
            raise ValueError(f"GraspCandidate.angle: expected [0, pi) radians, got {self.angle}")
        check_positive("GraspCandidate.opening", float(self.opening))
        if self.pose_cam is not None:
            check_pose("GraspCandidate.pose_cam", self.pose_cam)
        if self.pose_world is not None:
            check_pose("GraspCandidate.pose_world", self.pose_world)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "row": int(self.row),
            "col": int(self.col),
            "angle_rad": float(self.angle),
            "angle_deg": math.degrees(self.angle),
            "opening_m": float(self.opening),
            "depth_m": float(self.depth),
            "score": float(self.score),
        }
        if self.pose_cam is not None:
            d["pose_cam"] = self.pose_cam.tolist()
        if self.pose_world is not None:
            d["pose_world"] = self.pose_world.tolist()
        d["info"] = _jsonable(self.info)
        return d


def grasp_pose_cam(x: float, y: float, angle: float, depth: float, frame: Frame) -> np.ndarray:
    """4x4 gripper pose in the camera frame for a top-down grasp at image position (x=col, y=row).

    Origin: the back-projection of (x, y) at ``depth`` (the fingertip level, camera depth in
    metres) with the frame's intrinsics; z = the camera's optical axis (approach), x = the
    closing direction ``(cos angle, sin angle, 0)``, y = z cross x. A scorer's candidate gets
    ``pose_cam=T`` and ``pose_world=frame.T_world_cam @ T`` (the pose a backend executes).
    """
    K = frame.intrinsics
    T = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    T[:3, 0] = (c, s, 0.0)
    T[:3, 1] = (-s, c, 0.0)
    T[:3, 2] = (0.0, 0.0, 1.0)
    T[:3, 3] = ((x - K.cx) / K.fx * depth, (y - K.cy) / K.fy * depth, depth)
    return T


def grasp_poses_cam(
    xs: np.ndarray, ys: np.ndarray, angles: Sequence[float], depths: np.ndarray, frame: Frame
) -> np.ndarray:
    """(n, 4, 4) float64: :func:`grasp_pose_cam` of n grasps at once, bit for bit the same as
    stacking its results (the same float64 operations per element; cos / sin by ``math`` as
    there). ``xs``, ``ys``, ``depths``: (n,) float64; ``angles``: n floats."""
    K = frame.intrinsics
    c = np.array([math.cos(a) for a in angles], dtype=np.float64)
    s = np.array([math.sin(a) for a in angles], dtype=np.float64)
    T = np.zeros((len(c), 4, 4))
    T[:, 0, 0] = c
    T[:, 1, 0] = s
    T[:, 0, 1] = -s
    T[:, 1, 1] = c
    T[:, 2, 2] = 1.0
    T[:, 3, 3] = 1.0
    T[:, 0, 3] = (xs - K.cx) / K.fx * depths
    T[:, 1, 3] = (ys - K.cy) / K.fy * depths
    T[:, 2, 3] = depths
    return T


def grasp_candidates(
    rows: Sequence[int],
    cols: Sequence[int],
    angles: Sequence[float],
    openings: Sequence[float],
    depths: Sequence[float],
    scores: Sequence[float],
    poses_cam: np.ndarray | None,
    poses_world: np.ndarray | None,
    infos: Sequence[dict[str, Any]],
) -> list[GraspCandidate]:
    """n :class:`GraspCandidate` at once (a scorer's candidates of one frame): the same objects
    as ``GraspCandidate(rows[i], cols[i], ..., pose_cam=poses_cam[i], ...)``, with the checks
    of its ``__post_init__`` done on all of them together (the poses as one (n, 4, 4) float64
    stack each, or None). When any check fails the candidates are built one by one, so the
    error is the one the constructor raises for the first bad candidate."""
    n = len(rows)
    ok = (
        all(_whole_index(v) for v in rows)
        and all(_whole_index(v) for v in cols)
        and all(math.isfinite(v) for v in scores)
        and all(0 <= a < math.pi + 1e-9 for a in angles)
        and all(math.isfinite(float(v)) and float(v) > 0 for v in openings)
        and (poses_cam is None or poses_ok(poses_cam, n))
        and (poses_world is None or poses_ok(poses_world, n))
    )
    if not ok:
        return [
            GraspCandidate(
                rows[i],
                cols[i],
                angles[i],
                openings[i],
                depths[i],
                scores[i],
                None if poses_cam is None else poses_cam[i],
                None if poses_world is None else poses_world[i],
                infos[i],
            )
            for i in range(n)
        ]
    out = []
    new = object.__new__
    for i in range(n):
        c = new(GraspCandidate)
        c.__dict__.update(
            row=rows[i],
            col=cols[i],
            angle=angles[i],
            opening=openings[i],
            depth=depths[i],
            score=scores[i],
            pose_cam=None if poses_cam is None else poses_cam[i],
            pose_world=None if poses_world is None else poses_world[i],
            info=infos[i],
        )
        out.append(c)
    return out


#: Why a grasp ended the way it did (:attr:`GraspOutcome.reason`).
OUTCOME_REASONS = ("ok", "unreachable", "no_contact", "slipped", "dropped", "sim_unstable")

#: Slip thresholds: an item that moved more than this relative to the pads (translation in
#: metres, rotation in radians), between first contact and rest or during the lift, slipped.
SLIP_TRANSLATION_M = 0.003
SLIP_ROTATION_RAD = 0.10
#: A closure the compliance cannot explain: more than ``CLOSURE_FACTOR * predicted +
#: CLOSURE_SLACK_M``. In simulation the pads' contact compliance is the only way an item gives,
#: so such a closure means the pads slid over or past the surface (e.g. off a cap's rim, to
#: l_g = 0) even where the item itself barely moved: it is slip while closing, not deformation.
#: Clean grasps close by 0.99-1.03 x the prediction (tests/test_patch_compliance.py).
CLOSURE_FACTOR = 1.5
CLOSURE_SLACK_M = 0.001
#: Pads this close together at rest (m) hold nothing between them: the item left the grasp.
CLOSED_M = 0.001


def unexplained_closure(l_c: float | None, l_g: float | None, predicted: float | None) -> bool:
    """The pads closed by more than the compliance explains: from two-pad contact at ``l_c``
    (m) to ``l_g`` by more than :data:`CLOSURE_FACTOR` x the ``predicted`` closure +
    :data:`CLOSURE_SLACK_M`, or completely (l_g below :data:`CLOSED_M`: nothing is left
    between them); False without contact (``l_c`` None or 0) or, for the first rule, without a
    prediction."""
    if l_c is None or l_g is None or not l_c > 0:
        return False
    if l_g < CLOSED_M:
        return True
    if predicted is None:
        return False
    return l_c - l_g > CLOSURE_FACTOR * predicted + CLOSURE_SLACK_M


@dataclass(frozen=True)
class GraspOutcome:
    """What happened when a grasp was executed.

    The deformation rate (eq 15) is defined only for a grasp in which both pads touched the
    item, the item did not slip relative to the pads while they closed (first contact to rest,
    the interval over which l_c and l_g are measured), and the simulation stayed stable: a
    closure that comes from the pads sliding onto a narrower part is slip, not deformation.
    Slip during the lift happens after l_g is measured; it counts in :attr:`slipped` (and so in
    the slip rate) but does not void the grasp's deformation.

    Attributes:
        success: the item was lifted and still held at the end.
        lifted_item: index of the item held (into the scene's items), or None.
        l_c: finger opening at first contact of both pads, metres (None: no two-pad contact).
        l_g: finger opening after closing at ``force``, metres; ``0 <= l_g <= l_c``.
        force: commanded grip force, newtons.
        info: backend-specific details.
        predicted_closure: ``sum over pads of F / k(patch)``, metres: the closure the
            compliance law predicts from the item's stiffness averaged over each pad's patch.
        slip_close: item translation relative to the pads from first contact to rest, metres
            (the along-axis shift the compliance explains is not counted).
        slip_close_rot: item rotation relative to the pads over the same interval, radians.
        slip_lift: item translation relative to the pads during the lift, metres.
        slip_lift_rot: item rotation relative to the pads during the lift, radians.
        dropped: the item was held after closing but not at the end of the lift.
        reason: one of :data:`OUTCOME_REASONS`; ``"ok"`` exactly when ``success`` is true.
        item_name: catalog name of the item the pads closed on, or None.
    """

    success: bool
    lifted_item: int | None
    l_c: float | None
    l_g: float | None
    force: float
    info: dict[str, Any] = field(default_factory=dict)
    predicted_closure: float | None = None
    slip_close: float | None = None
    slip_close_rot: float | None = None
    slip_lift: float | None = None
    slip_lift_rot: float | None = None
    dropped: bool = False
    reason: str = "ok"
    item_name: str | None = None

    def __post_init__(self) -> None:
        if self.reason not in OUTCOME_REASONS:
            raise ValueError(
                f"GraspOutcome.reason must be one of {OUTCOME_REASONS}, got {self.reason!r}"
            )
        if bool(self.success) != (self.reason == "ok"):
            raise ValueError(
                f"GraspOutcome: success={self.success} contradicts reason={self.reason!r} "
                "(reason is 'ok' exactly for a successful grasp)"
            )
        for name in ("l_c", "l_g", "predicted_closure", "slip_close", "slip_close_rot",
                     "slip_lift", "slip_lift_rot"):  # fmt: skip
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"GraspOutcome.{name} must be a finite value >= 0, got {v!r}")
        if (self.l_c is None) != (self.l_g is None):
            raise ValueError("GraspOutcome: l_c and l_g are given together or not at all")
        if self.l_c is not None and self.l_g > self.l_c + 1e-9:
            raise ValueError(f"GraspOutcome: l_g = {self.l_g} m exceeds l_c = {self.l_c} m")

    @property
    def contact(self) -> bool:
        """Both pads touched the item (l_c was measured)."""
        return self.l_c is not None and self.l_c > 0

    @property
    def closure_unexplained(self) -> bool:
        """The pads closed by more than the compliance explains (:data:`CLOSURE_FACTOR` x the
        predicted closure + :data:`CLOSURE_SLACK_M`), or closed completely (l_g below
        :data:`CLOSED_M`: nothing is left between them); False without contact or, for the
        first rule, without a prediction (:func:`unexplained_closure`)."""
        return unexplained_closure(self.l_c, self.l_g, self.predicted_closure)

    @property
    def slipped_closing(self) -> bool:
        """Slip between first contact and rest (while l_c -> l_g): the item moved relative to
        the pads beyond :data:`SLIP_TRANSLATION_M` / :data:`SLIP_ROTATION_RAD`, or the pads
        closed by more than the compliance explains (:attr:`closure_unexplained`)."""
        return bool(
            (self.slip_close or 0.0) > SLIP_TRANSLATION_M
            or (self.slip_close_rot or 0.0) > SLIP_ROTATION_RAD
            or self.closure_unexplained
        )

    @property
    def slipped_lift(self) -> bool:
        """The item moved relative to the pads beyond the thresholds during the lift."""
        return bool(
            (self.slip_lift or 0.0) > SLIP_TRANSLATION_M
            or (self.slip_lift_rot or 0.0) > SLIP_ROTATION_RAD
        )

    @property
    def slipped(self) -> bool:
        """Slip while closing or during the lift (:attr:`slipped_closing`,
        :attr:`slipped_lift`)."""
        return self.slipped_closing or self.slipped_lift

    @property
    def deformation_rate(self) -> float | None:
        """Paper eq. (15): (l_c - l_g) / l_c * 100, in percent; None without two-pad contact,
        for a grasp that slipped while closing and for an unstable simulation."""
        if not self.contact or self.slipped_closing or self.reason == "sim_unstable":
            return None
        return 100.0 * (self.l_c - self.l_g) / self.l_c

    def to_dict(self) -> dict[str, Any]:
        return {
            "success": bool(self.success),
            "reason": self.reason,
            "lifted_item": self.lifted_item,
            "item_name": self.item_name,
            "l_c_m": self.l_c,
            "l_g_m": self.l_g,
            "force_n": self.force,
            "predicted_closure_m": self.predicted_closure,
            "slip_close_m": self.slip_close,
            "slip_close_rad": self.slip_close_rot,
            "slip_lift_m": self.slip_lift,
            "slip_lift_rad": self.slip_lift_rot,
            "slipped": self.slipped,
            "slipped_closing": self.slipped_closing,
            "closure_unexplained": self.closure_unexplained,
            "slipped_lift": self.slipped_lift,
            "dropped": bool(self.dropped),
            "deformation_rate_pct": self.deformation_rate,
            "info": _jsonable(self.info),
        }


#: Most items in one scene: ``scene.items``, ``scene.num_items`` and a saved scene file.
MAX_SCENE_ITEMS = 20


@dataclass(frozen=True)
class SceneSpec:
    """What scene a backend should build.

    Attributes:
        mode: ``"table"`` (items on a table) or ``"bin"`` (items dropped into a white bin).
        items: catalog item names (see :mod:`gentlegrasp.world.catalog`); empty = pick at random
            from ``split``.
        split: ``"train"`` or ``"unknown"`` when items are drawn at random.
        num_items: how many items to draw when ``items`` is empty.
        seed: seeds drop poses and random draws; a seed and backend give the same scene.
    """

    mode: str = "table"
    items: tuple[str, ...] = ()
    split: str = "unknown"
    num_items: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in ("table", "bin"):
            raise ValueError(f"SceneSpec.mode: expected 'table' or 'bin', got {self.mode!r}")
        if self.split not in ("train", "unknown"):
            raise ValueError(f"SceneSpec.split: expected 'train' or 'unknown', got {self.split!r}")
        if not self.items and self.num_items < 1:
            raise ValueError(f"SceneSpec.num_items: expected >= 1, got {self.num_items}")


@dataclass(frozen=True, eq=False)
class ItemPose:
    """One item of a settled scene: catalog ``name`` at ``pose`` (4x4 float64, world frame)."""

    name: str
    pose: np.ndarray

    def __post_init__(self) -> None:
        check_pose(f"ItemPose({self.name}).pose", self.pose)


@dataclass(frozen=True, eq=False)
class SceneState:
    """A settled scene that any backend can load: the mode and every item's pose."""

    mode: str
    items: tuple[ItemPose, ...]
    seed: int = 0
    backend: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "gentlegrasp.scene/1",
            "mode": self.mode,
            "seed": self.seed,
            "backend": self.backend,
            "items": [{"name": it.name, "pose": it.pose.tolist()} for it in self.items],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = "scene") -> SceneState:
        if not isinstance(d, dict) or d.get("format") != "gentlegrasp.scene/1":
            raise ValueError(
                f"{source}: not a gentlegrasp scene file (expected format 'gentlegrasp.scene/1')"
            )
        try:
            items = tuple(
                ItemPose(str(it["name"]), np.asarray(it["pose"], dtype=np.float64))
                for it in d["items"]
            )
            return cls(
                mode=str(d["mode"]),
                items=items,
                seed=int(d.get("seed", 0)),
                backend=str(d.get("backend", "")),
            )
        except (KeyError, TypeError) as e:
            raise ValueError(f"{source}: malformed scene file ({e})") from None

    def save(self, path: str | Path) -> None:
        from .io import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> SceneState:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"{p}: scene file not found")
        from .io import loads_json

        try:
            d = loads_json(p.read_text())
        except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError, a duplicate key, digits
            from .validation import parse_error_text

            raise ValueError(f"{p}: corrupt scene file ({parse_error_text(e)})") from None
        return cls.from_dict(d, source=str(p))


@dataclass(frozen=True, eq=False)
class RenderOutput:
    """An ideal (noise-free) render from a backend.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 metres; NaN where nothing is within the far plane.
        segmentation: (H, W) int32; 0 = background, i + 1 = i-th scene item.
        stiffness: (H, W) float32 in [0, 1], the stiffness field of the surface point seen,
            0 on background.
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    stiffness: np.ndarray


#: How deep :func:`json_problem` follows nested dicts and lists (a cycle never ends).
_JSON_DEPTH = 64


def _numpy_json(x: Any) -> Any:
    """What :func:`_jsonable` writes for a NumPy array or scalar; anything else is no JSON."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"a {type(x).__name__} is not JSON")


_STRICT_JSON = json.JSONEncoder(allow_nan=False, default=_numpy_json)


def json_problem(x: Any, where: str, _depth: int = 0) -> str | None:
    """Why ``x``, written as :func:`_jsonable` writes it (NumPy arrays and scalars as their
    Python values), is not strict JSON, naming the key path from ``where``
    (``GraspCandidate.info['s']: ...``): a value that is not a dict, list, tuple, string,
    finite number, boolean or None, or NaN / inf (``json.dumps`` writes a bare ``NaN``, which
    no JSON reader takes). None when it is JSON."""
    if _depth == 0:  # the common case, valid JSON, in C: half the time of the walk below
        try:
            _STRICT_JSON.encode(x)
            return None
        except (TypeError, ValueError, RecursionError):
            pass  # walked below, to name what is wrong
    if _depth > _JSON_DEPTH:
        root = where.split("[", 1)[0]
        return (
            f"{root}: nested more than {_JSON_DEPTH} levels deep (a dict or list holding itself?)"
        )
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "biuU" or (x.dtype.kind == "f" and np.isfinite(x).all()):
            return None
        x = x.tolist()  # NaN or objects inside: walked below, to name the element
    elif isinstance(x, np.generic):
        x = x.item()
    if x is None or isinstance(x, str | bool | int):
        return None
    if isinstance(x, float):
        if math.isfinite(x):
            return None
        return f"{where}: {x} is not a finite number (JSON has no NaN or inf; use None)"
    if isinstance(x, dict):
        items: Any = ((f"{where}[{k!r}]", v) for k, v in x.items())
    elif isinstance(x, list | tuple):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(x))
    else:
        return (
            f"{where}: a {type(x).__name__} is not JSON (expected dicts, lists, strings, finite "
            "numbers, booleans or None; NumPy arrays and scalars are converted)"
        )
    for path, v in items:
        problem = json_problem(v, path, _depth + 1)
        if problem is not None:
            return problem
    return None


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x
