"""The clutter protocol: lifted items leave the bin, items knocked out are removed but not
picked, the loop stops when the bin is empty or at the attempt cap (scripted world, reference
written by hand), and on the real PyBullet backend the bookkeeping matches the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp import (
    CameraIntrinsics,
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    ItemPose,
    SceneSpec,
    SceneState,
    grasp_pose_cam,
)
from gentlegrasp.evaluation import Stages, run_clutter_episode

NAMES = ("vitamin_bottle", "soap_box", "gift_box")


def _in_bin(x: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, 0.0, 0.06)  # above the bin floor, centre inside the bin
    return T


class ScriptedBackend:
    """Items in the bin; each execute() follows the next step of ``script``:
    ("pick", name): lifted and held; ("knock", name): pushed out of the bin, no grasp;
    ("miss",): nothing touched."""

    name = "scripted"

    def __init__(self, script: list[tuple[str, ...]]) -> None:
        self.script = list(script)
        self.items: list[ItemPose] = []
        self.resets: list[tuple[str, ...]] = []
        self.executed = 0

    def reset(self, scene):
        if isinstance(scene, SceneSpec):
            self.items = [ItemPose(n, _in_bin(0.05 * (k - 1))) for k, n in enumerate(scene.items)]
        else:
            self.items = list(scene.items)
            self.resets.append(tuple(it.name for it in scene.items))
        return self.state()

    def state(self) -> SceneState:
        return SceneState(mode="bin", items=tuple(self.items), seed=0, backend=self.name)

    def observation_pose(self):
        return np.eye(4)

    def render(self, intrinsics, T_world_cam):  # pragma: no cover - the sensor does not render
        raise AssertionError

    def execute(self, grasp, *, force):
        self.executed += 1
        step = self.script.pop(0) if self.script else ("miss",)
        names = [it.name for it in self.items]
        if step[0] == "raise":
            raise ValueError("GraspOutcome.l_g must be a finite value >= 0, got -0.0002")
        if step[0] == "pick":
            i = names.index(step[1])
            T = self.items[i].pose.copy()
            T[2, 3] += 0.15  # in the air
            self.items[i] = ItemPose(step[1], T)
            return GraspOutcome(True, i, 0.05, 0.049, force, item_name=step[1])
        if step[0] == "knock":
            i = names.index(step[1])
            T = self.items[i].pose.copy()
            T[0, 3] = 0.6  # on the table beside the bin
            T[2, 3] = 0.04
            self.items[i] = ItemPose(step[1], T)
        return GraspOutcome(False, None, None, None, force, reason="no_contact")

    def close(self):
        pass


class Cam:
    intrinsics = CameraIntrinsics.from_fov(16, 16, 69.0, 54.0)

    def capture(self, backend, T_world_cam=None):
        n = len(backend.items)
        seg = np.zeros((16, 16), np.int32)
        seg[4:12, 4:12] = 1 if n else 0
        z = np.full((16, 16), 0.5, np.float32)
        return Frame(np.zeros((16, 16, 3), np.uint8), z, self.intrinsics, np.eye(4), seg)


def _grasp(frame, row, col, angle, score) -> GraspCandidate:
    """A candidate at (row, col) whose pose_world is that grasp (the core checks it)."""
    T = grasp_pose_cam(col, row, angle, 0.45, frame)
    return GraspCandidate(row, col, angle, 0.08, 0.45, score, pose_world=frame.T_world_cam @ T)


class OneGrasp:
    def __init__(self, none: bool = False) -> None:
        self.none = none

    def score(self, frame, stiffness, gripper):
        if self.none:
            return []
        return [_grasp(frame, 8, 8, 0.0, 1.0)]


def _stages(backend, scorer=None) -> Stages:
    return Stages(
        backend=backend,
        make_sensor=lambda seed: Cam(),
        estimators={"none": None},
        scorers={"s": scorer or OneGrasp()},
        gripper=GripperSpec(),
        inpaint_iterations=0,
    )


SPEC = SceneSpec(mode="bin", items=NAMES, seed=3)


def test_lifted_and_knocked_out_items_leave_the_bin_and_the_loop_stops_when_empty():
    b = ScriptedBackend(
        [("miss",), ("pick", "soap_box"), ("knock", "gift_box"), ("pick", "vitamin_bottle")]
    )
    recs, ep, _ = run_clutter_episode(_stages(b), SPEC, "none", "s", cap=10)
    assert [r["success"] for r in recs] == [False, True, False, True]
    assert [r["items_before"] for r in recs] == [3, 3, 2, 1]
    assert [r["picked"] for r in recs] == [[], ["soap_box"], [], ["vitamin_bottle"]]
    assert [r["fell_out"] for r in recs] == [[], [], ["gift_box"], []]
    assert ep["picked"] == ["soap_box", "vitamin_bottle"]
    assert ep["fell_out"] == ["gift_box"]
    assert ep["left"] == [] and not ep["reached_cap"]
    assert ep["attempts"] == 4 and ep["failed_attempts"] == 2
    # the world was rebuilt without each removed item; never for an empty bin
    assert b.resets == [("vitamin_bottle", "gift_box"), ("vitamin_bottle",)]
    assert b.executed == 4


def test_the_loop_stops_at_the_cap_and_reports_what_is_left():
    b = ScriptedBackend([("pick", "gift_box")])
    recs, ep, _ = run_clutter_episode(_stages(b), SPEC, "none", "s", cap=3)
    assert len(recs) == 3 and b.executed == 3
    assert ep["picked"] == ["gift_box"]
    assert ep["left"] == ["vitamin_bottle", "soap_box"] and ep["reached_cap"]


def test_a_bin_emptied_on_the_last_allowed_attempt_did_not_reach_the_cap():
    """Three picks with cap 3: the bin is empty after the cap-th attempt, so the episode ended
    because the bin was empty, not because of the cap (the "at cap" column counts episodes
    that still had items in the bin when the attempts ran out)."""
    b = ScriptedBackend([("pick", "gift_box"), ("pick", "soap_box"), ("pick", "vitamin_bottle")])
    recs, ep, _ = run_clutter_episode(_stages(b), SPEC, "none", "s", cap=3)
    assert len(recs) == 3 and ep["attempts"] == 3 and b.executed == 3
    assert ep["picked"] == ["gift_box", "soap_box", "vitamin_bottle"] and ep["left"] == []
    assert ep["reached_cap"] is False
    # the same three attempts with one item still in the bin at the end do reach the cap
    b = ScriptedBackend([("pick", "gift_box"), ("miss",), ("pick", "vitamin_bottle")])
    recs, ep, _ = run_clutter_episode(_stages(b), SPEC, "none", "s", cap=3)
    assert len(recs) == 3 and ep["left"] == ["soap_box"] and ep["reached_cap"] is True


def test_a_backend_error_is_a_recorded_failed_attempt_and_the_episode_goes_on():
    b = ScriptedBackend([("raise",), ("pick", "gift_box")])
    recs, ep, _ = run_clutter_episode(_stages(b), SPEC, "none", "s", cap=2)
    assert recs[0]["reason"] == "backend_error" and "l_g must be" in recs[0]["error"]
    assert not recs[0]["success"] and recs[1]["success"]
    assert b.resets[0] == NAMES  # the world was rebuilt after the error
    assert ep["picked"] == ["gift_box"]


def test_no_candidate_counts_as_a_failed_attempt_without_execution():
    b = ScriptedBackend([])
    recs, ep, _ = run_clutter_episode(_stages(b, OneGrasp(none=True)), SPEC, "none", "s", cap=2)
    assert [r["reason"] for r in recs] == ["no_grasp", "no_grasp"]
    assert b.executed == 0 and ep["left"] == list(NAMES) and ep["reached_cap"]


@pytest.fixture(scope="module")
def pybullet_stages():
    from gentlegrasp.evaluation import EvalArgs
    from gentlegrasp.evaluation._runner import build_stages
    from gentlegrasp.evaluation._stages import StageSpec

    args = EvalArgs(
        backend=StageSpec("pybullet", "pybullet"),
        scorers=(StageSpec("fge", "fge", {"mode": "clutter", "orientations": 8}),),
        estimators=(StageSpec("ground_truth", "ground_truth"),),
        mode="clutter",
        size=96,
    )
    st = build_stages(args)
    yield st
    st.backend.close()


def test_pybullet_episode_bookkeeping_matches_the_simulator(pybullet_stages):
    spec = SceneSpec(mode="bin", split="unknown", num_items=3, seed=11)
    b = pybullet_stages.backend
    recs, ep, images = run_clutter_episode(
        pybullet_stages, spec, "ground_truth", "fge", cap=3, keep_images=True
    )
    assert 1 <= len(recs) <= 3
    assert sorted(ep["picked"] + ep["fell_out"] + ep["left"]) == sorted(ep["initial"])
    assert len(ep["initial"]) == 3
    if ep["left"]:
        assert len(recs) == 3 and ep["reached_cap"]
        # what the episode says is left is what the simulator holds
        assert sorted(it.name for it in b.state().items) == sorted(ep["left"])
    for r in recs:
        assert r["success"] == (r["reason"] == "ok")
        assert r["success"] == bool(r["picked"])
        if r["deformation_rate_pct"] is not None:
            assert r["l_c_mm"] > 0 and 0 <= r["deformation_rate_pct"] < 100
    assert images is not None and images["depth"].shape == (96, 96)
    assert images["est/ground_truth"].shape == (96, 96)


def test_single_scene_every_scorer_sees_the_same_capture_and_a_fresh_scene():
    from conftest import FakeBackend, FakeSensor, FakeSensorConfig, HighestPointScorer

    from gentlegrasp.default_plugins.estimators import ConstantEstimator, GroundTruthEstimator
    from gentlegrasp.evaluation import run_single_scene

    seen: list[tuple[str, bytes]] = []

    class Recording(HighestPointScorer):
        def __init__(self, name: str) -> None:
            self.name = name

        def score(self, frame, stiffness, gripper):
            seen.append((self.name, frame.depth.tobytes()))
            return super().score(frame, stiffness, gripper)

    class CountingBackend(FakeBackend):
        resets = executes = 0

        def reset(self, scene):
            CountingBackend.resets += 1
            return super().reset(scene)

        def execute(self, grasp, *, force):
            CountingBackend.executes += 1
            return super().execute(grasp, force=force)

    captures: list[int] = []

    def make_sensor(seed: int):
        captures.append(seed)
        return FakeSensor(FakeSensorConfig())

    st = Stages(
        backend=CountingBackend(),
        make_sensor=make_sensor,
        estimators={"blind": ConstantEstimator(), "oracle": GroundTruthEstimator()},
        scorers={"a": Recording("a"), "b": Recording("b")},
        gripper=GripperSpec(),
    )
    recs, images = run_single_scene(
        st, SceneSpec(items=("vitamin_bottle",), seed=5), keep_images=True
    )
    assert [(r["estimator"], r["scorer"]) for r in recs] == [
        ("blind", "a"), ("blind", "b"), ("oracle", "a"), ("oracle", "b"),
    ]  # fmt: skip
    assert captures == [5]  # one capture, seeded by the scene
    assert len({d for _, d in seen}) == 1 and len(seen) == 4
    # the highest-point scorer picks the same pixel whatever the map: executed once, reused
    assert CountingBackend.executes == 1 and CountingBackend.resets == 2
    assert [r["reused_outcome"] for r in recs] == [False, True, True, True]
    assert set(images) >= {"depth", "segmentation", "stiffness_gt", "est/blind", "est/oracle"}


class Ranked:
    """Always the same ranking: the best grasp at (8, 8), a near twin (3 px, 10 deg off) that is
    the same grasp, then a distinct one at (2, 2) rotated by 90 deg."""

    def __init__(self) -> None:
        self.chosen: list[tuple[int, int]] = []

    def score(self, frame, stiffness, gripper):
        return [
            _grasp(frame, 8, 8, 0.0, 1.0),
            _grasp(frame, 11, 5, np.radians(10.0), 0.9),
            _grasp(frame, 2, 2, np.pi / 2, 0.8),
        ]


def _run_ranked(script, cap):
    be = ScriptedBackend(script)
    chosen = []
    real = be.execute

    def execute(grasp, *, force):
        chosen.append((grasp.row, grasp.col))
        return real(grasp, force=force)

    be.execute = execute
    recs, ep, _ = run_clutter_episode(
        _stages(be, Ranked()), SceneSpec(mode="bin", items=("gift_box", "soap_box"), seed=3),
        "none", "s", cap=cap,
    )  # fmt: skip
    return chosen, recs, ep


def test_a_failed_grasp_is_not_repeated_on_the_unchanged_scene():
    """miss, then pick: after the first miss the loop passes over the best grasp and its near
    twin and takes the distinct one; a pick changes the scene and the best grasp is allowed
    again."""
    chosen, recs, ep = _run_ranked([("miss",), ("pick", "gift_box"), ("miss",)], cap=3)
    assert chosen == [(8, 8), (2, 2), (8, 8)]
    assert ep["picked"] == ["gift_box"] and len(recs) == 3


def test_when_every_candidate_failed_on_the_unchanged_scene_nothing_is_executed_again():
    """Four misses: each distinct grasp is tried, then retried once (best first); after that the
    scene has not changed and every grasp failed twice, so the remaining attempts are
    ``no_grasp`` (counted against the cap, never executed) instead of repeating them."""
    chosen, recs, ep = _run_ranked([("miss",)] * 4, cap=6)
    assert chosen == [(8, 8), (2, 2), (8, 8), (2, 2)]
    assert [r["reason"] for r in recs][4:] == ["no_grasp", "no_grasp"]
    assert ep["reached_cap"] and ep["left"] == ["gift_box", "soap_box"]


def _two_estimator_episode(tmp_path, scorer, factory=None):
    """One clutter scene of ``scorer`` (scripted: a pick, then misses; cap 2) under two
    estimators, e1 and e2, through the runner's scene function; ``factory`` as its recorded
    factory. Returns the backend and the scene's record."""
    import json

    from gentlegrasp.evaluation import EvalArgs
    from gentlegrasp.evaluation import _runner as R
    from gentlegrasp.evaluation._stages import StageSpec

    be = ScriptedBackend([("pick", "gift_box"), ("miss",)] * 3)
    st = _stages(be, scorer)
    st.estimators = {"e1": None, "e2": None}
    if factory is not None:
        st.scorer_factories = {"s": factory}
    args = EvalArgs(
        backend=StageSpec("scripted", "scripted"),
        scorers=(StageSpec("s", "s"),),
        estimators=(StageSpec("e1", "e1"), StageSpec("e2", "e2")),
        mode="clutter", items=NAMES, num_items=3, cap=2,
    )  # fmt: skip
    R._WORKER.update(args=args, stages=st)
    (tmp_path / "scenes").mkdir(exist_ok=True)
    R._run_scene(0, str(tmp_path))
    return be, json.loads((tmp_path / "scenes" / "000000.json").read_text())


class Blind(OneGrasp):
    """A scorer that declares that its ranking never reads the stiffness map."""

    ignores_stiffness = True


def test_a_stiffness_blind_scorer_runs_one_clutter_episode_for_all_estimators(tmp_path):
    """``ignores_stiffness = True``: the episode is run for the first estimator and reused
    (marked) for the others; a scorer without the flag runs once per estimator."""
    be, res = _two_estimator_episode(tmp_path, Blind())
    assert be.executed == 2  # one episode of 2 attempts, not two
    a = res["attempts"]
    assert [r["estimator"] for r in a] == ["e1", "e1", "e2", "e2"]
    assert [r["reused_outcome"] for r in a] == [False, False, True, True]
    strip = ("estimator", "reused_outcome", "seconds")
    assert [{k: v for k, v in r.items() if k not in strip} for r in a[:2]] == [
        {k: v for k, v in r.items() if k not in strip} for r in a[2:]
    ]
    be, res = _two_estimator_episode(tmp_path, OneGrasp())
    assert be.executed == 4 and not any(r["reused_outcome"] for r in res["attempts"])


class BlindButNeedsMap(OneGrasp):
    """Says ``ignores_stiffness = True`` (as an inherited flag would) and also
    ``needs_stiffness = True``: it reads the map, so the flag cannot hold."""

    ignores_stiffness = True
    needs_stiffness = True


def _blind_factory():  # a factory that says its scorer needs the map
    return Blind()


_blind_factory.needs_stiffness = True


def test_a_scorer_that_needs_the_map_never_counts_as_stiffness_blind(tmp_path):
    """Review 36 D1: ``needs_stiffness = True`` on the scorer or on its factory wins over an
    ``ignores_stiffness = True`` (inherited from FGE by ``stability``): the episode is run for
    every estimator, none is reused."""
    from gentlegrasp.evaluation import _runner as R

    assert R.stiffness_blind(Blind()) and R.stiffness_blind(Blind(), lambda: None)
    assert not R.stiffness_blind(OneGrasp())
    assert not R.stiffness_blind(BlindButNeedsMap())
    assert not R.stiffness_blind(Blind(), _blind_factory)

    for scorer, factory in ((BlindButNeedsMap(), None), (Blind(), _blind_factory)):
        be, res = _two_estimator_episode(tmp_path, scorer, factory)
        assert be.executed == 4  # two episodes of 2 attempts
        assert [r["estimator"] for r in res["attempts"]] == ["e1", "e1", "e2", "e2"]
        assert not any(r["reused_outcome"] for r in res["attempts"])
        assert not any(ep.get("reused") for ep in res["episodes"])


def test_the_same_grasp_test_takes_angles_modulo_pi():
    """A two-finger grasp at angle a is the grasp at a + pi (the pads swap sides), so
    ``pick_untried``'s "same grasp" (docs/evaluation.md: within 8 px and 15 degrees) measures
    the angle difference modulo pi: 0.02 rad and pi - 0.02 rad are 0.04 rad apart, and pi - 14
    degrees is 14 degrees from 0 (the same grasp) while pi - 16 degrees is 16 degrees from it
    (another grasp). All candidates sit on the failed grasp's pixel."""
    from gentlegrasp import GraspCandidate
    from gentlegrasp.evaluation._episode import pick_untried

    def cand(angle: float, score: float = 1.0) -> GraspCandidate:
        return GraspCandidate(8, 8, angle, 0.08, 0.45, score)

    failed = cand(0.02)
    wrapped = cand(np.pi - 0.02, 0.9)  # the failed grasp again, across the 0 / pi wrap
    other = cand(0.02 + np.radians(40.0), 0.5)
    # failed once: the twin across the wrap goes after the never-failed grasp, even though it
    # scores higher; failed twice: it is not tried at all
    assert pick_untried([wrapped, other], [failed]) is other
    assert pick_untried([wrapped], [failed, failed]) is None
    # the other way round: the failed grasp near pi, the candidate near 0
    assert pick_untried([cand(0.02), other], [cand(np.pi - 0.02)]) is other
    # 15 degrees measured across the wrap, on both sides of the limit
    at0 = cand(0.0)
    near = cand(np.pi - np.radians(14.0), 0.9)
    far = cand(np.pi - np.radians(16.0), 0.8)
    assert pick_untried([near, far, other], [at0]) is far
    assert pick_untried([near, other], [at0]) is other


def test_a_registered_factory_that_needs_the_map_gets_an_episode_per_estimator(
    tmp_path, monkeypatch
):
    """Review 41 D2: the wiring of a *factory's* ``needs_stiffness`` into a real run
    (``build_stages`` hands the factories to the clutter runner). A registered scorer whose
    factory says ``needs_stiffness = True`` and whose instance (FGE's) says ``ignores_stiffness =
    True``, under two estimators on PyBullet: each estimator runs its own episode, none is
    reused. The same scorer under a factory without the flag (``fge``) is reused, as the
    control that the run would reuse a stiffness-blind scorer's episode."""
    import json

    from gentlegrasp import hookimpl
    from gentlegrasp import plugins as plugins_mod
    from gentlegrasp.evaluation import build_args, run_evaluation
    from gentlegrasp.plugins import Registry
    from gentlegrasp_fge import FGEOptions
    from gentlegrasp_fge._scorer import FGEScorer

    def make(options: FGEOptions):  # reads the map, says its factory; FGE's instance does not
        return FGEScorer(options)

    make.needs_stiffness = True
    make.run_options = ("mode", "contact_source")  # as the bundled FGE factories

    class NeedsMap:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("fge_needs_map", make, config=FGEOptions)

    reg = Registry().load()
    reg.register_plugin(NeedsMap(), name="needs-map")
    monkeypatch.setattr(plugins_mod, "_REGISTRY", reg)
    assert FGEScorer.ignores_stiffness is True  # else the reuse would not be tempted
    args = build_args(
        backend="pybullet", scorers=["fge_needs_map", "fge"],
        estimators=["ground_truth", "constant"], mode="clutter", scenes=1, num_items=2, cap=2,
        size=64,
    )  # fmt: skip
    out = tmp_path / "e"
    run_evaluation(args, out, progress=False, echo=lambda *_: None)
    scene = json.loads((out / "scenes" / "000000.json").read_text())
    rows = [r for r in scene["attempts"] if r["scorer"] == "fge_needs_map"]
    assert {r["estimator"] for r in rows} == {"ground_truth", "constant"}
    assert not any(r["reused_outcome"] for r in rows)
    eps = [e for e in scene["episodes"] if e["scorer"] == "fge_needs_map"]
    assert [bool(e.get("reused")) for e in eps] == [False, False]
    blind = [r for r in scene["attempts"] if r["scorer"] == "fge" and r["estimator"] == "constant"]
    assert blind and all(r["reused_outcome"] for r in blind)
