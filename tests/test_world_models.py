"""URDF and MJCF from the one description: both parse and agree with fk and with each other."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco  # hard dependencies: missing must fail, not skip
import numpy as np
import pybullet
import pytest

from gentlegrasp.world import (
    ARM_JOINT_NAMES,
    CAMERA_FROM_FLANGE,
    LINK_MASSES,
    ROBOT_LINK_ORDER,
    T_WORLD_BASE,
    TCP_FROM_FLANGE,
    environment_urdf,
    fk,
    get_item,
    item_urdf,
    robot_urdf,
    scene_mjcf,
)
from gentlegrasp.world.transforms import mat_from_quat

Q = np.array([0.4, -1.3, 1.0, -0.6, 0.8, 0.3])


@pytest.fixture()
def pb():
    cid = pybullet.connect(pybullet.DIRECT)
    yield cid
    pybullet.disconnect(cid)


def _mj_scene(tmp_path, items=("water_bottle", "tea_box"), mode="bin"):
    m = mujoco.MjModel.from_xml_string(scene_mjcf(list(items), mode=mode, cache_dir=tmp_path))
    d = mujoco.MjData(m)
    for i, j in enumerate(ARM_JOINT_NAMES):
        d.qpos[m.joint(j).qposadr[0]] = Q[i]
    mujoco.mj_forward(m, d)
    return m, d


def test_pybullet_robot_matches_fk(tmp_path, pb):
    rid = pybullet.loadURDF(
        str(robot_urdf(tmp_path)),
        useFixedBase=True,
        basePosition=T_WORLD_BASE[:3, 3].tolist(),
        physicsClientId=pb,
    )
    names = [
        pybullet.getJointInfo(rid, i, physicsClientId=pb)[12].decode()
        for i in range(pybullet.getNumJoints(rid, physicsClientId=pb))
    ]
    assert tuple(names) == ROBOT_LINK_ORDER
    for i in range(6):
        pybullet.resetJointState(rid, i, Q[i], physicsClientId=pb)
    T = fk(Q, base=T_WORLD_BASE)
    for link, Tref in (("flange", T), ("tcp", T @ TCP_FROM_FLANGE)):
        st = pybullet.getLinkState(
            rid, names.index(link), computeForwardKinematics=True, physicsClientId=pb
        )
        np.testing.assert_allclose(st[4], Tref[:3, 3], atol=1e-6)
        np.testing.assert_allclose(mat_from_quat(st[5]), Tref[:3, :3], atol=1e-6)
    masses = [pybullet.getDynamicsInfo(rid, i, physicsClientId=pb)[0] for i in range(6)]
    np.testing.assert_allclose(masses, LINK_MASSES)


def test_mujoco_robot_matches_fk(tmp_path):
    m, d = _mj_scene(tmp_path)
    T = fk(Q, base=T_WORLD_BASE)
    np.testing.assert_allclose(d.site("flange").xpos, T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(d.site("flange").xmat.reshape(3, 3), T[:3, :3], atol=1e-9)
    np.testing.assert_allclose(d.site("tcp").xpos, (T @ TCP_FROM_FLANGE)[:3, 3], atol=1e-9)
    # MuJoCo camera: OpenCV camera frame rotated by pi about x
    Tc = T @ CAMERA_FROM_FLANGE
    Rmj = d.cam("sr305").xmat.reshape(3, 3)
    np.testing.assert_allclose(Rmj @ np.diag([1, -1, -1]), Tc[:3, :3], atol=1e-9)
    np.testing.assert_allclose(d.cam("sr305").xpos, Tc[:3, 3], atol=1e-9)
    arm = [m.body(n).mass[0] for n in ROBOT_LINK_ORDER[:6]]
    np.testing.assert_allclose(arm, LINK_MASSES)


def test_urdf_and_mjcf_agree_link_by_link(tmp_path, pb):
    root = ET.parse(robot_urdf(tmp_path)).getroot()
    urdf_mass = {
        ln.get("name"): float(ln.find("inertial/mass").get("value")) for ln in root.iter("link")
    }
    urdf_origin = {}
    for j in root.iter("joint"):
        o = j.find("origin")
        urdf_origin[j.find("child").get("link")] = np.array(
            [float(v) for v in o.get("xyz").split()]
        )
    m, d = _mj_scene(tmp_path)
    for body in (
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
        "gripper_base",
        "left_finger",
        "right_finger",
    ):
        assert m.body(body).mass[0] == pytest.approx(urdf_mass[body], rel=1e-9)
        if body != "gripper_base":  # mounted via the flange frame in the URDF
            np.testing.assert_allclose(m.body(body).pos, urdf_origin[body], atol=1e-9)
    # link lengths: distances between consecutive joint positions are the DH lengths
    pos = [d.body(n).xpos for n in ROBOT_LINK_ORDER[:6]]
    assert np.linalg.norm(pos[2] - pos[1]) == pytest.approx(0.425, abs=1e-9)
    assert np.linalg.norm(pos[3] - pos[2]) == pytest.approx(0.39225, abs=1e-9)
    # finger joints: same ranges
    for jn in ("left_finger_joint", "right_finger_joint"):
        np.testing.assert_allclose(m.joint(jn).range, [0.0, 0.07])


@pytest.mark.parametrize("name", ["water_bottle", "cookie_tin", "lotion_bottle"])
def test_items_agree_between_simulators(tmp_path, pb, name):
    it = get_item(name)
    # without URDF_USE_INERTIA_FROM_FILE PyBullet recomputes inertia from the collision shape
    bid = pybullet.loadURDF(
        str(item_urdf(name, tmp_path)),
        flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=pb,
    )
    info = pybullet.getDynamicsInfo(bid, -1, physicsClientId=pb)
    mass, com, inertia = it.mass_properties()
    assert info[0] == pytest.approx(mass)
    np.testing.assert_allclose(info[3], com, atol=1e-6)
    m, _ = _mj_scene(tmp_path, items=(name,), mode="table")
    b = m.body("item_0")
    assert b.mass[0] == pytest.approx(mass, rel=1e-6)
    np.testing.assert_allclose(np.sort(b.inertia), np.sort(np.linalg.eigvalsh(inertia)), rtol=1e-4)
    np.testing.assert_allclose(np.sort(info[2]), np.sort(np.linalg.eigvalsh(inertia)), rtol=1e-3)
    # the collision hull has the item's extents in both
    lo, hi = pybullet.getAABB(bid, physicsClientId=pb)
    ext_pb = np.array(hi) - np.array(lo)
    np.testing.assert_allclose(ext_pb, it.extents, atol=0.01)  # PyBullet adds a small margin
    g = m.geom("item_0_collision_0")
    assert m.mesh_vertnum[g.dataid[0]] > 50


def test_environment_models(tmp_path, pb):
    for mode in ("table", "bin"):
        eid = pybullet.loadURDF(
            str(environment_urdf(mode, tmp_path)), useFixedBase=True, physicsClientId=pb
        )
        lo, hi = pybullet.getAABB(eid, physicsClientId=pb)
        assert hi[2] == pytest.approx(0.12 if mode == "bin" else 0.0, abs=0.01)
        m, _ = _mj_scene(tmp_path, items=(), mode=mode)
        assert (m.ngeom > 0) and (
            ("bin_floor" in [m.geom(i).name for i in range(m.ngeom)]) == (mode == "bin")
        )
    with pytest.raises(ValueError, match="'table' or 'bin'"):
        environment_urdf("shelf", tmp_path)
