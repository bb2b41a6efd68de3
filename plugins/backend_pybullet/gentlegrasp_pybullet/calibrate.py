"""Measure the PyBullet backend: compliance calibration (closure vs 2 F / k(s)) and timings.

Run ``python -m gentlegrasp_pybullet.calibrate [--force 62.5] [--json OUT.json]``. Prints one
table row per pressed part and the render / reset times; ``--json`` also writes them. The
cases, rows and table are :mod:`gentlegrasp.world.calibration`'s.
"""

from __future__ import annotations

from typing import Any

from gentlegrasp.world import calibration

from ._backend import PyBulletBackend
from ._config import PyBulletConfig


def calibrate(force: float = 62.5, *, cache_dir: str | None = None) -> dict[str, Any]:
    """Press each part of :func:`gentlegrasp.world.calibration.press_cases` at ``force`` N;
    time renders and resets."""
    be = PyBulletBackend(PyBulletConfig(cache_dir=cache_dir))
    try:
        return calibration.measure(be, force)
    finally:
        be.close()


def main(argv: list[str] | None = None) -> None:
    calibration.main(argv, __doc__, calibrate)


if __name__ == "__main__":
    main()
