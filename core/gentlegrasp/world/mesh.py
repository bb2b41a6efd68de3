"""Mesh items: an item whose shape is a triangle mesh file (OBJ / STL / PLY / GLB / GLTF).

:class:`MeshShape` is what a catalog entry with ``geometry: {type: mesh, ...}`` becomes; the
:class:`~gentlegrasp.world.catalog.Item` built from it offers the same interface as the procedural
bottles and boxes (``mesh()``, ``collision_meshes()``, ``parts()``, ``stiffness_at()``), so both
physics backends load it unchanged (URDF / MJCF with OBJ meshes).

Loading (once per process, on first use) with trimesh:

1. read every mesh of the file (scene transforms applied; GLB / GLTF mesh or node names and OBJ
   objects are the *groups*), merge coincident vertices;
2. check it is closed (watertight, consistently wound; inward winding is flipped);
3. scale to metres (``units`` x ``scale``), turn ``up`` to +z, put the centre of the bounding
   box's bottom face at the origin; check the size is that of a graspable item (5 mm - 0.5 m per
   axis; otherwise the error suggests the likely unit);
4. hardness per vertex of a copy subdivided to edges <= 5 mm: ``default``, then each region in
   order, then the painted points; ``stiffness_at(p)`` is the score of the nearest such vertex;
5. convex collision pieces: the given files, the convex hull (when it adds under 3 % volume) or
   a CoACD decomposition (cached under the world cache folder).

:func:`gentlegrasp.world.mesh_import.add_mesh_item` (``gentlegrasp items add``) runs all checks
at once and writes a catalog folder with the mesh, its precomputed collision pieces and
``item.yaml``.
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..io import check_input_file
from .surface import MeshPart, TriMesh, world_cache_dir

__all__ = [
    "MESH_SUFFIXES",
    "SUBDIVIDE_EDGE",
    "UNITS",
    "MeshShape",
    "file_sha256",
]

#: metres per file unit
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
#: longest edge (m) of the mesh copy on which hardness is sampled
SUBDIVIDE_EDGE = 0.005
#: allowed extent per axis (m) of an item after scaling
SIZE_RANGE = (0.005, 0.5)
#: the convex hull is used for collision when it adds less than this fraction of volume
HULL_SLACK = 0.03


def file_sha256(path: str | Path) -> str:
    """sha256 (hex, first 16) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _need(module: str) -> Any:
    """Import one of the [mesh] extra's modules, or a one-line error saying how to get it.

    A Ctrl-C during the first import is held back until the import has finished, then
    delivered: trimesh wraps its optional imports in ``except BaseException`` and keeps an
    ``ExceptionWrapper`` in place of the module, so an interrupt there was swallowed (``items
    add`` went on and wrote the item) or surfaced later as ``TypeError: unsupported operand
    type(s) for |: 'ExceptionWrapper' and 'NoneType'``."""
    import importlib
    import signal
    import sys
    import threading

    if module in sys.modules:
        return sys.modules[module]
    held: list[int] = []
    swapped, old = False, None
    before = set(sys.modules)
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
        swapped = True
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigError(
            f"mesh items need {module.split('.')[0]} (the [mesh] extra): "
            "pip install 'gentlegrasp[mesh]'"
        ) from None
    finally:
        if swapped:
            signal.signal(signal.SIGINT, old if old is not None else signal.SIG_DFL)
            if held:  # forget the package's modules the swallowed interrupt left half-made
                top = module.split(".")[0]
                for name in set(sys.modules) - before:
                    if name == top or name.startswith(top + "."):
                        del sys.modules[name]
                signal.raise_signal(signal.SIGINT)  # to the restored handler: KeyboardInterrupt


def _up_rotation(up: str) -> np.ndarray:
    """(3, 3) rotation taking the file's ``up`` axis to +z."""
    R = {
        "z": np.eye(3),
        "-z": np.diag([1.0, -1.0, -1.0]),
        "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
        "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
        "x": np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]]),
        "-x": np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]),
    }
    return R[up]


@dataclass(frozen=True)
class MeshShape:
    """A mesh item's definition (everything that decides its meshes and hardness).

    Attributes:
        file: absolute path of the mesh file.
        sha: hash of the file (and of the collision / paint files), so that the item digest
            changes when a file does.
        units: the file's unit (``"m"``, ``"cm"``, ``"mm"``, ``"in"``).
        scale: an extra factor on top of the unit (metres = file value x units x scale).
        up: the file's up axis (``"z"``, ``"y"``, ...).
        collision: absolute paths of convex pieces in the item frame (m), or None.
        decomposition: ``"auto"``, ``"hull"`` or ``"coacd"``.
        coacd_threshold: CoACD concavity threshold.
        default: Shore-like reading where no region applies.
        regions: (kind, value, max_angle_deg, hardness) with kind ``band`` / ``facing`` /
            ``group`` / ``all``, applied in order.
        paint: absolute path of a painted map (rows ``x y z hardness`` in file coordinates).
        group_rgba: (group, RGBA) colours of named groups.
        name: item name (for messages and cache files).
    """

    file: str
    sha: str
    units: str
    scale: float
    up: str
    collision: tuple[str, ...] | None
    decomposition: str
    coacd_threshold: float
    default: float
    regions: tuple[tuple[str, Any, float, float], ...]
    paint: str | None
    group_rgba: tuple[tuple[str, tuple[float, float, float, float]], ...]
    name: str

    # ------------------------------------------------------------------ loaded data
    @property
    def _data(self) -> _Loaded:
        return _load(self)

    @property
    def height(self) -> float:
        return float(self._data.surface.vertices[:, 2].max())

    def surface(self) -> TriMesh:
        """The closed surface in item coordinates (m)."""
        return self._data.surface

    def groups(self) -> list[str]:
        return list(self._data.group_names)

    def hardness(self, p: np.ndarray) -> np.ndarray:
        """Shore-like reading (N,) at item-local points (N, 3) m: that of the nearest vertex of
        the subdivided surface."""
        d = self._data
        _, idx = d.tree.query(np.asarray(p, dtype=np.float64).reshape(-1, 3))
        return d.vertex_hardness[idx]

    def parts(self, body_rgba: tuple[float, float, float, float]) -> list[MeshPart]:
        """``body`` plus one part per coloured group (``group_<name>``)."""
        d = self._data
        m = d.surface
        taken = np.zeros(len(m.faces), bool)
        parts = []
        for g, rgba in self.group_rgba:
            gi = d.group_names.index(g)
            sel = (d.face_group == gi) & ~taken
            taken |= sel
            if sel.any():
                parts.append(MeshPart(f"group_{_slug(g)}", m.submesh(sel), rgba))
        if (~taken).any():
            parts.insert(0, MeshPart("body", m.submesh(~taken), body_rgba))
        return parts

    def collision_pieces(self) -> list[TriMesh]:
        """Convex pieces (item frame, m) whose union is the item for physics."""
        return _collision(self)


@dataclass(frozen=True, eq=False)
class _Loaded:
    surface: TriMesh
    face_group: np.ndarray  # (F,) index into group_names
    group_names: tuple[str, ...]
    vertex_hardness: np.ndarray  # (Vs,) over the subdivided vertices
    tree: Any  # scipy cKDTree over the subdivided vertices


def _slug(s: str) -> str:
    return re.sub(r"[^a-z0-9_]+", "_", s.lower()).strip("_") or "group"


def _read_mesh_file(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """(vertices (V, 3), faces (F, 3), face group (F,), group names) in file units, merged."""
    trimesh = _need("trimesh")

    check_input_file(path, what="mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ConfigError(
            f"{path}: unsupported mesh format {path.suffix!r}; expected {', '.join(MESH_SUFFIXES)}"
        )
    if path.suffix.lower() == ".obj":
        # our own reader: trimesh merges OBJ objects, and the objects are the groups
        V, F, G, names = _read_obj(path)
    else:
        try:
            scene = trimesh.load(str(path), force="scene")
            meshes = [g for g in scene.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
        except Exception as exc:  # noqa: BLE001 - any parser error is the file's problem
            raise ConfigError(
                f"{path}: cannot read the mesh ({type(exc).__name__}: {exc})"
            ) from None
        meshes = [m for m in meshes if len(m.faces)]
        if not meshes:
            raise ConfigError(f"{path}: the file has no triangles")
        name_list: list[str] = []
        Vs, Fs, Gs = [], [], []
        off = 0
        for k, m in enumerate(meshes):
            n = str(m.metadata.get("name") or f"part{k}")
            if n in name_list:
                n = f"{n}_{k}"
            name_list.append(n)
            Vs.append(np.asarray(m.vertices, dtype=np.float64))
            Fs.append(np.asarray(m.faces, dtype=np.int64) + off)
            Gs.append(np.full(len(m.faces), k, dtype=np.int64))
            off += len(m.vertices)
        V, F, G = np.concatenate(Vs), np.concatenate(Fs), np.concatenate(Gs)
        names = tuple(name_list)
    _check_coordinates(path, V)
    # merge coincident vertices (groups share their boundary) -- exact up to 1e-9 file units
    key = np.round(V, 9)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    F = inv.reshape(-1)[F]
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    return uniq, F[keep], G[keep], tuple(names)


#: The largest vertex coordinate (file units) a mesh may have: far beyond any graspable item
#: (a km in mm) and far below the float64 range, where rounding the vertices to merge them
#: overflowed (``1e308``: numpy RuntimeWarnings, then a wrong "not consistently wound" error,
#: review 23 D10).
MAX_COORDINATE = 1e9


def _check_coordinates(path: Path, V: np.ndarray) -> None:
    """Every vertex coordinate finite and within :data:`MAX_COORDINATE` file units, else a
    one-line error naming the first bad vertex (1-based, as OBJ counts them)."""
    bad = ~(np.abs(V) <= MAX_COORDINATE).all(axis=1)  # NaN compares False
    if bad.any():
        i = int(np.argmax(bad))
        shown = ", ".join(f"{float(x):g}" for x in V[i])
        raise ConfigError(
            f"{path}: vertex {i + 1} ({shown}) is not allowed; expected finite coordinates "
            f"within +-{MAX_COORDINATE:g} file units"
        )


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """Vertices, triangles (polygons fanned), face group and group names of a Wavefront OBJ;
    ``o`` and ``g`` lines start groups (faces before any are group ``mesh``)."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    groups: list[int] = []
    names: list[str] = []
    current = -1
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the mesh ({exc})") from None
    for lineno, line in enumerate(lines, 1):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        try:
            if tok[0] == "v":
                verts.append([float(t) for t in tok[1:4]])
            elif tok[0] in ("o", "g"):
                name = " ".join(tok[1:]) or f"part{len(names)}"
                if name not in names:
                    names.append(name)
                current = names.index(name)
            elif tok[0] == "f":
                idx = [int(t.split("/")[0]) for t in tok[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                if len(idx) < 3 or min(idx) < 0 or max(idx) >= len(verts):
                    raise ValueError("face index out of range")
                if current < 0:
                    names.append("mesh")
                    current = len(names) - 1
                for k in range(1, len(idx) - 1):
                    faces.append([idx[0], idx[k], idx[k + 1]])
                    groups.append(current)
        except (ValueError, IndexError) as exc:
            raise ConfigError(
                f"{path}: line {lineno}: cannot read {line.strip()!r} ({exc})"
            ) from None
    if not faces:
        raise ConfigError(f"{path}: the file has no triangles")
    used = sorted(set(groups))
    remap = {g: k for k, g in enumerate(used)}
    return (
        np.asarray(verts, dtype=np.float64),
        np.asarray(faces, dtype=np.int64),
        np.asarray([remap[g] for g in groups], dtype=np.int64),
        tuple(names[g] for g in used),
    )


def _check_closed(path: Path, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Faces of a closed, consistently wound, outward mesh (flipped if inward); else an error."""
    trimesh = _need("trimesh")

    tm = trimesh.Trimesh(V, F, process=False)
    if not tm.is_watertight:
        edges = np.sort(tm.edges, axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        open_edges = int((counts == 1).sum())
        raise ConfigError(
            f"{path}: the mesh is not watertight ({open_edges} open edges, "
            f"{int((counts > 2).sum())} edges shared by more than two faces); close the holes "
            "(e.g. Blender: Select All by Trait > Non Manifold, then Fill) so that volume, mass "
            "and inertia are defined"
        )
    if not tm.is_winding_consistent:
        raise ConfigError(
            f"{path}: the faces are not consistently wound (some normals point inwards); "
            "recalculate the normals (Blender: Mesh > Normals > Recalculate Outside)"
        )
    if tm.volume < 0:
        F = F[:, ::-1].copy()
    return F


def _place(path: Path, V: np.ndarray, units: str, scale: float, up: str) -> np.ndarray:
    """Scale to metres, turn up to +z, bottom-centre at the origin; check the size."""
    P = (V * (UNITS[units] * scale)) @ _up_rotation(up).T
    lo, hi = P.min(0), P.max(0)
    ext = hi - lo
    lo_ok, hi_ok = SIZE_RANGE
    if ext.max() > hi_ok or ext.min() < lo_ok:
        raw = ext / (UNITS[units] * scale)  # sorted extents in file units
        guess = [
            u
            for u, f in UNITS.items()
            if u != units and lo_ok <= (raw * f * scale).min() and (raw * f * scale).max() <= hi_ok
        ]
        hint = f"; the file is probably in {guess[0]}: set units: {guess[0]}" if guess else ""
        raise ConfigError(
            f"{path}: size {ext[0]:.4g} x {ext[1]:.4g} x {ext[2]:.4g} m with units "
            f"{units!r} is not a graspable item (each side {lo_ok}-{hi_ok} m){hint}"
        )
    c = (lo + hi) / 2
    return P - np.array([c[0], c[1], lo[2]])


@functools.lru_cache(maxsize=64)
def _load(shape: MeshShape) -> _Loaded:
    trimesh = _need("trimesh")
    cKDTree = _need("scipy.spatial").cKDTree

    path = Path(shape.file)
    V, F, G, names = _read_mesh_file(path)
    F = _check_closed(path, V, F)
    P = _place(path, V, shape.units, shape.scale, shape.up)
    surface = TriMesh(P, F)
    for g, _ in shape.group_rgba:
        if g not in names:
            raise ConfigError(
                f"{path}: appearance.groups: no group {g!r} in the mesh; groups: {', '.join(names)}"
            )
    # hardness on a finer copy
    Vs, Fs, idx = trimesh.remesh.subdivide_to_size(
        P, F, max_edge=SUBDIVIDE_EDGE, max_iter=12, return_index=True
    )
    Vs = np.asarray(Vs, dtype=np.float64)
    Fs = np.asarray(Fs, dtype=np.int64)
    Gs = G[np.asarray(idx)]
    fine = TriMesh(Vs, Fs)
    H = np.full(len(Vs), float(shape.default))
    normals = fine.vertex_normals()
    for kind, value, max_angle, hard in shape.regions:
        if kind == "all":
            sel = np.ones(len(Vs), bool)
        elif kind == "band":
            sel = (Vs[:, 2] >= value[0]) & (Vs[:, 2] <= value[1])
        elif kind == "facing":
            d = np.asarray(value, dtype=np.float64)
            d = d / np.linalg.norm(d)
            sel = normals @ d >= math.cos(math.radians(max_angle))
        else:  # group
            if value not in names:
                raise ConfigError(
                    f"{path}: hardness.regions: no group {value!r} in the mesh; "
                    f"groups: {', '.join(names)}"
                )
            gi = names.index(value)
            sel = np.zeros(len(Vs), bool)
            sel[np.unique(Fs[Gs == gi])] = True
        H[sel] = hard
    if shape.paint is not None:
        H = _apply_paint(shape, H, Vs, P, V)
    return _Loaded(surface, G, names, np.clip(H, 0.0, 100.0), cKDTree(Vs))


def _apply_paint(
    shape: MeshShape, H: np.ndarray, Vs: np.ndarray, P: np.ndarray, V: np.ndarray
) -> np.ndarray:
    """Each vertex takes the reading of the nearest painted point (rows x y z hardness, file
    coordinates; NaN keeps the region value)."""
    from scipy.spatial import cKDTree

    path = Path(shape.paint or "")
    try:
        rows = np.loadtxt(path, dtype=np.float64, ndmin=2, comments="#")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read the painted hardness map ({exc})") from None
    if rows.shape[1] != 4 or not len(rows):
        raise ConfigError(f"{path}: expected rows 'x y z hardness', got shape {rows.shape}")
    h = rows[:, 3]
    bad = ~np.isnan(h) & ((h < 0) | (h > 100))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"{path}: row {i + 1}: hardness must be 0-100, got {h[i]:g}")
    # same placement as the mesh: the transform V -> P is affine (scale, rotation, offset)
    R = _up_rotation(shape.up)
    f = UNITS[shape.units] * shape.scale
    off = P[0] - (V[0] * f) @ R.T
    pts = (rows[:, :3] * f) @ R.T + off
    _, k = cKDTree(pts).query(Vs)
    return np.where(np.isnan(h[k]), H, h[k])


# ---------------------------------------------------------------------------- collision
def _hull(m: TriMesh) -> TriMesh:
    trimesh = _need("trimesh")

    h = trimesh.Trimesh(m.vertices, m.faces, process=False).convex_hull
    return TriMesh(np.asarray(h.vertices, np.float64), np.asarray(h.faces, np.int64))


def _read_piece(path: Path) -> TriMesh:
    trimesh = _need("trimesh")

    if not path.is_file():
        raise ConfigError(f"{path}: collision piece not found")
    try:
        m = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(f"{path}: cannot read the collision piece ({exc})") from None
    return TriMesh(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))


def _coacd(surface: TriMesh, threshold: float) -> list[TriMesh]:
    coacd = _need("coacd")

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(surface.vertices, surface.faces), threshold=float(threshold), seed=0
    )
    return [_hull(TriMesh(np.asarray(v, np.float64), np.asarray(f, np.int64))) for v, f in parts]


def _collision(shape: MeshShape) -> list[TriMesh]:
    if shape.collision is not None:
        return [_read_piece(Path(p)) for p in shape.collision]
    surface = shape.surface()
    hull = _hull(surface)
    if shape.decomposition == "hull":
        return [hull]
    if shape.decomposition == "auto":
        vol = surface.mass_properties()[0]
        if hull.mass_properties()[0] <= vol * (1 + HULL_SLACK):
            return [hull]
    tag = hashlib.sha1(repr(shape).encode()).hexdigest()[:10]
    cache = world_cache_dir() / "items" / f"{shape.name}-coacd-{tag}.npz"
    if cache.is_file():
        with np.load(cache, allow_pickle=False) as z:
            n = int(z["n"])
            return [TriMesh(z[f"v{k}"], z[f"f{k}"]) for k in range(n)]
    pieces = _coacd(surface, shape.coacd_threshold)
    arrays: dict[str, np.ndarray] = {"n": np.array(len(pieces))}
    for k, p in enumerate(pieces):
        arrays[f"v{k}"], arrays[f"f{k}"] = p.vertices, p.faces
    cache.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=cache.parent, suffix=".npz")
    with open(fd, "wb") as fh:
        np.savez(fh, **arrays)
    Path(tmp).replace(cache)
    return pieces
