"""One simulator base for the physics backends: the logic both share, written once.

:class:`SimBackend` implements the :class:`~gentlegrasp.protocols.Backend` protocol as template
methods over a few simulator hooks. What lives here:

* ``reset``: a :class:`SceneSpec` is drawn (seeded drop poses), built, settled, and in a bin
  its strays are re-dropped (:meth:`SimBackend._redrop_strays`); a :class:`SceneState` is built
  at its saved poses as they are;
* ``state``, ``observation_pose``, ``render`` (argument checks and ground-truth stiffness),
  ``press_pad``, ``close`` and the context-manager / ``__del__`` plumbing;
* ``execute``: the preamble (checks, observation pose, approach plan, ``unreachable``) and the
  grasp sequence: guarded approach, close at constant force (first contact, l_c, rest, the
  report), lift, hold, the lifted-item check and the outcome
  (:func:`gentlegrasp.world.outcome.grasp_outcome`);
* the kinematic arm's motion loop (:meth:`SimBackend._move_arm`, with its guard) and the TCP /
  pad frames.

What a backend writes: the hooks marked abstract below (build the world, set and read an item's
pose, settle, remove items, set the arm and the fingers, one physics step of each kind with the
compliance updated, the pads' contacts, the renderer, freeing the simulator) and the two that
default to nothing (:meth:`SimBackend._sync`, :meth:`SimBackend._grasping`). Step counts come
from the backend (:meth:`SimBackend._steps`: its own rounding of seconds to steps). Nothing here
imports a simulator; the backends keep only their simulator calls.
"""

from __future__ import annotations

import contextlib
import functools
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import Any, ClassVar, TypeVar

import numpy as np

from gentlegrasp.types import (
    CameraIntrinsics,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    ItemPose,
    RenderOutput,
    SceneSpec,
    SceneState,
)

from .groundtruth import stiffness_image
from .motion import cartesian_path, plan_approach
from .outcome import PatchCache, SlipTracker, StabilityMonitor, grasp_outcome, no_close, pad_frame
from .physics import close_report
from .robot import (
    CAMERA_FROM_FLANGE,
    GRIPPER,
    HOME_Q,
    T_WORLD_BASE,
    TCP_FROM_FLANGE,
    finger_joint_range,
    fk,
    flange_from_camera,
    ik,
)
from .scene import (
    check_scene_state,
    item_in_bin,
    observation_camera_pose,
    sample_drop_poses,
    sample_redrop_pose,
)

__all__ = ["GUARD_DEPTH", "SimBackend", "check_camera_pose"]

#: Guarded approach: the descent stops when the robot presses an item deeper than this (m)
#: (the kinematic arm would push an item through the table with unbounded force).
GUARD_DEPTH = 0.0005

_B = TypeVar("_B", bound="SimBackend")


def check_camera_pose(T_world_cam: Any) -> np.ndarray:
    """``T_world_cam`` as a (4, 4) float64 array; ``ValueError`` (one line) unless it is a
    finite rigid pose (orthonormal rotation block to 1e-6, last row ``[0, 0, 0, 1]``)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"render: T_world_cam must be a finite (4, 4) pose, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("render: T_world_cam's 3x3 block is not a rotation matrix")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise ValueError(f"render: T_world_cam's last row must be [0, 0, 0, 1], got {T[3]}")
    return T


class SimBackend(ABC):
    """Shared logic of the simulator backends (see module docs); a subclass sets :attr:`name`
    and implements the simulator hooks.

    State kept here: ``cfg`` (the backend's options; ``observation_height`` and
    ``lift_height`` in m are read here), ``_names`` (catalog name per item index), ``_mode``,
    ``_seed``, ``_settled_steps`` (physics steps spent settling the last scene), ``_q`` (the
    kinematic arm's joints, rad) and the pad-patch memo ``_patches``.
    """

    #: backend name (the registry's), used in messages and in :class:`SceneState`
    name: ClassVar[str]
    #: the gripper it executes with (the 2F-140): :meth:`execute` opens at most
    #: ``gripper.max_opening``; ``run`` and ``demo`` refuse a config gripper wider than it
    gripper: ClassVar[GripperSpec] = GRIPPER

    def __init__(self, cfg: Any) -> None:
        self.cfg = cfg
        self._closed = False
        self._names: list[str] = []
        self._mode = "table"
        self._seed = 0
        self._settled_steps = 0
        self._q = HOME_Q.copy()
        self._tcp_q: np.ndarray | None = None
        self._T_tcp = np.eye(4)
        self._patches = PatchCache(GRIPPER)

    # ------------------------------------------------------------------ simulator hooks
    @abstractmethod
    def _build(self, mode: str, items: list[ItemPose]) -> None:
        """Build the world for ``mode`` ("table" / "bin") with ``items`` at their poses, arm
        parked, fingers open; sets ``_names`` and ``_mode``."""

    @abstractmethod
    def _has_scene(self) -> bool:
        """Whether a world has been built."""

    @abstractmethod
    def _set_item_pose(self, i: int, T_world_item: np.ndarray) -> None:
        """Put item ``i`` at ``T_world_item`` (4, 4), at rest."""

    @abstractmethod
    def _item_pose(self, i: int) -> np.ndarray:
        """T_world_item (4, 4) of item ``i`` now."""

    @abstractmethod
    def _settle(self) -> int:
        """Step until the items rest (or the backend's settle budget is spent); returns steps."""

    @abstractmethod
    def _remove_items(self, indices: list[int]) -> None:
        """Take the items ``indices`` out of the world (and out of ``_names``), the others
        staying where they are."""

    @abstractmethod
    def _set_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Kinematic arm: joints to ``q`` (6,) rad at velocity ``qd`` (rad/s, 0 when None);
        sets ``_q``."""

    @abstractmethod
    def _open_fingers(self) -> None:
        """Fingers fully open and held there."""

    @abstractmethod
    def _hold_fingers(self, half: float) -> None:
        """Fingers to half opening ``half`` (m, clipped to the joint range) for the approach."""

    @abstractmethod
    def _finger_q(self) -> tuple[float, float]:
        """Finger joint values (m), clipped to the joint range."""

    @abstractmethod
    def _dt(self) -> float:
        """Physics time step (s)."""

    @abstractmethod
    def _steps(self, seconds: float) -> int:
        """Physics steps covering ``seconds`` (the backend's rounding)."""

    @abstractmethod
    def _approach_steps(self) -> int:
        """Steps of the final straight descent onto the grasp."""

    @abstractmethod
    def _arm_step(self, q: np.ndarray, qd: np.ndarray, hold: float | None) -> None:
        """One step of the arm moving along a path: arm at ``q`` driven at ``qd`` (rad/s),
        fingers held at half opening ``hold`` when given, compliance updated, physics step."""

    @abstractmethod
    def _stop_arm(self, q: np.ndarray) -> None:
        """Arm at ``q``, at rest (end of a path)."""

    @abstractmethod
    def _hold_step(self) -> None:
        """One physics step with the arm held still (compliance updated)."""

    @abstractmethod
    def _grip(self, force: float) -> None:
        """Both fingers push closed with ``force`` (N) from now on (the lift's grip)."""

    @abstractmethod
    def _start_close(self, force: float) -> None:
        """Both fingers start closing at constant ``force`` (N), their free speed capped."""

    @abstractmethod
    def _close_step(self) -> tuple[list[list[tuple[int, float]]], list[Any]]:
        """One closing step (arm held, compliance updated, physics step); returns the pads'
        item contacts, per pad (item index, penetration depth m), at the start of the step
        (the simulator's latest contacts) and the compliance info per pad (``(k N/m, score,
        patch points)`` or None for a pad off the items)."""

    @abstractmethod
    def _on_contact(self, force: float) -> None:
        """Both pads touch an item for the first time while closing at ``force``."""

    @abstractmethod
    def _rest_window(self) -> tuple[int, int]:
        """(window, need) in steps: the fingers rest once the opening moved < 20 um over
        ``window`` steps, ``need`` steps in a row."""

    @abstractmethod
    def _end_close(self) -> tuple[list[list[tuple[int, float]]], dict[str, Any]]:
        """After closing: the pads' item contacts now (as :meth:`_close_step`) and extra
        measurements for the report (put before ``held_at_rest``)."""

    @abstractmethod
    def _monitor_items(self, mon: StabilityMonitor) -> bool:
        """Check every item's position and velocity in ``mon``; returns whether all are sane."""

    @abstractmethod
    def _robot_penetration(self) -> float:
        """Deepest penetration (m) of any robot link into an item."""

    @abstractmethod
    def _touched_items(self) -> list[set[int]]:
        """Per pad (left, right): the indices of the items it touches now."""

    @abstractmethod
    def _render(
        self, K: CameraIntrinsics, T_world_cam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(RGB (H, W, 3) uint8, metric depth (H, W) float32 with NaN beyond the far plane,
        labels (H, W) int32: item i -> i + 1, 0 otherwise) seen from ``T_world_cam``."""

    @abstractmethod
    def _release(self) -> None:
        """Free the simulator (called once, by :meth:`close`; may raise, is suppressed)."""

    def _sync(self) -> None:
        """Bring derived simulator quantities up to date after positions were set directly
        (nothing by default: a simulator that reads them live needs nothing)."""
        return

    def _detect_collisions(self) -> None:
        """Run collision detection at the current positions without stepping, so that
        :meth:`_robot_penetration` reports them (after a teleport; :meth:`_sync` by default)."""
        self._sync()

    @contextlib.contextmanager
    def _grasping(self) -> Iterator[None]:
        """Simulator settings for the time of a grasp or a press (nothing by default)."""
        yield

    # ------------------------------------------------------------------ scene
    def _require_scene(self) -> None:
        if self._closed:
            raise ValueError(f"backend '{self.name}': already closed")
        if not self._has_scene():
            raise ValueError(f"backend '{self.name}': call reset(scene) first")

    def _strays(self) -> list[int]:
        """Indices of the items outside the bin."""
        return [i for i, n in enumerate(self._names) if not item_in_bin(n, self._item_pose(i))]

    def _redrop_strays(self, rng: np.random.Generator, tries: int = 3) -> None:
        """Drop items that bounced out of the bin again (seeded); remove those still outside."""
        for _ in range(tries):
            out = self._strays()
            if not out:
                return
            for i in out:
                self._set_item_pose(i, sample_redrop_pose(self._names[i], rng))
            self._sync()
            self._settled_steps += self._settle()
        out = self._strays()
        if out:
            self._remove_items(out)

    def reset(self, scene: SceneSpec | SceneState) -> SceneState:
        """Build ``scene``: a :class:`SceneSpec` is drawn (seeded), dropped and settled; a
        :class:`SceneState` is loaded at its saved poses as they are. Returns the state."""
        if self._closed:
            raise ValueError(f"backend '{self.name}': already closed")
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

    # ------------------------------------------------------------------ camera
    def observation_pose(self) -> np.ndarray:
        """Move the arm (IK, kinematically) so the wrist camera looks straight down from
        ``observation_height`` above the workspace centre; returns T_world_cam (4, 4)."""
        self._require_scene()
        q, T = _observation_arm(float(self.cfg.observation_height))
        self._set_arm(q.copy())
        self._open_fingers()
        self._sync()
        return T.copy()

    def render(self, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray) -> RenderOutput:
        """Ideal render from ``T_world_cam`` (4, 4, OpenCV axes): RGB (H, W, 3) uint8, metric
        depth (H, W) float32 (NaN beyond the far plane), segmentation (item i -> i + 1, 0
        otherwise) and ground-truth stiffness from :func:`gentlegrasp.world.stiffness_image`."""
        self._require_scene()
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(
                f"render: intrinsics must be a CameraIntrinsics, got {type(intrinsics).__name__}"
            )
        T = check_camera_pose(T_world_cam)
        rgb, depth, labels = self._render(intrinsics, T)
        stiff = stiffness_image(depth, labels, intrinsics, T, list(self.state().items))
        return RenderOutput(rgb, depth, labels, stiff)

    # ------------------------------------------------------------------ arm and gripper
    def _opening(self) -> float:
        """Opening (m): the sum of the finger joint values (see :meth:`_finger_q`)."""
        return float(sum(self._finger_q()))

    def _tcp(self) -> np.ndarray:
        """T_world_tcp (4, 4) of the (kinematic) arm's current configuration."""
        if self._tcp_q is None or not np.array_equal(self._tcp_q, self._q):
            self._tcp_q = self._q.copy()
            self._T_tcp = fk(self._q, base=T_WORLD_BASE) @ TCP_FROM_FLANGE
        return self._T_tcp

    def _pad_frame(self) -> np.ndarray:
        """The pads' frame (4, 4) now (:func:`gentlegrasp.world.outcome.pad_frame`)."""
        ql, qr = self._finger_q()
        return pad_frame(self._tcp(), ql, qr)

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
        when the robot (arm or gripper) presses into an item deeper than GUARD_DEPTH. Returns
        the number of steps moved."""
        dt = self._dt()
        prev = self._q
        n = 0
        for n, q in enumerate(qs, 1):  # noqa: B007 - returned
            self._arm_step(q, (q - prev) / dt, hold)
            prev = q
            if mon is not None and n % 4 == 0 and not self._monitor_items(mon):
                break
            if guard and self._robot_penetration() > GUARD_DEPTH:
                break
        self._stop_arm(prev)
        return n

    def _close_at_force(
        self,
        force: float,
        mon: StabilityMonitor | None = None,
        slip: SlipTracker | None = None,
    ) -> dict[str, Any]:
        """Close both fingers at constant ``force`` until they stop; returns measurements
        (:func:`gentlegrasp.world.physics.close_report`, the hooks' extras and
        ``held_at_rest``; records the item's pose relative to the pads at first contact and at
        rest in ``slip``; stops early when ``mon`` finds the simulation unstable)."""
        mon = mon or StabilityMonitor()
        window, need = self._rest_window()
        l_c = None
        held: int | None = None
        contact_info = None
        still = 0
        history: list[float] = []
        steps = 0
        self._start_close(force)
        for steps in range(1, self.cfg.close_steps + 1):  # noqa: B007 - reported below
            before = self._opening()
            ci, info = self._close_step()
            if l_c is None and ci[0] and ci[1]:
                # contacts at the start of the step (opening ``before``): the surface width there
                # is the opening plus the penetration (or minus the gap) of each pad
                l_c = before + max(c[1] for c in ci[0]) + max(c[1] for c in ci[1])
                held = ci[0][0][0]
                self._on_contact(force)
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
        cs, extra = self._end_close()
        depths = [max((c[1] for c in side), default=0.0) for side in cs]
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
        out.update(extra)
        out["held_at_rest"] = held is not None and all(any(c[0] == held for c in x) for x in cs)
        return out

    # ------------------------------------------------------------------ grasping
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
        T_tcp = np.asarray(grasp.pose_world, dtype=np.float64)
        # Every grasp starts from the observation pose (look, then grasp): the IK seed, and so
        # the arm configuration of the approach, does not depend on what ran before.
        self.observation_pose()
        half = float(np.clip(grasp.opening, 0.0, GRIPPER.max_opening)) / 2
        try:
            q_pre, descend = plan_approach(
                T_tcp, self._q, self._approach_steps(), lift=self.cfg.lift_height
            )
        except ValueError as e:
            return GraspOutcome(
                False, None, None, None, F, {"detail": f"unreachable: {e}"}, reason="unreachable"
            )
        with self._grasping():
            return self._grasp(T_tcp, q_pre, descend, half, F)

    def _grasp(
        self, T_tcp: np.ndarray, q_pre: np.ndarray, descend: list[np.ndarray], half: float, F: float
    ) -> GraspOutcome:
        """The grasp after its plan: from ``q_pre`` down ``descend`` (guarded) with the fingers
        at half opening ``half`` (m), close at ``F`` (N), lift, hold 0.25 s, outcome."""
        mon, slip = StabilityMonitor(), SlipTracker()
        self._set_arm(q_pre)
        self._hold_fingers(half)
        # the arm is teleported to the start pose: if that already cuts into an item, the
        # approach is blocked before it starts (closing there squeezed whatever the housing
        # or linkage was stuck in: review 38 D3)
        self._detect_collisions()
        start_depth = self._robot_penetration()
        if start_depth > GUARD_DEPTH:
            m = no_close()
            m["approach_stopped_m"] = float(np.linalg.norm(self._tcp()[:3, 3] - T_tcp[:3, 3]))
            m["start_penetration_m"] = float(start_depth)
            m["tcp_from_flange"] = TCP_FROM_FLANGE[2, 3]
            return grasp_outcome(
                m, F, mon, slip, lifted=None, lift_reachable=True, names=self._names
            )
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
        try:
            lift = cartesian_path(T_from, T_up, max(2, self._steps(0.75)), self._q)
        except ValueError:
            lift, lift_ok = [], False
        if lift and m["l_c"] is not None and not mon.unstable:
            z0 = [self._item_pose(i)[2, 3] for i in range(len(self._names))]
            self._grip(F)
            self._move_arm(lift, mon=mon)
            for n in range(self._steps(0.25)):
                self._hold_step()
                if n % 4 == 3 and not self._monitor_items(mon):
                    break
            slip.lift(self._pad_frame(), self._item_pose(held))
            touched = self._touched_items()
            for i in range(len(self._names)):
                rise = self._item_pose(i)[2, 3] - z0[i]
                if all(i in side for side in touched) and rise > 0.5 * self.cfg.lift_height:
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
        with self._grasping():
            m = self._close_at_force(GRIPPER.check_force(force))
        if m["l_c"] is None:
            raise ValueError("press_pad: the pads did not touch the item")
        return {
            "closure_m": m["l_c"] - m["l_g"],
            "predicted_m": m.get("predicted_closure_m", float("nan")),
            "scores": m.get("pad_scores"),
            "k": m.get("pad_k_n_per_m"),
        }

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Free the simulator (idempotent). Uses no module globals: it also runs from
        ``__del__`` at interpreter shutdown, when they may already be None."""
        if not getattr(self, "_closed", True):
            try:  # noqa: SIM105 - contextlib may be None at shutdown
                self._release()
            except Exception:
                pass
            self._closed = True

    def __enter__(self: _B) -> _B:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:  # noqa: SIM105 - contextlib may be None at shutdown
            self.close()
        except Exception:
            pass


@functools.lru_cache(maxsize=8)
def _observation_arm(height: float) -> tuple[np.ndarray, np.ndarray]:
    """(arm joints (6,) rad, T_world_cam (4, 4)) of the observation pose at ``height`` m: the
    same IK problem for every scene, solved once per height (read-only arrays; copy to use)."""
    T_cam = observation_camera_pose(height=height)
    q = ik(flange_from_camera(T_cam), HOME_Q, base=T_WORLD_BASE)
    T = fk(q, base=T_WORLD_BASE) @ CAMERA_FROM_FLANGE
    q.setflags(write=False)
    T.setflags(write=False)
    return q, T
