"""Paired comparison of two ``gentlegrasp evaluate grasps`` runs' attempts (single mode).

Usage: ``python benchmarks/stability_compare.py BASE.jsonl:SCORER NEW.jsonl:SCORER [--estimator E]``

Pairs the attempts by scene (only scenes in both runs; the runs must share --seed, --backend
and --split: the harness seeds scene i the same way whatever --scenes is, so a short tuning run
pairs with the first scenes of a long baseline run). Prints success, slip-free deformation
(mean over attempts with a defined eq 15, as the harness's ratio of sums for one attempt per
scene), mean of stiffness and their ratios, overall and per item; then paired 95 % bootstrap
intervals over scenes (the harness's resampling, ``numpy.random.default_rng(--seed).integers(0, n,
size=(2000, n))``) of the success difference, the deformation and mean-of-stiffness ratios and
the difference of failed attempts per scene (all attempts: also clutter episodes).
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict
from typing import NoReturn


def _sums(path: str, scorer: str, estimator: str) -> dict[int, list[float]]:
    """Per scene: [successes, attempts, deformation sum, defined, stiffness sum, with grasp]."""
    out: dict[int, list[float]] = defaultdict(lambda: [0.0] * 6)
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            if r["scorer"] != scorer or r["estimator"] != estimator:
                continue
            t = out[r["scene"]]
            t[0] += float(r["success"])
            t[1] += 1.0
            if r["deformation_rate_pct"] is not None:
                t[2] += r["deformation_rate_pct"]
                t[3] += 1.0
            if r["mean_of_stiffness"] is not None:
                t[4] += r["mean_of_stiffness"]
                t[5] += 1.0
    return out


def paired_intervals(base: str, new: str, estimator: str, seed: int) -> None:
    """Print the paired bootstrap intervals (see the module doc) of ``new`` against ``base``."""
    import numpy as np

    (pb, _, sb), (pn, _, sn) = base.rpartition(":"), new.rpartition(":")
    b, n = _sums(pb, sb, estimator), _sums(pn, sn, estimator)
    scenes = sorted(set(b) & set(n))
    B = np.array([b[s] for s in scenes])
    N = np.array([n[s] for s in scenes])
    idx = np.random.default_rng(seed).integers(0, len(scenes), size=(2000, len(scenes)))
    with np.errstate(invalid="ignore", divide="ignore"):

        def ratio(a: np.ndarray, i: int, j: int) -> np.ndarray:
            return a[idx, i].sum(axis=1) / a[idx, j].sum(axis=1)

        rows = [
            ("success difference", N[:, 0].sum() / N[:, 1].sum() - B[:, 0].sum() / B[:, 1].sum(),
             ratio(N, 0, 1) - ratio(B, 0, 1)),
            ("deformation ratio", (N[:, 2].sum() / N[:, 3].sum()) / (B[:, 2].sum() / B[:, 3].sum()),
             ratio(N, 2, 3) / ratio(B, 2, 3)),
            ("mean of stiffness ratio", (N[:, 4].sum() / N[:, 5].sum()) / (B[:, 4].sum() / B[:, 5].sum()),
             ratio(N, 4, 5) / ratio(B, 4, 5)),
            ("failed attempts per scene, difference",
             ((N[:, 1] - N[:, 0]) - (B[:, 1] - B[:, 0])).mean(),
             ((N[:, 1] - N[:, 0]) - (B[:, 1] - B[:, 0]))[idx].mean(axis=1)),
        ]  # fmt: skip
    print(f"paired over {len(scenes)} scenes (new against base), 95 % bootstrap intervals:")
    for name, point, boot in rows:
        lo, hi = np.nanpercentile(boot, [2.5, 97.5])
        f = "x{:.3f}" if "ratio" in name else "{:+.3f}"
        print(f"  {name:38s} {f.format(point)} [{f.format(lo)}, {f.format(hi)}]")


def _fail(message: str) -> NoReturn:
    """One line on stderr, exit status 2 (bad input)."""
    print(f"stability_compare.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _load(spec: str, estimator: str) -> dict[int, dict]:
    path, _, scorer = spec.rpartition(":")
    if not path or not scorer:
        _fail(f"{spec!r}: expected FILE:SCORER (an attempts .jsonl and a scorer name)")
    out = {}
    runs: dict[str, tuple] = {}
    try:
        with open(path) as f:
            for n, line in enumerate(f, 1):
                try:
                    r = json.loads(line)
                    keep = r["scorer"] == scorer and r["estimator"] == estimator
                    attempt, scene = r["attempt"], r["scene"]
                except (ValueError, KeyError, TypeError):
                    _fail(f"{path}:{n}: not an attempt record of the harness")
                if r.get("mode", "single") != "single":
                    _fail(
                        f"{path}:{n}: an attempt of a {r.get('mode')!r} run; this script "
                        "compares single-mode runs (gentlegrasp evaluate grasps --mode single)"
                    )
                run = (r.get("backend"), r.get("mode"))
                if runs.setdefault("run", run) != run:
                    _fail(
                        f"{path}:{n}: backend {run[0]!r}, earlier lines {runs['run'][0]!r}: "
                        "a file that mixes runs"
                    )
                if keep and attempt == 0:
                    out[scene] = r
    except (OSError, UnicodeDecodeError) as e:
        _fail(f"{path}: cannot read ({e})")
    if not out:
        _fail(f"{spec}: no attempts of scorer {scorer!r} / estimator {estimator!r}")
    return out


def _stats(rs: list[dict]) -> tuple[float, float, float, int]:
    succ = statistics.mean(float(r["success"]) for r in rs)
    d = [r["deformation_rate_pct"] for r in rs if r["deformation_rate_pct"] is not None]
    ms = [r["mean_of_stiffness"] for r in rs if r["mean_of_stiffness"] is not None]
    return (
        succ,
        statistics.mean(d) if d else float("nan"),
        statistics.mean(ms) if ms else float("nan"),
        len(d),
    )


def main() -> None:
    from _args import ArgumentParser, seed_type

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("new")
    ap.add_argument("--estimator", default="pix2stiffness")
    ap.add_argument(
        "--seed", type=seed_type, default=0, help="the bootstrap's seed (the run's --seed)"
    )
    a = ap.parse_args()
    base, new = _load(a.base, a.estimator), _load(a.new, a.estimator)
    scenes = sorted(set(base) & set(new))
    if not scenes:
        _fail(f"{a.base} and {a.new}: no scene in both (same --seed and --split?)")
    for key, what in (("backend", "--backend"), ("seed", "--seed"), ("item", "--split")):
        # the same scene index of runs with another backend, --seed or --split is another scene
        diff = [s for s in scenes if base[s].get(key) != new[s].get(key)]
        if diff:
            s = diff[0]
            _fail(
                f"{a.base} and {a.new}: scene {s} differs ({key} {base[s].get(key)!r} against "
                f"{new[s].get(key)!r}): runs of another {what} do not pair"
            )
    groups: dict[str, list[int]] = defaultdict(list)
    for s in scenes:
        groups[base[s]["target_item"] or base[s]["item"]].append(s)
    print(f"{len(scenes)} paired scenes")
    print(
        f"{'item':18s} {'n':>3s} | {'success b/n':>11s} | {'deform % b/n (n def)':>22s} | {'mean stiff b/n':>14s}"
    )
    for name, ss in [("ALL", scenes), *sorted(groups.items())]:
        sb, db, mb, nb = _stats([base[s] for s in ss])
        sn, dn, mn, nn = _stats([new[s] for s in ss])
        print(
            f"{name:18s} {len(ss):3d} | {sb:4.2f} {sn:4.2f}   | {db:5.2f} {dn:5.2f} ({nb:2d}/{nn:2d}) x{dn / db:4.2f} |"
            f" {mb:.3f} {mn:.3f} x{mn / mb:4.2f}"
        )
    wins = sum(new[s]["success"] and not base[s]["success"] for s in scenes)
    losses = sum(base[s]["success"] and not new[s]["success"] for s in scenes)
    print(f"success: {wins} scenes won, {losses} lost against the base")
    paired_intervals(a.base, a.new, a.estimator, a.seed)


if __name__ == "__main__":
    main()
