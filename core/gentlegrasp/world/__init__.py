"""Simulator-neutral world: UR5 + Robotiq 2F-140 + SR305, the item catalog, scenes, ground truth.

Both physics backends (PyBullet, MuJoCo) build from this one description, so they run the same
scene and can be compared image for image. Numpy only (cv2 for the noise model); nothing here
imports a simulator.

Modules:
    * :mod:`~gentlegrasp.world.robot`: DH kinematics (``fk``, ``ik``), link and gripper geometry,
      TCP and camera mounts.
    * :mod:`~gentlegrasp.world.camera`: SR305 intrinsics and the seeded depth-noise model.
    * :mod:`~gentlegrasp.world.catalog`: 15 training + 7 unknown bottles and boxes (YAML files
      under ``world/items/``, docs/catalog.md), items from ``$GENTLEGRASP_ITEMS``, the user
      folder and plugins (``register_items``), their meshes, stiffness fields and the compliance
      law ``k_of_score``.
    * :mod:`~gentlegrasp.world.mesh` / :mod:`~gentlegrasp.world.mesh_import`: mesh items (OBJ /
      STL / GLB) and ``gentlegrasp items add``.
    * :mod:`~gentlegrasp.world.scene`: table, white bin, drop poses, scene files.
    * :mod:`~gentlegrasp.world.groundtruth`: per-pixel ground-truth stiffness images.
    * :mod:`~gentlegrasp.world.urdf` / :mod:`~gentlegrasp.world.mjcf`: model files for the
      simulators.
    * :mod:`~gentlegrasp.world.physics`: friction, grasp motion constants and the per-contact
      compliance rule.
    * :mod:`~gentlegrasp.world.transforms`: pose helpers.

Units: metres, kilograms, newtons, radians; poses are (4, 4) float64 ``T_a_b``.
"""

from __future__ import annotations

from .camera import (
    SR305_FOV_DEG,
    SR305_RANGE_M,
    SR305_SIZE,
    DepthNoiseParams,
    apply_depth_noise,
    backproject,
    sr305_intrinsics,
    surface_normals,
)
from .catalog import (
    CATALOG,
    K_HARD,
    K_SOFT,
    STIFFNESS_TONES,
    Appearance,
    BottleShape,
    BoxShape,
    Item,
    MeshPart,
    MeshShape,
    TriMesh,
    get_item,
    hardness_to_score,
    item_names,
    item_sources,
    k_of_score,
    load_item_file,
    quantize_score,
    reload_items,
    score_of_k,
    validate_item_names,
    world_cache_dir,
    write_obj,
)
from .groundtruth import stiffness_image
from .mjcf import item_mjcf_parts, robot_mjcf_body, scene_mjcf
from .physics import (
    APPROACH_DISTANCE,
    CLOSE_SPEED,
    ENV_FRICTION,
    ITEM_FRICTION,
    LIFT_HEIGHT,
    PAD_FRICTION,
    combined_pad_stiffness,
    per_point_stiffness,
)
from .robot import (
    ARM_JOINT_NAMES,
    ARM_LINKS,
    CAMERA_FROM_FLANGE,
    DH_A,
    DH_ALPHA,
    DH_D,
    FINGER_JOINT_NAMES,
    GRIPPER,
    GRIPPER_LINKS,
    HOME_Q,
    JOINT_LIMITS,
    JOINT_ORIGINS,
    LINK_MASSES,
    PARK_Q,
    T_WORLD_BASE,
    TCP_FROM_FLANGE,
    LinkGeometry,
    Shape,
    dh_transform,
    finger_joint_range,
    fk,
    fk_all,
    flange_from_camera,
    flange_from_tcp,
    ik,
    ik_analytic,
    jacobian,
)
from .scene import (
    BIN,
    TABLE,
    BinSpec,
    TableSpec,
    check_scene_state,
    item_in_bin,
    load_scene,
    observation_camera_pose,
    resolve_items,
    sample_drop_poses,
    sample_redrop_pose,
    save_scene,
)
from .transforms import invert, make_pose, mat_from_quat, quat_from_mat, quat_wxyz, transform_points
from .urdf import ROBOT_LINK_ORDER, environment_urdf, item_urdf, robot_urdf

__all__ = [
    "reload_items",
    "load_item_file",
    "item_sources",
    "MeshShape",
    "APPROACH_DISTANCE",
    "CLOSE_SPEED",
    "ENV_FRICTION",
    "ITEM_FRICTION",
    "LIFT_HEIGHT",
    "PAD_FRICTION",
    "combined_pad_stiffness",
    "per_point_stiffness",
    "ARM_JOINT_NAMES",
    "ARM_LINKS",
    "BIN",
    "CAMERA_FROM_FLANGE",
    "CATALOG",
    "DH_A",
    "DH_ALPHA",
    "DH_D",
    "FINGER_JOINT_NAMES",
    "GRIPPER",
    "GRIPPER_LINKS",
    "HOME_Q",
    "JOINT_LIMITS",
    "JOINT_ORIGINS",
    "K_HARD",
    "K_SOFT",
    "LINK_MASSES",
    "PARK_Q",
    "ROBOT_LINK_ORDER",
    "SR305_FOV_DEG",
    "SR305_RANGE_M",
    "SR305_SIZE",
    "STIFFNESS_TONES",
    "TABLE",
    "TCP_FROM_FLANGE",
    "T_WORLD_BASE",
    "Appearance",
    "BinSpec",
    "BottleShape",
    "BoxShape",
    "DepthNoiseParams",
    "Item",
    "LinkGeometry",
    "MeshPart",
    "Shape",
    "TableSpec",
    "TriMesh",
    "apply_depth_noise",
    "backproject",
    "check_scene_state",
    "dh_transform",
    "environment_urdf",
    "finger_joint_range",
    "fk",
    "fk_all",
    "flange_from_camera",
    "flange_from_tcp",
    "get_item",
    "hardness_to_score",
    "ik",
    "ik_analytic",
    "invert",
    "item_in_bin",
    "item_mjcf_parts",
    "item_names",
    "item_urdf",
    "jacobian",
    "k_of_score",
    "load_scene",
    "make_pose",
    "mat_from_quat",
    "observation_camera_pose",
    "quantize_score",
    "quat_from_mat",
    "quat_wxyz",
    "resolve_items",
    "robot_mjcf_body",
    "robot_urdf",
    "sample_drop_poses",
    "sample_redrop_pose",
    "save_scene",
    "scene_mjcf",
    "score_of_k",
    "sr305_intrinsics",
    "stiffness_image",
    "surface_normals",
    "transform_points",
    "validate_item_names",
    "world_cache_dir",
    "write_obj",
]
