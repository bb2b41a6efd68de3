"""Measure the MuJoCo backend: compliance calibration (closure vs 2 F / k(s)) and timings.

Run ``python -m gentlegrasp_mujoco.calibrate [--force 62.5] [--json OUT.json]``. Prints one
table row per pressed part (calibrated contacts, and for comparison MuJoCo's bare direct
``solref = (-k, -2 sqrt(k))`` with the default ``solimp``), the pad force at rest, and the
render / reset times; ``--json`` also writes them.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

from gentlegrasp.types import GraspCandidate, ItemPose, SceneSpec, SceneState
from gentlegrasp.world import get_item, k_of_score, make_pose, sr305_intrinsics
from gentlegrasp.world.transforms import rot_y

from ._backend import MuJoCoBackend
from ._config import MuJoCoConfig


class _BareSolref(MuJoCoBackend):
    """The uncalibrated alternative: each pad gets ``solref = (-k, -2 sqrt(k))`` with MuJoCo's
    default ``solimp``, i.e. k read as N/m (it is acceleration per metre of penetration)."""

    def _update_compliance(self, contacts):
        info = super()._update_compliance(contacts)
        for side, ci in enumerate(info):
            if ci is not None:
                self._m.geom_solref[self._pads[side]] = [-ci[0], -2.0 * math.sqrt(ci[0])]
                self._m.geom_solimp[self._pads[side]] = [0.9, 0.95, 0.001, 0.5, 2.0]
        return info


R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _cases() -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(label, item, item pose, TCP position) of parts pressed from both sides along world y."""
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


def calibrate(force: float = 62.5, *, cache_dir: str | None = None) -> dict[str, Any]:
    """Press each part of :func:`_cases` at ``force`` N; time renders and resets."""
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache_dir))
    bare = _BareSolref(MuJoCoConfig(cache_dir=cache_dir))
    rows = []
    try:
        for label, name, T, p in _cases():
            g = GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, p))
            bare.reset(SceneState("table", (ItemPose(name, T),)))
            ob = bare.execute(g, force=force)
            be.reset(SceneState("table", (ItemPose(name, T),)))
            t = time.perf_counter()
            out = be.execute(g, force=force)
            wall = time.perf_counter() - t
            s = out.info.get("pad_scores")
            if out.l_c is None or s is None:
                rows.append({"part": label, "error": out.info.get("reason")})
                continue
            pred = sum(force / k_of_score(v) for v in s)
            closure = out.l_c - out.l_g
            rows.append(
                {
                    "part": label,
                    "scores": s,
                    "k_n_per_m": [float(k_of_score(v)) for v in s],
                    "l_c_mm": out.l_c * 1e3,
                    "closure_mm": closure * 1e3,
                    "predicted_mm": pred * 1e3,
                    "ratio": closure / pred,
                    "pad_force_n": out.info.get("pad_force_n"),
                    "bare_solref_ratio": (
                        (ob.l_c - ob.l_g) / pred if ob.l_c is not None and ob.l_g else None
                    ),
                    "lifted": out.success,
                    "lift_rise_mm": 1e3 * out.info.get("lift_rise_m", float("nan")),
                    "execute_s": wall,
                }
            )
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
    finally:
        be.close()
        bare.close()
    return {"force_n": force, "parts": rows, "timings": timings}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", type=float, default=62.5)
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    res = calibrate(a.force, cache_dir=a.cache_dir)
    print(f"force {res['force_n']} N")
    print(
        f"{'part':32s} {'scores':>10s} {'l_c mm':>7s} {'closure':>8s} {'2F/k':>7s} {'ratio':>6s} "
        f"{'pad F (N)':>11s} {'bare':>6s} lifted"
    )
    for r in res["parts"]:
        if "error" in r:
            print(f"{r['part']:32s} error: {r['error']}")
            continue
        sc = "/".join(f"{v:.1f}" for v in r["scores"])
        pf = "/".join(f"{v:.2f}" for v in r["pad_force_n"] or [])
        br = "-" if r["bare_solref_ratio"] is None else f"{r['bare_solref_ratio']:.3f}"
        print(
            f"{r['part']:32s} {sc:>10s} {r['l_c_mm']:7.2f} {r['closure_mm']:8.3f} "
            f"{r['predicted_mm']:7.3f} {r['ratio']:6.3f} {pf:>11s} {br:>6s} {r['lifted']}"
        )
    for k, v in res["timings"].items():
        print(f"{k}: {v:.3f}")
    if a.json:
        from gentlegrasp.io import atomic_write_text

        atomic_write_text(a.json, json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
