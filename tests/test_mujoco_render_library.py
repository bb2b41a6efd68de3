"""The MuJoCo renderer's mesh library: scenes drawn from one shared context give the same
pixels as a context made for each model, and a mesh the library cannot vouch for gets its own
context."""

from __future__ import annotations

import mujoco  # a hard dependency of the mujoco backend: missing must fail, not skip
import numpy as np
import pytest

from gentlegrasp.types import SceneSpec
from gentlegrasp.world import sr305_intrinsics
from gentlegrasp_mujoco import MuJoCoConfig
from gentlegrasp_mujoco import _render as render_mod
from gentlegrasp_mujoco._backend import MuJoCoBackend
from gentlegrasp_mujoco._gl import resolve_platform


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


def _renders(cache: str, *, library: bool) -> tuple[list, MuJoCoBackend]:
    """RGB, depth and geom ids of three bin and one table scene at 96 x 80."""
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=200))
    if not library:  # every model gets its own context, as before the library existed
        be._renderer._library.mapping = lambda m: None
    K = sr305_intrinsics(96, 80)
    out = []
    try:
        for seed, mode in ((0, "bin"), (1, "bin"), (2, "table"), (3, "bin")):
            n = 3 if mode == "bin" else 1
            be.reset(SceneSpec(mode=mode, split="train", num_items=n, seed=seed))
            T = be.observation_pose()
            out.append(be._renderer.render(be._d, K, T))
        stats = (be._renderer.binds, be._renderer.library_binds)
    finally:
        be.close()
    return out, stats


def test_library_draws_the_same_pixels_as_a_context_per_model(cache):
    lib, (binds, lib_binds) = _renders(cache, library=True)
    own, (binds_own, lib_binds_own) = _renders(cache, library=False)
    assert binds == 4 and lib_binds == 4, "catalog meshes must all come from the library"
    assert binds_own == 4 and lib_binds_own == 0
    for a, b in zip(lib, own, strict=True):
        rgb_a, depth_a, gid_a = a
        rgb_b, depth_b, gid_b = b
        assert (gid_a >= 0).any()
        assert np.array_equal(rgb_a, rgb_b)
        assert np.array_equal(depth_a, depth_b, equal_nan=True)
        assert np.array_equal(gid_a, gid_b)


INLINE_MESH = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="box" size="1 1 0.01" pos="0 0 -0.01"/>
    <body pos="0 0 0.02"><geom name="tet" type="mesh" mesh="tet"/></body>
  </worldbody>
</mujoco>
"""


TET_OBJ = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def _model_xml(case: str, tmp_path) -> str:
    if case == "inline-mesh":  # a mesh without a file
        return INLINE_MESH
    if case == "no-mesh":
        return INLINE_MESH.replace(
            'type="mesh" mesh="tet"', 'type="box" size="0.05 0.05 0.05"'
        ).replace('<mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>', "")
    # a file mesh with a material: materials (and their textures) live in the context
    obj = tmp_path / "tet.obj"
    obj.write_text(TET_OBJ)
    return INLINE_MESH.replace(
        '<mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>',
        f'<mesh name="tet" file="{obj}"/><material name="red" rgba="1 0 0 1"/>',
    ).replace('mesh="tet"/>', 'mesh="tet" material="red"/>')


@pytest.mark.parametrize("case", ["inline-mesh", "material", "no-mesh"])
def test_models_the_library_cannot_serve_get_their_own_context(case, tmp_path):
    """A mesh given by its vertices has no file to compile into the library, a material's
    textures live in the context, a model without meshes needs no library: each is drawn
    with a context of its own (and still renders its geom)."""
    m = mujoco.MjModel.from_xml_string(_model_xml(case, tmp_path))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r = render_mod.OffscreenRenderer(resolve_platform("auto"))
    try:
        r.bind(m)
        K = sr305_intrinsics(64, 64)
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down -z
        T[:3, 3] = (0.02, 0.02, 0.5)
        _, depth, gid = r.render(d, K, T)
        assert (r.binds, r.library_binds) == (1, 0)
        tet = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tet")
        assert (gid == tet).sum() > 20
        assert m.nmesh == (0 if case == "no-mesh" else 1)
        top = 0.07 if case == "no-mesh" else 0.12  # the box's top face / the tet's apex
        assert np.nanmin(depth) == pytest.approx(0.5 - top, abs=0.02)
    finally:
        r.close()


def test_a_mesh_that_compiles_differently_is_not_taken_from_the_library(cache, monkeypatch):
    """The library compares every compiled array; a mesh whose copy differs (here: one vertex
    moved in the library) makes the model use a context of its own."""
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache, settle_steps=100))
    try:
        be.reset(SceneSpec(mode="table", split="train", num_items=1, seed=5))
        r = be._renderer
        assert r.library_binds == 1
        r._library.model.mesh_vert[0, 0] += 1e-6
        r.bind(be._m)
        assert (r.binds, r.library_binds) == (2, 1)
    finally:
        be.close()
