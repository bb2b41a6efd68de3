"""Offscreen rendering of a MuJoCo model through an arbitrary pinhole camera.

One pass draws RGB and depth, a second one (MuJoCo's segmentation mode, one flat colour per
geom, no lighting) the geom ids. The projection reproduces ``CameraIntrinsics`` exactly, with
non-square pixels and any principal point: OpenGL samples pixel ``u`` at window coordinate
``u + 0.5``, so the frustum at the near plane ``n`` spans

    left = n (-0.5 - cx) / fx        right = n (W - 0.5 - cx) / fx
    top  = n (0.5 + cy) / fy         bottom = n (cy - H + 0.5) / fy

and MuJoCo draws ``glFrustum(center - width, center + width, bottom, top, near, far)`` from the
scene camera's ``frustum_center`` / ``frustum_width`` (half width) / ``frustum_bottom`` /
``frustum_top``, which are set after ``mjv_updateScene``. Tests compare depth and labels with
``mj_multiRay`` pixel by pixel.

Depth: MuJoCo uses a reversed-Z float depth buffer (read with ``mjDEPTH_ZEROFAR``: 1 at the near
plane, 0 at the far plane); metric depth along the optical axis is
``z = (n f / (f - n)) / (buf + n / (f - n))`` (the same algebra as ``mujoco.Renderer``), NaN where
nothing lies closer than the far plane.

Mesh library: every scene is a new model (new items), and making a ``MjrContext`` for each one
(uploading its meshes, building the offscreen buffers) cost more than both render passes. The
renderer keeps one context for a *library* model that holds every mesh file seen so far, and
after ``mjv_updateScene`` points each scene geom's mesh at the library's copy. A library mesh
is used only where its compiled vertex, normal, face and texture arrays equal the scene
model's exactly, so the images are the same bit for bit; a model with a mesh that is not a file
or does not match gets its own context as before (:attr:`OffscreenRenderer.library_binds`
counts the models drawn from the library).
"""

from __future__ import annotations

from typing import Any
from xml.sax.saxutils import quoteattr

import cv2
import numpy as np

from gentlegrasp.types import CameraIntrinsics

# isort: off
from . import _gl  # sets MUJOCO_GL before mujoco is imported
import mujoco

# isort: on

__all__ = ["NEAR", "FAR", "OffscreenRenderer", "frustum", "linearize_depth"]

_MESH = int(mujoco.mjtGeom.mjGEOM_MESH)

#: Clip planes (m), as in the PyBullet backend.
NEAR, FAR = 0.05, 5.0
MAX_SIZE = 4096


def frustum(K: CameraIntrinsics, near: float) -> tuple[float, float, float, float]:
    """(center, half width, bottom, top) of the near-plane frustum that reproduces ``K``."""
    W, H = K.width, K.height
    left = near * (-0.5 - K.cx) / K.fx
    right = near * (W - 0.5 - K.cx) / K.fx
    top = near * (0.5 + K.cy) / K.fy
    bottom = near * (K.cy - H + 0.5) / K.fy
    return (left + right) / 2, (right - left) / 2, bottom, top


def linearize_depth(buf: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth (float32, m) from a reversed-Z depth buffer in [0, 1]; NaN at the far plane."""
    n, f = float(np.float32(near)), float(np.float32(far))
    z = buf.astype(np.float64)
    bad = z <= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):  # the same operations, in place
        np.add(z, n / (f - n), out=z)
        np.divide(n * f / (f - n), z, out=z)
    bad |= ~np.isfinite(z)
    bad |= z >= f * (1 - 1e-6)
    z[bad] = np.nan
    return z.astype(np.float32)


def decode_labels(seg: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Geom ids (H, W) int32 of a segmentation render (H, W, 3) uint8: each pixel's colour is
    the id ``r | g << 8 | b << 16`` (0 = background), mapped through ``lut`` (int32, index
    0 = background, ids past its end count as background). Where no colour reaches past the
    red byte and ``lut`` has at most 256 entries, one 8-bit table lookup (OpenCV) does it;
    otherwise the ids are assembled in int64. Both give the same array."""
    n = len(lut)
    if n <= 256 and not seg[..., 1:].any():
        table = np.full(256, lut[0], np.int32)
        table[:n] = lut
        return cv2.LUT(np.ascontiguousarray(seg[..., 0]), table)
    wide = seg.astype(np.int64)
    segid = wide[..., 0] | (wide[..., 1] << 8) | (wide[..., 2] << 16)
    segid[(segid < 0) | (segid >= n)] = 0
    return lut[segid]


def _mesh_path(m: Any, i: int) -> str:
    """The file mesh ``i`` of model ``m`` was loaded from ('' if none)."""
    adr = int(m.mesh_pathadr[i])
    if adr < 0:
        return ""
    raw = bytes(m.paths[adr:])
    return raw[: raw.find(b"\0") if b"\0" in raw else len(raw)].decode("utf-8", "replace")


def _slice(arr: Any, adr: int, num: int) -> np.ndarray:
    return np.asarray(arr[adr : adr + num]) if adr >= 0 else np.empty(0)


def _graph_len(m: Any, i: int) -> int:
    adr = int(m.mesh_graphadr[i])
    if adr < 0:
        return 0
    nv, nf = int(m.mesh_graph[adr]), int(m.mesh_graph[adr + 1])
    return 2 + 3 * nv + 6 * nf


def _mesh_arrays(m: Any, i: int) -> tuple[np.ndarray, ...]:
    """What ``mjr_uploadMesh`` draws from for mesh ``i``: vertices, normals, texture
    coordinates, faces (three index lists) and the convex-hull graph."""
    nf = int(m.mesh_facenum[i])
    fa = int(m.mesh_faceadr[i])
    return (
        _slice(m.mesh_vert, int(m.mesh_vertadr[i]), int(m.mesh_vertnum[i])),
        _slice(m.mesh_normal, int(m.mesh_normaladr[i]), int(m.mesh_normalnum[i])),
        _slice(m.mesh_texcoord, int(m.mesh_texcoordadr[i]), int(m.mesh_texcoordnum[i])),
        _slice(m.mesh_face, fa, nf),
        _slice(m.mesh_facenormal, fa, nf),
        _slice(m.mesh_facetexcoord, fa, nf),
        _slice(m.mesh_graph, int(m.mesh_graphadr[i]), _graph_len(m, i)),
    )


def _same_arrays(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return all(x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))


class _MeshLibrary:
    """One model holding every mesh file the renderer has drawn, compiled as the scene models
    compile it (same file, scale, and a colliding geom where the scene's uses it for contacts, so
    the convex hull is built alike). Keyed by (file, scale, colliding)."""

    def __init__(self) -> None:
        self.model: Any = None
        self.version = 0
        self._keys: list[tuple[str, tuple[float, ...], bool]] = []
        self._index: dict[tuple[str, tuple[float, ...], bool], int] = {}

    @staticmethod
    def keys_of(m: Any) -> list[tuple[str, tuple[float, ...], bool]] | None:
        """(file, scale, colliding) per mesh of ``m``; None if a mesh has no file, or the model
        has no meshes or anything else the context holds per model (materials, textures, height
        fields, skins, flexes: the library has none of them)."""
        if not m.nmesh or m.nmat or m.ntex or m.nhfield or m.nskin or m.nflex:
            return None
        colliding = np.zeros(m.nmesh, bool)
        mesh_geoms = (m.geom_type == _MESH) & ((m.geom_contype != 0) | (m.geom_conaffinity != 0))
        colliding[m.geom_dataid[mesh_geoms]] = True
        keys = []
        for i in range(m.nmesh):
            path = _mesh_path(m, i)
            if not path:
                return None
            keys.append((path, tuple(float(x) for x in m.mesh_scale[i]), bool(colliding[i])))
        return keys

    def add(self, keys: list[tuple[str, tuple[float, ...], bool]], like: Any) -> None:
        """Recompile the library with ``keys`` added (visual settings copied from ``like``)."""
        new = [k for k in dict.fromkeys(keys) if k not in self._index]
        if not new:
            return
        all_keys = self._keys + new
        assets, geoms = [], []
        for j, (path, scale, coll) in enumerate(all_keys):
            sc = " ".join(f"{x:.17g}" for x in scale)
            assets.append(f'<mesh name="lib{j}" file={quoteattr(path)} scale="{sc}"/>')
            flags = "" if coll else ' contype="0" conaffinity="0"'
            geoms.append(f'<geom name="lib{j}" type="mesh" mesh="lib{j}"{flags}/>')
        xml = "\n".join(
            [
                '<mujoco model="gentlegrasp-render-meshes">',
                '<compiler angle="radian" autolimits="true"/>',
                "<asset>",
                *assets,
                "</asset>",
                "<worldbody>",
                *geoms,
                "</worldbody>",
                "</mujoco>",
            ]
        )
        lib = mujoco.MjModel.from_xml_string(xml)
        lib.vis.quality.shadowsize = like.vis.quality.shadowsize
        lib.vis.quality.numslices = like.vis.quality.numslices
        lib.vis.quality.numstacks = like.vis.quality.numstacks
        lib.vis.quality.numquads = like.vis.quality.numquads
        lib.vis.global_.linewidth = like.vis.global_.linewidth
        self.model = lib
        self._keys = all_keys
        self._index = {k: j for j, k in enumerate(all_keys)}
        self.version += 1

    def mapping(self, m: Any) -> np.ndarray | None:
        """Library mesh id per mesh of ``m`` (int array), or None where one is missing from the
        library or differs from the library's copy in any compiled array."""
        keys = self.keys_of(m)
        if keys is None:
            return None
        if any(k not in self._index for k in keys):
            self.add(keys, m)
        lib = self.model
        out = np.empty(m.nmesh, np.int64)
        for i, k in enumerate(keys):
            j = self._index[k]
            if not _same_arrays(_mesh_arrays(m, i), _mesh_arrays(lib, j)):
                return None
            out[i] = j
        return out


class OffscreenRenderer:
    """Renders one model at a time; the GL context lives as long as the renderer.

    Call :meth:`bind` after every model (re)build; :meth:`render` returns
    ``(rgb (H, W, 3) uint8, depth (H, W) float32 m, geom_id (H, W) int32, -1 = none)``.
    Meshes are drawn from the mesh library's context (see the module notes).
    """

    def __init__(self, platform: str) -> None:
        self.platform = platform
        self._ctx: Any = None
        self._con: Any = None
        self._scn: Any = None
        self._model: Any = None
        self._scn_model_has_extra = False
        # offscreen buffer (W, H): grown to the largest image asked for, never larger (clearing
        # a 640x480 buffer for a 256x256 image cost about 1 ms per frame; same pixels)
        self._size = (0, 0)
        self._opt = mujoco.MjvOption()
        self._opt.sitegroup[:] = 0  # no site markers in the images
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._library = _MeshLibrary()
        #: what the current context was made from: ("library", version) or ("model", bind no.)
        self._con_of: tuple[str, int] | None = None
        self._want: tuple[str, int] = ("model", 0)
        self._mesh_map: np.ndarray | None = None
        #: models bound so far, and how many of them were drawn from the mesh library
        self.binds = 0
        self.library_binds = 0

    def bind(self, model: Any) -> None:
        """Use ``model`` from now on: its meshes come from the mesh library (compiled and
        uploaded once per new mesh file), else from a context of its own."""
        self._model = model
        self.binds += 1
        self._mesh_map = self._library.mapping(model)
        if self._mesh_map is not None:
            self.library_binds += 1
            self._want = ("library", self._library.version)
        else:  # a context of its own, made anew for every model bound
            self._want = ("model", self.binds)
        if self._want != self._con_of:
            self._free_con()
        if self._scn is not None and (model.nskin or model.nflex or self._scn_model_has_extra):
            self._scn = None  # a scene's skin and flex buffers are sized for its model
        self._scn_model_has_extra = bool(model.nskin or model.nflex)

    def _ensure(self, W: int, H: int) -> None:
        m = self._model
        if self._ctx is None:
            self._ctx = _gl.make_context(self.platform, 64, 64)  # draws into MuJoCo's own FBO
        if self._scn is None or self._scn.maxgeom < 2 * m.ngeom:
            self._scn = mujoco.MjvScene(m, maxgeom=max(1000, 2 * m.ngeom))
        need = (max(self._size[0], W), max(self._size[1], H))
        if self._con is not None and need == self._size:
            return
        self._size = need
        self._free_con()
        src = self._library.model if self._mesh_map is not None else m
        self._con_of = self._want
        src.vis.global_.offwidth, src.vis.global_.offheight = need
        src.vis.quality.offsamples = 0  # no multisampling: crisp labels and depth, faster
        self._ctx.make_current()
        self._con = mujoco.MjrContext(src, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR

    def _remap_meshes(self, scn: Any) -> None:
        """Point the scene's mesh geoms at the library's copies (``dataid`` is 2 * mesh id,
        + 1 for the convex hull)."""
        lib = self._mesh_map
        if lib is None:
            return
        for k in range(scn.ngeom):
            g = scn.geoms[k]
            if g.type == _MESH and g.dataid >= 0:
                g.dataid = 2 * int(lib[g.dataid >> 1]) + (g.dataid & 1)

    def render(
        self, data: Any, K: CameraIntrinsics, T_world_cam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._model is None:
            raise ValueError("renderer: no model bound")
        W, H = K.width, K.height
        if W > MAX_SIZE or H > MAX_SIZE:
            raise ValueError(
                f"render: image size {W}x{H} exceeds the renderer's {MAX_SIZE}x{MAX_SIZE}"
            )
        self._ensure(W, H)
        self._ctx.make_current()
        m, scn, con = self._model, self._scn, self._con
        mujoco.mjv_updateScene(
            m, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value, scn
        )
        self._remap_meshes(scn)
        fl = mujoco.mjtRndFlag
        for f in (fl.mjRND_SHADOW, fl.mjRND_REFLECTION, fl.mjRND_SKYBOX, fl.mjRND_FOG):
            scn.flags[f] = 0
        scn.flags[fl.mjRND_HAZE] = 0
        T = np.asarray(T_world_cam, dtype=np.float64)
        c, w, b, t = frustum(K, NEAR)
        for cam in scn.camera:
            cam.pos[:] = T[:3, 3]
            cam.forward[:] = T[:3, 2]  # OpenCV z: viewing direction
            cam.up[:] = -T[:3, 1]  # OpenCV y points down the image
            cam.frustum_near, cam.frustum_far = NEAR, FAR
            cam.frustum_center, cam.frustum_width = c, w
            cam.frustum_bottom, cam.frustum_top = b, t
            cam.orthographic = 0
        rect = mujoco.MjrRect(0, 0, W, H)
        rgb = np.empty((H, W, 3), np.uint8)
        buf = np.empty((H, W), np.float32)
        scn.flags[fl.mjRND_SEGMENT] = 0
        scn.flags[fl.mjRND_IDCOLOR] = 0
        mujoco.mjr_render(rect, scn, con)
        mujoco.mjr_readPixels(rgb, buf, rect, con)
        seg = np.empty((H, W, 3), np.uint8)
        scn.flags[fl.mjRND_SEGMENT] = 1
        scn.flags[fl.mjRND_IDCOLOR] = 1
        mujoco.mjr_render(rect, scn, con)
        mujoco.mjr_readPixels(seg, None, rect, con)
        scn.flags[fl.mjRND_SEGMENT] = 0
        scn.flags[fl.mjRND_IDCOLOR] = 0
        # window rows run bottom-up
        rgb = np.ascontiguousarray(rgb[::-1])
        depth = linearize_depth(buf[::-1], NEAR, FAR)
        lut = np.full(scn.ngeom + 1, -1, np.int32)  # 0 = background, k + 1 = scene geom k
        geom_t = int(mujoco.mjtObj.mjOBJ_GEOM)
        for k in range(scn.ngeom):
            g = scn.geoms[k]
            if g.objtype == geom_t and 0 <= g.segid < scn.ngeom:
                lut[g.segid + 1] = g.objid
        return rgb, depth, decode_labels(seg[::-1], lut)

    def _free_con(self) -> None:
        if self._con is not None:
            try:  # noqa: SIM105 - contextlib may be None at shutdown
                self._ctx.make_current()
                self._con.free()
            except Exception:
                pass
            self._con = None
        self._con_of = None

    def close(self) -> None:
        """Free the MuJoCo render context and the GL context (idempotent)."""
        self._free_con()
        if self._ctx is not None:
            try:  # noqa: SIM105 - contextlib may be None at shutdown
                self._ctx.free()
            except Exception:
                pass
            self._ctx = None
        self._model = None
