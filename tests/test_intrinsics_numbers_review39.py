"""Review 39 D3: ``CameraIntrinsics`` (public API: a sensor plugin builds one) refused a 0-d
NumPy array (what ``np.load(...)["fx"]`` gives from a calibration ``.npz``), a ``Decimal`` and a
``Fraction`` for fx / fy / cx / cy: "expected a positive finite number, got array(600.)".
Any real number ``float()`` takes is accepted and stored as a float; bool, str, NaN, inf and
an int beyond float range are refused. ``finite_float`` falls back to ``float()`` for such
objects (those with ``__float__``, not bool / str)."""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics
from gentlegrasp._validate import finite_float


def test_intrinsics_from_a_calibration_npz(tmp_path: Path) -> None:
    np.savez(tmp_path / "calib.npz", fx=600.0, fy=600.0, cx=319.5, cy=239.5)
    z = np.load(tmp_path / "calib.npz")
    assert z["fx"].shape == ()  # a 0-d array, not a float
    k = CameraIntrinsics(640, 480, z["fx"], z["fy"], z["cx"], z["cy"])
    assert [type(v) for v in (k.fx, k.fy, k.cx, k.cy)] == [float] * 4
    assert (k.fx, k.fy, k.cx, k.cy) == (600.0, 600.0, 319.5, 239.5)
    np.testing.assert_array_equal(k.matrix, [[600, 0, 319.5], [0, 600, 239.5], [0, 0, 1]])
    # hfov = 2 atan(320 / 600), in degrees: 56.1455...
    assert k.fov_deg[0] == pytest.approx(2 * np.degrees(np.arctan(320 / 600)))


@pytest.mark.parametrize("v", [Decimal("500"), Fraction(500), np.array(500), np.float32(500)])
def test_intrinsics_take_any_real_number(v: object) -> None:
    k = CameraIntrinsics(64, 48, v, v, v, v)
    assert (k.fx, k.cx) == (500.0, 500.0) and type(k.fx) is float


@pytest.mark.parametrize(
    "v",
    [
        True,
        "600",
        float("nan"),
        float("inf"),
        10**400,
        Decimal("NaN"),
        Decimal("1e400"),
        Fraction(10**400),
        np.array(np.nan),
        np.array([600.0]),  # one value, but not a 0-d array
        np.array(True),
        np.array("600"),
        1 + 0j,
        None,
    ],
)
def test_intrinsics_refuse_what_is_not_a_finite_real(v: object) -> None:
    with pytest.raises(ValueError, match=r"CameraIntrinsics\.fx: expected a positive finite"):
        CameraIntrinsics(64, 48, v, 80.0, 31.5, 23.5)
    with pytest.raises(ValueError, match=r"CameraIntrinsics\.cy: expected a finite number"):
        CameraIntrinsics(64, 48, 80.0, 80.0, 31.5, v)


def test_a_negative_focal_length_is_still_refused() -> None:
    with pytest.raises(ValueError, match=r"CameraIntrinsics\.fx: .*got Decimal\('-1'\)"):
        CameraIntrinsics(64, 48, Decimal("-1"), 80.0, 31.5, 23.5)


@pytest.mark.parametrize(
    ("v", "want"),
    [
        (np.array(2.5), 2.5),
        (np.array(3, np.int16), 3.0),
        (Decimal("0.5"), 0.5),
        (Fraction(1, 4), 0.25),
        (Decimal("1e400"), None),  # float() gives inf
        (Fraction(10**400), None),  # float() raises OverflowError
        (Decimal("sNaN"), None),  # float() raises ValueError
        (np.array([1.0]), None),
        (np.array(False), None),
        (b"1", None),
    ],
)
def test_finite_float_falls_back_to_float(v: object, want: float | None) -> None:
    assert finite_float(v) == want
