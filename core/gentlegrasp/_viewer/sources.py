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
  re-read from the recorded input file when it is a 16-bit PNG still found there, else the
  candidates are shown above a flat image plane textured with ``grasps.png``.

Only files inside the opened folder are read (symlinks leading out of it are skipped), except
the detect input depth file that ``candidates.json`` names.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..types import GripperSpec

#: Most scenes a collection lists.
MAX_SCENES = 10000

USAGE = (
    "expected the --out folder of `gentlegrasp run` (result.json + frame.npz), `demo` "
    "(demo.json + scenes/), `detect` (candidates.json) or an evaluation folder (subfolders "
    "holding result.json + frame.npz)"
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
        raise UserError(f"{root}: not a folder; {USAGE}")
    if (root / "result.json").exists() or (root / "frame.npz").exists():
        entry = [(root.name or "run", root / "result.json", root / "frame.npz")]
        col = Collection(
            "run",
            root,
            [root.name or "run"],
            {root.name or "run": lambda: _run_scene(root.name or "run", entry)},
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
    else:
        col = open_collection(root)
    col.scene(col.names[0])
    return col


_KIND_16 = re.compile(r"16-bit depth x ([0-9.eE+-]+) m")


def _find_input(root: Path, recorded: str) -> Path | None:
    p = Path(recorded)
    for cand in [p] if p.is_absolute() else [Path.cwd() / p, root / p, root / p.name]:
        if cand.is_file():
            return cand
    return None


def load_detect(root: Path) -> Scene:
    """A detect output as a scene (see the module docstring)."""
    import cv2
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
    try:
        K = CameraIntrinsics.from_dict(doc.get("intrinsics") or {})
    except (ValueError, TypeError) as e:
        raise UserError(f"{cj}: intrinsics: {e}") from None
    H, W = K.height, K.width
    pic = root / "grasps.png"
    rgb = None
    if pic.is_file() and _inside(root, pic):
        img = cv2.imread(str(pic), cv2.IMREAD_COLOR)
        if img is not None and img.shape[:2] == (H, W):
            rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if rgb is None:
        rgb = np.full((H, W, 3), 160, np.uint8)
    depth, note = None, ""
    m = _KIND_16.search(str(doc.get("depth_kind", "")))
    src = _find_input(root, str(doc.get("depth_file", ""))) if doc.get("depth_file") else None
    if m and src is not None:
        raw = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)
        if raw is not None and raw.shape == (H, W) and raw.dtype == np.uint16:
            depth = raw.astype(np.float32) * np.float32(float(m.group(1)))
            depth[raw == 0] = np.nan
            note = f"depth from {src}"
    if depth is None:
        z = float(np.median([c["depth_m"] for c in cands])) if cands else 0.5
        depth = np.full((H, W), z, np.float32)
        note = (
            "the depth input was not found (or is not a 16-bit PNG): the candidates are shown "
            f"above a flat image plane at {z:.3f} m textured with grasps.png"
        )
    arrays = {
        "rgb": rgb,
        "depth": depth,
        "K": np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1]], float),
        "size": np.array([W, H]),
        "T_world_cam": np.eye(4),
    }
    result = {"candidates": cands, "outcome": None, **{k: doc.get(k) for k in ("scorer",)}}
    gripper = GripperSpec(**gcfg.model_dump())
    label = str(doc.get("scorer") or "detect")
    return Scene("detect", arrays, gripper, {label: Pick(label, result)}, note)
