"""The PyBullet backend: builds :mod:`gentlegrasp.world` in PyBullet and grasps with local
compliance.

Local compliance: while the fingers close, every step each pad's contact points with the item
are looked up in the item's stiffness field; the pad link gets PyBullet's ``contactStiffness``
``K`` so that the pad obeys ``F = k(s) * depth`` (:func:`gentlegrasp.world.per_point_stiffness`;
PyBullet's soft contact makes each of the n points a spring, F = K * sum(depth_i)). A grip at
constant force F thus closes by F / k(s_left) + F / k(s_right).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gentlegrasp.types import (
    CameraIntrinsics,
    ItemPose,
)
from gentlegrasp.world import (
    CLOSE_SPEED,
    ENV_FRICTION,
    GRIPPER,
    ITEM_FRICTION,
    PAD_FRICTION,
    PARK_Q,
    ROBOT_LINK_ORDER,
    T_WORLD_BASE,
    combined_pad_stiffness,
    environment_urdf,
    finger_joint_range,
    get_item,
    invert,
    item_urdf,
    mat_from_quat,
    per_point_stiffness,
    quat_from_mat,
    robot_urdf,
    score_of_k,
)
from gentlegrasp.world.outcome import StabilityMonitor
from gentlegrasp.world.simbase import GUARD_DEPTH, SimBackend

from ._config import PyBulletConfig, display_problem
from ._quiet import quiet_c_output

with quiet_c_output():
    import pybullet as pb
    from pybullet_utils import bullet_client

__all__ = ["GUARD_DEPTH", "PyBulletBackend", "projection_matrix", "view_matrix"]

_NEAR, _FAR = 0.05, 5.0
_K_RIGID = 2.0e6  # N/m per point: pads against anything but an item
_PAD_MASS = 0.08


def projection_matrix(
    K: CameraIntrinsics, near: float = _NEAR, far: float = _FAR, *, renderer: str = "tiny"
) -> list[float]:
    """OpenGL projection (column-major 16 floats) reproducing the pinhole ``K`` exactly: image
    pixel (row v, column u) sees the ray through ``((u - cx) / fx, (v - cy) / fy, 1)``.

    TinyRenderer samples pixel ``i`` at window coordinate ``i`` (rows flipped: output row ``r``
    is window row ``H - 1 - r``); OpenGL samples at ``i + 0.5``. Verified against a ray-cast
    box in the tests for ``"tiny"``.
    """
    W, H = K.width, K.height
    ox, oy = (0.0, 1.0) if renderer == "tiny" else (0.5, 0.5)
    P = np.zeros((4, 4))
    P[0, 0] = 2 * K.fx / W
    P[0, 2] = 1 - 2 * (K.cx + ox) / W
    P[1, 1] = 2 * K.fy / H
    P[1, 2] = 2 * (K.cy + oy) / H - 1
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


def view_matrix(T_world_cam: np.ndarray) -> list[float]:
    """OpenGL view matrix (column-major) of an OpenCV camera pose (x right, y down, z forward)."""
    T_gl = np.asarray(T_world_cam, dtype=np.float64) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return invert(T_gl).T.reshape(-1).tolist()


def _pose(pos, quat) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = mat_from_quat(quat)
    T[:3, 3] = pos
    return T


class PyBulletBackend(SimBackend):
    """UR5 + Robotiq 2F-140 + wrist SR305 and catalog items in PyBullet (see module docs); the
    scene, execute and lifetime logic is :class:`gentlegrasp.world.simbase.SimBackend`'s."""

    name = "pybullet"
    cfg: PyBulletConfig

    def __init__(self, config: PyBulletConfig | None = None) -> None:
        super().__init__(config or PyBulletConfig())
        problem = display_problem() if self.cfg.gui else None
        if problem:  # a config built without validation (PyBulletConfig.model_construct)
            raise ValueError(f"backend 'pybullet': gui: true needs a display, and {problem}")
        mode = pb.GUI if self.cfg.gui else pb.DIRECT
        try:
            with quiet_c_output():
                self._p: Any = bullet_client.BulletClient(connection_mode=mode)
        except Exception as e:  # pragma: no cover - depends on the display
            raise ValueError(
                f"backend 'pybullet': cannot start PyBullet ({'GUI' if self.cfg.gui else 'DIRECT'}): {e}"
            ) from None
        self._robot: int | None = None
        self._items: list[int] = []
        self._com: list[np.ndarray] = []
        self._link: dict[str, int] = {}

    # ------------------------------------------------------------------ world building
    def _build(self, mode: str, items: list[ItemPose]) -> None:
        p, cfg = self._p, self.cfg
        p.resetSimulation()
        p.setGravity(0, 0, -9.81)
        p.setTimeStep(cfg.time_step)
        p.setPhysicsEngineParameter(
            numSolverIterations=cfg.solver_iterations, deterministicOverlappingPairs=1
        )
        env = p.loadURDF(str(environment_urdf(mode, cfg.cache_dir)), useFixedBase=True)
        p.changeDynamics(env, -1, lateralFriction=ENV_FRICTION)
        self._env = env
        pos, quat = T_WORLD_BASE[:3, 3].tolist(), quat_from_mat(T_WORLD_BASE[:3, :3]).tolist()
        self._robot = p.loadURDF(
            str(robot_urdf(cfg.cache_dir)),
            pos,
            quat,
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_INITIALIZE_SAT_FEATURES,
        )
        self._link = {n: i for i, n in enumerate(ROBOT_LINK_ORDER)}
        self._arm = list(range(6))
        self._fingers = [self._link["left_finger"], self._link["right_finger"]]
        for j in self._fingers:
            p.changeDynamics(self._robot, j, lateralFriction=PAD_FRICTION)
            self._set_pad_stiffness(j, None)
        self._items, self._names, self._com = [], [], []
        self._mode = mode
        self._set_arm(PARK_Q)
        self._set_fingers(finger_joint_range()[1])
        for it in items:
            self._add_item(it.name, it.pose)

    def _has_scene(self) -> bool:
        return self._robot is not None

    def _set_pad_stiffness(self, link: int, k_point: float | None) -> None:
        K = _K_RIGID if k_point is None else float(k_point)
        damping = 2.0 * math.sqrt(K * _PAD_MASS)
        self._p.changeDynamics(self._robot, link, contactStiffness=K, contactDamping=damping)

    def _set_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        for i, j in enumerate(self._arm):
            self._p.resetJointState(
                self._robot, j, float(q[i]), 0.0 if qd is None else float(qd[i])
            )
        self._q = np.array(q, dtype=np.float64)

    def _set_fingers(self, half_opening: float) -> None:
        lo, hi = finger_joint_range()
        h = float(np.clip(half_opening, lo, hi))
        for j in self._fingers:
            self._p.resetJointState(self._robot, j, h, 0.0)
            self._p.setJointMotorControl2(
                self._robot, j, pb.POSITION_CONTROL, targetPosition=h, force=GRIPPER.force_max
            )

    def _open_fingers(self) -> None:
        self._set_fingers(finger_joint_range()[1])

    def _hold_fingers(self, half: float) -> None:
        self._set_fingers(half)

    def _add_item(self, name: str, T_world_item: np.ndarray) -> None:
        p = self._p
        item = get_item(name)
        com = item.mass_properties()[1]
        bid = p.loadURDF(
            str(item_urdf(name, self.cfg.cache_dir)),
            flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_INITIALIZE_SAT_FEATURES,
        )
        p.changeDynamics(
            bid, -1, lateralFriction=ITEM_FRICTION, rollingFriction=0.0005, spinningFriction=0.001
        )
        self._items.append(bid)
        self._names.append(name)
        self._com.append(com)
        self._set_item_pose(len(self._items) - 1, T_world_item)

    def _set_item_pose(self, i: int, T_world_item: np.ndarray) -> None:
        T = np.asarray(T_world_item, dtype=np.float64)
        pos = T[:3, :3] @ self._com[i] + T[:3, 3]
        self._p.resetBasePositionAndOrientation(
            self._items[i], pos.tolist(), quat_from_mat(T[:3, :3]).tolist()
        )
        self._p.resetBaseVelocity(self._items[i], [0, 0, 0], [0, 0, 0])

    def _item_pose(self, i: int) -> np.ndarray:
        pos, quat = self._p.getBasePositionAndOrientation(self._items[i])
        T = _pose(pos, quat)
        T[:3, 3] -= T[:3, :3] @ self._com[i]
        return T

    def _settle(self) -> int:
        p, cfg = self._p, self.cfg
        for step in range(cfg.settle_steps):
            p.stepSimulation()
            if step % 24 == 23 and step >= 47:
                v = [p.getBaseVelocity(b) for b in self._items]
                if all(
                    np.linalg.norm(lin) < cfg.settle_velocity
                    and np.linalg.norm(ang) < 10 * cfg.settle_velocity
                    for lin, ang in v
                ):
                    return step + 1
        return cfg.settle_steps

    def _remove_items(self, indices: list[int]) -> None:
        for i in sorted(indices, reverse=True):
            self._p.removeBody(self._items[i])
            del self._items[i], self._names[i], self._com[i]

    # ------------------------------------------------------------------ rendering
    def _render(
        self, K: CameraIntrinsics, T: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TinyRenderer (or the GUI's OpenGL): RGB, metric depth (NaN beyond the far plane) and
        labels (item i -> i + 1)."""
        renderer = (
            pb.ER_TINY_RENDERER if self.cfg.renderer == "tiny" else pb.ER_BULLET_HARDWARE_OPENGL
        )
        _, _, rgba, zbuf, seg = self._p.getCameraImage(
            K.width,
            K.height,
            view_matrix(T),
            projection_matrix(K, renderer=self.cfg.renderer),
            shadow=0,
            lightDirection=[0.3, -0.2, 1.0],
            renderer=renderer,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(K.height, K.width, 4)
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(K.height, K.width)
        seg = np.asarray(seg, dtype=np.int64).reshape(K.height, K.width)
        depth = _FAR * _NEAR / (_FAR - (_FAR - _NEAR) * zbuf)
        depth[zbuf >= 1.0 - 1e-7] = np.nan
        labels = np.zeros((K.height, K.width), np.int32)
        for i, bid in enumerate(self._items):
            labels[seg == bid] = i + 1
        return np.ascontiguousarray(rgba[..., :3]), depth.astype(np.float32), labels

    # ------------------------------------------------------------------ grasping
    def _dt(self) -> float:
        return self.cfg.time_step

    def _steps(self, seconds: float) -> int:
        return int(seconds / self.cfg.time_step)

    def _approach_steps(self) -> int:
        return 48

    def _finger_q(self) -> tuple[float, float]:
        """Finger joint values (m), clipped to the joint range: PyBullet's joint limit gives
        way by up to ~0.4 mm under the grip force; the finger stands at its stop."""
        lo, hi = finger_joint_range()
        return tuple(
            float(np.clip(self._p.getJointState(self._robot, j)[0], lo, hi)) for j in self._fingers
        )

    def _pad_contacts(self, link: int) -> list[tuple[int, float, np.ndarray]]:
        """(item index, penetration depth m, point on the item (world)) of a pad's contacts."""
        out = []
        for c in self._p.getContactPoints(bodyA=self._robot, linkIndexA=link):
            if c[1] == self._robot and c[3] == link:
                other, pt = c[2], c[6]
            else:
                other, pt = c[1], c[5]
            if other in self._items:
                out.append((self._items.index(other), -float(c[8]), np.asarray(pt)))
        return out

    def _pad_stiffness(self, side: int, contacts) -> tuple[float, float, int]:
        """(stiffness k N/m, score, patch points) of a pad: the item's field averaged over the
        patch the pad presses (:func:`gentlegrasp.world.outcome.pad_patch`); the contact
        points' field when the patch cannot be found."""
        counts: dict[int, int] = {}
        for i, _, _ in contacts:
            counts[i] = counts.get(i, 0) + 1
        i = max(counts, key=counts.get)
        q = self._finger_q()[side]
        patch = self._patches.get(
            get_item(self._names[i]), self._item_pose(i), self._tcp(), side, q
        )
        if patch is not None:
            return patch.k, patch.score, patch.points
        scores, depths = [], []
        for j, d, pt in contacts:
            T = invert(self._item_pose(j))
            scores.append(
                float(get_item(self._names[j]).stiffness_at((T[:3, :3] @ pt + T[:3, 3])[None])[0])
            )
            depths.append(d)
        k = combined_pad_stiffness(np.array(scores), np.array(depths))
        return k, float(score_of_k(k)), 0

    def _update_compliance(self) -> list[tuple[float, float, int] | None]:
        info: list[tuple[float, float, int] | None] = []
        for side, link in enumerate(self._fingers):
            cs = self._pad_contacts(link)
            if not cs:
                self._set_pad_stiffness(link, None)
                info.append(None)
                continue
            k_pad, s, n = self._pad_stiffness(side, cs)
            self._set_pad_stiffness(
                link, per_point_stiffness(k_pad, np.array([d for _, d, _ in cs]))
            )
            info.append((k_pad, s, n))
        return info

    def _hold_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Kinematic arm: joints reset to ``q`` and driven at ``qd`` (rad/s) by stiff velocity
        motors for the coming step, so the pads carry the arm's velocity into friction."""
        self._set_arm(q, qd)
        vel = [0.0] * 6 if qd is None else [float(v) for v in qd]
        self._p.setJointMotorControlArray(
            self._robot, self._arm, pb.VELOCITY_CONTROL, targetVelocities=vel, forces=[1.0e4] * 6
        )

    def _monitor_items(self, mon: StabilityMonitor) -> bool:
        """Check every item's position and velocity; returns whether all are sane."""
        p = self._p
        pos = [p.getBasePositionAndOrientation(b)[0] for b in self._items]
        vel = [p.getBaseVelocity(b) for b in self._items]
        return mon.check(
            np.array(pos).reshape(-1, 3),
            np.array([v[0] for v in vel]).reshape(-1, 3),
            np.array([v[1] for v in vel]).reshape(-1, 3),
        )

    def _detect_collisions(self) -> None:
        self._p.performCollisionDetection()

    def _robot_penetration(self) -> float:
        """Deepest penetration (m) of any robot link (arm, gripper, fingers) into an item (the
        fixed table and bin cannot be pushed: the kinematic arm may pass them)."""
        deepest = 0.0
        items = set(self._items)
        for c in self._p.getContactPoints(bodyA=self._robot):
            if c[2] in items:
                deepest = max(deepest, -float(c[8]))
        return deepest

    def _arm_step(self, q: np.ndarray, qd: np.ndarray, hold: float | None) -> None:
        # the fingers keep the position motors _hold_fingers set: ``hold`` needs nothing here
        self._hold_arm(q, qd)
        self._update_compliance()
        self._p.stepSimulation()

    def _stop_arm(self, q: np.ndarray) -> None:
        self._hold_arm(q)

    def _hold_step(self) -> None:
        self._hold_arm(self._q)
        self._update_compliance()
        self._p.stepSimulation()

    def _grip(self, force: float) -> None:
        for j in self._fingers:
            self._p.setJointMotorControl2(
                self._robot, j, pb.VELOCITY_CONTROL, targetVelocity=-CLOSE_SPEED, force=force
            )

    def _touched_items(self) -> list[set[int]]:
        return [{c[0] for c in self._pad_contacts(j)} for j in self._fingers]

    def _item_contacts(self) -> list[list[tuple[int, float]]]:
        """Per pad: (item index, depth m) of its item contacts (from the last step)."""
        return [[(i, d) for i, d, _ in self._pad_contacts(j)] for j in self._fingers]

    def _start_close(self, force: float) -> None:
        self._grip(force)

    def _close_step(self) -> tuple[list[list[tuple[int, float]]], list[Any]]:
        # PyBullet's contacts come from the step just taken (its contact search runs in the
        # step): they are the contacts at the start of the next one
        self._hold_arm(self._q)
        info = self._update_compliance()
        self._p.stepSimulation()
        return self._item_contacts(), info

    def _on_contact(self, force: float) -> None:
        return

    def _rest_window(self) -> tuple[int, int]:
        return 30, 10

    def _end_close(self) -> tuple[list[list[tuple[int, float]]], dict[str, Any]]:
        return self._item_contacts(), {}

    def _release(self) -> None:
        self._p.disconnect()
