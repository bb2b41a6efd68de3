"""The object catalog: procedurally defined bottles and boxes with inhomogeneous stiffness.

Every item is defined by a few dimensions (metres), a mass (kg), an appearance and a hardness
field. From these come its triangle mesh (:meth:`Item.mesh`, OBJ files via
:meth:`Item.write_meshes`), its mass properties and its stiffness field
:meth:`Item.stiffness_at`, evaluated analytically in item-local coordinates.

Item frame: origin at the centre of the bottom face, z up along the bottle axis / box height.

Hardness and stiffness score (paper §3.1.1: scores "based on manual measurements by a hardness
meter", shown as 10 green tones):
    ``H`` is a Shore-like durometer reading in [0, 100]. The score is its tone,
    ``score = clip(floor(H / 10 + 0.5), 1, 10) / 10`` -- so H < 15 -> 0.1, 15 <= H < 25 -> 0.2,
    ..., H >= 95 -> 1.0 (see :func:`hardness_to_score`).

Compliance law used by both physics backends (:func:`k_of_score`):
    ``k(s) = K_SOFT * (K_HARD / K_SOFT) ** ((s - 0.1) / 0.9)`` N/m with K_SOFT = 4000 N/m at
    s = 0.1 and K_HARD = 80000 N/m at s = 1.0: pressing with 62.5 N closes a finger by 15.6 mm on
    the softest parts and by 0.8 mm on the hardest.
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from .transforms import make_pose, rot_x, rot_y, rot_z

__all__ = [
    "CATALOG",
    "K_HARD",
    "K_SOFT",
    "STIFFNESS_TONES",
    "Appearance",
    "BottleShape",
    "BoxShape",
    "Item",
    "MeshPart",
    "TriMesh",
    "get_item",
    "hardness_to_score",
    "item_names",
    "k_of_score",
    "quantize_score",
    "score_of_k",
    "validate_item_names",
    "world_cache_dir",
    "write_obj",
]

STIFFNESS_TONES = 10
K_SOFT = 4000.0  # N/m at score 0.1
K_HARD = 80000.0  # N/m at score 1.0


def hardness_to_score(hardness: np.ndarray | float) -> np.ndarray:
    """Shore-like hardness in [0, 100] -> stiffness score quantised to 10 tones 0.1 .. 1.0."""
    h = np.asarray(hardness, dtype=np.float64)
    tone = np.clip(np.floor(h / 10.0 + 0.5), 1, STIFFNESS_TONES)
    return tone / STIFFNESS_TONES


def quantize_score(s: np.ndarray | float) -> np.ndarray:
    """Round scores in [0, 1] to the nearest of the 10 tones 0.1 .. 1.0 (0 stays 0 = background)."""
    a = np.asarray(s, dtype=np.float64)
    q = np.clip(np.floor(a * STIFFNESS_TONES + 0.5), 1, STIFFNESS_TONES) / STIFFNESS_TONES
    return np.where(a <= 0, 0.0, q)


def k_of_score(s: np.ndarray | float) -> np.ndarray | float:
    """Local surface stiffness (N/m) of a part with stiffness score ``s`` (0.1 .. 1.0).

    Log-linear: 4000 N/m at 0.1, 80000 N/m at 1.0 (scores are clipped to [0.1, 1]). A finger
    pressing a part with force F sinks in by F / k(s).
    """
    a = np.clip(np.asarray(s, dtype=np.float64), 0.1, 1.0)
    k = K_SOFT * (K_HARD / K_SOFT) ** ((a - 0.1) / 0.9)
    return float(k) if k.ndim == 0 else k


def score_of_k(k: np.ndarray | float) -> np.ndarray | float:
    """Inverse of :func:`k_of_score` (N/m -> continuous score, not quantised)."""
    a = np.asarray(k, dtype=np.float64)
    s = 0.1 + 0.9 * np.log(a / K_SOFT) / math.log(K_HARD / K_SOFT)
    return float(s) if s.ndim == 0 else s


# --------------------------------------------------------------------------- meshes
@dataclass(frozen=True, eq=False)
class TriMesh:
    """A triangle mesh: ``vertices`` (V, 3) float64 metres, ``faces`` (F, 3) int64 indices,
    counter-clockwise seen from outside (outward normals)."""

    vertices: np.ndarray
    faces: np.ndarray

    def submesh(self, face_mask: np.ndarray) -> TriMesh:
        """The faces selected by a boolean (F,) mask, with unused vertices dropped."""
        f = self.faces[face_mask]
        used, inv = np.unique(f, return_inverse=True)
        return TriMesh(self.vertices[used], inv.reshape(f.shape).astype(np.int64))

    def face_centroids(self) -> np.ndarray:
        return self.vertices[self.faces].mean(axis=1)

    def face_normals(self) -> np.ndarray:
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-18)

    def sample_surface(self, n: int, rng: np.random.Generator | int = 0) -> np.ndarray:
        """(n, 3) points drawn uniformly (by area) on the surface."""
        rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
        v = self.vertices[self.faces]
        area = np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
        f = rng.choice(len(area), size=n, p=area / area.sum())
        a, b = rng.random((2, n))
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        t = v[f]
        return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])

    def vertex_normals(self) -> np.ndarray:
        """(V, 3) area-weighted unit vertex normals."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        vn = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(vn, self.faces[:, k], n)
        return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-18)

    def mass_properties(self, density: float = 1.0) -> tuple[float, np.ndarray, np.ndarray]:
        """(volume m^3, centroid (3,), inertia (3, 3) about the centroid for ``density``) of the
        closed surface as a solid (signed tetrahedra to the origin)."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
        vol = vol6.sum() / 6.0
        com = (vol6[:, None] * (a + b + c)).sum(0) / (24.0 * vol)
        # second moments: integral of x x^T over the solid
        S = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                S[i, j] = (
                    np.sum(
                        vol6
                        * (
                            2 * (a[:, i] * a[:, j] + b[:, i] * b[:, j] + c[:, i] * c[:, j])
                            + a[:, i] * b[:, j]
                            + a[:, j] * b[:, i]
                            + a[:, i] * c[:, j]
                            + a[:, j] * c[:, i]
                            + b[:, i] * c[:, j]
                            + b[:, j] * c[:, i]
                        )
                    )
                    / 120.0
                )
        S = S * density
        m = density * vol
        S_c = S - m * np.outer(com, com)
        inertia = np.trace(S_c) * np.eye(3) - S_c
        return float(vol), com, inertia


@dataclass(frozen=True, eq=False)
class MeshPart:
    """A coloured part of an item's surface (for rendering): ``name``, mesh and RGBA in [0, 1]."""

    name: str
    mesh: TriMesh
    rgba: tuple[float, float, float, float]


def write_obj(path: str | Path, mesh: TriMesh, *, name: str = "mesh") -> Path:
    """Write ``mesh`` as a Wavefront OBJ with smooth vertex normals, atomically; returns the path."""
    from ..io import atomic_write_text

    vn = mesh.vertex_normals()
    lines = [f"# gentlegrasp world mesh {name}", f"o {name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vn]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in mesh.faces + 1]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return Path(path)


def _lathe(profile: list[tuple[float, float]], n_az: int, ratio: float) -> TriMesh:
    """Surface of revolution of ``profile`` [(r, z)] (bottom to top, both ends on the axis with
    r = 0) about z; the y coordinate is scaled by ``ratio`` (oval cross-sections)."""
    rings = profile[1:-1]
    phi = np.linspace(0, 2 * np.pi, n_az, endpoint=False)
    verts = [np.array([0.0, 0.0, profile[0][1]])]
    for r, z in rings:
        verts.extend(np.column_stack([r * np.cos(phi), ratio * r * np.sin(phi), np.full(n_az, z)]))
    verts.append(np.array([0.0, 0.0, profile[-1][1]]))
    V = np.array(verts)
    top = len(V) - 1
    faces = []
    for j in range(n_az):  # bottom fan (normal -z)
        faces.append([0, 1 + (j + 1) % n_az, 1 + j])
    for i in range(len(rings) - 1):
        o0, o1 = 1 + i * n_az, 1 + (i + 1) * n_az
        for j in range(n_az):
            j1 = (j + 1) % n_az
            faces.append([o0 + j, o0 + j1, o1 + j1])
            faces.append([o0 + j, o1 + j1, o1 + j])
    o = 1 + (len(rings) - 1) * n_az
    for j in range(n_az):  # top fan (normal +z)
        faces.append([top, o + j, o + (j + 1) % n_az])
    return TriMesh(V, np.array(faces, dtype=np.int64))


def _rounded_box(
    size: tuple[float, float, float],
    bevel: float,
    extra: dict[int, list[float]],
    spacing: float | None = 0.012,
) -> TriMesh:
    """A box of full ``size`` (x, y, z) centred in x, y with z in [0, size_z]; edges rounded with
    radius ``bevel``; ``extra`` adds grid lines (local coordinate values) per axis; ``spacing``
    is the grid step on flat faces (None: no inner grid lines, for collision hulls)."""
    h = np.asarray(size, dtype=np.float64) / 2
    b = float(bevel)
    axes_vals = []
    for ax in range(3):
        n = 1 if spacing is None else max(4, int(math.ceil(2 * h[ax] / spacing)))
        vals = list(np.linspace(-h[ax], h[ax], n + 1))
        if b > 0:
            vals += list(np.linspace(-h[ax], -h[ax] + b, 4)) + list(
                np.linspace(h[ax] - b, h[ax], 4)
            )
        vals += [v - h[2] if ax == 2 else v for v in extra.get(ax, [])]
        axes_vals.append(np.unique(np.round(np.clip(vals, -h[ax], h[ax]), 9)))
    V_all, F_all = [], []
    off = 0
    for ax in range(3):
        u_ax, v_ax = [a for a in range(3) if a != ax]
        for sgn in (-1.0, 1.0):
            U, W = np.meshgrid(axes_vals[u_ax], axes_vals[v_ax], indexing="ij")
            P = np.zeros(U.shape + (3,))
            P[..., ax] = sgn * h[ax]
            P[..., u_ax] = U
            P[..., v_ax] = W
            nu, nv = U.shape
            idx = np.arange(nu * nv).reshape(nu, nv) + off
            a, bq, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
            # orientation: (u, v, ax) right-handed -> u x v = +ax; flip for the -ax face
            right = np.cross(np.eye(3)[u_ax], np.eye(3)[v_ax])[ax] > 0
            outward = (sgn > 0) == right
            if outward:
                tris = np.concatenate([np.stack([a, bq, c], -1), np.stack([a, c, d], -1)])
            else:
                tris = np.concatenate([np.stack([a, c, bq], -1), np.stack([a, d, c], -1)])
            V_all.append(P.reshape(-1, 3))
            F_all.append(tris.reshape(-1, 3))
            off += nu * nv
    V = np.concatenate(V_all)
    if b > 0:
        inner = np.clip(V, -(h - b), h - b)
        d = V - inner
        n = np.linalg.norm(d, axis=1, keepdims=True)
        V = np.where(n > 1e-12, inner + b * d / np.maximum(n, 1e-12), V)
    V[:, 2] += h[2]
    return TriMesh(V, np.concatenate(F_all).astype(np.int64))


# --------------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class BottleShape:
    """A bottle: lathe profile with a straight body, a shoulder, a neck and a cap (metres).

    ``radius`` is the body radius along x; ``oval`` scales y (1 = round, < 1 = flat-oval, flat
    sides facing +-y). Hardness values are Shore-like (0-100): ``wall`` for the thin body wall
    (``flat_soft`` is subtracted on the flat sides of oval bottles), harder towards the
    ``bottom`` and the ``shoulder`` with decay length ``falloff``; ``neck`` and ``cap``; ``ribs``
    are (z, half width, hardness) stiffening rings on the body.
    """

    radius: float
    body_height: float
    shoulder_height: float
    neck_radius: float
    neck_height: float
    cap_radius: float
    cap_height: float
    oval: float = 1.0
    base_fillet: float = 0.006
    wall: float = 25.0
    flat_soft: float = 0.0
    bottom: float = 75.0
    shoulder: float = 60.0
    neck: float = 85.0
    cap: float = 95.0
    falloff: float = 0.015
    ribs: tuple[tuple[float, float, float], ...] = ()

    @property
    def height(self) -> float:
        return self.body_height + self.shoulder_height + self.neck_height + self.cap_height

    @property
    def z_neck(self) -> float:
        return self.body_height + self.shoulder_height

    @property
    def z_cap(self) -> float:
        return self.z_neck + self.neck_height

    def profile(
        self, label: tuple[float, float] | None, *, coarse: bool = False
    ) -> list[tuple[float, float]]:
        """Lathe profile [(r, z)] from the bottom centre to the top centre (straight parts are
        not subdivided except at the label band); ``coarse`` uses fewer rings on curved parts
        and no label rings (collision hull)."""
        R, f = self.radius, self.base_fillet
        prof = [(0.0, 0.0), (R - f, 0.0)]
        for t in np.linspace(0, np.pi / 2, 3 if coarse else 5)[1:]:
            prof.append((R - f + f * math.sin(t), f - f * math.cos(t)))
        zs = [self.body_height]
        if label and not coarse:
            zs += [z for z in label if f < z < self.body_height]
        prof += [(R, z) for z in sorted(set(np.round(zs, 6)))]
        rn = self.neck_radius
        for t in np.linspace(0, 1, 5 if coarse else 9)[1:]:
            s = 0.5 - 0.5 * math.cos(math.pi * t)
            prof.append((R + (rn - R) * s, self.body_height + t * self.shoulder_height))
        prof.append((rn, self.z_cap))
        rc, cf = self.cap_radius, min(0.002, self.cap_height / 4)
        prof += [
            (rc, self.z_cap),
            (rc, self.height - cf),
            (rc - cf, self.height),
            (0.0, self.height),
        ]
        return prof

    def hardness(self, p: np.ndarray) -> np.ndarray:
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        w = np.full(len(p), self.wall, dtype=np.float64)
        if self.flat_soft:
            phi = np.arctan2(y / self.oval, x)
            w = w - self.flat_soft * np.sin(phi) ** 2
        zb = np.clip(z, 0.0, None)
        H = np.maximum(w, w + (self.bottom - w) * np.exp(-zb / self.falloff))
        H = np.maximum(
            H,
            w
            + (self.shoulder - w) * np.exp(-np.clip(self.body_height - z, 0, None) / self.falloff),
        )
        for zr, hw, hr in self.ribs:
            H = np.maximum(H, w + (hr - w) * np.exp(-(((z - zr) / hw) ** 2)))
        t = np.clip((z - self.body_height) / self.shoulder_height, 0, 1)
        H = np.where(z >= self.body_height, self.shoulder + (self.neck - self.shoulder) * t**2, H)
        H = np.where(z >= self.z_neck, self.neck, H)
        H = np.where(z >= self.z_cap - 1e-4, self.cap, H)
        return H


@dataclass(frozen=True)
class BoxShape:
    """A cuboid of full ``size`` (x, y, z) m with edges rounded by ``bevel``.

    Hardness (Shore-like): ``face`` at the centre of the side faces, ``top`` at the centre of the
    top and bottom faces (folded flaps), rising to ``edge`` within ``falloff`` of an edge and to
    ``corner`` at the corners.
    """

    size: tuple[float, float, float]
    bevel: float = 0.002
    face: float = 30.0
    top: float = 35.0
    edge: float = 80.0
    corner: float = 92.0
    falloff: float = 0.012

    @property
    def height(self) -> float:
        return self.size[2]

    def hardness(self, p: np.ndarray) -> np.ndarray:
        h = np.asarray(self.size) / 2
        q = p - np.array([0.0, 0.0, h[2]])
        u = np.clip(h - np.abs(q), 0, None)  # distance to each face plane (inside >= 0)
        order = np.argsort(u, axis=1)
        us = np.take_along_axis(u, order, axis=1)
        on_z = order[:, 0] == 2
        base = np.where(on_z, self.top, self.face)
        d_edge, d_corner = us[:, 1], np.hypot(us[:, 1], us[:, 2])
        H = np.maximum(base, base + (self.edge - base) * np.exp(-d_edge / self.falloff))
        H = np.maximum(H, base + (self.corner - base) * np.exp(-d_corner / self.falloff))
        return H


@dataclass(frozen=True)
class Appearance:
    """Colours (RGBA in [0, 1]) of the body, the label band and the cap; ``label`` is the band's
    (z_min, z_max) in item coordinates (m). Colours never encode stiffness."""

    body: tuple[float, float, float, float]
    label_rgba: tuple[float, float, float, float]
    label: tuple[float, float]
    cap: tuple[float, float, float, float] = (0.9, 0.9, 0.9, 1.0)


@dataclass(frozen=True)
class Item:
    """A catalog item.

    Attributes:
        name: unique catalog name (lower-case, used in scene files).
        category: ``"bottle"`` or ``"box"``.
        split: ``"train"`` (seen in training) or ``"unknown"`` (validation shapes).
        mass: kg.
        shape: :class:`BottleShape` or :class:`BoxShape` (dimensions and hardness).
        appearance: colours and label band.
        title: a human-readable title.
    """

    name: str
    category: Literal["bottle", "box"]
    split: Literal["train", "unknown"]
    mass: float
    shape: BottleShape | BoxShape
    appearance: Appearance
    title: str = ""
    _cache: dict = field(default_factory=dict, compare=False, repr=False, hash=False)

    # ---- geometry
    @property
    def height(self) -> float:
        """Height (m) standing upright."""
        return self.shape.height

    @property
    def extents(self) -> np.ndarray:
        """(3,) full bounding-box size (m) in item coordinates."""
        V = self.mesh().vertices
        return V.max(0) - V.min(0)

    @property
    def bounding_radius(self) -> float:
        """Radius (m) of a sphere about the item's centroid enclosing it."""
        V = self.mesh().vertices
        return float(np.linalg.norm(V - self.mass_properties()[1], axis=1).max())

    def mesh(self) -> TriMesh:
        """The closed surface mesh in item coordinates (cached)."""
        if "mesh" not in self._cache:
            lab = self.appearance.label
            if isinstance(self.shape, BottleShape):
                m = _lathe(self.shape.profile(lab), 40, self.shape.oval)
            else:
                m = _rounded_box(self.shape.size, self.shape.bevel, {2: list(lab)}, spacing=None)
            self._cache["mesh"] = m
        return self._cache["mesh"]

    def collision_mesh(self) -> TriMesh:
        """A coarser closed mesh of the whole shape (24-gon bottle sections, boxes without inner
        grid lines; vertices on the rendered surface within 0.5 mm). Physics uses the convex
        pieces of :meth:`collision_meshes` instead (a bottle's hull would fill its neck)."""
        if "cmesh" not in self._cache:
            if isinstance(self.shape, BottleShape):
                m = _lathe(self.shape.profile(None, coarse=True), 24, self.shape.oval)
            else:
                m = _rounded_box(self.shape.size, self.shape.bevel, {}, spacing=None)
            self._cache["cmesh"] = m
        return self._cache["cmesh"]

    def collision_meshes(self) -> list[TriMesh]:
        """Convex pieces for physics (each simulator takes each piece's convex hull; the item is
        their union): a box is one piece; a bottle is body + shoulder, neck and cap, so the
        fingers meet the real neck and cap instead of the hull spanning shoulder to cap."""
        if "cpieces" not in self._cache:
            sh = self.shape
            if isinstance(sh, BottleShape):
                body = [p for p in sh.profile(None, coarse=True) if p[1] <= sh.z_neck + 1e-9]
                body.append((0.0, sh.z_neck))
                ov = min(0.002, sh.shoulder_height / 4)
                neck = [
                    (0.0, sh.z_neck - ov),
                    (sh.neck_radius, sh.z_neck - ov),
                    (sh.neck_radius, sh.z_cap),
                    (0.0, sh.z_cap),
                ]
                cf = min(0.002, sh.cap_height / 4)
                cap = [
                    (0.0, sh.z_cap),
                    (sh.cap_radius, sh.z_cap),
                    (sh.cap_radius, sh.height - cf),
                    (sh.cap_radius - cf, sh.height),
                    (0.0, sh.height),
                ]
                pieces = [_lathe(prof, 24, sh.oval) for prof in (body, neck, cap)]
            else:
                pieces = [self.collision_mesh()]
            self._cache["cpieces"] = pieces
        return self._cache["cpieces"]

    def parts(self) -> list[MeshPart]:
        """Coloured rendering parts (body, label, cap) covering the mesh."""
        if "parts" in self._cache:
            return self._cache["parts"]
        m = self.mesh()
        c = m.face_centroids()
        n = m.face_normals()
        z0, z1 = self.appearance.label
        label = (c[:, 2] > z0) & (c[:, 2] < z1) & (np.abs(n[:, 2]) < 0.5)
        parts = []
        if isinstance(self.shape, BottleShape):
            cap = c[:, 2] > self.shape.z_cap - 1e-5
            label &= ~cap
            parts.append(MeshPart("cap", m.submesh(cap), self.appearance.cap))
        else:
            cap = np.zeros(len(c), bool)
        parts.append(MeshPart("label", m.submesh(label), self.appearance.label_rgba))
        parts.insert(0, MeshPart("body", m.submesh(~label & ~cap), self.appearance.body))
        parts = [p for p in parts if len(p.mesh.faces)]
        self._cache["parts"] = parts
        return parts

    def mass_properties(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass kg, centre of mass (3,) m, inertia (3, 3) kg m^2 about it) as a uniform solid."""
        if "mp" not in self._cache:
            vol, com, _ = self.mesh().mass_properties()
            _, _, inertia = self.mesh().mass_properties(density=self.mass / vol)
            self._cache["mp"] = (self.mass, com, inertia)
        return self._cache["mp"]

    @property
    def volume(self) -> float:
        """Enclosed volume (m^3)."""
        return self.mesh().mass_properties()[0]

    # ---- stiffness
    def hardness_at(self, points_local: np.ndarray) -> np.ndarray:
        """Shore-like hardness (N,) float64 in [0, 100] at item-local points (N, 3) m."""
        p = np.asarray(points_local, dtype=np.float64).reshape(-1, 3)
        return np.clip(self.shape.hardness(p), 0.0, 100.0)

    def stiffness_at(self, points_local: np.ndarray) -> np.ndarray:
        """Stiffness score (N,) float64 quantised to 0.1 .. 1.0 at item-local points (N, 3) m."""
        return hardness_to_score(self.hardness_at(points_local))

    def stiffness_range(self) -> tuple[float, float]:
        """(min, max) score over 20000 surface points (seeded) and the mesh vertices."""
        pts = np.concatenate([self.mesh().sample_surface(20000, 0), self.mesh().vertices])
        s = self.stiffness_at(pts)
        return float(s.min()), float(s.max())

    # ---- placement
    def rest_rotations(self) -> list[tuple[np.ndarray, float]]:
        """Stable resting orientations on a plane as ((3, 3) rotation, weight) pairs, before a
        random yaw; each leaves a top-down graspable width <= 0.13 m."""
        if "rest" in self._cache:
            return self._cache["rest"]
        out: list[tuple[np.ndarray, float]] = []
        if isinstance(self.shape, BottleShape):
            out.append((np.eye(3), 0.25))
            lying = rot_y(math.pi / 2)  # axis along x, local x points down
            if self.shape.oval < 0.95:
                flat = rot_x(math.pi / 2)  # axis along -y... local y down: flat side down
                out += [(flat, 0.375), (rot_x(-math.pi / 2), 0.375)]
            else:
                out += [(lying, 0.75)]
        else:
            sx, sy, sz = self.shape.size
            cands = [
                (np.eye(3), sx * sy),
                (rot_x(math.pi), sx * sy),
                (rot_x(math.pi / 2), sx * sz),
                (rot_x(-math.pi / 2), sx * sz),
                (rot_y(math.pi / 2), sy * sz),
                (rot_y(-math.pi / 2), sy * sz),
            ]
            for R, area in cands:
                ext = np.abs(R) @ np.array([sx, sy, sz])
                if min(ext[0], ext[1]) <= 0.13 and ext[2] < 0.16:
                    out.append((R, area))
        w = np.array([wt for _, wt in out])
        out = [(R, float(wt / w.sum())) for (R, _), wt in zip(out, w, strict=True)]
        self._cache["rest"] = out
        return out

    def rest_pose(
        self,
        R: np.ndarray,
        xy: tuple[float, float] = (0.0, 0.0),
        yaw: float = 0.0,
        z_surface: float = 0.0,
    ) -> np.ndarray:
        """(4, 4) pose resting with rotation ``R`` (then ``yaw`` about world z) on a horizontal
        surface at height ``z_surface``, its bounding-box centre above ``xy``."""
        Rw = rot_z(yaw) @ R
        V = self.mesh().vertices @ Rw.T
        lo, hi = V.min(0), V.max(0)
        c = (lo + hi) / 2
        return make_pose(Rw, (xy[0] - c[0], xy[1] - c[1], z_surface - lo[2]))

    @property
    def graspable_width(self) -> float:
        """Smallest horizontal extent (m) over the rest orientations (what the gripper spans)."""
        V = self.mesh().vertices
        best = np.inf
        for R, _ in self.rest_rotations():
            ext = (V @ R.T).max(0) - (V @ R.T).min(0)
            best = min(best, ext[0], ext[1])
        return float(best)

    # ---- files
    def write_meshes(self, cache_dir: str | Path | None = None) -> dict[str, Path]:
        """Write the convex collision pieces (``"collision_0"``, ``"collision_1"``, ...:
        :meth:`collision_meshes`) and the rendering parts (``"body"``, ``"label"``, ``"cap"``:
        :meth:`parts`) as OBJ files under ``cache_dir`` (default :func:`world_cache_dir`);
        returns {name: path}, collision pieces first. Files are reused when present (names carry
        a hash of the item's definition)."""
        d = world_cache_dir(cache_dir) / "items"
        tag = self.digest()
        out: dict[str, Path] = {}
        meshes = [(f"collision_{k}", m) for k, m in enumerate(self.collision_meshes())]
        meshes += [(p.name, p.mesh) for p in self.parts()]
        for part, mesh in meshes:
            path = d / f"{self.name}-{part}-{tag}.obj"
            if not path.is_file():
                write_obj(path, mesh, name=f"{self.name}_{part}")
            out[part] = path
        return out

    def digest(self) -> str:
        """Short hash of the item's definition (changes when its shape or looks change)."""
        return hashlib.sha1(repr((self.shape, self.appearance, self.mass)).encode()).hexdigest()[
            :10
        ]


def world_cache_dir(cache_dir: str | Path | None = None) -> Path:
    """Folder for generated meshes and model files: ``cache_dir``, else ``$GENTLEGRASP_CACHE``,
    else ``~/.cache/gentlegrasp``, plus ``/world``. Created on demand."""
    base = (
        Path(cache_dir)
        if cache_dir is not None
        else Path(os.environ.get("GENTLEGRASP_CACHE", Path.home() / ".cache" / "gentlegrasp"))
    )
    d = base / "world"
    d.mkdir(parents=True, exist_ok=True)
    return d


# --------------------------------------------------------------------------- the catalog
def _rgb(hexstr: str, a: float = 1.0) -> tuple[float, float, float, float]:
    h = hexstr.lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255, a)


def _bottle(name, split, mass, title, body, label_rgba, label, cap_rgb, **shape) -> Item:
    return Item(
        name,
        "bottle",
        split,
        mass,
        BottleShape(**shape),
        Appearance(_rgb(body), _rgb(label_rgba), label, _rgb(cap_rgb)),
        title,
    )


def _boxi(name, split, mass, title, body, label_rgba, label, **shape) -> Item:
    return Item(
        name,
        "box",
        split,
        mass,
        BoxShape(**shape),
        Appearance(_rgb(body), _rgb(label_rgba), label),
        title,
    )


_ITEMS: tuple[Item, ...] = (
    # ---------------- training bottles
    _bottle(
        "water_bottle",
        "train",
        0.52,
        "500 ml water bottle",
        "b9d9ec",
        "1f6fb2",
        (0.05, 0.10),
        "2a5bd7",
        radius=0.033,
        body_height=0.13,
        shoulder_height=0.045,
        neck_radius=0.0135,
        neck_height=0.015,
        cap_radius=0.015,
        cap_height=0.02,
        wall=18,
        bottom=70,
        shoulder=55,
        ribs=((0.035, 0.004, 45), (0.115, 0.004, 45)),
    ),
    _bottle(
        "soda_bottle",
        "train",
        1.2,
        "1.5 l soda bottle",
        "c8e6c9",
        "c62828",
        (0.08, 0.16),
        "b71c1c",
        radius=0.045,
        body_height=0.22,
        shoulder_height=0.06,
        neck_radius=0.0135,
        neck_height=0.02,
        cap_radius=0.015,
        cap_height=0.022,
        wall=30,
        bottom=82,
        shoulder=62,
        neck=88,
    ),
    _bottle(
        "shampoo_bottle",
        "train",
        0.35,
        "oval shampoo bottle",
        "f8bbd0",
        "6a1b9a",
        (0.03, 0.11),
        "ffffff",
        radius=0.035,
        oval=0.6,
        body_height=0.15,
        shoulder_height=0.02,
        neck_radius=0.012,
        neck_height=0.012,
        cap_radius=0.016,
        cap_height=0.03,
        wall=38,
        flat_soft=16,
        bottom=70,
        shoulder=62,
        neck=82,
        cap=92,
    ),
    _bottle(
        "detergent_bottle",
        "train",
        0.9,
        "flat-oval detergent bottle",
        "ffe082",
        "0d47a1",
        (0.04, 0.13),
        "1565c0",
        radius=0.05,
        oval=0.7,
        body_height=0.18,
        shoulder_height=0.04,
        neck_radius=0.017,
        neck_height=0.015,
        cap_radius=0.022,
        cap_height=0.035,
        wall=46,
        flat_soft=12,
        bottom=76,
        shoulder=66,
    ),
    _bottle(
        "juice_bottle",
        "train",
        1.0,
        "1 l juice bottle",
        "ffcc80",
        "2e7d32",
        (0.06, 0.12),
        "2e7d32",
        radius=0.04,
        body_height=0.17,
        shoulder_height=0.05,
        neck_radius=0.017,
        neck_height=0.02,
        cap_radius=0.019,
        cap_height=0.02,
        wall=27,
        bottom=76,
        shoulder=60,
        ribs=((0.05, 0.005, 52), (0.13, 0.005, 52)),
    ),
    _bottle(
        "milk_jug",
        "train",
        0.8,
        "HDPE milk bottle",
        "fafafa",
        "1e88e5",
        (0.05, 0.11),
        "43a047",
        radius=0.042,
        body_height=0.14,
        shoulder_height=0.035,
        neck_radius=0.018,
        neck_height=0.025,
        cap_radius=0.02,
        cap_height=0.02,
        wall=40,
        bottom=76,
        shoulder=63,
        cap=90,
    ),
    _bottle(
        "sauce_bottle",
        "train",
        0.35,
        "squeeze sauce bottle",
        "e53935",
        "fff59d",
        (0.03, 0.09),
        "fbc02d",
        radius=0.028,
        body_height=0.12,
        shoulder_height=0.03,
        neck_radius=0.012,
        neck_height=0.01,
        cap_radius=0.02,
        cap_height=0.035,
        wall=12,
        bottom=60,
        shoulder=45,
        neck=72,
        cap=90,
    ),
    _bottle(
        "sports_bottle",
        "train",
        0.6,
        "sports drink bottle",
        "80deea",
        "ff6f00",
        (0.09, 0.14),
        "ff6f00",
        radius=0.036,
        body_height=0.15,
        shoulder_height=0.035,
        neck_radius=0.016,
        neck_height=0.02,
        cap_radius=0.018,
        cap_height=0.025,
        wall=24,
        bottom=72,
        shoulder=58,
        ribs=((0.05, 0.004, 56), (0.065, 0.004, 56), (0.08, 0.004, 56)),
    ),
    # ---------------- training boxes
    _boxi(
        "tissue_box",
        "train",
        0.15,
        "tissue box",
        "90caf9",
        "ffffff",
        (0.03, 0.06),
        size=(0.235, 0.118, 0.085),
        bevel=0.003,
        face=18,
        top=24,
        edge=74,
        corner=90,
    ),
    _boxi(
        "tea_box",
        "train",
        0.10,
        "tea box",
        "a5d6a7",
        "33691e",
        (0.02, 0.045),
        size=(0.125, 0.075, 0.065),
        bevel=0.002,
        face=40,
        top=46,
        edge=80,
        corner=93,
    ),
    _boxi(
        "cracker_box",
        "train",
        0.25,
        "cracker box",
        "ef9a9a",
        "ffeb3b",
        (0.015, 0.04),
        size=(0.21, 0.115, 0.055),
        bevel=0.002,
        face=24,
        top=30,
        edge=70,
        corner=86,
    ),
    _boxi(
        "pasta_box",
        "train",
        0.50,
        "pasta box",
        "1565c0",
        "ffffff",
        (0.012, 0.033),
        size=(0.195, 0.08, 0.045),
        bevel=0.002,
        face=34,
        top=38,
        edge=76,
        corner=90,
    ),
    _boxi(
        "toothpaste_box",
        "train",
        0.12,
        "toothpaste box",
        "ffffff",
        "d32f2f",
        (0.01, 0.035),
        size=(0.19, 0.045, 0.045),
        bevel=0.0015,
        face=45,
        top=48,
        edge=82,
        corner=92,
    ),
    _boxi(
        "cookie_tin",
        "train",
        0.40,
        "cookie tin",
        "b0bec5",
        "4e342e",
        (0.02, 0.04),
        size=(0.16, 0.11, 0.06),
        bevel=0.01,
        face=74,
        top=76,
        edge=92,
        corner=97,
        falloff=0.015,
    ),
    _boxi(
        "juice_carton",
        "train",
        1.0,
        "1 l juice carton",
        "fff9c4",
        "f57f17",
        (0.06, 0.14),
        size=(0.07, 0.07, 0.19),
        bevel=0.004,
        face=28,
        top=66,
        edge=80,
        corner=92,
    ),
    # ---------------- unknown bottles (validation shapes)
    _bottle(
        "flask_bottle",
        "unknown",
        0.6,
        "Bottle 1: long-neck flask",
        "d7ccc8",
        "5d4037",
        (0.03, 0.08),
        "3e2723",
        radius=0.038,
        body_height=0.11,
        shoulder_height=0.06,
        neck_radius=0.013,
        neck_height=0.04,
        cap_radius=0.014,
        cap_height=0.018,
        wall=30,
        bottom=76,
        shoulder=62,
    ),
    _bottle(
        "lotion_bottle",
        "unknown",
        0.4,
        "Bottle 2: flat lotion bottle",
        "e1bee7",
        "00897b",
        (0.04, 0.1),
        "fafafa",
        radius=0.04,
        oval=0.5,
        body_height=0.14,
        shoulder_height=0.015,
        neck_radius=0.012,
        neck_height=0.01,
        cap_radius=0.018,
        cap_height=0.04,
        wall=32,
        flat_soft=16,
        bottom=68,
        shoulder=60,
    ),
    _bottle(
        "vitamin_bottle",
        "unknown",
        0.25,
        "Bottle 3: hard vitamin jar",
        "fff3e0",
        "bf360c",
        (0.02, 0.06),
        "ffffff",
        radius=0.03,
        body_height=0.08,
        shoulder_height=0.015,
        neck_radius=0.024,
        neck_height=0.006,
        cap_radius=0.028,
        cap_height=0.02,
        wall=70,
        bottom=86,
        shoulder=80,
        neck=90,
        falloff=0.01,
    ),
    _bottle(
        "big_water_bottle",
        "unknown",
        1.4,
        "Bottle 4: 2 l water bottle",
        "e3f2fd",
        "0277bd",
        (0.1, 0.18),
        "0277bd",
        radius=0.05,
        body_height=0.24,
        shoulder_height=0.06,
        neck_radius=0.0135,
        neck_height=0.02,
        cap_radius=0.015,
        cap_height=0.02,
        wall=20,
        bottom=78,
        shoulder=56,
        ribs=((0.04, 0.004, 44), (0.07, 0.004, 44), (0.2, 0.004, 44), (0.225, 0.004, 44)),
    ),
    # ---------------- unknown boxes
    _boxi(
        "gift_box",
        "unknown",
        0.20,
        "Box 1: gift box",
        "f48fb1",
        "fce4ec",
        (0.035, 0.05),
        size=(0.15, 0.10, 0.08),
        bevel=0.005,
        face=28,
        top=34,
        edge=80,
        corner=92,
    ),
    _boxi(
        "snack_box",
        "unknown",
        0.10,
        "Box 2: snack box",
        "ffb74d",
        "3949ab",
        (0.012, 0.03),
        size=(0.17, 0.09, 0.042),
        bevel=0.0015,
        face=22,
        top=26,
        edge=70,
        corner=88,
    ),
    _boxi(
        "soap_box",
        "unknown",
        0.13,
        "Box 3: soap box",
        "80cbc4",
        "ffffff",
        (0.012, 0.03),
        size=(0.095, 0.065, 0.042),
        bevel=0.002,
        face=52,
        top=55,
        edge=86,
        corner=95,
    ),
)

#: All items by name, training items first.
CATALOG: dict[str, Item] = {it.name: it for it in _ITEMS}


def item_names(split: str | None = None, category: str | None = None) -> list[str]:
    """Catalog names, optionally only one ``split`` ("train"/"unknown") or ``category``."""
    if split not in (None, "train", "unknown"):
        raise ValueError(f"split: expected 'train' or 'unknown', got {split!r}")
    if category not in (None, "bottle", "box"):
        raise ValueError(f"category: expected 'bottle' or 'box', got {category!r}")
    return [
        n
        for n, it in CATALOG.items()
        if (split is None or it.split == split) and (category is None or it.category == category)
    ]


def get_item(name: str) -> Item:
    """The catalog item ``name``; an unknown name raises ValueError with a did-you-mean."""
    try:
        return CATALOG[name]
    except (KeyError, TypeError):
        pass
    close = difflib.get_close_matches(str(name), list(CATALOG), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"unknown catalog item {name!r}{hint} Known items: {', '.join(CATALOG)}.")


def validate_item_names(names: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Check every name against the catalog (ValueError with did-you-mean); returns a tuple."""
    return tuple(get_item(n).name for n in names)


@functools.lru_cache(maxsize=1)
def _catalog_digest() -> str:
    return hashlib.sha1("".join(it.digest() for it in _ITEMS).encode()).hexdigest()[:10]
