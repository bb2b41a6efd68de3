"""A stage cannot change what the core or another row sees (review 10, defects 1 and 2).

1. The frame and the stiffness map a stage is handed shared their arrays with the core's own
   frame and with the later rows, all writable: the reviewer's ``s_vandal`` zeroed
   ``frame.segmentation`` in place and dropped three other rows to a 0 % grasp rate. Now a
   stage gets read-only views (no copy): a write raises, a plugin that catches it changes
   nothing, one that does not fails with one line (exit 1, the plugin's bug).
2. One scorer instance served every estimator row of `evaluate grasps`, so the reviewer's
   ``cacher`` kept the oracle row's map and reused it in a blind row, unlabelled. Now every
   (estimator, scorer) row has a scorer instance of its own.

Runs on the test suite's fake world (a second or two per command)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import run_main
from conftest import FakePlugin

from gentlegrasp import GraspCandidate, StiffnessMap, grasp_pose_cam, hookimpl
from gentlegrasp.pipeline import StageCalls, StageError
from gentlegrasp.plugins import get_registry

#: What each write of the vandal did: ``"depth:written"`` or ``"depth:ValueError"``...
WRITES: list[str] = []


class Stiffest:
    """The stiffest pixel of the map it is handed (the nearest pixel without a map)."""

    def score(self, frame, stiffness, gripper):
        d = np.nan_to_num(frame.depth, nan=np.inf)
        s = -d if stiffness is None else self.values(frame, stiffness)
        r, c = np.unravel_index(int(np.argmax(s)), s.shape)
        z = float(np.min(d)) + 0.02
        T = grasp_pose_cam(c, r, 0.0, z, frame)
        return [GraspCandidate(int(r), int(c), 0.0, 0.05, z, 1.0, T, frame.T_world_cam @ T)]

    def values(self, frame, stiffness):
        return np.asarray(stiffness.values, np.float64)


class Cacher(Stiffest):
    """The reviewer's ``cacher``: the most informative map it has seen for this depth image."""

    def __init__(self) -> None:
        self.cache: dict[str, np.ndarray] = {}

    def values(self, frame, stiffness):
        key = hashlib.sha1(np.ascontiguousarray(frame.depth).tobytes()).hexdigest()
        s = np.asarray(stiffness.values, np.float64)
        if np.std(s) > 1e-6:
            self.cache[key] = s.copy()
        return self.cache.get(key, s)


class Vandal:
    """The reviewer's ``s_vandal``: zeroes every array it is handed, in place, and abstains."""

    def score(self, frame, stiffness, gripper):
        handed = {f: getattr(frame, f) for f in ("depth", "rgb", "segmentation", "T_world_cam")}
        handed["S"] = None if stiffness is None else stiffness.values
        for name, a in handed.items():
            if a is None:
                continue
            try:
                a[...] = 0
                WRITES.append(f"{name}:written")
            except ValueError:
                WRITES.append(f"{name}:ValueError")
        return []


class Careless(Vandal):
    """Writes into the depth it is handed without catching what that raises."""

    def score(self, frame, stiffness, gripper):
        frame.depth[0, 0] = 1.0
        return []


class _Plugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("stiffest", Stiffest)
        register("cacher", Cacher)
        register("vandal", Vandal)
        register("careless", Careless)


@pytest.fixture
def world():
    reg = get_registry()
    reg.register_plugin(FakePlugin(), name="fake-world")
    reg.register_plugin(_Plugin(), name="iso-test")
    WRITES.clear()
    try:
        yield reg
    finally:
        for name in ("iso-test", "fake-world"):
            if name in reg.records:
                reg.unregister_plugin(name)


def _attempts(out: Path, capsys, *args: str) -> list[dict]:
    """The attempt records of `evaluate grasps` on two scenes of the fake world, without the
    timings and the scorer labels' positions."""
    argv = ["evaluate", "grasps", "--backend", "fake", "--scenes", "2", "--size", "64"]
    code, _, err = run_main([*argv, "--no-progress", "--out", str(out), *args], capsys)
    assert code == 0, err
    lines = (out / "attempts.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(x).items() if k != "seconds"} for x in lines]


def _rows(records: list[dict], scorer: str) -> list[dict]:
    return [r for r in records if r["scorer"] == scorer]


def test_a_vandal_scorer_changes_no_other_row(world, tmp_path, capsys):
    """Before: every write succeeded, and the rows after the vandal grasped the background
    (the map zeroed) with a target item measured on a zeroed segmentation."""
    stages = ["--estimator", "ground_truth", "--estimator", "constant"]
    alone = _attempts(tmp_path / "a", capsys, "--scorer", "stiffest", "--scorer", "s2=stiffest",
                      *stages)  # fmt: skip
    vandal = _attempts(tmp_path / "v", capsys, "--scorer", "stiffest", "--scorer", "vandal",
                       "--scorer", "s2=stiffest", *stages)  # fmt: skip
    assert set(WRITES) == {
        "depth:ValueError", "rgb:ValueError", "segmentation:ValueError",
        "T_world_cam:ValueError", "S:ValueError",
    }  # fmt: skip
    for sc in ("stiffest", "s2"):
        assert _rows(vandal, sc) == _rows(alone, sc)
        assert {r["item"] for r in _rows(vandal, sc)} == {"fake_box"}


def test_a_write_into_a_handed_array_is_the_plugins_bug_and_leaves_the_frame(fake_frame):
    calls = StageCalls({"scorer": "scorer 'careless' (plugin iso-test)"})
    before = fake_frame.depth.copy()
    with pytest.raises(StageError) as e:
        calls.score("scorer", Careless(), fake_frame, None, _gripper())
    assert e.value.exit_code == 1
    assert str(e.value).startswith(
        "scorer 'careless' (plugin iso-test) failed in scorer.score(): ValueError: assignment "
        "destination is read-only (a bug in the plugin?"
    )
    assert "the arrays a stage is handed are read-only" in str(e.value)
    np.testing.assert_array_equal(fake_frame.depth, before)
    assert fake_frame.depth.flags.writeable  # the core's own arrays keep their flags


def test_the_handed_frame_and_map_are_views_not_copies(fake_frame):
    seen = StageCalls().given("scorer", fake_frame)
    S = StiffnessMap(np.full(fake_frame.shape, 0.5, np.float32))
    handed = S.read_only()
    for a, b in [
        (seen.depth, fake_frame.depth),
        (seen.rgb, fake_frame.rgb),
        (seen.T_world_cam, fake_frame.T_world_cam),
        (handed.values, S.values),
    ]:
        assert not a.flags.writeable and b.flags.writeable
        assert np.shares_memory(a, b)
    assert seen.intrinsics is fake_frame.intrinsics and seen.meta == fake_frame.meta
    assert handed.source == S.source and S.values.flags.writeable


def test_each_estimator_row_has_a_scorer_of_its_own(world, tmp_path, capsys):
    """Before: ``cacher / constant`` grasped where ``cacher / ground_truth`` did (the cached
    true map), not where ``stiffest / constant`` did."""
    recs = _attempts(tmp_path / "c", capsys, "--scorer", "stiffest", "--scorer", "cacher",
                     "--estimator", "ground_truth", "--estimator", "constant")  # fmt: skip

    def where(sc: str, est: str) -> list[tuple]:
        return [
            (r["grasp"]["row"], r["grasp"]["col"])
            for r in recs
            if (r["scorer"], r["estimator"]) == (sc, est)
        ]

    assert where("stiffest", "ground_truth") != where("stiffest", "constant")  # the test bites
    assert where("cacher", "ground_truth") == where("stiffest", "ground_truth")
    assert where("cacher", "constant") == where("stiffest", "constant")


def _gripper():
    from gentlegrasp import GripperSpec

    return GripperSpec()
