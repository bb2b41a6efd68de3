"""Folder adapters: every output the project writes, opened as a :class:`Collection` of scenes,
each with one or more scorers' results ("picks") on the same frame.

Layouts (see docs/viewer.md):

* **run** (``gentlegrasp run --out``): ``result.json`` + ``frame.npz``; one scene, one pick.
* **collection** (evaluation, demo's ``scenes/``): subfolders, sorted by name, each a scene:
  either a run folder (``SCENE/result.json`` + ``SCENE/frame.npz``) or a folder of run-like
  scorer folders (``SCENE/SCORER/result.json`` with ``SCENE/SCORER/frame.npz`` or one shared
  ``SCENE/frame.npz``).
* **demo** (``gentlegrasp demo --out``): ``demo.json`` + ``scenes/`` (a collection).
* **detect** (``gentlegrasp detect --out``): ``candidates.json`` + ``grasps.png``; the depth is
  re-read from the recorded input file when it is still found there, by
  :func:`gentlegrasp.depthio.read_depth` with the scale options detect used (every format
  detect reads), else the candidates are shown above a flat image plane textured with
  ``grasps.png`` (shrunk to the depth's size; grey by height, with a note, when it is missing
  or broken); ``stiffness.npy`` is the estimated map.
* **evaluation** (``gentlegrasp evaluate grasps --out``): ``manifest.json``
  (``gentlegrasp.evaluate/1``) + ``scenes/NNNNNN.json``; every attempt of a scene (scorer x
  estimator) is a pick, its attempts in order its candidates, each with its grasp and outcome;
  the frame comes from
  ``scenes/NNNNNN.npz`` where the evaluation kept one (its first scenes; in clutter mode the
  episode's first capture, before any pick), else the grasps are drawn above a flat plane.
  Each candidate also carries ``attempt`` and ``estimator``.

What an output recorded about a candidate beyond ``result.json``'s keys is kept in the
candidate's ``recorded`` dict (``mean_of_stiffness_true``: eqs 13-14 on the true map, as
``scenes/NNNNNN.json`` or ``demo.json`` give it; ``by``: that file), for the panel to show
instead of recomputing it.

Frames without a camera pose (detect, evaluation) are shown as seen by a camera looking
straight down (:func:`topdown_camera`), the table near z = 0; candidates without a
``pose_world`` are posed from their pixel, angle and depth (:func:`pose_from_pixel`).

Only files inside the opened folder are read (symlinks leading out of it are skipped), except
the detect input depth file that ``candidates.json`` names (absolute, as detect records it; a
relative one only where it resolves inside the folder, never from the current folder): the
scene lists it, links resolved, in ``Scene.outside`` and ``view`` names it on stderr when it
serves beyond this machine.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import finite_float, is_finite_number, number_text
from ..errors import UserError
from ..truth import oracle_label
from ..types import GripperSpec

#: Most scenes a collection lists.
MAX_SCENES = 10000
#: Largest row / column (either sign) of a grasp pixel read from a file: the largest image side
#: an intrinsics file may name (a 400-digit row is no pixel; NumPy and float() refuse it).
MAX_PIXEL_INDEX = 1_000_000

USAGE = (
    "expected the --out folder of `gentlegrasp run` (result.json + frame.npz), `demo` "
    "(demo.json + scenes/), `detect` (candidates.json), `evaluate grasps` (manifest.json + "
    "scenes/) or a collection (subfolders holding result.json + frame.npz)"
)


@dataclass
class Pick:
    """One scorer's result on a scene: ``result`` holds the checked ``candidates`` (dicts,
    best first), ``outcome`` (GraspOutcome.to_dict of candidate 0, or None) and the rest of
    ``result.json``."""

    label: str
    result: dict[str, Any]


@dataclass
class Scene:
    """A frame (arrays of ``frame.npz``) and the picks of every scorer on it."""

    name: str
    arrays: dict[str, np.ndarray]
    gripper: GripperSpec
    picks: dict[str, Pick]
    note: str = ""
    #: files read from outside the opened folder (a detect output's input depth), which
    #: ``view`` names on stderr when it serves beyond this machine
    outside: tuple[str, ...] = ()


@dataclass
class Collection:
    """What ``gentlegrasp view`` opened: ``kind`` (run / collection / demo / detect) and its
    scenes by name, loaded (and checked) on first use."""

    kind: str
    root: Path
    names: list[str]
    loaders: dict[str, Callable[[], Scene]]
    _cache: dict[str, Scene] = field(default_factory=dict)

    def scene(self, name: str) -> Scene:
        if name not in self._cache:
            self._cache[name] = self.loaders[name]()
        return self._cache[name]


def _inside(root: Path, p: Path) -> bool:
    try:
        p.resolve().relative_to(root.resolve())
    except ValueError:
        return False
    return True


def _label(result: dict[str, Any], default: str) -> str:
    lab = result.get("scorer")
    if isinstance(lab, str) and lab:
        return lab
    sc = (
        (result.get("config") or {}).get("scorer")
        if isinstance(result.get("config"), dict)
        else None
    )
    if isinstance(sc, dict) and isinstance(sc.get("type"), str):
        return sc["type"]
    return default


def _run_scene(name: str, picks: list[tuple[str, Path, Path]]) -> Scene:
    """Load picks ``(label, result.json, frame.npz)`` of one scene; the frame of the first."""
    from .files import load_pair

    arrays, gripper, out = None, None, {}
    for label, rj, fz in picks:
        data = load_pair(rj, fz if arrays is None else None)
        if arrays is None:
            arrays, gripper = data.arrays, data.gripper
        out[_label(data.result, label) if len(picks) == 1 else label] = Pick(label, data.result)
    assert arrays is not None and gripper is not None
    return Scene(name, arrays, gripper, out)


def _scene_entry(root: Path, d: Path) -> list[tuple[str, Path, Path]] | None:
    """The picks of scene folder ``d``, or None when it is not a scene."""
    if (d / "result.json").is_file():
        return [(d.name, d / "result.json", d / "frame.npz")]
    picks = []
    for s in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if not _inside(root, s) or not (s / "result.json").is_file():
            continue
        fz = s / "frame.npz" if (s / "frame.npz").is_file() else d / "frame.npz"
        picks.append((s.name, s / "result.json", fz))
    return picks or None


def open_collection(root: Path, kind: str = "collection") -> Collection:
    """A folder of scene folders (see the module docstring)."""
    names, loaders = [], {}
    subs = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    for d in subs:
        if not _inside(root, d):
            continue
        entry = _scene_entry(root, d)
        if entry is None:
            continue
        names.append(d.name)
        loaders[d.name] = lambda n=d.name, e=entry: _run_scene(n, e)
        if len(names) >= MAX_SCENES:
            break
    if not names:
        raise UserError(f"{root}: no result.json found here or in its subfolders; {USAGE}")
    return Collection(kind, root, names, loaders)


def open_folder(folder: str | Path) -> Collection:
    """Open any gentlegrasp output folder; the first scene is loaded (and checked) at once so
    that a bad folder fails before a server starts."""
    root = Path(folder)
    if not root.is_dir():
        gone = not root.exists() and not root.is_symlink()
        raise UserError(f"{root}: {'does not exist' if gone else 'not a folder'}; {USAGE}")
    if (root / "result.json").exists() or (root / "frame.npz").exists():
        entry = [(root.name or "run", root / "result.json", root / "frame.npz")]
        col = Collection(
            "run",
            root,
            [root.name or "run"],
            {root.name or "run": lambda: _run_scene(root.name or "run", entry)},
        )
    elif (root / "manifest.json").is_file() and (root / "scenes").is_dir():
        col = open_evaluation(root)
    elif (root / "manifest.json").is_file() and _is_evaluation(root / "manifest.json"):
        raise UserError(
            f"{root}: scenes/ is missing; an `evaluate grasps` output (manifest.json) keeps "
            "its scenes in scenes/NNNNNN.json (moved or removed?)"
        )
    elif (root / "candidates.json").exists():
        col = Collection("detect", root, ["detect"], {"detect": lambda: load_detect(root)})
    elif (root / "demo.json").exists():
        scenes = root / "scenes"
        if not scenes.is_dir():
            raise UserError(
                f"{root}: this demo output has no scenes/ folder (written by an older "
                "gentlegrasp); re-run `gentlegrasp demo` to browse it"
            )
        col = open_collection(scenes, kind="demo")
        recorded = _demo_recorded(root / "demo.json")
        for name, load in list(col.loaders.items()):
            if recorded.get(name):
                col.loaders[name] = functools.partial(_with_recorded, load, recorded[name])
    else:
        col = open_collection(root)
    col.scene(col.names[0])
    return col


def _demo_recorded(path: Path) -> dict[str, dict[str, tuple[dict[str, Any], float | None]]]:
    """What ``demo.json`` recorded: scene folder name -> scorer label -> (the scorer's chosen
    grasp, its mean of stiffness on the true map); {} when the file cannot be read (the
    scenes are shown without the recorded values)."""
    from .files import _read_json_object

    try:
        doc = _read_json_object(path)
    except UserError:
        return {}
    out: dict[str, dict[str, tuple[dict[str, Any], float | None]]] = {}
    for row in doc.get("items") if isinstance(doc.get("items"), list) else []:
        if not (
            isinstance(row, dict)
            and isinstance(row.get("scene_folder"), str)
            and isinstance(row.get("scorers"), dict)
        ):
            continue
        per = out.setdefault(Path(row["scene_folder"]).name, {})
        for label, r in row["scorers"].items():
            if isinstance(r, dict) and isinstance(r.get("grasp"), dict):
                per[str(label)] = (r["grasp"], _number(r.get("mean_of_stiffness")))
    return out


def _with_recorded(
    load: Callable[[], Scene], values: dict[str, tuple[dict[str, Any], float | None]]
) -> Scene:
    """Scene ``load()`` with demo.json's recorded mean of stiffness (true map) on each
    scorer's chosen grasp (rank 0), where that grasp is the one demo.json reports."""
    sc = load()
    for p in sc.picks.values():
        g, v = values.get(p.label, (None, None))
        cands = p.result.get("candidates") or []
        if g is None or not cands:
            continue
        c, ga = cands[0], _number(g.get("angle_deg"))
        same = (c["row"], c["col"]) == (g.get("row"), g.get("col"))
        if same and ga is not None and math.isclose(float(c["angle_deg"]), ga, abs_tol=1e-6):
            c["recorded"] = {"mean_of_stiffness_true": v, "by": "demo.json"}
    return sc


def _is_evaluation(manifest: Path) -> bool:
    """Whether ``manifest`` is an evaluation's (``gentlegrasp.evaluate/1``); a broken one
    raises its one-line UserError."""
    from .files import _read_json_object

    return _read_json_object(manifest).get("format") == EVAL_FORMAT


_KIND_INT = re.compile(r"[0-9]+-bit depth x ([0-9.eE+-]+) m")
_KIND_8 = re.compile(r"8-bit height map x ([0-9.eE+-]+) m, camera ([0-9.eE+-]+) m")
_READ_KEYS = ("depth_scale", "height_scale", "camera_height")


def _depth_read_options(doc: dict) -> dict:
    """The :func:`gentlegrasp.depthio.read_depth` options a detect output's depth was read
    with: its ``depth_read`` (numbers only), or, in older outputs, those its ``depth_kind``
    names (an integer image's scale, an 8-bit height map's scale and camera height)."""
    rec = doc.get("depth_read")
    if isinstance(rec, dict):
        out = {}
        for k, v in rec.items():
            if k in _READ_KEYS and isinstance(v, (int, float)) and not isinstance(v, bool):
                if isinstance(v, int) and not is_finite_number(v):  # an edited 400-digit int
                    raise UserError(f"depth_read.{k}: {number_text(v)}: too large")
                out[k] = float(v)
        return out
    kind = str(doc.get("depth_kind", ""))
    try:
        if m := _KIND_8.search(kind):
            return {"height_scale": float(m.group(1)), "camera_height": float(m.group(2))}
        if m := _KIND_INT.search(kind):
            return {"depth_scale": float(m.group(1))}
    except ValueError:
        pass
    return {}


def _detect_depth(
    root: Path, doc: dict, H: int, W: int
) -> tuple[np.ndarray | None, str, Path | None]:
    """The depth a detect output was made from, re-read from its ``depth_file`` as detect read
    it, or None and why not (not found, unreadable now, another size); and the file tried
    (:func:`_find_input`)."""
    from ..depthio import file_stat, read_depth

    recorded = str(doc.get("depth_file") or "")
    src, escaped = _find_input(root, recorded) if recorded else (None, None)
    if escaped is not None:
        return (
            None,
            f"the depth input {recorded} resolves to {escaped}, outside {root}: not read (a "
            "relative depth_file is looked up in the output folder only)",
            None,
        )
    if src is None:
        where = "" if Path(recorded).is_absolute() else f" in {root} (looked up there only)"
        return None, f"the depth input {recorded or '(none recorded)'} was not found{where}", None
    stat = doc.get("depth_stat")
    if isinstance(stat, dict):  # detect recorded what the file was (older outputs: no check)
        now = file_stat(src)
        if now is None or now != {k: stat.get(k) for k in now}:
            return None, f"the depth input {src} changed since detect (size / mtime)", src
    try:
        depth, _ = read_depth(src, what="depth_file", **_depth_read_options(doc))
    except UserError as e:
        return None, f"the depth input cannot be read again ({' '.join(str(e).split())})", src
    if depth.shape != (H, W):
        h, w = depth.shape
        return None, f"the depth input {src} is {w}x{h}, not the recorded {W}x{H}", src
    return depth, f"depth from {src}", src


def _find_input(root: Path, recorded: str) -> tuple[Path | None, Path | None]:
    """The input file a detect output names, links resolved (the path the panel, ``outside``
    and ``view --host``'s warning show), or None; and, when none is read, the file a relative
    path resolved to outside the output folder (else None). An absolute path is taken as it is
    (detect records them so, and refuses inputs inside its output folder: the file lies
    outside it); a relative one (older outputs recorded the path as given) in the output
    folder only, ``root / path`` then ``root / name``, and only where it resolves inside it:
    not ``../x.png`` nor a link in the folder leading out of it (review 18 D3: older outputs'
    paths were relative to detect's folder, so ``..`` now meets another folder's file). Never
    in the current folder: that is wherever ``view`` was started, not where detect ran, and an
    unrelated file of the same name there was read (review 16 D7)."""
    p = Path(recorded)
    if p.is_absolute():
        return (p.resolve(), None) if p.is_file() else (None, None)
    escaped = None
    for cand in (root / p, root / p.name):
        if cand.is_file():
            real = cand.resolve()
            if _inside(root, real):
                return real, None
            escaped = escaped or real
    return None, escaped


def _read_image(path: Path, flags: int) -> np.ndarray | None:
    """A picture / depth file of a detect output, or None when it cannot be read or decoded (the
    scene then falls back as its note says). Never passes the name to OpenCV: see
    :func:`gentlegrasp.io.decode_image`."""
    from ..depthio import MAX_IMAGE_FILE_BYTES
    from ..io import decode_image

    try:
        if path.stat().st_size > MAX_IMAGE_FILE_BYTES:
            return None
        return decode_image(path.read_bytes(), flags)
    except OSError:
        return None


def load_detect(root: Path) -> Scene:
    """A detect output as a scene (see the module docstring)."""
    from pydantic import ValidationError

    from ..config import GripperConfig
    from ..types import CameraIntrinsics
    from .files import _Candidate, _read_json_object, _schema_error

    cj = root / "candidates.json"
    doc = _read_json_object(cj)
    if doc.get("format") != "gentlegrasp.candidates/1":
        raise UserError(
            f"{cj}: not a gentlegrasp detect output (format {doc.get('format')!r:.60}; "
            "expected 'gentlegrasp.candidates/1')"
        )
    try:
        cands = [_Candidate.model_validate(c).model_dump() for c in doc.get("candidates", [])]
        gcfg = GripperConfig.model_validate(doc.get("gripper") or {})
    except ValidationError as e:
        raise _schema_error(cj, e) from None
    if "intrinsics" not in doc:
        raise UserError(
            f"{cj}: no 'intrinsics' (a detect output records the camera's width, height, fx, "
            "fy, cx, cy)"
        )
    try:  # null or [] is said as such (review 42 D8: `or {}` made it "missing key 'width'")
        K = CameraIntrinsics.from_dict(doc["intrinsics"])
    except ValueError as e:  # naming the key (review 41 D6: no int() / float() of its own)
        raise UserError(f"{cj}: intrinsics: {e}") from None
    H, W = K.height, K.width
    check_pixels(cj, "intrinsics", W, H)  # before a picture is resized or a plane drawn to it
    rgb, pic_note = _detect_picture(root, H, W)
    depth, note, src = _detect_depth(root, doc, H, W)
    outside = (
        (str(src),) if depth is not None and src is not None and not _inside(root, src) else ()
    )
    if depth is None:
        z = float(np.median([c["depth_m"] for c in cands])) if cands else 0.5
        depth = np.full((H, W), z, np.float32)
        note = (
            f"{note}: the candidates are shown above a flat image plane at {z:.3f} m textured "
            "with grasps.png"
        )
    if rgb is None:  # no usable picture: grey by height (near is light), as an evaluation's
        rgb = grey_by_height(depth)
    stiff, stiff_note = _detect_stiffness(root, doc, H, W)
    note = "  \n".join(n for n in (note, pic_note, stiff_note) if n)
    Km = np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1]], float)
    # detect knows no camera pose: a camera looking straight down, the candidates posed from
    # their camera-frame pose (or pixel) in that world, so that up is up in the viewer
    T = topdown_camera(depth)
    for c in cands:
        P = _finite_matrix(c.get("pose_cam"))
        if P is not None and P.shape == (4, 4):
            c["pose_world"] = (T @ P).tolist()
        else:
            ang = float(np.radians(c["angle_deg"]))
            c["pose_world"] = pose_from_pixel(c["row"], c["col"], ang, c["depth_m"], Km, T).tolist()
    arrays = {"rgb": rgb, "depth": depth, "K": Km, "size": np.array([W, H]), "T_world_cam": T}
    if stiff is not None:
        arrays["stiffness"] = stiff
    result = {"candidates": cands, "outcome": None, **{k: doc.get(k) for k in ("scorer",)}}
    gripper = GripperSpec(**gcfg.model_dump())
    label = str(doc.get("scorer") or "detect")
    return Scene("detect", arrays, gripper, {label: Pick(label, result)}, note, outside)


def check_pixels(where: Path, key: str, W: int, H: int) -> None:
    """UserError unless a ``W`` x ``H`` image is at most the 8 MP that ``detect`` reads and
    writes (:data:`gentlegrasp.depthio.MAX_PIXELS`): the size an edited file names is checked
    before an image of it is allocated."""
    from ..depthio import MAX_PIXELS

    if W * H > MAX_PIXELS:
        raise UserError(
            f"{where}: {key}: {number_text(W)}x{number_text(H)} is above the "
            f"{MAX_PIXELS // 2**20} MP ({MAX_PIXELS} pixels) that detect writes; expected at most that"
        )


def _finite_matrix(v: Any) -> np.ndarray | None:
    """``v`` as a float array when it is a list of lists of finite numbers, else None (a huge
    int, NaN, a string: the caller falls back as for a missing value)."""
    if not isinstance(v, list) or not all(isinstance(r, list) for r in v):
        return None
    if not all(is_finite_number(x) for r in v for x in r):
        return None
    try:
        return np.asarray(v, float)
    except ValueError:  # ragged rows
        return None


def _detect_picture(root: Path, H: int, W: int) -> tuple[np.ndarray | None, str]:
    """``grasps.png`` as (H, W, 3) RGB colours of the depth's pixels (detect draws it an integer
    factor larger than the depth: it is shrunk back, averaging each block), or None and a note
    saying why not (missing, unreadable, not the depth's aspect ratio)."""
    import cv2

    pic = root / "grasps.png"
    if not pic.is_file() or not _inside(root, pic):
        return None, "no grasps.png: the points are grey by height"
    img = _read_image(pic, cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3:
        return None, "grasps.png cannot be read (not a PNG picture): the points are grey by height"
    h, w = img.shape[:2]
    if abs(h * W - w * H) > max(h, w):  # not the depth's aspect ratio, within a pixel
        return None, (
            f"grasps.png is {w} x {h}, not the depth's {W} x {H} (or a multiple): "
            "the points are grey by height"
        )
    if (h, w) != (H, W):
        shrink = h > H or w > W
        img = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), ""


def _detect_stiffness(
    root: Path, doc: dict[str, Any], H: int, W: int
) -> tuple[np.ndarray | None, str]:
    """The estimated map detect wrote (``stiffness.npy``, (H, W) in [0, 1], no pickles; only the
    file in the opened folder), or None and a note when candidates.json names one that is
    missing or broken (none named and none there: no note)."""
    from numpy.lib import format as npy

    from ..depthio import MAX_IMAGE_FILE_BYTES

    f = root / "stiffness.npy"
    named = bool(doc.get("stiffness_npy"))
    if not f.is_file() or not _inside(root, f):
        return None, "candidates.json names stiffness.npy, but it is not here" if named else ""
    why = f"expected a ({H}, {W}) float array, the depth's size"
    try:
        if f.stat().st_size > MAX_IMAGE_FILE_BYTES:
            raise ValueError("too large")
        with f.open("rb") as fh:
            version = npy.read_magic(fh)
            read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
            shape, _, dtype = read(fh)
            if tuple(shape) != (H, W) or dtype.kind not in "fiu":
                raise ValueError(f"{dtype} {tuple(shape)}")
        S = np.load(f, allow_pickle=False).astype(np.float32)
    except (OSError, ValueError, EOFError) as e:
        return None, f"stiffness.npy is not used ({e}; {why})"
    S[~np.isfinite(S)] = np.nan
    return S, f"estimated stiffness: stiffness.npy ({doc.get('stiffness_source') or 'detect'})"


def grey_by_height(depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 grey of a depth image: near (high) is light, the 1st-99th percentile
    of the valid depths on 220 to 70; invalid pixels 60."""
    ok = np.isfinite(depth) & (depth > 0)
    if ok.any():
        lo, hi = np.percentile(depth[ok], [1, 99])
        g = 220 - 150 * np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
        rgb = np.where(ok, np.nan_to_num(g), 60).astype(np.uint8)
    else:
        rgb = np.full(depth.shape, 160, np.uint8)
    return np.repeat(rgb[..., None], 3, axis=2)


def topdown_camera(depth: np.ndarray) -> np.ndarray:
    """(4, 4) T_world_cam of a camera looking straight down (image x = world x, image y =
    world -y) at the height of the 99th percentile of the finite ``depth`` (metres), so that
    the farthest surface (the table) lies near z = 0 and up is +z."""
    v = depth[np.isfinite(depth) & (depth > 0)]
    h = float(np.percentile(v, 99)) if v.size else 0.5
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = h
    return T


def pose_from_pixel(
    row: float, col: float, angle: float, depth: float, K: np.ndarray, T_world_cam: np.ndarray
) -> np.ndarray:
    """(4, 4) world pose of a top-down grasp at pixel (row, col): origin the back-projection of
    the pixel at camera depth ``depth`` (the fingertip level, m), z = the camera's optical axis
    (approach), x = the closing direction (cos angle, sin angle, 0) in the camera frame (angle
    from image +x towards +y, radians), y = z x x (the convention of ``GraspCandidate``)."""
    c, s = np.cos(angle), np.sin(angle)
    P = np.eye(4)
    P[:3, 0] = (c, s, 0.0)
    P[:3, 1] = (-s, c, 0.0)
    P[:3, 2] = (0.0, 0.0, 1.0)
    P[:3, 3] = ((col - K[0, 2]) / K[0, 0] * depth, (row - K[1, 2]) / K[1, 1] * depth, depth)
    return T_world_cam @ P


EVAL_FORMAT = "gentlegrasp.evaluate/1"


def _number(v: Any) -> float | None:
    """``v`` as a float when it is a finite number (not a bool, nor an int beyond float
    range), else None."""
    return finite_float(v)


def _eval_outcome(a: dict[str, Any], force: float | None = None) -> dict[str, Any]:
    """An attempt record's outcome in ``GraspOutcome.to_dict`` keys (mm -> m); ``force``: the
    grip force of every execution of the evaluation (its manifest's ``args.force``, N)."""

    def m(key: str) -> float | None:
        v = finite_float(a.get(key))
        return v / 1000 if v is not None else None

    return {
        "success": a.get("success"),
        "reason": a.get("reason"),
        "item_name": a.get("item"),
        "l_c_m": m("l_c_mm"),
        "l_g_m": m("l_g_mm"),
        "predicted_closure_m": m("predicted_closure_mm"),
        "deformation_rate_pct": a.get("deformation_rate_pct"),
        "slip_close_m": m("slip_close_mm"),
        "slip_lift_m": m("slip_lift_mm"),
        "slipped": a.get("slipped"),
        "dropped": a.get("dropped"),
        "force_n": force,
    }


def _eval_frame(npz: Path | None, fallback: tuple[int, int, float]) -> tuple[dict, str]:
    """Arrays of an evaluation scene's ``NNNNNN.npz`` (depth, fx, segmentation, stiffness_gt,
    est__ESTIMATOR maps) in ``frame.npz`` keys, or a flat plane of the ``fallback`` (H, W, fx)
    camera when there is none; and a note for the panel."""
    from ..depthio import MAX_PIXELS
    from .files import _npz_headers

    arrays: dict[str, np.ndarray] = {}
    note = ""
    if npz is not None:
        for name, (shape, dtype) in _npz_headers(npz).items():
            if dtype.hasobject:
                raise UserError(f"{npz}: array {name!r} holds Python objects (not loaded)")
            n = int(np.prod(shape, dtype=object))  # no int64 wrap of a forged header's sizes
            if n > (1 if name == "depth" else 3) * MAX_PIXELS:
                raise UserError(
                    f"{npz}: array {name!r} of shape {shape} is too large (a depth image of at "
                    f"most {MAX_PIXELS} pixels, the 8 MP that detect and evaluate write)"
                )
        try:
            with np.load(npz, allow_pickle=False) as z:
                raw = {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001 - any decoding failure is a broken file
            raise UserError(f"{npz}: unreadable ({type(e).__name__}: {e})") from None
        d = raw.get("depth")
        if d is None or d.ndim != 2 or "fx" not in raw:
            raise UserError(f"{npz}: expected arrays 'depth' (H, W) and 'fx' (the focal length)")
        H, W = d.shape
        fx = float(raw["fx"])
        arrays["depth"] = d.astype(np.float32)
        for k in ("segmentation", "stiffness_gt"):
            if k in raw and raw[k].shape == (H, W):
                arrays[k] = raw[k]
        est = sorted(k for k in raw if k.startswith("est__") and raw[k].shape == (H, W))
        for k in est:  # every estimator's map (the mean of stiffness of its picks' grasps)
            arrays[k] = raw[k].astype(np.float32)
        if est:
            pick = "est__pix2stiffness" if "est__pix2stiffness" in est else est[0]
            arrays["stiffness"] = arrays[pick]
            others = [e[5:] for e in est if e != pick]
            note = f"estimated stiffness shown: {pick[5:]}" + (
                f" (also kept: {', '.join(others)})" if others else ""
            )
    else:
        H, W, fx = fallback
        note = (
            "no frame was kept for this scene (an evaluation keeps the first scenes' frames): "
            "the grasps are drawn above a flat plane at their median depth"
        )
    K = np.array([[fx, 0, (W - 1) / 2], [0, fx, (H - 1) / 2], [0, 0, 1]], float)
    if "depth" not in arrays:
        arrays["depth"] = np.full((H, W), np.nan, np.float32)
    arrays.update(
        rgb=grey_by_height(arrays["depth"]), K=K, size=np.array([W, H]), T_world_cam=np.eye(4)
    )
    return arrays, note


def _eval_scene(
    name: str,
    sj: Path,
    npz: Path | None,
    fallback: tuple[int, int, float],
    force: float | None = None,
    oracle: tuple[frozenset[str], frozenset[str]] = (frozenset(), frozenset()),
) -> Scene:
    """One evaluation scene: a pick per scorer x estimator (``SCORER / ESTIMATOR``) whose
    candidates are its attempts in order, each with its outcome (executed at ``force`` N) and
    the values the evaluation recorded for it (``recorded``: the mean of stiffness on the true
    map; ``oracle``: the labels of the scorers / estimators handed the ground truth, marked
    ``(oracle)`` in the pick's label as the tables mark them); the frame from ``npz`` when kept (in clutter mode: the episode's first capture, so an
    attempt after the first is marked with its ``attempt`` number)."""
    from .files import _read_json_object

    doc = _read_json_object(sj)
    attempts = doc.get("attempts")
    if not isinstance(attempts, list):
        raise UserError(f"{sj}: attempts: expected a list of attempt records")
    arrays, note = _eval_frame(npz, fallback)
    depths = []
    for a in attempts:
        g = a.get("grasp") if isinstance(a, dict) else None
        if isinstance(g, dict) and (z := finite_float(g.get("depth_m"))) is not None:
            depths.append(z)
    d = arrays["depth"]
    if not np.isfinite(d).any():  # flat plane just below the grasps
        d[:] = (float(np.median(depths)) if depths else 0.5) + 0.02
    T = topdown_camera(d)
    arrays["T_world_cam"] = T
    K = arrays["K"]
    picks: dict[str, Pick] = {}
    counts: dict[tuple[str, str], int] = {}
    for k, a in enumerate(attempts):
        g = a.get("grasp") if isinstance(a, dict) else None
        where = f"{sj}: attempts[{k}]"
        try:
            row, col = int(g["row"]), int(g["col"])
            if max(abs(row), abs(col)) > MAX_PIXEL_INDEX:
                raise ValueError("a pixel beyond any image")
            ang = float(np.radians(float(g["angle_deg"])))
            opening, depth, score = (
                float(g["opening_mm"]) / 1000,
                float(g["depth_m"]),
                float(g["score"]),
            )
        except (TypeError, KeyError, ValueError, OverflowError):  # Overflow: a 400-digit int
            if isinstance(a, dict) and a.get("grasp") is None:
                continue  # no grasp was found: nothing to draw
            raise UserError(
                f"{where}.grasp: expected row, col, angle_deg, opening_mm, depth_m and score"
            ) from None
        if not all(np.isfinite([ang, opening, depth, score])):
            raise UserError(f"{where}.grasp: expected finite numbers")
        pair = (str(a.get("scorer", "?")), str(a.get("estimator", "?")))
        counts[pair] = counts.get(pair, 0) + 1
        label = " / ".join(oracle_label(x, x in o) for x, o in zip(pair, oracle, strict=True))
        cand = {
            "row": row,
            "col": col,
            "angle_rad": ang % np.pi,
            "angle_deg": float(np.degrees(ang % np.pi)),
            "opening_m": opening,
            "depth_m": depth,
            "score": score,
            "pose_world": pose_from_pixel(row, col, ang, depth, K, T).tolist(),
            "info": {},  # the evaluation keeps no scorer info
            "estimator": pair[1],
            "attempt": a.get("attempt") if isinstance(a.get("attempt"), int) else None,
            # eqs 13-14 on the true map, as the evaluation computed it on the attempt's capture
            "recorded": {
                "mean_of_stiffness_true": _number(a.get("mean_of_stiffness")),
                "by": f"scenes/{sj.name}",
            },
        }
        # one pick per scorer x estimator; its "ranks" are its attempts in order (clutter:
        # the picks one after the other; the kept frame shows the scene before the first)
        res = picks.setdefault(label, Pick(label, {"candidates": [], "outcomes": []})).result
        res["candidates"].append(cand)
        res["outcomes"].append(_eval_outcome(a, force))
    items = doc.get("items")
    head = f"scene {doc.get('scene', name)}" + (
        f": {', '.join(map(str, items))}" if isinstance(items, list) and items else ""
    )
    if any(len(p.result["candidates"]) > 1 for p in picks.values()):
        note += (
            "  \n" if note else ""
        ) + "ranks of a scorer = its attempts in order (each after the previous pick)"
    if npz is not None and any(
        (c.get("attempt") or 0) > 0 for p in picks.values() for c in p.result["candidates"]
    ):
        note += (
            "  \nthe cloud and maps are the first capture, before any pick (the evaluation "
            "keeps no later capture): attempts after the first were planned on later captures"
        )
    return Scene(name, arrays, GripperSpec(), picks, head + (f"  \n{note}" if note else ""))


def open_evaluation(root: Path) -> Collection:
    """An evaluation folder (``manifest.json`` + ``scenes/NNNNNN.json``), one scene each."""
    from .files import _read_json_object

    man = _read_json_object(root / "manifest.json")
    if man.get("format") != EVAL_FORMAT:
        raise UserError(
            f"{root / 'manifest.json'}: not an evaluation manifest (format "
            f"{man.get('format')!r:.60}; expected {EVAL_FORMAT!r})"
        )
    sdir = root / "scenes"
    jsons = sorted(p for p in sdir.glob("[0-9]*.json") if p.is_file() and _inside(root, p))[
        :MAX_SCENES
    ]
    if not jsons:
        raise UserError(f"{sdir}: no scene (NNNNNN.json) yet; the evaluation has not finished one")
    npzs = {p.stem: p for p in sdir.glob("[0-9]*.npz") if p.is_file() and _inside(root, p)}
    args = man.get("args")
    force = _number(args.get("force")) if isinstance(args, dict) else None
    fallback = (256, 256, 256.0)
    for p in sorted(npzs.values())[:1]:  # the camera of a kept frame, for scenes without one
        from .files import _npz_headers

        h = _npz_headers(p)
        if "depth" in h and len(h["depth"][0]) == 2:
            with np.load(p, allow_pickle=False) as z:
                fx = float(z["fx"]) if "fx" in z.files else float(h["depth"][0][1])
            fallback = (*h["depth"][0], fx)
            check_pixels(p, "array 'depth'", fallback[1], fallback[0])  # before a plane of it
    names, loaders = [], {}
    stages = man.get("stages") if isinstance(man.get("stages"), dict) else {}
    oracle = tuple(
        frozenset(
            s["label"]
            for s in (stages.get(kind) if isinstance(stages.get(kind), list) else [])
            if isinstance(s, dict) and s.get("oracle") is True and isinstance(s.get("label"), str)
        )
        for kind in ("scorers", "estimators")
    )
    for p in jsons:
        name = p.stem + (" (frame)" if p.stem in npzs else "")
        names.append(name)
        loaders[name] = functools.partial(
            _eval_scene, name, p, npzs.get(p.stem), fallback, force, oracle
        )
    return Collection("evaluation", root, names, loaders)
