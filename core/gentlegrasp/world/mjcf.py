"""MJCF models (for MuJoCo) generated from the one world description.

The same meshes (OBJ files from :meth:`Item.write_meshes`), dimensions, masses and inertias as
the URDF files of :mod:`gentlegrasp.world.urdf`. Names a backend can rely on:

* joints ``shoulder_pan_joint`` .. ``wrist_3_joint`` (hinges), ``left_finger_joint`` /
  ``right_finger_joint`` (slides, value = half opening in m);
* bodies ``base_link`` .. ``wrist_3_link``, ``gripper_base``, ``left_finger``, ``right_finger``,
  ``item_0`` .. ``item_{n-1}`` (free joints ``item_{i}_joint``);
* geoms ``left_pad`` / ``right_pad`` (finger pads), ``item_{i}_collision_{k}`` (the item's
  convex collision pieces, :meth:`Item.collision_meshes`, ``group`` 3, mass from ``<inertial>``) and visual geoms ``item_{i}_{part}`` (``group`` 2, no contacts); table and bin
  geoms ``table``, ``bin_floor``, ``bin_wall_*``;
* sites ``flange``, ``tcp``; camera ``sr305`` (MuJoCo cameras look along -z with y up, so its
  frame is the OpenCV camera frame rotated by pi about x);
* actuators ``{joint}_pos`` (position servos on the arm) and ``left_finger_motor`` /
  ``right_finger_motor`` (force motors, ctrl in N, closing = negative joint direction).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..types import ItemPose
from . import robot as rb
from .camera import SR305_FOV_DEG
from .catalog import get_item
from .robot import LinkGeometry, Shape
from .scene import BIN, TABLE
from .transforms import quat_wxyz, rot_x

__all__ = ["LIGHT_TOWARDS", "item_mjcf_parts", "robot_mjcf_body", "scene_mjcf"]

#: Lighting as PyBullet's TinyRenderer lights our renders (the PyBullet backend's
#: ``lightDirection`` towards the light, ambient 0.6, diffuse 0.35, a weak colour-scaled
#: specular): MuJoCo gets an ambient-only headlight of 0.6 and one directional light along
#: -LIGHT_TOWARDS, diffuse 0.37 and specular 0.1 (MuJoCo's specular is white and Blinn-Phong;
#: 0.02 of the diffuse stands in for TinyRenderer's broad, colour-scaled lobe). Median item RGB
#: then matches PyBullet's within 5 of 255 per channel for every catalog item alone on the table
#: (it was up to 95 brighter, light colours clipped to white: review 38 D4).
LIGHT_TOWARDS = (0.3, -0.2, 1.0)

#: Revision of the scene's lighting in this MJCF (what MuJoCo renders RGB with): 2 = lit as
#: PyBullet's TinyRenderer (review 38 D4; 1 clipped light items to white). A MuJoCo dataset
#: records it, and one of another revision is not resumed (its RGB would differ).
LIGHTING_REVISION = 2

_LIGHT_DIR = -np.asarray(LIGHT_TOWARDS) / np.linalg.norm(LIGHT_TOWARDS)


def _f(v) -> str:
    return " ".join(f"{x:.9g}" for x in np.ravel(v))


def _posquat(T: np.ndarray) -> str:
    return f'pos="{_f(T[:3, 3])}" quat="{_f(quat_wxyz(T[:3, :3]))}"'


def _geom(s: Shape, name: str) -> str:
    rgba = f'rgba="{_f(s.rgba)}"'
    coll = "" if s.collide else ' contype="0" conaffinity="0" group="1"'
    if s.kind == "cylinder":
        size = f'size="{s.size[0]:.9g} {s.size[1] / 2:.9g}"'
        return f'<geom name="{name}" type="cylinder" {size} {_posquat(s.pose)} {rgba}{coll}/>'
    return f'<geom name="{name}" type="box" size="{_f(s.size)}" {_posquat(s.pose)} {rgba}{coll}/>'


def _inertial(link: LinkGeometry) -> str:
    com, In = link.mass_properties()
    full = _f([In[0, 0], In[1, 1], In[2, 2], In[0, 1], In[0, 2], In[1, 2]])
    return f'<inertial pos="{_f(com)}" mass="{link.mass:.9g}" fullinertia="{full}"/>'


def robot_mjcf_body(*, base: np.ndarray | None = None) -> str:
    """The robot's ``<body>`` tree (UR5 + 2F-140 + SR305 camera) placed at ``base``
    (T_world_base, default :data:`~gentlegrasp.world.robot.T_WORLD_BASE`)."""
    T_base = rb.T_WORLD_BASE if base is None else np.asarray(base, dtype=np.float64)
    links = rb.ARM_LINKS
    xml = [f'<body name="{links[0].name}" {_posquat(T_base)}>', _inertial(links[0])]
    xml += [_geom(s, f"{links[0].name}_g{k}") for k, s in enumerate(links[0].shapes)]
    closers = ["</body>"]
    for i, name in enumerate(rb.ARM_JOINT_NAMES):
        link = links[i + 1]
        lo, hi = rb.JOINT_LIMITS[i]
        xml.append(f'<body name="{link.name}" {_posquat(rb.JOINT_ORIGINS[i])}>')
        xml.append(_inertial(link))
        xml.append(
            f'<joint name="{name}" type="hinge" axis="0 0 1" range="{lo:.9g} {hi:.9g}" damping="0.5" armature="0.01"/>'
        )
        xml += [_geom(s, f"{link.name}_g{k}") for k, s in enumerate(link.shapes)]
        closers.append("</body>")
    # flange frame and the gripper, rigidly mounted
    flange = rb.JOINT_ORIGINS[6]
    xml.append(f'<site name="flange" {_posquat(flange)} size="0.005"/>')
    gbase, left, right = rb.GRIPPER_LINKS
    xml.append(f'<body name="gripper_base" {_posquat(flange)}>')
    xml.append(_inertial(gbase))
    xml += [_geom(s, f"gripper_base_g{k}") for k, s in enumerate(gbase.shapes)]
    xml.append(f'<site name="tcp" {_posquat(rb.TCP_FROM_FLANGE)} size="0.005"/>')
    T_cam_mj = rb.CAMERA_FROM_FLANGE.copy()
    T_cam_mj[:3, :3] = T_cam_mj[:3, :3] @ rot_x(np.pi)
    xml.append(f'<camera name="sr305" {_posquat(T_cam_mj)} fovy="{SR305_FOV_DEG[1]:g}"/>')
    lo, hi = rb.finger_joint_range()
    for link, jname, ax in (
        (left, rb.FINGER_JOINT_NAMES[0], -1),
        (right, rb.FINGER_JOINT_NAMES[1], 1),
    ):
        xml.append(f'<body name="{link.name}" {_posquat(rb.FINGER_JOINT_ORIGIN)}>')
        xml.append(_inertial(link))
        xml.append(
            f'<joint name="{jname}" type="slide" axis="{ax} 0 0" range="{lo:.9g} {hi:.9g}" damping="0"/>'
        )
        pad, linkage = link.shapes
        side = "left" if ax < 0 else "right"
        xml.append(_geom(pad, f"{side}_pad"))
        xml.append(_geom(linkage, f"{side}_linkage"))
        xml.append("</body>")
    xml.append("</body>")  # gripper_base
    xml += closers
    return "\n".join(xml)


def item_mjcf_parts(
    index: int, name: str, pose: np.ndarray | None = None, *, cache_dir: str | Path | None = None
) -> tuple[str, str]:
    """(``<asset>`` entries, ``<body>``) for scene item ``index`` = catalog item ``name``.

    The body is ``item_{index}`` with a free joint at ``pose`` (4, 4; default: at the origin);
    mesh assets are named ``{name}_{part}`` so repeated items share them.
    """
    item = get_item(name)
    files = item.write_meshes(cache_dir)
    assets = [
        f'<mesh name="{item.name}_{part}" file={quoteattr(str(path))}/>'
        for part, path in files.items()
    ]
    mass, com, In = item.mass_properties()
    full = _f([In[0, 0], In[1, 1], In[2, 2], In[0, 1], In[0, 2], In[1, 2]])
    T = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
    body = [
        f'<body name="item_{index}" {_posquat(T)}>',
        f'<freejoint name="item_{index}_joint"/>',
        f'<inertial pos="{_f(com)}" mass="{mass:.9g}" fullinertia="{full}"/>',
    ]
    for key in files:
        if key.startswith("collision_"):
            body.append(
                f'<geom name="item_{index}_{key}" type="mesh" mesh="{item.name}_{key}" group="3" '
                'rgba="1 1 1 0" mass="0"/>'
            )
    for part in item.parts():
        body.append(
            f'<geom name="item_{index}_{part.name}" type="mesh" mesh="{item.name}_{part.name}" '
            f'contype="0" conaffinity="0" group="2" mass="0" rgba="{_f(part.rgba)}"/>'
        )
    body.append("</body>")
    return "\n".join(assets), "\n".join(body)


def scene_mjcf(
    items: Sequence[ItemPose] | Sequence[str] = (),
    *,
    mode: str = "table",
    cache_dir: str | Path | None = None,
    timestep: float = 0.002,
) -> str:
    """A complete MJCF model: lights, table (+ white bin in ``"bin"`` mode), the robot with
    actuators, and the items (names at the origin, or :class:`ItemPose` at their poses)."""
    if mode not in ("table", "bin"):
        raise ValueError(f"mode: expected 'table' or 'bin', got {mode!r}")
    assets: dict[str, str] = {}
    bodies = []
    for i, it in enumerate(items):
        name, pose = (it.name, it.pose) if isinstance(it, ItemPose) else (str(it), None)
        a, b = item_mjcf_parts(i, name, pose, cache_dir=cache_dir)
        assets.setdefault(name, a)
        bodies.append(b)
    env, robot, act = _static_parts(mode)
    return (
        "\n".join(
            [
                '<mujoco model="gentlegrasp">',
                '<compiler angle="radian" autolimits="true"/>',
                f'<option timestep="{timestep:.6g}" gravity="0 0 -9.81" cone="elliptic" impratio="5"/>',
                '<visual><quality shadowsize="0"/>'
                '<headlight ambient="0.6 0.6 0.6" diffuse="0 0 0" specular="0 0 0"/></visual>',
                "<asset>",
                *assets.values(),
                "</asset>",
                "<worldbody>",
                f'<light name="top" pos="0 0 2.0" dir="{_f(_LIGHT_DIR)}" directional="true" '
                'diffuse="0.37 0.37 0.37" specular="0.1 0.1 0.1" castshadow="false"/>',
                *env,
                robot,
                *bodies,
                "</worldbody>",
                '<contact><exclude body1="base_link" body2="shoulder_link"/></contact>',
                "<actuator>",
                *act,
                "</actuator>",
                "</mujoco>",
            ]
        )
        + "\n"
    )


@functools.lru_cache(maxsize=2)
def _static_parts(mode: str) -> tuple[tuple[str, ...], str, tuple[str, ...]]:
    """(environment geoms, robot body, actuators) of a ``mode`` scene: the same text for every
    scene (the world description is constant), so made once per process."""
    th, tc = TABLE.box()
    env = [
        f'<geom name="table" type="box" size="{_f(th)}" pos="{_f(tc)}" rgba="{_f(TABLE.rgba)}"/>'
    ]
    if mode == "bin":
        names = ["bin_floor", "bin_wall_px", "bin_wall_nx", "bin_wall_py", "bin_wall_ny"]
        for n, (h, c) in zip(names, BIN.boxes(), strict=True):
            env.append(
                f'<geom name="{n}" type="box" size="{_f(h)}" pos="{_f(c)}" rgba="{_f(BIN.rgba)}"/>'
            )
    act = [
        f'<position name="{j}_pos" joint="{j}" kp="2000" kv="50" ctrlrange="{lo:.9g} {hi:.9g}"/>'
        for j, (lo, hi) in zip(rb.ARM_JOINT_NAMES, rb.JOINT_LIMITS, strict=True)
    ]
    fmax = rb.GRIPPER.force_max
    act += [
        f'<motor name="left_finger_motor" joint="left_finger_joint" gear="1" ctrlrange="{-fmax:g} {fmax:g}"/>',
        f'<motor name="right_finger_motor" joint="right_finger_joint" gear="1" ctrlrange="{-fmax:g} {fmax:g}"/>',
    ]
    return tuple(env), robot_mjcf_body(), tuple(act)
