"""docs/fge.md said "square pixels assumed", but the SR305 256 x 256 capture has fx != fy by
1.2 %. What the code does: one scale ``sqrt(fx fy) / (z_tip - grasp_depth / 2)`` for both image
axes. This pins it on a frame with the SR305's intrinsics, and checks the docs' numbers for its
effect against a computation from the intrinsics alone."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from gentlegrasp import CameraIntrinsics, Frame, GripperSpec
from gentlegrasp.world import sr305_intrinsics
from gentlegrasp_fge import FGEOptions, FGEScorer, make_templates

REPO_DOC = Path(__file__).resolve().parents[1] / "docs" / "fge.md"


def test_the_scorer_uses_sqrt_fx_fy_on_both_axes():
    K = sr305_intrinsics(256, 256)
    assert abs(K.fy / K.fx - 1 - 0.0116) < 5e-5  # the 1.2 % of the review
    depth = np.full((256, 256), 0.5, np.float32)
    depth[100:156, 110:146] = 0.45  # a 50 mm tall box
    frame = Frame(
        rgb=np.zeros((256, 256, 3), np.uint8), depth=depth, intrinsics=K, T_world_cam=np.eye(4)
    )
    g = GripperSpec()
    cands = FGEScorer(FGEOptions(orientations=4)).score(frame, None, g)
    assert cands
    for c in cands:
        tip = float(c.pose_cam[2, 3])  # the fingertip depth
        want = math.sqrt(K.fx * K.fy) / (tip - g.grasp_depth / 2)
        assert math.isclose(c.info["px_per_m"], want, rel_tol=1e-12), (c.info["px_per_m"], want)


def test_the_templates_used_are_those_of_sqrt_fx_fy():
    """Review 31: the test above compares ``info["px_per_m"]``, a reported number; templates
    built at another scale would pass it. Here the contact count pins the scale the engine
    used: a vertical bar 10 columns wide, gripped across it (angle 0), lies in the contact
    template over 10 x (2 g + 1) cells, g the template's half finger width. With fx = 200 and
    fy = 300 (a camera far from square, so that the rounded templates differ) and the pads'
    middle at z = 0.48 m, g is 6 at sqrt(fx fy) / z (130 cells), 5 at fx / z (110), 8 at fy / z (170) and 7 at
    (fx + fy) / 2 / z (150)."""
    K = CameraIntrinsics(fx=200.0, fy=300.0, cx=128.0, cy=128.0, width=256, height=256)
    depth = np.full((256, 256), 0.5, np.float32)
    depth[60:200, 120:130] = 0.45  # rows 60-199: longer than the finger, across any candidate
    frame = Frame(
        rgb=np.zeros((256, 256, 3), np.uint8), depth=depth, intrinsics=K, T_world_cam=np.eye(4)
    )
    g = GripperSpec()
    cands = FGEScorer(FGEOptions(orientations=4, top_k=40, nms_radius=0.0)).score(frame, None, g)
    across = [c for c in cands if c.angle == 0.0 and 60 + 20 <= c.row < 200 - 20]
    assert len(across) >= 10, [(c.angle, c.row, c.col) for c in cands]
    for c in across:
        z = float(c.pose_cam[2, 3]) - g.grasp_depth / 2
        assert math.isclose(z, 0.48, abs_tol=1e-6), z  # tips 0.04 m below the top
        T = make_templates(g, px_per_m=math.sqrt(K.fx * K.fy) / z, orientations=4)
        assert c.info["template_px"] == {
            "half_opening": T.half_opening,
            "half_width": T.half_width,
            "thickness": T.thickness,
        }
        assert T.half_width == 6  # the geometry above: 5 / 8 / 7 at the other scales
        assert c.info["contact_area"] == 10 * (2 * T.half_width + 1) == 130, c.info


def test_the_docs_state_the_effect_with_the_right_numbers():
    K = sr305_intrinsics(256, 256)
    text = " ".join(REPO_DOC.read_text().split())
    assert "square pixels assumed" not in text.lower()
    f = math.sqrt(K.fx * K.fy)

    def metres(length_m: float, angle_deg: float) -> tuple[float, float]:
        """A template side of ``length_m`` at the lattice angle: its length in metres (mm) and
        metric angle, from a pixel spanning z / fx along the columns and z / fy along the rows."""
        a = math.radians(angle_deg)
        z = 0.4  # any depth: it cancels
        n = length_m * f / z
        dx, dy = n * math.cos(a) * z / K.fx, n * math.sin(a) * z / K.fy
        return math.hypot(dx, dy) * 1000, math.degrees(math.atan2(dy, dx))

    assert f"x{math.sqrt(K.fy / K.fx):.4f} along the columns" in text
    assert f"x{math.sqrt(K.fx / K.fy):.4f} along the rows" in text
    at0, at90, at45 = metres(0.14, 0), metres(0.14, 90), metres(0.14, 45)
    assert (
        f"spans {at0[0]:.1f} mm at angle 0, {at90[0]:.1f} mm at 90 degrees, {at45[0]:.1f}" in text
    )
    w0, w90 = metres(0.027, 90)[0], metres(0.027, 0)[0]  # across the closing direction
    assert f"finger width {min(w0, w90):.1f}-{max(w0, w90):.1f} mm" in text
    worst = max(abs(metres(0.14, a / 10)[1] - a / 10) for a in range(0, 901))
    assert f"up to {worst:.2f} degrees" in text
    assert re.search(r"fx` 248\.32, `fy` 251\.21", text)
