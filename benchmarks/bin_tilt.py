"""How the boxes rest in the clutter evaluation's initial bins: the tilt of each box from lying
on a face (degrees between world z and the nearest box axis; 0 = flat on a face).

    python benchmarks/bin_tilt.py --backend pybullet [--scenes 10] [--seed 0]

Uses the same scene seeds as ``gentlegrasp evaluate grasps --mode clutter --seed SEED`` (8
unknown items per bin). Bottles are left out: a lying cylinder may roll about its axis, so the
nearest-axis angle says nothing about whether it lies flat.
"""

from __future__ import annotations

import json

import numpy as np
from _args import ArgumentParser, check_backends, positive, seed_type

from gentlegrasp.evaluation import scene_seed
from gentlegrasp.plugins import get_registry
from gentlegrasp.types import SceneSpec


def main() -> None:
    ap = ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--scenes", type=positive, default=10)
    ap.add_argument("--seed", type=seed_type, default=0)
    ap.add_argument("--bin-items", type=positive, default=8)
    a = ap.parse_args()
    check_backends(ap, [a.backend])
    b = get_registry().create("backends", a.backend, {})
    tilts: list[float] = []
    for i in range(a.scenes):
        spec = SceneSpec(
            mode="bin", split="unknown", num_items=a.bin_items, seed=scene_seed(a.seed, i)
        )
        for it in b.reset(spec).items:
            if it.name.endswith("_box"):
                nz = float(np.abs(it.pose[2, :3]).max())
                tilts.append(float(np.degrees(np.arccos(min(1.0, nz)))))
    b.close()
    t = np.asarray(tilts)
    if not t.size:
        # no box in any bin: a median over nothing (was printed as NaN, exit 0)
        ap.exit(1, f"bin_tilt.py: no box in the {a.scenes} bins; nothing to measure\n")
    out = {
        "backend": a.backend,
        "boxes": int(t.size),
        "median_tilt_deg": round(float(np.median(t)), 1),
        "share_over_20_deg": round(float((t > 20).mean()), 2),
        "share_under_5_deg": round(float((t < 5).mean()), 2),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
