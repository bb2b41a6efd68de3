"""What eq 8 chooses: grasp width, slip and stiffness of the harness's single-item runs.

    python benchmarks/eq8_analysis.py out/results/single_pybullet out/results/single_mujoco

Reads each run's ``attempts.jsonl`` (``gentlegrasp evaluate grasps --mode single``) and prints,
per (scorer, estimator): the measured item width between the pads l_c, the share of "long"
grasps (l_c >= 110 mm, i.e. within 30 mm of the 2F-140's 140 mm opening: along an item's long
axis), slip while closing, success and the mean of stiffness; then, per item, eq8's mean of
stiffness and l_c against FGE's, and how eq8's long grasps end. Numbers for docs/eq8.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections import defaultdict
from pathlib import Path

LONG_MM = 110.0


def _mean(xs: list[float]) -> float:
    return statistics.mean(xs) if xs else float("nan")


#: the attempt record keys the tables read
KEYS = (
    "scorer", "estimator", "l_c_mm", "slipped_closing", "slipped", "success",
    "mean_of_stiffness", "target_item", "item",
)  # fmt: skip


def load(run: Path) -> list[dict]:
    """The attempt records of run folder ``run``; ``ValueError`` naming the file and line for a
    line that is not one (a truncated or foreign file)."""
    from _args import json_lines

    path = run / "attempts.jsonl"
    rows = []
    for n, r in json_lines(path, path.read_text(encoding="utf-8")):
        missing = [k for k in KEYS if not isinstance(r, dict) or k not in r]
        if missing:
            raise ValueError(f"{path}:{n}: not an attempt record (missing {', '.join(missing)})")
        rows.append(r)
    return rows


def report(run: Path, rows: list[dict]) -> None:
    by: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        by[(r["scorer"], r["estimator"])].append(r)
    print(f"\n## {run}\n")
    print(
        "| scorer | estimator | n | l_c mm | long grasps | slip closing | success | mean of stiffness |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for (sc, est), rs in sorted(by.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        lc = [r["l_c_mm"] for r in rs if r["l_c_mm"] is not None]
        long = [r for r in rs if (r["l_c_mm"] or 0) >= LONG_MM]
        print(
            f"| {sc} | {est} | {len(rs)} | {_mean(lc):.1f} | {len(long)}/{len(rs)} | "
            f"{_mean([float(r['slipped_closing']) for r in rs]):.0%} | "
            f"{_mean([float(r['success']) for r in rs]):.0%} | "
            f"{_mean([r['mean_of_stiffness'] for r in rs if r['mean_of_stiffness'] is not None]):.4f} |"
        )
    print("\nper item, pix2stiffness: eq8 vs fge")
    print(
        "| item | fge l_c | eq8 l_c | fge mean stiff. | eq8 mean stiff. | eq8 long grasps: ok / slipped |"
    )
    print("|---|---|---|---|---|---|")
    items = sorted({r["target_item"] or r["item"] for r in rows})
    for it in items:
        f = [r for r in by[("fge", "pix2stiffness")] if (r["target_item"] or r["item"]) == it]
        e = [r for r in by[("eq8", "pix2stiffness")] if (r["target_item"] or r["item"]) == it]
        long = [r for r in e if (r["l_c_mm"] or 0) >= LONG_MM]
        print(
            f"| {it} | {_mean([r['l_c_mm'] for r in f if r['l_c_mm']]):.0f} | "
            f"{_mean([r['l_c_mm'] for r in e if r['l_c_mm']]):.0f} | "
            f"{_mean([r['mean_of_stiffness'] for r in f]):.3f} | "
            f"{_mean([r['mean_of_stiffness'] for r in e]):.3f} | "
            f"{sum(r['success'] for r in long)} / {sum(r['slipped'] for r in long)} of {len(long)} |"
        )


def main(argv: list[str] | None = None) -> int:
    from _args import ArgumentParser

    ap = ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "runs", nargs="+", type=Path, help="output folders of `gentlegrasp evaluate grasps`"
    )
    a = ap.parse_args(argv)
    # every folder is checked before any table is printed
    loaded = []
    for p in a.runs:
        if not (p / "attempts.jsonl").is_file():
            ap.error(
                f"{p}: no attempts.jsonl (expected a `gentlegrasp evaluate grasps` output folder)"
            )
        try:
            loaded.append((p, load(p)))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            ap.error(str(e))
    for p, rows in loaded:
        report(p, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
