"""``m = max(1, ceil(min_contact |T_t|))`` (docs/fge.md) in exact arithmetic: the float product
``min_contact * |T_t|`` of a decimal ``min_contact`` whose product with the template's area is
a whole number can land just above it (0.28 x 1125 is 315.00000000000006), and ``math.ceil``
then asked for one contact cell more than the rule says. The values are found by a search,
not typed in."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec
from gentlegrasp_fge import FGEOptions, FGEScorer, make_templates

GRIPPER = GripperSpec()
TABLE = 0.50


def _float_rounds_up_wrongly():
    """(px/m, |T_t|, min_contact, exact m) for the first template scale in 100-800 px/m and
    two-decimal ``min_contact`` whose float product with |T_t| is above the whole number that
    the decimal product is."""
    for ppm in range(100, 800):
        area = make_templates(GRIPPER, px_per_m=float(ppm), orientations=2).contact_area
        for i in range(1, 100):
            r = i / 100
            exact = Fraction(i, 100) * area
            if exact.denominator == 1 and r * area > exact:
                return float(ppm), area, r, int(exact)
    raise AssertionError("no case found")


def test_min_contact_cells_is_the_exact_ceiling():
    from gentlegrasp_fge._scorer import min_contact_cells

    found = []
    for area in (100, 200, 1125, 387, 45):
        for i in range(0, 100):
            r = i / 100
            want = max(1, math.ceil(Fraction(i, 100) * area))  # the rule on the decimal
            assert min_contact_cells(r, area) == want, (r, area)
            found += [(r, area)] if math.ceil(r * area) != want and want > 1 else []
    assert (0.07, 100) in found and (0.28, 1125) in found  # where the float product is off
    assert min_contact_cells(0.05, 387) == 20  # 19.35 rounds up
    assert min_contact_cells(0.0, 387) == 1 and min_contact_cells(1e-9, 387) == 1
    assert min_contact_cells(0.999, 1125) == 1124  # 1123.875


@pytest.mark.parametrize("short", [0, 1], ids=["exactly_m_cells", "one_cell_fewer"])
def test_a_grasp_with_exactly_m_contact_cells_is_taken(short):
    """An item of exactly m contact cells (m from the search above, where the float product
    asked for m + 1) is grasped with A_t = m; one of m - 1 cells is not."""
    ppm, area, r, m = _float_rounds_up_wrongly()
    T = make_templates(GRIPPER, px_per_m=ppm, orientations=2)
    assert math.ceil(r * area) == m + 1  # what the float product asked for
    rows = 2 * T.half_width + 1  # the contact region's extent across the fingers
    n = m - short
    cols, rem = divmod(n, rows)
    assert cols + 1 < T.half_opening  # the block fits well between the fingers
    H, W = 6 * rows, 4 * (2 * T.half_opening + 1)
    depth = np.full((H, W), TABLE)
    r0, c0 = H // 2 - rows // 2, W // 2 - cols // 2
    depth[r0 : r0 + rows, c0 : c0 + cols] = TABLE - 0.04  # n contact pixels, 40 mm tall
    depth[r0 : r0 + rem, c0 + cols] = TABLE - 0.04
    assert int((depth < TABLE).sum()) == n
    f = 100.0
    K = CameraIntrinsics(W, H, f, f, W // 2 + 2**-10, H // 2 + 2**-10)
    frame = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=depth.astype(np.float32),
        intrinsics=K,
        T_world_cam=np.eye(4),
    )
    opts = FGEOptions(px_per_m=ppm, orientations=2, min_contact=r, top_k=50, nms_radius=0.0)
    cands = FGEScorer(opts).score(frame, None, GRIPPER)
    if short:
        assert cands == []
    else:
        assert cands and all(c.info["contact_area"] == m for c in cands)
