"""The item catalog: counts, sizes, closed meshes, stiffness fields, hardness mapping, k(s)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _catalog_helpers import isolated_catalog  # noqa: F401

from gentlegrasp.world import (
    CATALOG,
    BottleShape,
    BoxShape,
    get_item,
    hardness_to_score,
    item_names,
    k_of_score,
    quantize_score,
    score_of_k,
    validate_item_names,
    write_obj,
)

# the shipped items only: no $GENTLEGRASP_ITEMS, no user folder
pytestmark = pytest.mark.usefixtures("isolated_catalog")


def test_counts_and_categories():
    train, unknown = item_names("train"), item_names("unknown")
    assert len(train) >= 15 and len(unknown) >= 7
    for split in (train, unknown):
        cats = {CATALOG[n].category for n in split}
        assert cats == {"bottle", "box"}
    assert not set(train) & set(unknown)


@pytest.mark.parametrize("name", list(CATALOG))
def test_item_sizes_masses_and_mesh(name):
    it = get_item(name)
    assert 0.04 <= it.graspable_width <= 0.13
    assert 0.03 < it.mass < 2.0
    vol, com, inertia = it.mesh().mass_properties()
    assert vol > 0  # closed and outward-oriented
    density = it.mass / vol
    assert 40 < density < 1300  # from a near-empty cardboard box to a full bottle
    # independent volume: bottles by integrating the lathe profile, boxes by the rounded-box formula
    if isinstance(it.shape, BottleShape):
        prof = it.shape.profile(it.appearance.label)
        rs, zs = np.array([p[0] for p in prof]), np.array([p[1] for p in prof])
        # polygon with n_az = 40 sides: area factor (n/2) sin(2 pi / n) / pi
        f = 40 / 2 * math.sin(2 * math.pi / 40) / math.pi
        ref = 0.0
        for i in range(len(rs) - 1):
            dz = zs[i + 1] - zs[i]
            ref += (
                math.pi
                * f
                * it.shape.oval
                * dz
                * (rs[i] ** 2 + rs[i] * rs[i + 1] + rs[i + 1] ** 2)
                / 3
            )
        assert vol == pytest.approx(ref, rel=1e-6)
    else:
        sx, sy, sz = it.shape.size
        b = it.shape.bevel
        # box minus the material removed by rounding 12 edges (and 8 corners) with radius b
        edge_loss = (4 - math.pi) * b * b * ((sx - 2 * b) + (sy - 2 * b) + (sz - 2 * b))
        corner_loss = (8 - 4 / 3 * math.pi) * b**3
        ref = sx * sy * sz - edge_loss - corner_loss
        assert vol == pytest.approx(ref, rel=0.01)
    m, com2, inertia2 = it.mass_properties()
    assert m == it.mass
    ev = np.linalg.eigvalsh(inertia2)
    assert ev.min() > 0
    # bottles and boxes are symmetric about the z axis in x, y
    assert abs(com2[0]) < 1e-6 and abs(com2[1]) < 1e-6
    # the collision mesh is the same shape, coarser (vertices on the rendered surface)
    cm = it.collision_mesh()
    assert len(cm.vertices) < len(it.mesh().vertices)
    np.testing.assert_allclose(cm.vertices.max(0) - cm.vertices.min(0), it.extents, atol=5e-4)
    assert cm.mass_properties()[0] == pytest.approx(vol, rel=0.03)
    pieces = it.collision_meshes()
    allv = np.concatenate([p.vertices for p in pieces])
    np.testing.assert_allclose(allv.max(0) - allv.min(0), it.extents, atol=5e-4)
    assert sum(p.mass_properties()[0] for p in pieces) == pytest.approx(vol, rel=0.05)
    # parts cover the whole surface
    assert sum(len(p.mesh.faces) for p in it.parts()) == len(it.mesh().faces)


def test_hardness_mapping_and_tones():
    assert hardness_to_score([0, 14.9, 15, 24.9, 50, 85, 94.9, 95, 100]).tolist() == [
        0.1,
        0.1,
        0.2,
        0.2,
        0.5,
        0.9,
        0.9,
        1.0,
        1.0,
    ]
    assert quantize_score([0.0, 0.04, 0.149, 0.15, 0.96]).tolist() == [0.0, 0.1, 0.1, 0.2, 1.0]
    for it in CATALOG.values():
        s = it.stiffness_at(it.mesh().vertices)
        tones = np.round(s * 10)
        assert np.allclose(s * 10, tones) and s.min() >= 0.1 and s.max() <= 1.0


def test_stiffness_field_is_inhomogeneous_and_follows_the_rules():
    b = get_item("water_bottle")
    sh = b.shape
    cap = b.stiffness_at([[0, 0, sh.height - 0.001]])[0]
    neck = b.stiffness_at([[sh.neck_radius, 0, sh.z_neck + 0.005]])[0]
    wall = b.stiffness_at([[sh.radius, 0, 0.08]])[0]
    bottom = b.stiffness_at([[0.0, 0, 0.0]])[0]
    assert cap == 1.0 and neck >= 0.8 and bottom >= 0.7 and wall <= 0.3
    assert len(set(b.stiffness_at(b.mesh().sample_surface(5000, 0)))) >= 5
    box = get_item("tissue_box")
    sx, sy, sz = box.shape.size
    centre = box.stiffness_at([[0, -sy / 2, sz / 2]])[0]
    edge = box.stiffness_at([[0, -sy / 2, sz]])[0]
    corner = box.stiffness_at([[sx / 2, -sy / 2, sz]])[0]
    assert centre <= 0.2 < edge <= corner
    # oval bottles are softer on their flat sides
    sham = get_item("shampoo_bottle")
    flat = sham.hardness_at([[0, sham.shape.radius * sham.shape.oval, 0.08]])[0]
    round_side = sham.hardness_at([[sham.shape.radius, 0, 0.08]])[0]
    assert flat < round_side


def test_appearance_does_not_encode_stiffness():
    # each coloured part spans several stiffness tones, and equal tones appear in several colours
    for it in CATALOG.values():
        body = next(p for p in it.parts() if p.name == "body")
        tones = set(it.stiffness_at(body.mesh.sample_surface(4000, 1)))
        assert len(tones) >= 2, it.name
    colours = {tuple(get_item(n).appearance.body) for n in CATALOG}
    assert len(colours) >= 15


def test_compliance_law():
    assert k_of_score(0.1) == pytest.approx(4000.0)
    assert k_of_score(1.0) == pytest.approx(80000.0)
    s = np.linspace(0.1, 1.0, 10)
    k = k_of_score(s)
    assert np.all(np.diff(np.log(k)) == pytest.approx(np.log(20) / 9))
    np.testing.assert_allclose(score_of_k(k), s)
    closure = 62.5 / k
    assert closure[0] == pytest.approx(0.015625) and closure[-1] < 0.001


def test_unknown_item_did_you_mean():
    with pytest.raises(ValueError, match="did you mean 'water_bottle'"):
        get_item("water_botle")
    with pytest.raises(ValueError, match="Known items"):
        validate_item_names(["tea_box", "nothing_like_it"])
    assert validate_item_names(["tea_box"]) == ("tea_box",)


def test_obj_files(tmp_path):
    it = get_item("tea_box")
    files = it.write_meshes(tmp_path)
    assert set(files) == {"collision_0", "body", "label"}
    assert list(get_item("water_bottle").write_meshes(tmp_path))[:3] == [
        "collision_0",
        "collision_1",
        "collision_2",
    ]
    text = files["collision_0"].read_text().splitlines()
    nv = sum(1 for ln in text if ln.startswith("v "))
    nf = sum(1 for ln in text if ln.startswith("f "))
    assert (nv, nf) == (len(it.collision_mesh().vertices), len(it.collision_mesh().faces))
    # the same definition reuses the file
    assert it.write_meshes(tmp_path) == files
    p = write_obj(tmp_path / "x.obj", it.mesh())
    assert p.read_text().startswith("# gentlegrasp")


def test_surface_samples_lie_on_the_mesh():
    it = get_item("tea_box")
    p = it.mesh().sample_surface(2000, 3)
    h = np.array(it.shape.size) / 2
    q = np.abs(p - [0, 0, h[2]])
    # every point is on some face plane (within the 2 mm bevel band)
    assert np.all(np.min(h - q, axis=1) < 2.1e-3)
    lo, hi = it.stiffness_range()
    assert lo <= 0.5 and hi >= 0.8


def test_box_shape_field_symmetry():
    box = BoxShape(size=(0.1, 0.06, 0.04))
    pts = np.array([[0.05, 0.01, 0.02], [-0.05, -0.01, 0.02]])
    h = box.hardness(pts)
    assert h[0] == pytest.approx(h[1])
