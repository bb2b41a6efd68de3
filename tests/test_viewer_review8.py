"""Review 8 of the viewer: a detect output's picture and stiffness map (defect 2), framing left
of the GUI panel (5), a bare TCP connect (6), Ctrl-C while serving (7) and the messages for a
half-written or missing folder (8)."""

from __future__ import annotations

import json

import numpy as np

from gentlegrasp._viewer.scene import modes_of
from gentlegrasp._viewer.sources import open_folder


def _detect_folder(tmp_path, *, scale=2):
    """A detect output the way `gentlegrasp detect` writes it: grasps.png ``scale`` times the
    depth's size (each pixel a scale x scale block), stiffness.npy at the depth's size."""
    import cv2

    H, W = 24, 32
    depth_mm = np.full((H, W), 500, np.uint16)
    depth_mm[8:16, 10:20] = 450
    src = tmp_path / "depth.png"
    cv2.imwrite(str(src), depth_mm)
    out = tmp_path / "det"
    out.mkdir()
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)  # RGB
    big = np.repeat(np.repeat(small, scale, axis=0), scale, axis=1)
    cv2.imwrite(str(out / "grasps.png"), cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    S = np.zeros((H, W), np.float32)
    S[8:16, 10:20] = 0.75
    np.save(out / "stiffness.npy", S)
    doc = {
        "format": "gentlegrasp.candidates/1",
        "scorer": "stiffness_fge",
        "depth_file": str(src),
        "depth_kind": "16-bit depth x 0.001 m, 0 = missing",
        "intrinsics": {"width": W, "height": H, "fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5},
        "gripper": {},
        "stiffness_npy": str(out / "stiffness.npy"),
        "stiffness_source": "pix2stiffness",
        "candidates": [{"row": 12, "col": 15, "angle_deg": 0.0, "opening_m": 0.05,
                        "depth_m": 0.47, "score": 1.0}],
    }  # fmt: skip
    (out / "candidates.json").write_text(json.dumps(doc))
    return out, small, S


def test_detect_picture_twice_the_depth_colours_the_points(tmp_path):
    """detect draws grasps.png an integer factor larger than the depth: the viewer used it only
    at the depth's size and showed every point flat grey (160) otherwise."""
    out, small, S = _detect_folder(tmp_path, scale=2)
    sc = open_folder(out).scene("detect")
    np.testing.assert_array_equal(sc.arrays["rgb"], small)  # 2 x 2 blocks averaged back
    # the estimated map detect wrote is offered (Colour by, 2D maps) and is the file's
    np.testing.assert_array_equal(sc.arrays["stiffness"], S)
    assert "stiffness" in modes_of(sc.arrays)
    assert "estimated stiffness: stiffness.npy (pix2stiffness)" in sc.note


def test_detect_broken_picture_or_map_is_said_in_the_panel(tmp_path):
    out, _, _ = _detect_folder(tmp_path, scale=1)
    (out / "grasps.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    np.save(out / "stiffness.npy", np.zeros((5, 5), np.float32))
    sc = open_folder(out).scene("detect")
    assert "grasps.png cannot be read" in sc.note
    assert "stiffness.npy is not used" in sc.note and "(24, 32)" in sc.note
    assert "stiffness" not in sc.arrays
    # grey by height, not one flat grey: the raised box (450 mm) is lighter than the table
    rgb = sc.arrays["rgb"]
    assert (rgb[..., 0] == rgb[..., 1]).all() and rgb[12, 15, 0] > rgb[0, 0, 0] + 50
    import cv2

    cv2.imwrite(str(out / "grasps.png"), np.zeros((24, 40, 3), np.uint8))  # another aspect
    (out / "stiffness.npy").unlink()
    sc = open_folder(out).scene("detect")
    assert "grasps.png is 40 x 24, not the depth's 32 x 24" in sc.note
    assert "names stiffness.npy, but it is not here" in sc.note
