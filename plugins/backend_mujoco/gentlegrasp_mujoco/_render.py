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
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gentlegrasp.types import CameraIntrinsics

# isort: off
from . import _gl  # sets MUJOCO_GL before mujoco is imported
import mujoco

# isort: on

__all__ = ["NEAR", "FAR", "OffscreenRenderer", "frustum", "linearize_depth"]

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
    b = buf.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (n * f / (f - n)) / (b + n / (f - n))
    z[(b <= 0.0) | ~np.isfinite(z) | (z >= f * (1 - 1e-6))] = np.nan
    return z.astype(np.float32)


class OffscreenRenderer:
    """Renders one model at a time; the GL context lives as long as the renderer.

    Call :meth:`bind` after every model (re)build; :meth:`render` returns
    ``(rgb (H, W, 3) uint8, depth (H, W) float32 m, geom_id (H, W) int32, -1 = none)``.
    """

    def __init__(self, platform: str) -> None:
        self.platform = platform
        self._ctx: Any = None
        self._con: Any = None
        self._scn: Any = None
        self._model: Any = None
        self._size = (640, 480)
        self._opt = mujoco.MjvOption()
        self._opt.sitegroup[:] = 0  # no site markers in the images
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE

    def bind(self, model: Any) -> None:
        """Use ``model`` from now on (uploads its meshes; frees the previous model's)."""
        self._model = model
        self._free_con()
        self._scn = None

    def _ensure(self, W: int, H: int) -> None:
        m = self._model
        if self._ctx is None:
            self._ctx = _gl.make_context(self.platform, 64, 64)  # draws into MuJoCo's own FBO
        need = (max(self._size[0], W), max(self._size[1], H))
        if self._con is not None and need == self._size:
            return
        self._size = need
        self._free_con()
        m.vis.global_.offwidth, m.vis.global_.offheight = need
        m.vis.quality.offsamples = 0  # no multisampling: crisp labels and depth, faster
        self._ctx.make_current()
        self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        if self._scn is None:
            self._scn = mujoco.MjvScene(m, maxgeom=max(1000, 2 * m.ngeom))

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
        seg = seg[::-1].astype(np.int64)
        segid = seg[..., 0] | (seg[..., 1] << 8) | (seg[..., 2] << 16)
        lut = np.full(scn.ngeom + 1, -1, np.int32)  # 0 = background, k + 1 = scene geom k
        geom_t = int(mujoco.mjtObj.mjOBJ_GEOM)
        for k in range(scn.ngeom):
            g = scn.geoms[k]
            if g.objtype == geom_t and 0 <= g.segid < scn.ngeom:
                lut[g.segid + 1] = g.objid
        segid[(segid < 0) | (segid > scn.ngeom)] = 0
        gid = lut[segid]
        return rgb, depth, gid

    def _free_con(self) -> None:
        if self._con is not None:
            try:  # noqa: SIM105 - contextlib may be None at shutdown
                self._ctx.make_current()
                self._con.free()
            except Exception:
                pass
            self._con = None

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
