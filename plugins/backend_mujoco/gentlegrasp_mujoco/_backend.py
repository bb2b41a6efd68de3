"""The MuJoCo backend: builds :mod:`gentlegrasp.world` in MuJoCo (the MJCF of
:func:`gentlegrasp.world.scene_mjcf`) and grasps with local compliance.

Local compliance: before every step of a grasp the backend runs MuJoCo's collision detection,
looks each pad's contact points up in the item's stiffness field, and sets the pad geom's
``solref`` / ``solimp`` so that the pad obeys ``F = k(s) * depth`` exactly at rest
(:mod:`gentlegrasp_mujoco._compliance`). A grip at constant force F thus closes by
F / k(s_left) + F / k(s_right), as in the PyBullet backend.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gentlegrasp.types import (
    CameraIntrinsics,
    GraspCandidate,
    GraspOutcome,
    ItemPose,
    RenderOutput,
    SceneSpec,
    SceneState,
)
from gentlegrasp.world import (
    ARM_JOINT_NAMES,
    CAMERA_FROM_FLANGE,
    CLOSE_SPEED,
    ENV_FRICTION,
    FINGER_JOINT_NAMES,
    GRIPPER,
    HOME_Q,
    ITEM_FRICTION,
    PAD_FRICTION,
    PARK_Q,
    T_WORLD_BASE,
    TCP_FROM_FLANGE,
    check_scene_state,
    combined_pad_stiffness,
    finger_joint_range,
    fk,
    flange_from_camera,
    get_item,
    ik,
    invert,
    item_in_bin,
    observation_camera_pose,
    quat_wxyz,
    sample_drop_poses,
    sample_redrop_pose,
    scene_mjcf,
    score_of_k,
    stiffness_image,
)
from gentlegrasp.world.motion import cartesian_path, plan_approach
from gentlegrasp.world.outcome import (
    PatchCache,
    SlipTracker,
    StabilityMonitor,
    grasp_outcome,
    no_close,
    pad_frame,
)
from gentlegrasp.world.physics import close_report

from ._compliance import pad_solref_solimp
from ._config import MuJoCoConfig

# isort: off
from . import _gl  # sets MUJOCO_GL before mujoco is imported
import mujoco
from ._render import FAR, NEAR, OffscreenRenderer

# isort: on

__all__ = ["MuJoCoBackend"]

#: Pads against anything but an item (table, bin): a stiff spring, N/m per pad.
K_RIGID = 2.0e6
#: Guarded approach: the descent stops when the robot presses an item deeper than this (m)
#: (the kinematic arm would push an item through the table with unbounded force).
GUARD_DEPTH = 0.0005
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


def _pose(pos: np.ndarray, quat_wxyz_: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz_, dtype=np.float64))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = pos
    return T


class MuJoCoBackend:
    """UR5 + Robotiq 2F-140 + wrist SR305 and catalog items in MuJoCo (see module docs)."""

    name = "mujoco"

    def __init__(self, config: MuJoCoConfig | None = None) -> None:
        self.cfg = config or MuJoCoConfig()
        self._platform = _gl.resolve_platform(self.cfg.gl)
        self._renderer = OffscreenRenderer(self._platform)
        self._closed = False
        self._m: Any = None
        self._d: Any = None
        self._names: list[str] = []
        self._mode = "table"
        self._seed = 0
        self._q = HOME_Q.copy()
        self._settled_steps = 0
        self._grip_force = 0.0
        self._tcp_q: np.ndarray | None = None
        self._T_tcp = np.eye(4)
        self._patches = PatchCache(GRIPPER)

    # ------------------------------------------------------------------ world building
    def _build(self, mode: str, items: list[ItemPose]) -> None:
        cfg = self.cfg
        xml = scene_mjcf(items, mode=mode, cache_dir=cfg.cache_dir, timestep=cfg.timestep)
        m = mujoco.MjModel.from_xml_string(xml)
        m.opt.iterations = cfg.solver_iterations
        m.vis.map.znear = NEAR / m.stat.extent
        m.vis.map.zfar = FAR / m.stat.extent
        # soft, shadow-free lighting: the headlight (at the camera) plus the model's top light
        m.vis.headlight.ambient[:] = 0.35
        m.vis.headlight.diffuse[:] = 0.45
        m.vis.headlight.specular[:] = 0.1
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
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base_link")
        self._robot_bodies = np.where(m.body_rootid == m.body_rootid[base])[0]
        # friction: the pad's and the table's values win (priority), so every pair gets the
        # product of the two materials' coefficients, as PyBullet combines them
        m.geom_priority[self._pads] = 2
        m.geom_friction[self._pads, 0] = PAD_FRICTION * ITEM_FRICTION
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
        coll = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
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
        for i, it in enumerate(items):
            self._set_item_pose(i, it.pose)
        self._set_arm(PARK_Q)
        self._open_fingers()
        self._set_pad_rigid(0)
        self._set_pad_rigid(1)
        mujoco.mj_forward(self._m, self._d)
        self._renderer.bind(m)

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
        m, d, cfg = self._m, self._d, self.cfg
        every = max(1, round(0.1 / cfg.timestep))
        first = round(0.2 / cfg.timestep)
        for step in range(1, cfg.settle_steps + 1):
            mujoco.mj_step(m, d)
            if step % every == 0 and step >= first and self._at_rest():
                return step
        return cfg.settle_steps

    def _at_rest(self) -> bool:
        v = self.cfg.settle_velocity
        for a in self._item_v:
            qv = self._d.qvel[a : a + 6]
            if np.linalg.norm(qv[:3]) >= v or np.linalg.norm(qv[3:]) >= 10 * v:
                return False
        return True

    def _redrop_strays(self, rng: np.random.Generator, tries: int = 3) -> None:
        """Drop items that bounced out of the bin again (seeded); remove those still outside."""
        for _ in range(tries):
            out = [i for i, n in enumerate(self._names) if not item_in_bin(n, self._item_pose(i))]
            if not out:
                return
            for i in out:
                self._set_item_pose(i, sample_redrop_pose(self._names[i], rng))
            mujoco.mj_forward(self._m, self._d)
            self._settled_steps += self._settle()
        keep = [
            ItemPose(n, self._item_pose(i))
            for i, n in enumerate(self._names)
            if item_in_bin(n, self._item_pose(i))
        ]
        if len(keep) < len(self._names):
            self._build(self._mode, keep)  # MuJoCo cannot remove bodies: rebuild, settled poses

    def _require_scene(self) -> None:
        if self._closed:
            raise ValueError("backend 'mujoco': already closed")
        if self._m is None:
            raise ValueError("backend 'mujoco': call reset(scene) first")

    # ------------------------------------------------------------------ Backend protocol
    def reset(self, scene: SceneSpec | SceneState) -> SceneState:
        """Build ``scene``: a :class:`SceneSpec` is drawn (seeded), dropped and settled; a
        :class:`SceneState` is loaded at its saved poses as they are. Returns the state."""
        if self._closed:
            raise ValueError("backend 'mujoco': already closed")
        if isinstance(scene, SceneState):
            check_scene_state(scene)
            self._build(scene.mode, list(scene.items))
            self._seed = scene.seed
            self._settled_steps = 0
        elif isinstance(scene, SceneSpec):
            rng = np.random.default_rng(scene.seed)
            poses = sample_drop_poses(scene, rng)
            self._build(scene.mode, poses)
            self._seed = scene.seed
            self._settled_steps = self._settle()
            if scene.mode == "bin":
                self._redrop_strays(rng)
        else:
            raise TypeError(f"reset: expected SceneSpec or SceneState, got {type(scene).__name__}")
        return self.state()

    def state(self) -> SceneState:
        """The current scene (item poses read from the simulation)."""
        self._require_scene()
        items = tuple(ItemPose(n, self._item_pose(i)) for i, n in enumerate(self._names))
        return SceneState(mode=self._mode, items=items, seed=self._seed, backend=self.name)

    def observation_pose(self) -> np.ndarray:
        """Move the arm (IK, kinematically) so the wrist camera looks straight down from
        ``observation_height`` above the workspace centre; returns T_world_cam (4, 4)."""
        self._require_scene()
        T_cam = observation_camera_pose(height=self.cfg.observation_height)
        q = ik(flange_from_camera(T_cam), HOME_Q, base=T_WORLD_BASE)
        self._set_arm(q)
        self._open_fingers()
        mujoco.mj_forward(self._m, self._d)
        return fk(q, base=T_WORLD_BASE) @ CAMERA_FROM_FLANGE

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

    def render(self, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray) -> RenderOutput:
        """Ideal render with MuJoCo's offscreen OpenGL renderer: RGB (H, W, 3) uint8, metric
        depth (H, W) float32 (NaN beyond the far plane), segmentation (item i -> i + 1, 0
        otherwise) and ground-truth stiffness from :func:`gentlegrasp.world.stiffness_image`."""
        self._require_scene()
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(
                f"render: intrinsics must be a CameraIntrinsics, got {type(intrinsics).__name__}"
            )
        T = _check_camera_pose(T_world_cam)
        K = intrinsics
        mujoco.mj_forward(self._m, self._d)
        rgb, depth, gid = self._renderer.render(self._d, K, T)
        labels = self._geom_label[gid]
        stiff = stiffness_image(depth, labels, K, T, list(self.state().items))
        return RenderOutput(rgb, depth, labels, stiff)

    # ------------------------------------------------------------------ grasping
    def _opening(self) -> float:
        """Opening (m): the sum of the finger joint values clipped to the joint range (MuJoCo's
        soft joint limit gives way by up to ~0.6 mm at 125 N; the finger stands at its stop)."""
        lo, hi = finger_joint_range()
        return float(np.clip(self._d.qpos[self._fq], lo, hi).sum())

    def _contacts(self) -> list[list[tuple[int, float, np.ndarray, int]]]:
        """Per pad: (item index or -1, penetration depth m, point on the other surface (world),
        other body) of its contacts at the current positions (collision detection only)."""
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out: list[list[tuple[int, float, np.ndarray, int]]] = [[], []]
        n = d.ncon
        if n == 0:
            return out
        geoms = d.contact.geom[:n]
        for k in np.where(np.isin(geoms, self._pads).any(axis=1))[0]:
            g1, g2 = int(geoms[k, 0]), int(geoms[k, 1])
            side = 0 if self._pads[0] in (g1, g2) else 1
            pad_first = g1 == self._pads[side]
            other = g2 if pad_first else g1
            dist = float(d.contact.dist[k])
            nrm = d.contact.frame[k, :3]
            # contact.pos lies midway; the other geom's surface point is half the distance away
            pt = d.contact.pos[k] + (0.5 * dist if pad_first else -0.5 * dist) * nrm
            out[side].append(
                (int(self._geom_item[other]), -dist, np.array(pt), int(m.geom_bodyid[other]))
            )
        return out

    def _set_pad_rigid(self, side: int) -> None:
        w = float(self._m.body_invweight0[self._pad_body[side], 0])
        solref, solimp, _ = pad_solref_solimp(K_RIGID, np.ones(1), w, timestep=self._m.opt.timestep)
        self._m.geom_solref[self._pads[side]] = solref
        self._m.geom_solimp[self._pads[side]] = solimp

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
            m.geom_solref[self._pads[side]] = solref
            m.geom_solimp[self._pads[side]] = solimp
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

    def _tcp(self) -> np.ndarray:
        """T_world_tcp (4, 4) of the (kinematic) arm's current configuration."""
        if self._tcp_q is None or not np.array_equal(self._tcp_q, self._q):
            self._tcp_q = self._q.copy()
            self._T_tcp = fk(self._q, base=T_WORLD_BASE) @ TCP_FROM_FLANGE
        return self._T_tcp

    def _pad_frame(self) -> np.ndarray:
        lo, hi = finger_joint_range()
        ql, qr = (float(x) for x in np.clip(self._d.qpos[self._fq], lo, hi))
        return pad_frame(self._tcp(), ql, qr)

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

    def _move_arm(
        self,
        qs: list[np.ndarray],
        *,
        hold: float | None = None,
        mon: StabilityMonitor | None = None,
        guard: bool = False,
    ) -> int:
        """Kinematic arm along ``qs`` (one per step, driven at the planned velocity so the pads
        carry it into friction); fingers held at half opening ``hold`` when given; stops early
        when ``mon`` finds the simulation unstable or, with ``guard`` (a guarded approach),
        when the robot (arm or gripper) presses into an item deeper than GUARD_DEPTH. Returns the number of
        steps moved."""
        dt = self._m.opt.timestep
        prev = self._q
        n = 0
        for n, q in enumerate(qs, 1):  # noqa: B007 - returned
            self._set_arm(q, (q - prev) / dt)
            if hold is not None:
                self._hold_fingers(hold)
            self._step()
            prev = q
            if mon is not None and n % 4 == 0 and not self._monitor_items(mon):
                break
            if guard and self._robot_penetration() > GUARD_DEPTH:
                break
        self._set_arm(prev)
        return n

    def _grip(self, force: float, *, damped: bool) -> None:
        """Both finger motors push closed with ``force``; while ``damped``, joint damping
        F / CLOSE_SPEED caps the free closing speed at CLOSE_SPEED (implicit, so stable)."""
        self._d.ctrl[self._fact] = -force
        self._m.dof_damping[self._fv] = force / CLOSE_SPEED if damped else 0.0
        self._grip_force = force

    def _close_at_force(
        self,
        force: float,
        mon: StabilityMonitor | None = None,
        slip: SlipTracker | None = None,
    ) -> dict[str, Any]:
        """Close both fingers at constant ``force`` until they stop; returns measurements
        (records the item's pose relative to the pads at first contact and at rest in
        ``slip``; stops early when ``mon`` finds the simulation unstable)."""
        mon = mon or StabilityMonitor()
        dt = self._m.opt.timestep
        window = max(2, round(0.125 / dt))  # rest: < 20 um over 0.125 s ...
        need = max(1, round(0.042 / dt))  # ... for 0.042 s in a row
        l_c = None
        held: int | None = None
        contact_info = None
        still = 0
        history: list[float] = []
        steps = 0
        self._grip(force, damped=True)
        for steps in range(1, self.cfg.close_steps + 1):  # noqa: B007 - reported below
            self._set_arm(self._q)
            before = self._opening()
            cs, info = self._step()
            ci = [[c for c in side if c[0] >= 0] for side in cs]
            if l_c is None and ci[0] and ci[1]:
                # contacts at the start of the step (opening ``before``): the surface width there
                # is the opening plus the penetration of each pad
                l_c = before + max(c[1] for c in ci[0]) + max(c[1] for c in ci[1])
                held = ci[0][0][0]
                self._grip(force, damped=False)
                if slip is not None:
                    slip.contact(self._pad_frame(), self._item_pose(held))
            history.append(self._opening())
            if steps % 4 == 0 and not self._monitor_items(mon):
                break
            if l_c is not None:
                if all(x is not None for x in info):
                    contact_info = info
                still = (
                    still + 1
                    if len(history) > window and abs(history[-1] - history[-1 - window]) < 2e-5
                    else 0
                )
                if still >= need:
                    break
            elif self._opening() <= finger_joint_range()[0] * 2 + 1e-4:
                break  # closed on nothing
        forces = self.pad_forces()  # from the last step's constraint forces
        cs = self._contacts()
        depths = [max((c[1] for c in side if c[0] >= 0), default=0.0) for side in cs]
        if slip is not None and held is not None:
            slip.rest(self._pad_frame(), self._item_pose(held))
        out = close_report(
            steps=steps,
            l_c=l_c,
            l_g=self._opening() if l_c is not None else None,
            item=held,
            pad_depths=depths,
            contact_info=contact_info,
            force=force,
        )
        out["pad_force_n"] = forces
        out["held_at_rest"] = held is not None and all(any(c[0] == held for c in x) for x in cs)
        return out

    def execute(self, grasp: GraspCandidate, *, force: float) -> GraspOutcome:
        """Approach ``grasp.pose_world`` from above (kinematic arm), open to ``grasp.opening``,
        close at constant ``force`` (N), measure l_c (opening at first contact of both pads)
        and l_g (opening after closing), lift by ``lift_height`` and report, with slip,
        stability and the reason (:mod:`gentlegrasp.world.outcome`)."""
        self._require_scene()
        self._patches.clear()  # no memo carried over from an earlier grasp
        F = GRIPPER.check_force(force)
        if grasp.pose_world is None:
            raise ValueError("execute: grasp.pose_world is None (the scorer must give world poses)")
        dt = self._m.opt.timestep
        T_tcp = np.asarray(grasp.pose_world, dtype=np.float64)
        # Every grasp starts from the observation pose (look, then grasp): the IK seed, and so
        # the arm configuration of the approach, does not depend on what ran before.
        self.observation_pose()
        half = float(np.clip(grasp.opening, 0.0, GRIPPER.max_opening)) / 2
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            q_pre, descend = plan_approach(T_tcp, self._q, max(2, round(0.2 / dt)))
        except ValueError as e:
            return GraspOutcome(
                False, None, None, None, F, {"detail": f"unreachable: {e}"}, reason="unreachable"
            )
        self._m.opt.noslip_iterations = self.cfg.noslip_iterations
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            return self._execute(T_tcp, q_pre, descend, half, F)
        finally:
            self._m.opt.noslip_iterations = 0
            self._open_fingers()

    def _execute(
        self, T_tcp: np.ndarray, q_pre: np.ndarray, descend: list, half: float, F: float
    ) -> GraspOutcome:
        dt = self._m.opt.timestep
        mon, slip = StabilityMonitor(), SlipTracker()
        self._set_arm(q_pre)
        self._hold_fingers(half)
        moved = self._move_arm(descend, hold=half, mon=mon, guard=True)
        m = self._close_at_force(F, mon, slip) if not mon.unstable else no_close()
        if moved < len(descend):
            m["approach_stopped_m"] = float(np.linalg.norm(self._tcp()[:3, 3] - T_tcp[:3, 3]))
        held = m["item"]
        T_from = self._tcp().copy()  # where the (guarded) approach ended
        T_up = T_from.copy()
        T_up[2, 3] += self.cfg.lift_height
        lifted = None
        lift_ok = True
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            lift = cartesian_path(T_from, T_up, max(2, round(0.75 / dt)), self._q)
        except ValueError:
            lift, lift_ok = [], False
        if lift and m["l_c"] is not None and not mon.unstable:
            z0 = [self._item_pose(i)[2, 3] for i in range(len(self._names))]
            self._grip(F, damped=False)
            self._move_arm(lift, mon=mon)
            for n in range(round(0.25 / dt)):
                self._set_arm(self._q)
                self._step()
                if n % 4 == 3 and not self._monitor_items(mon):
                    break
            slip.lift(self._pad_frame(), self._item_pose(held))
            cs = self._contacts()
            for i in range(len(self._names)):
                rise = self._item_pose(i)[2, 3] - z0[i]
                touching = all(any(c[0] == i for c in side) for side in cs)
                if touching and rise > 0.5 * self.cfg.lift_height:
                    lifted = i
                    m["lift_rise_m"] = float(rise)  # = lift_height when nothing slips
                    break
        self._monitor_items(mon)
        m["tcp_from_flange"] = TCP_FROM_FLANGE[2, 3]
        return grasp_outcome(
            m, F, mon, slip, lifted=lifted, lift_reachable=lift_ok, names=self._names
        )

    def press_pad(self, item: int, *, force: float) -> dict[str, Any]:
        """Calibration helper: with the fingers already around ``item``, close at ``force`` and
        report the measured closure (l_c - l_g) and the compliance law's prediction."""
        self._require_scene()
        self._m.opt.noslip_iterations = self.cfg.noslip_iterations
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            m = self._close_at_force(GRIPPER.check_force(force))
        finally:
            self._m.opt.noslip_iterations = 0
        if m["l_c"] is None:
            raise ValueError("press_pad: the pads did not touch the item")
        return {
            "closure_m": m["l_c"] - m["l_g"],
            "predicted_m": m.get("predicted_closure_m", float("nan")),
            "scores": m.get("pad_scores"),
            "k": m.get("pad_k_n_per_m"),
        }

    def pad_forces(self) -> list[float]:
        """Normal force (N) on each pad from items, from the last step's constraint forces."""
        self._require_scene()
        m, d = self._m, self._d
        out = [0.0, 0.0]
        for k in range(d.ncon):
            g1, g2 = d.contact.geom[k]
            for side in (0, 1):
                p = self._pads[side]
                if p in (g1, g2) and self._geom_item[g2 if g1 == p else g1] >= 0:
                    f = np.zeros(6)
                    mujoco.mj_contactForce(m, d, k, f)
                    out[side] += float(f[0])
        return out

    def close(self) -> None:
        """Free the renderer and the model (idempotent). Uses no module globals: it also runs
        from ``__del__`` at interpreter shutdown, when they may already be None."""
        if not getattr(self, "_closed", True):
            try:  # noqa: SIM105 - contextlib may be None at shutdown
                self._renderer.close()
            except Exception:
                pass
            self._m = self._d = None
            self._closed = True

    def __enter__(self) -> MuJoCoBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            self.close()
        except Exception:
            pass


def _check_camera_pose(T_world_cam: Any) -> np.ndarray:
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"render: T_world_cam must be a finite (4, 4) pose, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("render: T_world_cam's 3x3 block is not a rotation matrix")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise ValueError(f"render: T_world_cam's last row must be [0, 0, 0, 1], got {T[3]}")
    return T
