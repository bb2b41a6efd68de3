"""``gentlegrasp evaluate grasps``: scenes x scorers x estimators on one backend, resumable.

Layout of ``--out`` (``gentlegrasp.evaluate/1``)::

    manifest.json        the run's arguments, and per stage the plugin, its distribution
                         and version and the options with every default filled in; a folder
                         made with other arguments or other plugin versions is refused;
                         ``checks``: the stage checks its scenes were made under;
                         ``world_revision``: the outcome rules and physics they were made
                         under (:data:`gentlegrasp.world.outcome.WORLD_REVISION`)
    scenes/NNNNNN.json   one file per scene, written atomically when the scene is complete
    scenes/NNNNNN.npz    arrays of the Figure-6 sheet (first scenes only)
    attempts.jsonl       one record per attempt, in (scene, estimator, scorer, attempt) order
    summary.json/.md/.csv, figure8.png, figure6.png
    run.json             wall time of every invocation (the only file that depends on timing)

Every scene's seed is a function of ``(--seed, index)``; every (scorer, estimator) starts from
the same scene (and, in single mode, the same capture), so the comparison is paired. A run
killed at any moment (even SIGKILL) keeps its complete scenes; the same command continues, and
the summary does not depend on ``--workers`` or on interruptions.

Ctrl-C, SIGTERM or SIGHUP (to the evaluating process alone or to its whole group) end the
command within about a second, whatever a plugin is doing: the worker processes are ended and
waited for (no scene file is written after the command has ended), one line ``interrupted`` /
``terminated``, exit 130 / 143 (129), the finished scenes kept for a resume. The workers ignore
Ctrl-C (the evaluating process handles it for them) and die with the evaluating process, even
when it is SIGKILLed.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._progress import progress_bar
from .._workers import max_local_workers, usable_cpus, worker_pool
from ..errors import UserError
from ..io import (
    _terminate_raises,
    atomic_write_bytes,
    atomic_write_text,
    is_temporary,
    loads_json,
    out_lock,
    out_lock_file,
    write_failure,
)
from ..types import GripperSpec, SceneSpec
from ..validation import parse_error_text
from ._stages import StageSpec, input_hash_cache

__all__ = [
    "EVAL_FORMAT",
    "STAGE_CHECKS",
    "EvalArgs",
    "build_stages",
    "check_workers",
    "run_evaluation",
    "scene_seed",
]

EVAL_FORMAT = "gentlegrasp.evaluate/1"
#: The checks applied to what the stages return, recorded in the manifest as ``checks``:
#: 2 = a candidate's ``pose_world`` must be the grasp of its claimed pixel (checked and
#: executed as one read-only copy), the scores finite, the opening within the gripper's, eqs
#: 13-14 and the target item measured at the executed pose, the ground truth handed only to
#: stages that declare ``needs_ground_truth`` (and labelled oracle). A manifest without it
#: (1) was written before them: its records may hold what these checks refuse, so a resume
#: with a stage not bundled with gentlegrasp is refused (:func:`_check_old_checks`). Bump it
#: with every new check of a stage's results.
STAGE_CHECKS = 2
#: Scenes whose images are kept for the Figure-6 sheet.
FIGURE_SCENES = 4
_ALLOWED = {
    "manifest.json",
    "scenes",
    "attempts.jsonl",
    "summary.json",
    "summary.md",
    "summary.csv",
    "figure8.png",
    "figure6.png",
    "run.json",
}


def scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index``: a function of ``(seed, index)`` only."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


@dataclass(frozen=True)
class EvalArgs:
    """Everything that defines an evaluation run (``workers`` and ``out`` do not).

    Attributes:
        backend: the world.
        scorers, estimators: the compared stages; the first scorer is the reference of the
            paired win/tie/loss counts.
        mode: ``single`` (one item on the table per scene, one grasp) or ``clutter`` (a bin of
            ``num_items`` items, grasps until empty or ``cap`` attempts).
        scenes: number of scenes (single) or episodes' initial scenes (clutter).
        seed: seeds every scene (and the bootstrap).
        split: the catalog split items are drawn from.
        items: single mode: the items cycled over the scenes (default: all of ``split``);
            clutter: the bin's items (default: ``num_items`` drawn per scene).
        num_items: clutter: items per bin.
        cap: clutter: attempts per episode (default 3 x items).
        contact_source: contact images from ``segmentation`` or ``depth``.
        size: square image size of the SR305 capture, pixels.
        force: grip force, newtons.
        inpaint_iterations: depth inpainting iterations (0 = none).
    """

    backend: StageSpec
    scorers: tuple[StageSpec, ...]
    estimators: tuple[StageSpec, ...]
    mode: str = "single"
    scenes: int = 7
    seed: int = 0
    split: str = "unknown"
    items: tuple[str, ...] = ()
    num_items: int = 8
    cap: int = 24
    contact_source: str = "segmentation"
    size: int = 256
    force: float = 62.5
    inpaint_iterations: int = 100

    def identity(self) -> dict[str, Any]:
        """What must match for a resumed run to continue the same evaluation."""
        return {
            "backend": self.backend.to_dict(),
            "scorers": [s.to_dict() for s in self.scorers],
            "estimators": [e.to_dict() for e in self.estimators],
            "mode": self.mode,
            "scenes": self.scenes,
            "seed": self.seed,
            "split": self.split,
            "items": list(self.items),
            "num_items": self.num_items if self.mode == "clutter" else None,
            "cap": self.cap if self.mode == "clutter" else None,
            "contact_source": self.contact_source,
            "size": self.size,
            "force": self.force,
            "inpaint_iterations": self.inpaint_iterations,
        }

    def drawn_items(self) -> tuple[list[str], str]:
        """The catalog names the scenes draw from (single: the cycled items; clutter: the bin's
        ``--item`` list, else the split's items) and where they come from, for messages."""
        from ..world import item_names

        if self.items:
            return list(self.items), "--item"
        return item_names(self.split), f"--split {self.split}"

    def scene_spec(self, index: int) -> SceneSpec:
        """The initial scene of scene ``index``."""
        from ..world import item_names

        seed = scene_seed(self.seed, index)
        if self.mode == "single":
            names = list(self.items) or item_names(self.split)
            return SceneSpec(mode="table", items=(names[index % len(names)],), seed=seed)
        return SceneSpec(
            mode="bin", items=self.items, split=self.split, num_items=self.num_items, seed=seed
        )


# ---------------------------------------------------------------------------------- workers
_WORKER: dict[str, Any] = {}


def _limit_threads() -> int | None:
    """One intra-op thread for torch (if loaded): results then do not depend on the number of
    workers sharing the cores. Returns the previous count."""
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    return prev


def build_stages(args: EvalArgs):
    """The stages of ``args``, each named in errors as ``gentlegrasp run`` does (a label that
    differs from the type first: ``--scorer s_raise: scorer 'highest' (plugin mine (dist
    V))``); a factory's failure is that one-line :class:`StageError`."""
    from ..pipeline import StageCalls, build_checked, stage_who
    from ..plugins import get_registry
    from ..protocols import Backend, GraspScorer, Sensor, StiffnessEstimator
    from ..truth import seen_truth
    from ._episode import Stages
    from ._stages import stage_name

    reg = get_registry()
    calls = StageCalls()

    def make(family: str, st: StageSpec, proto: type, what: str, key: Any) -> Any:
        where = f"{what} {st.label}"
        entry = reg.get(family, st.type, where=where)
        named = stage_name(entry, reg, what, st.label) if what.startswith("--") else None
        who = calls.who[key] = named or stage_who(entry, reg)
        cs = args.contact_source
        calls.truth[key] = seen_truth(entry.factory, who, family, st.options, contact_source=cs)
        return build_checked(entry, st.options, proto, who=who, where=where)

    estimators = {
        e.label: make(
            "stiffness_estimators", e, StiffnessEstimator, "--estimator", ("estimator", e.label)
        )
        for e in args.estimators
    }
    # one scorer instance per (estimator, scorer) row, so that no state (a cached map: review
    # 10's `cacher` reused the oracle row's in the blind row) crosses rows
    row_scorers = {
        (e.label, s.label): make("grasp_scorers", s, GraspScorer, "--scorer", ("scorer", s.label))
        for e in args.estimators
        for s in args.scorers
    }
    scorers = {s.label: row_scorers[args.estimators[0].label, s.label] for s in args.scorers}
    factories = {s.label: reg.get("grasp_scorers", s.type).factory for s in args.scorers}
    backend = make("backends", args.backend, Backend, "--backend", "backend")

    def make_sensor(seed: int) -> Any:
        return make(
            "sensors",
            StageSpec("sr305", "sr305", {"width": args.size, "height": args.size, "seed": seed}),
            Sensor,
            "sensor",
            "sensor",
        )

    _WORKER["torch_threads"] = _limit_threads()
    return Stages(
        backend=backend,
        make_sensor=make_sensor,
        estimators=estimators,
        scorers=scorers,
        row_scorers=row_scorers,
        scorer_factories=factories,
        gripper=GripperSpec(),
        force=args.force,
        inpaint_iterations=args.inpaint_iterations,
        calls=calls,
    )


def _worker_init(args: EvalArgs) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    _WORKER["args"] = args
    try:
        _WORKER["stages"] = build_stages(args)
    except Exception as exc:  # noqa: BLE001 - raised by the first scene, as in one process
        _WORKER["init_error"] = exc  # (an initializer's exception only breaks the pool)


def _run_pool(
    args: EvalArgs, out: Path, todo: list[int], workers: int, advance: Any, ident: tuple[int, ...]
) -> int:
    """Evaluate the scenes ``todo`` in ``workers`` spawned processes; ``advance()`` after each.
    Returns the attempts run. On an interruption the workers are ended at once; on an error
    the queued scenes are cancelled and the running ones finish and are kept, as in
    ``generate`` (:func:`gentlegrasp._workers.worker_pool`)."""
    attempts = 0
    pool = worker_pool(workers, _worker_init, (args,), _run_scene, todo, str(out), ident)
    with pool as (_, futures):
        for f in as_completed(futures):
            try:
                attempts += f.result()[1]
            except BrokenProcessPool:
                raise UserError(
                    "evaluate grasps: a worker process died abruptly (killed, out of memory or "
                    "a simulator crash); the finished scenes are kept: run the same command "
                    "again to finish, with --workers 1 to see the scene's own error",
                    exit_code=1,  # not the input's fault
                ) from None
            advance()
    return attempts


def _scene_path(out: Path, index: int) -> Path:
    return out / "scenes" / f"{index:06d}.json"


def _folder_id(out: Path) -> tuple[int, ...]:
    """Which folders ``out`` and ``out/scenes`` are (device and inode of each); () where one
    is gone. The run writes into them only while they are the ones it started writing."""
    try:
        a, b = os.stat(out), os.stat(out / "scenes")
    except OSError:
        return ()
    return (a.st_dev, a.st_ino, b.st_dev, b.st_ino)


def _check_same_out(out: Path, ident: tuple[int, ...] | None) -> None:
    """Stop (one line, exit 1: not the arguments' fault) when ``out`` was moved away, deleted
    or replaced while the run worked (``ident``, :func:`_folder_id`, differs; None: no check),
    instead of writing the next file, which would make the folder anew at the old path: a
    scene or ``run.json`` there without the manifest or the finished scenes."""
    if ident is None or _folder_id(out) == ident:
        return
    raise UserError(
        f"--out {out}: moved or deleted while the command ran (it is no longer the folder the "
        "evaluation started writing); stopped, nothing more written: put the folder back and "
        "run the same command again to finish it",
        exit_code=1,
    )


def _done_scenes(out: Path, scenes: int) -> set[int]:
    """Indices below ``scenes`` whose scene file exists: one listing of ``scenes/``, so a
    resume costs what the folder holds, not one ``stat`` per asked-for scene."""
    try:
        names = os.listdir(out / "scenes")
    except (FileNotFoundError, NotADirectoryError):
        return set()
    done = set()
    for name in names:
        stem, _, ext = name.partition(".")
        if ext != "json" or not stem.isascii() or not stem.isdigit():
            continue
        i = int(stem)
        if i < scenes and _scene_path(out, i).name == name and (out / "scenes" / name).is_file():
            done.add(i)
    return done


def _read_done_scenes(out: Path, scenes: int) -> dict[int, dict[str, Any]]:
    """The records of the finished scenes below ``scenes`` (their figure images loaded once
    to check them); a damaged file is a one-line error naming it."""
    kept = {i: _read_scene(out, i) for i in sorted(_done_scenes(out, scenes))}
    for i in kept:
        npz = _scene_path(out, i).with_suffix(".npz")
        if i < FIGURE_SCENES and npz.exists():
            _load_scene_npz(npz)
        elif i < FIGURE_SCENES and kept[i]["attempts"]:  # its images were captured and written
            raise UserError(  # before the .json: deleted since (figure6 would lack the scene)
                f"{npz}: missing (the Figure-6 images of scene {i}, written with "
                f"{_scene_path(out, i).name}); delete {_scene_path(out, i)}, then run the same "
                f"command again to evaluate scene {i} anew"
            )
    return kept


def stiffness_blind(scorer: Any, factory: Any = None) -> bool:
    """Whether a clutter episode of ``scorer`` may be run once and reused for every estimator:
    only when the built scorer says ``ignores_stiffness = True`` and neither it nor its
    ``factory`` says ``needs_stiffness = True`` (a scorer that needs the map reads it, whatever
    flag it inherited: review 36 D1, ``stability`` inherited FGE's ``True`` and its blind and
    oracle rows were copies of the first estimator's episode)."""
    if getattr(scorer, "ignores_stiffness", False) is not True:
        return False
    return not any(getattr(x, "needs_stiffness", False) is True for x in (scorer, factory))


def _run_scene(index: int, out: str, ident: tuple[int, ...] | None = None) -> tuple[int, int]:
    """Evaluate scene ``index`` and write its file, into ``out`` while it is still the folder
    ``ident`` names (:func:`_check_same_out`); returns (index, attempts)."""
    from ._episode import run_clutter_episode, run_single_scene

    if "init_error" in _WORKER:
        raise _WORKER["init_error"]
    args: EvalArgs = _WORKER["args"]
    stages = _WORKER["stages"]
    spec = args.scene_spec(index)
    keep = index < FIGURE_SCENES
    t0 = time.perf_counter()
    images: dict[str, Any] = {}
    episodes: list[dict[str, Any]] = []
    if args.mode == "single":
        records, im = run_single_scene(stages, spec, keep_images=keep)
        images.update(im or {})
    else:
        records = []
        done: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {}
        for e in args.estimators:
            for s in args.scorers:
                if s.label in done:  # a stiffness-blind scorer: the same episode, reused
                    recs0, ep0 = done[s.label]
                    recs = [{**r, "estimator": e.label, "reused_outcome": True} for r in recs0]
                    ep = {**ep0, "estimator": e.label, "reused": True}
                    im = None
                else:
                    recs, ep, im = run_clutter_episode(
                        stages, spec, e.label, s.label, cap=args.cap, keep_images=keep
                    )
                    factory = stages.scorer_factories.get(s.label)
                    if stiffness_blind(stages.scorers[s.label], factory):
                        done[s.label] = (recs, ep)
                records += recs
                episodes.append({"scene": index, **ep})
                for k, v in (im or {}).items():
                    images.setdefault(k, v)
    common = {
        "scene": index,
        "seed": spec.seed,
        "mode": args.mode,
        "backend": args.backend.label,
    }
    records = [{**common, **r} for r in records]
    result = {
        "scene": index,
        "seed": spec.seed,
        "items": list(episodes[0]["initial"]) if episodes else list(spec.items),
        "attempts": records,
        "episodes": episodes,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    _check_same_out(Path(out), ident)
    if keep and images:
        import io

        buf = io.BytesIO()
        np.savez_compressed(buf, **{k.replace("/", "__"): np.asarray(v) for k, v in images.items()})
        atomic_write_bytes(_scene_path(Path(out), index).with_suffix(".npz"), buf.getvalue())
    atomic_write_text(_scene_path(Path(out), index), json.dumps(result, indent=1))
    return index, len(records)


def _ray_scene_files(index: int) -> tuple[int, dict[str, bytes]]:
    """Worker side of ``evaluate grasps --ray``: evaluate scene ``index`` with
    :func:`_run_scene` itself into a private temporary folder; returns (attempts, files)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="gentlegrasp-ray-") as tmp:
        _, attempts = _run_scene(index, tmp)
        d = Path(tmp) / "scenes"
        files = {
            p.name: p.read_bytes()
            for p in sorted(d.iterdir())
            if p.is_file() and not p.name.startswith(".")
        }
    return attempts, files


def _write_ray_scene(out: Path, files: dict[str, bytes], ident: tuple[int, ...]) -> None:
    """Driver side of ``evaluate grasps --ray``: write a returned scene, each file atomically,
    its ``.json`` (which marks the scene complete) last, while ``out`` is the folder ``ident``
    names."""
    _check_same_out(out, ident)
    for name in sorted(files, key=lambda n: (n.endswith(".json"), n)):
        if "/" in name or name.startswith("."):
            raise ValueError(f"unexpected scene file name {name!r} from a Ray worker")
        atomic_write_bytes(out / "scenes" / name, files[name])


def _close_ray_worker() -> None:
    """Close an ``evaluate`` Ray actor's backend."""
    import contextlib

    stages = _WORKER.pop("stages", None)
    if stages is not None:
        with contextlib.suppress(Exception):
            stages.backend.close()


# ---------------------------------------------------------------------------------- driver
#: Each stage field of :class:`EvalArgs`: its plugin family and command-line option.
_STAGE_ROLES = (
    ("backend", "backends", "--backend"),
    ("scorers", "grasp_scorers", "--scorer"),
    ("estimators", "stiffness_estimators", "--estimator"),
)


def manifest_stages(args: EvalArgs, out: Path | None = None) -> dict[str, Any]:
    """The manifest's ``stages``: per stage of ``args`` its :func:`stage_provenance` (plugin,
    distribution, version, resolved options, the ground truth it is handed, a scorer's or
    estimator's file inputs) as the registry gives it now. Nothing under the output folder
    ``out`` is part of an input's identity (``--out RUN/eval`` with the checkpoint RUN)."""
    from ..plugins import get_registry
    from ._stages import stage_provenance

    reg = get_registry()
    ex = () if out is None else (out, out_lock_file(out))  # the command's own files
    stages: dict[str, Any] = {}
    for key, family, _ in _STAGE_ROLES:
        value = getattr(args, key)
        cs = args.contact_source
        specs = [value] if isinstance(value, StageSpec) else value
        recs = [
            stage_provenance(st, family, reg, contact_source=cs, inputs=True, exclude=ex)
            for st in specs
        ]
        stages[key] = recs[0] if isinstance(value, StageSpec) else recs
    return stages


def _stage_change(have: Any, want: dict[str, Any]) -> str | None:
    """The first stage whose plugin (name, distribution, version) or resolved options differ
    between a manifest's ``stages`` (``have``) and now (``want``), in words; None if none."""
    from ..plugins import PluginRecord

    def made(p: dict[str, Any]) -> str:
        rec = PluginRecord(p.get("plugin"), p.get("distribution"), p.get("version"), module="")
        return f"plugin {rec.label}"

    if not isinstance(have, dict):
        return f"unreadable stages record {json.dumps(have)[:200]}"
    for key, _, option in _STAGE_ROLES:
        h, w = have.get(key), want[key]
        hs = [h] if isinstance(h, dict) else h
        ws = [w] if isinstance(w, dict) else w
        if not isinstance(hs, list) or len(hs) != len(ws):
            return f"{option}: the folder records {json.dumps(h)[:300]}"
        for a, b in zip(hs, ws, strict=True):
            who = f"{option} {b['label']} ({b['type']!r})"
            if not isinstance(a, dict):
                return f"{who}: the folder records {json.dumps(a)[:300]}"
            ident = ("plugin", "distribution", "version")
            if tuple(a.get(k) for k in ident) != tuple(b[k] for k in ident):
                return f"{who}: the folder's scenes were made with {made(a)}, now {made(b)}"
            ao, bo = a.get("options"), b["options"]
            change = _input_change(a["inputs"], _as_recorded(a, b)) if "inputs" in a else None
            if ao == bo and change:
                return f"{who}: {change}"
            if ao != bo:
                ao = ao if isinstance(ao, dict) else {}
                diffs = "; ".join(
                    f"{k}: folder has {json.dumps(ao.get(k))}, now {json.dumps(bo.get(k))}"
                    for k in sorted(set(ao) | set(bo))
                    if ao.get(k) != bo.get(k)
                )
                return (
                    f"{who}: its options resolve otherwise now ({diffs or 'unreadable record'}; "
                    "a changed default?)"
                )
    return None


def _as_recorded(have: dict[str, Any], want: dict[str, Any]) -> dict[str, Any]:
    """Today's stage record ``want``'s inputs less the default files (``"default": true``,
    :func:`~gentlegrasp.evaluation.stage_inputs`) that the manifest's record ``have`` does not
    name: a record from before they were identified resumes and gains them
    (:func:`_fill_default_inputs`)."""
    had = have.get("inputs")
    return {
        k: v
        for k, v in (want.get("inputs") or {}).items()
        if not (isinstance(v, dict) and v.get("default")) or (isinstance(had, dict) and k in had)
    }


def _describe_input(rec: Any) -> str:
    """An :func:`~gentlegrasp.evaluation.input_identity` record in words."""
    if not isinstance(rec, dict):
        return f"unreadable record {json.dumps(rec)[:100]}"
    what = [str(rec.get("kind"))]
    if rec.get("sha256"):
        what.append(f"sha256 {str(rec['sha256'])[:12]}")
    return f"{rec.get('path')} ({', '.join(what)})"


def _same_input(a: Any, b: Any) -> bool:
    """Whether two :func:`~gentlegrasp.evaluation.input_identity` records name the same input:
    equal, or both a plugin's default file (``"default": true``) with the same content
    wherever it is installed (a new clone or virtual environment moves it)."""
    if a == b:
        return True
    if isinstance(a, dict) and isinstance(b, dict) and a.get("default") and b.get("default"):
        return {**a, "path": None} == {**b, "path": None}
    return False


def _input_change(have: Any, want: dict[str, Any]) -> str | None:
    """The first file input (the option named) whose resolved path or content differs between
    a manifest's stage record (``have``) and now (``want``), in words; None if none does."""
    if not isinstance(have, dict):
        return f"the folder records its inputs as {json.dumps(have)[:200]}"
    for key in sorted(set(have) | set(want)):
        a, b = have.get(key), want.get(key)
        if _same_input(a, b):
            continue
        if a is None or b is None:
            return (
                f"its option {key} names a file input {'now' if a is None else 'no more'} "
                f"({_describe_input(b if a is None else a)})"
            )
        same_path = isinstance(a, dict) and a.get("path") == b.get("path")
        why = "its content changed" if same_path else "it resolves to another path"
        return (
            f"its input {key} is not the one the folder's scenes were made with ({why}: the "
            f"folder has {_describe_input(a)}, now {_describe_input(b)})"
        )
    return None


#: The command-line option of each :meth:`EvalArgs.identity` key, for messages (review 22: a
#: resume with another --bin-items said "num_items"); ``inpaint_iterations`` has none.
ARG_OPTIONS = {
    "backend": "--backend",
    "scorers": "--scorer",
    "estimators": "--estimator",
    "mode": "--mode",
    "scenes": "--scenes",
    "seed": "--seed",
    "split": "--split",
    "items": "--item",
    "num_items": "--bin-items",
    "cap": "--cap",
    "contact_source": "--contact-source",
    "size": "--size",
    "force": "--force",
}


def check_out_dir(out: Path, args: EvalArgs) -> None:
    """Refuse a folder that holds anything but an evaluation made with the same arguments and,
    where its manifest records them (manifests written before they were recorded do not, and
    resume on their arguments alone), the same plugin versions and resolved options. First the
    checks of every output folder (:func:`gentlegrasp.pipeline.check_out_dir`: a file, a broken
    link or an unwritable folder, one line)."""
    from ..pipeline import check_out_dir as check_output_folder

    check_output_folder(out)
    if not out.exists():
        return
    entries = {p.name for p in out.iterdir() if not is_temporary(p.name)}
    if not entries:
        return
    manifest = out / "manifest.json"
    if "manifest.json" not in entries:
        raise UserError(
            f"--out {out}: folder is not empty and holds no manifest.json "
            f"({', '.join(sorted(entries)[:5])}); choose a new or empty folder"
        )
    foreign = entries - _ALLOWED
    if foreign:
        raise UserError(f"--out {out}: holds foreign files: {', '.join(sorted(foreign))}")
    try:
        existing = loads_json(manifest.read_text())
    except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError, a duplicate key, digit limit
        raise UserError(f"{manifest}: corrupt manifest ({parse_error_text(e)})") from None
    if not isinstance(existing, dict) or existing.get("format") != EVAL_FORMAT:
        raise UserError(f"{manifest}: not a {EVAL_FORMAT} run")
    have, want = existing.get("args", {}), args.identity()
    diff = [k for k in want if have.get(k) != want[k]]
    if diff:
        desc = "; ".join(
            f"{ARG_OPTIONS.get(k, k)}: folder has {json.dumps(have.get(k))}, "
            f"command asks {json.dumps(want[k])}"
            for k in diff
        )
        raise UserError(
            f"--out {out}: holds an evaluation made with other arguments ({desc})"[:1500]
            + "; use another --out"
        )
    stages = manifest_stages(args, out)
    if "stages" in existing:
        change = _stage_change(existing["stages"], stages)
        if change is not None:
            raise UserError(
                f"--out {out}: {change}; resuming would mix the two in one summary. Start anew "
                f"with another --out (or delete {out}), or go back to what made it to finish it"
            )
    _check_world_revision(out, existing, args)
    _check_old_checks(out, existing, stages)
    _check_item_hashes(out, existing, args)


def _check_item_hashes(out: Path, existing: dict[str, Any], args: EvalArgs) -> None:
    """Refuse to resume a run whose drawn items changed since its first scenes (review 42 D4:
    ``items add --force`` between an interrupted run and its resume gave one summary of two
    items of one name): the manifest's ``item_hashes`` (:meth:`Item.content_hash` of each) and
    today's differ. A manifest without them (before review 42) resumes as before: nothing to
    compare. A folder with no scene or every scene done runs nothing, so mixes nothing."""
    from ..world.catalog import item_hashes, item_refusal

    if "item_hashes" not in existing:
        return
    done = len(_done_scenes(out, args.scenes))
    if done == 0 or done == args.scenes:
        return
    names, pool = args.drawn_items()
    refusal = item_refusal(existing["item_hashes"], item_hashes(names), pool=pool, into="summary")
    if refusal is not None:
        raise UserError(f"--out {out}: {refusal}")


def _has_scenes(out: Path) -> bool:
    """Whether ``out/scenes`` holds a scene file (a folder without one has nothing to re-use)."""
    return any((out / "scenes").glob("*.json"))


#: The revision of a manifest without ``world_revision``, in words: the gentlegrasps that did
#: not record it made revision 1 before review 38 and revision 2 after (review 42 D1).
_UNRECORDED = "gentlegrasp up to 2ca9cd4; revision 1 if the run began before a074d35, 2 after"


def _check_world_revision(out: Path, existing: dict[str, Any], args: EvalArgs) -> None:
    """Refuse to resume a folder whose scenes were made at another
    :data:`~gentlegrasp.world.outcome.WORLD_REVISION` (its manifest's ``world_revision``; none:
    not recorded, :data:`_UNRECORDED`): the same attempt run again may be labelled or measured
    otherwise, and the summary would mix the two (review 41 D1: a run begun before a074d35
    finished after it with rc 0). A folder without scene files resumes and records today's
    revision; a finished one (every asked-for scene's file there, nothing to run) is
    re-summarised as it is, with one warning line on stderr (review 42 D1)."""
    from ..world.outcome import WORLD_REVISION, WORLD_REVISION_CHANGES

    recorded = "world_revision" in existing
    have = existing.get("world_revision")
    if (type(have) is int and have == WORLD_REVISION) or not _has_scenes(out):
        return
    was = json.dumps(have)[:20] if recorded else f"not recorded ({_UNRECORDED})"
    if len(_done_scenes(out, args.scenes)) == args.scenes:
        print(
            f"warning: --out {out}: its scenes' world revision is {was}, this gentlegrasp's is "
            f"{WORLD_REVISION}; all {args.scenes} scene(s) are done, so nothing is run: "
            "re-summarising them as they were made",
            file=sys.stderr,
        )
        return
    since = 1 if not recorded else have
    if type(since) is int and 1 <= since < WORLD_REVISION:
        changes = range(since + 1, WORLD_REVISION + 1)
        what = "; ".join(f"revision {r}, {WORLD_REVISION_CHANGES[r]}" for r in changes)
    else:
        what = (
            f"unknown, this gentlegrasp knows revisions 1-{WORLD_REVISION} (a newer one made it?)"
        )
    if recorded:
        made = f"its scenes were made at world revision {was}"
        ways = "finish it with the gentlegrasp that began it, or use another --out"
    else:
        made = (
            "its manifest does not record the world revision its scenes were made at "
            f"({_UNRECORDED})"
        )
        ways = (
            "finish it with the gentlegrasp that began it, use another --out, or, if the run "
            'began after a074d35, add "world_revision": 2 to its manifest.json'
        )
    raise UserError(
        f"--out {out}: {made}, this gentlegrasp is at world revision {WORLD_REVISION} of the "
        f"outcome rules and physics. What changed: {what}. An attempt run again may be "
        f"labelled or measured otherwise, so a resume would mix the two in one summary; {ways}"
    )


def _check_old_checks(out: Path, existing: dict[str, Any], stages: dict[str, Any]) -> None:
    """Refuse to resume (or re-summarise) a folder whose scenes were made under older stage
    checks (its manifest's ``checks`` below :data:`STAGE_CHECKS`) when a stage is not bundled
    with gentlegrasp: its records may hold results today's checks refuse (a pose that is not
    the claimed pixel's, an unlabelled oracle). A folder of bundled stages only resumes: they
    pass the checks. A folder without scene files has nothing to re-use."""
    from ..plugins import CORE_DISTRIBUTION

    have = existing.get("checks", 1)
    if have == STAGE_CHECKS or not _has_scenes(out):
        return
    for key, _, option in _STAGE_ROLES:
        for st in [stages[key]] if isinstance(stages[key], dict) else stages[key]:
            if st["distribution"] != CORE_DISTRIBUTION:
                who = st["plugin"] if st["distribution"] is None else st["distribution"]
                was = f"checks {json.dumps(have)[:20]}" if "checks" in existing else "no checks"
                raise UserError(
                    f"--out {out}: its scenes were made before this gentlegrasp's checks of "
                    f"the stages' results (its manifest records {was}, now checks "
                    f"{STAGE_CHECKS}: pose check, ground-truth gating) and {option} "
                    f"{st['label']} ({who}) is not bundled with gentlegrasp, so they may hold "
                    "results these checks refuse; rerun into a new --out"
                )


def _cpu_seconds() -> float:
    """CPU seconds of this process and its finished worker processes (user + system)."""
    import resource

    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _damaged_scene(path: Path, why: str) -> UserError:
    """The one-line error for a scene file that cannot be read back (the run's own writes are
    atomic, so this is damage from outside: a disk, a copy, an editor)."""
    json_path = path.with_suffix(".json")
    also = f" and {path}" if path != json_path else " and its .npz (if any)"
    return UserError(
        f"{path}: damaged scene file ({why}); delete {json_path}{also}, then run the same "
        f"command again to evaluate scene {int(path.stem)} anew"
    )


def _read_scene(out: Path, index: int) -> dict[str, Any]:
    """The record of a finished scene, or a :func:`_damaged_scene` error naming its file."""
    path = _scene_path(out, index)
    try:
        record = loads_json(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:  # ValueError: a duplicate key, digits
        raise _damaged_scene(path, f"{type(e).__name__}: {parse_error_text(e)}") from None
    if not isinstance(record, dict) or not all(
        isinstance(record.get(k), list) for k in ("attempts", "episodes", "items")
    ):
        raise _damaged_scene(path, "not a scene record: no attempts / episodes / items lists")
    return record


def _load_scene_npz(path: Path) -> dict[str, Any]:
    """A scene's images (figure scenes only), or a :func:`_damaged_scene` error. A 0-byte or
    cut file raises ``EOFError`` inside NumPy, which click would report as "aborted"."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k.replace("__", "/"): z[k] for k in z.files}
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as e:
        raise _damaged_scene(path, f"{type(e).__name__}: {e or 'empty or cut file'}") from None


def check_workers(workers: int | None, ray: str | None) -> None:
    """``--workers``: 1-:func:`~gentlegrasp._workers.max_local_workers` local processes (as
    ``generate`` takes them), any number >= 1 of Ray actors (a cluster may have any number of
    CPUs); a one-line :class:`UserError` otherwise."""
    if workers is None:
        return
    if ray is not None and workers < 1:
        raise UserError(f"--workers: expected an integer >= 1, got {workers}")
    if ray is None and not 1 <= workers <= max_local_workers():
        raise UserError(f"--workers: expected 1-{max_local_workers()}, got {workers}")


def _cleanup_tmp(folder: Path) -> None:
    for p in folder.glob(".*.tmp"):
        p.unlink(missing_ok=True)


def run_evaluation(
    args: EvalArgs,
    out: str | Path,
    *,
    workers: int | None = 1,
    progress: bool = True,
    echo: Any = print,
    ray: str | None = None,
) -> dict[str, Any]:
    """Run (or finish) the evaluation of ``args`` in ``out``; returns the summary.

    Args:
        workers: local worker processes; with ``ray``, Ray actors (None: every CPU of the
            local Ray or of the cluster). None without ``ray`` means 1.
        ray: run the scenes as Ray tasks: ``"local"`` starts a private local Ray of
            ``workers`` CPUs, anything else is a cluster address. The driver writes every
            scene file, so the summary is the local run's (docs/scaling.md).

    Meanwhile, in the main thread, SIGTERM / SIGHUP raise
    :class:`~gentlegrasp.errors.Terminated` (as Ctrl-C raises ``KeyboardInterrupt``), so the
    workers are ended before it propagates.
    """
    with _terminate_raises():
        if ray is not None:
            from .._ray import import_ray

            import_ray()  # the missing extra is reported before anything is written
        elif workers is None:
            workers = 1
        check_workers(workers, ray)
        out = Path(out)
        with contextlib.ExitStack() as stack:
            # a second command on the same --out at the same time is refused, as elsewhere
            stack.enter_context(out_lock(out, "--out"))
            stack.enter_context(input_hash_cache())  # each input file hashed once
            check_out_dir(out, args)
            # the finished scenes are read back first, so a damaged file stops the run before
            # any work (and before a Ray starts)
            kept = _read_done_scenes(out, args.scenes)
            session = None
            if ray is not None and len(kept) < args.scenes:
                from .._ray import ray_session

                session = stack.enter_context(
                    ray_session(None if ray == "local" else ray, num_cpus=workers)
                )
            try:
                return _run_evaluation(
                    args, out, workers or 1, progress, echo, session, workers, kept
                )
            except OSError as exc:  # a scene or summary file (in a worker too): one line
                err = write_failure(exc, out, kept="the finished scenes are kept")
                if err is None:
                    raise
                raise err from None


def _run_evaluation(
    args: EvalArgs,
    out: Path,
    workers: int,
    progress: bool,
    echo: Any,
    session: Any,
    actors: int | None,
    kept: dict[int, dict[str, Any]],
) -> dict[str, Any]:
    from ..world.catalog import item_hashes
    from ..world.outcome import WORLD_REVISION

    fresh_dir = not out.exists()
    fresh = not (out / "manifest.json").exists()
    manifest = {
        "format": EVAL_FORMAT,
        "args": args.identity(),
        "stages": manifest_stages(args, out),
        "checks": STAGE_CHECKS,
        "world_revision": WORLD_REVISION,
        # each drawn item's definition, once per run (review 42 D4: checked on resume)
        "item_hashes": item_hashes(args.drawn_items()[0]),
    }
    if fresh:  # first, so the folder is always recognised
        atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))
    else:
        old = json.loads((out / "manifest.json").read_text())  # check_out_dir read it strictly
        new = dict(old)
        if "stages" not in old:  # a manifest from before stages were recorded: from here on
            new.update(stages=manifest["stages"], stages_recorded_after_scenes=len(kept))
        else:  # stage records from before "oracle" / "truth" / "inputs": today's, from here on
            stages, filled = _fill_records(old["stages"], manifest["stages"], ("oracle", "truth"))
            if filled:
                new.update(stages=stages, truth_recorded_after_scenes=len(kept))
            stages, filled = _fill_records(new["stages"], manifest["stages"], ("inputs",))
            if filled:
                new.update(stages=stages, inputs_recorded_after_scenes=len(kept))
                _warn_unchecked_inputs(out, filled, len(kept), echo)
            stages, filled = _fill_default_inputs(new["stages"], manifest["stages"])
            if filled:
                new.update(stages=stages, default_inputs_recorded_after_scenes=len(kept))
                _warn_unchecked_inputs(out, filled, len(kept), echo, what="default input files")
        if old.get("checks") != STAGE_CHECKS:  # older checks, bundled stages only (checked)
            new.update(checks=STAGE_CHECKS, checks_after_scenes=len(kept))
        if old.get("world_revision") != WORLD_REVISION and not _has_scenes(out):
            new.update(world_revision=WORLD_REVISION)  # else a finished folder's re-summary
        if "item_hashes" not in old:  # a manifest from before review 42: from here on
            new.update(item_hashes=manifest["item_hashes"])
            if kept:
                new.update(item_hashes_recorded_after_scenes=len(kept))
        elif not kept:  # no scene made with the old items (or none left to make: kept as is)
            new.update(item_hashes=manifest["item_hashes"])
        if new != old:
            atomic_write_text(out / "manifest.json", json.dumps(new, indent=1))
    (out / "scenes").mkdir(exist_ok=True)
    # from here on, every write checks that OUT is still this folder; both are held open
    # meanwhile, so that their inode numbers stay the same where a filesystem makes them up
    # while it caches a file (FUSE without use_ino)
    with contextlib.ExitStack() as pins:
        for p in (out, out / "scenes"):
            fd = os.open(p, os.O_RDONLY | os.O_DIRECTORY)
            pins.callback(os.close, fd)
        ident = _folder_id(out)
        try:
            return _run(args, out, workers, progress, echo, kept, ident, session, actors)
        except BaseException:
            gone = _folder_id(out) != ident  # moved or deleted: nothing there is this run's
            if fresh and not gone and not any((out / "scenes").glob("*.json")):
                _remove_new_run(out, remove_dir=fresh_dir)  # e.g. a missing checkpoint
            raise


def _map_records(
    have: dict[str, Any], want: dict[str, Any], fill: Any
) -> tuple[dict[str, Any], list[tuple[str, dict[str, Any]]]]:
    """A manifest's ``stages`` (``have``, checked to match ``want`` by :func:`_stage_change`)
    with each stage record ``a`` updated by ``fill(a, b)`` (``b`` today's record), which gives
    the keys to set in it ({}: nothing); and the (option, today's record) of each stage that
    gained something."""
    out: dict[str, Any] = dict(have)
    filled: list[tuple[str, dict[str, Any]]] = []
    for key, _, option in _STAGE_ROLES:
        hs, ws = have[key], want[key]
        single = isinstance(hs, dict)
        recs = []
        for a, b in zip([hs] if single else hs, [ws] if single else ws, strict=True):
            missing = fill(a, b)
            if missing:
                filled.append((option, b))
            recs.append({**a, **missing})
        out[key] = recs[0] if single else recs
    return out, filled


def _fill_records(
    have: dict[str, Any], want: dict[str, Any], keys: tuple[str, ...]
) -> tuple[dict[str, Any], list[tuple[str, dict[str, Any]]]]:
    """:func:`_map_records` adding each record's missing ``keys`` (of those today's record
    has) from today's."""
    return _map_records(have, want, lambda a, b: {k: b[k] for k in keys if k not in a and k in b})


def _fill_default_inputs(
    have: dict[str, Any], want: dict[str, Any]
) -> tuple[dict[str, Any], list[tuple[str, dict[str, Any]]]]:
    """:func:`_map_records` adding to each record's ``inputs`` the default files (today's
    inputs marked ``"default": true``) it does not name: a manifest from before gentlegrasp
    identified an unset checkpoint by its shipped file (review 19 D5)."""
    added: list[dict[str, Any]] = []

    def fill(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
        had = a.get("inputs")
        if not isinstance(had, dict):
            return {}
        add = {
            k: v
            for k, v in (b.get("inputs") or {}).items()
            if k not in had and isinstance(v, dict) and v.get("default")
        }
        if add:
            added.append({**b, "inputs": add})
        return {"inputs": {**had, **add}} if add else {}

    out, filled = _map_records(have, want, fill)
    return out, [(option, rec) for (option, _), rec in zip(filled, added, strict=True)]


def _warn_unchecked_inputs(
    out: Path,
    filled: list[tuple[str, dict[str, Any]]],
    done: int,
    echo: Any,
    what: str = "input files",
) -> None:
    """Say which file inputs (``what``) a resume of a manifest from before they were recorded
    takes from here on, unchecked against the ``done`` scenes made before (none: nothing to
    say)."""
    named = [
        f"{option} {rec['label']}: {key} = {_describe_input(ident)}"
        for option, rec in filled
        for key, ident in rec.get("inputs", {}).items()
    ]
    if done and named:
        echo(
            f"warning: --out {out}: its manifest records no identity of the stages' {what} "
            f"(made before gentlegrasp recorded them), so the {done} scene(s) done before are "
            f"not checked against them; recorded from here on: {'; '.join(named)}"[:1500]
        )


def _remove_new_run(out: Path, *, remove_dir: bool) -> None:
    """Undo a run that failed before its first scene: its manifest and empty scene folder."""
    import shutil

    shutil.rmtree(out / "scenes", ignore_errors=True)
    (out / "manifest.json").unlink(missing_ok=True)
    (out / "run.json").unlink(missing_ok=True)  # the failed invocation's record
    if remove_dir and out.is_dir() and not any(out.iterdir()):
        out.rmdir()


def _run(
    args: EvalArgs,
    out: Path,
    workers: int,
    progress: bool,
    echo: Any,
    kept: dict[int, dict[str, Any]],
    ident: tuple[int, ...],
    session: Any = None,
    actors: int | None = None,
) -> dict[str, Any]:
    _cleanup_tmp(out)
    _cleanup_tmp(out / "scenes")
    todo = [i for i in range(args.scenes) if i not in kept]
    done0 = args.scenes - len(todo)
    if done0:
        echo(f"{out}: resuming, {done0}/{args.scenes} scenes already done")

    t0 = time.perf_counter()
    cpu0 = _cpu_seconds()
    if session is not None:
        from .. import _ray

        workers = actors or _ray.cluster_cpus(session)
    n_workers = max(1, min(workers, len(todo)))
    if session is None and n_workers > 1 and n_workers > usable_cpus():
        echo(
            f"warning: --workers {workers}: {n_workers} worker processes on {usable_cpus()} "
            "CPU(s); they share the CPUs (the results are the same, the wall time longer: "
            f"--workers {usable_cpus()} is usually fastest)"
        )
    try:
        attempts_run = _run_todo(args, out, todo, done0, n_workers, progress, session, ident)
        wall = time.perf_counter() - t0
        cpu = _cpu_seconds() - cpu0
        _check_same_out(out, ident)
        summary, records = _write_summary(args, out, kept)
    except BaseException as exc:  # a failed / interrupted invocation is recorded too
        with contextlib.suppress(Exception):
            new = sorted(_done_scenes(out, args.scenes) - set(kept))
            attempts = sum(len(_read_scene(out, i)["attempts"]) for i in new)
            wall, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
            run = _run_record(wall, cpu, attempts, n_workers, session, len(new), done0)
            _append_run(out, {**run, **_ended_by(exc)}, ident)
        raise
    run = _run_record(wall, cpu, attempts_run, n_workers, session, len(todo), done0)
    _append_run(out, {**run, "ended": "completed"}, ident)
    errors = [r for r in records if r["reason"] == "backend_error"]
    if errors:
        echo(
            f"warning: {len(errors)} attempt(s) raised inside the backend (reason "
            "'backend_error': failed attempts, no grasp executed, no stiffness credit); first: "
            f"scene {errors[0]['scene']}, "
            f"{errors[0]['scorer']}/{errors[0]['estimator']}: {errors[0]['error']}"
        )
    per = f", {run['s_per_attempt']:.3f} s per attempt" if attempts_run else ""
    if attempts_run and run["cpu_s_per_attempt"] is not None:
        per += f" ({run['cpu_s_per_attempt']:.3f} CPU s)"
    echo(
        f"{len(todo)} scene(s), {attempts_run} attempt(s) in {wall:.1f} s wall with "
        f"{n_workers} {'Ray actor' if session is not None else 'worker'}(s){per}; "
        f"{len(records)} attempts in total"
    )
    return summary


def _run_todo(
    args: EvalArgs,
    out: Path,
    todo: list[int],
    done0: int,
    n_workers: int,
    progress: bool,
    session: Any,
    ident: tuple[int, ...],
) -> int:
    """Evaluate the scenes ``todo`` (in this process, ``n_workers`` local processes or Ray
    actors) into ``out`` while it is the folder ``ident`` names; returns the attempts run."""
    from .. import _ray

    attempts_run = 0
    with progress_bar(enabled=progress) as bar:
        task = bar.add_task(
            f"{args.mode} / {args.backend.label}", total=args.scenes, completed=done0
        )
        if session is not None and todo:

            def write(index: int, result: tuple[int, dict[str, bytes]]) -> None:
                nonlocal attempts_run
                _write_ray_scene(out, result[1], ident)
                attempts_run += result[0]
                bar.advance(task)

            _ray.ray_map(
                session,
                init=_worker_init,
                init_args=(args,),
                work=_ray_scene_files,
                items=todo,
                actors=n_workers,
                on_result=write,
                close=_close_ray_worker,
            )
        elif n_workers == 1 and todo:
            _WORKER["args"] = args
            _WORKER["stages"] = build_stages(args)
            try:
                for i in todo:
                    attempts_run += _run_scene(i, str(out), ident)[1]
                    bar.advance(task)
            finally:
                _WORKER.pop("stages").backend.close()
                prev = _WORKER.pop("torch_threads", None)
                if prev is not None:  # give the caller its torch threads back
                    sys.modules["torch"].set_num_threads(prev)
        elif todo:
            attempts_run += _run_pool(args, out, todo, n_workers, lambda: bar.advance(task), ident)
    return attempts_run


def _write_summary(
    args: EvalArgs, out: Path, kept: dict[int, dict[str, Any]]
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """attempts.jsonl, summary.json/.md/.csv and the figures of every scene; returns the
    summary and the attempt records."""
    from ._summary import mark_oracles, summarise, summary_csv, summary_markdown

    scenes = [kept[i] if i in kept else _read_scene(out, i) for i in range(args.scenes)]
    records = [r for s in scenes for r in s["attempts"]]
    episodes = [e for s in scenes for e in s["episodes"]]
    lines = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    atomic_write_text(out / "attempts.jsonl", lines)
    summary = summarise(
        records,
        episodes,
        scenes=list(range(args.scenes)),
        scorers=[s.label for s in args.scorers],
        estimators=[e.label for e in args.estimators],
        items=[it for s in scenes for it in s["items"]],
        mode=args.mode,
        seed=args.seed,
    )
    summary["args"] = args.identity()
    summary["stages"] = manifest_stages(args, out)
    mark_oracles(summary)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, sort_keys=True))
    atomic_write_text(out / "summary.md", summary_markdown(summary))
    atomic_write_text(out / "summary.csv", summary_csv(summary))
    _figures(out, args, scenes, summary)
    return summary, records


def _run_record(
    wall: float,
    cpu: float | None,
    attempts: int,
    workers: int,
    session: Any,
    scenes_run: int,
    done0: int,
) -> dict[str, Any]:
    """One invocation's entry of ``run.json``."""
    if session is not None:  # Ray workers are not this process's children: not measured
        cpu = None
    return {
        "wall_s": round(wall, 3),
        "cpu_s": None if cpu is None else round(cpu, 3),
        "cpu_s_per_attempt": round(cpu / attempts, 4) if attempts and cpu is not None else None,
        "workers": workers,
        "executor": "local" if session is None else "ray",
        "scenes_run": scenes_run,
        "attempts_run": attempts,
        "s_per_attempt": round(wall / attempts, 4) if attempts else None,
        "scenes_done_before": done0,
    }


def _ended_by(exc: BaseException) -> dict[str, Any]:
    """How a failed invocation ended, for its ``run.json`` entry: ``interrupted`` (Ctrl-C),
    ``terminated`` (SIGTERM / SIGHUP) or ``failed`` with the error's line."""
    from ..errors import Terminated

    if isinstance(exc, KeyboardInterrupt):
        return {"ended": "interrupted"}
    if isinstance(exc, Terminated):
        return {"ended": "terminated"}
    return {"ended": "failed", "error": (str(exc) or type(exc).__name__)[:500]}


def _append_run(out: Path, run: dict[str, Any], ident: tuple[int, ...]) -> None:
    """Append ``run`` to ``out/run.json`` (an unreadable one is started anew), while ``out`` is
    the folder ``ident`` names."""
    _check_same_out(out, ident)
    runs = []
    if (out / "run.json").is_file():
        try:
            runs = json.loads((out / "run.json").read_text()).get("runs", [])
        except (json.JSONDecodeError, AttributeError, UnicodeDecodeError):
            runs = []
    atomic_write_text(out / "run.json", json.dumps({"runs": [*runs, run]}, indent=1))


def _figures(out: Path, args: EvalArgs, scenes: list[dict[str, Any]], summary: dict) -> None:
    from ._figures import figure6, figure8

    figure8(summary, out / "figure8.png")
    est0 = args.estimators[0].label
    sheet = []
    for s in scenes[:FIGURE_SCENES]:
        npz = _scene_path(out, s["scene"]).with_suffix(".npz")
        if not npz.is_file():
            continue
        grasps = {
            r["scorer"]: r["grasp"]
            for r in s["attempts"]
            if r["estimator"] == est0 and r["attempt"] == 0
        }
        items = s["items"]
        title = f"scene {s['scene']}: " + (items[0] if len(items) == 1 else f"{len(items)} items")
        sheet.append(
            {"scene": s["scene"], "title": title, "images": _load_scene_npz(npz), "grasps": grasps}
        )
    if sheet:
        g = GripperSpec()
        stages = summary.get("stages", {})
        oracle = {  # the stages handed the ground truth, marked as the tables mark them
            k: [s["label"] for s in stages.get(k, []) if s.get("oracle")]
            for k in ("scorers", "estimators")
        }
        figure6(
            sheet,
            out / "figure6.png",
            scorers=[sc.label for sc in args.scorers],
            estimators=[e.label for e in args.estimators],
            finger_width=g.finger_width,
            finger_thickness=g.finger_thickness,
            oracle_scorers=oracle["scorers"],
            oracle_estimators=oracle["estimators"],
        )
