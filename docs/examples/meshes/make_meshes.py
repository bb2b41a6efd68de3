"""Writes the three example meshes of docs/catalog.md (made here, not downloaded):

* ``soft_ball.stl``: a squashed foam ball, 70 x 70 x 60 mm, in millimetres (binary STL), and
  ``soft_ball_paint.txt``: a painted hardness map (a hard valve patch on top);
* ``peanut.glb``: a dumbbell-shaped squeeze toy 124 mm long, +Y up (glTF convention), two named
  meshes ``lobes`` and ``waist`` (vertex groups), non-convex;
* ``l_block.obj``: an L-shaped foam block 8 x 9 x 4 cm, in centimetres, non-convex.

Run: ``python docs/examples/meshes/make_meshes.py`` (needs trimesh and numpy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


def soft_ball() -> None:
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    m.apply_scale((35.0, 35.0, 30.0))  # mm
    m.apply_translation((0, 0, 30.0))
    m.export(HERE / "soft_ball.stl")
    v = np.asarray(m.vertices)
    h = np.where(v[:, 2] > 55.0, 80.0, np.nan)  # the valve patch; elsewhere keep the default
    rows = np.column_stack([v, h])
    header = "painted hardness of soft_ball.stl: x y z (mm, file coordinates) and Shore-like reading; nan = keep"
    np.savetxt(HERE / "soft_ball_paint.txt", rows, fmt="%.4f", header=header)


def peanut() -> trimesh.Trimesh:
    # profile (r, z) in metres, from the bottom pole to the top pole
    t = np.linspace(0, np.pi, 25)
    z = 0.062 * (1 - np.cos(t))  # 0 .. 0.124
    r = 0.03 * np.sin(t) * (1 - 0.45 * np.exp(-(((z - 0.062) / 0.018) ** 2)))
    r[0] = r[-1] = 0.0
    m = trimesh.creation.revolve(np.column_stack([r, z]), sections=32)
    assert m.is_watertight
    c = m.triangles_center[:, 2]
    waist = np.abs(c - 0.062) < 0.022
    scene = trimesh.Scene()
    # glTF is +Y up: turn +z to +y
    R = trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0))
    for name, sel in (("lobes", ~waist), ("waist", waist)):
        part = m.submesh([np.flatnonzero(sel)], append=True)
        part.apply_transform(R)
        scene.add_geometry(part, geom_name=name, node_name=name)
    scene.export(HERE / "peanut.glb")
    return m


def l_block() -> None:
    pts = np.array([[0, 0], [8, 0], [8, 3], [3, 3], [3, 9], [0, 9]], dtype=np.float64)  # cm
    tris = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 5], [3, 4, 5]])
    m = trimesh.creation.extrude_triangulation(pts, tris, height=4.0)
    assert m.is_watertight and m.volume > 0
    m.export(HERE / "l_block.obj")


if __name__ == "__main__":
    soft_ball()
    peanut()
    l_block()
    for f in sorted(HERE.iterdir()):
        print(f.name, f.stat().st_size)
