"""Mesh items: the three example meshes (docs/examples/meshes) load as catalog items with the
right size, placement, mass, hardness regions and convex collision pieces, and render the same
in PyBullet and MuJoCo; bad meshes give one-line errors naming the file."""

from __future__ import annotations

import math

import mujoco  # noqa: F401  hard dependencies: missing must fail, not skip
import numpy as np
import pybullet  # noqa: F401
import pytest
from _catalog_helpers import EXAMPLES, example_items, isolated_catalog  # noqa: F401

from gentlegrasp.errors import ConfigError
from gentlegrasp.types import ItemPose, SceneState
from gentlegrasp.world import catalog, sr305_intrinsics

pytest.importorskip("coacd")  # the optional [mesh] extra (trimesh comes with viser)


def _hull_volume(m) -> float:
    import trimesh

    return float(trimesh.Trimesh(m.vertices, m.faces).convex_hull.volume)


@pytest.mark.usefixtures("example_items")
def test_l_block_size_units_placement_and_volume():
    it = catalog.get_item("foam_l_block").check()
    V = it.mesh().vertices
    # the file is 8 x 9 x 4 cm with units: cm; bottom-face centre at the origin
    np.testing.assert_allclose(V.max(0) - V.min(0), [0.08, 0.09, 0.04], atol=1e-9)
    np.testing.assert_allclose((V.max(0) + V.min(0))[:2] / 2, [0, 0], atol=1e-9)
    assert V[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    # L = 8 x 9 minus 5 x 6 (cm), 4 cm thick
    assert it.volume == pytest.approx((72 - 30) * 4 * 1e-6, rel=1e-9)
    assert it.mass == 0.03 and it.category == "other" and it.split == "unknown"


@pytest.mark.usefixtures("example_items")
def test_soft_ball_mass_from_density_and_painted_valve():
    it = catalog.get_item("soft_ball").check()
    # density 60 kg/m^3 x the enclosed volume (icosphere of a 70 x 70 x 60 mm ellipsoid)
    ellipsoid = 4 / 3 * math.pi * 0.035 * 0.035 * 0.030
    assert it.volume == pytest.approx(ellipsoid, rel=0.03)
    assert it.mass == pytest.approx(60 * it.volume, rel=1e-12)
    # painted patch on top reads 80 -> 0.8; the foam reads 12 -> 0.1
    s = it.stiffness_at(np.array([[0, 0, 0.06], [0.035, 0, 0.03], [0, 0, 0.0]]))
    np.testing.assert_array_equal(s, [0.8, 0.1, 0.1])
    assert len(it.collision_meshes()) == 1  # convex: its hull


@pytest.mark.usefixtures("example_items")
def test_peanut_groups_bands_up_axis_and_coacd():
    it = catalog.get_item("peanut_toy").check()
    ext = it.extents
    # the glTF file is +Y up; as an item the 124 mm long axis is z
    assert ext[2] == pytest.approx(0.124, abs=1e-6) and ext[0] < 0.07 and ext[1] < 0.07
    # waist (group, 18 -> 0.2), lobe (default 40 -> 0.4), end caps (band, 70 -> 0.7)
    V = it.mesh().vertices
    waist = V[np.argmin(np.abs(V[:, 2] - 0.062) + np.abs(V[:, 1]))]
    lobe = V[np.argmin(np.abs(V[:, 2] - 0.03) + np.abs(V[:, 1]))]
    pts = np.array([waist, lobe, [0, 0, 0.0], [0, 0, 0.124]])
    np.testing.assert_array_equal(it.stiffness_at(pts), [0.2, 0.4, 0.7, 0.7])
    names = [p.name for p in it.parts()]
    assert names == ["body", "group_waist"]
    pieces = it.collision_meshes()
    assert len(pieces) >= 2  # non-convex: CoACD pieces, not one hull over the waist
    # the pieces cover the item and stay close to it (their hulls add little volume)
    assert sum(_hull_volume(p) for p in pieces) >= 0.97 * it.volume
    assert sum(_hull_volume(p) for p in pieces) < _hull_volume(it.mesh())
    lo, hi = V.min(0), V.max(0)
    for p in pieces:
        assert (p.vertices >= lo - 2e-3).all() and (p.vertices <= hi + 2e-3).all()


@pytest.mark.usefixtures("example_items")
def test_auto_decomposition_of_the_l_block_is_not_its_hull():
    it = catalog.get_item("foam_l_block")
    pieces = it.collision_meshes()
    assert len(pieces) >= 2
    # one hull would fill the L's inner corner (5 x 6 x 4 cm^3 = 120 cm^3 extra)
    assert sum(_hull_volume(p) for p in pieces) < it.volume + 30e-6


def _write(path, text):
    path.write_text(text)
    return path


def _catalog_with(tmp_path, mesh_name, geometry_extra="", hardness="{default: 30}"):
    return _write(
        tmp_path / "cat.yaml",
        "format: gentlegrasp.items/1\nitems:\n"
        f"  - {{name: thing, split: unknown, category: other, mass: 0.05, appearance: {{body: 'ffffff'}},\n"
        f"     geometry: {{type: mesh, file: {mesh_name}{geometry_extra}}}, hardness: {hardness}}}\n",
    )


@pytest.mark.usefixtures("isolated_catalog")
def test_open_mesh_is_rejected_naming_the_file(tmp_path):
    import trimesh

    box = trimesh.creation.box((0.05, 0.05, 0.05))
    box.update_faces(np.arange(len(box.faces)) != 0)  # one triangle missing
    box.export(tmp_path / "open.obj")
    [it] = catalog.load_item_file(_catalog_with(tmp_path, "open.obj"))
    with pytest.raises(ConfigError, match=r"open\.obj: the mesh is not watertight \(\d+ open"):
        it.mesh()


@pytest.mark.usefixtures("isolated_catalog")
def test_wrong_units_suggest_the_right_ones(tmp_path):
    [it] = catalog.load_item_file(_catalog_with(tmp_path, str(EXAMPLES / "l_block.obj")))
    with pytest.raises(ConfigError, match=r"l_block\.obj: size 8 x 9 x 4 m .*set units: cm"):
        it.mesh()


@pytest.mark.usefixtures("isolated_catalog")
def test_unknown_group_is_named(tmp_path):
    f = _catalog_with(
        tmp_path,
        str(EXAMPLES / "peanut.glb"),
        ", up: y",
        "{default: 30, regions: [{group: handle, hardness: 50}]}",
    )
    [it] = catalog.load_item_file(f)
    with pytest.raises(ConfigError, match=r"no group 'handle' in the mesh; groups: waist, lobes"):
        it.stiffness_at(np.zeros((1, 3)))


@pytest.mark.usefixtures("isolated_catalog")
def test_missing_mesh_file_names_key_and_value(tmp_path):
    f = _catalog_with(tmp_path, "nope.stl")
    with pytest.raises(ConfigError) as e:
        catalog.load_item_file(f)
    assert str(e.value).startswith(
        f"{f}: items[0] (thing).geometry.file: file not found: 'nope.stl'"
    )


@pytest.fixture(scope="module")
def backends(tmp_path_factory):
    from gentlegrasp.plugins import Registry

    cache = str(tmp_path_factory.mktemp("ggcache"))
    reg = Registry().load()
    made = {
        "pybullet": reg.create("backends", "pybullet", {"cache_dir": cache, "settle_steps": 10}),
        "mujoco": reg.create("backends", "mujoco", {"cache_dir": cache, "settle_steps": 10}),
    }
    yield made
    for be in made.values():
        be.close()


@pytest.mark.usefixtures("example_items")
def test_mesh_items_render_the_same_in_both_backends(backends):
    """The same scene (the three mesh items on the table at fixed rest poses) renders within the
    cross-backend bound of tests/test_cross_backend.py: median |depth difference| on item
    pixels <= 2 mm (and the depth-buffer bound), the same labels, the same stiffness."""
    poses = []
    for name, xy in (
        ("foam_l_block", (-0.07, 0.0)),
        ("soft_ball", (0.06, 0.05)),
        ("peanut_toy", (0.05, -0.06)),
    ):
        it = catalog.get_item(name)
        R = it.rest_rotations()[0][0]
        poses.append(ItemPose(name, it.rest_pose(R, xy, yaw=0.3, z_surface=0.0)))
    state = SceneState("table", tuple(poses))
    K = sr305_intrinsics(256, 192)
    renders = {}
    for name, be in backends.items():
        back = be.reset(state)
        assert [i.name for i in back.items] == [p.name for p in poses]
        renders[name] = be.render(K, be.observation_pose())
    a, b = renders["pybullet"], renders["mujoco"]
    both = (a.segmentation > 0) & (b.segmentation > 0)
    either = (a.segmentation > 0) | (b.segmentation > 0)
    assert both.sum() > 1000  # the items are in view
    med = float(np.median(np.abs(a.depth - b.depth)[both]))
    n, f, z = 0.05, 5.0, 0.5
    assert med <= 0.002 and med <= 100 * z * z * (f - n) / (f * n * 2**24)
    assert (a.segmentation == b.segmentation).mean() > 0.995
    assert ((a.segmentation == b.segmentation) & either).sum() / either.sum() > 0.99
    assert set(np.unique(a.segmentation)) == {0, 1, 2, 3}
    items = (a.segmentation > 0) & (a.segmentation == b.segmentation)
    assert (a.stiffness[items] == b.stiffness[items]).mean() > 0.99
    # several tones are visible: the regions reached the ground truth
    assert len(np.unique(np.round(a.stiffness[items], 3))) >= 3


@pytest.mark.usefixtures("isolated_catalog")
def test_obj_objects_are_vertex_groups(tmp_path):
    # a closed tetrahedron (outward winding) whose faces are in two OBJ objects
    (tmp_path / "tetra.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\no base\nf 1 3 2\nf 1 2 4\no side\nf 1 4 3\nf 2 3 4\n"
    )
    f = _catalog_with(
        tmp_path, "tetra.obj", ", units: cm, scale: 5", "{default: 20, regions: [{group: side, hardness: 80}]}"
    )  # fmt: skip
    [it] = catalog.load_item_file(f)
    it.check()
    assert it.volume == pytest.approx(0.05**3 / 6, rel=1e-9)
    # face centres (item frame: bounding-box bottom centre at the origin, 5 cm sides)
    off = np.array([0.025, 0.025, 0.0])
    base_z0 = np.array([1 / 3, 1 / 3, 0]) * 0.05 - off  # on the z = 0 face (object base)
    side_x0 = np.array([0, 1 / 3, 1 / 3]) * 0.05 - off  # on the x = 0 face (object side)
    np.testing.assert_array_equal(it.stiffness_at(np.array([base_z0, side_x0])), [0.2, 0.8])
