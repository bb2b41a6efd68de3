"""URDF files (for PyBullet) generated from the one world description.

The robot file reproduces :mod:`gentlegrasp.world.robot` joint by joint (joint origins =
:data:`~gentlegrasp.world.robot.JOINT_ORIGINS`, axes = local z), so PyBullet's link poses equal
:func:`~gentlegrasp.world.robot.fk`. Item files reference the OBJ meshes written by
:meth:`Item.write_meshes` (collision = the convex pieces of :meth:`Item.collision_meshes`, one
``<collision>`` each; PyBullet and MuJoCo both use each piece's convex hull). Every file goes to :func:`~gentlegrasp.world.catalog.world_cache_dir`
(or a ``cache_dir`` you pass), is written atomically and named by a hash of its content.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..io import atomic_write_text
from . import robot as rb
from .catalog import get_item, world_cache_dir
from .robot import LinkGeometry, Shape
from .scene import BIN, TABLE

__all__ = ["environment_urdf", "item_urdf", "robot_urdf", "rpy_from_matrix"]

#: Link names of the robot URDF in PyBullet link-index order (the base is index -1).
ROBOT_LINK_ORDER = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "flange",
    "gripper_base",
    "left_finger",
    "right_finger",
    "tcp",
)


def rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (fixed x, y, z axes; R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation."""
    R = np.asarray(R, dtype=np.float64)
    sy = -R[2, 0]
    if abs(sy) < 1 - 1e-9:
        pitch = math.asin(sy)
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock
        pitch = math.copysign(math.pi / 2, sy)
        roll = math.atan2(-R[1, 2], R[1, 1])
        yaw = 0.0
    return roll, pitch, yaw


def _origin(T: np.ndarray) -> str:
    x, y, z = T[:3, 3]
    r, p, yw = rpy_from_matrix(T[:3, :3])
    return f'<origin xyz="{x:.9g} {y:.9g} {z:.9g}" rpy="{r:.9g} {p:.9g} {yw:.9g}"/>'


def _rgba(c) -> str:
    return " ".join(f"{v:.4g}" for v in c)


def _geometry(s: Shape) -> str:
    if s.kind == "cylinder":
        return f'<cylinder radius="{s.size[0]:.9g}" length="{s.size[1]:.9g}"/>'
    return '<box size="{:.9g} {:.9g} {:.9g}"/>'.format(*(2 * v for v in s.size))


def _inertial(mass: float, com: np.ndarray, In: np.ndarray) -> str:
    return (
        f'<inertial><origin xyz="{com[0]:.9g} {com[1]:.9g} {com[2]:.9g}" rpy="0 0 0"/>'
        f'<mass value="{mass:.9g}"/>'
        f'<inertia ixx="{In[0, 0]:.9g}" ixy="{In[0, 1]:.9g}" ixz="{In[0, 2]:.9g}" '
        f'iyy="{In[1, 1]:.9g}" iyz="{In[1, 2]:.9g}" izz="{In[2, 2]:.9g}"/></inertial>'
    )


def _link(link: LinkGeometry) -> str:
    com, In = link.mass_properties()
    parts = [f'<link name="{link.name}">', _inertial(link.mass, com, In)]
    for k, s in enumerate(link.shapes):
        parts.append(
            f"<visual>{_origin(s.pose)}<geometry>{_geometry(s)}</geometry>"
            f'<material name="{link.name}_m{k}"><color rgba="{_rgba(s.rgba)}"/></material></visual>'
        )
        if s.collide:
            parts.append(
                f"<collision>{_origin(s.pose)}<geometry>{_geometry(s)}</geometry></collision>"
            )
    parts.append("</link>")
    return "".join(parts)


def _dummy_link(name: str) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/>'
        '<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>'
    )


def _write(cache_dir: str | Path | None, stem: str, text: str) -> Path:
    tag = hashlib.sha1(text.encode()).hexdigest()[:10]
    path = world_cache_dir(cache_dir) / "urdf" / f"{stem}-{tag}.urdf"
    if not path.is_file():
        atomic_write_text(path, text)
    return path


def robot_urdf_text() -> str:
    """The UR5 + 2F-140 URDF as a string (no external files)."""
    out = ['<?xml version="1.0"?>', '<robot name="ur5_2f140">']
    links = rb.ARM_LINKS
    for link in links:
        out.append(_link(link))
    for i, name in enumerate(rb.ARM_JOINT_NAMES):
        lo, hi = rb.JOINT_LIMITS[i]
        out.append(
            f'<joint name="{name}" type="revolute"><parent link="{links[i].name}"/>'
            f'<child link="{links[i + 1].name}"/>{_origin(rb.JOINT_ORIGINS[i])}<axis xyz="0 0 1"/>'
            f'<limit lower="{lo:.9g}" upper="{hi:.9g}" effort="{rb.JOINT_MAX_EFFORT[i]:g}" '
            f'velocity="{rb.JOINT_MAX_VELOCITY[i]:.6g}"/><dynamics damping="0.5" friction="0"/></joint>'
        )
    out.append(_dummy_link("flange"))
    out.append(
        f'<joint name="flange_joint" type="fixed"><parent link="wrist_3_link"/><child link="flange"/>'
        f"{_origin(rb.JOINT_ORIGINS[6])}</joint>"
    )
    gbase, left, right = rb.GRIPPER_LINKS
    out.append(_link(gbase))
    out.append(
        '<joint name="gripper_mount" type="fixed"><parent link="flange"/><child link="gripper_base"/>'
        f"{_origin(np.eye(4))}</joint>"
    )
    lo, hi = rb.finger_joint_range()
    for link, jname, ax in (
        (left, rb.FINGER_JOINT_NAMES[0], -1),
        (right, rb.FINGER_JOINT_NAMES[1], 1),
    ):
        out.append(_link(link))
        out.append(
            f'<joint name="{jname}" type="prismatic"><parent link="gripper_base"/><child link="{link.name}"/>'
            f'{_origin(rb.FINGER_JOINT_ORIGIN)}<axis xyz="{ax} 0 0"/>'
            f'<limit lower="{lo:.9g}" upper="{hi:.9g}" effort="{rb.GRIPPER.force_max:g}" velocity="0.25"/>'
            '<dynamics damping="0" friction="0"/></joint>'
        )
    out.append(_dummy_link("tcp"))
    out.append(
        '<joint name="tcp_joint" type="fixed"><parent link="gripper_base"/><child link="tcp"/>'
        f"{_origin(rb.TCP_FROM_FLANGE)}</joint>"
    )
    out.append("</robot>")
    return "\n".join(out) + "\n"


def robot_urdf(cache_dir: str | Path | None = None) -> Path:
    """Write the UR5 + 2F-140 URDF; returns its path. Link order: :data:`ROBOT_LINK_ORDER`."""
    return _write(cache_dir, "ur5_2f140", robot_urdf_text())


def item_urdf(name: str, cache_dir: str | Path | None = None) -> Path:
    """Write the URDF of catalog item ``name`` (meshes alongside); returns its path.

    One link ``item``: inertial from :meth:`Item.mass_properties`, one coloured visual per
    :meth:`Item.parts` entry, one collision per convex piece of :meth:`Item.collision_meshes`.
    """
    item = get_item(name)
    files = item.write_meshes(cache_dir)
    mass, com, In = item.mass_properties()
    out = [
        '<?xml version="1.0"?>',
        f'<robot name="{item.name}">',
        '<link name="item">',
        _inertial(mass, com, In),
    ]
    for part in item.parts():
        out.append(
            f'<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename={quoteattr(str(files[part.name]))} '
            f'scale="1 1 1"/></geometry><material name="{item.name}_{part.name}"><color rgba="{_rgba(part.rgba)}"/>'
            "</material></visual>"
        )
    for key, path in files.items():
        if key.startswith("collision_"):
            out.append(
                f'<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename={quoteattr(str(path))} '
                'scale="1 1 1"/></geometry></collision>'
            )
    out += ["</link>", "</robot>"]
    return _write(cache_dir, item.name, "\n".join(out) + "\n")


def environment_urdf(mode: str, cache_dir: str | Path | None = None) -> Path:
    """Write the static environment: the table, plus the white bin in ``"bin"`` mode (one fixed
    body, load with ``useFixedBase=True``)."""
    if mode not in ("table", "bin"):
        raise ValueError(f"mode: expected 'table' or 'bin', got {mode!r}")
    boxes = [(*TABLE.box(), TABLE.rgba)]
    if mode == "bin":
        boxes += [(h, c, BIN.rgba) for h, c in BIN.boxes()]
    out = [
        '<?xml version="1.0"?>',
        f'<robot name="environment_{mode}">',
        '<link name="env">',
        '<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
    ]
    for k, (h, c, rgba) in enumerate(boxes):
        T = np.eye(4)
        T[:3, 3] = c
        geom = '<box size="{:.9g} {:.9g} {:.9g}"/>'.format(*(2 * h))
        out.append(
            f'<visual>{_origin(T)}<geometry>{geom}</geometry><material name="env{k}">'
            f'<color rgba="{_rgba(rgba)}"/></material></visual>'
            f"<collision>{_origin(T)}<geometry>{geom}</geometry></collision>"
        )
    out += ["</link>", "</robot>"]
    return _write(cache_dir, f"environment_{mode}", "\n".join(out) + "\n")
