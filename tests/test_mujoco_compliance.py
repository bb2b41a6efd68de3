"""The contact calibration of :mod:`gentlegrasp_mujoco._compliance` on a minimal MuJoCo model:
a box pad on a slide pushed with a constant force against a box, checked against Hooke's law
(penetration = F / k) and against MuJoCo's own constraint arrays."""

from __future__ import annotations

import mujoco  # a hard dependency: missing must fail, not skip
import numpy as np
import pytest

from gentlegrasp.world import per_point_stiffness  # noqa: E402
from gentlegrasp_mujoco._compliance import pad_solref_solimp, static_row_force  # noqa: E402

XML = """
<mujoco>
  <option timestep="{dt}" gravity="0 0 0" cone="elliptic" impratio="5"/>
  <worldbody>
    <body name="block" pos="0.06 0 0">
      <joint name="block_x" type="slide" axis="1 0 0" damping="50"/>
      <geom name="block" type="box" size="0.02 0.02 0.02" mass="{mass}"/>
    </body>
    <geom name="wall" type="box" size="0.01 0.05 0.05" pos="0.09 0 0"/>
    <body name="pad" pos="0 0 0">
      <joint name="pad_x" type="slide" axis="1 0 0"/>
      <geom name="pad" type="box" size="0.005 0.0135 0.0135" mass="0.08" priority="1"/>
    </body>
  </worldbody>
  <actuator><motor name="push" joint="pad_x"/></actuator>
</mujoco>
"""


def _press(k: float, *, mass: float = 0.5, force: float = 62.5, dt: float = 0.002, bare=False):
    """Push the pad with ``force`` against a block held by a wall; return (penetration of the
    pad into the block (m), number of pad contact points, MuJoCo's rows)."""
    m = mujoco.MjModel.from_xml_string(XML.format(dt=dt, mass=mass))
    d = mujoco.MjData(m)
    pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pad")
    block = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "block")
    A = float(m.body_invweight0[m.geom_bodyid[pad], 0] + m.body_invweight0[m.geom_bodyid[block], 0])
    d.ctrl[0] = force
    d.qpos[1] = 0.0349  # pad face at 0.005 + qpos, 0.1 mm from the block's face (0.04)
    for _ in range(1500):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        rows = [i for i in range(d.ncon) if pad in d.contact.geom[i]]
        depths = np.array([-d.contact.dist[i] for i in rows])
        if rows:
            if bare:
                m.geom_solref[pad] = [-k, -2 * np.sqrt(k)]
            else:
                solref, solimp, _ = pad_solref_solimp(k, depths, A, timestep=dt)
                m.geom_solref[pad], m.geom_solimp[pad] = solref, solimp
        mujoco.mj_step(m, d)
    rows = [i for i in range(d.ncon) if pad in d.contact.geom[i]]
    pen = max(-d.contact.dist[i] for i in rows)
    return pen, len(rows), m, d, rows, A


@pytest.mark.parametrize("k", [4000.0, 15146.0, 80000.0])  # scores 0.1, 0.5, 1.0
def test_pad_obeys_hooke_law(k):
    pen, n, m, d, rows, A = _press(k)
    assert n >= 1
    assert pen == pytest.approx(62.5 / k, rel=0.01)  # F / k, not F / (mass-scaled) k
    # MuJoCo's regulariser is R = (1 - d) / d * A with exactly the summed body_invweight0
    # the calibration assumed, and each row's force is the closed form of the module docs
    total = 0.0
    for i in rows:
        adr = d.contact.efc_address[i]
        imp = d.efc_KBIP[adr, 2]
        assert d.efc_diagA[adr] == pytest.approx(A, rel=1e-12)
        assert d.efc_R[adr] == pytest.approx((1 - imp) / imp * A, rel=1e-9)
        f_row = static_row_force(-d.contact.solref[i][0], imp, -d.efc_pos[adr], A)
        assert d.efc_force[adr] == pytest.approx(f_row, rel=1e-3)
        total += d.efc_force[adr]
    assert total == pytest.approx(62.5, rel=1e-3)


def test_light_and_heavy_items_give_the_same_stiffness():
    """The law holds whatever the effective mass (the item's mass enters A, not k)."""
    light, *_ = _press(15146.0, mass=0.1)
    heavy, *_ = _press(15146.0, mass=2.0)
    assert light == pytest.approx(heavy, rel=0.01)


def test_bare_direct_solref_is_not_newtons_per_metre():
    """MuJoCo's plain solref = (-k, -b) is a per-unit-mass law: the same k gives a
    penetration far from F / k (this is why the backend calibrates)."""
    pen, *_ = _press(15146.0, bare=True)
    assert not 0.5 < pen / (62.5 / 15146.0) < 2.0


def test_per_point_rule_and_stability_bounds():
    depths = np.array([0.002, 0.001, 0.001])
    solref, solimp, k_point = pad_solref_solimp(20000.0, depths, 5.0, timestep=0.002)
    assert k_point == pytest.approx(per_point_stiffness(20000.0, depths))
    assert k_point * depths.sum() == pytest.approx(20000.0 * depths.max())
    assert solimp[0] == solimp[1] and 0.9 <= solimp[0] < 1.0  # constant impedance
    assert solref[0] < 0 and solref[1] < 0  # direct (stiffness, damping) form
    omega = np.sqrt(20000.0 * (1 - solimp[0]) * 5.0)
    assert omega * 0.002 <= 0.35 + 1e-9  # stable step
    with pytest.raises(ValueError, match="positive"):
        pad_solref_solimp(0.0, depths, 5.0, timestep=0.002)
