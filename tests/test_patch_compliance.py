"""Both backends: each pad's stiffness is the item's field averaged over the patch it presses.

The cracker box has a soft face centre and hard edges (catalog: face 24, edge 70, corner 86
Shore-like). Lying flat, a 27 x 65 mm pad covers its full 55 mm height, so the patch holds soft
centre and hard rims; the contact points, at the patch corners, sit on the hard rims. The
reference stiffness is computed here by plain geometry (a fine grid over the pad rectangle
clipped to the face), not by the backends' patch code.
"""

from __future__ import annotations

import numpy as np
import pytest
from _physics_helpers import make_backend, pad_patch_k

from gentlegrasp.types import GraspCandidate, ItemPose, SceneState
from gentlegrasp.world import get_item, k_of_score, make_pose

R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F = 62.5
Z_TCP = 0.005


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ggcache"))


def _pk(item, x_c: float, side: float) -> float:
    return pad_patch_k(item, side=side, z_tcp=Z_TCP, x_c=x_c, n=300)


@pytest.mark.parametrize("backend_name", ["pybullet", "mujoco"])
def test_closure_follows_the_patch_average_and_soft_centre_deforms_more(backend_name, cache):
    it = get_item("cracker_box")
    be = make_backend(backend_name, cache)
    try:
        out = {}
        for where, x_c in (("centre", 0.0), ("end", 0.09)):
            be.reset(SceneState("table", (ItemPose("cracker_box", np.eye(4)),)))
            g = GraspCandidate(
                0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, (x_c, 0.0, Z_TCP))
            )
            o = be.execute(g, force=F)
            assert o.success and not o.slipped, (where, o.reason, o.slip_close, o.slip_lift)
            expected = F / _pk(it, x_c, -1.0) + F / _pk(it, x_c, 1.0)
            closure = o.l_c - o.l_g
            assert closure == pytest.approx(expected, rel=0.10), (where, closure, expected)
            # what the contact points alone (patch corners, on the hard rims) would predict
            corners = [[x_c + dx, 0.0575, z] for dx in (-0.0135, 0.0135) for z in (0.006, 0.054)]
            k_corner = float(np.mean(k_of_score(it.stiffness_at(np.array(corners)))))
            assert abs(closure - 2 * F / k_corner) > 0.15 * closure
            assert o.predicted_closure == pytest.approx(expected, rel=0.05)
            assert o.deformation_rate is not None
            out[where] = o
        # the soft centre deforms measurably more than the stiffer end
        assert out["centre"].deformation_rate > 1.12 * out["end"].deformation_rate
    finally:
        be.close()
