"""Test helpers for the viewer: where a look-at camera sees world points, written here with
plain vector algebra (independent of the viewer's own camera code), and a hand-made detect
output."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: the hand-made detect output's depth image size
DETECT_H, DETECT_W = 24, 32


def write_detect_input(tmp_path: Path) -> tuple[Path, Path]:
    """A 16-bit depth PNG as `gentlegrasp detect` reads it (a 450 mm box on a 500 mm table) and
    an empty output folder for it: ``(depth.png, det/)``."""
    import cv2

    depth_mm = np.full((DETECT_H, DETECT_W), 500, np.uint16)
    depth_mm[8:16, 10:20] = 450
    src = tmp_path / "depth.png"
    cv2.imwrite(str(src), depth_mm)
    out = tmp_path / "det"
    out.mkdir()
    return src, out


def detect_doc(src: Path, scorer: str, **candidate: Any) -> dict[str, Any]:
    """The candidates.json of a detect output of :func:`write_detect_input`'s depth: one
    candidate at pixel (12, 15) (``candidate``: more fields of it)."""
    return {
        "format": "gentlegrasp.candidates/1",
        "scorer": scorer,
        "depth_file": str(src),
        "depth_kind": "16-bit depth x 0.001 m, 0 = missing",
        "intrinsics": {"width": DETECT_W, "height": DETECT_H, "fx": 30.0, "fy": 30.0,
                       "cx": 15.5, "cy": 11.5},
        "gripper": {},
        "candidates": [{"row": 12, "col": 15, "angle_deg": 0.0, "opening_m": 0.05,
                        "depth_m": 0.47, "score": 1.0, **candidate}],
    }  # fmt: skip


def project_look_at(view, fov: float, aspect: float, pts: np.ndarray):
    """Normalised image coordinates (N, 2) (x, y in [-1, 1] inside the image, y up) and depths
    along the view axis (N,) of world points ``pts`` (N, 3) for a look-at camera (``view``:
    position / look_at / up; ``fov`` vertical, radians; ``aspect`` width / height)."""
    pos, at, up = (np.asarray(a, float) for a in (view.position, view.look_at, view.up))
    f = (at - pos) / np.linalg.norm(at - pos)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    rel = pts - pos
    zc = rel @ f
    t = math.tan(fov / 2)
    return np.stack([(rel @ r) / zc / (t * aspect), (rel @ u) / zc / t], 1), zc


def rotation_wxyz(q) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (w, x, y, z), textbook formula."""
    w, x, y, z = (float(a) for a in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def frustum_points(handle) -> np.ndarray:
    """World end points (2 E, 3) of the edges of a frustum as the viewer draws it (``handle``:
    its batched-mesh node, one thin box per edge along the box's own z, its length the z
    scale), read from what the node sends: the instances' poses and scales and the node's
    pose."""
    R_node = rotation_wxyz(np.asarray(handle.wxyz, float))
    t_node = np.asarray(handle.position, float)
    out = []
    for c, q, s in zip(
        np.asarray(handle.batched_positions, float),
        np.asarray(handle.batched_wxyzs, float),
        np.asarray(handle.batched_scales, float),
        strict=True,
    ):
        half = rotation_wxyz(q) @ np.array([0.0, 0.0, s[2] / 2])
        out += [c - half, c + half]
    return np.asarray(out) @ R_node.T + t_node
