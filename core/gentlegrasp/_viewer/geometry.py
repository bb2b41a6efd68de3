"""Gripper geometry and camera framing for the viewer (pure NumPy, no viser).

Gripper frame (the ``pose_world`` of a candidate): origin between the fingertips at the
fingertip level (``depth_m``), x = closing direction, y = across the pads, z = approach (into
the scene). The Robotiq 2F-140 is drawn as graspnetAPI draws a gripper: two pads, two fingers
above them, a palm bridging the fingers and an approach stem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..types import GripperSpec

#: Finger link above each pad (the 2F-140's outer finger), metres along -z.
FINGER_LENGTH = 0.045
#: The fingers are this much thicker than the pads (along x).
FINGER_THICKNESS_SCALE = 1.6
#: Palm (the gripper base bridging the fingers): height along -z, metres.
PALM_HEIGHT = 0.022
#: Approach stem (towards the wrist): length along -z and square side, metres.
STEM_LENGTH = 0.06
STEM_SIDE = 0.014


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the gripper frame: ``centre`` (3,) and ``size`` (3,) in metres."""

    part: str
    centre: tuple[float, float, float]
    size: tuple[float, float, float]


def gripper_boxes(opening: float, g: GripperSpec) -> list[Box]:
    """The boxes of a 2F-140 opened to ``opening`` (m) in the gripper frame; the pads' bottom
    faces (the fingertips) lie at z = 0."""
    L, t, w = g.finger_length, g.finger_thickness, g.finger_width
    xp = opening / 2 + t / 2
    tf = t * FINGER_THICKNESS_SCALE
    xf = opening / 2 + tf / 2
    z_f = -L - FINGER_LENGTH / 2
    z_palm = -L - FINGER_LENGTH - PALM_HEIGHT / 2
    z_stem = -L - FINGER_LENGTH - PALM_HEIGHT - STEM_LENGTH / 2
    return [
        Box("pad", (-xp, 0.0, -L / 2), (t, w, L)),
        Box("pad", (xp, 0.0, -L / 2), (t, w, L)),
        Box("finger", (-xf, 0.0, z_f), (tf, w, FINGER_LENGTH)),
        Box("finger", (xf, 0.0, z_f), (tf, w, FINGER_LENGTH)),
        Box("palm", (0.0, 0.0, z_palm), (opening + 2 * tf, w, PALM_HEIGHT)),
        Box("stem", (0.0, 0.0, z_stem), (STEM_SIDE, STEM_SIDE, STEM_LENGTH)),
    ]


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) / 2
# 12 triangles of a cube over _CORNERS (index = 4x + 2y + z), outward winding
_FACES = np.array(
    [
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # x = -1, +1
        [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # y = -1, +1
        [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # z = -1, +1
    ],
    np.int32,
)  # fmt: skip


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) rotating +z onto the unit vector ``d`` (3,)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -1 + 1e-9:  # opposite: half a turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + c, *np.cross(z, d)])
    return q / np.linalg.norm(q)


def frustum_corners(fov: float, aspect: float, scale: float) -> np.ndarray:
    """(5, 3) the apex (the origin) and the 4 image corners of the camera pyramid of
    :func:`frustum_boxes` in the camera frame (OpenCV: +z forward, +y down)."""
    h = math.tan(fov / 2)
    w = h * aspect
    s = (w * h / 3) ** (1 / 3)
    w, h, d = w / s * scale, h / s * scale, scale / s
    return np.array([[0.0, 0.0, 0.0], [-w, -h, d], [w, -h, d], [w, h, d], [-w, h, d]])


def frustum_boxes(
    fov: float, aspect: float, scale: float, thickness: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A camera frustum's 8 edges (apex to the 4 image corners, and the image rectangle) as
    thin boxes in the camera frame (OpenCV: +z forward, +y down), shaped like viser's
    ``add_camera_frustum``: vertical field of view ``fov`` (rad), ``aspect`` = W / H, its
    volume set by ``scale`` (m); ``thickness`` (m) is each edge's square cross-section.
    Returns centres (8, 3), wxyz quaternions (8, 4) and sizes (8, 3), float32."""
    apex, *rest = frustum_corners(fov, aspect, scale)
    corners = np.asarray(rest)
    edges = [(apex, c) for c in corners] + [(corners[k], corners[(k + 1) % 4]) for k in range(4)]
    pos, quat, size = [], [], []
    for a, b in edges:
        v = b - a
        n = float(np.linalg.norm(v))
        pos.append((a + b) / 2)
        quat.append(_quat_z_to(v / n))
        size.append((thickness, thickness, n))
    return (
        np.asarray(pos, np.float32),
        np.asarray(quat, np.float32),
        np.asarray(size, np.float32),
    )


#: A unit cube centred on the origin: vertices (8, 3) float32, faces (12, 3) int32; the
#: viewer draws every gripper box as a scaled, posed instance of it.
UNIT_CUBE = (_CORNERS.astype(np.float32), _FACES)


def gripper_mesh(opening: float, g: GripperSpec) -> tuple[np.ndarray, np.ndarray]:
    """One triangle mesh of :func:`gripper_boxes`: vertices (V, 3) float32 in the gripper frame
    (metres) and faces (F, 3) int32."""
    verts, faces = [], []
    for k, b in enumerate(gripper_boxes(opening, g)):
        verts.append(np.asarray(b.centre) + _CORNERS * np.asarray(b.size))
        faces.append(_FACES + 8 * k)
    return np.vstack(verts).astype(np.float32), np.vstack(faces).astype(np.int32)


def transform(P: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) rigid transform to (N, 3) points."""
    return pts @ P[:3, :3].T + P[:3, 3]


@dataclass(frozen=True)
class View:
    """A camera pose for viser: ``position`` / ``look_at`` / ``up`` in world metres."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float]


def scene_bounds(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robust bounds (1st and 99th percentile per axis) of (N, 3) points: ``(lo, hi)``."""
    if len(pts) == 0:
        return np.zeros(3), np.zeros(3)
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    return lo, hi


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v


def camera_views(
    pts: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    fov: float,
    aspect: float,
    margin: float = 1.08,
    panel: float = 0.0,
    show: np.ndarray | None = None,
) -> dict[str, View]:
    """Framed views of points (N, 3): ``initial`` (3/4 view from the sensor's side), ``top``,
    ``side`` and ``sensor`` (the capturing camera itself). ``fov``: vertical field of view of
    the viewer, radians; ``aspect`` = width / height. Each view is the least distance at which
    all corners of the :func:`scene_bounds` box are in view, times ``margin``. ``panel``: the
    share of the canvas' width on the right that a GUI panel covers (0 to 0.9): the framed views
    frame the box in the part left of it (the camera panned to the right by the distance that
    puts the box's centre in the middle of that part). ``show``: (M, 3) world points drawn
    besides the cloud (the camera frustum's vertices) that the framed views keep in view too:
    they are framed with the box's corners, centred on the bounding box of both."""
    lo, hi = scene_bounds(pts)
    c_cloud = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])  # fmt: skip
    if show is not None and len(show):
        corners = np.vstack([corners, np.asarray(show, float).reshape(-1, 3)])
    c = (corners.min(axis=0) + corners.max(axis=0)) / 2
    corners = corners - c
    ty, tx = np.tan(fov / 2), np.tan(fov / 2) * aspect
    p = min(max(float(panel), 0.0), 0.9)

    def framed(direction: np.ndarray, up: np.ndarray) -> View:
        """The camera on the ``direction`` side of c at the least distance D at which every
        bounds corner q is in view left of the panel: in normalised image x (-1 left, 1 right)
        the part is [-1, 1 - 2p], centred on -p; panned right by s = p D tx, c is seen at -p
        and q at (q.r - s) / ((D + q.f) tx), within 1 - p of -p where
        D >= |q.r + p tx q.f| / ((1 - p) tx) - q.f (and D >= |q.u| / ty - q.f)."""
        f = -direction  # the camera looks back at c
        r = _unit(np.cross(f, up))
        u = np.cross(r, f)
        qf = corners @ f
        across = np.abs(corners @ r + p * tx * qf) / ((1 - p) * tx)
        need = np.maximum(across, np.abs(corners @ u) / ty) - qf
        D = max(float(need.max()) * margin, 0.05)
        at = c + r * (p * D * tx)
        return v(at + direction * D, at, up)

    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    cam_up = -R[:, 1]  # image up in the world
    world_up = np.array([0.0, 0.0, 1.0])
    # the horizontal direction from the scene towards the camera's image bottom (-y image up)
    toward = cam_up - world_up * cam_up @ world_up
    toward = _unit(-toward) if np.linalg.norm(toward) > 1e-6 else np.array([0.0, -1.0, 0.0])
    # top: straight down, image up = the sensor's image up projected on the floor
    top_up = _unit(-toward)
    elev = np.radians(50.0)
    oblique = _unit(toward * np.cos(elev) + world_up * np.sin(elev))
    side = _unit(toward * np.cos(np.radians(8.0)) + world_up * np.sin(np.radians(8.0)))
    look_dir = R[:, 2]
    depth_c = max(float((c_cloud - t) @ look_dir), 0.05)

    def v(pos: np.ndarray, at: np.ndarray, up: np.ndarray) -> View:
        return View(tuple(map(float, pos)), tuple(map(float, at)), tuple(map(float, up)))

    return {
        "initial": framed(oblique, world_up),
        "top": framed(world_up, top_up),
        "side": framed(side, world_up),
        "sensor": v(t, t + look_dir * depth_c, cam_up),
    }
