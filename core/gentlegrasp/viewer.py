"""Browse a run's grasp candidates in the browser (viser): the captured point cloud in the world
frame, coloured by RGB, estimated or ground-truth stiffness, and every candidate drawn as the two
finger pads at its 6-DoF pose; pick one to read its numbers.

``gentlegrasp view OUT`` serves ``OUT/result.json`` + ``OUT/frame.npz`` (written by
``gentlegrasp run``) on http://127.0.0.1:8080 by default.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError
from .types import GripperSpec

__all__ = ["ViewerData", "build_scene", "load_result", "point_cloud", "serve"]


@dataclass
class ViewerData:
    """What the viewer shows, loaded from a result folder."""

    result: dict[str, Any]
    arrays: dict[str, np.ndarray]
    gripper: GripperSpec


def load_result(folder: str | Path) -> ViewerData:
    """Read ``result.json`` and ``frame.npz``; clear errors name the missing or broken file."""
    folder = Path(folder)
    rj, fz = folder / "result.json", folder / "frame.npz"
    for p in (rj, fz):
        if not p.is_file():
            raise UserError(
                f"{p}: not found; `gentlegrasp view` takes the --out folder of `gentlegrasp run`"
            )
    try:
        result = json.loads(rj.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{rj}: not valid JSON ({e})") from None
    if result.get("format") != "gentlegrasp.result/1":
        raise UserError(f"{rj}: not a gentlegrasp result (format {result.get('format')!r})")
    try:
        with np.load(fz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any decoding failure is a broken file
        raise UserError(f"{fz}: unreadable ({type(e).__name__}: {e})") from None
    missing = {"rgb", "depth", "K", "T_world_cam"} - set(arrays)
    if missing:
        raise UserError(f"{fz}: missing arrays {sorted(missing)}")
    gripper = GripperSpec(**result.get("gripper", {}))
    return ViewerData(result, arrays, gripper)


def point_cloud(
    arrays: dict[str, np.ndarray], *, color_by: str = "rgb", stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame points (N, 3) float32 and colours (N, 3) uint8 of the valid depth pixels.

    ``color_by``: ``rgb``, ``stiffness`` (estimated) or ``stiffness_gt``.
    """
    depth = arrays["depth"][::stride, ::stride]
    K = arrays["K"]
    H, W = arrays["depth"].shape
    v, u = np.mgrid[0:H:stride, 0:W:stride]
    ok = np.isfinite(depth) & (depth > 0)
    z = depth[ok]
    x = (u[ok] - K[0, 2]) / K[0, 0] * z
    y = (v[ok] - K[1, 2]) / K[1, 1] * z
    pts_cam = np.stack([x, y, z, np.ones_like(z)], axis=1)
    pts = (arrays["T_world_cam"] @ pts_cam.T).T[:, :3].astype(np.float32)
    if color_by == "rgb":
        cols = arrays["rgb"][::stride, ::stride][ok]
    elif color_by in ("stiffness", "stiffness_gt"):
        if color_by not in arrays:
            raise UserError(f"colour by {color_by!r}: this result has no {color_by} map")
        from .viz import colorize_stiffness

        img = colorize_stiffness(arrays[color_by])
        cols = img[::stride, ::stride][ok]
        bg = np.all(cols == 0, axis=1)
        cols[bg] = (90, 90, 90)
    else:
        raise UserError(
            f"colour by: expected 'rgb', 'stiffness' or 'stiffness_gt', got {color_by!r}"
        )
    return pts, np.ascontiguousarray(cols, dtype=np.uint8)


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    from .world.transforms import quat_wxyz

    q = quat_wxyz(R)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def build_scene(server: Any, data: ViewerData) -> dict[str, Any]:
    """Populate a ``viser.ViserServer`` with the cloud, the candidates and the GUI; returns the
    handles (for tests)."""
    arrays, g = data.arrays, data.gripper
    modes = ["rgb"] + [m for m in ("stiffness", "stiffness_gt") if m in arrays]
    pts, cols = point_cloud(arrays, color_by="rgb")
    cloud = server.scene.add_point_cloud(
        "/cloud", pts, cols, point_size=0.002, point_shape="square"
    )
    T = arrays["T_world_cam"]
    size = arrays.get("size", np.array(arrays["depth"].shape[::-1]))
    K = arrays["K"]
    server.scene.add_camera_frustum(
        "/camera",
        fov=float(2 * np.arctan(size[1] / (2 * K[1, 1]))),
        aspect=float(size[0] / size[1]),
        scale=0.05,
        wxyz=_wxyz(T[:3, :3]),
        position=tuple(T[:3, 3]),
    )
    cands = data.result.get("candidates", [])
    handles = []
    for i, c in enumerate(cands):
        if "pose_world" not in c:
            continue
        P = np.asarray(c["pose_world"])
        color = (255, 40, 40) if i == 0 else (255, 200, 0)
        frame = server.scene.add_frame(
            f"/grasps/{i}", wxyz=_wxyz(P[:3, :3]), position=tuple(P[:3, 3]), show_axes=False
        )
        half = c["opening_m"] / 2 + g.finger_thickness / 2
        dims = (g.finger_thickness, g.finger_width, g.finger_length)
        for side in (-1, 1):
            server.scene.add_box(
                f"/grasps/{i}/pad{side:+d}",
                color=color,
                dimensions=dims,
                position=(side * half, 0.0, -g.finger_length / 2 + g.grasp_depth),
                opacity=0.85 if i == 0 else 0.5,
            )
        server.scene.add_line_segments(
            f"/grasps/{i}/line",
            points=np.array([[[-half, 0, 0], [half, 0, 0]]], np.float32),
            colors=color,
            thickness=2.0,
            thickness_units="screen",
        )
        handles.append(frame)
    labels = [f"#{i}: score {c['score']:.3f}" for i, c in enumerate(cands)] or ["(no candidates)"]
    color_dd = server.gui.add_dropdown("Colour by", modes, initial_value="rgb")
    pick = server.gui.add_dropdown("Candidate", labels, initial_value=labels[0])
    only = server.gui.add_checkbox("Show chosen only", initial_value=False)
    info = server.gui.add_markdown(
        _describe(cands[0]) if cands else "No grasp candidate was found."
    )

    @color_dd.on_update
    def _(_event: Any) -> None:
        p, c = point_cloud(arrays, color_by=color_dd.value)
        cloud.points, cloud.colors = p, c

    @pick.on_update
    def _(_event: Any) -> None:
        k = labels.index(pick.value)
        if cands:
            info.content = _describe(cands[k])

    @only.on_update
    def _(_event: Any) -> None:
        k = labels.index(pick.value)
        for i, h in enumerate(handles):
            h.visible = (not only.value) or i == k

    return {"cloud": cloud, "grasps": handles, "colour": color_dd, "pick": pick, "info": info}


def _describe(c: dict[str, Any]) -> str:
    ms = c.get("info", {}).get("mean_stiffness")
    lines = [
        f"**score** {c['score']:.4f}",
        f"**pixel** ({c['row']}, {c['col']}), **angle** {c['angle_deg']:.1f} deg",
        f"**opening** {c['opening_m'] * 1000:.1f} mm, **depth** {c['depth_m'] * 1000:.1f} mm",
    ]
    if ms is not None:
        lines.append(f"**mean stiffness (estimated)** {ms:.3f}")
    return "  \n".join(lines)


def serve(
    folder: str | Path, *, host: str = "127.0.0.1", port: int = 8080, block: bool = True
) -> Any:
    """Start a viser server showing the result in ``folder``; returns the server."""
    import viser

    data = load_result(folder)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    build_scene(server, data)
    if block:
        import time

        print(f"gentlegrasp viewer: http://{host}:{server.get_port()}  (Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()
    return server
