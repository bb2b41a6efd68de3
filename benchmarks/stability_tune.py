"""Tune the ``stiffness_stability`` scorer's weights and gates offline, on cached outcomes.

Collect (executes grasps; use ``--split train`` for tuning, never the split you report)::

    python benchmarks/stability_tune.py collect --backend pybullet --split train --scenes 49 \
        --seed 0 --per-scene 14 --out out/tune_pybullet_train.jsonl [--first 0 --last 25]

For each single-mode scene of ``gentlegrasp evaluate grasps`` (same seeds, sensor, inpainting,
pix2stiffness estimate and segmentation contacts) the scorer's whole candidate pool is measured.
Every pool candidate is written (its features ``stability``, FGE's graspability ``pool_score``,
the ground-truth mean of stiffness ``gt_mos``: eqs 13-14 on the simulator's map, exactly as the
harness records it, so it needs no execution). Up to ``--per-scene`` of them are executed on the
freshly reset scene (``executed: true`` with the attempt record): FGE's choice, then, in turns,
the best ungated candidate by each of several rankings (the default value, estimated region
stiffness, pad stiffness, graspability), then the best gated ones by estimated region stiffness.
Since re-weighting never changes the pool, any weight or gate setting can be replayed.
``--order oracle`` executes, after FGE's choice, each of :data:`ORACLE_RANKINGS`' next untaken
candidate in turns (among them the ground-truth mean of stiffness and the predicted deformation on
the true map, whose features are recorded as ``stability_gt``), for the oracle bounds below.

Every record names the backend, split, seed, per-scene count and order it was collected with,
and the world it was collected in (``world_revision``: :data:`gentlegrasp.world.outcome.
WORLD_REVISION`; ``item_hashes``: the content hash of each item of the split); a scene's
records are written in one piece at its end, and rerunning an interrupted collect command
resumes it (complete scenes are skipped, one cut short is dropped and redone; a file of other
arguments, of another world revision or items, or without them, is refused, and so is its
``fill``).

Fill (executes, on the same scenes, every setting's first choice that a collect file holds
unexecuted, and appends it; on reading, the executed record replaces the unexecuted one; the
backend, split and seed default to the file's, and other values are refused)::

    python benchmarks/stability_tune.py fill out/tune_pybullet_train.jsonl --backend pybullet \
        --split train --options '{"max_torque_arm": 0.04}' [--options ...] [--first 0 --last 25]

Oracle bounds (no simulator): per scene the executed grasp best for one metric (the stiffest
that held, the least-deforming that held, ...) against FGE's own choice::

    python benchmarks/stability_tune.py oracle out/tune_pybullet_train.jsonl

Simulate a setting (no simulator; options as JSON, the keys of ``StiffnessStabilityOptions``)::

    python benchmarks/stability_tune.py simulate out/tune_pybullet_train.jsonl \
        --options '{"w_pad_stiffness": 1.0}' [--options '{...}' ...]

prints, per setting, the scenes whose choice was executed (coverage), success, mean slip-free
deformation and mean of stiffness against FGE's choice on the same scenes, and the success
difference's paired 95 % bootstrap interval. A choice that was not executed is left out of
every statistic of that setting (so coverage must be near 100 % for a number to mean anything).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import json
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np


def collect(
    backend: str,
    split: str,
    scenes: int,
    seed: int,
    per_scene: int,
    out: Path,
    first: int,
    last: int,
    order_kind: str = "default",
) -> None:
    from stability_probe import grasp_key as _key
    from stability_probe import probe_stages, scored_scenes

    from gentlegrasp.evaluation import grasp_mean_of_stiffness
    from gentlegrasp.types import StiffnessMap

    meta = {
        "backend": backend,
        "split": split,
        "seed": seed,
        "per_scene": per_scene,
        "order": order_kind,
        **_world(split),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a", encoding="utf-8") as fh:
        with _locked(fh):
            done = _resume(out, meta)
        todo = [i for i in range(first, min(last, scenes)) if i not in done]
        if done:
            print(f"{out}: {len(done)} scenes already complete, {len(todo)} to collect")
        if not todo:
            return
        built = probe_stages(backend, scenes, seed, split)
        stages = built[1]
        ours = built[4]
        for index, spec, state, frame, f0, pool in scored_scenes(built, todo):
            fk = _key(f0[0]) if f0 else None
            gt = {_key(c): grasp_mean_of_stiffness(c, frame, stages.gripper) for c in pool}
            gt_feat: dict = {}
            if order_kind == "oracle" and frame.stiffness_gt is not None:
                # the same pool's features on the simulator's true map (the pool does not
                # depend on the map): the true predicted deformation, for the oracle rankings
                pp = stages.preprocess(frame)
                S_gt = StiffnessMap(frame.stiffness_gt.astype(np.float32), source="ground_truth")
                gt_feat = {
                    _key(c): c.info["stability"] for c in ours.score(pp, S_gt, stages.gripper)
                }
            ungated = [c for c in pool if not c.info["stability"]["gated"]]
            gated = [c for c in pool if c.info["stability"]["gated"]]
            rankings = [
                ungated,  # the default value
                sorted(ungated, key=lambda c: -c.info["stability"]["region_stiffness"]),
                sorted(ungated, key=lambda c: -sum(c.info["stability"]["pad_score"])),
                sorted(ungated, key=lambda c: -c.info["pool_score"]),
            ]
            if order_kind == "oracle":
                rankings = _oracle_rankings(pool, ungated, gated, gt, gt_feat, _key)
            order: list = []
            seen: set = set()
            if f0:
                order.append(("fge", f0[0]))
                seen.add(fk)
            if order_kind == "oracle":
                # in turns, each ranking's best candidate not yet taken (named by that ranking)
                its = list(zip(ORACLE_RANKINGS, map(iter, rankings), strict=True))
                while its and len(order) < per_scene:
                    live = []
                    for name, it in its:
                        c = next((x for x in it if _key(x) not in seen), None)
                        if c is not None:
                            seen.add(_key(c))
                            order.append((name, c))
                            live.append((name, it))
                    its = live
            for i in range(max((len(r) for r in rankings), default=0)):
                for r in rankings:
                    if i < len(r) and _key(r[i]) not in seen:
                        seen.add(_key(r[i]))
                        order.append(("ungated", r[i]))
            for c in sorted(gated, key=lambda c: -c.info["stability"]["region_stiffness"]):
                if _key(c) not in seen:
                    seen.add(_key(c))
                    order.append(("gated", c))
            run = {_key(c): why for why, c in order[:per_scene]}
            in_pool = {_key(c) for c in pool}
            rows = [("fge_only", f0[0])] if f0 and fk not in in_pool else []
            rows += [("pool", c) for c in pool]
            lines = []
            for kind, c in rows:
                rec: dict[str, Any] = {
                    **meta,
                    "scene_records": len(rows),
                    "scene": index,
                    "item": state.items[0].name,
                    "is_fge": _key(c) == fk,
                    "in_pool": kind == "pool",
                    "pool_score": c.info.get("pool_score", c.score),
                    "stability": c.info.get("stability"),
                    "gt_mos": gt.get(_key(c))
                    if kind == "pool"
                    else grasp_mean_of_stiffness(c, frame, stages.gripper),
                    "grasp": [int(c.row), int(c.col), float(c.angle)],
                    "opening": float(c.opening),
                    "executed": _key(c) in run,
                }
                if gt_feat:
                    rec["stability_gt"] = gt_feat.get(_key(c))
                if rec["executed"]:
                    rec["why"] = run[_key(c)]
                    rec["attempt"] = _executed(stages, spec, state, frame, c)
                lines.append(json.dumps(rec) + "\n")
            # a scene's records in one write at its end: an interrupted scene leaves nothing
            # (or, killed mid-write, a short scene that the next run drops and redoes)
            with _locked(fh):
                fh.write("".join(lines))
                fh.flush()
                os.fsync(fh.fileno())
            print(f"scene {index}: {len(pool)} in pool, {len(run)} executed", flush=True)


#: What defines a collect record's scene and choice of executions (stored in every record):
#: ``fill`` and a resumed ``collect`` refuse a file made with other values.
_META_KEYS = ("backend", "split", "seed")

#: What defines the world a record's scenes were made in (stored in every record, review 43
#: D2): the world revision and the content hash of each item of the split; ``fill`` and a
#: resumed ``collect`` refuse a file of another revision or items, or one without them.
_WORLD_KEYS = ("world_revision", "item_hashes")


def _world(split: str) -> dict:
    """Today's :data:`_WORLD_KEYS` for scenes drawn from ``split``."""
    from gentlegrasp.world.catalog import item_hashes, item_names
    from gentlegrasp.world.outcome import WORLD_REVISION

    return {"world_revision": WORLD_REVISION, "item_hashes": item_hashes(item_names(split))}


def _check_world(path: Path, have: dict, split: str, way_out: str) -> None:
    """:class:`BadInput` unless the file's world revision and item hashes (``have``, from
    :func:`_file_meta`) are today's for ``split``: its outcomes would mix with other ones."""
    from gentlegrasp.world.catalog import item_refusal
    from gentlegrasp.world.outcome import WORLD_REVISION

    want = _world(split)
    rev = have["world_revision"]
    if not (type(rev) is int and rev == WORLD_REVISION):
        raise BadInput(
            f"{path}: collected at world revision {json.dumps(rev)[:40]}, this gentlegrasp is "
            f"at world revision {WORLD_REVISION}: its outcomes would mix with other ones; "
            f"finish it with the gentlegrasp that collected it, or {way_out}"
        )
    refusal = item_refusal(
        have["item_hashes"], want["item_hashes"], pool=f"--split {split}", into="collect file"
    )
    if refusal is not None:
        raise BadInput(f"{path}: {refusal.removesuffix('use another --out')}{way_out}")


def _file_meta(path: Path, rows: list[dict]) -> dict:
    """The backend, split and seed (and collect's per_scene / order) that every record of a
    collect file shares; :class:`BadInput` for records without them or with mixed values."""
    meta: dict = {}
    for n, r in enumerate(rows, 1):
        for k in (*_META_KEYS, *_WORLD_KEYS, "per_scene", "order"):
            if k not in r:
                if k in _META_KEYS:
                    raise BadInput(
                        f"{path}: record {n} has no {k!r} (collected by an older "
                        "stability_tune.py?): cannot check that it matches this command"
                    )
                if k in _WORLD_KEYS:
                    raise BadInput(
                        f"{path}: record {n} has no {k!r} (collected before stability_tune.py "
                        "recorded the world revision and the items): cannot check that its "
                        "scenes are today's; collect anew into another file (--out)"
                    )
                continue
            if meta.setdefault(k, r[k]) != r[k]:
                raise BadInput(
                    f"{path}: record {n} has {k} {json.dumps(r[k])[:60]}, earlier records "
                    f"{json.dumps(meta[k])[:60]}: a file mixes runs"
                )
    return meta


def _check_meta(path: Path, have: dict, want: dict) -> None:
    """:class:`BadInput` naming every key whose value in the file differs from the command's."""
    diff = [k for k in want if k in have and have[k] != want[k]]
    if diff:
        raise BadInput(
            f"{path}: collected with "
            + ", ".join(f"--{k.replace('_', '-')} {have[k]}" for k in diff)
            + "; this command asks "
            + ", ".join(f"--{k.replace('_', '-')} {want[k]}" for k in diff)
        )


@contextlib.contextmanager
def _locked(fh: Any) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the open collect file: two collect commands (chunks of
    --first / --last) may append to one file; each reads, truncates or writes a scene whole."""
    fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
    try:
        yield
    finally:
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _resume(out: Path, meta: dict) -> set[int]:
    """The scenes that ``out`` (an earlier, possibly interrupted ``collect`` with the same
    arguments) holds complete; a last scene cut short is dropped from the end of the file
    (truncated in place, so another collect appending to it loses nothing). :class:`BadInput`
    for a file of other arguments, or not a collect file. Call it holding :func:`_locked`."""
    try:
        raw = out.read_bytes()
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise BadInput(f"--out {out}: cannot read the file to resume ({e})") from None
    lines = text.splitlines(keepends=True)
    cut = bool(lines) and not lines[-1].endswith("\n")
    if cut:
        lines.pop()  # killed mid-write: the last line is cut short
    rows = _parse(out, "".join(lines))
    if rows:
        have = _file_meta(out, rows)
        _check_meta(out, have, {k: meta[k] for k in meta if k not in _WORLD_KEYS})
        _check_world(out, have, meta["split"], "collect into another --out")
    count: dict[int, int] = {}
    want: dict[int, int] = {}
    for r in rows:
        if r.get("why") == "fill":
            raise BadInput(f"--out {out}: holds fill records; collect more into a new file")
        count[r["scene"]] = count.get(r["scene"], 0) + 1
        want[r["scene"]] = r.get("scene_records", -1)
    done = {s for s in count if count[s] == want[s]}
    short = set(count) - done
    if short or cut:
        # one scene is written whole, so only the last write can be short: the incomplete
        # scenes' records must be the file's tail, dropped from the first of them on
        offset, keep, pending, middle = 0, 0, set(), set()
        for ln in lines:
            offset += len(ln.encode("utf-8"))
            if not ln.strip():
                continue
            if json.loads(ln)["scene"] in done:
                keep = offset
                middle |= pending
            else:
                pending.add(json.loads(ln)["scene"])
        if middle:
            raise BadInput(
                f"--out {out}: scenes {sorted(middle)} are incomplete in the middle of the file "
                "(not an interrupted collect); collect into a new file"
            )
        os.truncate(out, keep)
        print(f"{out}: dropped the incomplete scenes {sorted(short)} from its end", flush=True)
    return done


def _executed(stages, spec, state, frame, c) -> dict:
    """Execute candidate ``c`` on the freshly reset scene ``spec``: the attempt fields a collect
    record keeps (success, slip, drop, reason, deformation, mean of stiffness)."""
    from gentlegrasp.evaluation import attempt_record, execute_attempt

    stages.backend.reset(spec)
    outcome, error = execute_attempt(stages.backend, c, stages.force)
    a = attempt_record(c, outcome, frame, state, stages.gripper, error)
    keys = ("success", "slipped", "dropped", "reason", "deformation_rate_pct", "mean_of_stiffness")
    return {k: a[k] for k in keys}


#: Names of the ``--order oracle`` rankings, in the order of :func:`_oracle_rankings`.
ORACLE_RANKINGS = (
    "default",
    "gt_stiff_plausible",
    "gt_stiff",
    "gt_deform_plausible",
    "gated_stiff",
    "est_deform",
    "ungated_stiff",
)


def _plausible(st: dict) -> bool:
    """A grasp the probe's tables give a fair chance to hold (torque arm < 30 mm, contact ratio
    >= 0.5, both pads pressing >= 20 % of their width); for the oracle rankings only."""
    return st["torque_arm"] < 0.03 and st["contact_ratio"] >= 0.5 and min(st["pad_contact"]) >= 0.2


def _oracle_rankings(pool, ungated, gated, gt, gt_feat, key) -> list[list]:
    """The ``--order oracle`` rankings (see :data:`ORACLE_RANKINGS`): the default value, the
    ground-truth mean of stiffness (all; plausible ones), the true-map predicted deformation
    (plausible ones, lowest first), the gated ones by estimated region stiffness, the ungated
    ones by estimated predicted deformation (lowest first) and by estimated region stiffness.
    The ground truth is used only to choose what to execute (an oracle bound), never by a scorer."""

    def g(c):
        v = gt.get(key(c))
        return -1.0 if v is None else v

    def gdef(c):
        f = gt_feat.get(key(c))
        return math.inf if f is None else f["deformation"]

    st = lambda c: c.info["stability"]  # noqa: E731
    plaus = [c for c in pool if _plausible(st(c))]
    return [
        ungated,
        sorted(plaus, key=lambda c: -g(c)),
        sorted(pool, key=lambda c: -g(c)),
        sorted(plaus, key=gdef),
        sorted(gated, key=lambda c: -st(c)["region_stiffness"]),
        sorted(ungated, key=lambda c: st(c)["deformation"]),
        sorted(ungated, key=lambda c: -st(c)["region_stiffness"]),
    ]


def _choose(rows: list[dict], o: Any) -> dict | None:
    """The scorer's first choice among a scene's pool rows under options ``o``."""
    from gentlegrasp_fge import GraspFeatures, StiffnessStabilityScorer

    sc = StiffnessStabilityScorer(o)
    # tuning hook: replays the scorer's private gates / value / ranking on recorded features
    best, best_key = None, None
    for i, r in enumerate(rows):
        if not r["in_pool"]:
            continue
        st = dict(r["stability"])
        st.pop("gated")
        st.pop("value")
        f = GraspFeatures(**{k: tuple(v) if isinstance(v, list) else v for k, v in st.items()})
        gates = sc._gates(f, r["opening"])
        v = sc._value(r["pool_score"], f)
        key = sc._rank_key(gates, r["pool_score"], v, i)
        if best_key is None or key < best_key:
            best, best_key = r, key
    return best


def _defs(pairs: list, which: int) -> list[float]:
    """The defined eq-15 deformation rates (%) of element ``which`` of the ``pairs``."""
    return [
        p[which]["attempt"]["deformation_rate_pct"]
        for p in pairs
        if p[which]["attempt"]["deformation_rate_pct"] is not None
    ]


def _stats(pairs: list, which: int) -> tuple[float, float, float]:
    """Success rate, mean slip-free deformation (%) and mean of stiffness of element ``which``
    (2: FGE's choice, 3: the setting's) over the paired scenes."""
    succ = np.mean([p[which]["attempt"]["success"] for p in pairs])
    d = _defs(pairs, which)
    mos = np.mean([p[which]["gt_mos"] for p in pairs if p[which]["gt_mos"] is not None])
    return float(succ), float(np.mean(d)) if d else math.nan, float(mos)


def _mean_known(xs: list) -> str:
    """The mean of the values that are not None, to three places ("n/a" if none is)."""
    known = [x for x in xs if x is not None]
    return f"{np.mean(known):.3f}" if known else "n/a"


def _ratio(a: float, b: float) -> str:
    """``a / b`` to two places, or "n/a" where ``b`` is 0 or either is not a number."""
    return f"{a / b:.2f}" if b and math.isfinite(a) and math.isfinite(b) else "n/a"


class BadInput(ValueError):
    """Bad command-line input or collect file (one line, exit 2)."""


#: Keys every collected record has (what ``simulate`` reads).
_RECORD_KEYS = ("scene", "item", "is_fge", "in_pool", "stability", "pool_score", "opening")


def _records(path: Path) -> list[dict]:
    """The records of a ``collect`` file; :class:`BadInput` naming the file and line otherwise."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise BadInput(f"{path}: cannot read a collect file ({e})") from None
    return _parse(path, text)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _parse(path: Path, text: str) -> list[dict]:
    """The records in ``text`` (the contents of collect file ``path``), each checked for what
    ``simulate``, ``oracle`` and ``fill`` read; :class:`BadInput` naming the file and line."""
    from _args import json_lines

    from gentlegrasp_fge import GraspFeatures

    features = [f.name for f in dataclasses.fields(GraspFeatures)]
    out = []
    for n, r in json_lines(path, text, BadInput):
        missing = [k for k in _RECORD_KEYS if not isinstance(r, dict) or k not in r]
        if missing:
            raise BadInput(
                f"{path}:{n}: not a record of `stability_tune.py collect` (missing "
                f"{', '.join(missing)})"
            )
        st, att = r["stability"], r.get("attempt")
        bad = None
        if not isinstance(r["scene"], int) or isinstance(r["scene"], bool) or r["scene"] < 0:
            bad = f"scene {r['scene']!r} is not a scene index"
        elif not _is_num(r["pool_score"]) or not _is_num(r["opening"]):
            bad = "pool_score and opening must be numbers"
        elif st is None and r["in_pool"]:
            bad = "stability is null in a pool record (expected the scorer's features)"
        elif st is not None and not isinstance(st, dict):
            bad = f"stability is {type(st).__name__} {st!r:.40}, expected an object of features"
        elif st is not None and [k for k in (*features, "gated", "value") if k not in st]:
            gone = [k for k in (*features, "gated", "value") if k not in st]
            bad = f"stability lacks {', '.join(gone)}"
        elif "gt_mos" in r and r["gt_mos"] is not None and not _is_num(r["gt_mos"]):
            bad = f"gt_mos {r['gt_mos']!r:.40} is not a number or null"
        elif r.get("executed") and "gt_mos" not in r:
            bad = "an executed record without gt_mos"
        elif r.get("executed") and not isinstance(att, dict):
            bad = "an executed record without its attempt object"
        elif r.get("executed") and not isinstance(att.get("success"), bool):
            bad = "the attempt has no success (true / false)"
        elif r.get("executed") and not (
            att.get("deformation_rate_pct") is None or _is_num(att.get("deformation_rate_pct"))
        ):
            bad = "the attempt's deformation_rate_pct is not a number or null"
        if bad:
            raise BadInput(f"{path}:{n}: {bad}: not a record of `stability_tune.py collect`")
        out.append(r)
    return out


def _check_settings(settings: list[str]) -> None:
    """:class:`BadInput` (one line) for an ``--options`` value that is not a JSON object of
    ``StiffnessStabilityOptions`` keys and values."""
    from gentlegrasp.errors import UserError
    from gentlegrasp.validation import validate_model
    from gentlegrasp_fge import StiffnessStabilityOptions

    for text in settings:
        try:
            opts = json.loads(text) if text else {}
        except ValueError as e:
            raise BadInput(f"--options {text!r}: not JSON ({e})") from None
        if not isinstance(opts, dict):
            raise BadInput(f"--options {text!r}: expected a JSON object of scorer options")
        try:
            validate_model(
                StiffnessStabilityOptions, {"contact_source": "segmentation", **opts},
                where="--options",
            )  # fmt: skip
        except UserError as e:
            raise BadInput(str(e)) from None


def _by_scene(path: Path) -> dict[int, list[dict]]:
    """A collect file's records per scene, in pool order; a candidate recorded again by ``fill``
    (executed) replaces its first, unexecuted record in place."""
    by_scene: dict[int, list[dict]] = {}
    where: dict[tuple, int] = {}
    for r in _records(path):
        rs = by_scene.setdefault(r["scene"], [])
        k = (r["scene"], tuple(r.get("grasp") or ()), r["in_pool"])
        if r.get("grasp") is not None and k in where:
            if r.get("executed") and not rs[where[k]].get("executed"):
                rs[where[k]] = r
            continue
        where[k] = len(rs)
        rs.append(r)
    return by_scene


def fill(
    backend: str | None,
    split: str | None,
    scenes: int,
    seed: int | None,
    path: Path,
    settings: list[str],
    first: int,
    last: int,
) -> None:
    """Execute every setting's first choice that ``path`` holds unexecuted (appends records).
    The backend, split and seed default to the file's; other values are refused."""
    from stability_probe import grasp_key as _key
    from stability_probe import probe_stages, scored_scenes

    from gentlegrasp_fge import StiffnessStabilityOptions

    rows = _records(path)
    if not rows:
        raise BadInput(f"{path}: no records: nothing to fill")
    have = _file_meta(path, rows)
    asked = {"backend": backend, "split": split, "seed": seed}
    _check_meta(path, have, {k: v for k, v in asked.items() if v is not None})
    backend, split, seed = have["backend"], have["split"], have["seed"]
    _check_world(path, have, split, "collect anew into another file (--out)")
    by_scene = _by_scene(path)
    opts = [
        StiffnessStabilityOptions(contact_source="segmentation", **(json.loads(t) if t else {}))
        for t in settings
    ]
    todo: dict[int, set] = {}
    for sc, rs in by_scene.items():
        if not first <= sc < min(last, scenes):
            continue
        for o in opts:
            c = _choose(rs, o)
            if c is not None and not c.get("executed"):
                todo.setdefault(sc, set()).add(tuple(c["grasp"]))
    if not todo:
        print("nothing to execute")
        return
    built = probe_stages(backend, scenes, seed, split)
    stages = built[1]
    missed: list[int] = []
    with path.open("a") as fh:
        for index, spec, state, frame, _f0, pool in scored_scenes(built, sorted(todo)):
            want = {(g[0], g[1], round(g[2], 6)) for g in todo[index]}
            old = {tuple(r["grasp"]): r for r in by_scene[index] if r["in_pool"]}
            n = 0
            for c in pool:
                if _key(c) not in want:
                    continue
                rec = dict(old[(int(c.row), int(c.col), float(c.angle))])
                rec.update(executed=True, why="fill")
                rec["attempt"] = _executed(stages, spec, state, frame, c)
                fh.write(json.dumps(rec) + "\n")
                n += 1
            fh.flush()
            print(f"scene {index}: {n} of {len(want)} filled", flush=True)
            if n != len(want):
                missed.append(index)
    if missed:
        raise BadInput(
            f"{path}: scenes {missed}: some choices to fill are not in the scene's pool now "
            "(was the file collected with other code?)"
        )


def simulate(path: Path, settings: list[str], boot_seed: int = 0) -> None:
    from gentlegrasp_fge import StiffnessStabilityOptions

    by_scene = _by_scene(path)
    fge = {s: next((r for r in rs if r["is_fge"]), None) for s, rs in by_scene.items()}
    if not any(f is not None and f.get("executed") for f in fge.values()):
        raise BadInput(f"{path}: no scene has FGE's choice executed: nothing to compare with")
    for text in settings:
        o = StiffnessStabilityOptions(
            contact_source="segmentation", **(json.loads(text) if text else {})
        )
        pairs = []
        missing = 0
        for s, rs in sorted(by_scene.items()):
            c, f = _choose(rs, o), fge[s]
            if c is None or f is None or not f.get("executed"):
                continue
            if not c.get("executed"):
                missing += 1
                continue
            pairs.append((s, rs[0]["item"], f, c))
        n = len(pairs)
        if not n:
            print(f"{text or '{}'}: no executed choices")
            continue

        sf, df, mf = _stats(pairs, 2)
        so, do, mo = _stats(pairs, 3)
        diff = np.array(
            [float(p[3]["attempt"]["success"]) - p[2]["attempt"]["success"] for p in pairs]
        )
        idx = np.random.default_rng(boot_seed).integers(0, n, size=(2000, n))
        lo, hi = np.percentile(diff[idx].mean(axis=1), [2.5, 97.5])
        print(
            f"{text or '{}'}\n  {n} scenes ({missing} not executed) | success {sf:.2f} -> {so:.2f}"
            f" [{lo:+.2f}, {hi:+.2f}] | deformation {df:.2f} -> {do:.2f} % (x{_ratio(do, df)})"
            f" | mean of stiffness {mf:.3f} -> {mo:.3f} (x{_ratio(mo, mf)})"
        )
        items = sorted({p[1] for p in pairs})
        for it in items:
            sel = [p for p in pairs if p[1] == it]
            d2, d3 = _defs(sel, 2), _defs(sel, 3)
            print(
                f"    {it:18s} {len(sel):2d} succ {np.mean([p[2]['attempt']['success'] for p in sel]):.2f}"
                f"/{np.mean([p[3]['attempt']['success'] for p in sel]):.2f}"
                f" def {np.mean(d2) if d2 else math.nan:5.2f}/{np.mean(d3) if d3 else math.nan:5.2f}"
                f" mos {_mean_known([p[2]['gt_mos'] for p in sel])}/{_mean_known([p[3]['gt_mos'] for p in sel])}"
            )


def _att(r: dict) -> dict:
    return r["attempt"]


def oracle(path: Path, lambdas: tuple[float, ...] = (0.0, 0.01, 0.02, 0.05)) -> None:
    """Per-scene oracle bounds on the executed grasps of a collect file (see ``oracle`` in the
    module doc): what the best executed grasp per scene reaches against FGE's own choice."""
    by_scene = {s: [r for r in rs if r.get("executed")] for s, rs in _by_scene(path).items()}
    fge = {s: next((r for r in rs if r["is_fge"]), None) for s, rs in by_scene.items()}
    scenes = [s for s in sorted(by_scene) if fge[s] is not None]
    if not scenes:
        raise BadInput(f"{path}: no scene has FGE's choice executed: nothing to compare with")
    for s in scenes:
        for r in by_scene[s]:
            att = r.get("attempt")
            if not isinstance(att, dict) or "success" not in att or "gt_mos" not in r:
                raise BadInput(
                    f"{path}: scene {s}: an executed record without its attempt (success, "
                    "deformation_rate_pct) or gt_mos: not a file of `stability_tune.py collect`"
                )
    n_exec = sum(len(by_scene[s]) for s in scenes)
    print(f"{len(scenes)} scenes with FGE's choice executed, {n_exec} executed grasps")

    from gentlegrasp_fge import GraspFeatures, StiffnessStabilityOptions, StiffnessStabilityScorer

    sc = StiffnessStabilityScorer(StiffnessStabilityOptions(contact_source="segmentation"))

    def gates_now(r: dict) -> list[str]:
        """The gates the current defaults apply to record ``r`` (none for FGE's choice when it
        was outside the pool: collect records no features for it)."""
        if not r["stability"]:
            return []
        st = {k: v for k, v in r["stability"].items() if k not in ("gated", "value")}
        try:
            f = GraspFeatures(**{k: tuple(v) if isinstance(v, list) else v for k, v in st.items()})
        except TypeError as e:
            raise BadInput(
                f"{path}: scene {r['scene']}: stability features unreadable ({e})"
            ) from None
        return sc._gates(f, r["opening"])  # tuning hook, as in _choose

    def mos(r: dict) -> float:
        return -1.0 if r["gt_mos"] is None else r["gt_mos"]

    def dfm(r: dict) -> float:
        d = _att(r)["deformation_rate_pct"]
        return math.inf if d is None else d

    def stiff_keep(rs: list[dict], f: dict) -> dict:
        ok = [r for r in rs if _att(r)["success"]]
        return max(ok or rs, key=mos)

    def stiff_succ(rs: list[dict], f: dict) -> dict:
        ok = [r for r in rs if _att(r)["success"]]
        return max(ok, key=mos) if ok else f

    def deform_succ(rs: list[dict], f: dict) -> dict:
        ok = [r for r in rs if _att(r)["success"] and _att(r)["deformation_rate_pct"] is not None]
        return min(ok, key=dfm) if ok else f

    def joint(lam: float):
        def pick(rs: list[dict], f: dict) -> dict:
            ok = [
                r for r in rs if _att(r)["success"] and _att(r)["deformation_rate_pct"] is not None
            ]
            return max(ok, key=lambda r: mos(r) - lam * dfm(r)) if ok else f

        return pick

    def report(name: str, pick) -> None:
        pairs = [(fge[s], pick(by_scene[s], fge[s])) for s in scenes]
        sf, df, mf = _stats([(0, 0, f, c) for f, c in pairs], 2)
        so, do, mo = _stats([(0, 0, f, c) for f, c in pairs], 3)
        gated = [g for g in (gates_now(c) for _, c in pairs) if g]
        why: dict[str, int] = {}
        for gs in gated:
            for g in gs:
                why[g] = why.get(g, 0) + 1
        print(
            f"  {name:34s} success {sf:.2f} -> {so:.2f} | deformation {df:.2f} -> {do:.2f} %"
            f" (x{_ratio(do, df)}) | mean of stiffness {mf:.3f} -> {mo:.3f} (x{_ratio(mo, mf)})"
            f" | {len(gated)}/{len(pairs)} gated by the defaults {why}"
        )

    def in_total(better, ok_key):
        """Per scene the executed grasp best by ``better`` (a key, larger is better); then, while
        fewer scenes succeed than FGE's, the scenes whose best successful grasp loses least take
        it instead: success not below FGE's in total, the loosest reading of the target."""
        need = sum(bool(_att(fge[s])["success"]) for s in scenes)
        pick = {}
        swaps = []
        for s in scenes:
            rs = [r for r in by_scene[s] if ok_key(r)] or [fge[s]]
            a = max(rs, key=better)
            pick[s] = a
            ok = [r for r in rs if _att(r)["success"]]
            if ok and not _att(a)["success"]:
                b = max(ok, key=better)
                swaps.append((better(a) - better(b), s, b))
        have = sum(bool(_att(r)["success"]) for r in pick.values())
        for _, s, b in sorted(swaps, key=lambda t: t[0]):
            if have >= need:
                break
            pick[s] = b
            have += 1
        return lambda rs, f: pick[rs[0]["scene"]]

    report("stiffest, success kept per scene", stiff_keep)
    report("stiffest, success kept in total", in_total(mos, lambda r: True))
    report(
        "least deformation, success in total",
        in_total(lambda r: -dfm(r), lambda r: _att(r)["deformation_rate_pct"] is not None),
    )
    report("stiffest successful (else FGE's)", stiff_succ)
    report("least deformation, successful", deform_succ)
    for lam in lambdas:
        report(f"max mos - {lam} x deformation %", joint(lam))
    print("  executed grasps by the ranking that chose them: n, success, mean of stiffness")
    whys: dict[str, list[dict]] = {}
    for s in scenes:
        for r in by_scene[s]:
            whys.setdefault(r.get("why", "?"), []).append(r)
    for w, rs in sorted(whys.items()):
        print(
            f"    {w:20s} {len(rs):4d} {np.mean([_att(r)['success'] for r in rs]):.2f}"
            f" {_mean_known([r['gt_mos'] for r in rs])}"
        )


def _check_range(ap: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    """``collect`` and ``fill``: ``ap.error`` unless ``--first`` < ``--last`` and ``--first`` <
    ``--scenes`` (an empty range of scenes did nothing and exited 0)."""
    if not a.first < min(a.last, a.scenes):
        ap.error(
            f"--first {a.first} / --last {a.last} / --scenes {a.scenes}: no scene to run; "
            "expected --first < --last and --first < --scenes"
        )


def main(argv: list[str] | None = None) -> int:
    from _args import (
        ArgumentParser,
        check_backends,
        check_out_file,
        int_range,
        positive,
        seed_type,
    )

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    parsers = {}
    for name in ("collect", "fill"):
        c = parsers[name] = sub.add_parser(name)
        if name == "fill":
            c.add_argument("file", type=Path)
        default = "pybullet" if name == "collect" else None
        c.add_argument("--backend", default=default)
        default = "train" if name == "collect" else None
        c.add_argument("--split", default=default, choices=["train", "unknown"])
        c.add_argument("--scenes", type=positive, default=49)
        c.add_argument("--seed", type=seed_type, default=0 if name == "collect" else None)
        c.add_argument("--first", type=int_range(0), default=0)
        c.add_argument("--last", type=int_range(1), default=10**9)
    parsers["fill"].set_defaults(per_scene=None, order=None)
    c = parsers["collect"]
    c.add_argument("--per-scene", type=positive, default=14)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument(
        "--order",
        default="default",
        choices=["default", "oracle"],
        help="which candidates to execute: default (FGE, then four estimated rankings in turns)"
        " or oracle (also the ground-truth stiffness and true-map deformation rankings)",
    )
    parsers["fill"].add_argument("--options", action="append", default=None)
    orc = sub.add_parser("oracle")
    orc.add_argument("file", type=Path)
    s = sub.add_parser("simulate")
    s.add_argument("file", type=Path)
    s.add_argument("--options", action="append", default=None)
    a = ap.parse_args(argv)
    if a.cmd in parsers:
        _check_range(parsers[a.cmd], a)
        if a.backend is not None:
            check_backends(parsers[a.cmd], [a.backend])
    if a.cmd == "collect":
        check_out_file(parsers["collect"], a.out)
    from gentlegrasp.errors import UserError

    try:
        if a.cmd == "collect":
            collect(
                a.backend,
                a.split,
                a.scenes,
                a.seed,
                a.per_scene,
                a.out,
                a.first,
                a.last,
                a.order,
            )
        elif a.cmd == "fill":
            _check_settings(a.options or [""])
            fill(a.backend, a.split, a.scenes, a.seed, a.file, a.options or [""], a.first, a.last)
        elif a.cmd == "oracle":
            oracle(a.file)
        else:
            _check_settings(a.options or [""])
            simulate(a.file, a.options or [""])
    except (BadInput, UserError) as e:  # bad input: one line, exit 2
        print(f"stability_tune.py: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # collect / fill write a scene's records in one piece at its end: what is in the file
        # is whole, and a rerun of the same collect command resumes after its last scene
        msg = ""
        if a.cmd == "collect":
            msg = f"; {a.out} holds the scenes completed so far: rerun the same command to resume"
        elif a.cmd == "fill":
            msg = f"; {a.file} holds the choices filled so far: rerun to fill the rest"
        print(f"stability_tune.py: interrupted{msg}", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
