"""Pins both backends' public behaviour across the move of their shared logic into
:mod:`gentlegrasp.world.simbase` (issue 14 item 4): scene building from a seeded
:class:`SceneSpec` (drop, settle, re-drop of strays), loading a :class:`SceneState`, the
removal of strays that stay out of the bin, ``state()``, a render, and one fixed grasp per
scene (``GraspOutcome.to_dict()``).

The values in :data:`REFERENCE` were computed from the code BEFORE the refactor (commit
c65783f, each backend with its own copy of reset / state / _redrop_strays / the execute
preamble) by running this file: ``PYTHONPATH=core:plugins/... python tests/test_simbase_pin.py``
prints them afresh. Floats compare to 1e-9 relative (1e-12 absolute); images compare by the
SHA-256 of their bytes (depth and stiffness rounded to 1 um / 1e-6 first). A change of the
physics on purpose needs a fresh reference, said so in the commit, or a rule in
:func:`_since_reference` that turns the reference's values into the new ones (each names its
review defect and checks that the reference's values are the case it covers).

The stored values are the Intel Xeon's (:data:`REFERENCE`) and, per CPU key, other CPUs'
(``tests/data/simbase_pin_by_cpu.json``), all made with c65783f's code: another CPU moves last
bits (an AMD EPYC settles one MuJoCo pile 2e-9 m elsewhere). On a CPU with stored values the
record must match them; on another the test runs this file with c65783f's code here
(``tests/_reference_code.py``) and compares with that; without that commit in git it fails and
says why. ``python tests/test_simbase_pin.py --store`` runs c65783f's code here and stores this
CPU's values.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import mujoco  # noqa: F401  hard dependencies: missing must fail, not skip
import numpy as np
import pybullet  # noqa: F401
import pytest
from _reference_code import cpu_key, expected, made_here, write_reference_json

from gentlegrasp.types import (
    GraspCandidate,
    ItemPose,
    SceneSpec,
    SceneState,
    unexplained_closure,
)
from gentlegrasp.world import BIN, get_item, make_pose, sr305_intrinsics
from gentlegrasp.world.simbase import GUARD_DEPTH

#: TCP pose for a top-down grasp closing along world y
R_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

SCENES: dict[str, SceneSpec] = {
    "table_2": SceneSpec(mode="table", split="train", num_items=2, seed=11),
    "bin_5_redrop": SceneSpec(mode="bin", split="train", num_items=5, seed=3),  # strays re-dropped
    "bin_3": SceneSpec(mode="bin", split="unknown", num_items=3, seed=5),
}


def _make(name: str, cache: str) -> Any:
    if name == "pybullet":
        from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

        return PyBulletBackend(PyBulletConfig(cache_dir=cache))
    from gentlegrasp_mujoco import MuJoCoBackend, MuJoCoConfig

    return MuJoCoBackend(MuJoCoConfig(cache_dir=cache))


def _floats(x: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1)]


def _poses(state: SceneState) -> list[list[Any]]:
    """[name, 12 floats of the pose's top 3 rows] per item."""
    return [[it.name, *_floats(it.pose[:3])] for it in state.items]


def _hash(a: np.ndarray, decimals: int | None = None) -> str:
    a = np.asarray(a)
    if decimals is not None:
        a = np.nan_to_num(np.round(a.astype(np.float64), decimals), nan=-1.0)
    return hashlib.sha256(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes()).hexdigest()[
        :16
    ]


def _grasp_at(it: ItemPose) -> GraspCandidate:
    """Top-down grasp at the item's centre of mass (world), no lower than 12 mm."""
    com = get_item(it.name).mass_properties()[1]
    c = it.pose[:3, :3] @ com + it.pose[:3, 3]
    p = (float(c[0]), float(c[1]), max(0.012, float(c[2])))
    return GraspCandidate(0, 0, 0.0, 0.13, 0.5, 1.0, pose_world=make_pose(R_DOWN, p))


def _record(name: str, cache: str) -> dict[str, Any]:
    """Everything pinned for one backend (JSON-able)."""
    be = _make(name, cache)
    out: dict[str, Any] = {}
    try:
        K = sr305_intrinsics(64, 48)
        for key, spec in SCENES.items():
            st = be.reset(spec)
            rec: dict[str, Any] = {"settled_steps": be._settled_steps, "poses": _poses(st)}
            T = be.observation_pose()
            rec["camera"] = _floats(T[:3])
            r = be.render(K, T)
            rec["render"] = {
                "rgb": _hash(r.rgb),
                "depth": _hash(r.depth, 6),
                "labels": _hash(r.segmentation),
                "stiffness": _hash(r.stiffness, 6),
            }
            rec["grasp"] = _measured(be.execute(_grasp_at(st.items[0]), force=40.0).to_dict())
            rec["after_grasp"] = _poses(be.state())
            # a saved state loads at its poses as they are; the same grasp from there
            back = be.reset(st)
            rec["reloaded_at_saved_poses"] = all(
                np.allclose(a.pose, b.pose, rtol=0.0, atol=1e-9)
                for a, b in zip(st.items, back.items, strict=True)
            )
            rec["grasp_reloaded"] = _measured(
                be.execute(_grasp_at(st.items[0]), force=40.0).to_dict()
            )
            out[key] = rec
        # strays: one item put 0.3 m beside the bin is removed without re-drop tries (the others
        # keep their poses), or re-dropped (seeded) into the bin with one try
        st = be.reset(SceneState("bin", tuple(be.state().items)))
        outside = np.array(st.items[1].pose)
        outside[0, 3] += BIN.inner[0] / 2 + 0.3
        for tries in (0, 1):
            be.reset(st)
            be._set_item_pose(1, outside)
            be._redrop_strays(np.random.default_rng(9), tries=tries)
            out[f"strays_tries_{tries}"] = {
                "settled_steps": be._settled_steps,
                "poses": _poses(be.state()),
            }
    finally:
        be.close()
    return out


#: Outcome keys that GraspOutcome derives from the measured ones (eq 15, the slip flags); their
#: rules are tested in tests/test_core_types.py, so the pin holds the backend's measurements.
DERIVED = {"deformation_rate_pct", "slipped", "slipped_closing", "slipped_lift",
           "closure_unexplained"}  # fmt: skip


def _measured(d: Any) -> Any:
    """``d`` without the :data:`DERIVED` keys of every outcome dict in it."""
    if isinstance(d, dict):
        drop = DERIVED if "force_n" in d else set()
        return {k: _measured(v) for k, v in d.items() if k not in drop}
    if isinstance(d, list):
        return [_measured(v) for v in d]
    return d


def _since_reference(want: dict[str, Any], got: dict[str, Any], backend: str) -> dict[str, Any]:
    """The reference record ``want`` (one backend) with the deliberate changes made since
    :data:`REFERENCE_COMMIT` applied; ``got`` only says which grasps a rule covers, and each rule
    first checks that the reference's values are such a case.

    * Review 38 D3: a start pose (0.10 m above the grasp pose, where the arm is teleported) that
      already cuts into an item blocks the approach before the first step: ``unreachable``,
      nothing closed, no item moved. The reference's guard fired within the approach's first
      millimetre there (then closed, and MuJoCo called it "slipped" after kicking the items).
    * Review 38 D2: a ``dropped`` grasp whose closure the compliance does not explain
      (:func:`gentlegrasp.types.unexplained_closure`) is ``slipped``, ``dropped`` false.
    * Review 38 D4: MuJoCo lights a render as PyBullet does (it clipped light colours to
      white), so its RGB is not the reference's: MuJoCo's ``render.rgb`` hash is not pinned
      here (depth, labels and stiffness still are); tests/test_cross_backend.py checks its
      colours against PyBullet's.
    """
    want = json.loads(json.dumps(want))
    for key, rec in want.items():
        if backend == "mujoco" and "render" in rec:  # D4
            rec["render"]["rgb"] = got.get(key, {}).get("render", {}).get("rgb")
        for gk in ("grasp", "grasp_reloaded"):
            if gk not in rec:
                continue
            w, g = rec[gk], got.get(key, {}).get(gk, {})
            gi = g.get("info", {})
            if "start_penetration_m" in gi:  # D3
                assert w["info"]["approach_stopped_m"] > 0.099, f"{key}.{gk}: not a start-pose case"
                assert gi["start_penetration_m"] > GUARD_DEPTH
                assert math.isclose(gi["approach_stopped_m"], 0.10, abs_tol=1e-9)
                assert gi["detail"].startswith("approach blocked: the start pose, 100 mm above")
                nothing = dict.fromkeys(
                    ("lifted_item", "item_name", "l_c_m", "l_g_m", "predicted_closure_m",
                     "slip_close_m", "slip_close_rad", "slip_lift_m", "slip_lift_rad")
                )  # fmt: skip
                rec[gk] = {
                    **w,
                    **nothing,
                    "success": False,
                    "reason": "unreachable",
                    "dropped": False,
                    "info": {
                        "item": None,
                        "held_at_rest": False,
                        "approach_stopped_m": gi["approach_stopped_m"],
                        "start_penetration_m": gi["start_penetration_m"],
                        "tcp_from_flange": w["info"]["tcp_from_flange"],
                        "max_item_speed_m_s": 0.0,
                        "max_item_spin_rad_s": 0.0,
                        "detail": gi["detail"],
                    },
                }
                if gk == "grasp":
                    rec["after_grasp"] = rec["poses"]  # nothing moved
                continue
            if w["reason"] == "dropped" and unexplained_closure(
                w["l_c_m"], w["l_g_m"], w["predicted_closure_m"]
            ):  # D2
                w["reason"], w["dropped"] = "slipped", False
    return want


def _close(got: Any, want: Any, where: str) -> None:
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), f"{where}: keys differ"
        for k in want:
            _close(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: length differs"
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _close(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(got, bool):
        assert isinstance(got, (int, float)), f"{where}: {got!r} is not a number"
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {got!r} != {want!r}"
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


#: the code :data:`REFERENCE` was computed from (before the simulator-base refactor)
REFERENCE_COMMIT = "c65783f11db32ba7669eea2a7aa062a941a55a6c"
_HERE: dict[str, Any] = {}


def _reference_made_here() -> dict[str, Any]:
    """This file's record made with :data:`REFERENCE_COMMIT`'s code on this machine."""
    if not _HERE:
        _HERE.update(made_here(REFERENCE_COMMIT, __file__, []))
    return _HERE


BY_CPU_FILE = Path(__file__).parent / "data" / "simbase_pin_by_cpu.json"


def _stored() -> dict[str, Any]:
    """``{cpu key: record}``: the Xeon's :data:`REFERENCE` and the other CPUs' stored values."""
    other = json.loads(BY_CPU_FILE.read_text()) if BY_CPU_FILE.exists() else {}
    return {"Intel(R) Xeon(R) Processor": REFERENCE, **other}


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_backend_pinned(tmp_path, backend):
    got = _record(backend, str(tmp_path / "cache"))
    want = expected(_stored(), "simbase pin", _reference_made_here)
    _close(got, _since_reference(_measured(want[backend]), got, backend), backend)


def _reference_text(rec: dict[str, dict[str, Any]]) -> str:
    """JSON of :func:`_record`'s results, one line per backend and case."""
    lines = []
    for b, cases in rec.items():
        body = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in cases.items())
        lines.append(f"{json.dumps(b)}: {{\n{body}\n}}")
    return "{\n" + ",\n".join(lines) + "\n}"


# computed from the code BEFORE the refactor (c65783f): see the module docstring.
REFERENCE: dict[str, Any] = json.loads(
    r"""
{
"pybullet": {
  "table_2": {"settled_steps": 168, "poses": [["soda_bottle", 0.10446539904031316, 0.7944292276760743, -0.5983052587244608, 0.11245043865800491, -0.07801165192550291, -0.593197576544771, -0.8012682555457096, 0.09353217260152943, -0.991464150923876, 0.13037958964272872, 6.114845415794434e-06, 0.04559579547264496], ["juice_carton", -0.9477804549213793, 5.1796177853752345e-05, 0.3189235121250541, -0.3105114296257072, 0.3189235107210522, -3.363871771333571e-05, 0.9477804562121946, -0.2873425482981877, 5.9819583072745486e-05, 0.9999999980927964, 1.536310029404131e-05, 0.0359882834293365]], "camera": [1.6836129053939652e-16, 1.0, 5.16008154116076e-17, 9.71445146547012e-17, 1.0, -1.5822131509672687e-16, 1.2110230819566026e-16, -8.288931109219193e-17, 1.2784649687229422e-16, -1.4615420175662137e-18, -0.9999999999999999, 0.5], "render": {"rgb": "9d33d7366797bc4f", "depth": "8de4a762800f6e66", "labels": "965491eb97fc0de0", "stiffness": "6f2196365b06b21c"}, "grasp": {"success": false, "reason": "dropped", "lifted_item": null, "item_name": "soda_bottle", "l_c_m": 0.13018545613466442, "l_g_m": 0.10547202105962342, "force_n": 40.0, "predicted_closure_m": 0.01027808532802195, "slip_close_m": 0.0015406419563917088, "slip_close_rad": 0.01213389029689602, "slip_lift_m": 0.1500006086652551, "slip_lift_rad": 0.013574550858048798, "slipped": true, "slipped_closing": false, "slipped_lift": true, "dropped": true, "deformation_rate_pct": 18.983253436142142, "info": {"close_steps": 108, "item": 0, "pad_depth_m": [0.004917794934973908, 0.0049147734769652745], "pad_k_n_per_m": [7783.550870305555, 7783.550870305554], "pad_scores": [0.30000000000000004, 0.3], "pad_contact_points": [8, 7], "predicted_closure_m": 0.01027808532802195, "held_at_rest": true, "approach_stopped_m": 0.033928026734841785, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.016992992354120662, "max_item_spin_rad_s": 0.3280362539296636}}, "after_grasp": [["soda_bottle", 0.10361686683922966, 0.7879791806207159, -0.606920386718659, 0.1137480492614214, -0.07913466856437118, -0.6017391960672391, -0.7947626338395382, 0.09240036164821595, -0.9914641945817451, 0.13037925764728797, 6.141143200855126e-06, 0.045595793108540096], ["juice_carton", -0.9478268614265433, 6.590163692607454e-05, 0.3187855649418323, -0.3105079143615002, 0.31878556306796113, -3.7494581637709246e-05, 0.9478268636062177, -0.2873472275942718, 7.44160732236987e-05, 0.9999999971255655, 1.452988119921006e-05, 0.035988481191935054]], "reloaded_at_saved_poses": true, "grasp_reloaded": {"success": false, "reason": "slipped", "lifted_item": null, "item_name": "soda_bottle", "l_c_m": 0.1305816682712881, "l_g_m": 0.10221806014395254, "force_n": 40.0, "predicted_closure_m": 0.01027808532802195, "slip_close_m": 0.0030729411196333285, "slip_close_rad": 0.035352934784100926, "slip_lift_m": 0.15009141853544053, "slip_lift_rad": 0.02573283296893113, "slipped": true, "slipped_closing": true, "slipped_lift": true, "dropped": false, "deformation_rate_pct": null, "info": {"close_steps": 415, "item": 0, "pad_depth_m": [0.0054788644259531755, 0.004875773684639996], "pad_k_n_per_m": [7783.550870305555, 7783.550870305554], "pad_scores": [0.30000000000000004, 0.3], "pad_contact_points": [9, 7], "predicted_closure_m": 0.01027808532802195, "held_at_rest": true, "approach_stopped_m": 0.033928026734841785, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.04811010260101776, "max_item_spin_rad_s": 0.875035202197099}}},
  "bin_5_redrop": {"settled_steps": 1032, "poses": [["shampoo_bottle", 0.8087885874164622, 0.19988401754036103, -0.5530889624615631, 0.0030656653321715355, -0.5369182908062144, -0.13276352118332735, -0.8331221977841771, 0.06391107369916073, -0.23995785017918692, 0.970783305879808, -5.62357010489567e-05, 0.03485202499005828], ["tissue_box", 0.6638905836957854, 0.14584537866159897, 0.7334701210022969, -0.13510086769955432, -0.2145721508811837, 0.9767081406620681, 5.5378897207136735e-06, 0.1288623012561429, -0.7163854304397124, -0.15738593802338405, 0.6797216942000657, 0.10477092753266658], ["soda_bottle", -0.6330068668179598, -0.720436453260966, -0.28332600193782065, 0.09867461313462433, 0.02633424844870552, -0.38581247127861595, 0.922201303601621, -0.0867307204352812, -0.7736981413445115, 0.5762985804412912, 0.2631940961750492, 0.054518728831130035], ["detergent_bottle", -0.5333857490274743, 0.8384582590370635, -0.11174699363713192, 0.008472728690716325, 0.5899329503012234, 0.2740598883751637, -0.7595197770517153, 0.09077968080387333, -0.6062002613685472, -0.47104025882755457, -0.6408137932975351, 0.19990117316408962], ["juice_carton", 0.9065332954359921, -2.273957582180075e-05, -0.4221343195582087, -0.014089851951545634, 0.332316060658977, -0.6166232851143902, 0.7136818339308053, -0.21175505640729902, -0.2603140797076855, -0.787258358950637, -0.5589819819710573, 0.1744079186701872]], "camera": [1.6836129053939652e-16, 1.0, 5.16008154116076e-17, 9.71445146547012e-17, 1.0, -1.5822131509672687e-16, 1.2110230819566026e-16, -8.288931109219193e-17, 1.2784649687229422e-16, -1.4615420175662137e-18, -0.9999999999999999, 0.5], "render": {"rgb": "425c7c7ed68a3127", "depth": "ecdbaf11f30e4cba", "labels": "79c92b86858e4a61", "stiffness": "e7af4a659723a238"}, "grasp": {"success": false, "reason": "unreachable", "lifted_item": null, "item_name": null, "l_c_m": null, "l_g_m": null, "force_n": 40.0, "predicted_closure_m": null, "slip_close_m": null, "slip_close_rad": null, "slip_lift_m": null, "slip_lift_rad": null, "slipped": false, "slipped_closing": false, "slipped_lift": false, "dropped": false, "deformation_rate_pct": null, "info": {"close_steps": 313, "item": null, "pad_depth_m": [0.0, 0.0], "held_at_rest": false, "approach_stopped_m": 0.09989291189621219, "tcp_from_flange": 0.224, "max_item_speed_m_s": 1.0313929540448372, "max_item_spin_rad_s": 11.157040770755078, "detail": "approach blocked: the robot pressed an item 100 mm short of the grasp pose"}}, "after_grasp": [["shampoo_bottle", 0.8107559249695959, 0.05955162712480577, -0.5823473480951752, 0.0028216066483021107, -0.5807602891966825, -0.042964895423156735, -0.8129400373050051, 0.06401051491539149, -0.07343239488727515, 0.9973001661827123, -0.0002488233388882044, 0.033934867678426475], ["tissue_box", 0.6040462487736675, 3.725494441712164e-05, 0.7969492630993078, -0.1382106192783593, -2.8422100434853996e-05, 0.9999999992784595, -2.520446679652141e-05, 0.1384686389293129, -0.7969492634632678, -7.426308376512183e-06, 0.6040462493966875, 0.10541869968991475], ["soda_bottle", -0.7080706488690169, -0.7058140486532203, 0.021505462886432847, 0.09529382110935851, 0.20470039814022029, -0.17601719858131637, 0.9628684711863928, -0.08850944744168864, -0.6758207626371399, 0.6861810799835097, 0.2691130287838537, 0.054702531346602176], ["detergent_bottle", -0.40330513809865964, 0.6974863683392979, -0.592332450203497, 0.10178332382275743, 0.8629817846264004, 0.07464210816853822, -0.4996908995480998, 0.019545488353824116, -0.3043146479981764, -0.7127000222176323, -0.6320215766449215, 0.1953187509510468], ["juice_carton", 0.8741445660419708, -7.128272098913535e-05, -0.4856658033854847, -0.010708257495184004, 0.3769211123502907, -0.6305207201104639, 0.6785087299187844, -0.20681800391219182, -0.30627071803212624, -0.776172414113099, -0.5511393932989457, 0.17137809161174167]], "reloaded_at_saved_poses": true, "grasp_reloaded": {"success": false, "reason": "unreachable", "lifted_item": null, "item_name": null, "l_c_m": null, "l_g_m": null, "force_n": 40.0, "predicted_closure_m": null, "slip_close_m": null, "slip_close_rad": null, "slip_lift_m": null, "slip_lift_rad": null, "slipped": false, "slipped_closing": false, "slipped_lift": false, "dropped": false, "deformation_rate_pct": null, "info": {"close_steps": 314, "item": null, "pad_depth_m": [0.0, 0.0], "held_at_rest": false, "approach_stopped_m": 0.09989291189621219, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.9518481836415346, "max_item_spin_rad_s": 10.66844613351169, "detail": "approach blocked: the robot pressed an item 100 mm short of the grasp pose"}}},
  "bin_3": {"settled_steps": 168, "poses": [["gift_box", -0.999996410679673, -0.002679295814879014, -1.3064601569802827e-06, -0.07350985546835581, -0.0026792955044357917, 0.9999963911603091, -0.00019759037915809068, -0.06995815172879392, 1.8358585181136436e-06, -0.00019758616955010107, -0.9999999804781674, 0.09298092249258591], ["big_water_bottle", -0.5344071877738792, 0.17451486150443232, -0.8270148249999528, 0.04029867969681086, -0.3455839805712255, -0.938044866715972, 0.025368098083237117, 0.14599786072662502, -0.7713499011655868, 0.2993599691707338, 0.561607459734944, 0.051676058030959635], ["flask_bottle", -0.12138209607410899, -0.9640319866325611, -0.23645023895512102, 0.11379747688069376, 0.46388150542229045, 0.15550454805131086, -0.8721423533245634, -0.01649168650421716, 0.8775422130472161, -0.21554735972550332, 0.4283211412428284, 0.04497066304715647]], "camera": [1.6836129053939652e-16, 1.0, 5.16008154116076e-17, 9.71445146547012e-17, 1.0, -1.5822131509672687e-16, 1.2110230819566026e-16, -8.288931109219193e-17, 1.2784649687229422e-16, -1.4615420175662137e-18, -0.9999999999999999, 0.5], "render": {"rgb": "c78d728ec96e7490", "depth": "8836b9c44c89ad57", "labels": "3f4ec247170e329a", "stiffness": "cc87b97cb45769c1"}, "grasp": {"success": true, "reason": "ok", "lifted_item": 0, "item_name": "gift_box", "l_c_m": 0.10006756248999649, "l_g_m": 0.09397108506725074, "force_n": 40.0, "predicted_closure_m": 0.0060870375386664, "slip_close_m": 6.465995594923584e-06, "slip_close_rad": 0.00016315451324326938, "slip_lift_m": 0.00016883014325209676, "slip_lift_rad": 5.657105692730184e-06, "slipped": false, "slipped_closing": false, "slipped_lift": false, "dropped": false, "deformation_rate_pct": 6.092361271770954, "info": {"close_steps": 134, "item": 0, "pad_depth_m": [0.0030539838404843255, 0.003052460795665267], "pad_k_n_per_m": [13142.682214758788, 13142.682214758788], "pad_scores": [0.4573796266061714, 0.4573796266061714], "pad_contact_points": [204, 204], "predicted_closure_m": 0.0060870375386664, "held_at_rest": true, "lift_rise_m": 0.15002232003867016, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.31427411692232926, "max_item_spin_rad_s": 0.002957333542944659}}, "after_grasp": [["gift_box", -0.9999959754786711, -0.002836805188103104, -3.953208286323125e-05, -0.07367420639277109, -0.0028368056528188645, 0.9999959761902533, 1.1704297808762909e-05, -0.07969083406054737, 3.949872098090392e-05, 1.1816395540700857e-05, -0.9999999991501121, 0.24301052453134284], ["big_water_bottle", -0.5344055243361399, 0.17450936618488871, -0.8270170594810994, 0.04029890451399873, -0.34556999076818135, -0.9380501472455913, 0.025363413275895808, 0.14599801552187683, -0.771357321245799, 0.2993466257806712, 0.5616043808538462, 0.051676756805618895], ["flask_bottle", -0.12148587730764726, -0.9640255116089698, -0.23642333764215268, 0.11379313687065341, 0.4638973109236948, 0.15543050013344484, -0.8721471461548402, -0.016490120617561166, 0.8775194963831607, -0.21562971176378093, 0.4283262318281622, 0.04497058815402996]], "reloaded_at_saved_poses": true, "grasp_reloaded": {"success": true, "reason": "ok", "lifted_item": 0, "item_name": "gift_box", "l_c_m": 0.1000664255357489, "l_g_m": 0.0951904241441115, "force_n": 40.0, "predicted_closure_m": 0.0060870375386664, "slip_close_m": 0.0005851016059939568, "slip_close_rad": 0.00013996877343591357, "slip_lift_m": 0.0006322039045650756, "slip_lift_rad": 3.3223548264559515e-05, "slipped": false, "slipped_closing": false, "slipped_lift": false, "dropped": false, "deformation_rate_pct": 4.872764631625068, "info": {"close_steps": 131, "item": 0, "pad_depth_m": [0.0018336733228381844, 0.003052081014471026], "pad_k_n_per_m": [13142.682214758788, 13142.682214758788], "pad_scores": [0.4573796266061714, 0.4573796266061714], "pad_contact_points": [204, 204], "predicted_closure_m": 0.0060870375386664, "held_at_rest": true, "lift_rise_m": 0.15002220065127847, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.31465394367810456, "max_item_spin_rad_s": 0.023034893612221632}}},
  "strays_tries_0": {"settled_steps": 0, "poses": [["gift_box", -0.9999960685282276, -0.0028039194733949016, 3.1043111071691437e-05, -0.07365659683539827, -0.0028039186165259543, 0.9999960686312639, 2.7611745540270585e-05, -0.0880582786835279, -3.112041014078988e-05, 2.7524594628423614e-05, -0.9999999991369584, 0.24301167912239252], ["flask_bottle", -0.12150604107987695, -0.9640239467050891, -0.2364193565684492, 0.1137923554290978, 0.4638994618065008, 0.15541746577924143, -0.872148324923231, -0.016489939956424685, 0.8775155675637527, -0.21564610246861038, 0.4283260290635663, 0.04497060504363194]]},
  "strays_tries_1": {"settled_steps": 168, "poses": [["gift_box", -0.992127074883153, 0.1252352477673792, -6.648625318253768e-07, -0.06897266419433064, 0.1252352471789372, 0.992127069678072, -0.00010235249255552463, -0.0814625902328407, -1.2158511649361304e-05, -0.0001016299432696255, -0.9999999947617628, 0.09298723108209359], ["big_water_bottle", 0.6757273388159004, 0.3102651305188215, -0.6686763883680357, 0.05948618687108059, 0.44004215478800507, 0.5579744957639697, 0.7035818105142239, -0.02102846296478543, 0.5914012728987915, -0.7696752632513809, 0.24050888456064734, 0.05965132194998735], ["flask_bottle", -0.1447312041436728, -0.9611647044095136, -0.23497933854808417, 0.11295242784672829, 0.46691806676765324, 0.14303332338692198, -0.8726562824656966, -0.016269487196783353, 0.8723762935070393, -0.2360166930500146, 0.42808378050173224, 0.044982103795864266]]}
},
"mujoco": {
  "table_2": {"settled_steps": 100, "poses": [["soda_bottle", 0.1021696354669196, 0.7947496934742511, -0.5982760987296235, 0.11246023903638289, -0.07611682714504231, -0.5934143048393963, -0.8012900170583339, 0.09351873846922823, -0.9918505906707552, 0.12740638733814497, -0.00013509816454171375, 0.04452006921134606], ["juice_carton", -0.9477586295680545, -6.434004692912332e-08, 0.3189883698182041, -0.31051514083277054, 0.31898836981821055, -1.9116302690802556e-07, 0.9477586295680351, -0.28733941771848787, -5.243028233792302e-14, 0.9999999999999778, 2.017001350940184e-07, 0.03488935605382544]], "camera": [1.6836129053939652e-16, 1.0, 5.16008154116076e-17, 9.71445146547012e-17, 1.0, -1.5822131509672687e-16, 1.2110230819566026e-16, -8.288931109219193e-17, 1.2784649687229422e-16, -1.4615420175662137e-18, -0.9999999999999999, 0.5], "render": {"rgb": "12d282c31d92c909", "depth": "cf8c199a9b0c0e85", "labels": "965491eb97fc0de0", "stiffness": "60de48b089f0b56d"}, "grasp": {"success": false, "reason": "dropped", "lifted_item": null, "item_name": "soda_bottle", "l_c_m": 0.13272809282792544, "l_g_m": 0.10445195050824375, "force_n": 40.0, "predicted_closure_m": 0.01027808532802195, "slip_close_m": 0.0006620274942356322, "slip_close_rad": 0.01705625650003665, "slip_lift_m": 0.14967332429220986, "slip_lift_rad": 0.011037514016490661, "slipped": true, "slipped_closing": false, "slipped_lift": true, "dropped": true, "deformation_rate_pct": 21.30381121074355, "info": {"close_steps": 170, "item": 0, "pad_depth_m": [0.005141536995879096, 0.005122152331346521], "pad_k_n_per_m": [7783.550870305555, 7783.550870305555], "pad_scores": [0.30000000000000004, 0.30000000000000004], "pad_contact_points": [9, 9], "predicted_closure_m": 0.01027808532802195, "pad_force_n": [41.64958172792945, 41.505452380978404], "held_at_rest": true, "approach_stopped_m": 0.0330631039877356, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.0851495020999086, "max_item_spin_rad_s": 0.5809742203446088}}, "after_grasp": [["soda_bottle", 0.10326495067268802, 0.7839385595027104, -0.6121900725161951, 0.11522179053705049, -0.07977747188899287, -0.6069697347709089, -0.7907106272531911, 0.09134289393237797, -0.9914493960568889, 0.1304916702205522, -0.00013806332750733452, 0.04452312792721444], ["juice_carton", -0.9477586295680562, -6.530362739454176e-08, 0.3189883698182042, -0.31051514086649457, 0.3189883698182109, -1.940259389265897e-07, 0.9477586295680364, -0.2873394178186855, -5.842548667089886e-14, 0.9999999999999788, 2.047208556565927e-07, 0.034892225280398766]], "reloaded_at_saved_poses": true, "grasp_reloaded": {"success": false, "reason": "dropped", "lifted_item": null, "item_name": "soda_bottle", "l_c_m": 0.13272800297810458, "l_g_m": 0.10445213279536836, "force_n": 40.0, "predicted_closure_m": 0.01027808532802195, "slip_close_m": 0.000668749707715184, "slip_close_rad": 0.017174364802547665, "slip_lift_m": 0.1496731645253233, "slip_lift_rad": 0.011020256441397853, "slipped": true, "slipped_closing": false, "slipped_lift": true, "dropped": true, "deformation_rate_pct": 21.30362059873736, "info": {"close_steps": 170, "item": 0, "pad_depth_m": [0.00514080166048594, 0.005122817018421403], "pad_k_n_per_m": [7783.550870305555, 7783.550870305555], "pad_scores": [0.30000000000000004, 0.30000000000000004], "pad_contact_points": [9, 9], "predicted_closure_m": 0.01027808532802195, "pad_force_n": [41.643985997463496, 41.51050664586195], "held_at_rest": true, "approach_stopped_m": 0.0330631039877356, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.08505200535124177, "max_item_spin_rad_s": 0.5823518011000486}}},
  "bin_5_redrop": {"settled_steps": 1700, "poses": [["shampoo_bottle", 0.767220888807199, 0.04549107062991431, -0.6397676689790088, -2.1049048149469713e-05, -0.6385500735999282, -0.03947149701694408, -0.7685673714312665, 0.06901002799415043, -0.06021554021526959, 0.9981846339311101, -0.0012350305250192206, 0.032640787611020065], ["tissue_box", 0.43836315614963534, 0.03251828447312112, 0.8982094992291357, -0.15006079758719765, -0.07531875520213951, 0.9971592912359588, 0.0006580399681278756, 0.12488149402213526, -0.8956365493018527, -0.06794048186997675, 0.439567130797953, 0.1199389988051486], ["soda_bottle", 0.6009748707464216, 0.32816301343332127, -0.7287923170188368, 0.09425421043245512, 0.4732184066584188, 0.5887400376012251, 0.6553239715781628, -0.16508776809308578, 0.6441223054133356, -0.7387111781607688, 0.19852518965949795, 0.05454128655942368], ["detergent_bottle", -0.07518437291444857, -0.8608255903215324, 0.5033156197825018, 0.054862274924957745, 0.9537020435246143, 0.08532560078633561, 0.288395481981641, 0.0925004674990748, -0.29120391866599815, 0.5016959685885802, 0.8145559728192596, 0.032224460400504966], ["juice_carton", -0.5725567656788627, -0.08448994989986625, -0.815499968388277, 0.1506795397297355, 0.7925067506689067, 0.1977750086214427, -0.5769038881035577, -0.016580724183303322, 0.21002809388168509, -0.9765994543981218, -0.04627856360908067, 0.16152118064760052]], "camera": [1.6836129053939652e-16, 1.0, 5.16008154116076e-17, 9.71445146547012e-17, 1.0, -1.5822131509672687e-16, 1.2110230819566026e-16, -8.288931109219193e-17, 1.2784649687229422e-16, -1.4615420175662137e-18, -0.9999999999999999, 0.5], "render": {"rgb": "b60c5fad288afc90", "depth": "c5c8a5151cf4125b", "labels": "ab5a088764e873c8", "stiffness": "7b7614c9dcf74a9f"}, "grasp": {"success": false, "reason": "slipped", "lifted_item": null, "item_name": "soda_bottle", "l_c_m": 0.1343059175759446, "l_g_m": 0.0, "force_n": 40.0, "predicted_closure_m": 0.008026512909594346, "slip_close_m": 0.02978769605881752, "slip_close_rad": 0.4769343743508724, "slip_lift_m": 0.14999941474725015, "slip_lift_rad": 0.00014776250072402557, "slipped": true, "slipped_closing": true, "slipped_lift": true, "dropped": false, "deformation_rate_pct": null, "info": {"close_steps": 585, "item": 2, "pad_depth_m": [0.0, 0.0], "pad_k_n_per_m": [13086.475551673231, 8048.415778132671], "pad_scores": [0.4560920483650309, 0.3100530903349904], "pad_contact_points": [20, 336], "predicted_closure_m": 0.008026512909594346, "pad_force_n": [0.0, 0.0], "held_at_rest": false, "approach_stopped_m": 0.09997531794095887, "tcp_from_flange": 0.224, "max_item_speed_m_s": 2.018419213020002, "max_item_spin_rad_s": 35.41809162154426}}, "after_grasp": [["shampoo_bottle", 0.743421510949208, 0.1839081554928092, -0.6430414041111416, 0.013779808694689694, -0.6236052635926177, -0.15691589415614116, -0.7658288825715309, 0.07481746772994734, -0.24174559412236976, 0.9703376693215671, -0.001968557342579058, 0.03366995977734454], ["tissue_box", 0.6027556440421759, 0.2761383213558967, 0.7486209061027141, -0.1286574503217293, -0.22424234048617558, 0.9590194322973485, -0.17319671246693114, 0.1402313071909309, -0.7657682458215301, -0.06347720815236156, 0.6399762790421203, 0.10899015403422484], ["soda_bottle", 0.3661593067787928, 0.5197798720267774, -0.7718524772876595, 0.10798975849978963, 0.17067786693615325, 0.7778717563555573, 0.604801286706999, -0.16672781664784742, 0.9147657775613355, -0.3531917542924007, 0.19611006323607616, 0.05442937030405654], ["detergent_bottle", -0.10275076424784763, -0.8613236446645907, 0.4975578957148491, 0.0555333558469337, 0.9564944452682815, 0.051757240056858056, 0.2871229079551446, 0.0914933863605071, -0.2730579729973196, 0.5054134616760838, 0.8185331857287108, 0.03177573616264875], ["juice_carton", -0.5919483719447374, -0.09468841668771466, -0.8003944207059102, 0.15315945531303327, 0.7781989606386454, 0.19131899901568888, -0.5981667144505517, -0.015862764536818137, 0.20977011849381189, -0.9769499190648462, -0.03956454253853531, 0.16154202246930938]], "reloaded_at_saved_poses": true, "grasp_reloaded": {"success": false, "reason": "slipped", "lifted_item": null, "item_name": "soda_bottle", "l_c_m": 0.13430526734610007, "l_g_m": 0.0, "force_n": 40.0, "predicted_closure_m": 0.008026512909594346, "slip_close_m": 0.026247463505956393, "slip_close_rad": 0.4455778090410971, "slip_lift_m": 0.14999075716167612, "slip_lift_rad": 0.00026275774125219175, "slipped": true, "slipped_closing": true, "slipped_lift": true, "dropped": false, "deformation_rate_pct": null, "info": {"close_steps": 592, "item": 2, "pad_depth_m": [0.0, 0.0], "pad_k_n_per_m": [13086.475551673231, 8048.415778132671], "pad_scores": [0.4560920483650309, 0.3100530903349904], "pad_contact_points": [20, 336], "predicted_closure_m": 0.008026512909594346, "pad_force_n": [0.0, 0.0], "held_at_rest": false, "approach_stopped_m": 0.09997531794095887, "tcp_from_flange": 0.224, "max_item_speed_m_s": 2.0187040948388906, "max_item_spin_rad_s": 35.41977858623194}}},
  "bin_3": {"settled_steps": 500, "poses": [["gift_box", -0.8503460585216884, 0.5262238366070154, 0.00023354491358373394, 0.060649650365054986, 0.5262235325269212, 0.8503448834794807, 0.0015404399245334778, -0.11905970410650928, 0.0006120224848220412, 0.001432803847646214, -0.9999987862500717, 0.0916396306497138], ["big_water_bottle", -0.45063232195241254, -0.6029448833495241, -0.658322092941144, 0.11001621014042884, 0.39393725216139175, 0.5274480504103585, -0.7527363386192047, 0.1698570277272892, 0.8010892283455766, -0.5985449204202997, -0.00016268911421055132, 0.061484680650319035], ["flask_bottle", -0.24329149561332108, -0.0322700548920673, -0.9694162633871479, 0.14251801393042132, -0.9617794243942721, -0.12145141578616836, 0.24541779156239252, -0.159321462103451, -0.12565662327971427, 0.992072677358268, -0.0014885782282917925, 0.12901898019279237]], "camera": [1.6836129053939652e-16, 1.0, 5.16008154116076e-17, 9.71445146547012e-17, 1.0, -1.5822131509672687e-16, 1.2110230819566026e-16, -8.288931109219193e-17, 1.2784649687229422e-16, -1.4615420175662137e-18, -0.9999999999999999, 0.5], "render": {"rgb": "704863e01ac8365b", "depth": "16017b98f946cee0", "labels": "f68ce7c66b449fb5", "stiffness": "37b032f83549aaa6"}, "grasp": {"success": true, "reason": "ok", "lifted_item": 2, "item_name": "gift_box", "l_c_m": 0.13197509065375632, "l_g_m": 0.07160112721986478, "force_n": 40.0, "predicted_closure_m": 0.007871812397583413, "slip_close_m": 0.002609074351706375, "slip_close_rad": 0.004880258846255714, "slip_lift_m": 0.14974612946006388, "slip_lift_rad": 0.0039704587277962534, "slipped": true, "slipped_closing": false, "slipped_lift": true, "dropped": false, "deformation_rate_pct": 45.7464837757042, "info": {"close_steps": 452, "item": 0, "pad_depth_m": [0.005277936157292895, 0.00402807940164125], "pad_k_n_per_m": [8883.94595299116, 11871.871718034743], "pad_scores": [0.339726467372659, 0.42682819372276326], "pad_contact_points": [176, 146], "predicted_closure_m": 0.007871812397583413, "pad_force_n": [42.20060540374918, 41.85834244215034], "held_at_rest": true, "approach_stopped_m": 0.03756550564175725, "lift_rise_m": 0.08835274640491853, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.371391517534502, "max_item_spin_rad_s": 5.966397358678979}}, "after_grasp": [["gift_box", -0.8511471278765748, 0.524927201340772, 2.7198965442472176e-09, 0.060451184209038236, 0.524927201340772, 0.8511471278765745, 2.3220966714580555e-08, -0.11878591029072329, 9.874284938154562e-09, 2.1192206806540936e-08, -0.9999999999999987, 0.09189224368575757], ["big_water_bottle", -0.45067897200715934, -0.6029223084733951, -0.6583108339801809, 0.11001663851132579, 0.3939529660677701, 0.5274222647171968, -0.7527461824592592, 0.16984621519481738, 0.801055256968566, -0.5985903813340925, -0.0001750923449130859, 0.061487241849806605], ["flask_bottle", 0.2897247423698176, 0.6456227884312745, -0.7065626573184927, 0.12249118575404232, -0.8557346412201182, 0.5053887448649189, 0.11090735043151417, -0.1406711432800418, 0.42869312739373333, 0.5724975385292839, 0.6989054091243627, 0.2164741222227426]], "reloaded_at_saved_poses": true, "grasp_reloaded": {"success": true, "reason": "ok", "lifted_item": 2, "item_name": "gift_box", "l_c_m": 0.13197489909498872, "l_g_m": 0.07221512814848743, "force_n": 40.0, "predicted_closure_m": 0.007846666247589206, "slip_close_m": 0.0035253513109929284, "slip_close_rad": 0.007621071186452135, "slip_lift_m": 0.14992226198782074, "slip_lift_rad": 0.005164029342003302, "slipped": true, "slipped_closing": true, "slipped_lift": true, "dropped": false, "deformation_rate_pct": null, "info": {"close_steps": 673, "item": 0, "pad_depth_m": [0.005486957174627801, 0.0039402190699349415], "pad_k_n_per_m": [8855.101129508515, 12013.83058159936], "pad_scores": [0.3387494382954045, 0.4303992699388771], "pad_contact_points": [175, 135], "predicted_closure_m": 0.007846666247589206, "pad_force_n": [42.52320865820889, 41.55070124270246], "held_at_rest": true, "approach_stopped_m": 0.03756550564175725, "lift_rise_m": 0.08803839525828014, "tcp_from_flange": 0.224, "max_item_speed_m_s": 0.36812284581901294, "max_item_spin_rad_s": 5.681127856060032}}},
  "strays_tries_0": {"settled_steps": 0, "poses": [["gift_box", -0.8484127351018248, 0.5293352726930647, 2.840313297089363e-09, 0.060383956803616606, 0.5293352726930647, 0.8484127351018246, 2.3206545466188033e-08, -0.11876816702919828, 9.874285099678977e-09, 2.1192206724881973e-08, -0.9999999999999999, 0.09189224368575759], ["flask_bottle", 0.30357282174818967, 0.6413733652880615, -0.7046160289085887, 0.12253771199933469, -0.8497951506787993, 0.5167090794620557, 0.10421098351072283, -0.1418611144165959, 0.430919648865817, 0.567143662135567, 0.7018948088715424, 0.21593209954382594]]},
  "strays_tries_1": {"settled_steps": 550, "poses": [["gift_box", -0.8854186797436965, 0.46478519921959793, 0.0029120692518103857, 0.05787596595386679, 0.4647930902477627, 0.8854133783209083, 0.003245419586217978, -0.11903592109832697, -0.0010699620852183652, 0.004227064791807897, -0.9999904935070039, 0.09168418520058229], ["big_water_bottle", 0.21122470904285293, -0.9412642150794062, -0.2634498048978402, 0.0508259976940231, 0.53216316983614, -0.11533662730523031, 0.8387489630824021, -0.01869591532892664, -0.8198697963455615, -0.31736278895422254, 0.47654420280545207, 0.053100646567666464], ["flask_bottle", -0.0761668028597343, 0.05047586131876153, -0.9958166525853325, 0.09893481319230202, -0.8018301000564989, 0.5905417900453299, 0.09126272433717708, -0.1365981793554176, 0.592677913191906, 0.8054269561134565, -0.004506615171156705, 0.129181049112452]]}
}
}
"""
)


if __name__ == "__main__":
    # print the record of the code on PYTHONPATH; --store: run c65783f's code here and store it
    import sys
    import tempfile

    if "--store" in sys.argv:
        stored = json.loads(BY_CPU_FILE.read_text()) if BY_CPU_FILE.exists() else {}
        stored[cpu_key()] = made_here(REFERENCE_COMMIT, __file__, [])
        BY_CPU_FILE.write_text(json.dumps(stored, indent=1) + "\n")
        print(f"stored the values of {cpu_key()!r} in {BY_CPU_FILE}")
        raise SystemExit(0)
    with tempfile.TemporaryDirectory() as d:
        rec = {b: _record(b, d) for b in ("pybullet", "mujoco")}
    if not write_reference_json(rec):
        print(_reference_text(rec))
