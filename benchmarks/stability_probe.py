"""Execute many candidates per scene and record the stiffness_stability features with the outcome.

    python benchmarks/stability_probe.py --backend pybullet --scenes 21 --seed 0 \
        --per-scene 12 --out out/probe_pybullet.jsonl

For each single-mode scene of ``gentlegrasp evaluate grasps`` (same seeds, sensor, inpainting
and pix2stiffness estimate) the ``stiffness_stability`` scorer measures its whole candidate pool
(FGE's per-orientation candidates); ``--per-scene`` of them are executed on the freshly reset
scene: FGE's first choice, the scorer's first choices and a seeded random sample of the rest.
One JSON line per executed candidate: the scene, the candidate's features (``info.stability``,
graspability, estimated mean of stiffness) and the attempt record (success, slip, deformation,
ground-truth mean of stiffness). The lines are the data the scorer's defaults were chosen on
(docs/eq8.md); the analysis is ``--analyse FILE``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np


def probe_stages(backend: str, scenes: int, seed: int, split: str = "unknown"):
    """The evaluation's own stages for paired probing: ``(args, stages, estimator, fge,
    stability)``, the FGE and stiffness_stability scorers on segmentation contact images, the
    latter returning its whole candidate pool (``top_k`` 1000, no NMS). Also used by
    stability_tune.py."""
    from gentlegrasp.evaluation import EvalArgs, StageSpec, build_stages
    from gentlegrasp_fge import (
        FGEOptions,
        FGEScorer,
        StiffnessStabilityOptions,
        StiffnessStabilityScorer,
    )

    args = EvalArgs(
        backend=StageSpec(backend, backend, {}),
        scorers=(StageSpec("fge", "fge", {"contact_source": "segmentation"}),),
        estimators=(StageSpec("pix2stiffness", "pix2stiffness", {}),),
        scenes=scenes,
        seed=seed,
        split=split,
    )
    stages = build_stages(args)
    fge = FGEScorer(FGEOptions(contact_source="segmentation"))
    ours = StiffnessStabilityScorer(
        StiffnessStabilityOptions(contact_source="segmentation", top_k=1000, nms_radius=0.0)
    )
    return args, stages, stages.estimators["pix2stiffness"], fge, ours


def grasp_key(c: Any) -> tuple[int, int, float]:
    """A candidate's place: (row, col, angle rounded to 1e-6 rad)."""
    return (int(c.row), int(c.col), round(float(c.angle), 6))


def scored_scenes(stages_: tuple, indices: Iterable[int]) -> Iterator[tuple]:
    """For each scene index: reset the backend, capture, preprocess, estimate, and score with
    FGE and with the stiffness_stability pool; yields ``(index, spec, state, frame, fge
    candidates, pool)``. ``stages_`` is what :func:`probe_stages` returns."""
    args, stages, est, fge, ours = stages_
    for index in indices:
        spec = args.scene_spec(index)
        state = stages.backend.reset(spec)
        frame = stages.make_sensor(spec.seed).capture(stages.backend)
        pp = stages.preprocess(frame)
        S = est.estimate(pp)
        yield (
            index,
            spec,
            state,
            frame,
            fge.score(pp, S, stages.gripper),
            ours.score(pp, S, stages.gripper),
        )


def probe(backend: str, scenes: int, seed: int, per_scene: int, out: Path) -> None:
    from gentlegrasp.evaluation import attempt_record, execute_attempt
    from gentlegrasp.io import atomic_write_text

    built = probe_stages(backend, scenes, seed)
    stages = built[1]
    rng = np.random.default_rng(seed)
    b = stages.backend

    written: list[str] = []
    for index, spec, state, frame, f0, pool in scored_scenes(built, range(scenes)):
        chosen: list = []
        keys: set = set()

        def take(c, why: str, chosen=chosen, keys=keys) -> None:
            k = grasp_key(c)
            if k not in keys and len(chosen) < per_scene:
                keys.add(k)
                chosen.append((c, why))

        if f0:
            match = [c for c in pool if grasp_key(c) == grasp_key(f0[0])]
            take(match[0] if match else f0[0], "fge")
        for c in pool[:3]:
            take(c, "ours")
        rest = [c for c in pool if grasp_key(c) not in keys]
        for i in rng.permutation(len(rest)):
            take(rest[int(i)], "random")
        for c, why in chosen:
            b.reset(spec)
            outcome, error = execute_attempt(b, c, stages.force)
            rec = attempt_record(c, outcome, frame, state, stages.gripper, error)
            rec.update(
                scene=index,
                why=why,
                item=rec["item"] or state.items[0].name,
                pool_score=c.info.get("pool_score", c.score),
                est_mean_stiffness=c.info.get("mean_stiffness"),
                stability=c.info.get("stability"),
                value=c.score,
            )
            written.append(json.dumps(rec) + "\n")
        print(f"scene {index}: {len(chosen)} executed", flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, "".join(written))  # at the end: an interrupted run leaves the old file


class BadInput(ValueError):
    """A probe file that cannot be analysed (one line, exit 2)."""


def _probe_rows(path: Path) -> list[dict]:
    """The executed candidates of a probe file that have features; :class:`BadInput` naming the
    file (and line) for a missing, unreadable, truncated or foreign file."""
    from _args import json_lines

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise BadInput(f"--analyse {path}: cannot read the probe file ({e})") from None
    keys = ("stability", "success", "deformation_rate_pct", "pool_score", "item")
    feats = ("alignment", "pad_contact", "torque_arm", "contact_ratio", "width", "deformation")
    rows = []
    for n, r in json_lines(path, text, BadInput):
        if not isinstance(r, dict) or [k for k in keys if k not in r]:
            raise BadInput(f"{path}:{n}: not a record of `stability_probe.py` (needs {keys})")
        st = r["stability"]
        if st and (not isinstance(st, dict) or [k for k in feats if k not in st]):
            raise BadInput(f"{path}:{n}: stability is not the scorer's features")
        if st:
            rows.append(r)
    if not rows:
        raise BadInput(f"{path}: no executed candidate with features: nothing to analyse")
    return rows


def analyse(path: Path) -> None:
    rows = _probe_rows(path)
    print(f"{len(rows)} executed candidates")

    def table(name, key, edges):
        print(f"\n{name}: bin | n | success | slip-free deformation % (n)")
        vals = np.array([key(r) for r in rows], dtype=float)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = [r for r, v in zip(rows, vals, strict=True) if lo <= v < hi]
            if not sel:
                continue
            succ = np.mean([r["success"] for r in sel])
            d = [r["deformation_rate_pct"] for r in sel if r["deformation_rate_pct"] is not None]
            dm = np.mean(d) if d else math.nan
            print(f"  [{lo:7.3f}, {hi:7.3f}) | {len(sel):3d} | {succ:4.2f} | {dm:5.2f} ({len(d)})")

    st = lambda r: r["stability"]  # noqa: E731
    table("min alignment", lambda r: min(st(r)["alignment"]), [0, 0.5, 0.7, 0.8, 0.9, 0.95, 1.01])
    table("min pad contact", lambda r: min(st(r)["pad_contact"]), [0, 0.2, 0.4, 0.6, 0.8, 1.01])
    table("torque arm m", lambda r: st(r)["torque_arm"], [0, 0.01, 0.02, 0.03, 0.05, 0.08, 1])
    table("contact ratio", lambda r: st(r)["contact_ratio"], [0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.01])
    table("width m", lambda r: st(r)["width"], [0, 0.04, 0.06, 0.08, 0.1, 0.12, 0.2])
    table("pred. deformation", lambda r: st(r)["deformation"], [0, 0.03, 0.05, 0.08, 0.12, 0.2, 9])
    table("graspability", lambda r: r["pool_score"], [0, 0.1, 0.2, 0.3, 0.4, 0.5, 1.01])
    d = [
        (st(r)["deformation"] * 100, r["deformation_rate_pct"])
        for r in rows
        if r["deformation_rate_pct"] is not None
    ]
    if len(d) > 2:
        a = np.array(d)
        print(
            f"\npredicted vs measured deformation: corr {np.corrcoef(a.T)[0, 1]:.2f} over {len(a)}"
        )
    items = sorted({r["item"] for r in rows})
    print("\nper item: n | success | slip-free deformation %")
    for it in items:
        sel = [r for r in rows if r["item"] == it]
        d = [r["deformation_rate_pct"] for r in sel if r["deformation_rate_pct"] is not None]
        print(
            f"  {it:18s} {len(sel):3d} | {np.mean([r['success'] for r in sel]):4.2f} | "
            f"{np.mean(d) if d else math.nan:5.2f} ({len(d)})"
        )


def main(argv: list[str] | None = None) -> int:
    from _args import ArgumentParser, check_backends, check_out_file, positive, seed_type

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--scenes", type=positive, default=21)
    ap.add_argument("--seed", type=seed_type, default=0)
    ap.add_argument("--per-scene", type=positive, default=12)
    ap.add_argument("--out", type=Path, default=Path("out/probe.jsonl"))
    ap.add_argument("--analyse", type=Path, default=None, help="analyse a probe file and exit")
    a = ap.parse_args(argv)
    if a.analyse is not None:
        try:
            analyse(a.analyse)
        except BadInput as e:
            ap.exit(2, f"{ap.prog}: error: {e}\n")
        return 0
    check_backends(ap, [a.backend])
    check_out_file(ap, a.out)
    probe(a.backend, a.scenes, a.seed, a.per_scene, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
