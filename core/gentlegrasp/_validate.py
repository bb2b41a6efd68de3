"""Small input checks shared by the value types: every message names the field, what was
expected and what arrived."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _shape_str(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"


def check_array(
    name: str,
    value: object,
    *,
    shape: Sequence[int | None],
    dtype: type | np.dtype | tuple[type | np.dtype, ...],
) -> np.ndarray:
    """Return ``value`` as an ndarray after checking its shape and dtype.

    ``shape`` uses ``None`` for "any size". ``dtype`` is one dtype or a tuple of allowed dtypes.
    Raises ``ValueError`` that names ``name``, the expected and the received shape/dtype.
    """
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(value).__name__}")
    if value.ndim != len(shape) or any(
        s is not None and s != v for s, v in zip(shape, value.shape, strict=False)
    ):
        raise ValueError(f"{name}: expected shape {_shape_str(shape)}, got {tuple(value.shape)}")
    allowed = dtype if isinstance(dtype, tuple) else (dtype,)
    if not any(value.dtype == np.dtype(d) for d in allowed):
        names = " or ".join(str(np.dtype(d)) for d in allowed)
        raise ValueError(f"{name}: expected dtype {names}, got {value.dtype}")
    return value


def check_pose(name: str, value: object) -> np.ndarray:
    """Check a 4x4 float64 rigid transform (rotation orthonormal, last row 0 0 0 1)."""
    T = check_array(name, value, shape=(4, 4), dtype=np.float64)
    # plain float arithmetic on 16 numbers (np.allclose's overhead dominated a scorer's
    # candidates); the tolerances are np.allclose's: |a - b| <= atol + 1e-5 |b|
    t = T.tolist()
    if not all(math.isfinite(v) for row in t for v in row):
        raise ValueError(f"{name}: pose contains NaN or inf")
    last = t[3]
    if (
        abs(last[0]) > 1e-9
        or abs(last[1]) > 1e-9
        or abs(last[2]) > 1e-9
        or abs(last[3] - 1.0) > 1e-9 + 1e-5
    ):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {last}")
    r0, r1, r2 = t[0][:3], t[1][:3], t[2][:3]
    rows = (r0, r1, r2)
    for i in range(3):
        for j in range(3):
            dot = rows[i][0] * rows[j][0] + rows[i][1] * rows[j][1] + rows[i][2] * rows[j][2]
            want = 1.0 if i == j else 0.0
            if not abs(dot - want) <= 1e-6 + 1e-5 * want:
                raise ValueError(f"{name}: the 3x3 block is not a rotation matrix")
    det = (
        r0[0] * (r1[1] * r2[2] - r1[2] * r2[1])
        - r0[1] * (r1[0] * r2[2] - r1[2] * r2[0])
        + r0[2] * (r1[0] * r2[1] - r1[1] * r2[0])
    )
    if det < 0:
        raise ValueError(f"{name}: the 3x3 block is not a rotation matrix")
    return T


def check_range(name: str, arr: np.ndarray, lo: float, hi: float) -> None:
    """Check that the finite values of ``arr`` lie in [lo, hi]."""
    finite = arr[np.isfinite(arr)]
    if finite.size and (finite.min() < lo or finite.max() > hi):
        raise ValueError(
            f"{name}: values must lie in [{lo}, {hi}], got [{finite.min():.4g}, {finite.max():.4g}]"
        )


def check_positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
