"""A synthetic run folder for the viewer's browser test and benchmark: a white bin on a brown
table, seen straight down from 0.6 m, with box-shaped items of known stiffness and ``n``
candidates on them. Written with plain NumPy/JSON (not with the viewer's own writers)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

#: Camera height above the table, metres.
CAM_Z = 0.6
#: Items: (x, y, size_x, size_y, height, stiffness), metres.
ITEMS = [
    (-0.07, -0.04, 0.08, 0.05, 0.06, 0.9),
    (0.06, 0.05, 0.06, 0.09, 0.04, 0.3),
    (0.05, -0.06, 0.05, 0.05, 0.09, 0.6),
]
BIN = (0.36, 0.28, 0.08)  # outer size x, y and wall height; floor 0.01, walls 0.01 thick


def _height(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height (m), item id (0 = none) and ground-truth stiffness at world (x, y)."""
    bx, by, bh = BIN
    inside = (np.abs(x) < bx / 2) & (np.abs(y) < by / 2)
    wall = inside & ((np.abs(x) > bx / 2 - 0.01) | (np.abs(y) > by / 2 - 0.01))
    h = np.where(wall, bh, np.where(inside, 0.01, 0.0))
    seg = np.zeros(x.shape, np.int32)
    s = np.zeros(x.shape, np.float32)
    for k, (cx, cy, sx, sy, ih, st) in enumerate(ITEMS, 1):
        on = (np.abs(x - cx) < sx / 2) & (np.abs(y - cy) < sy / 2)
        h = np.where(on, 0.01 + ih, h)
        seg[on], s[on] = k, st
    return h, seg, s


def write_synthetic_run(
    folder: str | Path, *, width: int = 640, height: int = 480, n: int = 20
) -> Path:
    """Write ``folder/result.json`` + ``folder/frame.npz`` (``width`` x ``height``, ``n``
    candidates, best first); returns ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    f = 0.9 * width  # ~58 deg horizontal field of view
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], float)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down; image x = world x, image y = -y
    T[2, 3] = CAM_Z
    v, u = np.mgrid[0:height, 0:width].astype(float)
    d = np.full(u.shape, CAM_Z)
    for _ in range(3):  # fixed point: depth of the surface under each pixel's ray
        x, y = (u - K[0, 2]) / f * d, -(v - K[1, 2]) / f * d
        h, seg, s_gt = _height(x, y)
        d = CAM_Z - h
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[:] = (150, 110, 70)  # table
    bx, by, _ = BIN
    rgb[(np.abs(x) < bx / 2) & (np.abs(y) < by / 2)] = (235, 235, 235)
    for k, col in enumerate([(200, 60, 50), (60, 160, 70), (60, 90, 200)], 1):
        rgb[seg == k] = col
    rng = np.random.default_rng(0)
    s_est = np.clip(s_gt + rng.normal(0, 0.08, s_gt.shape).astype(np.float32), 0, 1) * (seg > 0)
    np.savez_compressed(
        folder / "frame.npz",
        rgb=rgb,
        depth=d.astype(np.float32),
        K=K,
        size=np.array([width, height]),
        T_world_cam=T,
        segmentation=seg,
        stiffness_gt=s_gt,
        stiffness=s_est.astype(np.float32),
    )
    cands = []
    for i in range(n):
        cx, cy, sx, sy, ih, _ = ITEMS[i % len(ITEMS)]
        ang = (i * 0.7) % math.pi
        px, py = cx + 0.01 * math.cos(i), cy + 0.01 * math.sin(i)
        tip = CAM_Z - (0.01 + ih) + 0.02  # fingertips 20 mm below the item's top
        col = px * f / tip + K[0, 2]
        row = -py * f / tip + K[1, 2]
        xw = np.array([math.cos(ang), -math.sin(ang), 0.0])
        zw = np.array([0.0, 0.0, -1.0])
        P = np.eye(4)
        P[:3, :3] = np.stack([xw, np.cross(zw, xw), zw], axis=1)
        P[:3, 3] = (px, py, CAM_Z - tip)
        cands.append(
            {
                "row": int(round(row)),
                "col": int(round(col)),
                "angle_rad": ang,
                "angle_deg": math.degrees(ang),
                "opening_m": max(sx, sy) + 0.03,
                "depth_m": tip,
                "score": 1.0 - 0.03 * i,
                "pose_world": P.tolist(),
                "info": {},
            }
        )
    result = {
        "format": "gentlegrasp.result/1",
        "scorer": "synthetic",
        "candidates": cands,
        "chosen": cands[0] if cands else None,
        "outcome": {
            "success": True,
            "reason": "ok",
            "lifted_item": 0,
            "item_name": "box",
            "l_c_m": 0.081,
            "l_g_m": 0.0765,
            "force_n": 62.5,
            "predicted_closure_m": 0.004,
            "slip_close_m": 0.0004,
            "slip_close_rad": 0.001,
            "slip_lift_m": 0.0002,
            "slip_lift_rad": 0.0005,
            "slipped": False,
            "dropped": False,
            "deformation_rate_pct": 5.56,
            "info": {},
        },  # fmt: skip
        "gripper": {},
        "frame": "frame.npz",
    }
    (folder / "result.json").write_text(json.dumps(result, indent=1))
    return folder
