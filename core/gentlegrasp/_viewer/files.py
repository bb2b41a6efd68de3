"""The viewer's inputs: ``result.json`` and ``frame.npz`` of a ``run`` output, schema-checked
before anything is served (the npz read without pickles, its array sizes from the zip headers
first). Public through :mod:`gentlegrasp.viewer`; the folder adapters
(:mod:`gentlegrasp._viewer.sources`) build on it."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..config import GripperConfig
from ..errors import UserError
from ..io import load_json_file
from ..types import GripperSpec

#: Largest depth image the viewer loads, in pixels (8 MP); checked from the ``.npz`` headers
#: before anything is decompressed.
MAX_POINTS = 8 * 1024 * 1024
#: Largest ``result.json`` read, bytes.
MAX_RESULT_BYTES = 64 * 1024 * 1024

_Finite = Annotated[float, Field(allow_inf_nan=False)]
#: a grasp's row / column: a 400-digit one (valid JSON) is no pixel, and float() / NumPy refuse
#: it (the bound is the largest image side an intrinsics file may name)
_Pixel = Annotated[int, Field(ge=-1_000_000, le=1_000_000)]


class _Info(BaseModel):
    model_config = ConfigDict(extra="allow")
    mean_stiffness: _Finite | None = None


class _Candidate(BaseModel):
    """The keys of a ``result.json`` candidate the viewer uses (others are kept, unchecked)."""

    model_config = ConfigDict(extra="allow")
    row: _Pixel
    col: _Pixel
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


def _read_json_object(rj: Path) -> dict[str, Any]:
    """A JSON object from ``rj``, read by the bounded :func:`gentlegrasp.io.load_json_file`
    (size capped at ``MAX_RESULT_BYTES``, nesting depth capped); UserError names the file."""
    result = load_json_file(rj, what="gentlegrasp result JSON", max_bytes=MAX_RESULT_BYTES)
    if not isinstance(result, dict):
        raise UserError(
            f"{rj}: expected a JSON object (a gentlegrasp result), got a {type(result).__name__}"
        )
    return result


def _read_result_json(rj: Path) -> dict[str, Any]:
    result = _read_json_object(rj)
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
    return load_pair(folder / "result.json", folder / "frame.npz")


def load_pair(rj: Path, fz: Path | None) -> ViewerData:
    """Check and load a ``result.json`` and (unless ``fz`` is None: ``arrays`` is then empty) a
    ``frame.npz``; see :func:`load_result`."""
    for p in (rj, fz):
        if p is not None and not p.is_file():
            what = "not a regular file" if p.exists() or p.is_symlink() else "not found"
            raise UserError(
                f"{p}: {what}; `gentlegrasp view` takes the --out folder of `gentlegrasp run`"
            )
    result = _read_result_json(rj)
    arrays = {} if fz is None else _load_frame(fz)
    try:
        gripper = GripperSpec(**result["gripper"])
    except ValueError as e:
        raise UserError(f"{rj}: gripper: {e}") from None
    return ViewerData(result, arrays, gripper)


def _load_frame(fz: Path) -> dict[str, np.ndarray]:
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
    return arrays
