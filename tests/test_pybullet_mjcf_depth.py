"""One description, two simulators: a settled PyBullet bin scene, loaded into the MJCF model
from gentlegrasp.world and rendered by MuJoCo, gives the same depth (issue 3: <= 2 mm median on
item pixels). Runs MuJoCo in a subprocess with MUJOCO_GL=egl (EGL is part of the test
environment: a missing or failing renderer, or a hang, fails the test)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import mujoco  # noqa: F401  hard dependencies: missing must fail, not skip
import pybullet  # noqa: F401
import pytest

SCRIPT = textwrap.dedent(
    """
    import json, math, sys
    import numpy as np, mujoco
    import gentlegrasp.world as w
    from gentlegrasp.types import CameraIntrinsics, SceneSpec
    from gentlegrasp_pybullet import PyBulletConfig
    from gentlegrasp_pybullet._backend import PyBulletBackend

    cache = sys.argv[1]
    be = PyBulletBackend(PyBulletConfig(cache_dir=cache, settle_steps=360))
    st = be.reset(SceneSpec(mode="bin", split="train", num_items=4, seed=7))
    T = be.observation_pose()
    W, H = 160, 120
    f = (H / 2) / math.tan(math.radians(27))  # square pixels: MuJoCo's fovy camera
    K = CameraIntrinsics(W, H, f, f, (W - 1) / 2, (H - 1) / 2)
    out = be.render(K, T)
    q = be._q
    be.close()
    m = mujoco.MjModel.from_xml_string(w.scene_mjcf(list(st.items), mode="bin", cache_dir=cache))
    d = mujoco.MjData(m)
    for i, j in enumerate(w.ARM_JOINT_NAMES):
        d.qpos[m.joint(j).qposadr[0]] = q[i]
    mujoco.mj_forward(m, d)
    r = mujoco.Renderer(m, H, W)
    opt = mujoco.MjvOption()
    opt.geomgroup[3] = 0  # collision pieces are not drawn
    r.enable_depth_rendering()
    r.update_scene(d, camera="sr305", scene_option=opt)
    dm = r.render()
    seg = out.segmentation > 0
    diff = np.abs(dm - out.depth)
    print(json.dumps({"items_px": int(seg.sum()), "median_mm": float(np.median(diff[seg]) * 1e3),
                      "p95_mm": float(np.percentile(diff[seg], 95) * 1e3),
                      "cam_err_m": float(np.abs(d.cam("sr305").xpos - T[:3, 3]).max())}))
    """
)


def test_pybullet_scene_renders_the_same_in_mujoco(tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    try:
        res = subprocess.run(
            [sys.executable, "-c", SCRIPT, str(tmp_path)],
            env=env,
            capture_output=True,  # run() reads both pipes to the end: no pipe-buffer deadlock
            text=True,
            timeout=240,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"PyBullet + MuJoCo EGL rendering did not finish in {e.timeout} s")
    assert res.returncode == 0, f"rendering subprocess failed (rc {res.returncode}):\n{res.stderr}"
    r = json.loads(res.stdout.strip().splitlines()[-1])
    assert r["items_px"] > 500
    assert r["cam_err_m"] < 1e-9
    assert r["median_mm"] <= 2.0 and r["p95_mm"] <= 5.0, r
