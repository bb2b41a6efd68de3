"""Write the recorded-style depth files under tests/data/real/ (issue 15, item 5).

Noisy SR305-like renders from the PyBullet backend, saved the way camera code saves them: a
16-bit PNG in millimetres (0 = missing) and a compressed ``.npz`` of float32 metres (NaN =
missing), with the intrinsics JSON ``{width, height, fx, fy, cx, cy}``. Deliberately *not* the
training setting (256 x 256 at 0.5 m): 320 x 240 with SR305 intrinsics scaled to it, camera
0.6 m above the table. Also writes ``truth_NNN.npz`` (segmentation and ground-truth stiffness,
uint8) so tests can tell item pixels from background without running the simulator.

    PYTHONPATH=core:plugins/backend_pybullet python scripts/make_real_test_data.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gentlegrasp.default_plugins.sensors import SR305Config, SR305Sensor
from gentlegrasp.depthio import write_depth_png
from gentlegrasp.types import SceneSpec
from gentlegrasp_pybullet import PyBulletBackend, PyBulletConfig

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "real"
SCENES = [("table", ("snack_box",), 3), ("table", ("lotion_bottle",), 5)]


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    sensor = SR305Sensor(SR305Config(width=320, height=240, seed=7))
    K = sensor.intrinsics
    (OUT / "intrinsics.json").write_text(json.dumps(K.to_dict(), indent=1) + "\n")
    with PyBulletBackend(PyBulletConfig(observation_height=0.6)) as be:
        for i, (mode, items, seed) in enumerate(SCENES):
            be.reset(SceneSpec(mode=mode, items=items, seed=seed))
            f = sensor.capture(be)
            if i == 0:
                write_depth_png(OUT / f"depth_{i:03d}.png", f.depth)
            else:
                np.savez_compressed(OUT / f"depth_{i:03d}.npz", depth=f.depth.astype(np.float32))
            np.savez_compressed(
                OUT / f"truth_{i:03d}.npz",
                segmentation=f.segmentation.astype(np.uint8),
                stiffness=np.rint(f.stiffness_gt * 10).astype(np.uint8),  # tones 0.1 .. 1.0
            )
            print(
                f"{items}: {np.isnan(f.depth).mean():.1%} missing, T_world_cam z "
                f"{f.T_world_cam[2, 3]:.3f} m"
            )


if __name__ == "__main__":
    main()
