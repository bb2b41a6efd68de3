"""Triangle meshes shared by the catalog and mesh items: :class:`TriMesh`, :class:`MeshPart`,
OBJ writing and the world cache folder (no other world module is imported here)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["MeshPart", "TriMesh", "world_cache_dir", "write_obj"]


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
