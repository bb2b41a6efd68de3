"""The MuJoCo options of the dataset's fast profile: ``reuse_model`` (one compiled model per mode
and split, items moved in, the others parked), ``settle_check_interval`` and ``render_robot``.

References are independent of the code under test: a scene loaded into a model of its own (the
default build) renders the same labels and depth as in the reused model; the compliance
closure still follows F / k of the item's field (the world's law, as in test_mujoco_backend)."""

from __future__ import annotations

import types

import mujoco
import numpy as np
import pytest
from _physics_helpers import pad_patch_k

from gentlegrasp.errors import ConfigError
from gentlegrasp.plugins import get_registry
from gentlegrasp.types import GraspCandidate, ItemPose, SceneSpec, SceneState
from gentlegrasp.world import get_item, item_in_bin, make_pose, sr305_intrinsics
from gentlegrasp_mujoco import MuJoCoConfig
from gentlegrasp_mujoco._backend import HIDDEN_GROUP, MuJoCoBackend

R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
K = sr305_intrinsics(96, 80)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


@pytest.fixture(scope="module")
def plain(cache):
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=400))
    yield be
    be.close()


def _reused_config(cache: str) -> MuJoCoConfig:
    """The reused model as the fast profile runs it: the parked robot sleeps while items settle."""
    return MuJoCoConfig(cache_dir=cache, settle_steps=400, reuse_model=True, settle_sleep=True)


@pytest.fixture(scope="module")
def reused(cache):
    be = MuJoCoBackend(_reused_config(cache))
    yield be
    be.close()


def _render(be: MuJoCoBackend):
    return be.render(K, be.observation_pose())


def test_reused_model_renders_a_scene_like_a_model_of_its_own(plain, reused):
    """Two saved bin scenes (settled in the plain backend) loaded into the reused model, in
    turns: poses load exactly, the parked items are neither drawn nor labelled, and labels and
    depth equal the plain backend's renders; the model is compiled once."""
    states = [
        plain.reset(SceneSpec(mode="bin", split="train", num_items=n, seed=s))
        for n, s in ((4, 1), (3, 7))
    ]
    want = []
    for st in states:
        plain.reset(st)
        want.append(_render(plain))
    models = set()
    for st, w in [*zip(states, want, strict=True), (states[0], want[0])]:
        back = reused.reset(st)
        models.add(id(reused._m))
        for a, b in zip(back.items, st.items, strict=True):
            assert a.name == b.name
            np.testing.assert_allclose(a.pose, b.pose, atol=1e-12)
        got = _render(reused)
        np.testing.assert_array_equal(got.segmentation, w.segmentation)
        np.testing.assert_array_equal(got.depth, w.depth)
        np.testing.assert_array_equal(got.stiffness, w.stiffness)
        np.testing.assert_array_equal(got.rgb, w.rgb)
        assert reused._m.nbody > plain._m.nbody  # the other train items are parked in it
    assert len(models) == 1


def test_reused_model_grasp_follows_f_over_k(reused):
    """The compliance law in the reused model (cookie tin, flat hard side, as
    test_mujoco_backend): closure = F / k_left + F / k_right within 5 %, lifted."""
    name, z_tcp, F = "cookie_tin", 0.004, 62.5
    item = get_item(name)
    reused.reset(SceneState("table", (ItemPose(name, np.eye(4)),)))
    g = GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0.0, 0.0, z_tcp)))
    out = reused.execute(g, force=F)
    k = [pad_patch_k(item, side=-1.0, z_tcp=z_tcp), pad_patch_k(item, side=1.0, z_tcp=z_tcp)]
    assert out.l_c - out.l_g == pytest.approx(F / k[0] + F / k[1], rel=0.05)
    assert out.success and out.lifted_item == 0


def test_reused_model_settles_deterministically_whatever_came_before(cache, reused):
    """A scene's result does not depend on what the reused model simulated before (mj_resetData
    and the per-scene settings): seed 3 alone in a fresh backend equals seed 3 after seed 2 and
    a grasp (which changes pad, finger and solver settings)."""
    spec = SceneSpec(mode="bin", split="train", num_items=4, seed=3)
    st = reused.reset(SceneSpec(mode="bin", split="train", num_items=4, seed=2))
    p = st.items[0].pose[:3, 3]
    g = GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, p))
    reused.execute(g, force=40.0)
    after = reused.reset(spec)
    fresh = MuJoCoBackend(_reused_config(cache))
    try:
        alone = fresh.reset(spec)
    finally:
        fresh.close()
    for a, b in zip(after.items, alone.items, strict=True):
        np.testing.assert_array_equal(a.pose, b.pose)
    assert all(item_in_bin(it.name, it.pose) for it in after.items)


def test_scenes_the_reused_model_cannot_hold_get_a_model_of_their_own(reused):
    """An item twice, or items of both splits: a model of their own (only those items)."""
    for items in (("tea_box", "tea_box"), ("tea_box", "soap_box")):
        assert {get_item(n).split for n in items} != {"train"} or len(set(items)) < len(items)
        st = reused.reset(SceneSpec(mode="bin", items=items, seed=4))
        assert [it.name for it in st.items] == list(items)
        assert reused._m.nbody == reused._slots[("bin", "train")].attrs["_m"].nbody - 15 + 2
        out = _render(reused)
        assert set(np.unique(out.segmentation)) <= {0, 1, 2}


def test_an_item_missing_from_the_reused_model_gets_a_model_of_its_own(reused, monkeypatch):
    """An item of the split that the reused model does not hold (registered after the model
    was built) builds a model of its own instead of failing with a KeyError."""
    reused.reset(SceneSpec(mode="bin", items=("tea_box",), seed=4))
    slots = reused._slots[("bin", "train")]
    monkeypatch.setattr(slots, "names", tuple(n for n in slots.names if n != "tea_box"))
    st = reused.reset(SceneSpec(mode="bin", items=("tea_box",), seed=4))
    assert [it.name for it in st.items] == ["tea_box"]
    assert reused._m is not slots.attrs["_m"] and reused._m.nbody < slots.attrs["_m"].nbody
    assert set(np.unique(_render(reused).segmentation)) <= {0, 1}


def test_fast_settle_options_rest_the_items(cache):
    """settle_timestep 0.004 with rest checks every 0.02 s: the items rest in the bin, the
    check ran at a multiple of 0.02 s, and the grasping step is back to 2 ms."""
    be = MuJoCoBackend(
        MuJoCoConfig(cache_dir=cache, settle_timestep=0.004, settle_check_interval=0.02)
    )
    try:
        st = be.reset(SceneSpec(mode="bin", split="train", num_items=4, seed=5))
        steps = be._settled_steps
        assert steps % 5 == 0 and steps < 750  # checks every 5 steps of 4 ms, before 3 s
        assert be._at_rest() and be._m.opt.timestep == 0.002
        assert all(item_in_bin(it.name, it.pose) for it in st.items)
    finally:
        be.close()


def test_two_rest_checks_in_a_row_settle_later_on_the_same_path(cache):
    """settle_rest_checks=2 follows the same physics and stops at least one check (5 steps of
    4 ms) after the first passed check, where the items are still at rest."""
    steps = []
    for n in (1, 2):
        be = MuJoCoBackend(
            MuJoCoConfig(
                cache_dir=cache,
                settle_timestep=0.004,
                settle_check_interval=0.02,
                settle_rest_checks=n,
            )
        )
        try:
            be.reset(SceneSpec(mode="table", split="train", num_items=1, seed=8))
            steps.append(be._settled_steps)
            assert be._at_rest()
        finally:
            be.close()
    assert steps[1] >= steps[0] + 5


def test_render_robot_false_hides_only_the_robot(cache):
    """The robot's geoms go to the never-drawn group; at the observation pose the wrist camera
    does not see the robot, so the images equal those drawn with it."""
    spec = SceneSpec(mode="bin", split="train", num_items=3, seed=1)
    out = {}
    for flag in (True, False):
        be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=300, render_robot=flag))
        try:
            be.reset(spec)
            m = be._m
            robot = np.isin(m.geom_bodyid, be._robot_bodies)
            assert (m.geom_group[robot] == HIDDEN_GROUP).all() != flag
            assert (m.geom_group[~robot] != HIDDEN_GROUP).all()
            out[flag] = _render(be)
        finally:
            be.close()
    np.testing.assert_array_equal(out[True].rgb, out[False].rgb)
    np.testing.assert_array_equal(out[True].depth, out[False].depth)


@pytest.mark.parametrize(
    "key,value",
    [
        ("settle_check_interval", 0.0),
        ("settle_check_interval", 2.0),
        ("settle_check_interval", "often"),
        ("settle_rest_checks", 0),
        ("reuse_model", "maybe"),
        ("render_robot", "sometimes"),
    ],
)
def test_fast_options_are_checked(key, value):
    with pytest.raises(ConfigError, match=key):
        get_registry().create("backends", "mujoco", {key: value})


def test_parked_items_are_asleep_and_without_contacts(reused):
    reused.reset(SceneSpec(mode="bin", split="train", num_items=2, seed=6))
    m, d = reused._m, reused._d
    parked = [b for b in range(m.nbody) if m.body_gravcomp[b] == 1.0]
    assert len(parked) == 13
    for b in parked:
        assert d.body_awake[b] == int(mujoco.mjtSleepState.mjS_ASLEEP)
        gs = m.geom_bodyid == b
        assert not m.geom_contype[gs].any() and not m.geom_conaffinity[gs].any()
        assert (m.geom_group[gs] == HIDDEN_GROUP).all()
        assert m.body_contype[b] == 0 and m.body_conaffinity[b] == 0  # out of the broadphase
    slots = reused._slots[("bin", "train")]
    for b in reused._item_body:  # the scene's items keep the compiler's masks
        assert m.body_contype[b] == slots.body_contype[b] != 0
        assert m.body_conaffinity[b] == slots.body_conaffinity[b] != 0


def test_parked_bodies_out_of_the_broadphase_change_no_pile(cache, monkeypatch):
    """Zeroing the parked bodies' broadphase masks gives the same settled poses, bit for bit, as
    keeping the compiler's masks (the reference: the masks put back before every settle), over
    bin scenes of 4 items, one with a re-drop; and the same contacts at the end."""
    specs = [SceneSpec(mode="bin", split="train", num_items=4, seed=s) for s in (0, 1, 2, 7)]
    cfg = _reused_config(cache)
    fast = MuJoCoBackend(cfg)
    try:
        got = [fast.reset(sp) for sp in specs]
        got_con = [sorted(map(tuple, fast._d.contact.geom[: fast._d.ncon].tolist()))]
    finally:
        fast.close()
    settle = MuJoCoBackend._settle

    def compiled_masks(self):
        slots = self._slots[(self._mode, "train")]
        self._m.body_contype[:] = slots.body_contype
        self._m.body_conaffinity[:] = slots.body_conaffinity
        return settle(self)

    monkeypatch.setattr(MuJoCoBackend, "_settle", compiled_masks)
    ref_be = MuJoCoBackend(cfg)
    try:
        ref = [ref_be.reset(sp) for sp in specs]
        m = ref_be._m
        parked = [b for b in range(m.nbody) if m.body_gravcomp[b] == 1.0]
        assert all(m.body_contype[b] != 0 for b in parked)  # the reference really kept them
        ref_con = [sorted(map(tuple, ref_be._d.contact.geom[: ref_be._d.ncon].tolist()))]
    finally:
        ref_be.close()
    for a, b in zip(got, ref, strict=True):
        assert [it.name for it in a.items] == [it.name for it in b.items]
        for x, y in zip(a.items, b.items, strict=True):
            np.testing.assert_array_equal(x.pose, y.pose)
    assert got_con == ref_con


@pytest.mark.parametrize("moving", [None, 0, 1, 2, 3])
def test_rest_check_decides_as_numpy_norm(reused, moving):
    """_at_rest gives np.linalg.norm's decision (the reference written here) for speeds at,
    just below and just above the thresholds, linear and angular, on each item."""
    reused.reset(SceneSpec(mode="bin", split="train", num_items=4, seed=6))
    d, v = reused._d, reused.cfg.settle_velocity
    rng = np.random.default_rng(0)
    for trial in range(200):
        d.qvel[:] = 0.0
        for i, a in enumerate(reused._item_v):
            lim = v if trial % 2 else 10 * v
            dirn = rng.normal(size=3)
            dirn /= np.linalg.norm(dirn)
            scale = lim * (1 + rng.choice([-1, 0, 1]) * 1e-16 * rng.integers(0, 4))
            vec = dirn * (scale if i == moving else 0.5 * lim)
            d.qvel[a + (3 if trial % 2 == 0 else 0) : a + (6 if trial % 2 == 0 else 3)] = vec
        want = all(
            np.linalg.norm(d.qvel[a : a + 3]) < v and np.linalg.norm(d.qvel[a + 3 : a + 6]) < 10 * v
            for a in reused._item_v
        )
        assert reused._at_rest() == want


def test_robot_and_resting_items_sleep_while_items_settle_and_are_awake_after(reused, monkeypatch):
    """settle_sleep: the robot's tree and the items' trees fell asleep during the settle (seen
    just before they are woken; the items come to rest and sleep before the last rest check),
    and after reset every one is awake with the policy 'never' again: the fingers close when
    driven (those of an asleep tree would not move: its actuators are not computed)."""
    seen = []
    wake = MuJoCoBackend._wake

    def record(self, trees):
        seen.append({t: int(self._d.tree_asleep[t]) for t in trees})
        wake(self, trees)

    monkeypatch.setattr(MuJoCoBackend, "_wake", record)
    reused.reset(SceneSpec(mode="bin", split="train", num_items=2, seed=11))
    m, d = reused._m, reused._d
    tree = reused._robot_tree
    items = [int(m.body_treeid[b]) for b in reused._item_body]
    assert tree == max(m.body_treeid[b] for b in reused._robot_bodies) >= 0
    assert seen and all(set(s) == {tree, *items} for s in seen)
    assert seen[0][tree] >= 0  # the robot slept
    assert any(s[t] >= 0 for s in seen for t in items)  # and resting items did
    never = int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER)
    for t in (tree, *items):
        assert d.tree_asleep[t] < 0 and m.tree_sleep_policy[t] == never
    q0 = d.qpos[reused._fq].copy()
    d.ctrl[reused._fact] = -20.0  # close the (force-driven) fingers: they move
    mujoco.mj_step(m, d, nstep=50)
    assert (d.qpos[reused._fq] < q0 - 1e-3).all()


def test_without_robot_sleep_the_robot_never_sleeps(cache):
    """reuse_model alone: the robot's tree (not the last item's: the base has no tree) has the
    policy 'never' while items settle, as before settle_sleep existed (and the items' trees too)."""
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=400, reuse_model=True))
    try:
        policies = []
        settle = MuJoCoBackend._settle

        def record(self):
            policies.append(int(self._m.tree_sleep_policy[self._robot_tree]))
            return settle(self)

        be._settle = types.MethodType(record, be)
        be.reset(SceneSpec(mode="bin", split="train", num_items=2, seed=11))
        assert policies and set(policies) == {int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER)}
        m = be._m
        for t in (be._robot_tree, *(m.body_treeid[b] for b in be._item_body)):
            assert be._d.tree_asleep[t] < 0
    finally:
        be.close()


def test_robot_sleep_needs_the_reused_model():
    with pytest.raises(ConfigError, match="settle_sleep: true needs reuse_model: true"):
        get_registry().create("backends", "mujoco", {"settle_sleep": True})
