"""check_pose accepts and rejects exactly what the np.allclose formulation does."""

from __future__ import annotations

import numpy as np

from gentlegrasp._validate import check_pose


def _reference(T: np.ndarray) -> str:
    """The checks written with np.allclose (the formulation before it was unrolled)."""
    if not np.all(np.isfinite(T)):
        return "nan"
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        return "last row"
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        return "rotation"
    return "ok"


def _got(T: np.ndarray) -> str:
    try:
        check_pose("T", T)
    except ValueError as e:
        msg = str(e)
        return "nan" if "NaN" in msg else "last row" if "last row" in msg else "rotation"
    return "ok"


def test_check_pose_matches_allclose_near_every_threshold():
    rng = np.random.default_rng(3)
    seen = set()
    for i in range(1200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = rng.normal(size=3)
        k = i % 6
        if k == 1:  # around the 1e-6 orthonormality tolerance
            T[:3, :3] += rng.normal(scale=10 ** rng.uniform(-8, -5), size=(3, 3))
        elif k == 2:  # around the 1e-9 tolerance of the last row's zeros
            T[3, :3] += rng.normal(scale=10 ** rng.uniform(-11, -8), size=3)
        elif k == 3:  # the last row's 1 (1e-9 + 1e-5 relative)
            T[3, 3] += rng.normal(scale=10 ** rng.uniform(-6, -4))
        elif k == 4:
            T[:3, :3] *= -1  # a reflection
        elif k == 5:
            T[rng.integers(4), rng.integers(4)] = np.nan if i % 12 == 5 else np.inf
        want = _reference(T)
        assert _got(T) == want, (i, T)
        seen.add(want)
    assert seen == {"ok", "nan", "last row", "rotation"}
