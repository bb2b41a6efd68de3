"""The MuJoCo backend: builds :mod:`gentlegrasp.world` in MuJoCo (the MJCF of
:func:`gentlegrasp.world.scene_mjcf`) and grasps with local compliance.

Local compliance: before every step of a grasp the backend runs MuJoCo's collision detection,
looks each pad's contact points up in the item's stiffness field, and sets the ``solref`` /
``solimp`` of the finger's geoms (pad and linkage) so that the finger obeys ``F = k(s) * depth``
exactly at rest (:mod:`gentlegrasp_mujoco._compliance`). A grip at constant force F thus closes by
F / k(s_left) + F / k(s_right), as in the PyBullet backend.

Reused model (option ``reuse_model``, the dataset's fast profile): instead of compiling a new
``MjModel`` per scene, one model per (mode, split) holds every catalog item of the split; a
scene moves its items in (``mj_resetData``, then ``qpos``) and parks the others far away,
without contacts, gravity or drawing, asleep (MuJoCo's sleeping islands). A scene whose items
are not all of one split, or that holds an item twice, gets a model of its own as usual. With
``settle_sleep`` the parked robot and the items at rest may sleep too while items settle; they
are woken when the settle ends.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from gentlegrasp.types import CameraIntrinsics, GraspOutcome, ItemPose
from gentlegrasp.world import (
    ARM_JOINT_NAMES,
    CLOSE_SPEED,
    ENV_FRICTION,
    FINGER_JOINT_NAMES,
    ITEM_FRICTION,
    PAD_FRICTION,
    PARK_Q,
    combined_pad_stiffness,
    finger_joint_range,
    get_item,
    invert,
    item_names,
    quat_wxyz,
    scene_mjcf,
    score_of_k,
)
from gentlegrasp.world.outcome import StabilityMonitor
from gentlegrasp.world.simbase import GUARD_DEPTH, SimBackend

from ._compliance import pad_solref_solimp
from ._config import MuJoCoConfig

# isort: off
from . import _gl  # sets MUJOCO_GL before mujoco is imported
import mujoco
from ._render import FAR, NEAR, OffscreenRenderer

# isort: on

__all__ = ["GUARD_DEPTH", "MuJoCoBackend"]

#: Pads against anything but an item (table, bin): a stiff spring, N/m per pad.
K_RIGID = 2.0e6
#: A finger without an item contact closing faster than this (m/s) gets its speed-capping
#: damping back (an item squeezed out must not let the fingers slam into their limit).
MAX_FREE_CLOSE_SPEED = 2 * CLOSE_SPEED
#: Contact bit of the finger geoms (they collide with everything but each other).
_FINGER_BIT = 2
#: Arm joints are moved kinematically; this armature (kg m^2) keeps contact reactions and
#: gravity from accelerating them within a step (so a squeezed item is at rest in the solver).
ARM_ARMATURE = 1.0e4
#: Force (N) holding open fingers against their upper limit while items settle.
HOLD_OPEN_FORCE = 5.0
ENV_GEOMS = ("table", "bin_floor", "bin_wall_px", "bin_wall_nx", "bin_wall_py", "bin_wall_ny")
#: Geom group MuJoCo's renderer never draws (``MjvOption.geomgroup[5]`` is 0).
HIDDEN_GROUP = 5
#: What :meth:`MuJoCoBackend._build_model` derives from a compiled model (restored per scene
#: when the model is reused).
_MODEL_ATTRS = (
    "_m", "_d", "_arm_q", "_arm_v", "_arm_act", "_fq", "_fv", "_fact", "_pads", "_pad_body",
    "_finger_geoms", "_geom_side", "_robot_bodies", "_item_body", "_item_q", "_item_v", "_geom_label", "_geom_item",
)  # fmt: skip


@dataclass
class _Slots:
    """A compiled model holding every item of one split (``names``, catalog order) at parking
    poses, and what a scene needs to move its items in (see the module notes)."""

    names: tuple[str, ...]
    attrs: dict[str, Any]  # _MODEL_ATTRS of the compiled model
    contype: np.ndarray  # (ngeom,) as compiled (with the finger bit)
    conaffinity: np.ndarray
    group: np.ndarray
    body_contype: np.ndarray  # (nbody,) the broadphase's per-body masks, as compiled
    body_conaffinity: np.ndarray
    slot_geoms: list[np.ndarray]  # geom ids per slot
    robot_tree: int  # the kinematic tree of the arm and gripper


def _park_pose(k: int) -> np.ndarray:
    """Where parked item ``k`` waits: 5 m below the floor, 1 m apart (never near the scene)."""
    T = np.eye(4)
    T[:3, 3] = (1.0 * k, 5.0, -5.0)
    return T


def _pose(pos: np.ndarray, quat_wxyz_: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz_, dtype=np.float64))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = pos
    return T


class MuJoCoBackend(SimBackend):
    """UR5 + Robotiq 2F-140 + wrist SR305 and catalog items in MuJoCo (see module docs); the
    scene, execute and lifetime logic is :class:`gentlegrasp.world.simbase.SimBackend`'s."""

    name = "mujoco"
    cfg: MuJoCoConfig

    def __init__(self, config: MuJoCoConfig | None = None) -> None:
        cfg = config or MuJoCoConfig()
        self._platform = _gl.resolve_platform(cfg.gl)
        self._renderer = OffscreenRenderer(self._platform)
        super().__init__(cfg)
        self._m: Any = None
        self._d: Any = None
        self._grip_force = 0.0
        self._slots: dict[tuple[str, str], _Slots] = {}
        #: the robot's tree in a reused model (sleeping allowed), None in a model of its own
        self._robot_tree: int | None = None
        self._bound: Any = None  # the model the renderer was last bound to

    # ------------------------------------------------------------------ world building
    def _build(self, mode: str, items: list[ItemPose]) -> None:
        names = [it.name for it in items]
        split = get_item(names[0]).split if names else None
        if (
            self.cfg.reuse_model
            and split is not None
            and len(set(names)) == len(names)
            and all(get_item(n).split == split for n in names)
        ):
            self._build_reused(mode, split, items)
        else:
            self._build_model(mode, items)

    def _build_reused(self, mode: str, split: str, items: list[ItemPose]) -> None:
        """The scene in the reused model of (``mode``, ``split``): its items moved in, every
        other item of the split parked (no contacts, no gravity, hidden, asleep)."""
        slots = self._slots.get((mode, split))
        if slots is None:
            pool = tuple(item_names(split))
            self._build_model(mode, [ItemPose(n, _park_pose(k)) for k, n in enumerate(pool)])
            m = self._m
            slots = _Slots(
                names=pool,
                attrs={a: getattr(self, a) for a in _MODEL_ATTRS},
                contype=m.geom_contype.copy(),
                conaffinity=m.geom_conaffinity.copy(),
                group=m.geom_group.copy(),
                body_contype=m.body_contype.copy(),
                body_conaffinity=m.body_conaffinity.copy(),
                slot_geoms=[np.where(m.geom_bodyid == b)[0] for b in self._item_body],
                # the robot's fixed base has no tree (-1): the tree of its jointed bodies
                robot_tree=int(max(m.body_treeid[b] for b in self._robot_bodies)),
            )
            m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
            m.tree_sleep_policy[slots.robot_tree] = int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER)
            self._slots[(mode, split)] = slots
        if not {it.name for it in items} <= set(slots.names):
            # an item of the split registered after the model was built (items add, a
            # plugin, reload_items): not in the model, so the scene gets a model of its own
            self._build_model(mode, items)
            return
        for a, v in slots.attrs.items():
            setattr(self, a, v)
        self._robot_tree = slots.robot_tree
        m = self._m
        slot_of = {n: k for k, n in enumerate(slots.names)}
        use = [slot_of[it.name] for it in items]
        body = slots.attrs["_item_body"]
        m.geom_contype[:] = slots.contype
        m.geom_conaffinity[:] = slots.conaffinity
        m.geom_group[:] = slots.group
        m.body_contype[:] = slots.body_contype
        m.body_conaffinity[:] = slots.body_conaffinity
        self._geom_label = np.zeros(m.ngeom + 1, np.int32)
        self._geom_item = np.full(m.ngeom, -1, int)
        bodies = np.asarray(body)
        parked = np.ones(len(bodies), bool)
        parked[use] = False
        m.body_gravcomp[bodies] = parked
        m.tree_sleep_policy[m.body_treeid[bodies]] = np.where(
            parked,
            int(mujoco.mjtSleepPolicy.mjSLEEP_INIT),
            int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER),
        )
        gs = np.concatenate([slots.slot_geoms[k] for k in np.flatnonzero(parked)] or [[]])
        gs = gs.astype(int)
        m.geom_contype[gs] = 0
        m.geom_conaffinity[gs] = 0
        m.geom_group[gs] = HIDDEN_GROUP
        # and the parked bodies' own masks (the compiler's OR of their geoms'), so the
        # broadphase leaves them out instead of pairing them with the scene's bodies only for
        # the geom masks to drop every pair: the same contacts in the same order (the
        # broadphase sorts its pairs by body ids), about 4 % less CPU per settle step
        m.body_contype[bodies[parked]] = 0
        m.body_conaffinity[bodies[parked]] = 0
        for i, k in enumerate(use):
            self._geom_label[slots.slot_geoms[k]] = i + 1
            self._geom_item[slots.slot_geoms[k]] = i
        self._item_body = np.asarray(body)[use]
        self._item_q = np.asarray(slots.attrs["_item_q"])[use]
        self._item_v = np.asarray(slots.attrs["_item_v"])[use]
        mujoco.mj_resetData(m, self._d)  # parked items at qpos0 (their parking poses), asleep
        self._names = [it.name for it in items]
        self._mode = mode
        self._place(items)
        if self._bound is not m:  # the mesh mapping of a reused model is made once
            self._renderer.bind(m)
            self._bound = m

    def _place(self, items: list[ItemPose]) -> None:
        """Items at their poses, arm parked, fingers open, pads rigid; kinematics updated."""
        for i, it in enumerate(items):
            self._set_item_pose(i, it.pose)
        self._set_arm(PARK_Q)
        self._open_fingers()
        self._set_pad_rigid(0)
        self._set_pad_rigid(1)
        mujoco.mj_forward(self._m, self._d)

    def _build_model(self, mode: str, items: list[ItemPose]) -> None:
        """A new compiled model of ``mode`` with ``items`` (see "How the model is built")."""
        cfg = self.cfg
        self._robot_tree = None
        xml = scene_mjcf(items, mode=mode, cache_dir=cfg.cache_dir, timestep=cfg.timestep)
        m = mujoco.MjModel.from_xml_string(xml)
        m.opt.iterations = cfg.solver_iterations
        m.vis.map.znear = NEAR / m.stat.extent
        m.vis.map.zfar = FAR / m.stat.extent
        # lighting: the model's (gentlegrasp.world.mjcf.LIGHT_TOWARDS), as PyBullet's renders
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINT_NAMES]
        self._arm_q = np.array([m.jnt_qposadr[j] for j in jid])
        self._arm_v = np.array([m.jnt_dofadr[j] for j in jid])
        self._arm_act = np.array(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{n}_pos")
                for n in ARM_JOINT_NAMES
            ]
        )
        m.dof_armature[self._arm_v] = ARM_ARMATURE
        fid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINT_NAMES]
        self._fq = np.array([m.jnt_qposadr[j] for j in fid])
        self._fv = np.array([m.jnt_dofadr[j] for j in fid])
        self._fact = np.array(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
                for n in ("left_finger_motor", "right_finger_motor")
            ]
        )
        self._pads = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("left_pad", "right_pad")]
        )
        self._pad_body = m.geom_bodyid[self._pads]
        # each finger's colliding geoms (pad, then linkage): one contact surface per finger, as
        # PyBullet's finger link (its contactStiffness and friction cover the linkage too)
        coll = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self._finger_geoms = [
            np.concatenate(
                ([p], np.where(coll & (m.geom_bodyid == b) & (np.arange(m.ngeom) != p))[0])
            )
            for p, b in zip(self._pads, self._pad_body, strict=True)
        ]
        self._geom_side = np.full(m.ngeom, -1, int)
        for side, gs in enumerate(self._finger_geoms):
            self._geom_side[gs] = side
        fgeoms = np.concatenate(self._finger_geoms)
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base_link")
        self._robot_bodies = np.where(m.body_rootid == m.body_rootid[base])[0]
        if not cfg.render_robot:
            m.geom_group[np.isin(m.geom_bodyid, self._robot_bodies)] = HIDDEN_GROUP
        # friction: the pad's and the table's values win (priority), so every pair gets the
        # product of the two materials' coefficients, as PyBullet combines them
        m.geom_priority[fgeoms] = 2
        m.geom_friction[fgeoms, 0] = PAD_FRICTION * ITEM_FRICTION
        for n in ENV_GEOMS:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
            if g >= 0:
                m.geom_priority[g] = 1
                m.geom_friction[g, 0] = ITEM_FRICTION * ENV_FRICTION
        # items: bodies item_i, their geoms, free-joint addresses
        self._item_body = np.array(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"item_{i}")
                for i in range(len(items))
            ],
            dtype=int,
        )
        self._item_q = np.array(
            [m.jnt_qposadr[m.body_jntadr[b]] for b in self._item_body], dtype=int
        )
        self._item_v = np.array(
            [m.jnt_dofadr[m.body_jntadr[b]] for b in self._item_body], dtype=int
        )
        self._geom_label = np.zeros(m.ngeom + 1, np.int32)  # index -1 (no geom) -> 0
        self._geom_item = np.full(m.ngeom, -1, int)
        for i, b in enumerate(self._item_body):
            gs = np.where(m.geom_bodyid == b)[0]
            self._geom_label[gs] = i + 1
            self._geom_item[gs] = i
        m.geom_friction[(self._geom_item >= 0) & coll, 0] = ITEM_FRICTION * ITEM_FRICTION
        # the two fingers never touch each other (a pad that crossed the other one was held
        # there by their contact, past the joint limit: l_g = -36 mm): finger geoms get their own
        # contact bit, which every other colliding geom accepts
        fingers = np.isin(m.geom_bodyid, self._pad_body)
        m.geom_conaffinity[coll & ~fingers] |= _FINGER_BIT
        m.geom_contype[fingers & coll] = _FINGER_BIT
        m.geom_conaffinity[fingers & coll] = 0
        # stiffer finger joint limits than MuJoCo's default (which gave way by 1 mm at 125 N)
        fj = m.dof_jntid[self._fv]
        m.jnt_solref[fj] = (max(0.004, 2 * m.opt.timestep), 1.0)
        m.jnt_solimp[fj] = (0.95, 0.99, 0.001, 0.5, 2.0)
        self._m = m
        self._d = mujoco.MjData(m)
        self._names = [it.name for it in items]
        self._mode = mode
        self._place(items)
        self._renderer.bind(m)
        self._bound = m

    def _has_scene(self) -> bool:
        return self._m is not None

    def _sync(self) -> None:
        mujoco.mj_forward(self._m, self._d)

    def _set_item_pose(self, i: int, T: np.ndarray) -> None:
        T = np.asarray(T, dtype=np.float64)
        a = self._item_q[i]
        self._d.qpos[a : a + 3] = T[:3, 3]
        self._d.qpos[a + 3 : a + 7] = quat_wxyz(T[:3, :3])
        v = self._item_v[i]
        self._d.qvel[v : v + 6] = 0.0

    def _item_pose(self, i: int) -> np.ndarray:
        a = self._item_q[i]
        return _pose(self._d.qpos[a : a + 3], self._d.qpos[a + 3 : a + 7])

    def _set_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        d = self._d
        d.qpos[self._arm_q] = q
        d.qvel[self._arm_v] = 0.0 if qd is None else qd
        d.ctrl[self._arm_act] = q
        self._q = np.array(q, dtype=np.float64)

    def _open_fingers(self) -> None:
        d = self._d
        d.qpos[self._fq] = finger_joint_range()[1]
        d.qvel[self._fv] = 0.0
        d.ctrl[self._fact] = HOLD_OPEN_FORCE
        self._m.dof_damping[self._fv] = 0.0
        self._grip_force = 0.0

    def _hold_fingers(self, half: float) -> None:
        lo, hi = finger_joint_range()
        self._d.qpos[self._fq] = float(np.clip(half, lo, hi))
        self._d.qvel[self._fv] = 0.0
        self._d.ctrl[self._fact] = 0.0
        self._grip_force = 0.0

    def _settle(self) -> int:
        """Step until the items rest (checked every ``settle_check_interval`` s, 0.1 by
        default, from 0.2 s on; at rest at ``settle_rest_checks`` checks in a row) or
        ``settle_steps`` (of ``timestep``) are used up; returns the steps taken (of
        ``settle_timestep`` when that option is set: the same simulated time budget in fewer,
        longer steps)."""
        m, d, cfg = self._m, self._d, self.cfg
        dt0 = float(m.opt.timestep)
        if cfg.settle_timestep is None:
            h, n = cfg.timestep, cfg.settle_steps
        else:
            h = cfg.settle_timestep
            n = round(cfg.settle_steps * cfg.timestep / h)
            m.opt.timestep = h
        every = max(1, round(cfg.settle_check_interval / h))
        first = round(0.2 / h)
        # rest is checked at the multiples of `every` from `first` on; MuJoCo runs the steps
        # between two checks in one call (the same steps as one call each)
        step = 0
        check = max(every, -(-first // every) * every)
        resting = 0
        sleepers = self._settle_sleepers() if cfg.settle_sleep else []
        for t in sleepers:  # the parked robot and items at rest may sleep while items settle
            m.tree_sleep_policy[t] = int(mujoco.mjtSleepPolicy.mjSLEEP_ALLOWED)
        try:
            while step < n:
                todo = min(check, n) - step
                mujoco.mj_step(m, d, nstep=todo)
                step += todo
                if step == check:
                    resting = resting + 1 if self._at_rest() else 0
                    if resting >= cfg.settle_rest_checks:
                        return step
                    check += every
            return n
        finally:
            m.opt.timestep = dt0
            if sleepers:
                self._wake(sleepers)

    def _settle_sleepers(self) -> list[int]:
        """The trees that may sleep while items settle (``settle_sleep``): the robot's and the
        scene items' in a reused model; none in a model of its own (no sleeping there)."""
        if self._robot_tree is None:
            return []
        m = self._m
        return [self._robot_tree, *(int(m.body_treeid[b]) for b in self._item_body)]

    def _wake(self, trees: list[int]) -> None:
        """Forbid ``trees`` to sleep again and wake those asleep: MuJoCo's position stage
        (here ``mj_forward``) wakes a sleeping tree whose policy is 'never', with the zero
        velocity it slept with (an asleep actuated tree's actuators are not computed, so the
        robot must be awake before anything drives it)."""
        m, d = self._m, self._d
        for t in trees:
            m.tree_sleep_policy[t] = int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER)
        if any(d.tree_asleep[t] >= 0 for t in trees):
            mujoco.mj_forward(m, d)

    def _at_rest(self) -> bool:
        """Every item slower than ``settle_velocity`` (m/s) and turning slower than 10 times
        it (rad/s). The norms are ``np.linalg.norm``'s (``sqrt(x.dot(x))``) without its
        wrapper, so every decision is the same."""
        v = self.cfg.settle_velocity
        w = 10 * v
        qvel = self._d.qvel
        for a in self._item_v:
            lin = qvel[a : a + 3]
            ang = qvel[a + 3 : a + 6]
            if math.sqrt(lin.dot(lin)) >= v or math.sqrt(ang.dot(ang)) >= w:
                return False
        return True

    def _remove_items(self, indices: list[int]) -> None:
        gone = set(indices)
        keep = [ItemPose(n, self._item_pose(i)) for i, n in enumerate(self._names) if i not in gone]
        self._build(self._mode, keep)  # MuJoCo cannot remove bodies: rebuild, settled poses

    def camera_pose(self) -> np.ndarray:
        """T_world_cam (4, 4, OpenCV axes) of the model's wrist camera ``sr305`` as MuJoCo
        places it now (its MuJoCo frame rotated by pi about x)."""
        self._require_scene()
        mujoco.mj_kinematics(self._m, self._d)
        c = mujoco.mj_name2id(self._m, mujoco.mjtObj.mjOBJ_CAMERA, "sr305")
        T = np.eye(4)
        T[:3, :3] = self._d.cam_xmat[c].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = self._d.cam_xpos[c]
        return T

    def _render(
        self, K: CameraIntrinsics, T: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """MuJoCo's offscreen OpenGL renderer: RGB, metric depth (NaN beyond the far plane) and
        labels (item i -> i + 1)."""
        mujoco.mj_forward(self._m, self._d)
        rgb, depth, gid = self._renderer.render(self._d, K, T)
        return rgb, depth, self._geom_label[gid]

    # ------------------------------------------------------------------ grasping
    def _finger_q(self) -> tuple[float, float]:
        """Finger joint values (m) clipped to the joint range (MuJoCo's soft joint limit gives
        way by up to ~0.6 mm at 125 N; the finger stands at its stop)."""
        lo, hi = finger_joint_range()
        ql, qr = (float(x) for x in np.clip(self._d.qpos[self._fq], lo, hi))
        return ql, qr

    def _dt(self) -> float:
        return float(self._m.opt.timestep)

    def _steps(self, seconds: float) -> int:
        return round(seconds / self._m.opt.timestep)

    def _approach_steps(self) -> int:
        return max(2, self._steps(0.2))

    def _contacts(self) -> list[list[tuple[int, float, np.ndarray, int]]]:
        """Per finger (its pad and linkage): (item index or -1, penetration depth m, point on
        the other surface (world), other body) of its contacts at the current positions
        (collision detection only)."""
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out: list[list[tuple[int, float, np.ndarray, int]]] = [[], []]
        n = d.ncon
        if n == 0:
            return out
        geoms = d.contact.geom[:n]
        for k in np.where((self._geom_side[geoms] >= 0).any(axis=1))[0]:
            g1, g2 = int(geoms[k, 0]), int(geoms[k, 1])
            finger_first = self._geom_side[g1] >= 0
            side = int(self._geom_side[g1 if finger_first else g2])
            other = g2 if finger_first else g1
            dist = float(d.contact.dist[k])
            nrm = d.contact.frame[k, :3]
            # contact.pos lies midway; the other geom's surface point is half the distance away
            pt = d.contact.pos[k] + (0.5 * dist if finger_first else -0.5 * dist) * nrm
            out[side].append(
                (int(self._geom_item[other]), -dist, np.array(pt), int(m.geom_bodyid[other]))
            )
        return out

    def _set_pad_rigid(self, side: int) -> None:
        w = float(self._m.body_invweight0[self._pad_body[side], 0])
        solref, solimp, _ = pad_solref_solimp(K_RIGID, np.ones(1), w, timestep=self._m.opt.timestep)
        self._m.geom_solref[self._finger_geoms[side]] = solref
        self._m.geom_solimp[self._finger_geoms[side]] = solimp

    def _update_compliance(
        self, contacts: list[list[tuple[int, float, np.ndarray, int]]]
    ) -> list[tuple[float, float, int] | None]:
        """Set each pad's contact parameters from the item's field averaged over the patch the
        pad presses (:func:`gentlegrasp.world.outcome.pad_patch`; the contact points' field
        when no patch is found); returns (k N/m, score, patch points) per pad, None for a pad
        not touching an item."""
        m = self._m
        info: list[tuple[float, float, int] | None] = []
        T_tcp = None
        for side, cs in enumerate(contacts):
            items = [c for c in cs if c[0] >= 0]
            if not items:
                self._set_pad_rigid(side)
                info.append(None)
                continue
            depths = np.array([c[1] for c in items])
            deepest = items[int(np.argmax(depths))]
            i = deepest[0]
            if T_tcp is None:
                T_tcp = self._tcp()
            patch = self._patches.get(
                get_item(self._names[i]),
                self._item_pose(i),
                T_tcp,
                side,
                float(self._d.qpos[self._fq[side]]),
            )
            if patch is not None:
                k_pad, score, n = patch.k, patch.score, patch.points
            else:
                scores = []
                for j, _, pt, _ in items:
                    T = invert(self._item_pose(j))
                    scores.append(
                        float(
                            get_item(self._names[j]).stiffness_at(
                                (T[:3, :3] @ pt + T[:3, 3])[None]
                            )[0]
                        )
                    )
                k_pad = combined_pad_stiffness(np.array(scores), depths)
                score, n = float(score_of_k(k_pad)), 0
            w = float(m.body_invweight0[self._pad_body[side], 0] + m.body_invweight0[deepest[3], 0])
            solref, solimp, _ = pad_solref_solimp(k_pad, depths, w, timestep=m.opt.timestep)
            m.geom_solref[self._finger_geoms[side]] = solref
            m.geom_solimp[self._finger_geoms[side]] = solimp
            info.append((k_pad, score, n))
        return info

    def _step(self) -> tuple[list, list]:
        """One physics step with compliance set from the contacts at the current positions;
        returns (contacts before the step, compliance info). A gripping finger that has lost
        its item and closes faster than MAX_FREE_CLOSE_SPEED is damped to CLOSE_SPEED again."""
        cs = self._contacts()
        info = self._update_compliance(cs)
        if self._grip_force and not self._m.dof_damping[self._fv[0]]:
            free = [not any(c[0] >= 0 for c in side) for side in cs]
            v = -self._d.qvel[self._fv]
            if any(f and x > MAX_FREE_CLOSE_SPEED for f, x in zip(free, v, strict=True)):
                self._grip(self._grip_force, damped=True)
        mujoco.mj_step(self._m, self._d)
        return cs, info

    def _monitor_items(self, mon: StabilityMonitor) -> bool:
        """Check every item's position and velocity; returns whether all are sane."""
        d = self._d
        pos = np.array([d.qpos[a : a + 3] for a in self._item_q]).reshape(-1, 3)
        v = np.array([d.qvel[a : a + 6] for a in self._item_v]).reshape(-1, 6)
        return mon.check(pos, v[:, :3], v[:, 3:])

    def _robot_penetration(self) -> float:
        """Deepest penetration (m) of any robot body (arm, gripper, fingers) into an item, from
        the last collision detection (the fixed table and bin cannot be pushed: the kinematic
        arm may pass them)."""
        d = self._d
        n = d.ncon
        if n == 0:
            return 0.0
        g = d.contact.geom[:n]
        mine = np.isin(self._m.geom_bodyid[g], self._robot_bodies)
        item = self._geom_item[g] >= 0
        hit = (mine[:, 0] & item[:, 1]) | (mine[:, 1] & item[:, 0])
        return float(max(0.0, -d.contact.dist[:n][hit].min())) if hit.any() else 0.0

    def _arm_step(self, q: np.ndarray, qd: np.ndarray, hold: float | None) -> None:
        self._set_arm(q, qd)
        if hold is not None:
            self._hold_fingers(hold)
        self._step()

    def _stop_arm(self, q: np.ndarray) -> None:
        self._set_arm(q)

    def _hold_step(self) -> None:
        self._set_arm(self._q)
        self._step()

    def _touched_items(self) -> list[set[int]]:
        return [{c[0] for c in side} for side in self._contacts()]

    def _grip(self, force: float, *, damped: bool = False) -> None:
        """Both finger motors push closed with ``force``; while ``damped``, joint damping
        F / CLOSE_SPEED caps the free closing speed at CLOSE_SPEED (implicit, so stable)."""
        self._d.ctrl[self._fact] = -force
        self._m.dof_damping[self._fv] = force / CLOSE_SPEED if damped else 0.0
        self._grip_force = force

    def _start_close(self, force: float) -> None:
        self._grip(force, damped=True)

    def _close_step(self) -> tuple[list[list[tuple[int, float]]], list[Any]]:
        self._set_arm(self._q)
        cs, info = self._step()
        return [[(c[0], c[1]) for c in side if c[0] >= 0] for side in cs], info

    def _on_contact(self, force: float) -> None:
        self._grip(force, damped=False)  # the damping only capped the free closing speed

    def _rest_window(self) -> tuple[int, int]:
        dt = self._m.opt.timestep
        return max(2, round(0.125 / dt)), max(1, round(0.042 / dt))  # 0.125 s, 0.042 s

    def _end_close(self) -> tuple[list[list[tuple[int, float]]], dict[str, Any]]:
        forces = self.pad_forces()  # from the last step's constraint forces
        cs = self._contacts()
        return [[(c[0], c[1]) for c in side if c[0] >= 0] for side in cs], {"pad_force_n": forces}

    @contextmanager
    def _grasping(self) -> Iterator[None]:
        """MuJoCo's noslip iterations (hard friction) for the time of a grasp or a press."""
        self._m.opt.noslip_iterations = self.cfg.noslip_iterations
        try:
            yield
        finally:
            self._m.opt.noslip_iterations = 0

    def _grasp(
        self, T_tcp: np.ndarray, q_pre: np.ndarray, descend: list, half: float, F: float
    ) -> GraspOutcome:
        try:
            return super()._grasp(T_tcp, q_pre, descend, half, F)
        finally:
            self._open_fingers()

    def pad_forces(self) -> list[float]:
        """Normal force (N) on each pad from items, from the last step's constraint forces."""
        self._require_scene()
        m, d = self._m, self._d
        out = [0.0, 0.0]
        for k in range(d.ncon):
            g1, g2 = d.contact.geom[k]
            mine = self._geom_side[g1] >= 0
            side = int(self._geom_side[g1 if mine else g2])
            if side >= 0 and self._geom_item[g2 if mine else g1] >= 0:
                f = np.zeros(6)
                mujoco.mj_contactForce(m, d, k, f)
                out[side] += float(f[0])
        return out

    def _release(self) -> None:
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            self._renderer.close()
        except Exception:
            pass
        self._m = self._d = None
        self._slots = {}
        self._bound = None
