"""Measure the MuJoCo backend: compliance calibration (closure vs 2 F / k(s)) and timings.

Run ``python -m gentlegrasp_mujoco.calibrate [--force 62.5] [--json OUT.json]``. Prints one
table row per pressed part (calibrated contacts, and for comparison MuJoCo's bare direct
``solref = (-k, -2 sqrt(k))`` with the default ``solimp``), the pad force at rest, and the
render / reset times; ``--json`` also writes them. The cases, rows and table are
:mod:`gentlegrasp.world.calibration`'s.
"""

from __future__ import annotations

import math
from typing import Any

from gentlegrasp.types import GraspCandidate, GraspOutcome, SceneState
from gentlegrasp.world import calibration

from ._backend import MuJoCoBackend
from ._config import MuJoCoConfig


class _BareSolref(MuJoCoBackend):
    """The uncalibrated alternative: each pad gets ``solref = (-k, -2 sqrt(k))`` with MuJoCo's
    default ``solimp``, i.e. k read as N/m (it is acceleration per metre of penetration)."""

    def _update_compliance(self, contacts):
        info = super()._update_compliance(contacts)
        for side, ci in enumerate(info):
            if ci is not None:
                self._m.geom_solref[self._finger_geoms[side]] = [-ci[0], -2.0 * math.sqrt(ci[0])]
                self._m.geom_solimp[self._finger_geoms[side]] = [0.9, 0.95, 0.001, 0.5, 2.0]
        return info


def _extra(out: GraspOutcome, pred: float, bare: GraspOutcome) -> dict[str, Any]:
    """The MuJoCo columns: pad forces at rest (N) and the bare solref's closure ratio."""
    return {
        "pad_force_n": out.info.get("pad_force_n"),
        "bare_solref_ratio": (
            (bare.l_c - bare.l_g) / pred if bare.l_c is not None and bare.l_g else None
        ),
    }


#: printed after the ratio: pad forces and the bare solref's ratio
COLUMNS: list[calibration.Column] = [
    ("pad F (N)", 11, lambda r: "/".join(f"{v:.2f}" for v in r["pad_force_n"] or [])),
    (
        "bare",
        6,
        lambda r: "-" if r["bare_solref_ratio"] is None else f"{r['bare_solref_ratio']:.3f}",
    ),
]


def calibrate(force: float = 62.5, *, cache_dir: str | None = None) -> dict[str, Any]:
    """Press each part of :func:`gentlegrasp.world.calibration.press_cases` at ``force`` N (and
    with the bare solref for comparison); time renders and resets."""
    be = MuJoCoBackend(MuJoCoConfig(cache_dir=cache_dir))
    bare = _BareSolref(MuJoCoConfig(cache_dir=cache_dir))

    def press_bare(state: SceneState, g: GraspCandidate) -> GraspOutcome:
        bare.reset(state)
        return bare.execute(g, force=force)

    try:
        return calibration.measure(be, force, compare=press_bare, extra=_extra)
    finally:
        be.close()
        bare.close()


def main(argv: list[str] | None = None) -> None:
    calibration.main(argv, __doc__, calibrate, COLUMNS)


if __name__ == "__main__":
    main()
