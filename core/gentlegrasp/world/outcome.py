"""Simulator-neutral grasp evaluation: what a pad presses, whether the item slipped, whether the
simulation stayed physical, and why a grasp ended the way it did.

Both physics backends call these functions; each keeps only its simulator calls.

Frames. ``T_world_tcp`` is the TCP (fingertip level, between the pads): x = closing axis (the
right pad moves along +x, the left along -x), y = across the pads (their width), z = approach.
A pad's inner face lies at ``x = -q_left`` (left) / ``x = +q_right`` (right), ``q`` the finger
joint value (half opening, m), and spans ``|y| <= finger_width / 2``, ``-finger_length <= z <= 0``.

Compliance over the contact patch (:func:`pad_patch`). A grid of ``PATCH_GRID`` points over the
pad face is cast along the closing axis onto the item's surface mesh (first hit from the pad's
side). The pad presses the grid points whose surface lies within ``PATCH_SLACK`` of the pad face
or beyond it (penetrated); points that miss the item (beyond its edges) do not count, so the
patch is the pad rectangle clipped to the item. The pad's stiffness is the **mean of
``k_of_score(s)`` over the pressed points**: the grid is uniform in the pad plane, so this is
the average weighted by the patch area projected onto the pad face -- the area that carries the
pad's normal force -- and the patch acts as springs in parallel (a uniformly pressed patch of
stiffness field k(x) carries ``F = depth * mean(k)``). Averaging stiffness (not the score) is
what the parallel-spring law asks for; the reported score is ``score_of_k(k)``.

Slip (:class:`SlipTracker`). The item's pose is expressed in the *pad frame* (TCP axes, origin
midway between the two pad faces) at first two-pad contact, at rest after closing, and after the
lift. Slip is the displacement of the item's material point at the grasp centre and the item's
rotation, relative to that frame; while closing, the shift along the closing axis that the
compliance explains (each pad sinking ``F / k`` into the item moves the item's centre by
``(F / k_right - F / k_left) / 2``) is subtracted.

Stability (:class:`StabilityMonitor`). A simulation counts as unstable when any item position
or speed is non-finite, an item leaves :data:`SANE_BOX`, moves faster than
:data:`MAX_ITEM_SPEED` / spins faster than :data:`MAX_ITEM_SPIN`, or a measured opening lies
outside ``[0, max_opening]`` (:func:`opening_ok`). Such a grasp is reported as
``"sim_unstable"``, never as a result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..types import (
    SLIP_ROTATION_RAD,
    SLIP_TRANSLATION_M,
    GraspOutcome,
    GripperSpec,
    unexplained_closure,
)
from .catalog import Item, k_of_score, score_of_k
from .transforms import invert

__all__ = [
    "MAX_ITEM_SPEED",
    "MAX_ITEM_SPIN",
    "OPENING_TOL",
    "PATCH_GRID",
    "PATCH_SLACK",
    "SANE_BOX",
    "WORLD_REVISION",
    "WORLD_REVISION_CHANGES",
    "PadPatch",
    "PatchCache",
    "SlipTracker",
    "StabilityMonitor",
    "classify",
    "compliance_shift",
    "grasp_outcome",
    "no_close",
    "opening_ok",
    "pad_frame",
    "pad_patch",
]

#: Revision of the outcome rules (:func:`classify`, :func:`grasp_outcome`) and of the bundled
#: world's physics that both backends build from (this package and the bundled PyBullet and
#: MuJoCo backends). Bump it whenever an attempt run twice could be labelled or measured
#: differently, and say what changed in :data:`WORLD_REVISION_CHANGES`. ``gentlegrasp evaluate
#: grasps`` records it in its manifest (``world_revision``; a manifest without it was written up
#: to 2ca9cd4: revision 1 if begun before a074d35, 2 after) and refuses to resume a folder whose
#: scenes were made at another one (review 41 D1; a finished one is re-summarised, review 42 D1).
#: 1 = before review 38 (a074d35), 2 = since.
WORLD_REVISION = 2
#: What revision N changed against N - 1, in words, for that refusal.
WORLD_REVISION_CHANGES = {
    2: "review 38 (a074d35): MuJoCo's finger linkage is in the finger's compliant contact, "
    "closing on nothing is slipped, a start pose inside an item is unreachable",
}

#: Grid over the pad face: cell centres across its width x along its length (~2.3 mm cells).
PATCH_GRID = (12, 28)
#: A surface point within this distance (m) of the pad face counts as pressed.
PATCH_SLACK = 0.001
#: Axis-aligned box (world, m) every item must stay in: the table (x -1.0..0.6, y -0.6..0.6,
#: top z = 0) with a 0.4 m margin, 1.2 m below the top (an item pushed off the table edge falls
#: at most that far before the grasp ends) to 1.5 m above.
SANE_BOX = (np.array([-1.4, -1.0, -1.2]), np.array([1.0, 1.0, 1.5]))
#: Item speed bounds: nothing in a grasp or a drop into the bin moves faster (m/s, rad/s).
MAX_ITEM_SPEED = 6.0
MAX_ITEM_SPIN = 80.0
#: Tolerance (m) on the physical bounds of a measured opening.
OPENING_TOL = 2.0e-4


# --------------------------------------------------------------------------- patches
@dataclass(frozen=True)
class PadPatch:
    """The part of the item one pad presses.

    Attributes:
        k: area-averaged stiffness (N/m) over the patch.
        score: ``score_of_k(k)``, the score a uniform patch of that stiffness would have.
        mean_score: plain mean of the quantised scores over the patch.
        area: projected patch area (m^2).
        points: number of grid points pressed.
        depth: deepest penetration of the item's surface past the pad face (m, >= 0 = touching).
    """

    k: float
    score: float
    mean_score: float
    area: float
    points: int
    depth: float


def pad_frame(T_world_tcp: np.ndarray, q_left: float, q_right: float) -> np.ndarray:
    """(4, 4) pad frame: TCP axes, origin midway between the left (x = -q_left) and right
    (x = +q_right) pad faces."""
    T = np.array(T_world_tcp, dtype=np.float64, copy=True)
    T[:3, 3] = T[:3, 3] + T[:3, 0] * (q_right - q_left) / 2
    return T


def _tri_cache(item: Item) -> np.ndarray:
    c = item._cache
    if "outcome_tris" not in c:
        c["outcome_tris"] = item.mesh().vertices[item.mesh().faces]  # (T, 3, 3)
    return c["outcome_tris"]


@dataclass(frozen=True)
class _Hits:
    """Where the pad's grid rays meet the item: surface x (TCP frame, m; NaN = miss) of each
    ray, the grid (y, z) (N, 2) and the item pose in the TCP frame."""

    xs: np.ndarray
    yz: np.ndarray
    T_tcp_item: np.ndarray
    cell: float


def _ray_hits(
    item: Item, T_tcp_item: np.ndarray, side: int, g: GripperSpec, grid: tuple[int, int]
) -> _Hits:
    sgn = -1.0 if side == 0 else 1.0
    R, t = T_tcp_item[:3, :3], T_tcp_item[:3, 3]
    hw, L = g.finger_width / 2, g.finger_length
    ys = -hw + (np.arange(grid[0]) + 0.5) * (2 * hw / grid[0])  # cell centres
    zs = -L + (np.arange(grid[1]) + 0.5) * (L / grid[1])
    Y, Z = np.meshgrid(ys, zs, indexing="ij")
    P = np.stack([Y.ravel(), Z.ravel()], 1)  # (N, 2)
    cell = (2 * hw / grid[0]) * (L / grid[1])
    xs = np.full(len(P), np.nan)
    tris = _tri_cache(item) @ R.T + t  # (T, 3, 3) in the TCP frame
    # cull triangles whose (y, z) bounding box misses the pad rectangle, and edge-on ones
    y, z = tris[:, :, 1], tris[:, :, 2]
    keep = (y.max(1) >= -hw) & (y.min(1) <= hw) & (z.max(1) >= -L) & (z.min(1) <= 0.0)
    tr = tris[keep]
    e1 = tr[:, 1, 1:] - tr[:, 0, 1:]
    e2 = tr[:, 2, 1:] - tr[:, 0, 1:]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-14
    tr, e1, e2, det = tr[ok], e1[ok], e2[ok], det[ok]
    if len(det) == 0:
        return _Hits(xs, P, T_tcp_item, cell)
    a, b, c = tr[:, 0], tr[:, 1], tr[:, 2]
    d = P[:, None, :] - a[None, :, 1:]  # (N, T, 2)
    u = (d[..., 0] * e2[None, :, 1] - d[..., 1] * e2[None, :, 0]) / det
    v = (e1[None, :, 0] * d[..., 1] - e1[None, :, 1] * d[..., 0]) / det
    inside = (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9)
    x = a[None, :, 0] + u * (b[None, :, 0] - a[None, :, 0]) + v * (c[None, :, 0] - a[None, :, 0])
    # first hit from the pad's side: the left pad looks along +x (smallest x), the right along -x
    first = np.where(inside, sgn * x, -np.inf).max(1) * sgn
    xs = np.where(np.isfinite(first), first, np.nan)
    return _Hits(xs, P, T_tcp_item, cell)


def _patch_from_hits(item: Item, hits: _Hits, side: int, q: float, slack: float) -> PadPatch | None:
    hit = np.isfinite(hits.xs)
    if not hit.any():
        return None
    sgn = -1.0 if side == 0 else 1.0
    pen = np.where(hit, sgn * (hits.xs - sgn * q), -np.inf)  # > 0: surface past the pad face
    pmax = float(pen.max())
    thr = -slack if pmax >= 0 else pmax - slack
    pressed = pen >= thr
    pts = np.column_stack([hits.xs[pressed], hits.yz[pressed]])  # TCP frame
    R, t = hits.T_tcp_item[:3, :3], hits.T_tcp_item[:3, 3]
    s = item.stiffness_at((pts - t) @ R)  # item frame
    k = float(np.mean(k_of_score(s)))
    return PadPatch(
        k=k,
        score=float(score_of_k(k)),
        mean_score=float(np.mean(s)),
        area=float(pressed.sum() * hits.cell),
        points=int(pressed.sum()),
        depth=pmax,
    )


def pad_patch(
    item: Item,
    T_world_item: np.ndarray,
    T_world_tcp: np.ndarray,
    side: int,
    q: float,
    *,
    gripper: GripperSpec | None = None,
    grid: tuple[int, int] = PATCH_GRID,
    slack: float = PATCH_SLACK,
) -> PadPatch | None:
    """Stiffness of what pad ``side`` (0 = left, 1 = right, face at joint value ``q`` m) presses
    on ``item`` at ``T_world_item`` (see module docs); None when no grid ray hits the item."""
    T_tcp_item = invert(np.asarray(T_world_tcp, dtype=np.float64)) @ np.asarray(
        T_world_item, dtype=np.float64
    )
    hits = _ray_hits(item, T_tcp_item, side, gripper or GripperSpec(), grid)
    return _patch_from_hits(item, hits, side, q, slack)


class PatchCache:
    """Memo of :func:`pad_patch`: the rays' hits are kept per item, pad and item pose relative
    to the TCP (quantised to ``pos_q`` m / ``rot_q`` rad), so a closing pad (only ``q``
    changing) costs one threshold and one field look-up per call; an item that keeps moving
    relative to the pads is re-cast at most every ``every`` calls (bounded cost per step)."""

    def __init__(
        self,
        gripper: GripperSpec | None = None,
        *,
        pos_q: float = 2.5e-4,
        rot_q: float = 0.005,
        every: int = 8,
    ) -> None:
        self.gripper = gripper or GripperSpec()
        self.pos_q, self.rot_q, self.every = pos_q, rot_q, every
        self._hits: dict[tuple, _Hits] = {}
        self._patch: dict[tuple, PadPatch | None] = {}
        self._last: dict[tuple, tuple[tuple, int]] = {}  # (item, side) -> (key, calls since)

    def clear(self) -> None:
        """Forget every memo: a backend calls this at the start of each grasp so an outcome
        never depends on the grasps that ran before it (paired, resumable evaluations)."""
        self._hits.clear()
        self._patch.clear()
        self._last.clear()

    def get(
        self, item: Item, T_world_item: np.ndarray, T_world_tcp: np.ndarray, side: int, q: float
    ) -> PadPatch | None:
        T_rel = invert(np.asarray(T_world_tcp, dtype=np.float64)) @ np.asarray(T_world_item)
        if not np.all(np.isfinite(T_rel)):
            return None
        key = (
            item.name,
            side,
            *np.round(T_rel[:3, 3] / self.pos_q).astype(int).tolist(),
            *np.round(T_rel[:3, :3].ravel() / self.rot_q).astype(int).tolist(),
        )
        if len(self._hits) > 512:
            self.clear()
        if key not in self._hits:
            # an item moving relative to the pads (sliding, tumbling) is re-cast at most every
            # ``every`` calls; in between its last patch geometry is used
            last = self._last.get((item.name, side))
            if last is not None and last[1] < self.every and last[0] in self._hits:
                self._last[(item.name, side)] = (last[0], last[1] + 1)
                key = last[0]
            else:
                self._hits[key] = _ray_hits(item, T_rel, side, self.gripper, PATCH_GRID)
                self._last[(item.name, side)] = (key, 0)
        pkey = (*key, round(q / (self.pos_q / 5)))
        if pkey not in self._patch:
            self._patch[pkey] = _patch_from_hits(item, self._hits[key], side, q, PATCH_SLACK)
        return self._patch[pkey]


# --------------------------------------------------------------------------- slip
def _rot_angle(R: np.ndarray) -> float:
    c = (np.trace(R) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


@dataclass
class SlipTracker:
    """Item pose relative to the pads at first contact, at rest and after the lift.

    ``anchor`` is the material point (item frame) at the pad frame's origin at first contact.
    """

    T_rel_contact: np.ndarray | None = None
    T_rel_rest: np.ndarray | None = None
    T_rel_lift: np.ndarray | None = None
    anchor: np.ndarray | None = None
    _notes: dict = field(default_factory=dict)

    @staticmethod
    def relative(T_pad: np.ndarray, T_world_item: np.ndarray) -> np.ndarray:
        return invert(np.asarray(T_pad, dtype=np.float64)) @ np.asarray(T_world_item)

    def contact(self, T_pad: np.ndarray, T_world_item: np.ndarray) -> None:
        """Record the pose at first two-pad contact."""
        self.T_rel_contact = self.relative(T_pad, T_world_item)
        self.anchor = invert(self.T_rel_contact)[:3, 3]  # pad-frame origin in the item frame

    def rest(self, T_pad: np.ndarray, T_world_item: np.ndarray) -> None:
        self.T_rel_rest = self.relative(T_pad, T_world_item)

    def lift(self, T_pad: np.ndarray, T_world_item: np.ndarray) -> None:
        self.T_rel_lift = self.relative(T_pad, T_world_item)

    def _shift(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        pa = A[:3, :3] @ self.anchor + A[:3, 3]
        pb = B[:3, :3] @ self.anchor + B[:3, 3]
        return pb - pa

    def close_slip(self, compliance_shift_x: float = 0.0) -> tuple[float, float] | None:
        """(translation m, rotation rad) from first contact to rest, the along-axis shift the
        compliance explains (``compliance_shift_x`` m, pad-frame x) subtracted."""
        if self.T_rel_contact is None or self.T_rel_rest is None:
            return None
        d = self._shift(self.T_rel_contact, self.T_rel_rest)
        d[0] -= compliance_shift_x
        R = self.T_rel_contact[:3, :3].T @ self.T_rel_rest[:3, :3]
        return float(np.linalg.norm(d)), _rot_angle(R)

    def lift_slip(self) -> tuple[float, float] | None:
        """(translation m, rotation rad) from rest to the end of the lift."""
        if self.T_rel_rest is None or self.T_rel_lift is None:
            return None
        d = self._shift(self.T_rel_rest, self.T_rel_lift)
        R = self.T_rel_rest[:3, :3].T @ self.T_rel_lift[:3, :3]
        return float(np.linalg.norm(d)), _rot_angle(R)


def compliance_shift(force: float, k_left: float | None, k_right: float | None) -> float:
    """Pad-frame x shift (m) of the item's centre that the pads sinking in explains:
    ``(F / k_right - F / k_left) / 2`` (0 when a stiffness is unknown)."""
    if not k_left or not k_right:
        return 0.0
    return 0.5 * (force / k_right - force / k_left)


# --------------------------------------------------------------------------- stability
def opening_ok(opening: float | None, max_opening: float) -> bool:
    """A measured opening (m) is physical: finite and within [0, max_opening] (+- OPENING_TOL)."""
    if opening is None:
        return True
    return bool(math.isfinite(opening) and -OPENING_TOL <= opening <= max_opening + OPENING_TOL)


@dataclass
class StabilityMonitor:
    """Collects the worst item state seen during a grasp (see module docs)."""

    unstable: bool = False
    detail: str = ""
    max_speed: float = 0.0
    max_spin: float = 0.0

    def check(
        self,
        positions: np.ndarray,
        lin_vel: np.ndarray | None = None,
        ang_vel: np.ndarray | None = None,
    ) -> bool:
        """Check items' positions (N, 3) m and velocities (N, 3) m/s, rad/s; returns whether
        everything is still sane (records the first problem)."""
        if self.unstable:
            return False
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        problem = ""
        if not np.all(np.isfinite(p)):
            problem = "non-finite item position"
        elif np.any(p < SANE_BOX[0]) or np.any(p > SANE_BOX[1]):
            i = int(np.where((p < SANE_BOX[0]).any(1) | (p > SANE_BOX[1]).any(1))[0][0])
            problem = f"item {i} left the workspace at {np.round(p[i], 3).tolist()} m"
        for name, v, bound in (
            ("speed", lin_vel, MAX_ITEM_SPEED),
            ("spin", ang_vel, MAX_ITEM_SPIN),
        ):
            if problem or v is None:
                continue
            a = np.asarray(v, dtype=np.float64).reshape(-1, 3)
            if not np.all(np.isfinite(a)):
                problem = f"non-finite item {name}"
                continue
            n = np.linalg.norm(a, axis=1)
            top = float(n.max()) if len(n) else 0.0
            if name == "speed":
                self.max_speed = max(self.max_speed, top)
            else:
                self.max_spin = max(self.max_spin, top)
            if top > bound:
                problem = f"item {name} {top:.3g} beyond {bound:g}"
        if problem:
            self.unstable, self.detail = True, problem
        return not self.unstable

    def check_opening(self, name: str, opening: float | None, max_opening: float) -> bool:
        """Record an opening (m) outside the physical bounds as unstable."""
        if not self.unstable and not opening_ok(opening, max_opening):
            self.unstable = True
            self.detail = f"{name} = {opening!r} m outside [0, {max_opening}]"
        return not self.unstable


# --------------------------------------------------------------------------- reasons
def classify(
    *,
    l_c: float | None,
    held_at_rest: bool,
    lifted: bool,
    close_slip: tuple[float, float] | None,
    unstable: bool,
    lift_reachable: bool = True,
    approach_blocked: bool = False,
    closure_unexplained: bool = False,
) -> str:
    """The outcome's reason (:data:`gentlegrasp.types.OUTCOME_REASONS`), first cause first:
    ``sim_unstable`` > ``unreachable`` (no two-pad contact because the guarded approach was
    blocked by an item) > ``no_contact`` (no two-pad contact) > ``unreachable`` (lift path out
    of reach) > ``ok`` (lifted and held) > ``slipped`` (moved beyond the slip thresholds while
    closing, closed by more than the compliance explains or completely, on nothing:
    ``closure_unexplained``, :func:`gentlegrasp.types.unexplained_closure`; or lost both-pad
    contact before the lift) > ``dropped`` (held at rest, lost in the lift)."""
    if unstable:
        return "sim_unstable"
    if l_c is None:
        return "unreachable" if approach_blocked else "no_contact"
    if not lift_reachable:
        return "unreachable"
    if lifted:
        return "ok"
    slid = close_slip is not None and (
        close_slip[0] > SLIP_TRANSLATION_M or close_slip[1] > SLIP_ROTATION_RAD
    )
    if slid or closure_unexplained or not held_at_rest:
        return "slipped"
    return "dropped"


def no_close() -> dict:
    """The close report of a grasp that never closed (its approach went unstable)."""
    return {"l_c": None, "l_g": None, "item": None, "held_at_rest": False}


def grasp_outcome(
    m: dict,
    force: float,
    mon: StabilityMonitor,
    slip: SlipTracker,
    *,
    lifted: int | None,
    lift_reachable: bool,
    names: list[str],
    max_opening: float | None = None,
) -> GraspOutcome:
    """The :class:`GraspOutcome` of one grasp from a backend's close report ``m`` (keys of
    :func:`gentlegrasp.world.physics.close_report` plus ``held_at_rest``), the stability
    monitor, the slip tracker and the lift's result (item index lifted and held, or None).

    Openings outside ``[0, max_opening]`` or ``l_g > l_c`` mark the simulation unstable; an
    unstable grasp reports no openings, slip or predicted closure (never a result). Values
    within :data:`OPENING_TOL` of a bound are clipped onto it."""
    cap = GripperSpec().max_opening if max_opening is None else max_opening
    m = dict(m)
    l_c, l_g = m.pop("l_c"), m.pop("l_g")
    mon.check_opening("l_c", l_c, cap)
    mon.check_opening("l_g", l_g, cap)
    if not mon.unstable and l_c is not None and l_g is not None and l_g > l_c + OPENING_TOL:
        mon.unstable, mon.detail = True, f"l_g = {l_g} m exceeds l_c = {l_c} m"
    k = m.get("pad_k_n_per_m") or (None, None)
    cs = slip.close_slip(compliance_shift(force, k[0], k[1]))
    ls = slip.lift_slip()
    held_at_rest = bool(m.get("held_at_rest"))
    unexplained = (
        l_c is not None
        and l_g is not None
        and unexplained_closure(
            float(np.clip(l_c, 0.0, cap)),
            float(np.clip(l_g, 0.0, max(0.0, min(l_c, cap)))),
            m.get("predicted_closure_m"),
        )
    )
    reason = classify(
        l_c=l_c,
        held_at_rest=held_at_rest,
        lifted=lifted is not None,
        close_slip=cs,
        unstable=mon.unstable,
        lift_reachable=lift_reachable,
        approach_blocked=m.get("approach_stopped_m") is not None,
        closure_unexplained=unexplained,
    )
    m["max_item_speed_m_s"] = mon.max_speed
    m["max_item_spin_rad_s"] = mon.max_spin
    if mon.unstable:
        m["detail"] = f"sim unstable: {mon.detail}"
    elif not lift_reachable and l_c is not None:
        m["detail"] = "lift out of reach"
    elif reason == "unreachable" and "start_penetration_m" in m:
        m["detail"] = (
            f"approach blocked: the start pose, {m['approach_stopped_m'] * 1000:.0f} mm above the"
            f" grasp pose, already cuts {m['start_penetration_m'] * 1000:.0f} mm into an item"
        )
    elif reason == "unreachable":
        m["detail"] = (
            f"approach blocked: the robot pressed an item {m['approach_stopped_m'] * 1000:.0f} mm"
            " short of the grasp pose"
        )
    held = m.get("item")
    name = names[held] if held is not None and 0 <= held < len(names) else None
    if reason == "sim_unstable":
        l_c = l_g = None
        cs = ls = None
    elif l_c is not None:
        l_c = float(np.clip(l_c, 0.0, cap))
        l_g = float(np.clip(l_g, 0.0, l_c))
    success = reason == "ok"
    return GraspOutcome(
        success,
        lifted if success else None,
        l_c,
        l_g,
        force,
        m,
        predicted_closure=m.get("predicted_closure_m") if l_c is not None else None,
        slip_close=None if cs is None else cs[0],
        slip_close_rot=None if cs is None else cs[1],
        slip_lift=None if ls is None else ls[0],
        slip_lift_rot=None if ls is None else ls[1],
        dropped=held_at_rest and reason == "dropped",
        reason=reason,
        item_name=name,
    )
