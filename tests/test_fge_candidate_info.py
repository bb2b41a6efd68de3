"""The template counts in a candidate's ``info`` (contact area, also in m^2, collision in the
grasp region, finger collision; and the contact depth) against an explicit loop over the
template cells, for random contact / collision images and hand-placed peaks at every
orientation, inside and across the border."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame
from gentlegrasp_fge import FGEOptions, FGEScorer, HandTemplates, LevelSpec
from gentlegrasp_fge._engine import Peak

H, W = 48, 56


def ref_counts(contact, collision, angle, li, lj, h, g, t, missing):
    """(n_t, n_c, finger, cells outside the image) by looping over the cells (a, b) with the documented integer rotation
    and source-pixel formula (docs/fge.md)."""
    cq, sq = round(512 * math.cos(angle)), round(512 * math.sin(angle))
    n_t = n_c = finger = outside = 0
    for a in range(-g, g + 1):
        for b in range(-h - t, h + t + 1):
            x = ((W // 2) << 10) + 2 * ((lj + b) * cq - (li + a) * sq) + 1 + 512
            y = ((H // 2) << 10) + 2 * ((lj + b) * sq + (li + a) * cq) + 1 + 512
            r, c = y >> 10, x >> 10
            inside = 0 <= r < H and 0 <= c < W
            outside += not inside
            if abs(b) <= h:
                n_t += bool(inside and contact[r, c])
                n_c += bool(collision[r, c]) if inside else missing == "collision"
            else:
                finger += bool(inside and collision[r, c])
    return n_t, n_c, finger, outside


@pytest.mark.parametrize("missing", ["collision", "free"])
def test_candidate_counts_match_a_loop_over_the_cells(missing):
    rng = np.random.default_rng(11)
    contact = rng.random((H, W)) < 0.4
    collision = contact | (rng.random((H, W)) < 0.2)
    K, h, g, t = 8, 6, 2, 3
    T = HandTemplates(h, g, t, K, px_per_m=300.0, opening=(2 * h + 1) / 300.0)
    lv = LevelSpec(T, tip_depth=0.5)
    frame = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=np.full((H, W), 0.5, np.float32),
        intrinsics=CameraIntrinsics(W, H, 140.0, 140.0, W // 2, H // 2),
        T_world_cam=np.eye(4),
    )
    scorer = FGEScorer(FGEOptions(missing=missing))
    seen_finger = seen_outside = 0
    for k in range(K):
        angle = float(T.angles[k])
        for li, lj in ((0, 0), (-3, 5), (-22, 4), (10, -26), (20, 25)):
            p = Peak(0, k, angle, li, lj, 0.0, 0.0, 0.5, H // 2, W // 2)
            c = scorer._candidate(
                p, lv, frame, None, contact, collision, None, "graspability", 0.01, 0.01
            )
            want = ref_counts(contact, collision, angle, li, lj, h, g, t, missing)
            got = (
                c.info["contact_area"],
                c.info["collision_in_grasp_region"],
                c.info["finger_collision"],
            )
            assert got == want[:3], (k, li, lj)
            # the same count in m^2 at 300 px/m, and the contact level (review 35 D6): the tip
            # at 0.5 m less the 0.01 m grasp depth passed above
            assert c.info["contact_area_m2"] == pytest.approx(want[0] / 300.0**2, rel=1e-12)
            assert c.info["contact_depth_m"] == pytest.approx(0.49, abs=1e-12)
            seen_finger += want[2] > 0
            seen_outside += want[3] > 0
    assert seen_finger > 10 and seen_outside > 10  # the cases this test is for


def test_template_cells_are_the_cells_of_the_documented_formula():
    """``template_cells`` (contact, then finger cells) and ``hand_cells`` (the whole hand) give
    the pixels of the loop above, in its order (rows a, then columns b)."""
    from gentlegrasp_fge import template_cells
    from gentlegrasp_fge._engine import hand_cells

    h, g, t, K = 3, 2, 2, 6
    T = HandTemplates(h, g, t, K, 1000.0, (2 * h + 1) / 1000.0)
    for k in range(K):
        angle = float(T.angles[k])
        cq, sq = round(512 * math.cos(angle)), round(512 * math.sin(angle))
        for li, lj in ((0, 0), (-20, 25), (21, -27)):
            want: dict[str, list[tuple[int, int]]] = {"contact": [], "collision": [], "hand": []}
            for a in range(-g, g + 1):
                for b in range(-h - t, h + t + 1):
                    x = ((W // 2) << 10) + 2 * ((lj + b) * cq - (li + a) * sq) + 1 + 512
                    y = ((H // 2) << 10) + 2 * ((lj + b) * sq + (li + a) * cq) + 1 + 512
                    want["contact" if abs(b) <= h else "collision"].append((y >> 10, x >> 10))
                    want["hand"].append((y >> 10, x >> 10))
            for part in ("contact", "collision"):
                r, c = template_cells(T, k, li, lj, (H, W), part)
                assert list(zip(r.tolist(), c.tolist(), strict=True)) == want[part]
            r, c = hand_cells(T, angle, li, lj, (H, W))
            assert r.shape == (2 * g + 1, 2 * (h + t) + 1)
            assert list(zip(r.ravel().tolist(), c.ravel().tolist(), strict=True)) == want["hand"]
