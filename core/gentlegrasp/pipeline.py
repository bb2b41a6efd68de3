"""The pipeline: backend.reset -> sensor.capture -> preprocess -> estimator -> scorer -> execute.

Without a backend (``backend: {type: none}``, perception only) ``reset`` and ``execute`` are
skipped and the sensor (e.g. ``files``) captures with ``backend=None``; :attr:`Pipeline.num_frames`
says how many frames such a sensor replays.

It talks to the Protocols of :mod:`gentlegrasp.protocols` only and builds every stage by name
through the plugin registry, so any plugin can stand in for any stage. Every call into a stage is
wrapped: an exception or a wrongly typed return value becomes a one-line :class:`StageError`
naming the stage, the registered name, the plugin and its distribution.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import check_positive
from .config import PipelineConfig, check_scene_file, clip
from .depthio import write_depth_png
from .errors import BackendFault, ConfigError, StageError, UserError
from .io import (
    _abspath,
    _existing_folder,
    _realpath,
    atomic_write_bytes,
    atomic_write_text,
    check_replaceable,
    output_folder,
    write_png,
)
from .plugins import Registration, Registry, get_registry
from .preprocess import inpaint_depth
from .protocols import (
    Backend,
    GraspScorer,
    Sensor,
    StiffnessEstimator,
    missing_members,
    unsatisfied,
)
from .truth import GROUND_TRUTH, is_oracle, seen_truth, withheld, withheld_hint, withhold_truth
from .types import (
    Frame,
    GraspCandidate,
    GraspOutcome,
    GripperSpec,
    SceneSpec,
    SceneState,
    StiffnessMap,
    grasp_pose_cam,
    json_problem,
)

__all__ = [
    "STAGES",
    "Pipeline",
    "PipelineResult",
    "POSE_TOL_DEG",
    "POSE_TOL_M",
    "POSE_TOL_PX",
    "StageCalls",
    "StageError",
    "build_checked",
    "build_stage",
    "check_out_dir",
    "stage_who",
]

#: The steps of :meth:`Pipeline.run`, in order (``estimate`` / ``execute`` may be skipped).
STAGES = ("reset", "capture", "preprocess", "estimate", "score", "execute")

#: Exceptions from a stage that point at its input (options, files, data): exit status 2.
_USER_SIDE = (UserError, ValueError, OSError)

#: What a stage's factory or call may raise that the core reports as the stage's failure
#: (:func:`_stage_failure`): any exception, and ``SystemExit`` too (review 29: a plugin's
#: ``sys.exit(0)`` ended ``run`` and ``evaluate`` silently with exit status 0, which a script
#: takes for success). ``KeyboardInterrupt`` and :class:`~gentlegrasp.errors.Terminated` pass:
#: the command reports ``interrupted`` / ``terminated``.
STAGE_FAILURES = (Exception, SystemExit)


#: Files that mark a folder as an earlier output of `gentlegrasp run` (replaced as a whole).
RUN_MARKERS = ("result.json", "frame_000/result.json")
#: The files `gentlegrasp run` writes into OUT (and, for a recorded sequence, into each
#: OUT/frame_NNN/): a rerun replaces OUT only when it holds nothing else (see
#: :func:`gentlegrasp.io.check_replaceable`).
RUN_FILES = (
    "result.json",
    "frame.npz",
    "depth_mm.png",
    "intrinsics.json",
    "rgb.png",
    "depth.png",
    "stiffness.png",
    "stiffness_gt.png",
    "grasps.png",
    "overview.png",
)
#: ``frame_NNN`` (``f"frame_{i:03d}"``): 3 to 7 digits and nothing else, so that a copy the
#: user made (``frame_000 (copy)/``, ``frame_001_best/``) is not taken for the command's own.
_FRAME_DIRS = tuple("frame_" + "[0-9]" * k for k in range(3, 8))
RUN_OWNS = RUN_FILES + tuple(f"{d}/{n}" for d in _FRAME_DIRS for n in RUN_FILES)


#: Words of a stage-option name that say its value is a path (``checkpoint``, ``cache_dir``,
#: ``mesh_file``...): only such options (and those the plugin declares as paths) are inputs.
_PATH_WORDS = frozenset(
    {
        "path", "paths", "file", "files", "folder", "folders", "dir", "dirs", "directory",
        "load", "checkpoint", "ckpt", "weights", "mesh", "meshes",
    }
)  # fmt: skip
#: The plugin family of each stage of a pipeline config (a demo config's ``compare``: scorers).
_STAGE_FAMILIES = {
    "backend": "backends",
    "sensor": "sensors",
    "estimator": "stiffness_estimators",
    "scorer": "grasp_scorers",
}


def _declares_path(tp: Any) -> bool:
    """Whether the type annotation ``tp`` is, or holds (``Path | None``, ``list[Path]``), a
    ``pathlib`` path type."""
    import typing
    from pathlib import PurePath

    if isinstance(tp, type) and issubclass(tp, PurePath):
        return True
    return any(_declares_path(a) for a in typing.get_args(tp))


def _path_option(name: Any, field: Any = None) -> bool:
    """Whether the option ``name`` (with ``field``, the plugin's pydantic field, if known) holds
    paths: its name has a word of :data:`_PATH_WORDS`, or the field is typed ``Path`` or marked
    ``json_schema_extra={"path": True}``."""
    import re

    if set(re.split(r"[\W_]+", str(name).lower())) & _PATH_WORDS:
        return True
    if field is None:
        return False
    extra = getattr(field, "json_schema_extra", None)
    if isinstance(extra, dict) and extra.get("path"):
        return True
    return _declares_path(getattr(field, "annotation", None))


def _stage_fields(family: str, stage: Any) -> dict[str, Any]:
    """The pydantic fields of the plugin that ``stage`` names ({} when it is unknown)."""
    try:
        from .plugins import get_registry

        model = get_registry().get(family, stage.type).config
        return dict(model.model_fields) if model is not None else {}
    except Exception:  # an unknown plugin is reported when the pipeline is built
        return {}


def _path_strings(v: Any, key: str) -> Iterator[tuple[str, str]]:
    """Every non-blank string in a path option's value ``v`` (nested in dicts and lists), with
    its key path (``files[0]``, ``paths.rgb``)."""
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _path_strings(x, f"{key}.{k}")
    elif isinstance(v, list | tuple):
        for i, x in enumerate(v):
            yield from _path_strings(x, f"{key}[{i}]")
    elif isinstance(v, str) and v.strip() and "\0" not in v:
        yield key, v


def path_option_values(
    options: Any, fields: dict[str, Any], prefix: str = ""
) -> Iterator[tuple[str, str]]:
    """``(key path, string)`` of every path in a stage's ``options`` (the plugin's pydantic
    ``fields``, {} if unknown): the values of the options that are paths by declaration
    (:func:`_path_option`), also in nested mappings, never a choice such as ``mode: clutter``
    that happens to name a folder in the working folder."""
    if not isinstance(options, dict):
        return
    for k, v in options.items():
        key = f"{prefix}{k}"
        if _path_option(k, fields.get(k) if isinstance(k, str) else None):
            yield from _path_strings(v, key)
        elif isinstance(v, dict):
            yield from path_option_values(v, {}, key + ".")
        elif isinstance(v, list | tuple):
            for i, x in enumerate(v):
                yield from path_option_values(x, {}, f"{key}[{i}].")


def path_option_extra(key: str, fields: dict[str, Any]) -> dict[str, Any]:
    """The ``json_schema_extra`` dict of the plugin's pydantic field (in ``fields``) that the
    path option at ``key`` belongs to (a key path of :func:`path_option_values`: its first
    name is the option); {} when it declares none."""
    import re

    extra = getattr(fields.get(re.split(r"[.\[]", key, maxsplit=1)[0]), "json_schema_extra", None)
    return extra if isinstance(extra, dict) else {}


def glob_option(key: str, fields: dict[str, Any]) -> bool:
    """Whether the path option at ``key`` holds glob patterns: its field is marked
    ``json_schema_extra={"path": True, "glob": True}`` (:func:`path_option_extra`), as the
    ``files`` sensor's ``depth`` is. Any other path is literal, ``[``, ``*`` and ``?``
    included."""
    return path_option_extra(key, fields).get("glob") is True


def config_inputs(cfg: Any) -> list[str]:
    """The paths that a pipeline (or demo) config names and that exist (files, folders, the
    files a glob pattern matches), e.g. a ``files`` sensor's recordings, a checkpoint or
    ``scene.load``: the inputs that must not lie inside the output folder, which is replaced as
    a whole. Only options that are paths by declaration count (:func:`path_option_values`);
    a value is a glob pattern only for an option declared one (:func:`glob_option`)."""
    import glob

    found: list[str] = []

    def take(v: Any, pattern: bool = False) -> None:
        for _, s in _path_strings(v, ""):
            p = os.path.expanduser(s)
            try:
                if os.path.lexists(p):
                    found.append(p)
                if pattern and any(ch in s for ch in "*?["):
                    found.extend(glob.glob(p, recursive=True)[:10000])
            except (OSError, ValueError):
                pass

    stages = [(f, getattr(cfg, k, None)) for k, f in _STAGE_FAMILIES.items()]
    stages += [("grasp_scorers", s) for s in (getattr(cfg, "compare", None) or {}).values()]
    for family, stage in stages:
        if stage is not None:  # the options, not the type names: "fge" is no file
            fields = _stage_fields(family, stage)
            for key, v in path_option_values(stage.options, fields):
                take(v, glob_option(key, fields))
    scene = getattr(cfg, "scene", None)
    take(getattr(scene, "load", None))
    return found


def check_out_dir(
    out: str | Path,
    *,
    option: str = "--out",
    replaces: Sequence[str] | None = None,
    owns: Sequence[str] = (),
    inputs: Sequence[str | Path | None] = (),
) -> Path:
    """Fail early (before any simulation) when ``out`` cannot become an output folder: it is an
    existing file, lies under a file, or its nearest existing folder is not writable. With
    ``replaces`` (marker files; the output is built next to ``out`` and swapped in, see
    :func:`gentlegrasp.io.output_folder`) the parent must be writable and ``out`` must pass
    :func:`gentlegrasp.io.check_replaceable`: an existing non-empty ``out`` is an earlier output
    holding one of the markers and nothing but what the command writes (``owns``), none of
    ``inputs`` lies inside it and it is not the current folder. Creates nothing."""
    if str(out).strip() == "":
        raise UserError(f"{option}: empty path; expected an output folder (new or existing)")
    out = Path(out)
    _abspath(out, option)  # a relative path in a deleted current folder: one line
    anc = out
    try:
        if out.exists() and not out.is_dir():
            raise UserError(f"{option} {out}: exists and is not a folder")
        anc = out if out.exists() or out.is_symlink() else out.parent
        if replaces is not None and out.exists() and not os.path.ismount(out):  # built next to it
            anc = Path(_realpath(out, option)).parent
        anc = _existing_folder(anc, out, option)  # a broken link on the way: one line
        if not anc.is_dir():
            raise UserError(f"{option} {out}: {anc} is a file, not a folder")
        # ".tmp": a temporary entry (`io.is_temporary`), which listings of a run folder pass
        # over (another rank of the same torchrun checks the same --out at the same moment)
        probe = tempfile.mkdtemp(prefix=".gentlegrasp-write-test-", suffix=".tmp", dir=anc)
        os.rmdir(probe)
    except OSError as exc:
        raise UserError(
            f"{option} {clip(str(out))}: cannot write in {clip(str(anc))} "
            f"({exc.strerror or exc}); choose a writable folder"
        ) from None
    if replaces is not None:
        check_replaceable(out, replaces, owns=owns, inputs=inputs, option=option)
    return out


@dataclass
class PipelineResult:
    """Everything one run produced."""

    scene: SceneState | None
    frame: Frame
    frame_preprocessed: Frame
    stiffness: StiffnessMap | None
    candidates: list[GraspCandidate]
    outcome: GraspOutcome | None
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def chosen(self) -> GraspCandidate | None:
        return self.candidates[0] if self.candidates else None

    def to_dict(self, *, top_k: int = 5) -> dict[str, Any]:
        return {
            "format": "gentlegrasp.result/1",
            "scene": self.scene.to_dict() if self.scene is not None else None,
            "num_candidates": len(self.candidates),
            "candidates": [c.to_dict() for c in self.candidates[:top_k]],
            "chosen": self.chosen.to_dict() if self.chosen else None,
            "outcome": self.outcome.to_dict() if self.outcome else None,
            "timings_s": self.timings_s,
            "frame_meta": self.frame.meta,
        }


#: Value types a stage builds from its own numbers (not read from the user's files): a
#: ``ValueError`` raised while one of them is built inside a stage call is a bad return value
#: (exit status 1, like a wrong type or shape), not bad input. A sensor's ``Frame`` too
#: (review 17: a float64 depth built in ``capture()`` was exit 2 without the hint): a sensor
#: that reads the user's files checks them before it builds the Frame, as ``files`` does
#: (``read_depth`` / ``read_rgb`` and the intrinsics' size, exit 2 naming the file).
_RETURNED_TYPES = (Frame, StiffnessMap, GraspCandidate, GraspOutcome)


def _built_invalid(exc: BaseException) -> bool:
    """Whether ``exc`` was raised by the validation of a :data:`_RETURNED_TYPES` value (its
    traceback passes through that class's ``__post_init__``)."""
    codes = {cls.__post_init__.__code__ for cls in _RETURNED_TYPES}
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code in codes:
            return True
        tb = tb.tb_next
    return False


def _wrote_read_only(exc: BaseException) -> bool:
    """Whether ``exc`` is numpy's refusal of a write into a read-only array (one a stage was
    handed: :meth:`StageCalls.given`, :func:`handed_map`)."""
    return isinstance(exc, ValueError) and "read-only" in str(exc)


def _stage_failure(who: str, step: str, exc: BaseException) -> StageError:
    wrote = _wrote_read_only(exc)
    user_side = isinstance(exc, _USER_SIDE) and not (
        isinstance(exc, ValueError) and (wrote or _built_invalid(exc))
    )
    detail = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
    detail = detail.rstrip(": ") or type(exc).__name__  # sys.exit(): "SystemExit", no colon
    detail = " ".join(detail.split())  # one line
    hint = "" if user_side else " (a bug in the plugin? GENTLEGRASP_TRACEBACK=1 shows where)"
    if wrote:
        hint += (
            " (the arrays a stage is handed are read-only: copy before writing; docs/plugins.md)"
        )
    return StageError(
        f"{who} failed in {step}: {clip(detail, 400)}{hint}", exit_code=2 if user_side else 1
    )


#: How far a candidate's ``pose_world`` may lie from the grasp its own image fields give
#: (``frame.T_world_cam @ grasp_pose_cam(col, row, angle, depth, frame)``) where a backend
#: executes it: the origins within ``POSE_TOL_M`` along the camera's optical axis (``depth``)
#: and ``POSE_TOL_M`` plus ``POSE_TOL_PX`` pixels' footprint at that depth across it
#: (``row``/``col`` are whole pixels, a scorer may pose a sub-pixel centre), the approach and
#: closing axes within ``POSE_TOL_DEG``. The bundled scorers stay within 0.69 px across (at
#: most 0.71 from rounding to the pixel), below 1e-13 mm along and 1.2e-6 degrees (docs/plugins.md).
POSE_TOL_M = 0.002
POSE_TOL_PX = 1.0
POSE_TOL_DEG = 1.0
_EYE3 = np.eye(3)


def _plain_pose(pose: Any) -> Any:
    """A float64 ndarray pose as a plain, read-only ``np.ndarray`` copy of its buffer (the
    values ``np.asarray`` hands a backend, whatever a subclass's ``__getitem__`` shows);
    anything else unchanged, for the candidate's own check to refuse."""
    if not isinstance(pose, np.ndarray) or pose.dtype != np.float64:
        return pose
    plain = np.array(pose, dtype=np.float64)  # subok=False: a base-class array of its own
    plain.setflags(write=False)
    return plain


def _plain_candidate(c: GraspCandidate) -> GraspCandidate:
    """A :class:`GraspCandidate` (not a subclass) with ``c``'s fields, each read once, and its
    poses as :func:`_plain_pose` copies; built by the constructor, so its checks run again."""
    return GraspCandidate(
        row=c.row,
        col=c.col,
        angle=c.angle,
        opening=c.opening,
        depth=c.depth,
        score=c.score,
        pose_cam=_plain_pose(c.pose_cam),
        pose_world=_plain_pose(c.pose_world),
        info=c.info,
    )


def _xyz(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"


_FAMILY_KIND = {
    "backends": "backend",
    "sensors": "sensor",
    "stiffness_estimators": "estimator",
    "grasp_scorers": "scorer",
}


def stage_who(entry: Registration, registry: Registry, label: str | None = None) -> str:
    """How error messages name a stage: ``scorer 'highest' (plugin mine (gentlegrasp-mine
    0.1.0))``, as ``gentlegrasp run`` does; with ``label`` (e.g. ``"--scorer s_raise"``, the
    command-line name of a stage whose label differs from its type) that label first."""
    kind = _FAMILY_KIND.get(entry.family, entry.family)
    who = f"{kind} {entry.name!r} ({registry.describe(entry)})"
    return f"{label}: {who}" if label else who


def build_stage(
    entry: Registration, options: dict[str, Any] | None, *, who: str, where: str
) -> Any:
    """``entry.build(options)``: invalid options stay the :class:`ConfigError` naming ``where``;
    anything the factory raises becomes the :class:`StageError` of :func:`_stage_failure`
    (``WHO failed in its factory: ...``)."""
    try:
        return entry.build(options, where=where)
    except ConfigError:
        raise
    except STAGE_FAILURES as exc:  # reported with the plugin's name
        raise _stage_failure(who, "its factory", exc) from exc


def build_checked(
    entry: Registration, options: dict[str, Any] | None, proto: type, *, who: str, where: str
) -> Any:
    """:func:`build_stage`, then the object checked against ``proto``: one that does not
    satisfy it is the :func:`unsatisfied` error listing the missing members."""
    obj = build_stage(entry, options, who=who, where=where)
    if not isinstance(obj, proto):
        built = f"the factory built {type(obj).__name__}"
        raise unsatisfied(who, built, proto, missing_members(proto, obj))
    return obj


def handed_map(stiffness: StiffnessMap | None) -> StiffnessMap | None:
    """The stiffness map as a scorer is handed it: ``values`` a read-only view
    (:meth:`StiffnessMap.read_only`), so a scorer cannot change it for the next one."""
    return None if stiffness is None else stiffness.read_only()


class StageCalls:
    """The calls into stages and the checks of what they return, one implementation for
    ``gentlegrasp run`` (:class:`Pipeline`), ``evaluate grasps``, ``detect`` and ``demo``.

    ``who`` maps a key (``"scorer"``, or ``("scorer", label)`` where several stages of a kind
    run) to the stage's name for messages (:func:`stage_who`). Every failure is a one-line
    :class:`StageError` naming the stage and its plugin: an exception raised in the call exits
    with 2 when it points at the input (``ValueError``, ``OSError``, a user error) and 1
    otherwise; a bad return value (wrong type, a stiffness map of the wrong shape or with NaN,
    a candidate whose fields no longer pass their checks, with an opening wider than the
    gripper's ``max_opening`` or its centre outside the image, or, where it may be executed,
    without ``pose_world`` or with one that is not the grasp of its own
    ``row``/``col``/``angle``/``depth``) exits with 1.
    """

    def __init__(self, who: dict[Any, str] | None = None) -> None:
        self.who: dict[Any, str] = who if who is not None else {}
        #: Per key, the ground-truth fields of a Frame its stage is handed
        #: (:func:`gentlegrasp.truth.seen_truth`); a key without an entry: all of them if the
        #: stage object says ``needs_ground_truth = True``, else none.
        self.truth: dict[Any, tuple[str, ...]] = {}
        self._hidden: dict[Any, tuple[str, ...]] = {}  # withheld from each key's last call

    def sees(self, key: Any, stage: Any = None) -> tuple[str, ...]:
        """The ground-truth fields the stage of ``key`` (the object ``stage``) is handed."""
        sees = self.truth.get(key)
        if sees is None:
            sees = GROUND_TRUTH if getattr(stage, "needs_ground_truth", False) is True else ()
        return sees

    def given(self, key: Any, frame: Frame, stage: Any = None) -> Frame:
        """``frame`` as the stage of ``key`` is handed it: the ground truth it does not see
        (:meth:`sees`) set to None, the answer's meta keys dropped for a stage that is not an
        oracle (:func:`gentlegrasp.truth.withhold_truth`), its arrays read-only views
        (:meth:`Frame.read_only`: a write into them raises, the core's frame stays as it was)."""
        sees = self.sees(key, stage)
        self._hidden[key] = withheld(frame, sees)
        return withhold_truth(frame, sees).read_only()

    def name(self, key: Any) -> str:
        if key in self.who:
            return self.who[key]
        return f"{key[0]} {key[1]!r}" if isinstance(key, tuple) else str(key)

    def call(self, key: Any, step: str, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """``fn(*args, **kw)``; its failure becomes a StageError naming the stage."""
        try:
            return fn(*args, **kw)
        except StageError:
            raise
        except BackendFault as fault:  # the backend this stage called failed: name it
            raise self.backend_fault(key, step, fault) from (fault.cause or fault)
        except STAGE_FAILURES as exc:  # reported with the plugin's name
            raise self.failure(key, step, exc) from exc

    def failure(self, key: Any, step: str, exc: BaseException) -> StageError:
        """The error for ``exc`` raised in ``step`` of the stage of ``key``
        (:func:`_stage_failure`, with the hint of the ground truth it was not handed)."""
        err = _stage_failure(self.name(key), step, exc)
        hint = withheld_hint(self._hidden.get(key, ()), exc)
        if hint:
            err.args = (f"{err} ({hint})",)
        return err

    def backend_fault(self, key: Any, step: str, fault: BackendFault) -> StageError:
        """The error for a :class:`~gentlegrasp.errors.BackendFault` raised in ``step`` of the
        stage of ``key``: named for the backend (key ``"backend"``) and its plugin, a raised
        cause by :func:`_stage_failure`'s rules, a bad return value exit 1."""
        where = f"called in {step} of {self.name(key)}"
        if fault.cause is not None:
            err = _stage_failure(self.name("backend"), fault.step, fault.cause)
            err.args = (f"{err} ({where})",)
            return err
        return self.bad_return("backend", f"{fault.message} ({where})")

    def bad_return(self, key: Any, what: str) -> StageError:
        return StageError(f"{self.name(key)}: {what}", exit_code=1)

    def expect(self, key: Any, step: str, value: Any, kind: type | tuple[type, ...]) -> Any:
        if not isinstance(value, kind):
            names = (
                " or ".join(k.__name__ for k in kind) if isinstance(kind, tuple) else kind.__name__
            )
            raise self.bad_return(key, f"{step} returned {type(value).__name__}, expected {names}")
        if isinstance(value, Frame):  # its checks again: a field set after construction
            try:
                value.__post_init__()
            except ValueError as exc:
                raise self.bad_return(
                    key, f"{step} returned a Frame that fails its checks: {exc}"
                ) from None
        if isinstance(value, GraspOutcome):  # written into result.json / attempts.jsonl
            problem = json_problem(value.info, "GraspOutcome.info")
            if problem:
                raise self.bad_return(key, f"{step} returned an outcome with {problem}")
        return value

    def check_map(self, key: Any, stiffness: Any, frame: Frame) -> StiffnessMap:
        """What ``estimate(frame)`` returned: a StiffnessMap of the frame's shape."""
        self.expect(key, "estimate()", stiffness, StiffnessMap)
        if stiffness.shape != frame.shape:
            raise self.bad_return(
                key,
                f"estimate() returned a {stiffness.shape} stiffness map for a {frame.shape} frame",
            )
        return stiffness

    def check_candidates(
        self,
        key: Any,
        cands: Any,
        frame: Frame,
        *,
        executed: bool = True,
        gripper: GripperSpec | None = None,
    ) -> list[GraspCandidate]:
        """What ``score(frame, ...)`` returned: a list (or tuple) of GraspCandidates, each
        passing its own checks again (finite ``score``, ``angle`` in [0, pi), positive
        ``opening``, valid poses: a field set after construction, e.g. with
        ``object.__setattr__``, is caught here) with a positive finite ``depth``, an ``info``
        dict that is strict JSON (:func:`gentlegrasp.types.json_problem`: no NaN, no set), an
        ``opening`` no wider than ``gripper.max_opening`` (where the ``gripper`` is given), its
        pixel centre inside the image, a ``pose_cam`` (where given) and, when a backend may
        execute it (``executed``; not in a perception-only ``run`` or in ``detect``), a
        ``pose_world`` that is the grasp of its image fields (:meth:`check_pose_world`).

        Returns plain copies (:func:`_plain_candidate`): a :class:`GraspCandidate` whose poses
        are read-only float64 arrays of their own, so the pose checked here is the one a
        backend executes: an ``ndarray`` subclass that shows other values than its buffer, or
        a write into the scorer's array after ``score()`` returned, changes nothing."""
        self.expect(key, "score()", cands, (list, tuple))
        H, W = frame.shape
        out: list[GraspCandidate] = []
        for i, c in enumerate(cands):
            self.expect(key, "score()", c, GraspCandidate)
            try:  # the constructor's checks, however the object was built or changed since
                c = _plain_candidate(c)
                check_positive("GraspCandidate.depth", float(c.depth))
                if not isinstance(c.info, dict):
                    raise ValueError(
                        f"GraspCandidate.info: expected a dict, got {type(c.info).__name__}"
                    )
                problem = json_problem(c.info, "GraspCandidate.info")
                if problem is not None:
                    raise ValueError(problem)
            except (TypeError, ValueError) as exc:
                detail = " ".join(str(exc).split())
                raise self.bad_return(
                    key, f"score() returned candidate {i} with an invalid field: {detail}"
                ) from None
            if gripper is not None and not c.opening <= gripper.max_opening + 1e-9:
                raise self.bad_return(
                    key,
                    f"score() returned candidate {i} with opening {1000 * float(c.opening):.1f} "
                    f"mm, wider than the gripper's max_opening {1000 * gripper.max_opening:.1f} "
                    "mm (the fingers open no wider; plan within gripper.max_opening)",
                )
            if executed and c.pose_world is None:
                raise self.bad_return(
                    key,
                    f"score() returned candidate {i} without pose_world; every candidate needs "
                    "its world pose (T = gentlegrasp.grasp_pose_cam(col, row, angle, depth, "
                    "frame); pose_world = frame.T_world_cam @ T)",
                )
            ok = all(
                isinstance(v, int | float | np.integer | np.floating) and math.isfinite(v)
                for v in (c.row, c.col)
            )
            if not (ok and 0 <= c.row < H and 0 <= c.col < W):
                raise self.bad_return(
                    key,
                    f"score() returned candidate {i} centred at pixel (row {c.row!r}, col "
                    f"{c.col!r}), outside the {H} x {W} image (rows 0-{H - 1}, columns "
                    f"0-{W - 1})",
                )
            if c.pose_cam is not None or (executed and c.pose_world is not None):
                self.check_pose_world(key, i, c, frame, executed=executed)
            out.append(c)
        return out

    def check_pose_world(
        self, key: Any, i: int, c: GraspCandidate, frame: Frame, *, executed: bool = True
    ) -> None:
        """Candidate ``i``'s ``pose_world`` (what a backend executes; checked where
        ``executed``) and ``pose_cam`` (where given: what ``detect`` writes and the viewer
        draws; review 29) are the grasp that its ``row``/``col``/``angle``/``depth``
        describe (what the metrics measure): ``grasp_pose_cam(col, row, angle, depth,
        frame)``, in the world ``frame.T_world_cam @`` it, within :data:`POSE_TOL_M`,
        :data:`POSE_TOL_PX` and :data:`POSE_TOL_DEG` (the closing axis as a line: a parallel
        gripper turned by pi closes the same way)."""
        cam = grasp_pose_cam(c.col, c.row, c.angle, c.depth, frame)
        if executed and c.pose_world is not None:
            want = frame.T_world_cam @ cam
            R = frame.T_world_cam[:3, :3]
            self._check_pose(key, i, c, frame, "pose_world", c.pose_world, want, R)
        if c.pose_cam is not None:
            self._check_pose(key, i, c, frame, "pose_cam", c.pose_cam, cam, _EYE3)

    def _check_pose(
        self,
        key: Any,
        i: int,
        c: GraspCandidate,
        frame: Frame,
        field: str,
        got: np.ndarray,
        want: np.ndarray,
        R: np.ndarray,
    ) -> None:
        """The check of :meth:`check_pose_world` for one pose ``field``: ``got`` against
        ``want``, in a frame whose rotation from the camera's is ``R``."""
        K = frame.intrinsics
        across_tol = POSE_TOL_M + POSE_TOL_PX * float(c.depth) / min(K.fx, K.fy)
        off = R.T @ (got[:3, 3] - want[:3, 3])  # in the camera frame
        across, along = math.hypot(off[0], off[1]), abs(float(off[2]))
        approach = math.degrees(math.acos(max(-1.0, min(1.0, float(got[:3, 2] @ want[:3, 2])))))
        closing = math.degrees(math.acos(min(1.0, abs(float(got[:3, 0] @ want[:3, 0])))))
        if (
            across <= across_tol
            and along <= POSE_TOL_M
            and approach <= POSE_TOL_DEG
            and closing <= POSE_TOL_DEG
        ):
            return
        how = "" if field == "pose_cam" else "frame.T_world_cam @ "
        raise self.bad_return(
            key,
            f"score() returned candidate {i} whose {field} (origin {_xyz(got[:3, 3])} m) is "
            f"not the grasp of its row {c.row}, col {c.col}, angle {float(c.angle):.4f}, depth "
            f"{float(c.depth):.4f} (origin {_xyz(want[:3, 3])} m): {1000 * across:.1f} mm "
            f"across and {1000 * along:.1f} mm along the optical axis, approach "
            f"{approach:.2f} deg, closing axis {closing:.2f} deg off; allowed {1000 * across_tol:.1f}"
            f" mm across ({1000 * POSE_TOL_M:g} mm + {POSE_TOL_PX:g} px at that depth), "
            f"{1000 * POSE_TOL_M:g} mm along, {POSE_TOL_DEG:g} deg ({field} = "
            f"{how}gentlegrasp.grasp_pose_cam(col, row, angle, depth, frame))",
        )

    def reset(self, key: Any, backend: Backend, scene: SceneSpec | SceneState) -> SceneState:
        """``backend.reset(scene)``, called and checked."""
        state = self.call(key, "backend.reset()", backend.reset, scene)
        return self.expect(key, "reset()", state, SceneState)

    def capture(self, key: Any, sensor: Sensor, backend: Backend | None) -> Frame:
        """``sensor.capture(backend)``, called and checked."""
        frame = self.call(key, "sensor.capture()", sensor.capture, backend)
        return self.expect(key, "capture()", frame, Frame)

    def estimate(self, key: Any, estimator: StiffnessEstimator, frame: Frame) -> StiffnessMap:
        """``estimator.estimate(frame)``, called and checked."""
        seen = self.given(key, frame, estimator)
        S = self.call(key, "estimator.estimate()", estimator.estimate, seen)
        return self.check_map(key, S, frame)

    def score(
        self,
        key: Any,
        scorer: GraspScorer,
        frame: Frame,
        stiffness: StiffnessMap | None,
        gripper: GripperSpec,
        *,
        executed: bool = True,
    ) -> list[GraspCandidate]:
        """``scorer.score(frame, stiffness, gripper)``, called and checked
        (:meth:`check_candidates`)."""
        seen = self.given(key, frame, scorer)
        S = handed_map(stiffness)
        cands = self.call(key, "scorer.score()", scorer.score, seen, S, gripper)
        return self.check_candidates(key, cands, frame, executed=executed, gripper=gripper)


def check_backend_gripper(gripper: GripperSpec, backend: Any, who: str, source: str) -> None:
    """Refuse (exit 2) a config ``gripper`` that opens wider than the gripper the backend
    executes with (its ``gripper`` attribute, a :class:`GripperSpec`; a backend without one is
    not checked): the backend would clip the opening while the scorers plan, and eqs 13-14
    measure, the config's."""
    own = getattr(backend, "gripper", None)
    if isinstance(own, GripperSpec) and gripper.max_opening > own.max_opening + 1e-9:
        raise ConfigError(
            f"{source}: gripper.max_opening: {gripper.max_opening:g} m is wider than the "
            f"gripper of {who}, which opens at most {own.max_opening:g} m; give at most "
            f"{own.max_opening:g} (or leave gripper.max_opening out)"
        )


def _who(section: str, type_: str, reg: Registry, entry: Registration) -> str:
    """How messages name a built stage: ``backend 'pybullet' (gentlegrasp-pybullet 0.1.0)``."""
    return f"{section} {type_!r} ({reg.describe(entry)})"


def _config_gripper(cfg: PipelineConfig, source: str) -> GripperSpec:
    try:
        return GripperSpec(**cfg.gripper.model_dump())
    except ValueError as exc:
        raise ConfigError(f"{source}: gripper: {exc}") from None


def check_declared_gripper(
    cfg: PipelineConfig,
    *,
    registry: Registry | None = None,
    source: str = "config",
    execute: bool | None = None,
) -> bool:
    """The config's ``gripper`` ranges, and where its backend executes grasps (``execute``;
    None: ``cfg.execute.enabled``, as :meth:`Pipeline.from_config` takes it) and the backend's
    factory declares its gripper (a ``gripper`` attribute), the width check of
    :func:`check_backend_gripper` against that declaration, building nothing. Returns whether
    that settles it: False where only the built backend can tell (a factory declaring no
    gripper), for :func:`check_config_gripper` or ``from_config`` to check once built."""
    gripper = _config_gripper(cfg, source)
    if cfg.backend is None or not (cfg.execute.enabled if execute is None else execute):
        return True
    reg = registry or get_registry()
    entry = reg.get("backends", cfg.backend.type, where=f"{source}: backend.type")
    if not isinstance(getattr(entry.factory, "gripper", None), GripperSpec):
        return False
    check_backend_gripper(
        gripper, entry.factory, _who("backend", cfg.backend.type, reg, entry), source
    )
    return True


def check_config_gripper(
    cfg: PipelineConfig, *, registry: Registry | None = None, source: str = "config"
) -> None:
    """The gripper check of :meth:`Pipeline.from_config` alone, for ``gentlegrasp validate``
    (review 22: it said ``ok`` for a gripper that ``run`` then refused): where the config's
    backend executes grasps, build the backend (no scene), refuse a ``gripper`` wider than its
    own (:func:`check_backend_gripper`, the same line) and close it.

    A backend whose factory declares the gripper (a ``gripper`` attribute, as the shipped
    backends' factories and every :class:`~gentlegrasp.world.simbase.SimBackend` class do) is
    checked against that declaration and not built; one that does not is not built either
    where its options say ``gui: true`` (review 27 D2: building opened a window, or on a
    headless machine ended the process silently; ``run`` still checks it once built)."""
    if check_declared_gripper(cfg, registry=registry, source=source):
        return
    reg = registry or get_registry()
    stage = cfg.backend
    if stage is None or (stage.options or {}).get("gui") is True:
        return
    entry = reg.get("backends", stage.type, where=f"{source}: backend.type")
    who = _who("backend", stage.type, reg, entry)
    backend = build_checked(entry, stage.options, Backend, who=who, where=f"{source}: backend")
    try:
        check_backend_gripper(_config_gripper(cfg, source), backend, who, source)
    finally:
        close = getattr(backend, "close", None)
        if callable(close):
            with contextlib.suppress(Exception):
                close()


class Pipeline:
    """A composed pipeline. Build with :meth:`from_config`; use as a context manager or call
    :meth:`close` to free the backend."""

    def __init__(
        self,
        *,
        backend: Backend | None,
        sensor: Sensor,
        estimator: StiffnessEstimator | None,
        scorer: GraspScorer,
        gripper: GripperSpec,
        config: PipelineConfig,
        who: dict[str, str] | None = None,
        source: str = "config",
    ) -> None:
        self.backend, self.sensor, self.estimator, self.scorer = backend, sensor, estimator, scorer
        self.gripper, self.config, self.source = gripper, config, source
        #: Per section, ``"section 'name' (plugin P (DIST VERSION))"`` for error messages (the
        #: demo adds its compared scorers under ``("compare", label)``).
        self.who: dict[Any, str] = dict(who or {})
        #: The stage calls and the checks of their returns (shared with the other commands).
        self.calls = StageCalls(self.who)

    @classmethod
    def from_config(
        cls,
        cfg: PipelineConfig,
        *,
        registry: Registry | None = None,
        source: str = "config",
        execute: bool | None = None,
    ) -> Pipeline:
        """Build the stages of ``cfg``. Where its backend executes grasps (``execute``; None:
        ``cfg.execute.enabled``), a ``gripper`` wider than the backend's is refused
        (:func:`check_backend_gripper`)."""
        reg = registry or get_registry()
        who: dict[str, str] = {}
        truth: dict[str, tuple[str, ...]] = {}
        built: list[Any] = []

        def build(section: str, family: str, proto: type) -> Any:
            stage = getattr(cfg, section)
            where = f"{source}: {section}"
            entry: Registration = reg.get(family, stage.type, where=f"{where}.type")
            who[section] = _who(section, stage.type, reg, entry)
            truth[section] = seen_truth(entry.factory, who[section], family, stage.options)
            obj = build_checked(entry, stage.options, proto, who=who[section], where=where)
            built.append(obj)
            return obj

        gripper = _config_gripper(cfg, source)
        try:
            estimator = (
                build("estimator", "stiffness_estimators", StiffnessEstimator)
                if cfg.estimator
                else None
            )
            scorer = build("scorer", "grasp_scorers", GraspScorer)
            sensor = build("sensor", "sensors", Sensor)
            backend = build("backend", "backends", Backend) if cfg.backend else None
            if backend is not None and (cfg.execute.enabled if execute is None else execute):
                check_backend_gripper(gripper, backend, who["backend"], source)
        except BaseException:
            for obj in built:  # free what was built (a backend may hold a simulator)
                close = getattr(obj, "close", None)
                if callable(close):
                    with contextlib.suppress(Exception):  # already failing
                        close()
            raise
        pipe = cls(
            backend=backend,
            sensor=sensor,
            estimator=estimator,
            scorer=scorer,
            gripper=gripper,
            config=cfg,
            who=who,
            source=source,
        )
        pipe.calls.truth.update(truth)
        return pipe

    @property
    def oracles(self) -> list[str]:
        """The sections (``estimator``, ``scorer``) handed the ground truth: oracles."""
        return [k for k, sees in self.handed.items() if is_oracle(tuple(sees))]

    @property
    def handed(self) -> dict[str, list[str]]:
        """Per section with a stage (``estimator``, ``scorer``), the ground-truth fields of a
        Frame that it is handed (:func:`gentlegrasp.truth.seen_truth`)."""
        stages = {"estimator": self.estimator, "scorer": self.scorer}
        return {k: list(self.calls.sees(k, st)) for k, st in stages.items() if st is not None}

    def __enter__(self) -> Pipeline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()

    @property
    def num_frames(self) -> int:
        """Frames one ``gentlegrasp run`` processes: a backend-free sensor's length (e.g. the
        ``files`` sensor's file count), else 1."""
        if self.backend is None and hasattr(self.sensor, "__len__"):
            return max(int(len(self.sensor)), 1)  # type: ignore[arg-type]
        return 1

    def scene_request(self) -> SceneSpec | SceneState:
        sc = self.config.scene
        if sc.load:
            return check_scene_file(sc.load, where=f"{self.source}: scene.load")
        return SceneSpec(
            mode=sc.mode,
            items=tuple(sc.items),
            split=sc.split,
            num_items=sc.num_items,
            seed=sc.seed,
        )

    def preprocess(self, frame: Frame) -> Frame:
        pp = self.config.preprocess
        if not pp.inpaint:
            return frame
        return frame.replace(depth=inpaint_depth(frame.depth, iterations=pp.inpaint_iterations))

    def run(
        self,
        *,
        execute: bool | None = None,
        progress: Callable[[str, float], None] | None = None,
        observe: Callable[[str, Any], None] | None = None,
    ) -> PipelineResult:
        """Run every stage once. ``progress(step, seconds)`` is called as each step of
        :data:`STAGES` finishes, then ``observe(step, value)`` with what the step returned
        (the scene state, frame, preprocessed frame, stiffness map, candidates, outcome), e.g.
        for ``gentlegrasp run --view``."""
        timings: dict[str, float] = {}

        def step(
            section: str,
            name: str,
            check: Callable[[Any], Any] | None,
            fn: Callable[..., Any],
            *args: Any,
            **kw: Any,
        ) -> Any:  # the call, its check (before anyone sees the value), timing and reports
            t = time.perf_counter()
            value = self.calls.call(section, name, fn, *args, **kw)
            if check is not None:
                value = check(value)
            key = _STEP_KEY[name]
            timings[key] = round(time.perf_counter() - t, 6)
            if progress is not None:
                progress(key, timings[key])
            if observe is not None:
                observe(key, value)
            return value

        calls = self.calls

        def expect(section: str, what: str, kind: type) -> Callable[[Any], Any]:
            return lambda value: calls.expect(section, what, value, kind)

        state = None
        if self.backend is not None:
            request, want = self.scene_request(), expect("backend", "reset()", SceneState)
            state = step("backend", "backend.reset()", want, self.backend.reset, request)
        want = expect("sensor", "capture()", Frame)
        frame = step("sensor", "sensor.capture()", want, self.sensor.capture, self.backend)
        frame_pp = step("preprocess", "preprocessing", None, self.preprocess, frame)
        stiffness = None
        if self.estimator is not None:
            stiffness = step(
                "estimator",
                "estimator.estimate()",
                lambda S: calls.check_map("estimator", S, frame),
                self.estimator.estimate,
                calls.given("estimator", frame_pp, self.estimator),
            )
        do_exec = self.config.execute.enabled if execute is None else execute
        do_exec = do_exec and self.backend is not None
        cands = step(
            "scorer",
            "scorer.score()",
            lambda cs: calls.check_candidates(
                "scorer", cs, frame_pp, executed=do_exec, gripper=self.gripper
            ),
            self.scorer.score,
            calls.given("scorer", frame_pp, self.scorer),
            handed_map(stiffness),
            self.gripper,
        )
        outcome = None
        if do_exec and cands:
            force = self.gripper.check_force(self.config.execute.force)
            outcome = step(
                "backend",
                "backend.execute()",
                expect("backend", "execute()", GraspOutcome),
                self.backend.execute,
                cands[0],
                force=force,
            )
        return PipelineResult(state, frame, frame_pp, stiffness, cands, outcome, timings)

    def write(self, result: PipelineResult, out_dir: str | Path) -> Path:
        """Write ``result.json``, ``frame.npz`` and pictures into ``out_dir``; returns the JSON
        path. The folder is built next to ``out_dir`` and replaces it in one swap
        (:func:`gentlegrasp.io.output_folder`), so a failure or an interrupt leaves no
        half-written output and a rerun no stale file of the earlier one."""
        inputs = config_inputs(self.config)
        out = check_out_dir(out_dir, replaces=RUN_MARKERS, owns=RUN_OWNS, inputs=inputs)
        with output_folder(out, markers=RUN_MARKERS, owns=RUN_OWNS, inputs=inputs) as tmp:
            self.write_into(result, tmp)
        return out / "result.json"

    def write_into(self, result: PipelineResult, out: Path) -> None:
        """Write the files of :meth:`write` into the (new) folder ``out`` as they are."""
        out.mkdir(parents=True, exist_ok=True)
        self._write_into(result, out)

    def _write_into(self, result: PipelineResult, out: Path) -> None:
        d = result.to_dict(top_k=self.config.output.top_k)
        d["config"] = self.config.model_dump(mode="json")
        d["oracle"] = self.oracles  # the stages handed the ground truth (docs/plugins.md)
        d["truth"] = self.handed  # and what of it each stage is handed
        if self.config.output.images:
            d["images"] = write_result_images(
                result, out, self.gripper, top_k=self.config.output.top_k
            )
        d["frame"] = "frame.npz"
        write_frame(out / "frame.npz", result.frame, result.stiffness)
        # the captured depth as a 16-bit PNG in mm and its camera intrinsics as the JSON
        # `--intrinsics` reads: `gentlegrasp detect --depth OUT/depth_mm.png --intrinsics
        # OUT/intrinsics.json --inpaint` takes the frame as it is (docs/fge.md §8)
        write_depth_png(out / "depth_mm.png", result.frame.depth)
        d["depth_mm"] = "depth_mm.png"
        K = result.frame.intrinsics.to_dict()
        atomic_write_text(out / "intrinsics.json", json.dumps(K, indent=1))
        d["intrinsics_json"] = "intrinsics.json"
        d["gripper"] = dataclasses.asdict(self.gripper)
        atomic_write_text(out / "result.json", json.dumps(d, indent=1))


_STEP_KEY = {
    "backend.reset()": "reset",
    "sensor.capture()": "capture",
    "preprocessing": "preprocess",
    "estimator.estimate()": "estimate",
    "scorer.score()": "score",
    "backend.execute()": "execute",
}


def frame_arrays(frame: Frame, stiffness: StiffnessMap | None = None) -> dict[str, np.ndarray]:
    """A frame's arrays (and the estimated stiffness) as :func:`write_frame` saves them:
    ``rgb``, ``depth`` (m, NaN missing), ``K`` (3x3), ``size`` (W, H), ``T_world_cam`` and, when
    present, ``segmentation``, ``stiffness_gt``, ``stiffness``."""
    arrays = {
        "rgb": frame.rgb,
        "depth": frame.depth,
        "K": frame.intrinsics.matrix,
        "size": np.array([frame.intrinsics.width, frame.intrinsics.height]),
        "T_world_cam": frame.T_world_cam,
    }
    for name in ("segmentation", "stiffness_gt"):
        if getattr(frame, name) is not None:
            arrays[name] = getattr(frame, name)
    if stiffness is not None:
        arrays["stiffness"] = stiffness.values
    return arrays


def write_frame(path: Path, frame: Frame, stiffness: StiffnessMap | None = None) -> None:
    """Save :func:`frame_arrays` as a plain ``.npz`` (no pickles)."""
    import io

    arrays = frame_arrays(frame, stiffness)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def px_per_m(frame: Frame, depth: float) -> float:
    """Image scale (pixels per metre) at camera depth ``depth``."""
    return float(frame.intrinsics.fx / max(depth, 1e-6))


def write_result_images(
    result: PipelineResult, out: Path, gripper: GripperSpec, *, top_k: int = 5
) -> dict[str, str]:
    from . import viz

    f = result.frame
    names: dict[str, str] = {}

    def put(name: str, img: np.ndarray) -> np.ndarray:
        write_png(out / f"{name}.png", img)
        names[name] = f"{name}.png"
        return img

    rgb = put("rgb", f.rgb)
    depth = put("depth", viz.colorize_depth(f.depth))
    panels, titles = [rgb, depth], ["RGB", f"depth ({f.meta.get('sensor', 'sensor')})"]
    if result.stiffness is not None:
        panels.append(
            put(
                "stiffness",
                viz.colorize_stiffness(
                    result.stiffness.values,
                    f.segmentation > 0 if f.segmentation is not None else None,
                ),
            )
        )
        titles.append(f"stiffness ({result.stiffness.source})")
    if f.stiffness_gt is not None:
        panels.append(put("stiffness_gt", viz.colorize_stiffness(f.stiffness_gt)))
        titles.append("stiffness (ground truth)")
    cands = result.candidates[:top_k]
    if cands:
        scales = [px_per_m(f, c.depth) for c in cands]
        g = viz.draw_grasps(
            viz.colorize_depth(result.frame_preprocessed.depth),
            cands,
            px_per_m=scales,
            finger_width=gripper.finger_width,
            finger_thickness=gripper.finger_thickness,
        )
        panels.append(put("grasps", g))
        titles.append("grasps (red = chosen)")
    put("overview", viz.panel_row(panels, titles))
    return names
