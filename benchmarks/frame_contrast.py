"""How strongly a stiffness map paints the boxes' brighter edge frame, against the ground truth.

    python benchmarks/frame_contrast.py --data DATA [--checkpoint RUN ...] [--out frame.json]

A box's stiffness rises from its face value towards its edges within ``falloff`` (12 mm for
most catalog boxes, :class:`gentlegrasp.world.catalog.BoxShape`), about 7 px at 256 x 256 with
the camera 0.5 m above the table: the 8-10 px bright frame of the ground-truth maps. Per box of
``--data`` (ground-truth item pixels of one ``seg.png`` label whose class is ``box``, with pixels in both
rings) the *frame contrast* is the mean stiffness on its pixels at most 4 px inside
its visible silhouette minus the mean on those more than 12 and at most 20 px inside (distance
to the nearest pixel outside the item, OpenCV's exact Euclidean distance transform), 0-255; the script prints its mean over
the boxes for the ground truth and for each ``--checkpoint``'s maps (made as
``stiffness_bounds.py`` makes them: the package's estimator, as ``gentlegrasp evaluate
stiffness``). A map that paints box tops flat scores about 0, the ground truth about 45-55.
Silhouette pixels next to an occluding item count as edge pixels too (the same for every map).
Items and classes are read as ``stiffness_bounds.py`` reads them (Pillow, PyYAML, catalogs).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _args import ArgumentParser, check_out_file  # noqa: E402
from stiffness_bounds import (  # noqa: E402
    CATALOGS,
    BoundsError,
    iter_scenes,
    load_categories,
    predict_maps,
)

#: the rings (px from the silhouette, (lo, hi]) whose mean stiffness is compared
EDGE_RING = (0.0, 4.0)
INNER_RING = (12.0, 20.0)


def box_rings(scenes: list[dict]) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """``(scene index, edge-ring mask, inner-ring mask)`` of every box with both rings."""
    import cv2

    out = []
    for si, sc in enumerate(scenes):
        for lab, cat in sc["cats"].items():
            mask = (sc["seg"] == lab) & (sc["s"] > 0)
            if cat != "box":
                continue
            dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            edge = (dist > EDGE_RING[0]) & (dist <= EDGE_RING[1])
            inner = (dist > INNER_RING[0]) & (dist <= INNER_RING[1])
            if edge.any() and inner.any():
                out.append((si, edge, inner))
    return out


def frame_contrast(
    rings: list[tuple[int, np.ndarray, np.ndarray]], maps: list[np.ndarray]
) -> float:
    """Mean over the boxes of (edge-ring mean - inner-ring mean) of ``maps`` (0-255)."""
    return float(np.mean([maps[i][e].mean() - maps[i][n].mean() for i, e, n in rings]))


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="frame_contrast.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="dataset folder to score")
    ap.add_argument("--catalog", type=Path, action="append", help="item catalog YAML (repeat)")
    ap.add_argument(
        "--checkpoint", type=Path, action="append", default=[], help="model to score (repeat)"
    )
    ap.add_argument("--out", type=Path, help="also write the numbers as JSON")
    a = ap.parse_args(argv)
    if a.out is not None:
        check_out_file(ap, a.out)
    try:
        scenes = list(iter_scenes(a.data, load_categories(a.catalog or CATALOGS), "--data"))
        rings = box_rings(scenes)
        if not rings:
            raise BoundsError(
                f"--data {a.data}: no box with pixels more than {INNER_RING[0]:g} px inside"
            )
        res = {"data": str(a.data), "boxes": len(rings)}
        res["ground truth"] = frame_contrast(rings, [sc["s"] for sc in scenes])
        for ck in a.checkpoint:
            res[str(ck)] = frame_contrast(rings, predict_maps(ck, a.data, scenes))
    except BoundsError as e:
        ap.error(str(e))
    print(f"{a.data}: frame contrast of {len(rings)} boxes (0-255)")
    for k, v in res.items():
        if k not in ("data", "boxes"):
            print(f"| {k} | {v:.1f} |")
    if a.out is not None:
        a.out.write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
