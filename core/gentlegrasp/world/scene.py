"""Scene layout (table, white bin, robot placement), seeded drop poses and scene files.

World frame: z up, origin on the table top at the centre of the workspace (and of the bin);
the UR5 base stands on the table at (-0.5, 0, 0) (:data:`gentlegrasp.world.robot.T_WORLD_BASE`).

Modes:
    * ``"table"``: items rest in a stable pose (:meth:`Item.rest_rotations`) on the table near the
      workspace centre, random yaw; several items are spread without overlap.
    * ``"bin"``: items are dropped from random orientations and positions above a white bin and
      settled by the physics backend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, field_validator

from .._validate import check_pose
from ..errors import ConfigError
from ..io import load_json_file
from ..types import MAX_SCENE_ITEMS, ItemPose, SceneSpec, SceneState
from ..validation import StrictModel, clip, validate_model
from .catalog import BottleShape, check_item_name, get_item, item_names, validate_item_names
from .transforms import make_pose, random_rotation, rot_z

__all__ = [
    "BIN",
    "TABLE",
    "BinSpec",
    "SceneFileConfig",
    "TableSpec",
    "check_scene_file",
    "check_scene_state",
    "item_in_bin",
    "load_scene",
    "observation_camera_pose",
    "resolve_items",
    "sample_drop_poses",
    "sample_redrop_pose",
    "save_scene",
]


@dataclass(frozen=True)
class TableSpec:
    """The table: top at z = 0, ``size`` (x, y, thickness) m, centred at ``centre_xy``."""

    size: tuple[float, float, float] = (1.6, 1.2, 0.04)
    centre_xy: tuple[float, float] = (-0.2, 0.0)
    rgba: tuple[float, float, float, float] = (0.55, 0.52, 0.48, 1.0)

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(half extents (3,), centre (3,)) of the table slab."""
        sx, sy, t = self.size
        return np.array([sx / 2, sy / 2, t / 2]), np.array([*self.centre_xy, -t / 2])


@dataclass(frozen=True)
class BinSpec:
    """The white bin standing on the table, centred at the world origin (m).

    ``inner`` is the inner (x, y) size, ``height`` the outer height, ``wall`` and ``floor`` the
    thicknesses. The long side runs along world y (the camera image's wide axis).
    """

    inner: tuple[float, float] = (0.30, 0.40)
    height: float = 0.12
    wall: float = 0.012
    floor: float = 0.012
    rgba: tuple[float, float, float, float] = (0.96, 0.96, 0.96, 1.0)

    @property
    def floor_z(self) -> float:
        """Height (m) of the inner floor surface."""
        return self.floor

    def boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Floor and four walls as (half extents (3,), centre (3,)) in the world frame."""
        ix, iy = self.inner
        w, h, f = self.wall, self.height, self.floor
        ox, oy = ix / 2 + w, iy / 2 + w
        return [
            (np.array([ox, oy, f / 2]), np.array([0.0, 0.0, f / 2])),
            (np.array([w / 2, oy, h / 2]), np.array([ix / 2 + w / 2, 0.0, h / 2])),
            (np.array([w / 2, oy, h / 2]), np.array([-ix / 2 - w / 2, 0.0, h / 2])),
            (np.array([ix / 2, w / 2, h / 2]), np.array([0.0, iy / 2 + w / 2, h / 2])),
            (np.array([ix / 2, w / 2, h / 2]), np.array([0.0, -iy / 2 - w / 2, h / 2])),
        ]


TABLE = TableSpec()
BIN = BinSpec()


def observation_camera_pose(
    *, height: float = 0.5, xy: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """(4, 4) wrist-camera pose looking straight down from ``height`` m above the table at ``xy``.

    Camera axes (OpenCV): z = world -z (down), x = world +y (the bin's long side spans the image
    width), y = world +x (image rows grow away from the robot).
    """
    if not 0.2 < height < 1.5:
        raise ValueError(
            f"observation height: expected 0.2-1.5 m (the SR305's range), got {height}"
        )
    R = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return make_pose(R, (xy[0], xy[1], height))


def resolve_items(spec: SceneSpec, rng: np.random.Generator) -> tuple[str, ...]:
    """The item names of ``spec``: its ``items`` (validated, did-you-mean on typos) or
    ``num_items`` drawn from ``spec.split`` (without replacement while the split allows)."""
    if spec.items:
        return validate_item_names(spec.items)
    pool = item_names(spec.split)
    replace = spec.num_items > len(pool)
    idx = rng.choice(len(pool), size=spec.num_items, replace=replace)
    return tuple(pool[int(i)] for i in idx)


def _choose_rest(item, rng: np.random.Generator) -> np.ndarray:
    rests = item.rest_rotations()
    w = np.array([wt for _, wt in rests])
    k = int(rng.choice(len(rests), p=w / w.sum()))
    R = rests[k][0]
    if (
        isinstance(item.shape, BottleShape)
        and item.shape.oval >= 0.95
        and not np.allclose(R, np.eye(3))
    ):
        # a round bottle lying on its side may roll to any angle about its own axis
        axis = R @ np.array([0.0, 0.0, 1.0])
        a = rng.uniform(0, 2 * math.pi)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = (np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K) @ R
    return R


def sample_drop_poses(spec: SceneSpec, rng: np.random.Generator | None = None) -> list[ItemPose]:
    """Initial item poses for ``spec`` (seeded: ``rng`` defaults to ``default_rng(spec.seed)``).

    ``table``: stable rest poses on the table top (z = 0), 1 mm above it, near the workspace
    centre, random yaw; several items are spread on a disc without overlapping footprints.
    ``bin``: uniformly random orientations above the bin, x/y inside the bin, stacked in height
    so that no two items start in contact; the backend drops and settles them.
    """
    rng = np.random.default_rng(spec.seed) if rng is None else rng
    names = resolve_items(spec, rng)
    poses: list[ItemPose] = []
    if spec.mode == "table":
        placed: list[tuple[float, float, float]] = []
        for name in names:
            item = get_item(name)
            R = _choose_rest(item, rng)
            yaw = rng.uniform(-math.pi, math.pi)
            Rw = rot_z(yaw) @ R
            V = item.mesh().vertices @ Rw.T
            rad = float(np.linalg.norm((V.max(0) - V.min(0))[:2]) / 2)
            for attempt in range(200):
                spread = 0.03 if not placed else min(0.35, 0.1 + 0.01 * attempt)
                xy = rng.uniform(-spread, spread, 2)
                if all(math.hypot(xy[0] - x, xy[1] - y) > rad + r + 0.01 for x, y, r in placed):
                    break
            else:
                raise ValueError(
                    f"table scene: no free place for {name!r} among {len(placed)} items"
                )
            placed.append((float(xy[0]), float(xy[1]), rad))
            T = item.rest_pose(R, (float(xy[0]), float(xy[1])), yaw, z_surface=0.001)
            poses.append(ItemPose(name, T))
    else:
        ix, iy = BIN.inner
        z = BIN.height + 0.02
        for name in names:
            item = get_item(name)
            R = random_rotation(rng)
            V = item.mesh().vertices @ R.T
            lo, hi = V.min(0), V.max(0)
            half = (hi - lo) / 2
            mx, my = max(0.0, ix / 2 - half[0] - 0.005), max(0.0, iy / 2 - half[1] - 0.005)
            x, y = rng.uniform(-mx, mx), rng.uniform(-my, my)
            c = (lo + hi) / 2
            T = make_pose(R, (x - c[0], y - c[1], z - lo[2]))
            z += (hi - lo)[2] + 0.01
            poses.append(ItemPose(name, T))
    return poses


def item_in_bin(name: str, pose: np.ndarray, *, tol: float = 0.005) -> bool:
    """Whether item ``name`` at ``pose`` (4, 4) lies in the bin: its bounding-box centre over
    the inner floor and no vertex below the floor by more than ``tol`` m."""
    V = get_item(name).mesh().vertices @ pose[:3, :3].T + pose[:3, 3]
    c = (V.max(0) + V.min(0)) / 2
    ix, iy = BIN.inner
    return bool(abs(c[0]) < ix / 2 and abs(c[1]) < iy / 2 and V[:, 2].min() > BIN.floor_z - tol)


def sample_redrop_pose(
    name: str, rng: np.random.Generator, *, z: float | None = None
) -> np.ndarray:
    """A new drop pose (4, 4) for an item that fell out of the bin: random orientation, x/y
    within the central half of the bin, lowest point at ``z`` (default 0.1 m above the rim)."""
    item = get_item(name)
    R = random_rotation(rng)
    V = item.mesh().vertices @ R.T
    lo, hi = V.min(0), V.max(0)
    ix, iy = BIN.inner
    x, y = rng.uniform(-ix / 4, ix / 4), rng.uniform(-iy / 4, iy / 4)
    c = (lo + hi) / 2
    z0 = BIN.height + 0.1 if z is None else z
    return make_pose(R, (x - c[0], y - c[1], z0 - lo[2]))


def check_scene_state(state: SceneState, *, source: str = "scene") -> SceneState:
    """Validate a loaded scene: mode, item names (did-you-mean), at least one item."""
    if state.mode not in ("table", "bin"):
        raise ValueError(f"{source}: mode must be 'table' or 'bin', got {state.mode!r}")
    if not state.items:
        raise ValueError(f"{source}: the scene has no items")
    for it in state.items:
        try:
            get_item(it.name)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None
    return state


class _SceneFileItem(StrictModel):
    name: str = Field(max_length=200)
    pose: list[Annotated[list[float], Field(min_length=4, max_length=4)]] = Field(
        min_length=4, max_length=4, description="4x4 rigid transform, world frame"
    )

    @field_validator("name")
    @classmethod
    def _known(cls, name: str) -> str:
        check_item_name(name)
        return name

    @field_validator("pose")
    @classmethod
    def _rigid(cls, pose: list[list[float]]) -> list[list[float]]:
        try:
            check_pose("pose", np.asarray(pose, dtype=np.float64))
        except ValueError as exc:
            raise ValueError(str(exc).removeprefix("pose: ")) from None
        return pose


class SceneFileConfig(StrictModel):
    """A saved scene file (``gentlegrasp.scene/1`` JSON, ``scene.load``), checked with the
    limits of an inline ``scene`` section: a known mode, 1 to
    :data:`~gentlegrasp.types.MAX_SCENE_ITEMS` catalog items with 4x4 rigid poses, a seed in
    0 .. 2**32 - 1, no unknown keys."""

    format: Literal["gentlegrasp.scene/1"]
    mode: Literal["table", "bin"]
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    backend: str = Field(default="", max_length=64, description="the backend that saved it")
    items: list[_SceneFileItem] = Field(min_length=1, max_length=MAX_SCENE_ITEMS)


def check_scene_file(path: str | Path, *, where: str = "") -> Any:
    """Check a saved scene file (``gentlegrasp.scene/1``) without building a simulator: a
    readable, bounded JSON file that passes :class:`SceneFileConfig` (the limits of an inline
    scene; ``scene.load`` in ``validate`` and ``run``). Errors are one :class:`ConfigError`
    line naming ``where`` (e.g. ``"cfg.yaml: scene.load"``), the file and the key path.
    Returns the :class:`~gentlegrasp.types.SceneState`."""
    try:
        data = load_json_file(path, what="scene file (gentlegrasp.scene/1 JSON)")
        if not isinstance(data, dict) or data.get("format") != "gentlegrasp.scene/1":
            SceneState.from_dict(data, source=str(path))  # raises: not a scene file
        validate_model(SceneFileConfig, data, where=f"{path}: ")
        state = SceneState.from_dict(data, source=str(path))
        check_scene_state(state, source=str(path))
    except (ConfigError, ValueError) as exc:
        raise ConfigError(f"{where}: {clip(str(exc), 300)}" if where else str(exc)) from None
    return state


def save_scene(state: SceneState, path: str | Path) -> None:
    """Write a settled scene as JSON (format ``gentlegrasp.scene/1``), atomically."""
    check_scene_state(state)
    state.save(path)


def load_scene(path: str | Path) -> SceneState:
    """Read and validate a scene file like ``scene.load`` does (bounded read, the limits of an
    inline scene: :func:`check_scene_file`); any problem is a ValueError
    naming the file and key."""
    try:
        return check_scene_file(path)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None
