"""Small input checks shared by the value types: every message names the field, what was
expected and what arrived."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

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
    if not np.isfinite(T).all():
        raise ValueError(f"{name}: pose contains NaN or inf")
    # np.allclose(a, b, atol) on finite values: |a - b| <= atol + 1e-5 |b|, written out
    # (allclose's general machinery cost more than the rest of a scene's bookkeeping)
    if not (np.abs(T[3] - _LAST_ROW) <= 1e-9 + 1e-5 * _LAST_ROW).all():
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not (np.abs(R @ R.T - _EYE3) <= 1e-6 + 1e-5 * _EYE3).all() or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: the 3x3 block is not a rotation matrix")
    return T


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def poses_ok(value: object, n: int) -> bool:
    """Whether ``value`` is an (n, 4, 4) float64 stack of which every pose passes
    :func:`check_pose` (the same tests on the whole stack at once; no message: a caller that
    gets False checks the poses one by one for the error)."""
    if not (
        isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (n, 4, 4)
    ):
        return False
    if not np.isfinite(value).all():
        return False
    if not (np.abs(value[:, 3] - _LAST_ROW) <= 1e-9 + 1e-5 * _LAST_ROW).all():
        return False
    R = value[:, :3, :3]
    if not (np.abs(R @ R.transpose(0, 2, 1) - _EYE3) <= 1e-6 + 1e-5 * _EYE3).all():
        return False
    return n == 0 or not (np.linalg.det(R) < 0).any()


def check_range(name: str, arr: np.ndarray, lo: float, hi: float) -> None:
    """Check that the finite values of ``arr`` lie in [lo, hi]."""
    finite = arr[np.isfinite(arr)]
    if finite.size and (finite.min() < lo or finite.max() > hi):
        raise ValueError(
            f"{name}: values must lie in [{lo}, {hi}], got [{finite.min():.4g}, {finite.max():.4g}]"
        )


def check_positive(name: str, value: Any, show: Callable[[Any], str] | None = None) -> float:
    """``value`` as a float where it is a positive finite real number (:func:`finite_float`),
    else a ``ValueError`` naming ``name``, the value written by ``show`` (default
    :func:`number_text`)."""
    f = finite_float(value)
    if f is None or f <= 0:
        text = (show or number_text)(value)
        raise ValueError(f"{name}: expected a positive finite number, got {text}")
    return f


def finite_float(value: Any) -> float | None:
    """``value`` as a float when it is a real number (int or float, NumPy's too; not a bool)
    that is finite as a float, else None: NaN, +-inf, a non-number, and an int beyond float
    range. JSON allows one: Python's ``json`` reads a 400-digit number as an int, on which
    ``float()`` and ``math.isfinite`` raise OverflowError and ``np.isfinite`` TypeError.
    Another object that ``float()`` takes through ``__float__`` counts as well: a 0-d
    ``ndarray`` of ints or floats (``np.load(...)["fx"]``), ``Decimal``, ``Fraction`` (review
    39 D3); not a str, bytes, complex or an array of more than one dimension or another dtype."""
    if isinstance(value, bool | np.bool_ | str | bytes | complex | np.complexfloating):
        return None
    if not isinstance(value, int | float | np.integer | np.floating):
        if isinstance(value, np.ndarray):
            if value.ndim != 0 or value.dtype.kind not in "iuf":
                return None
        elif not hasattr(type(value), "__float__"):
            return None
    try:
        f = float(value)
    except (OverflowError, TypeError, ValueError):  # an int beyond float range; a bad __float__
        return None
    return f if math.isfinite(f) else None


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` is a real number finite as a float (see :func:`finite_float`)."""
    return finite_float(value) is not None


def json_text(value: Any, limit: int = 24) -> str:
    """``value`` as a JSON file holds it (``true``, ``"64"``, ``null``) cut to ``limit``
    characters as :func:`number_text` cuts, for messages about a value read from JSON (review
    42 D8); a value JSON has no spelling for (a NumPy int, a tuple) as :func:`number_text`."""
    if value is None or type(value) in (bool, int, float, str, list, dict):
        import json

        try:
            text = json.dumps(value)
        except (TypeError, ValueError):  # a non-JSON value inside a list, an int too long
            return number_text(value, limit)
        if len(text) <= limit:
            return text
        if type(value) is int:
            return f"{text[: limit - 12]}... ({len(text.lstrip('-'))} digits)"
        return text[: limit - 3] + "..."
    return number_text(value, limit)


def json_kind(value: Any) -> str:
    """What a JSON value is, in words (``null``, ``true``, ``an array``, ``a string``, ``a
    number``, ``an object``); a Python value JSON does not have as its type's name."""
    if value is None or type(value) is bool:
        return json_text(value)
    kinds = {list: "an array", str: "a string", int: "a number", float: "a number"}
    return kinds.get(type(value), "an object" if type(value) is dict else type(value).__name__)


def number_text(value: Any, limit: int = 24) -> str:
    """``repr(value)`` cut to ``limit`` characters for a message (a 400-digit int as its first
    digits, ``...`` and its number of digits)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    if isinstance(value, int):
        return f"{text[: limit - 12]}... ({len(str(abs(value)))} digits)"
    return text[: limit - 3] + "..."
