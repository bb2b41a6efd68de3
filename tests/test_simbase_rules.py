"""The two-pad rules of :mod:`gentlegrasp.world.simbase`, run in a scripted world (a
:class:`SimBackend` whose hooks are a few lines of bookkeeping, no simulator) so that each case
takes milliseconds and its contacts are exactly what the case says.

* Lift success (docs/world.md, ``execute`` step 5): the grasp succeeds "if an item rose by more
  than half the lift and both pads still touch it" (review 24 D1).
* ``held_at_rest`` (docs/world.md, "Reasons"): both pads still touch the held item when the
  fingers have come to rest; otherwise the unlifted grasp "lost two-pad contact before the
  lift" (``slipped``), while one held at rest and lost during the lift is ``dropped`` with
  ``dropped = True`` (review 24 D2).

The expected values below come from those sentences applied to the scripted contacts, not from
the code under test. The real backends' contact queries are tested in their own files; the
pinned grasps (tests/test_simbase_pin.py) only ever have both pads on the item or neither.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from gentlegrasp.types import GraspCandidate, ItemPose, SceneState
from gentlegrasp.world import make_pose
from gentlegrasp.world.robot import finger_joint_range
from gentlegrasp.world.simbase import SimBackend

#: TCP pose for a top-down grasp closing along world y (as in tests/test_simbase_pin.py)
R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: the grasp point (m, world): the workspace centre, 50 mm above the table
GRASP_AT = (0.0, 0.0, 0.05)
#: the held item's width across the pads (m) and how far each pad sinks in at rest (m)
WIDTH = 0.06
SINK = 0.001
#: each pad's compliance info while it touches: (k N/m, score, patch points)
PAD_INFO = (8000.0, 0.3, 9)
LIFT = 0.15


@dataclass
class Cfg:
    observation_height: float = 0.5
    lift_height: float = LIFT
    close_steps: int = 200


@dataclass
class Script:
    """What the scripted world does in one grasp."""

    #: the pads' item contacts when the fingers have stopped (``_end_close``); None: both pads
    #: on item 0 (the held one)
    end_contacts: list[list[tuple[int, float]]] | None = None
    #: which items each pad touches after the lift (``_touched_items``)
    touched: list[set[int]] = field(default_factory=lambda: [{0}, {0}])
    #: the held item rises by this fraction of the arm's rise during the lift
    carry: float = 1.0


class ScriptedWorld(SimBackend):
    """Items are poses; the arm is its joints; the fingers close 1 mm per step and item 0 stops
    them at :data:`WIDTH` - 2 :data:`SINK` (each pad touches it once the opening is at most
    :data:`WIDTH`, penetration (WIDTH - opening) / 2); after ``_grip`` item 0 follows the TCP's
    rise times ``script.carry``. Contacts at rest and after the lift are the script's."""

    name = "scripted"

    def __init__(self, script: Script) -> None:
        super().__init__(Cfg())
        self.script = script
        self._poses: list[np.ndarray] = []
        self._fingers = (0.07, 0.07)
        self._closing = False
        self._grip_from: tuple[float, np.ndarray] | None = None

    # world
    def _build(self, mode: str, items: list[ItemPose]) -> None:
        self._mode = mode
        self._names = [it.name for it in items]
        self._poses = [np.array(it.pose, dtype=np.float64) for it in items]

    def _has_scene(self) -> bool:
        return bool(self._names)

    def _set_item_pose(self, i: int, T_world_item: np.ndarray) -> None:
        self._poses[i] = np.array(T_world_item, dtype=np.float64)

    def _item_pose(self, i: int) -> np.ndarray:
        return self._poses[i].copy()

    def _settle(self) -> int:
        return 0

    def _remove_items(self, indices: list[int]) -> None:
        keep = [i for i in range(len(self._names)) if i not in indices]
        self._names = [self._names[i] for i in keep]
        self._poses = [self._poses[i] for i in keep]

    # arm and fingers
    def _set_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        self._q = np.array(q, dtype=np.float64)
        if self._grip_from is not None:
            z0, T0 = self._grip_from
            T = T0.copy()
            T[2, 3] += self.script.carry * (self._tcp()[2, 3] - z0)
            self._poses[0] = T

    def _open_fingers(self) -> None:
        self._fingers = (finger_joint_range()[1],) * 2

    def _hold_fingers(self, half: float) -> None:
        lo, hi = finger_joint_range()
        self._fingers = (float(np.clip(half, lo, hi)),) * 2

    def _finger_q(self) -> tuple[float, float]:
        return self._fingers

    def _dt(self) -> float:
        return 0.01

    def _steps(self, seconds: float) -> int:
        return max(1, round(seconds / self._dt()))

    def _approach_steps(self) -> int:
        return 8

    def _arm_step(self, q: np.ndarray, qd: np.ndarray, hold: float | None) -> None:
        self._set_arm(q, qd)

    def _stop_arm(self, q: np.ndarray) -> None:
        self._set_arm(q)

    def _hold_step(self) -> None:
        return

    def _grip(self, force: float) -> None:
        self._grip_from = (float(self._tcp()[2, 3]), self._poses[0].copy())

    # closing
    def _start_close(self, force: float) -> None:
        self._closing = True

    def _pad_contacts(self) -> list[list[tuple[int, float]]]:
        opening = self._opening()
        if opening > WIDTH:
            return [[], []]
        return [[(0, (WIDTH - opening) / 2)], [(0, (WIDTH - opening) / 2)]]

    def _close_step(self) -> tuple[list[list[tuple[int, float]]], list[Any]]:
        ci = self._pad_contacts()
        info = [PAD_INFO if side else None for side in ci]
        half = max(self._fingers[0] - 0.0005, (WIDTH - 2 * SINK) / 2)
        self._fingers = (half, half)
        return ci, info

    def _on_contact(self, force: float) -> None:
        return

    def _rest_window(self) -> tuple[int, int]:
        return 2, 2

    def _end_close(self) -> tuple[list[list[tuple[int, float]]], dict[str, Any]]:
        cs = self.script.end_contacts
        return (self._pad_contacts() if cs is None else cs), {}

    # checks and queries
    def _monitor_items(self, mon: Any) -> bool:
        return True

    def _robot_penetration(self) -> float:
        return 0.0

    def _touched_items(self) -> list[set[int]]:
        return [set(s) for s in self.script.touched]

    def _render(self, K: Any, T_world_cam: np.ndarray) -> Any:
        raise NotImplementedError("the scripted world has no camera")

    def _release(self) -> None:
        return


def _grasp(script: Script, *, items: int = 1) -> Any:
    """One grasp at :data:`GRASP_AT` in the scripted world: item 0 there, item 1 (when asked
    for) 0.2 m away; returns the outcome."""
    poses = [ItemPose("tea_box", make_pose(np.eye(3), GRASP_AT))]
    if items > 1:
        poses.append(ItemPose("tea_box", make_pose(np.eye(3), (0.2, 0.0, 0.05))))
    be = ScriptedWorld(script)
    be.reset(SceneState("table", tuple(poses)))
    g = GraspCandidate(0, 0, 0.0, 0.10, 0.5, 1.0, pose_world=make_pose(R_DOWN, GRASP_AT))
    out = be.execute(g, force=40.0)
    be.close()
    return out


def test_the_scripted_world_closes_as_scripted():
    """The world itself: both pads first touch at WIDTH (l_c), the fingers rest WIDTH - 2 SINK
    apart (l_g), and with both pads on the carried item the grasp is ``ok``."""
    out = _grasp(Script())
    assert out.l_c == pytest.approx(WIDTH, abs=1e-12)
    assert out.l_g == pytest.approx(WIDTH - 2 * SINK, abs=1e-12)
    assert out.info["held_at_rest"] is True
    assert (out.success, out.reason, out.lifted_item, out.dropped) == (True, "ok", 0, False)
    assert out.info["lift_rise_m"] == pytest.approx(LIFT, abs=1e-6)


@pytest.mark.parametrize(
    "touched",
    [[{0}, set()], [set(), {0}], [{0}, {1}], [set(), set()]],
    ids=["left_pad_only", "right_pad_only", "pads_on_two_items", "no_pad"],
)
def test_lift_success_needs_both_pads_on_the_risen_item(touched):
    """Item 0 rose by the full lift, but after the lift not both pads touch it: not lifted
    (review 24 D1). Held by both pads at rest, so the documented reason is ``dropped``."""
    out = _grasp(Script(touched=touched), items=2)
    assert out.info["held_at_rest"] is True
    assert out.success is False and out.lifted_item is None
    assert "lift_rise_m" not in out.info
    assert (out.reason, out.dropped) == ("dropped", True)


@pytest.mark.parametrize(
    ("carry", "ok"), [(0.6, True), (0.51, True), (0.49, False), (0.4, False), (0.0, False)]
)
def test_lift_success_needs_a_rise_of_more_than_half_the_lift(carry, ok):
    """Both pads on the item after the lift; it rose by ``carry`` x the lift: ``ok`` only above
    one half (0.51 / 0.49 pin the half: review 27 D8, ``> 0.45`` or ``> 0.55`` passed before)."""
    out = _grasp(Script(carry=carry))
    assert out.success is ok and out.lifted_item == (0 if ok else None)
    assert out.reason == ("ok" if ok else "dropped")
    if ok:
        assert out.info["lift_rise_m"] == pytest.approx(carry * LIFT, abs=1e-6)


D = 0.001  # a penetration (m); its value plays no part in the rule


@pytest.mark.parametrize(
    ("end_contacts", "held"),
    [
        ([[(0, D)], [(0, D)]], True),
        ([[(1, D), (0, D)], [(0, D), (0, D)]], True),  # the held item among others on a pad
        ([[(0, D)], []], False),
        ([[], [(0, D)]], False),
        ([[(0, D)], [(1, D)]], False),  # the right pad on another item
        ([[], []], False),
    ],
    ids=["both", "both_among_others", "left_only", "right_only", "right_on_other", "none"],
)
def test_held_at_rest_needs_both_pads_on_the_held_item(end_contacts, held):
    """When the fingers have stopped, both pads must still touch the item they first closed on
    (item 0) for ``held_at_rest`` (review 24 D2). The item is not lifted (it stays where it is:
    ``carry=0``), so a grasp held at rest is ``dropped`` (``dropped=True``) and one that lost a
    pad before the lift ``slipped`` (``dropped=False``)."""
    out = _grasp(Script(end_contacts=end_contacts, carry=0.0), items=2)
    assert out.info["held_at_rest"] is held
    assert out.l_c == pytest.approx(WIDTH, abs=1e-12)  # both pads did close on item 0
    assert out.success is False
    assert (out.reason, out.dropped) == (("dropped", True) if held else ("slipped", False))
