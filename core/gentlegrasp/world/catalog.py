"""The object catalog: bottles, boxes and mesh items with inhomogeneous stiffness.

Items are data: catalog files (YAML, format ``gentlegrasp.items/1``, schema in
:mod:`gentlegrasp.world._catalog_schema`, guide in docs/catalog.md). The 22 shipped items are
``world/items/train.yaml`` and ``unknown.yaml``; more come from ``$GENTLEGRASP_ITEMS``, the user
folder (:func:`user_items_dir`) and plugins (``register_items``, family ``item_sets``), loaded on
the first lookup that needs them (:func:`reload_items`).

A procedural item is defined by a few dimensions (metres), a mass (kg), an appearance and a
hardness field; a mesh item by a mesh file and hardness regions (:mod:`gentlegrasp.world.mesh`).
From these come its triangle mesh (:meth:`Item.mesh`, OBJ files via :meth:`Item.write_meshes`),
its mass properties and its stiffness field :meth:`Item.stiffness_at` in item-local coordinates.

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
import hashlib
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import ConfigError
from ._catalog_schema import ItemEntry, validate_catalog_data
from .mesh import MeshShape, file_sha256
from .surface import MeshPart, TriMesh, world_cache_dir, write_obj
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
    "MeshShape",
    "TriMesh",
    "builtin_item_files",
    "check_item_name",
    "get_item",
    "hardness_to_score",
    "item_changes",
    "item_from_entry",
    "item_hashes",
    "item_names",
    "item_refusal",
    "item_sources",
    "k_of_score",
    "load_item_file",
    "quantize_score",
    "reload_items",
    "score_of_k",
    "user_items_dir",
    "validate_item_names",
    "world_cache_dir",
    "write_obj",
]

STIFFNESS_TONES = 10
#: widest a resting item may be across (m) to count as graspable
GRASPABLE_WIDTH = 0.13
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


def _axis_rotations(sx: float, sy: float, sz: float) -> list[tuple[np.ndarray, float]]:
    """The six rotations that rest a (sx, sy, sz) bounding box on one of its faces, each with
    the footprint area (m^2) of that face."""
    return [
        (np.eye(3), sx * sy),
        (rot_x(math.pi), sx * sy),
        (rot_x(math.pi / 2), sx * sz),
        (rot_x(-math.pi / 2), sx * sz),
        (rot_y(math.pi / 2), sy * sz),
        (rot_y(-math.pi / 2), sy * sz),
    ]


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
        # the three distances sorted per point (a stable argsort of each row, without sorting):
        # the nearest face is z's only where z is strictly nearer than x and y (a tie goes to
        # the lower axis), then the middle and the largest distance
        ux, uy, uz = u[:, 0], u[:, 1], u[:, 2]
        on_z = (uz < ux) & (uz < uy)
        lo, hi = np.minimum(ux, uy), np.maximum(ux, uy)
        mid = np.maximum(lo, np.minimum(hi, uz))
        top = np.maximum(hi, uz)
        base = np.where(on_z, self.top, self.face)
        d_edge, d_corner = mid, np.hypot(mid, top)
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
    category: Literal["bottle", "box", "other"]
    split: Literal["train", "unknown"]
    mass: float
    shape: BottleShape | BoxShape | MeshShape
    appearance: Appearance
    title: str = ""
    _cache: dict = field(default_factory=dict, compare=False, repr=False, hash=False)
    #: where the item is defined (a catalog file, a plugin); not part of its digest
    source: str = field(default="", compare=False, repr=False)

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
            if isinstance(self.shape, MeshShape):
                m = self.shape.surface()
            elif isinstance(self.shape, BottleShape):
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
            if isinstance(self.shape, MeshShape):
                m = self.shape.surface()
            elif isinstance(self.shape, BottleShape):
                m = _lathe(self.shape.profile(None, coarse=True), 24, self.shape.oval)
            else:
                m = _rounded_box(self.shape.size, self.shape.bevel, {}, spacing=None)
            self._cache["cmesh"] = m
        return self._cache["cmesh"]

    def collision_meshes(self) -> list[TriMesh]:
        """Convex pieces for physics (each simulator takes each piece's convex hull; the item is
        their union): a box is one piece; a bottle is body + shoulder, neck and cap, so the
        fingers meet the real neck and cap instead of the hull spanning shoulder to cap. A mesh
        item has its hull or its convex decomposition (:meth:`MeshShape.collision_pieces`)."""
        if "cpieces" not in self._cache:
            sh = self.shape
            if isinstance(sh, MeshShape):
                pieces = sh.collision_pieces()
            elif isinstance(sh, BottleShape):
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
        if isinstance(self.shape, MeshShape):
            self._cache["parts"] = self.shape.parts(self.appearance.body)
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
        """(mass kg, centre of mass (3,) m, inertia (3, 3) kg m^2 about it) as a uniform solid.

        A mesh item's inertia keeps only its diagonal (the products of inertia are dropped):
        PyBullet turns a link's inertial frame to the principal axes of a full tensor, which the
        backends' item poses do not follow, so an asymmetric item (an L-shaped block) would be
        drawn rotated there. The shipped bottles and boxes are symmetric (diagonal already).
        """
        if "mp" not in self._cache:
            vol, com, _ = self.mesh().mass_properties()
            _, _, inertia = self.mesh().mass_properties(density=self.mass / vol)
            if isinstance(self.shape, MeshShape):
                inertia = np.diag(np.diag(inertia))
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

    def check(self) -> Item:
        """Build everything the backends need (meshes, collision pieces, parts, mass, rest
        poses, stiffness) and check it is usable: closed mesh, positive volume, a density of a
        real object (20-3000 kg/m^3), a graspable resting side. Returns the item.

        Raises:
            ConfigError: naming the item's source and the problem.
        """
        where = f"{self.source or 'item'}: {self.name!r}"
        vol = self.volume
        if not vol > 0:
            raise ConfigError(f"{where}: the mesh encloses no volume ({vol:.3g} m^3)")
        rho = self.mass / vol
        if not 20 <= rho <= 3000:
            raise ConfigError(
                f"{where}: mass {self.mass:.4g} kg in {vol * 1e6:.4g} cm^3 is a density of "
                f"{rho:.4g} kg/m^3; expected 20-3000 (check mass / density and units)"
            )
        self.collision_meshes()
        self.parts()
        self.rest_rotations()
        self.stiffness_at(self.mesh().vertices[:1])
        return self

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
        elif isinstance(self.shape, MeshShape):
            # the six axis-aligned faces of the bounding box, by footprint; graspable ones only
            sx, sy, sz = self.extents
            for R, area in _axis_rotations(sx, sy, sz):
                ext = np.abs(R) @ np.array([sx, sy, sz])
                if min(ext[0], ext[1]) <= GRASPABLE_WIDTH:
                    out.append((R, area))
            if not out:
                raise ConfigError(
                    f"{self.source or self.name}: item {self.name!r}: no resting side is narrower "
                    f"than {GRASPABLE_WIDTH} m (size {sx:.3f} x {sy:.3f} x {sz:.3f} m); the "
                    "gripper opens 0.14 m"
                )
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

    def content_hash(self) -> str:
        """sha256 (hex, first 16) of what the catalog loader resolved for the item: category,
        mass, shape (a mesh item's regions, units, scale, ... and the bytes of its mesh,
        collision and paint files, through :attr:`MeshShape.sha`) and looks, but not where its
        files lie, so a moved catalog folder keeps it. Recorded per drawn item by ``evaluate``
        and ``generate`` so that a resume after ``items add --force`` is refused (review 42
        D4); unlike :meth:`digest`, which names cache files, it leaves the paths out."""
        shape = self.shape
        if isinstance(shape, MeshShape):
            shape = replace(
                shape,
                file="",
                collision=None if shape.collision is None else ("",) * len(shape.collision),
                paint=None if shape.paint is None else "",
            )
        text = repr((self.category, self.mass, shape, self.appearance))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- the catalog
def _rgb(hexstr: str, a: float = 1.0) -> tuple[float, float, float, float]:
    h = hexstr.lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255, a)


#: environment variable: extra catalog files or folders (os.pathsep-separated)
ITEMS_ENV = "GENTLEGRASP_ITEMS"

_ITEMS_DIR = Path(__file__).resolve().parent / "items"


def builtin_item_files() -> list[Path]:
    """The shipped catalog files (package data), in load order."""
    return [_ITEMS_DIR / "train.yaml", _ITEMS_DIR / "unknown.yaml"]


def user_items_dir() -> Path:
    """Where ``gentlegrasp items add`` puts items by default and where they are found:
    ``$XDG_DATA_HOME/gentlegrasp/items`` (default ``~/.local/share/gentlegrasp/items``)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "gentlegrasp" / "items"


def _read_yaml(path: Path) -> object:
    """A catalog file's data, read through the bounded loader of pipeline configs (size,
    nesting, alias expansion and duplicate-key checks; one-line errors naming the file)."""
    from .._yaml import load_yaml_file

    return load_yaml_file(path, what="catalog file")


def _mesh_shape(entry: ItemEntry, hard: object, base_dir: Path, where: str) -> MeshShape:
    g = entry.geometry

    def rel(p: str, key: str) -> Path:
        q = Path(p)
        q = q if q.is_absolute() else base_dir / q
        if not q.is_file():
            raise ConfigError(f"{where}.{key}: file not found: {p!r} (looked for {q})")
        return q.resolve()

    mesh_file = rel(g.file, "geometry.file")
    coll = (
        tuple(str(rel(c, f"geometry.collision[{k}]")) for k, c in enumerate(g.collision))
        if g.collision is not None
        else None
    )
    paint = rel(hard.vertex_map, "hardness.vertex_map") if hard.vertex_map else None
    sha = hashlib.sha256()
    for f in (mesh_file, *(coll or ()), *((paint,) if paint else ())):
        sha.update(file_sha256(f).encode())
    regions = []
    for r in hard.regions:
        if r.band is not None:
            regions.append(("band", tuple(r.band), float(r.max_angle), float(r.hardness)))
        elif r.facing is not None:
            regions.append(("facing", tuple(r.facing), float(r.max_angle), float(r.hardness)))
        elif r.group is not None:
            regions.append(("group", r.group, float(r.max_angle), float(r.hardness)))
        else:
            regions.append(("all", True, float(r.max_angle), float(r.hardness)))
    return MeshShape(
        file=str(mesh_file),
        sha=sha.hexdigest()[:16],
        units=g.units,
        scale=float(g.scale),
        up=g.up,
        collision=coll,
        decomposition=g.decomposition,
        coacd_threshold=float(g.coacd_threshold),
        default=float(hard.default),
        regions=tuple(regions),
        paint=str(paint) if paint else None,
        group_rgba=tuple((k, _rgb(v)) for k, v in entry.appearance.groups.items()),
        name=entry.name,
    )


def _build(entry: ItemEntry, hard: object, base_dir: Path, source: str, where: str) -> Item:
    g = entry.geometry
    ap = entry.appearance
    if g.type == "mesh":
        shape: BottleShape | BoxShape | MeshShape = _mesh_shape(entry, hard, base_dir, where)
        appearance = Appearance(_rgb(ap.body), _rgb(ap.body), (0.0, 0.0))
    else:
        geo = g.model_dump(exclude_unset=True, exclude={"type"})
        hd = hard.model_dump(exclude_unset=True)
        if "ribs" in hd:
            hd["ribs"] = tuple((r["z"], r["half_width"], r["hardness"]) for r in hd["ribs"])
        if "size" in geo:
            geo["size"] = tuple(geo["size"])
        shape = (BottleShape if g.type == "bottle" else BoxShape)(**geo, **hd)
        label = tuple(ap.label_band)
        if g.type == "bottle":
            appearance = Appearance(_rgb(ap.body), _rgb(ap.label), label, _rgb(ap.cap))
        else:
            appearance = Appearance(_rgb(ap.body), _rgb(ap.label), label)
    mass = entry.mass
    if mass is None:  # density (mesh items only, schema-checked): mass of the uniform solid
        assert isinstance(shape, MeshShape)
        mass = float(entry.density) * shape.surface().mass_properties()[0]
    return Item(
        entry.name, entry.category, entry.split, mass, shape, appearance, entry.title, source=source
    )


def item_from_entry(data: dict, *, base_dir: str | Path, source: str) -> Item:
    """One :class:`Item` from a catalog entry mapping (file paths relative to ``base_dir``)."""
    [(entry, hard)] = validate_catalog_data(
        {"format": "gentlegrasp.items/1", "items": [data]}, source=source
    )
    return _build(entry, hard, Path(base_dir), source, f"{source}: items[0] ({entry.name})")


def load_item_file(path: str | Path, *, source: str | None = None) -> list[Item]:
    """The items of one catalog file (format ``gentlegrasp.items/1``, docs/catalog.md).

    Raises:
        ConfigError: the file, key path and value of every problem.
    """
    p = Path(path)
    entries = validate_catalog_data(_read_yaml(p), source=str(p))
    out, seen = [], {}
    for i, (entry, hard) in enumerate(entries):
        where = f"{p}: items[{i}] ({entry.name})"
        if entry.name in seen:
            raise ConfigError(f"{where}.name: {entry.name!r} is already items[{seen[entry.name]}]")
        seen[entry.name] = i
        out.append(_build(entry, hard, p.parent, source or str(p), where))
    return out


def _load_builtin() -> dict[str, Item]:
    out: dict[str, Item] = {}
    for f in builtin_item_files():
        for it in load_item_file(f, source=f"gentlegrasp:{f.name}"):
            out[it.name] = it
    return out


#: All items by name: the shipped ones (training first), then those of $GENTLEGRASP_ITEMS, the
#: user folder and plugins (added on first lookup, see :func:`reload_items`).
CATALOG: dict[str, Item] = _load_builtin()
_BUILTIN: tuple[str, ...] = tuple(CATALOG)
_EXTRAS = {"loaded": False, "loading": False}


def _extra_files() -> list[tuple[Path, str]]:
    files: list[tuple[Path, str]] = []
    for raw in filter(None, os.environ.get(ITEMS_ENV, "").split(os.pathsep)):
        p = Path(raw).expanduser()
        if p.is_dir():
            files += [(f, f"${ITEMS_ENV}: {f}") for f in _yaml_in(p)]
        elif p.is_file():
            files.append((p, f"${ITEMS_ENV}: {p}"))
        else:
            raise ConfigError(f"${ITEMS_ENV}: {raw!r} is neither a catalog file nor a folder")
    d = user_items_dir()
    if d.is_dir():
        files += [(f, f"user: {f}") for f in _yaml_in(d)]
    return files


def _yaml_in(d: Path) -> list[Path]:
    """``*.yaml`` in ``d`` and ``*/item.yaml`` one level down (as written by ``items add``)."""
    return sorted(d.glob("*.yaml")) + sorted(d.glob("*/item.yaml"))


def _plugin_items(registry: object | None) -> list[Item]:
    """Items of every registered item set (``register_items`` hook)."""
    if registry is None:
        from ..plugins import get_registry

        registry = get_registry()
    try:
        regs = registry.registrations("item_sets")
    except (ValueError, KeyError):  # a registry without the family
        return []
    out: list[Item] = []
    for reg in regs:
        where = f"plugin {reg.plugin}: item set {reg.name!r}"
        try:
            got = reg.build()
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - a plugin bug is reported as such
            raise ConfigError(f"{where}: failed ({type(exc).__name__}: {exc})") from None
        for obj in got if isinstance(got, (list, tuple)) else [got]:
            if isinstance(obj, Item):
                out.append(obj if obj.source else _with_source(obj, f"{where}"))
            elif isinstance(obj, (str, Path)):
                out += load_item_file(obj, source=f"{where}: {obj}")
            else:
                raise ConfigError(
                    f"{where}: expected catalog file paths or Item objects, got {type(obj).__name__}"
                )
    return out


def _with_source(it: Item, source: str) -> Item:
    object.__setattr__(it, "source", source)
    return it


def reload_items(*, registry: object | None = None, plugins: bool = True) -> dict[str, Item]:
    """(Re)load the items beyond the shipped ones: ``$GENTLEGRASP_ITEMS`` files / folders, the
    user folder (:func:`user_items_dir`) and, with ``plugins``, the item sets of ``registry``
    (default: the process-wide plugin registry). Returns :data:`CATALOG`.

    Raises:
        ConfigError: a bad file (file, key, value) or a name defined twice (both sources).
    """
    builtin = {n: CATALOG[n] for n in _BUILTIN}
    _EXTRAS["loading"] = True
    try:
        extra: list[Item] = []
        for f, src in _extra_files():
            extra += load_item_file(f, source=src)
        if plugins:
            extra += _plugin_items(registry)
        new = dict(builtin)
        for it in extra:
            if it.name in new:
                raise ConfigError(
                    f"{it.source}: item {it.name!r} is already defined by {new[it.name].source}"
                )
            new[it.name] = it
    finally:
        _EXTRAS["loading"] = False
    CATALOG.clear()
    CATALOG.update(new)
    _EXTRAS["loaded"] = True
    return CATALOG


def _ensure_extras() -> None:
    if not _EXTRAS["loaded"] and not _EXTRAS["loading"]:
        reload_items()


def item_sources() -> dict[str, str]:
    """{name: where it is defined} for every item (shipped, files, user folder, plugins)."""
    _ensure_extras()
    return {n: it.source for n, it in CATALOG.items()}


def item_names(split: str | None = None, category: str | None = None) -> list[str]:
    """Catalog names, optionally only one ``split`` ("train"/"unknown") or ``category``
    ("bottle"/"box"/"other"); shipped items first, then files, user folder and plugins."""
    if split not in (None, "train", "unknown"):
        raise ValueError(f"split: expected 'train' or 'unknown', got {split!r}")
    if category not in (None, "bottle", "box", "other"):
        raise ValueError(f"category: expected 'bottle', 'box' or 'other', got {category!r}")
    _ensure_extras()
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
    if not _EXTRAS["loaded"] and not _EXTRAS["loading"]:
        _ensure_extras()
        if isinstance(name, str) and name in CATALOG:
            return CATALOG[name]
    close = difflib.get_close_matches(str(name), list(CATALOG), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else "."
    raise ValueError(
        f"unknown catalog item {name!r}{hint} Known items: {', '.join(CATALOG)}. "
        "(`gentlegrasp items` lists them with their source.)"
    )


def check_item_name(name: str, entry: str = "") -> None:
    """ValueError unless ``name`` is a catalog item (shipped, item files, the user folder and
    plugins' item sets), with a did-you-mean and the known names (``entry`` goes after the
    name, e.g. ``" (entry 3)"``)."""
    from ..validation import short_repr

    known = item_names()
    if name not in known:
        close = difflib.get_close_matches(name[:100], known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else "."
        raise ValueError(
            f"unknown catalog item {short_repr(name)}{entry}{hint} "
            f"Known items: {', '.join(known)}. (`gentlegrasp items` lists them.)"
        )


def validate_item_names(names: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Check every name against the catalog (ValueError with did-you-mean); returns a tuple."""
    return tuple(get_item(n).name for n in names)


def _catalog_digest() -> str:
    return hashlib.sha1("".join(it.digest() for it in CATALOG.values()).encode()).hexdigest()[:10]


def item_hashes(names: Iterable[str]) -> dict[str, str]:
    """``{name: Item.content_hash()}`` of the items ``names`` (each once, in order)."""
    return {n: get_item(n).content_hash() for n in dict.fromkeys(names)}


def _item_diff(
    have: dict, want: dict[str, str]
) -> tuple[list[str], list[str], list[str], list[str]]:
    """The items whose hash changed, split into not shipped and shipped ones, the items gone
    from ``want`` and those new in it, each in order."""
    changed = [n for n in want if n in have and have[n] != want[n]]
    shipped = [n for n in changed if get_item(n).source.startswith("gentlegrasp:")]
    files = [n for n in changed if n not in shipped]
    return files, shipped, [n for n in have if n not in want], [n for n in want if n not in have]


def item_changes(have: object, want: dict[str, str], *, pool: str) -> str | None:
    """What differs between the item hashes a folder records (``have``) and today's
    (``want``, :func:`item_hashes`), in words; None if nothing. ``pool`` names where the
    items come from in the message (``"--split unknown"``, ``"--item"``)."""
    if not isinstance(have, dict):
        import json

        return (
            "its record of the items drawn (item_hashes) is not a mapping of names to hashes "
            f"({json.dumps(have)[:80]})"
        )
    files, shipped, gone, new = _item_diff(have, want)
    parts = []
    if files:
        s = "s" if len(files) > 1 else ""
        parts.append(
            f"the definition of item{s} {', '.join(files)} changed since its scenes were "
            "made (item.yaml, mesh or another of its files: `items add --force`?)"
        )
    if shipped:
        s = "s" if len(shipped) > 1 else ""
        parts.append(
            f"the shipped item{s} {', '.join(shipped)} changed since its scenes were made "
            "(another gentlegrasp version?)"
        )
    if gone:
        parts.append(f"{', '.join(gone)} no longer drawn from {pool} (removed or moved?)")
    if new:
        parts.append(f"{', '.join(new)} now drawn from {pool} too (added?)")
    return "; ".join(parts)[:1000] or None


def item_refusal(have: object, want: dict[str, str], *, pool: str, into: str) -> str | None:
    """The refusal of a resume whose items changed (after the folder's name): what differs
    (:func:`item_changes`), what a resume would mix in one ``into`` ("summary", "dataset",
    ...) and the way out built from the parts (review 43 D4): a changed item of the user
    folder, an item file or a plugin is restored (its source is named), a changed shipped item
    is finished with the gentlegrasp that began the folder, an added item is removed, a gone
    one restored; or another --out. None if nothing differs."""
    change = item_changes(have, want, pool=pool)
    if change is None:
        return None
    if not isinstance(have, dict):
        return f"{change}: cannot check what a resume would mix in one {into}; use another --out"
    files, shipped, gone, new = _item_diff(have, want)
    ways = [f"restore {n} as it was ({get_item(n).source})" for n in files]
    if shipped:
        s = "s" if len(shipped) > 1 else ""
        ways.append(f"use the gentlegrasp that began it (shipped item{s} {', '.join(shipped)})")
    if new:
        where = " from the catalog, or give it another split" if pool.startswith("--split") else ""
        ways.append(f"remove {', '.join(new)}{where}")
    if gone:
        ways.append(f"restore {', '.join(gone)}")
    mix = "two items of one name" if files or shipped else "scenes drawn from two sets of items"
    text = f"{change}; a resume would mix {mix} in one {into}. To finish it, "
    return (text + " and ".join(ways))[:1500] + ", or use another --out"
