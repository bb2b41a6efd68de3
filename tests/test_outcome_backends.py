"""Both backends: a grasp that slips is flagged and its closure is not reported as deformation;
MuJoCo: the fingers never go below their joint limits, and a run ends without shutdown noise."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _physics_helpers import make_backend

from gentlegrasp.types import SLIP_TRANSLATION_M, GraspCandidate, ItemPose, SceneState
from gentlegrasp.world import get_item, make_pose
from gentlegrasp.world.transforms import rot_y

R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


@pytest.mark.parametrize("backend_name", ["pybullet", "mujoco"])
def test_pads_sliding_from_the_shoulder_onto_the_neck_is_slip_not_deformation(backend_name, cache):
    """A lying lotion bottle grasped where its 80 mm body narrows to the 24 mm neck: the pads
    first touch the shoulder (~30 mm apart), the bottle is squeezed along its axis and the pads
    end on the neck (~16 mm). The closure is ~10x what the compliance explains."""
    it = get_item("lotion_bottle")
    T = it.rest_pose(rot_y(math.pi / 2), (0.0, 0.0), 0.0, z_surface=0.0)
    p = T[:3, :3] @ [0.0, 0.0, 0.16] + T[:3, 3]
    be = make_backend(backend_name, cache)
    try:
        be.reset(SceneState("table", (ItemPose("lotion_bottle", T),)))
        g = GraspCandidate(
            0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (p[0], p[1], p[2] - 0.02))
        )
        o = be.execute(g, force=62.5)
    finally:
        be.close()
    assert o.contact and o.reason != "sim_unstable"
    closure = o.l_c - o.l_g
    assert closure > 3 * o.predicted_closure  # far more than the compliance explains ...
    assert o.slip_close > SLIP_TRANSLATION_M  # ... because the bottle slid
    assert o.slipped and o.deformation_rate is None
    assert o.to_dict()["deformation_rate_pct"] is None and o.to_dict()["slipped"]


@pytest.mark.parametrize("backend_name", ["pybullet", "mujoco"])
def test_closing_on_nothing_is_slipped_not_dropped(backend_name, cache):
    """Review 38 D2: an opening of 60 mm, narrower than the upright 70 mm carton: the guarded
    approach stops with both pads on the carton's top face, the fingers close to 0 on nothing
    and still touch the top at rest. That is slip (nothing was held), not a drop."""
    be = make_backend(backend_name, cache)
    try:
        be.reset(SceneState("table", (ItemPose("juice_carton", np.eye(4)),)))
        g = GraspCandidate(0, 0, 0.0, 0.06, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0, 0, 0.13)))
        o = be.execute(g, force=62.5)
    finally:
        be.close()
    assert o.info["approach_stopped_m"] > 0.03 and o.info["held_at_rest"]  # on the top face
    assert o.contact and o.l_g < 0.001
    assert o.reason == "slipped" and not o.dropped and not o.success
    assert o.slipped_closing and o.deformation_rate is None


@pytest.mark.parametrize("backend_name", ["pybullet", "mujoco"])
def test_a_start_pose_inside_an_item_is_unreachable(backend_name, cache):
    """Review 38 D3: a top-down grasp at z = 0.06 m on the upright 322 mm soda bottle starts
    0.10 m higher, where the 110 mm housing already sits ~50 mm deep in the bottle's neck and cap
    (the fingers' tips at 0.16 m, the housing bottom at 0.16 + 0.10 m; the cap's top at 0.322
    m). The approach is blocked before it starts: unreachable in both backends, nothing closed,
    no deformation, the bottle untouched (MuJoCo used to close there and report "ok" with a
    1.9 % deformation, PyBullet "unreachable")."""
    it = get_item("soda_bottle")
    assert it.height > 0.16 + 0.10 + 0.02  # the housing bottom starts below the top
    be = make_backend(backend_name, cache)
    try:
        before = be.reset(SceneState("table", (ItemPose("soda_bottle", np.eye(4)),)))
        g = GraspCandidate(0, 0, 0.0, 0.14, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0, 0, 0.06)))
        o = be.execute(g, force=62.5)
        after = be.state()
    finally:
        be.close()
    assert o.reason == "unreachable" and not o.success and not o.contact
    assert o.l_c is None and o.deformation_rate is None
    assert o.info["approach_stopped_m"] == pytest.approx(0.10, abs=1e-6)
    assert o.info["start_penetration_m"] > 0.02 and "start pose" in o.info["detail"]
    np.testing.assert_allclose(after.items[0].pose, before.items[0].pose, atol=1e-6)


def test_mujoco_fingers_stay_at_their_limits(cache):
    """Closing on nothing at the full 125 N, then holding: the finger joints stay within 1.5 mm
    of their lower limit (the issue's grasps ended at l_g = -36 mm: the pads crossed and held
    each other past the limit), and a grasp never reports an opening below 0."""
    be = make_backend("mujoco", cache)
    try:
        be.reset(SceneState("table", (ItemPose("soap_box", make_pose(t=(0.3, 0.3, 0.0))),)))
        be.observation_pose()
        for damped in (True, False):
            be._grip(125.0, damped=damped)
            low = 0.07
            for _ in range(600):
                be._step()
                low = min(low, float(be._d.qpos[be._fq].min()))
            assert low > -0.0015, (damped, low)
            be.observation_pose()
        o = be.execute(
            GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0, 0, 0.02))),
            force=125.0,
        )
        assert o.reason == "no_contact"
    finally:
        be.close()


def test_mujoco_run_ends_without_shutdown_noise(tmp_path):
    """A backend left open at exit (no close()) is finalised silently: no 'Exception ignored
    in MuJoCoBackend.__del__' on stderr."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        str(ROOT / p)
        for p in ("core", "plugins/backend_mujoco", "plugins/backend_pybullet", "plugins/grasp_fge")
    ) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    code = (
        "from gentlegrasp_mujoco import MuJoCoConfig\n"
        "from gentlegrasp_mujoco._backend import MuJoCoBackend\n"
        "from gentlegrasp.types import SceneSpec\n"
        f"be = MuJoCoBackend(MuJoCoConfig(cache_dir={str(tmp_path)!r}, settle_steps=10))\n"
        "be.reset(SceneSpec(seed=1))\n"
        "import gentlegrasp_mujoco._backend as b; assert b.__file__.startswith("
        f"{str(ROOT)!r}), b.__file__\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "", r.stderr


@pytest.mark.parametrize("backend_name", ["pybullet", "mujoco"])
def test_an_outcome_does_not_depend_on_the_grasps_before_it(backend_name, cache):
    """Paired and resumable evaluations need every grasp to be a function of (scene, grasp):
    the same grasp on the same reset scene gives the same outcome in a fresh backend and in one
    that executed a different grasp on a different scene first (no memo, no leftover state)."""
    scene = SceneState("table", (ItemPose("cracker_box", np.eye(4)),))
    g = GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0.0, 0.0, 0.005)))
    lotion = get_item("lotion_bottle")
    T = lotion.rest_pose(rot_y(math.pi / 2), (0.0, 0.0), 0.0, z_surface=0.0)
    other = SceneState("table", (ItemPose("lotion_bottle", T),))
    g_other = GraspCandidate(
        0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0.0, 0.0, T[2, 3] - 0.01))
    )
    outcomes = []
    for warm_up in (False, True):
        be = make_backend(backend_name, cache)
        try:
            if warm_up:
                be.reset(other)
                be.execute(g_other, force=100.0)
                be.reset(scene)  # the same box and grasp at another force: nearby pad poses
                be.execute(g, force=120.0)
            be.reset(scene)
            outcomes.append(be.execute(g, force=62.5).to_dict())
        finally:
            be.close()
    assert outcomes[0]["l_c_m"] is not None
    assert outcomes[0] == outcomes[1]
