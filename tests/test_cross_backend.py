"""PyBullet and MuJoCo run the same world: a scene settled in one backend is saved, loaded into
the other, and both render the same depth (median |difference| on item pixels <= 2 mm) and the
same labels; the same grasp closes the same way in both."""

from __future__ import annotations

import mujoco  # noqa: F401  hard dependencies: missing must fail, not skip
import numpy as np
import pybullet  # noqa: F401
import pytest

from gentlegrasp.plugins import Registry  # noqa: E402
from gentlegrasp.types import GraspCandidate, ItemPose, SceneSpec, SceneState  # noqa: E402
from gentlegrasp.world import (  # noqa: E402
    get_item,
    item_in_bin,
    k_of_score,
    load_scene,
    make_pose,
    save_scene,
    sr305_intrinsics,
)

R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture(scope="module")
def backends(tmp_path_factory):
    cache = str(tmp_path_factory.mktemp("ggcache"))
    reg = Registry().load()
    made = {
        "pybullet": reg.create("backends", "pybullet", {"cache_dir": cache, "settle_steps": 360}),
        "mujoco": reg.create("backends", "mujoco", {"cache_dir": cache, "settle_steps": 750}),
    }
    yield made
    for be in made.values():
        be.close()


def _compare(a, b):
    """(median |depth a - depth b| on pixels that are items in both, label agreement on all
    pixels, IoU of the item pixels)."""
    both = (a.segmentation > 0) & (b.segmentation > 0)
    either = (a.segmentation > 0) | (b.segmentation > 0)
    med = float(np.median(np.abs(a.depth - b.depth)[both]))
    agree = float((a.segmentation == b.segmentation).mean())
    iou = float(((a.segmentation == b.segmentation) & either).sum() / either.sum())
    return med, agree, iou


@pytest.mark.parametrize("settle_in,load_in", [("mujoco", "pybullet"), ("pybullet", "mujoco")])
def test_saved_scene_renders_the_same_in_both(backends, tmp_path, settle_in, load_in):
    src, dst = backends[settle_in], backends[load_in]
    spec = SceneSpec(mode="bin", split="train", num_items=4, seed=7)
    state = src.reset(spec)
    # strays are re-dropped and, if still out, removed: every item left is in the bin
    assert state.backend == settle_in and 1 <= len(state.items) <= spec.num_items
    assert all(item_in_bin(it.name, it.pose) for it in state.items)
    path = tmp_path / "scene.json"
    save_scene(state, path)
    loaded = load_scene(path)
    back = dst.reset(loaded)
    assert back.backend == load_in
    for x, y in zip(state.items, back.items, strict=True):
        assert x.name == y.name
        np.testing.assert_allclose(y.pose, x.pose, atol=1e-9)  # loaded exactly, not settled
    K = sr305_intrinsics(128, 96)
    renders = {}
    for name, be in backends.items():
        T = be.observation_pose()
        renders[name] = be.render(K, T)
    T_pb = backends["pybullet"].observation_pose()
    T_mj = backends["mujoco"].observation_pose()
    np.testing.assert_allclose(T_pb, T_mj, atol=1e-12)
    a, b = renders["pybullet"], renders["mujoco"]
    med, agree, iou = _compare(a, b)
    assert med <= 0.002  # the bound
    # Same meshes, same poses, same camera (above): only the depth buffers differ. A 24-bit
    # buffer with planes n, f resolves z^2 (f - n) / (f n 2^24) at depth z (~3e-7 m at 0.5 m,
    # n = 0.05 m, f = 5 m, both backends' planes); allow 100 such steps.
    n, f, z = 0.05, 5.0, 0.5
    assert med <= 100 * z * z * (f - n) / (f * n * 2**24)
    assert agree > 0.995 and iou > 0.99
    assert set(np.unique(a.segmentation)) == set(np.unique(b.segmentation))
    items = (a.segmentation > 0) & (a.segmentation == b.segmentation)
    assert (a.stiffness[items] == b.stiffness[items]).mean() > 0.99
    bg = (a.segmentation == 0) & (b.segmentation == 0)
    assert np.nanmedian(np.abs(a.depth - b.depth)[bg]) < 1e-4  # table and bin too


def _carton_face_closure(force: float, tip_z: float = 0.095) -> float:
    """2 F / k of the upright carton pressed on its face by pads whose tips are at ``tip_z``:
    each pad presses the 27 x 65 mm pad rectangle clipped to the box, and its stiffness is the
    field's k averaged over that patch (plain geometry, fine grid)."""
    it = get_item("juice_carton")
    sx, sy, sz = it.shape.size
    X, Z = np.meshgrid(
        np.linspace(-0.0135, 0.0135, 200),
        np.linspace(tip_z, min(tip_z + 0.065, sz), 200),
        indexing="ij",
    )
    P = np.column_stack([X.ravel(), np.full(X.size, sy / 2), Z.ravel()])
    return 2 * force / float(np.mean(k_of_score(it.stiffness_at(P))))


def test_same_grasp_same_closure_in_both(backends):
    """A soft carton face pressed at 62.5 N: both backends give l_c, l_g and the closure
    2 F / k(patch) to within a few per cent of each other."""
    res = {}
    for name, be in backends.items():
        be.reset(SceneState("table", (ItemPose("juice_carton", np.eye(4)),)))
        g = GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0, 0, 0.095)))
        res[name] = be.execute(g, force=62.5)
        assert res[name].success, (name, res[name].info)
    pb, mj = res["pybullet"], res["mujoco"]
    assert mj.l_c == pytest.approx(pb.l_c, abs=5e-4)
    assert mj.l_g == pytest.approx(pb.l_g, abs=5e-4)
    expected = _carton_face_closure(62.5)
    for out in (pb, mj):
        assert out.l_c - out.l_g == pytest.approx(expected, rel=0.05)
    assert mj.deformation_rate == pytest.approx(pb.deformation_rate, rel=0.05)


def test_soft_part_at_full_force_closes_by_the_law_in_both(backends):
    """Review 38 D1: at 125 N the carton face (score 0.4) lets each pad sink ~15 mm, past the
    8 mm set-back of the linkage above the pad, so the linkage presses the carton too. It is
    part of the finger's compliant contact in both backends (in MuJoCo it used to keep the
    default, rigid solref: the closure stopped at 18.6 mm of 30.1, pad force 77 N, "ok")."""
    expected = _carton_face_closure(125.0)
    assert expected / 2 > 0.012  # each pad sinks well past the linkage's 8 mm set-back
    res = {}
    for name, be in backends.items():
        be.reset(SceneState("table", (ItemPose("juice_carton", np.eye(4)),)))
        g = GraspCandidate(0, 0, 0.0, 0.14, 0.5, 1.0, pose_world=make_pose(R_DOWN, (0, 0, 0.095)))
        res[name] = out = be.execute(g, force=125.0)
        assert out.reason == "ok", (name, out.info)
        assert out.l_c - out.l_g == pytest.approx(expected, rel=0.02), name  # docs/mujoco.md
    pb, mj = res["pybullet"], res["mujoco"]
    assert mj.info["pad_force_n"] == pytest.approx([125.0, 125.0], rel=0.01)
    assert mj.l_g == pytest.approx(pb.l_g, abs=5e-4)


def test_items_have_the_same_colours_in_both(backends):
    """Review 38 D4: MuJoCo's lighting (headlight ambient 0.35 + diffuse 0.45, plus a top light
    of diffuse 0.7) added up to ~1.5x an item's colour and clipped: the tea box's (165, 214,
    167) rendered (255, 255, 255), as PyBullet's (160, 207, 161). Now MuJoCo lights a render as
    PyBullet's TinyRenderer does: each item alone on the table, and every item of a bin scene,
    has the same median colour in both, within 8 of 255 per channel (measured <= 5 alone, <= 7 in the bin)."""
    K = sr305_intrinsics(128, 128)

    def medians(state):
        out = {}
        for name, be in backends.items():
            be.reset(state)
            r = be.render(K, be.observation_pose())
            out[name] = {
                i: np.median(r.rgb[r.segmentation == i].astype(float), axis=0)
                for i in range(1, len(state.items) + 1)
                if (r.segmentation == i).sum() >= 20
            }
        return out

    for name in ("tea_box", "cookie_tin", "cracker_box", "tissue_box", "pasta_box", "water_bottle"):
        m = medians(SceneState("table", (ItemPose(name, np.eye(4)),)))
        assert m["pybullet"].keys() == m["mujoco"].keys() == {1}, name
        d = np.abs(m["mujoco"][1] - m["pybullet"][1]).max()
        assert d <= 8, (name, m)
    assert m["pybullet"][1][2] > m["pybullet"][1][0] + 30  # a blue bottle, not grey
    state = backends["pybullet"].reset(SceneSpec(mode="bin", split="train", num_items=4, seed=7))
    m = medians(state)
    assert len(m["pybullet"]) >= 3 and m["pybullet"].keys() == m["mujoco"].keys()
    for i in m["pybullet"]:
        assert np.abs(m["mujoco"][i] - m["pybullet"][i]).max() <= 8, (i, m)
