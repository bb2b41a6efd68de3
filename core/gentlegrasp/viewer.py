"""Browse a run's grasp candidates in the browser (viser): the captured point cloud in the world
frame, coloured by RGB, estimated or ground-truth stiffness, and every candidate drawn as the two
finger pads at its 6-DoF pose; pick one to read its numbers.

``gentlegrasp view OUT`` serves ``OUT/result.json`` + ``OUT/frame.npz`` (written by
``gentlegrasp run``) on http://127.0.0.1:8080 by default. Both files are schema-checked before
the server starts (the npz without pickles, array sizes from its headers first); ``--host`` must
be an IP address of this machine (a non-loopback one warns: the viewer has no authentication)
and ``--port`` 0-65535 (0 = any free port; a taken port moves to the next free one, with a
warning on stderr).
"""

from __future__ import annotations

import errno
import ipaddress
import json
import socket
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .config import GripperConfig
from .errors import UserError
from .types import GripperSpec

__all__ = [
    "MAX_POINTS",
    "ViewerData",
    "build_scene",
    "check_bind",
    "load_result",
    "point_cloud",
    "serve",
]

#: Largest depth image the viewer loads, in pixels (8 MP); checked from the ``.npz`` headers
#: before anything is decompressed.
MAX_POINTS = 8 * 1024 * 1024
#: Largest ``result.json`` read, bytes.
MAX_RESULT_BYTES = 64 * 1024 * 1024

_Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Info(BaseModel):
    model_config = ConfigDict(extra="allow")
    mean_stiffness: _Finite | None = None


class _Candidate(BaseModel):
    """The keys of a ``result.json`` candidate the viewer uses (others are kept, unchecked)."""

    model_config = ConfigDict(extra="allow")
    row: int
    col: int
    angle_deg: _Finite
    opening_m: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    depth_m: _Finite
    score: _Finite
    pose_world: list[list[_Finite]] | None = None
    info: _Info = Field(default_factory=_Info)

    @field_validator("pose_world")
    @classmethod
    def _rigid(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is None:
            return v
        P = np.asarray(v, dtype=float) if all(len(r) == 4 for r in v) else None
        if P is None or P.shape != (4, 4):
            raise ValueError("expected a 4x4 matrix (a rigid transform)")
        R = P[:3, :3]
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-3) and np.allclose(P[3], [0, 0, 0, 1])):
            raise ValueError("expected a rigid transform (orthonormal rotation, last row 0 0 0 1)")
        return v


class _Result(BaseModel):
    """What the viewer reads from ``result.json`` (written by ``gentlegrasp run``)."""

    model_config = ConfigDict(extra="allow")
    format: Literal["gentlegrasp.result/1"]
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    candidates: list[_Candidate] = Field(default_factory=list)


def _schema_error(where: Path, exc: ValidationError) -> UserError:
    """One line: ``FILE: key.path: what is wrong (got VALUE)`` for the first problem."""
    errs = exc.errors()
    err = errs[0]
    path = ""
    for part in err.get("loc", ()):
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    more = f" (and {len(errs) - 1} more problem(s))" if len(errs) > 1 else ""
    if err["type"] == "missing":
        return UserError(f"{where}: {path}: required key is missing{more}")
    if err["type"] == "extra_forbidden":
        allowed = ", ".join(GripperConfig.model_fields)
        return UserError(f"{where}: {path}: unknown key; allowed: {allowed}{more}")
    if err["type"] in ("model_type", "model_attributes_type", "dict_type"):
        return UserError(
            f"{where}: {path}: expected a JSON object (got {err.get('input')!r:.60}){more}"
        )
    got = repr(err.get("input"))
    got = got if len(got) <= 60 else got[:57] + "..."
    msg = err["msg"].removeprefix("Value error, ")
    return UserError(f"{where}: {path}: {msg} (got {got}){more}")


@dataclass
class ViewerData:
    """What the viewer shows, loaded from a result folder."""

    result: dict[str, Any]
    arrays: dict[str, np.ndarray]
    gripper: GripperSpec


def _read_result_json(rj: Path) -> dict[str, Any]:
    size = rj.stat().st_size
    if size > MAX_RESULT_BYTES:
        raise UserError(f"{rj}: {size} bytes is too large (at most {MAX_RESULT_BYTES} bytes)")
    try:
        result = json.loads(rj.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{rj}: not valid JSON ({e})") from None
    except RecursionError:
        raise UserError(f"{rj}: JSON nested too deeply") from None
    if not isinstance(result, dict):
        raise UserError(
            f"{rj}: expected a JSON object (a gentlegrasp result), got a {type(result).__name__}"
        )
    if result.get("format") != "gentlegrasp.result/1":
        got = result.get("format")
        raise UserError(
            f"{rj}: not a gentlegrasp result (format {got!r:.60}; expected 'gentlegrasp.result/1')"
        )
    try:
        checked = _Result.model_validate(result)
    except ValidationError as e:
        raise _schema_error(rj, e) from None
    out = dict(result)
    out["candidates"] = [c.model_dump() for c in checked.candidates]
    out["gripper"] = checked.gripper.model_dump()
    return out


def _npz_headers(fz: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{name: (shape, dtype)}`` of every array in an ``.npz``, read from the ``.npy`` headers
    without decompressing the data."""
    from numpy.lib import format as npy

    out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    try:
        with zipfile.ZipFile(fz) as zf:
            for info in zf.infolist():
                name = info.filename.removesuffix(".npy")
                with zf.open(info) as f:
                    version = npy.read_magic(f)
                    if version == (1, 0):
                        shape, _, dtype = npy.read_array_header_1_0(f)
                    else:
                        shape, _, dtype = npy.read_array_header_2_0(f)
                out[name] = (tuple(shape), dtype)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, RuntimeError) as e:
        raise UserError(
            f"{fz}: unreadable ({type(e).__name__}: {e}); expected a NumPy .npz"
        ) from None
    return out


def _check_arrays(fz: Path, a: dict[str, np.ndarray]) -> None:
    """Shapes and values of the arrays the viewer uses; UserError names the array."""

    def bad(name: str, what: str) -> UserError:
        v = a[name]
        return UserError(f"{fz}: array {name!r} is {v.dtype} {v.shape}; expected {what}")

    def real(name: str) -> bool:
        return a[name].dtype.kind in "fiub"

    d = a["depth"]
    if d.ndim != 2 or 0 in d.shape or not real("depth"):
        raise bad("depth", "a (H, W) array of depths in metres")
    H, W = d.shape
    if a["rgb"].shape != (H, W, 3) or a["rgb"].dtype != np.uint8:
        raise bad("rgb", f"uint8 ({H}, {W}, 3), the depth image's size")
    K, T = a["K"], a["T_world_cam"]
    if K.shape != (3, 3) or not real("K") or not np.isfinite(K).all() or min(K[0, 0], K[1, 1]) <= 0:
        raise bad("K", "a (3, 3) camera matrix with finite values and fx, fy > 0")
    R = T[:3, :3].astype(float) if T.shape == (4, 4) and real("T_world_cam") else None
    if R is None or not np.isfinite(T).all() or not np.allclose(R.T @ R, np.eye(3), atol=1e-3):
        raise bad("T_world_cam", "a (4, 4) rigid transform (finite, orthonormal rotation)")
    if "size" in a:
        size = a["size"]
        if size.shape != (2,) or size.dtype.kind not in "iu" or tuple(size) != (W, H):
            raise bad("size", f"the image size (W, H) = ({W}, {H})")
    for name in ("stiffness", "stiffness_gt", "segmentation"):
        if name in a and (a[name].shape != (H, W) or not real(name)):
            raise bad(name, f"a ({H}, {W}) numeric array, the depth image's size")


def load_result(folder: str | Path) -> ViewerData:
    """Read and check ``result.json`` and ``frame.npz`` (the keys and arrays the viewer uses, no
    pickles, sizes from the headers first); a bad one raises one-line UserError naming the file,
    the key or array and what is expected."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(
            f"{folder}: not a folder; `gentlegrasp view` takes the --out folder of `gentlegrasp run`"
        )
    rj, fz = folder / "result.json", folder / "frame.npz"
    for p in (rj, fz):
        if not p.is_file():
            what = "not a regular file" if p.exists() or p.is_symlink() else "not found"
            raise UserError(
                f"{p}: {what}; `gentlegrasp view` takes the --out folder of `gentlegrasp run`"
            )
    result = _read_result_json(rj)
    headers = _npz_headers(fz)
    missing = {"rgb", "depth", "K", "T_world_cam"} - set(headers)
    if missing:
        raise UserError(f"{fz}: missing arrays {sorted(missing)}")
    for name, (shape, dtype) in headers.items():
        if dtype.hasobject:
            raise UserError(f"{fz}: array {name!r} holds Python objects (pickles are not loaded)")
        n = int(np.prod(shape, dtype=np.int64))
        if n > (MAX_POINTS if name == "depth" else 3 * MAX_POINTS):
            raise UserError(
                f"{fz}: array {name!r} of shape {shape} is too large (a depth image of at most "
                f"{MAX_POINTS} pixels)"
            )
    try:
        with np.load(fz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any decoding failure is a broken file
        raise UserError(f"{fz}: unreadable ({type(e).__name__}: {e})") from None
    _check_arrays(fz, arrays)
    try:
        gripper = GripperSpec(**result["gripper"])
    except ValueError as e:
        raise UserError(f"{rj}: gripper: {e}") from None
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
        if c.get("pose_world") is None:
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


def _warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr, flush=True)


def check_bind(host: str, port: int, *, tries: int = 100) -> tuple[int, bool]:
    """Check ``host`` / ``port`` before the server starts (viser itself would hang or raise in
    its thread): ``host`` an IP address of this machine or ``localhost``, ``port`` 0-65535
    (0 = any free port). Returns ``(port, loopback)``: the first free port from ``port`` up
    (within ``tries``) and whether ``host`` is local-only. Raises UserError naming the option."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise UserError(f"--port {port!r}: expected a port number 0 to 65535 (0 = any free port)")
    allowed = "expected an IP address of this machine, e.g. 127.0.0.1 (local only, the default) or 0.0.0.0 (all interfaces)"
    if host == "localhost":
        addr = "127.0.0.1"
    else:
        try:
            addr = str(ipaddress.ip_address(host))
        except ValueError:
            raise UserError(f"--host {host!r}: not an IP address; {allowed}") from None
    ip = ipaddress.ip_address(addr)
    family = socket.AF_INET6 if ip.version == 6 else socket.AF_INET

    def try_bind(p: int) -> OSError | None:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            try:
                s.bind((addr, p))
            except OSError as e:
                return e
        return None

    err = try_bind(0)
    if err is not None:
        raise UserError(f"--host {host}: cannot listen on this address ({err.strerror}); {allowed}")
    if port == 0:
        return 0, ip.is_loopback
    for p in range(port, min(port + tries, 65536)):
        err = try_bind(p)
        if err is None:
            return p, ip.is_loopback
        if err.errno != errno.EADDRINUSE:
            raise UserError(
                f"--port {p}: cannot listen on it ({err.strerror}); expected a free port, e.g. 8080"
            )
    raise UserError(f"--port {port}: ports {port} to {p} are all in use; give a free port, or 0")


def serve(
    folder: str | Path, *, host: str = "127.0.0.1", port: int = 8080, block: bool = True
) -> Any:
    """Start a viser server showing the result in ``folder``; returns the server.

    Everything is checked first (host, port, the result files): bad input raises UserError
    before the server starts. Warns on stderr when the port was taken and another one is used,
    and when ``host`` is not a loopback address (the viewer has no authentication).
    """
    free, loopback = check_bind(host, port)
    data = load_result(folder)
    import viser

    server = viser.ViserServer(host=host, port=free, verbose=False)
    actual = server.get_port()
    if port != 0 and actual != port:
        _warn(f"port {port} is in use; the viewer moved to port {actual}")
    if not loopback:
        _warn(
            f"--host {host} serves this result beyond this machine: the viewer has NO "
            f"authentication, anyone who can reach port {actual} here can see it; use the "
            "default 127.0.0.1 (with an SSH tunnel for remote viewing) unless that is intended"
        )
    try:
        build_scene(server, data)
    except BaseException:
        server.stop()
        raise
    if block:
        import time

        shown = f"[{host}]" if ":" in host else host
        print(f"gentlegrasp viewer: http://{shown}:{actual}  (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()
    return server
