"""Named scorer presets and the parsing of ``--scorer`` / ``--estimator`` / ``--backend`` values.

A value is one of

* ``LABEL=VALUE``: the same, shown under ``LABEL`` in every table;
* a preset name (scorers only, :data:`SCORER_PRESETS`): ``fge`` (the baseline, FGE [17]),
  ``eq8`` (``stiffness_fge`` exactly as eqs 6-10: the template-summed G_st), ``rerank`` (FGE's
  best ``rerank_pool`` distinct grasps re-ordered by their estimated mean of stiffness),
  ``stability`` (``stiffness_stability``: FGE's candidates ranked by expected outcome);
* a registered plugin name (any third-party plugin), built with its default options;
* a YAML file ``{type: NAME, ...options}`` (NAME may be a preset, whose options the file's
  then override); the label is the file's stem. Inline YAML (``'{type: NAME}'``) is refused
  with a line that says to write it to a file.

Every stage is validated against the plugin's own option model before anything runs, so an
unknown name or a bad option fails at once with the file / key / value and what is allowed.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import RUN_OPTIONS, check_protocol, load_yaml, options_owner, validate_model
from ..config import run_options as _run_options
from ..errors import YAML_HINT, ConfigError
from ..pipeline import glob_option, path_option_extra, path_option_values, stage_who
from ..plugins import Registration, Registry
from ..presets import CLUTTER_PRESET_OPTIONS, SCORER_PRESETS
from ..truth import is_oracle, seen_truth

__all__ = [
    "CLUTTER_PRESET_OPTIONS",
    "RUN_OPTIONS",
    "SCORER_PRESETS",
    "StageSpec",
    "check_labels",
    "parse_stage",
    "run_option_warnings",
    "scorer_preset",
    "input_hash_cache",
    "input_identity",
    "stage_inputs",
    "stage_provenance",
]

_LABEL_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_\-]*)=(.+)$")


@dataclass(frozen=True)
class StageSpec:
    """One resolved stage: the label shown in tables, the plugin name and its options."""

    label: str
    type: str
    options: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "type": self.type, "options": self.options}

    def key(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def scorer_preset(
    name: str, *, mode: str = "single", contact_source: str = "segmentation"
) -> dict[str, Any]:
    """The stage config ``{type, ...options}`` of preset ``name`` for a run in ``mode``
    (``single`` or ``clutter``) with contact images from ``contact_source``
    (``segmentation`` or ``depth``). Clutter runs with depth contacts use the scorer's clutter
    mode (height search, §5.2); segmentation contacts use its single mode (§4.2)."""
    if name not in SCORER_PRESETS:
        raise ConfigError(f"unknown scorer preset {name!r}; presets: {', '.join(SCORER_PRESETS)}")
    d = dict(SCORER_PRESETS[name])
    d["contact_source"] = contact_source
    d["mode"] = "clutter" if (mode == "clutter" and contact_source == "depth") else "single"
    if d["mode"] == "clutter":
        d = {**CLUTTER_PRESET_OPTIONS, **d}
    return d


def _run_values(mode: str, contact_source: str) -> dict[str, str]:
    """What the run gives the :data:`RUN_OPTIONS`: ``mode`` is clutter with depth contacts,
    else single."""
    clutter = mode == "clutter" and contact_source == "depth"
    return {"mode": "clutter" if clutter else "single", "contact_source": contact_source}


def _run_defaults(
    reg: Registration, who: str, mode: str, contact_source: str | None
) -> dict[str, Any]:
    """Options a scorer gets from the run (:func:`_run_values`) when its factory asks for them
    with ``run_options`` (:func:`_run_options`), its option model has them and the user did not
    set them. A plugin's fields that merely share the names are left alone
    (:func:`run_option_warnings` says so)."""
    if contact_source is None:
        return {}
    wanted = _run_options(reg, who)  # checked also for a factory without an options model
    if reg.config is None:
        return {}
    fields = getattr(reg.config, "model_fields", {})
    values = _run_values(mode, contact_source)
    return {k: values[k] for k in RUN_OPTIONS if k in wanted and k in fields}


def run_option_warnings(
    scorers: tuple[StageSpec, ...] | list[StageSpec],
    registry: Registry,
    *,
    mode: str,
    contact_source: str,
) -> list[str]:
    """One warning per scorer type whose factory has no ``run_options`` attribute although its
    option model has fields named like :data:`RUN_OPTIONS` (that the user did not set): they
    keep the plugin's defaults, not the run's values, which is right only if they mean
    something else (before ``run_options`` existed every scorer got them). The warning says how
    to opt in, or to opt out (``run_options = ()``, which silences it)."""
    values = _run_values(mode, contact_source)
    out: list[str] = []
    seen: set[str] = set()
    for st in scorers:
        reg = registry.get("grasp_scorers", st.type, where=st.source)
        if st.type in seen or reg.config is None or hasattr(reg.factory, "run_options"):
            continue
        fields = getattr(reg.config, "model_fields", {})
        left = [k for k in RUN_OPTIONS if k in fields and k not in st.options]
        if not left:
            continue
        seen.add(st.type)
        run = ", ".join(f"{k} {values[k]!r}" for k in left)
        who = stage_name(reg, registry, "--scorer", st.label)
        out.append(
            f"{who} has the option(s) {', '.join(left)}, "
            f"which this run does not fill in ({run}): its factory does not say run_options, so "
            f"they keep the plugin's defaults. Set run_options = {RUN_OPTIONS!r} on the factory "
            "to have them filled in, or run_options = () if they are the plugin's own "
            "(docs/plugins.md)"
        )
    return out


def parse_stage(
    value: str,
    family: str,
    registry: Registry,
    *,
    option: str,
    mode: str = "single",
    contact_source: str | None = None,
    frame: tuple[int, int] | None = None,
) -> StageSpec:
    """Resolve one ``--scorer`` / ``--estimator`` / ``--backend`` value (see the module doc)
    into a validated :class:`StageSpec`; raises :class:`ConfigError` naming ``option``. With
    ``frame`` (width, height of the run's captures), a factory's ``frame_problem(options,
    width, height)`` (docs/plugins.md) is asked what the options cannot score on such a frame:
    its text is refused as the options' error (review 20 D3: 3000 ``heights`` in a scorer YAML
    read as the plugin's failure once the first scene was scored)."""
    text = value.strip()
    label: str | None = None
    m = _LABEL_RE.match(text)
    if m and not Path(text).exists():
        label, text = m.group(1), m.group(2).strip()
    path = Path(text)
    is_file = text.endswith((".yaml", ".yml")) or path.is_file()
    source = f"{option} {value}"
    if not is_file and text.startswith("{"):
        raise ConfigError(
            f"{option} {value}: inline YAML is not taken; write the mapping to a YAML file "
            f"and give its path ({option} FILE.yaml; the file's stem is the label)"
        )
    if is_file:
        data = load_yaml(path)
        source = str(path)
        if not isinstance(data, dict) or not isinstance(data.get("type"), str):
            raise ConfigError(
                f"{path}: expected a mapping with a 'type' key naming a registered "
                f"{family[:-1].replace('_', ' ')} (and its options), got {data!r}"[:300]
            )
        data = dict(data)
        stype = data.pop("type")
        base: dict[str, Any] = {}
        if family == "grasp_scorers" and stype in SCORER_PRESETS:
            base = scorer_preset(stype, mode=mode, contact_source=contact_source or "segmentation")
            stype = base.pop("type")
        reg = registry.get(family, stype, where=f"{path}: type")
        label = label or path.stem
        who = stage_name(reg, registry, option, label)
        options = {**_run_defaults(reg, who, mode, contact_source), **base, **data}
    elif family == "grasp_scorers" and text in SCORER_PRESETS:
        d = scorer_preset(text, mode=mode, contact_source=contact_source or "segmentation")
        stype = d.pop("type")
        reg = registry.get(family, stype, where=source)
        options = d
        label = label or text
        who = stage_name(reg, registry, option, label)
    else:
        try:
            reg = registry.get(family, text, where=option)
        except ConfigError as e:  # for a scorer the message names the presets too
            raise ConfigError(f"{e} {YAML_HINT}") from None
        stype = text
        label = label or text
        who = stage_name(reg, registry, option, label)
        options = _run_defaults(reg, who, mode, contact_source)
    model = None
    owner = options_owner(reg, registry)  # naming the stage and its plugin, as validate does
    if reg.config is not None:
        where = f"{source}: " if is_file else f"{source}: options"
        model = validate_model(reg.config, options, where=where, owner=owner)
    elif options:
        raise ConfigError(f"{source}: {stype!r} takes no options, got {sorted(options)} ({owner})")
    check_protocol(family, reg, who)
    check = getattr(reg.factory, "frame_problem", None)
    if frame is not None and model is not None and callable(check):
        problem = check(model, *frame)
        if problem:
            raise ConfigError(
                f"{source}: {problem}" if is_file else f"{source}: options: {problem}"
            )
    return StageSpec(label=label, type=stype, options=options, source=source)


def stage_name(reg: Registration, registry: Registry, option: str, label: str) -> str:
    """How messages name a stage, as ``evaluate grasps`` names it when it fails at run time:
    ``scorer 'TYPE' (plugin ...)``, with ``--scorer LABEL: `` first when the label differs."""
    return stage_who(reg, registry, f"{option} {label}" if label != reg.name else None)


#: The plugin families whose file inputs (:func:`stage_inputs`) the manifest records.
INPUT_FAMILIES = ("grasp_scorers", "stiffness_estimators")
#: A folder (or glob pattern's matches) larger than this (bytes or files) is identified by its
#: listing (relative names, sizes and mtimes in ns) instead of its content, so that a start
#: never reads gigabytes.
INPUT_HASH_MAX_BYTES = 2 << 30
INPUT_HASH_MAX_FILES = 10_000
#: While a command runs (:func:`input_hash_cache`): the sha256 of the files it has read, by
#: (resolved path, size, mtime in ns), so that it hashes each input once, however many stages
#: name it and however often its record is made (the out-folder check, the manifest, the
#: summary). None outside: every call reads the files.
_SHA256_CACHE: dict[tuple[str, int, int], str] | None = None


@contextlib.contextmanager
def input_hash_cache() -> Iterator[None]:
    """Share file hashes between the :func:`input_identity` calls of one command (nested: the
    outer one's cache)."""
    global _SHA256_CACHE
    outer = _SHA256_CACHE
    if outer is None:
        _SHA256_CACHE = {}
    try:
        yield
    finally:
        _SHA256_CACHE = outer


def _file_sha256(path: str, st: os.stat_result | None = None) -> str:
    import hashlib

    cache = _SHA256_CACHE
    key = ("", 0, 0)
    if cache is not None:
        st = os.stat(path) if st is None else st
        key = (os.path.realpath(path), st.st_size, st.st_mtime_ns)
        if key in cache:
            return cache[key]
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    if cache is not None:
        cache[key] = h.hexdigest()
    return h.hexdigest()


def _excluded(path: str, exclude: tuple[str, ...]) -> bool:
    """Whether ``path`` (resolved) is one of the folders ``exclude`` (resolved) or under one."""
    real = os.path.realpath(path)
    return any(real == e or real.startswith(e.rstrip(os.sep) + os.sep) for e in exclude)


def _walk(root: str, exclude: tuple[str, ...]) -> list[tuple[str, str, os.stat_result | None]]:
    """``(name relative to root, full path, stat or None for a broken link)`` of every file
    under the folder ``root`` in sorted order, skipping the folders ``exclude``."""
    files: list[tuple[str, str, os.stat_result | None]] = []
    for d, dirs, names in os.walk(root):
        dirs[:] = sorted(x for x in dirs if not _excluded(os.path.join(d, x), exclude))
        for n in sorted(names):
            full = os.path.join(d, n)
            if _excluded(full, exclude):
                continue
            st = os.stat(full) if os.path.isfile(full) else None
            files.append((os.path.relpath(full, root), full, st))
    return files


def _files_identity(kind: str, files: list[tuple[str, str, os.stat_result | None]]) -> dict:
    """``kind``, the ``sha256`` over ``files`` (sorted names, each file's sha256), their number
    and ``bytes``; beyond :data:`INPUT_HASH_MAX_BYTES` / :data:`INPUT_HASH_MAX_FILES` over the
    names, sizes and mtimes (ns) only (``content: "listing"``)."""
    import hashlib

    total = sum(st.st_size for _, _, st in files if st is not None)
    listing = total > INPUT_HASH_MAX_BYTES or len(files) > INPUT_HASH_MAX_FILES
    h = hashlib.sha256()
    for rel, full, st in files:
        if st is None:  # a broken link
            what = "-1"
        elif listing:
            what = f"{st.st_size} {st.st_mtime_ns}"
        else:
            what = _file_sha256(full, st)
        h.update(f"{rel}\0{what}\n".encode("utf-8", "surrogateescape"))
    out = {"kind": kind, "sha256": h.hexdigest(), "files": len(files), "bytes": total}
    return {**out, "content": "listing"} if listing else out


def _folder_identity(
    root: str, exclude: tuple[str, ...] = (), reads: tuple[str, ...] | None = None
) -> dict[str, Any]:
    """A folder's identity (:func:`_files_identity`) over every file under it but those under
    the folders ``exclude``; with ``reads`` (the names the plugin reads from such a folder,
    :func:`folder_reads`), over those of them that exist only."""
    files = _walk(root, exclude)
    if reads is not None:
        files = [f for f in files if f[0] in reads]
    return _files_identity("folder", files)


def folder_reads(key: str, fields: dict[str, Any]) -> tuple[str, ...] | None:
    """The files a plugin reads from a folder given to the path option at ``key``, as its
    pydantic field declares them (``json_schema_extra={"path": True, "folder_reads":
    ["model.safetensors", "model.json"]}``, pix2stiffness's ``checkpoint``): only they identify
    such a folder, so a lock, an evaluation's output or a note left in a training run folder
    does not block a resume (review 20 D1). None: every file under the folder counts."""
    reads = path_option_extra(key, fields).get("folder_reads")
    return tuple(str(r) for r in reads) if isinstance(reads, list | tuple) else None


def input_identity(
    value: str,
    *,
    glob: bool = False,
    exclude: tuple[str | os.PathLike, ...] = (),
    reads: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """What identifies the file input ``value`` names now, resolved as the plugin opens it
    (``~`` expanded, relative to the current folder): ``path`` (absolute), ``kind`` (``file``,
    ``folder``, ``glob``, ``missing``, ``other`` or ``unreadable``) and, for a file, folder or
    glob pattern, the ``sha256`` of its content (a folder: of every file under it, a pattern:
    of its matches' names and contents, see :func:`_files_identity`). ``value`` is a literal
    path (``[``, ``*`` and ``?`` included) unless ``glob`` (an option the plugin documents as
    a pattern, :func:`gentlegrasp.pipeline.glob_option`) and nothing of that name exists.
    Files under the folders ``exclude`` (the command's own output folder) never count, and of
    a folder only the files ``reads`` names when given (:func:`folder_reads`)."""
    import glob as globbing

    p = os.path.expanduser(value)
    rec: dict[str, Any] = {"path": os.path.abspath(p)}
    ex = tuple(os.path.realpath(os.path.expanduser(os.fspath(e))) for e in exclude)
    try:
        if glob and any(ch in value for ch in "*?[") and not os.path.lexists(p):
            files: list[tuple[str, str, os.stat_result | None]] = []
            for m in sorted(globbing.glob(p, recursive=True)):
                if _excluded(m, ex):
                    continue
                name = os.path.abspath(m)
                if os.path.isdir(m):
                    files += [(os.path.join(name, r), f, st) for r, f, st in _walk(m, ex)]
                else:
                    files.append((name, m, os.stat(m) if os.path.isfile(m) else None))
            return {**rec, **_files_identity("glob", files)}
        if os.path.isfile(p):
            return {**rec, "kind": "file", "sha256": _file_sha256(p), "bytes": os.path.getsize(p)}
        if os.path.isdir(p):
            return {**rec, **_folder_identity(p, ex, reads)}
        return {**rec, "kind": "other" if os.path.lexists(p) else "missing"}
    except (OSError, ValueError) as e:
        return {**rec, "kind": "unreadable", "error": f"{type(e).__name__}: {e}"[:200]}


def stage_inputs(
    options: dict[str, Any], config: Any, *, exclude: tuple[str | os.PathLike, ...] = ()
) -> dict[str, dict[str, Any]]:
    """Per file input of a stage (the path options of its resolved ``options``, the plugin's
    options model ``config`` or None: :func:`gentlegrasp.pipeline.path_option_values`), keyed
    by the option (``checkpoint``, ``files[0]``): :func:`input_identity`, a glob pattern only
    for an option the plugin declares one (:func:`gentlegrasp.pipeline.glob_option`), never
    counting the folders ``exclude``; and for an option left unset whose field declares the
    file the plugin reads then (``json_schema_extra={"path": True, "default_file": PATH}``,
    pix2stiffness's shipped weights) that file's identity, marked ``"default": true``: a pull
    that replaces a tracked default is a changed input too (review 19 D5)."""
    fields = dict(getattr(config, "model_fields", {}) or {})
    out = {
        key: input_identity(
            v, glob=glob_option(key, fields), exclude=exclude, reads=folder_reads(key, fields)
        )
        for key, v in path_option_values(options, fields)
    }
    for key in fields:
        default = path_option_extra(key, fields).get("default_file")
        if isinstance(default, str) and isinstance(options, dict) and options.get(key) is None:
            ident = input_identity(default, exclude=exclude, reads=folder_reads(key, fields))
            out[key] = {**ident, "default": True}
    return out


def stage_provenance(
    spec: StageSpec,
    family: str,
    registry: Registry,
    *,
    contact_source: str | None = None,
    inputs: bool = False,
    exclude: tuple[str | os.PathLike, ...] = (),
) -> dict[str, Any]:
    """What builds stage ``spec`` now: its label and type, the plugin that registered it with
    that plugin's distribution name and version (None for a plugin registered in-process),
    and the options as the plugin's own model resolves them (every default filled in, JSON
    values, else their ``repr``; ``{}`` for a plugin without an options model), ``oracle``:
    whether it is handed the ground truth (its factory says ``needs_ground_truth = True``),
    and ``truth``: the ground-truth fields of a Frame it is handed in a run whose contact
    images come from ``contact_source`` (:func:`gentlegrasp.truth.seen_truth`); with
    ``inputs``, for a scorer or estimator also ``inputs``: what identifies each file it reads
    (:func:`stage_inputs`: the resolved path and a content hash of a checkpoint; files under the
    folders ``exclude``, the command's output folder, never count).
    ``evaluate grasps`` records it (with ``inputs``) in its manifest and refuses a resume whose
    stages resolve otherwise."""
    reg = registry.get(family, spec.type, where=spec.source)
    rec = registry.records.get(reg.plugin)
    who = stage_who(reg, registry)
    seen = seen_truth(reg.factory, who, family, spec.options, contact_source=contact_source)
    resolved: dict[str, Any] = {}
    paths = spec.options  # where the file inputs are read from: the resolved JSON options
    if reg.config is not None:
        model = validate_model(reg.config, spec.options, where=f"{spec.source}: options")
        try:
            resolved = paths = json.loads(model.model_dump_json())
        except ValueError:  # a value pydantic cannot write as JSON: its repr, still compared
            resolved = {k: repr(v) for k, v in model}
    out = {
        "label": spec.label,
        "type": spec.type,
        "plugin": reg.plugin,
        "distribution": rec.distribution if rec is not None else None,
        "version": rec.version if rec is not None else None,
        "options": resolved,
        "oracle": is_oracle(seen),
        "truth": list(seen),
    }
    if inputs and family in INPUT_FAMILIES:
        out["inputs"] = stage_inputs(paths, reg.config, exclude=exclude)
    return out


def value_label(value: str) -> str:
    """The label :func:`parse_stage` gives ``value``, read from its syntax alone (``LABEL=``,
    else a YAML file's stem, else the name), so that a repeated label is found among values
    that do not parse too (review 42 D7)."""
    text = value.strip()
    m = _LABEL_RE.match(text)
    if m and not Path(text).exists():
        return m.group(1)
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        return Path(text).stem
    return text


def check_labels(option: str, stages: tuple[StageSpec | str, ...] | list[StageSpec | str]) -> None:
    """Refuse two stages of one option under the same label (they would share a table row);
    a ``str`` stands for a value whose label is known but whose stage did not parse."""
    seen: set[str] = set()
    for st in stages:
        label = st if isinstance(st, str) else st.label
        if label in seen:
            raise ConfigError(
                f"{option}: label {label!r} given twice; name them apart with LABEL=VALUE"
            )
        seen.add(label)
