"""Stress run of a physics backend: random scenes, one FGE grasp each, every outcome checked.

    python benchmarks/stress.py --backend pybullet --attempts 1000 --seed 0 --out out/stress_pb

Attempt ``i`` draws (seeded by ``(seed, i)``) a mode (table / bin), 1-5 items of either split
and a scene seed, then runs ``reset`` (drop and settle) -> SR305 ``capture`` (seeded noise) ->
inpainting -> the plain ``fge`` scorer (no stiffness) -> ``execute`` of the best grasp at
``--force`` N. Each attempt is classified:

* ``clean``: a finite outcome within physical bounds (0 <= l_g <= l_c <= max opening) and every
  item finite and inside :data:`gentlegrasp.world.outcome.SANE_BOX` after reset and after the
  grasp;
* ``sim_unstable``: the backend detected a blow-up and reported the grasp as ``sim_unstable``
  (no openings, not a result) -- what a backend must do when one still happens;
* ``explosion``: an item outside the sane box or non-finite that the outcome did not flag;
* ``nan``: a non-finite value in the outcome;
* ``out_of_bounds``: an opening outside the bounds in an outcome not flagged unstable;
* ``error``: an exception (its message is recorded);
* ``no_candidate``: the scorer found no grasp (nothing executed; counted as clean).

Writes ``OUT/run.json`` (the header: backend, seed, force, the world revision,
:data:`gentlegrasp.world.outcome.WORLD_REVISION`, and the content hash of each item a scene may
draw, that every record depends on),
``OUT/attempts.jsonl`` (one line per attempt, appended: rerunning with the same arguments, any
``--attempts``, resumes after the last finished attempt) and ``OUT/summary.json``; prints a
table. A resume whose header differs, whose items changed (with an attempt left to run), or a
folder of records without a header with an attempt left to run, is refused in one line, exit 2,
before any work (review 42 D3: a folder of PyBullet attempts at seed 0 was continued with MuJoCo
at seed 5 and 100 N, rc 0; review 43 D2: items). A headerless folder of every asked-for attempt
is re-summarised with a warning, a header without records starts anew (review 43 D3).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from gentlegrasp.io import atomic_write_text  # noqa: E402
from gentlegrasp.types import SceneSpec  # noqa: E402
from gentlegrasp.world import GRIPPER  # noqa: E402
from gentlegrasp.world.outcome import SANE_BOX, WORLD_REVISION, opening_ok  # noqa: E402

BACKENDS = ("pybullet", "mujoco")
#: The header's ``format``: what the records of a stress folder are.
STRESS_FORMAT = "gentlegrasp.stress/1"
CATEGORIES = ("clean", "sim_unstable", "explosion", "nan", "out_of_bounds", "error")


def make_backend(name: str, cache_dir: str | None = None) -> Any:
    """A fresh backend of ``name`` with default options."""
    if name == "pybullet":
        from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

        return PyBulletBackend(PyBulletConfig(cache_dir=cache_dir))
    from gentlegrasp_mujoco import MuJoCoBackend, MuJoCoConfig

    return MuJoCoBackend(MuJoCoConfig(cache_dir=cache_dir))


def draw_scene(seed: int, i: int) -> SceneSpec:
    """Attempt ``i``'s random scene (seeded by ``(seed, i)``)."""
    rng = np.random.default_rng([seed, i])
    return SceneSpec(
        mode=str(rng.choice(["table", "bin"])),
        split=str(rng.choice(["train", "unknown"])),
        num_items=int(rng.integers(1, 6)),
        seed=int(rng.integers(0, 2**31 - 1)),
    )


def _items_sane(state: Any) -> str:
    """'' when every item's pose is finite and inside the sane box, else what is wrong."""
    for it in state.items:
        p = np.asarray(it.pose)
        if not np.all(np.isfinite(p)):
            return f"{it.name}: non-finite pose"
        t = p[:3, 3]
        if np.any(t < SANE_BOX[0]) or np.any(t > SANE_BOX[1]):
            return f"{it.name} at {np.round(t, 3).tolist()} m"
    return ""


def classify_attempt(outcome: Any, state_issue: str) -> str:
    """The attempt's category (see module docs) from its outcome (or None) and the item check."""
    if outcome is not None:
        vals = [outcome.l_c, outcome.l_g, outcome.predicted_closure, outcome.slip_close]
        if any(v is not None and not math.isfinite(v) for v in vals):
            return "nan"
    if outcome is not None and outcome.reason == "sim_unstable":
        return "sim_unstable"
    if state_issue:
        return "explosion"
    if outcome is not None:
        cap = GRIPPER.max_opening
        lc, lg = outcome.l_c, outcome.l_g
        if not (opening_ok(lc, cap) and opening_ok(lg, cap)):
            return "out_of_bounds"
        if lc is not None and (lg is None or lg > lc):
            return "out_of_bounds"
    return "clean"


def run_attempt(backend: Any, seed: int, i: int, force: float) -> dict[str, Any]:
    """One attempt; returns its JSON record."""
    from gentlegrasp.default_plugins.sensors import SR305Config, SR305Sensor
    from gentlegrasp.preprocess import inpaint_depth
    from gentlegrasp_fge import FGEScorer

    spec = draw_scene(seed, i)
    rec: dict[str, Any] = {"i": i, "scene": spec.__dict__ | {"items": list(spec.items)}}
    t0 = time.perf_counter()
    outcome = None
    try:
        state = backend.reset(spec)
        issue = _items_sane(state)
        rec["items"] = [it.name for it in state.items]
        if issue:
            rec["reset_issue"] = issue
        frame = SR305Sensor(SR305Config(seed=spec.seed)).capture(backend)
        frame = frame.replace(depth=inpaint_depth(frame.depth))
        cands = FGEScorer().score(frame, None, GRIPPER)
        if not cands:
            rec["reason"] = "no_candidate"
        else:
            t1 = time.perf_counter()
            outcome = backend.execute(cands[0], force=force)
            rec["execute_s"] = round(time.perf_counter() - t1, 3)
            rec["outcome"] = outcome.to_dict()
            rec["reason"] = outcome.reason
            issue = issue or _items_sane(backend.state())
        rec["category"] = classify_attempt(outcome, issue)
        if issue:
            rec["state_issue"] = issue
    except Exception as e:  # recorded, the run goes on
        rec["category"] = "error"
        rec["error"] = f"{type(e).__name__}: {e}"
    rec["seconds"] = round(time.perf_counter() - t0, 3)
    return rec


def summarise(records: list[dict[str, Any]], backend: str) -> dict[str, Any]:
    cats = Counter(r["category"] for r in records)
    reasons = Counter(r.get("reason", "-") for r in records if r["category"] != "error")
    ex = [r["execute_s"] for r in records if "execute_s" in r]
    return {
        "backend": backend,
        "attempts": len(records),
        "categories": {c: cats.get(c, 0) for c in CATEGORIES},
        "reasons": dict(sorted(reasons.items())),
        "mean_execute_s": round(float(np.mean(ex)), 3) if ex else None,
        "mean_attempt_s": round(float(np.mean([r["seconds"] for r in records])), 3)
        if records
        else None,
        "bad": [
            {k: r.get(k) for k in ("i", "category", "reason", "state_issue", "error")}
            for r in records
            if r["category"] != "clean"
        ],
    }


#: The option behind each header key, for messages (review 43 D3).
OPTIONS = {
    "format": "the format",
    "backend": "--backend",
    "seed": "--seed",
    "force_n": "--force",
    "world_revision": "the world revision",
}
#: Where a stress scene draws its items from (``draw_scene``: either split), for messages.
POOL = "the train and unknown splits"


def drawn_items() -> list[str]:
    """The catalog names a stress scene may draw (the items of both splits)."""
    from gentlegrasp.world import item_names

    return [*item_names("train"), *item_names("unknown")]


def header(backend: str, seed: int, force: float) -> dict[str, Any]:
    """What every record of a stress folder depends on (``OUT/run.json``): the settings, the
    world revision and the content hash of each item a scene may draw (review 43 D2)."""
    from gentlegrasp.world.catalog import item_hashes

    return {
        "format": STRESS_FORMAT,
        "backend": backend,
        "seed": seed,
        "force_n": force,
        "world_revision": WORLD_REVISION,
        "item_hashes": item_hashes(drawn_items()),
    }


def read_records(log: Path) -> list[dict[str, Any]]:
    """The attempt records ``log`` holds (none: no file); a line cut off by an interrupted run
    is skipped (its attempt is redone)."""
    if not log.is_file():
        return []
    records = []
    for line in log.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict):
            records.append(r)
    return records


def check_header(
    out: Path, want: dict[str, Any], attempts: int, ids: set[Any]
) -> tuple[str | None, str | None, dict[str, Any] | None]:
    """Whether a stress run of header ``want`` and ``attempts`` attempts can go on in ``out``,
    whose ``attempts.jsonl`` holds the records numbered ``ids``: ``(error, warning, header)``,
    the error (one line) refusing it, the warning to print, the header to write (None: keep
    the folder's).

    * No records: a fresh run, whatever header the folder has (it is rewritten).
    * Records, no header (made before stress.py wrote one): every asked-for attempt recorded
      re-summarises them with a warning (nothing runs, nothing mixes); else refused.
    * A header that differs in a setting or the world revision: refused.
    * Item hashes that differ (an item changed, added or removed since): refused where an
      attempt is left to run; a header without them (before review 43) gets today's, from here
      on (``item_hashes_recorded_after_attempts``)."""
    if not ids:
        return None, None, want
    todo = any(i not in ids for i in range(attempts))
    path = out / "run.json"
    if not path.exists():
        if not todo:
            return (
                None,
                (
                    f"warning: {out}: its {len(ids)} attempt record(s) have no run.json (made "
                    "before stress.py recorded its settings), so what they were made with is "
                    "unchecked; every asked-for attempt is there, so they are only re-summarised"
                ),
                None,
            )
        return (
            (
                f"--out {out}: holds {len(ids)} attempt record(s) but no run.json (made before "
                "stress.py recorded its backend, seed, force and world revision), so what they "
                f"were made with is unknown; use another --out, or delete {out / 'attempts.jsonl'} "
                "to start anew (a folder holding every asked-for attempt is re-summarised)"
            ),
            None,
            None,
        )
    try:
        have = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as e:
        return f"{path}: cannot be read ({type(e).__name__}); use another --out", None, None
    if not isinstance(have, dict):
        have = {}
    keys = [k for k in want if k != "item_hashes"]
    diff = [k for k in keys if have.get(k) != want[k] or type(have.get(k)) is not type(want[k])]
    if diff:
        desc = "; ".join(
            f"{OPTIONS[k]}: folder has {json.dumps(have.get(k))[:40]}, command asks "
            f"{json.dumps(want[k])}"
            for k in diff
        )
        return (
            (
                f"--out {out}: holds a stress run made otherwise ({desc}), so a resume would mix "
                "the two in one summary; use another --out, or the folder's settings"
            ),
            None,
            None,
        )
    if not todo:  # nothing runs: nothing mixes, the header stays as it is
        return None, None, None
    if "item_hashes" not in have:  # a header from before review 43: checked from here on
        return None, None, {**have, "item_hashes": want["item_hashes"],
                            "item_hashes_recorded_after_attempts": len(ids)}  # fmt: skip
    from gentlegrasp.world.catalog import item_refusal

    # the message and its way out as evaluate's and generate's (review 43 D4: from what changed)
    why = item_refusal(have["item_hashes"], want["item_hashes"], pool=POOL, into="summary")
    return (None if why is None else f"--out {out}: {why}"), None, None


def _run_todo(a: Any, todo: list[int], records: list[dict[str, Any]], log: Path) -> None:
    """Run attempts ``todo`` (parsed options ``a``), each record appended to ``records`` and
    ``log`` as it finishes."""
    backend = make_backend(a.backend, a.cache_dir)
    t0 = time.perf_counter()
    try:
        with log.open("a") as f:
            for i in todo:
                r = run_attempt(backend, a.seed, i, a.force)
                records.append(r)
                f.write(json.dumps(r) + "\n")
                f.flush()
                n = len(records)
                bad = sum(x["category"] != "clean" for x in records)
                el = time.perf_counter() - t0
                print(
                    f"\r[{n}/{a.attempts}] not clean {bad}  {el:.0f} s",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        backend.close()
        print(file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:  # loaded as a module (tests), not run as a script
        sys.path.insert(0, here)
    from _args import ArgumentParser, check_out_folder, seed_type

    ap = ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", required=True, help="pybullet or mujoco")
    ap.add_argument("--attempts", type=int, default=100)
    ap.add_argument("--seed", type=seed_type, default=0)
    ap.add_argument("--force", type=float, default=62.5, help="grip force (N)")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--cache-dir", default=None, help="folder for generated model files")
    a = ap.parse_args(argv)
    if a.backend not in BACKENDS:
        print(f"--backend: expected one of {BACKENDS}, got {a.backend!r}", file=sys.stderr)
        return 2
    if a.attempts < 1:
        print(f"--attempts: expected >= 1, got {a.attempts}", file=sys.stderr)
        return 2
    try:
        GRIPPER.check_force(a.force)
    except ValueError as e:
        print(f"--force: {e}", file=sys.stderr)
        return 2
    check_out_folder(ap, a.out)  # an existing file or a path under one (was FileExistsError)
    want = header(a.backend, a.seed, a.force)
    log = a.out / "attempts.jsonl"
    kept = read_records(log)  # read once: checked against the header, then resumed
    why, warn, head = (
        check_header(a.out, want, a.attempts, {r.get("i") for r in kept})
        if a.out.is_dir()
        else (None, None, want)
    )
    if why is not None:
        print(f"error: {why}", file=sys.stderr)
        return 2
    if warn is not None:
        print(warn, file=sys.stderr)
    a.out.mkdir(parents=True, exist_ok=True)
    if head is not None:
        atomic_write_text(a.out / "run.json", json.dumps(head, indent=1))
    records = [r for r in kept if r.get("i", -1) < a.attempts]
    done = {r["i"] for r in records}
    todo = [i for i in range(a.attempts) if i not in done]
    if todo:  # else only re-summarised: no backend started
        _run_todo(a, todo, records, log)
    records.sort(key=lambda r: r["i"])
    s = summarise(records, a.backend) | {"seed": a.seed, "force_n": a.force}
    if (a.out / "run.json").exists():  # else made before the header: its revision is unknown
        s["world_revision"] = WORLD_REVISION
    atomic_write_text(a.out / "summary.json", json.dumps(s, indent=1))
    print(f"backend {a.backend}: {s['attempts']} attempts, seed {a.seed}, {a.force} N")
    for c in CATEGORIES:
        print(f"  {c:14s} {s['categories'][c]}")
    print(f"  reasons: {s['reasons']}")
    print(f"  mean execute {s['mean_execute_s']} s, mean attempt {s['mean_attempt_s']} s")
    for b in s["bad"][:20]:
        print(f"  ! {b}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
