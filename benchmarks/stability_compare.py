"""Paired comparison of two ``gentlegrasp evaluate grasps`` runs' attempts (single mode).

Usage: ``python benchmarks/stability_compare.py BASE.jsonl:SCORER NEW.jsonl:SCORER [--estimator E]``

Pairs the attempts by scene (only scenes in both runs; the runs must share --seed, --backend
and --split: the harness seeds scene i the same way whatever --scenes is, so a short tuning run
pairs with the first scenes of a long baseline run). Prints success, slip-free deformation
(mean over attempts with a defined eq 15, as the harness's ratio of sums for one attempt per
scene), mean of stiffness and their ratios, overall and per item.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict


def _load(spec: str, estimator: str) -> dict[int, dict]:
    path, _, scorer = spec.rpartition(":")
    out = {}
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            if r["scorer"] == scorer and r["estimator"] == estimator and r["attempt"] == 0:
                out[r["scene"]] = r
    if not out:
        raise SystemExit(f"{spec}: no attempts of scorer {scorer!r} / estimator {estimator!r}")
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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("new")
    ap.add_argument("--estimator", default="pix2stiffness")
    a = ap.parse_args()
    base, new = _load(a.base, a.estimator), _load(a.new, a.estimator)
    scenes = sorted(set(base) & set(new))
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


if __name__ == "__main__":
    main()
