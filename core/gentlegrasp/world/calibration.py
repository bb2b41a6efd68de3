"""The calibration table both backends measure (``python -m gentlegrasp_<backend>.calibrate``):
parts of catalog items pressed from both sides at a constant force, the measured closure
against the compliance law's ``sum over pads of F / k(s)``, and reset / render timings.

A backend's script passes its backend (anything with ``reset``, ``execute``,
``observation_pose`` and ``render``) to :func:`measure` and its extra table columns to
:func:`main`; the cases, the rows, the timings and the printed table are written here once.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gentlegrasp.types import GraspCandidate, GraspOutcome, ItemPose, SceneSpec, SceneState

from .camera import sr305_intrinsics
from .catalog import get_item, k_of_score
from .transforms import make_pose, rot_y

__all__ = ["R_DOWN", "Column", "main", "measure", "press_cases", "print_table"]

#: TCP orientation of a top-down grasp closing along world y
R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: An extra column of the printed table: (header, width in characters, cell text of a row).
Column = tuple[str, int, Callable[[dict[str, Any]], str]]


def press_cases() -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(label, item, item pose (4, 4), TCP position (3,) m) of parts pressed from both sides
    along world y."""
    out = []
    for name, z_local in (("water_bottle", 0.075), ("vitamin_bottle", 0.04)):
        it = get_item(name)
        T = it.rest_pose(rot_y(math.pi / 2), (0.0, 0.0), 0.0)
        p = T[:3, :3] @ [0.0, 0.0, z_local] + T[:3, 3]
        out.append(
            (f"{name} wall (lying)", name, T, np.array([p[0], p[1], max(0.012, p[2] - 0.02)]))
        )
    out.append(
        ("juice_carton face (upright)", "juice_carton", np.eye(4), np.array([0.0, 0.0, 0.095]))
    )
    out.append(("cookie_tin side (flat)", "cookie_tin", np.eye(4), np.array([0.0, 0.0, 0.004])))
    soda = get_item("soda_bottle")
    out.append(
        (
            "soda_bottle cap (upright)",
            "soda_bottle",
            np.eye(4),
            np.array([0.0, 0.0, soda.height - 0.016]),
        )
    )
    return out


def measure(
    be: Any,
    force: float,
    *,
    compare: Callable[[SceneState, GraspCandidate], Any] | None = None,
    extra: Callable[[GraspOutcome, float, Any], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Press each part of :func:`press_cases` with ``be`` at ``force`` N, then time resets
    (table with 1 item, bin with 6) and renders (256 x 256, 640 x 480; median of 5, ms).

    ``compare(state, grasp)`` runs first for each part (e.g. the same press in another
    backend) and its result goes to ``extra(outcome, predicted closure m, result)``, whose
    fields join the part's row before ``lifted``. Returns ``{"force_n", "parts", "timings"}``.
    """
    rows = []
    for label, name, T, p in press_cases():
        g = GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, p))
        other = compare(SceneState("table", (ItemPose(name, T),)), g) if compare else None
        be.reset(SceneState("table", (ItemPose(name, T),)))
        t = time.perf_counter()
        out = be.execute(g, force=force)
        wall = time.perf_counter() - t
        s = out.info.get("pad_scores")
        if out.l_c is None or s is None:
            # (the scripts before this module read ``info["reason"]``, which no backend sets:
            # their error rows said "None")
            rows.append({"part": label, "error": out.reason})
            continue
        pred = sum(force / k_of_score(v) for v in s)
        closure = out.l_c - out.l_g
        row = {
            "part": label,
            "scores": s,
            "k_n_per_m": [float(k_of_score(v)) for v in s],
            "l_c_mm": out.l_c * 1e3,
            "closure_mm": closure * 1e3,
            "predicted_mm": pred * 1e3,
            "ratio": closure / pred,
        }
        if extra is not None:
            row.update(extra(out, pred, other))
        row["lifted"] = out.success
        row["lift_rise_mm"] = 1e3 * out.info.get("lift_rise_m", float("nan"))
        row["execute_s"] = wall
        rows.append(row)
    timings: dict[str, Any] = {}
    for mode, n in (("table", 1), ("bin", 6)):
        t = time.perf_counter()
        be.reset(SceneSpec(mode=mode, split="train", num_items=n, seed=3))
        timings[f"reset_{mode}_{n}_items_s"] = time.perf_counter() - t
    T_cam = be.observation_pose()
    for W, H in ((256, 256), (640, 480)):
        K = sr305_intrinsics(W, H)
        be.render(K, T_cam)
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            be.render(K, T_cam)
            ts.append(time.perf_counter() - t)
        timings[f"render_{W}x{H}_ms"] = float(np.median(ts) * 1e3)
    return {"force_n": force, "parts": rows, "timings": timings}


def print_table(res: dict[str, Any], columns: Sequence[Column] = ()) -> None:
    """Print :func:`measure`'s result: one row per part (``columns`` before ``lifted``), then
    the timings."""
    print(f"force {res['force_n']} N")
    print(
        f"{'part':32s} {'scores':>10s} {'l_c mm':>7s} {'closure':>8s} {'2F/k':>7s} {'ratio':>6s} "
        + "".join(f"{h:>{w}s} " for h, w, _ in columns)
        + "lifted"
    )
    for r in res["parts"]:
        if "error" in r:
            print(f"{r['part']:32s} error: {r['error']}")
            continue
        sc = "/".join(f"{v:.1f}" for v in r["scores"])
        print(
            f"{r['part']:32s} {sc:>10s} {r['l_c_mm']:7.2f} {r['closure_mm']:8.3f} "
            f"{r['predicted_mm']:7.3f} {r['ratio']:6.3f} "
            + "".join(f"{cell(r):>{w}s} " for _, w, cell in columns)
            + f"{r['lifted']}"
        )
    for k, v in res["timings"].items():
        print(f"{k}: {v:.3f}")


def main(
    argv: list[str] | None,
    doc: str,
    calibrate: Callable[..., dict[str, Any]],
    columns: Sequence[Column] = (),
) -> None:
    """Command line of a backend's calibration script (``doc``: its module docstring, the first
    line is the description): ``--force N``, ``--json OUT.json``, ``--cache-dir DIR``; runs
    ``calibrate(force, cache_dir=...)`` and prints :func:`print_table`."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--force", type=float, default=62.5)
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    res = calibrate(a.force, cache_dir=a.cache_dir)
    print_table(res, columns)
    if a.json:
        from gentlegrasp.io import atomic_write_text

        atomic_write_text(a.json, json.dumps(res, indent=1))
