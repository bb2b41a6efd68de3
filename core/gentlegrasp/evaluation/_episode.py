"""One evaluation scene: the single-item protocol (§4.2, Tables 2/3) and the clutter episode
(§5.2, Table 4).

Both talk to the Protocols only. A :class:`Stages` bundle holds what a worker built once
(backend, estimators, scorers) and how to make a scene's sensor (seeded per scene, so every
scorer sees the same noisy capture).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..metrics import mean_of_stiffness
from ..pipeline import StageCalls, px_per_m
from ..preprocess import inpaint_depth
from ..protocols import Backend, GraspScorer, Sensor, StiffnessEstimator
from ..types import (
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    SceneSpec,
    SceneState,
    StiffnessMap,
)

__all__ = [
    "Stages",
    "attempt_record",
    "execute_attempt",
    "executed_grasp",
    "grasp_mean_of_stiffness",
    "run_clutter_episode",
    "run_single_scene",
]

#: Reason recorded when the scorer returned no candidate (nothing was executed).
NO_GRASP = "no_grasp"
#: Reason recorded when ``backend.execute`` raised (the message is kept in ``error``).
BACKEND_ERROR = "backend_error"


def execute_attempt(
    b: Backend, c: GraspCandidate, force: float, calls: StageCalls | None = None
) -> tuple[GraspOutcome | None, str | None]:
    """``b.execute(c)``; an exception raised inside the backend becomes a recorded failed
    attempt (``backend_error``) instead of ending a long run. A return that is not a
    :class:`GraspOutcome` is the backend's bug, not an outcome: the one-line
    :class:`~gentlegrasp.errors.StageError` of ``gentlegrasp run`` (``calls``' name of the
    ``"backend"`` stage, ``execute() returned dict, expected GraspOutcome``, exit status 1), and
    so is a ``SystemExit`` raised in it (``... failed in backend.execute(): SystemExit: 0``)."""
    calls = StageCalls() if calls is None else calls
    try:
        outcome = b.execute(c, force=force)
    except Exception as e:  # noqa: BLE001 - a backend's failure is data here, not a crash
        return None, f"{type(e).__name__}: {e}"[:500]
    except SystemExit as e:  # not a failed grasp: the backend's bug, as in `run` (exit 1)
        raise calls.failure("backend", "backend.execute()", e) from e
    return calls.expect("backend", "execute()", outcome, GraspOutcome), None


@dataclass
class Stages:
    """What one scene needs.

    Attributes:
        backend: the world (reset deterministically for a seed).
        make_sensor: ``make_sensor(seed) -> Sensor``: a fresh sensor whose noise is seeded by
            the scene seed (the k-th capture uses ``(seed, k)``).
        estimators: label -> estimator (None = the scorer gets no stiffness map).
        scorers: label -> scorer.
        row_scorers: (estimator label, scorer label) -> the scorer of that row, an instance of
            its own (``evaluate grasps`` builds one per row, so that nothing a scorer keeps
            crosses rows); a row without an entry uses ``scorers[label]``.
        scorer_factories: label -> the scorer's registered factory, whose declared attributes
            (``needs_stiffness``) the clutter runner reads; a label without one is judged by
            the built scorer alone.
        gripper: the gripper the scorers plan for.
        force: grip force, newtons.
        inpaint_iterations: depth inpainting iterations (0 = no inpainting).
        calls: the stage calls and the checks of their returns (as in ``gentlegrasp run``):
            keys ``"backend"``, ``"sensor"``, ``("estimator", label)``, ``("scorer", label)``.
            A failing stage stops the evaluation with its one-line error; only an exception
            inside ``backend.execute`` is recorded as a failed attempt (``backend_error``).
    """

    backend: Backend
    make_sensor: Callable[[int], Sensor]
    estimators: dict[str, StiffnessEstimator | None]
    scorers: dict[str, GraspScorer]
    gripper: GripperSpec
    row_scorers: dict[tuple[str, str], GraspScorer] = field(default_factory=dict)
    scorer_factories: dict[str, Any] = field(default_factory=dict)
    force: float = 62.5
    inpaint_iterations: int = 100
    calls: StageCalls = field(default_factory=StageCalls)

    def reset(self, scene: SceneSpec | SceneState) -> SceneState:
        """``backend.reset(scene)``, called and checked."""
        return self.calls.reset("backend", self.backend, scene)

    def capture(self, sensor: Sensor) -> Frame:
        """``sensor.capture(backend)``, called and checked."""
        return self.calls.capture("sensor", sensor, self.backend)

    def estimate(self, label: str, frame: Frame) -> StiffnessMap | None:
        """Estimator ``label``'s map of ``frame`` (None for the label without an estimator)."""
        est = self.estimators[label]
        return None if est is None else self.calls.estimate(("estimator", label), est, frame)

    def score(
        self, label: str, frame: Frame, stiffness: StiffnessMap | None, estimator: str
    ) -> list[GraspCandidate]:
        """Scorer ``label``'s checked candidates in the row of ``estimator``."""
        scorer = self.row_scorers.get((estimator, label))
        scorer = self.scorers[label] if scorer is None else scorer
        return self.calls.score(("scorer", label), scorer, frame, stiffness, self.gripper)

    def preprocess(self, frame: Frame) -> Frame:
        """Paper §5: inpaint missing depth before the estimator and scorer see the frame."""
        if self.inpaint_iterations <= 0:
            return frame
        return frame.replace(depth=inpaint_depth(frame.depth, iterations=self.inpaint_iterations))


def executed_grasp(c: GraspCandidate, frame: Frame) -> GraspCandidate:
    """``c`` as the backend executes it, in the image: the pixel of its ``pose_world``'s
    origin (projected with the frame's intrinsics, rounded half up as the bundled scorers
    round their sub-pixel centres, kept inside the image), the closing angle of its x axis in
    the image plane (modulo pi) and its camera depth; ``c`` itself without ``pose_world``.

    Eqs 13-14 and the target item are measured here, not at the claimed ``row``/``col``/
    ``angle``/``depth``, which need only lie within the pose tolerance of the executed grasp
    (:data:`gentlegrasp.pipeline.POSE_TOL_M`): a scorer gains nothing by claiming a stiffer
    pixel next to the one it executes. For the bundled scorers both are the same pixel."""
    if c.pose_world is None:
        return c
    T = frame.T_world_cam
    R_t = T[:3, :3].T
    p = R_t @ (c.pose_world[:3, 3] - T[:3, 3])  # the origin in the camera frame
    x_axis = R_t @ c.pose_world[:3, 0]
    K = frame.intrinsics
    H, W = frame.shape
    depth = float(p[2])
    if not depth > 0:
        return c
    col = math.floor(K.fx * float(p[0]) / depth + K.cx + 0.5)
    row = math.floor(K.fy * float(p[1]) / depth + K.cy + 0.5)
    angle = math.atan2(float(x_axis[1]), float(x_axis[0])) % math.pi
    return GraspCandidate(
        row=min(max(row, 0), H - 1),
        col=min(max(col, 0), W - 1),
        angle=0.0 if angle >= math.pi else angle,
        opening=c.opening,
        depth=depth,
        score=c.score,
        pose_world=c.pose_world,
    )


def grasp_mean_of_stiffness(
    candidate: GraspCandidate, frame: Frame, gripper: GripperSpec
) -> float | None:
    """Eqs 13-14 for ``candidate`` on the frame's ground-truth stiffness map (None without one);
    pass the :func:`executed_grasp` to measure what a backend executed."""
    if frame.stiffness_gt is None:
        return None
    return mean_of_stiffness(
        candidate,
        frame.stiffness_gt,
        px_per_m=px_per_m(frame, candidate.depth),
        finger_width=gripper.finger_width,
    )


def _mm(x: float | None) -> float | None:
    return None if x is None else 1000.0 * float(x)


def _target_item(frame: Frame, c: GraspCandidate, state: SceneState) -> str | None:
    """The item under the grasp centre in the segmentation image (labels are item index + 1)."""
    if frame.segmentation is None:
        return None
    H, W = frame.shape
    r, col = min(max(int(c.row), 0), H - 1), min(max(int(c.col), 0), W - 1)
    lab = int(frame.segmentation[r, col])
    return state.items[lab - 1].name if 1 <= lab <= len(state.items) else None


def attempt_record(
    c: GraspCandidate | None,
    outcome: GraspOutcome | None,
    frame: Frame,
    state: SceneState,
    gripper: GripperSpec,
    error: str | None = None,
) -> dict[str, Any]:
    """The per-attempt numbers (lengths in mm, deformation in percent; None = not defined).
    ``error``: the backend raised while executing ``c`` (reason ``backend_error``; ``grasp``
    records what was asked for, ``mean_of_stiffness`` stays None: nothing was executed)."""
    done = executed_grasp(c, frame) if c is not None else None  # eqs 13-14 measure this grasp
    target = _target_item(frame, done, state) if done is not None else None
    rec: dict[str, Any] = {
        "item": None,
        "target_item": target,
        "success": False,
        "slipped": False,
        "slipped_closing": False,
        "slipped_lift": False,
        "closure_unexplained": False,
        "dropped": False,
        "reason": NO_GRASP,
        "l_c_mm": None,
        "l_g_mm": None,
        "predicted_closure_mm": None,
        "deformation_rate_pct": None,
        "slip_close_mm": None,
        "slip_lift_mm": None,
        "mean_of_stiffness": None,
        "grasp": None,
    }
    if c is None:
        return rec
    if error is None:  # a grasp the backend raised on was not executed: no eqs 13-14 credit
        rec["mean_of_stiffness"] = grasp_mean_of_stiffness(done, frame, gripper)
    rec["grasp"] = {
        "row": int(c.row),
        "col": int(c.col),
        "angle_deg": round(math.degrees(c.angle), 4),
        "opening_mm": round(1000.0 * c.opening, 4),
        "depth_m": round(float(c.depth), 6),
        "score": float(c.score),
    }
    if error is not None:
        rec.update(reason=BACKEND_ERROR, error=error)
    if outcome is None:
        return rec
    rec.update(
        item=outcome.item_name or target,
        success=bool(outcome.success),
        slipped=bool(outcome.slipped),
        slipped_closing=bool(outcome.slipped_closing),
        slipped_lift=bool(outcome.slipped_lift),
        closure_unexplained=bool(outcome.closure_unexplained),
        dropped=bool(outcome.dropped),
        reason=outcome.reason,
        l_c_mm=_mm(outcome.l_c),
        l_g_mm=_mm(outcome.l_g),
        predicted_closure_mm=_mm(outcome.predicted_closure),
        deformation_rate_pct=outcome.deformation_rate,
        slip_close_mm=_mm(outcome.slip_close),
        slip_lift_mm=_mm(outcome.slip_lift),
    )
    return rec


def _cand_key(c: GraspCandidate) -> tuple:
    pose = c.pose_world.tobytes() if c.pose_world is not None else b""
    return (c.row, c.col, c.angle, c.opening, c.depth, pose)


def run_single_scene(
    stages: Stages, spec: SceneSpec, *, keep_images: bool = False
) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """The single-item protocol on one scene: one capture, every estimator, every scorer, and
    each chosen grasp executed on the freshly reset scene.

    Every (estimator, scorer) sees the same capture; the scene is reset from ``spec`` before
    each execution (deterministic for a seed). A grasp identical to one already executed in this
    scene (e.g. FGE under several estimators) reuses that outcome (``reused_outcome``).

    Returns ``(records, images)``: one record per (estimator, scorer), in that order, and, with
    ``keep_images``, the arrays of the Figure-6 sheet (preprocessed depth, segmentation,
    ground-truth and estimated stiffness).
    """
    b = stages.backend
    state = stages.reset(spec)
    frame = stages.capture(stages.make_sensor(spec.seed))
    pp = stages.preprocess(frame)
    records: list[dict[str, Any]] = []
    done: dict[tuple, tuple[GraspOutcome | None, str | None]] = {}
    images: dict[str, Any] | None = _images(pp, frame) if keep_images else None
    for est_label in stages.estimators:
        t0 = time.perf_counter()
        S = stages.estimate(est_label, pp)
        if images is not None and S is not None:
            images[f"est/{est_label}"] = S.values
        t_est = time.perf_counter() - t0
        for sc_label in stages.scorers:
            t1 = time.perf_counter()
            cands = stages.score(sc_label, pp, S, est_label)
            c = cands[0] if cands else None
            outcome, reused, error = None, False, None
            if c is not None:
                key = _cand_key(c)
                if key in done:
                    (outcome, error), reused = done[key], True
                else:
                    stages.reset(spec)
                    outcome, error = execute_attempt(b, c, stages.force, stages.calls)
                    done[key] = (outcome, error)
            rec = attempt_record(c, outcome, frame, state, stages.gripper, error)
            rec.update(
                estimator=est_label,
                scorer=sc_label,
                attempt=0,
                item=rec["item"] or state.items[0].name,
                reused_outcome=reused,
                seconds=round(time.perf_counter() - t1 + t_est, 4),
            )
            t_est = 0.0
            records.append(rec)
    return records, images


def _images(pp: Frame, frame: Frame) -> dict[str, Any]:
    out: dict[str, Any] = {"depth": pp.depth, "fx": np.float64(frame.intrinsics.fx)}
    if frame.segmentation is not None:
        out["segmentation"] = frame.segmentation
    if frame.stiffness_gt is not None:
        out["stiffness_gt"] = frame.stiffness_gt
    return out


#: A candidate this close to a grasp that failed on the unchanged scene is the same grasp
#: again (pixels, radians): :func:`pick_untried` passes over it.
SAME_GRASP_PX = 8
SAME_GRASP_RAD = np.radians(15.0)
#: How often one grasp may fail on an unchanged scene before the loop stops trying it.
SAME_GRASP_TRIES = 2


def pick_untried(
    cands: list[GraspCandidate], failed: list[GraspCandidate]
) -> GraspCandidate | None:
    """The best candidate that has failed least often on this unchanged scene (``failed``: the
    grasps that failed since the scene last changed; the same grasp is within
    :data:`SAME_GRASP_PX` pixels and :data:`SAME_GRASP_RAD`, angles modulo pi), or None when
    every candidate already failed :data:`SAME_GRASP_TRIES` times (the attempt is then recorded
    as ``no_grasp`` and nothing is executed). A failed grasp may nudge the items, so it gets one
    retry after the other candidates; without the limit the clutter loop would repeat a grasp
    that fails on a scene it leaves unchanged (a blocked approach, a miss) up to the cap."""
    best, best_n = None, SAME_GRASP_TRIES
    for c in cands:
        n = sum(
            abs(c.row - f.row) <= SAME_GRASP_PX
            and abs(c.col - f.col) <= SAME_GRASP_PX
            and abs((c.angle - f.angle + np.pi / 2) % np.pi - np.pi / 2) <= SAME_GRASP_RAD
            for f in failed
        )
        if n == 0:
            return c
        if n < best_n:
            best, best_n = c, n
    return best


def run_clutter_episode(
    stages: Stages,
    spec: SceneSpec,
    estimator: str,
    scorer: str,
    *,
    cap: int,
    keep_images: bool = False,
) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, Any] | None]:
    """The clutter protocol (§5.2) for one (estimator, scorer) from the initial scene ``spec``:
    capture -> preprocess -> estimate -> score -> execute, until the bin is empty or ``cap``
    attempts were made. A grasp that failed is not tried again while the scene is unchanged:
    the best other candidate is (:func:`pick_untried`).

    After each executed attempt the scene is read back (``backend.state()``); a lifted item is
    removed, and so is every item that left the bin (counted as removed, not picked); when
    something was removed the backend is reset to the remaining items at their poses.

    Returns ``(records, episode, images)``: one record per attempt (with ``items_before``,
    ``picked`` and ``fell_out``), the episode summary (initial, picked, fell-out and left item
    names, attempts, whether the cap was reached) and, with ``keep_images``, the Figure-6 arrays
    of the first capture.
    """
    from ..world import item_in_bin

    b = stages.backend
    state_fn = getattr(b, "state", None)
    if not callable(state_fn):
        raise ValueError(
            f"clutter mode needs a backend with state() (the scene read back after a grasp); "
            f"{type(b).__name__} has none"
        )
    state = stages.reset(spec)
    initial = [it.name for it in state.items]
    sensor = stages.make_sensor(spec.seed)
    records: list[dict[str, Any]] = []
    picked: list[str] = []
    fell: list[str] = []
    images: dict[str, Any] | None = None
    failed_here: list[GraspCandidate] = []  # failed grasps since the scene last changed
    while state.items and len(records) < cap:
        t0 = time.perf_counter()
        frame = stages.capture(sensor)
        pp = stages.preprocess(frame)
        S = stages.estimate(estimator, pp)
        if keep_images and images is None:
            images = _images(pp, frame)
            if S is not None:
                images[f"est/{estimator}"] = S.values
        cands = stages.score(scorer, pp, S, estimator)
        c = pick_untried(cands, failed_here)
        outcome, error = (
            execute_attempt(b, c, stages.force, stages.calls) if c is not None else (None, None)
        )
        rec = attempt_record(c, outcome, frame, state, stages.gripper, error)
        if c is not None and not (outcome is not None and outcome.success):
            failed_here.append(c)
        removed_picked: list[str] = []
        removed_out: list[str] = []
        items_before = len(state.items)
        if outcome is not None or error is not None:
            after = stages.calls.expect(
                "backend",
                "state()",
                stages.calls.call("backend", "backend.state()", state_fn),
                SceneState,
            )
            drop: set[int] = set()
            if outcome is not None and outcome.success and outcome.lifted_item is not None:
                drop.add(int(outcome.lifted_item))
                removed_picked.append(after.items[int(outcome.lifted_item)].name)
            for j, it in enumerate(after.items):
                if j not in drop and not item_in_bin(it.name, it.pose):
                    drop.add(j)
                    removed_out.append(it.name)
            state = SceneState(
                mode=after.mode,
                items=tuple(it for j, it in enumerate(after.items) if j not in drop),
                seed=after.seed,
                backend=after.backend,
            )
            if (drop or error is not None) and state.items:
                state = stages.reset(state)  # after an error: a clean world at the read-back poses
            if drop:
                failed_here.clear()  # a changed scene: earlier failures say nothing more
        picked += removed_picked
        fell += removed_out
        rec.update(
            estimator=estimator,
            scorer=scorer,
            attempt=len(records),
            items_before=items_before,
            picked=removed_picked,
            fell_out=removed_out,
            reused_outcome=False,
            seconds=round(time.perf_counter() - t0, 4),
        )
        records.append(rec)
    episode = {
        "estimator": estimator,
        "scorer": scorer,
        "initial": initial,
        "picked": picked,
        "fell_out": fell,
        "left": [it.name for it in state.items],
        "attempts": len(records),
        "failed_attempts": sum(not r["success"] for r in records),
        "reached_cap": bool(state.items) and len(records) >= cap,
    }
    return records, episode, images
