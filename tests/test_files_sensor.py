"""The ``files`` sensor and the shared depth-file reader (issue 15 item 1, issue 11 item 4).

References are built independently of :mod:`gentlegrasp.depthio`: arrays are written with
NumPy / OpenCV and compared with what the reader returns.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from gentlegrasp.config import validate_config
from gentlegrasp.default_plugins.sensors import FilesConfig, FilesSensor
from gentlegrasp.depthio import read_depth, read_grey_png
from gentlegrasp.errors import ConfigError, UserError

H, W = 24, 32
K = {"width": W, "height": H, "fx": 40.0, "fy": 40.0, "cx": 15.5, "cy": 11.5}
DATA = Path(__file__).resolve().parent / "data" / "real"


def _depth_mm(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    mm = rng.integers(400, 700, size=(H, W)).astype(np.uint16)
    mm[0, :3] = 0  # missing
    return mm


@pytest.fixture
def rec(tmp_path: Path) -> Path:
    """A recording: depth_000.png (16-bit mm), depth_001.npy (float m), depth_002.npz, RGB for
    each, and the intrinsics."""
    for i in range(3):
        mm = _depth_mm(i)
        m = np.where(mm > 0, mm / 1000.0, np.nan).astype(np.float32)
        if i == 0:
            cv2.imwrite(str(tmp_path / "depth_000.png"), mm)
        elif i == 1:
            np.save(tmp_path / "depth_001.npy", m)
        else:
            np.savez_compressed(tmp_path / "depth_002.npz", depth=m, other=np.zeros(3))
        rgb = np.zeros((H, W, 3), np.uint8)
        rgb[..., 0] = 10 * (i + 1)  # red channel marks the frame (RGB order)
        cv2.imwrite(str(tmp_path / f"rgb_{i:03d}.png"), rgb[..., ::-1])
    (tmp_path / "K.json").write_text(json.dumps(K))
    return tmp_path


def sensor(**kw) -> FilesSensor:
    return FilesSensor(FilesConfig(**kw))


def test_replays_a_glob_in_name_order_with_file_names(rec):
    s = sensor(
        depth=str(rec / "depth_*"), rgb=str(rec / "rgb_*.png"), intrinsics=str(rec / "K.json")
    )
    assert len(s) == 3
    for i in range(3):
        f = s.capture(None)
        ref = _depth_mm(i).astype(np.float64) / 1000.0
        ref[ref == 0] = np.nan
        np.testing.assert_allclose(f.depth, ref, rtol=1e-6, equal_nan=True)
        assert f.depth.dtype == np.float32 and np.isnan(f.depth[0, :3]).all()
        assert f.meta["depth_file"].endswith(("depth_000.png", "depth_001.npy", "depth_002.npz")[i])
        assert f.meta["rgb_file"].endswith(f"rgb_{i:03d}.png")
        assert (f.rgb[..., 0] == 10 * (i + 1)).all() and (f.rgb[..., 1:] == 0).all()
        assert f.intrinsics.to_dict() == K and np.array_equal(f.T_world_cam, np.eye(4))
        assert f.segmentation is None and f.stiffness_gt is None
    with pytest.raises(ValueError, match="all 3 frame"):
        s.capture(None)


def test_a_name_with_glob_characters_that_exists_is_that_file(rec):
    """fixq's note on review 19: `cam[1].png` was always taken as a pattern (matching
    `cam1.png`), while evaluate's input identity hashes the literal file: the sensor read one
    file and the manifest identified another. A name that exists as it is is that file."""
    import shutil

    shutil.copy(rec / "depth_000.png", rec / "depth_[1].png")
    shutil.copy(rec / "depth_000.png", rec / "depth_1.png")  # what the pattern would match
    s = sensor(depth=str(rec / "depth_[1].png"), intrinsics=str(rec / "K.json"))
    assert len(s) == 1 and s.capture(None).meta["depth_file"].endswith("depth_[1].png")
    # a pattern that names no file as it is still matches
    assert len(sensor(depth=str(rec / "depth_00[01]*"), intrinsics=str(rec / "K.json"))) == 2


@pytest.mark.parametrize(
    "t", [(1523.4, -812.0, 1.2), (-999_999.5, 0.0, 0.0), (0.0, 0.0, 1e6)], ids=str
)
def test_a_pose_in_a_site_or_map_frame(rec, t):
    """Review 27 D4: +-1000 m refused a camera posed in a map or UTM-like site frame; the
    bound is 1e6 m, and a pose inside it is replayed as given."""
    T = np.eye(4)
    T[:3, 3] = t
    s = sensor(depth=str(rec / "depth_001.npy"), intrinsics=str(rec / "K.json"), pose=T.tolist())
    assert np.array_equal(s.capture(None).T_world_cam, T)


def test_folder_single_file_and_pose(rec):
    assert len(sensor(depth=str(rec), intrinsics=str(rec / "K.json"))) == 3
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.1, 0.2, 0.6]
    s = sensor(depth=str(rec / "depth_001.npy"), intrinsics=str(rec / "K.json"), pose=T.tolist())
    assert len(s) == 1
    assert np.array_equal(s.capture(None).T_world_cam, T)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"depth": "{d}/nothing_*.png"}, "matches no file"),
        ({"depth": "{d}/nope.png"}, "file not found"),
        ({"rgb": "{d}/rgb_00[01].png"}, "2 colour image(s) for 3 depth"),
        ({"intrinsics": "{d}/K_frac.json"}, "whole number"),
        ({"intrinsics": "{d}/K_nan.json"}, "fx"),
        ({"pose": [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "rigid"),
        ({"pose": [[1, 0], [0, 1]]}, "4x4"),
        ({"depth_scale": float("inf")}, "depth_scale"),
        # review 23 D3: a camera 1e308 m away, a principal point far outside the image
        (
            {"pose": [[1, 0, 0, 1e308], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
            "pose: translation [1e+308, 0.0, 0.0] m is not allowed; expected each of x, y, z "
            "within +-1e+06 m",
        ),
        ({"pose": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -1e6 - 0.5], [0, 0, 0, 1]]}, "+-1e+06 m"),
        ({"intrinsics": "{d}/K_cx.json"}, "cx 1e+308 is not allowed"),
        # review 23 D9: the file-kind wording of every input reader, not "file not found"
        ({"depth": "{d}/loop_a.png"}, "a broken symbolic link (or a link loop), expected a depth"),
        ({"depth": "{d}/fifo.png"}, "not a regular file (a device or pipe?), expected a depth"),
        (
            {"depth": "{d}/depth_000.png", "rgb": "{d}/fifo.png"},
            "sensor.rgb: "
            + "{d}/fifo.png: not a regular file (a device or pipe?), expected a colour",
        ),
    ],
)
def test_bad_options_are_config_errors(rec, kw, message):
    (rec / "K_frac.json").write_text(json.dumps({**K, "width": 32.5}))
    (rec / "K_nan.json").write_text(json.dumps(K).replace("40.0", "NaN", 1))
    (rec / "K_cx.json").write_text(json.dumps({**K, "cx": 1e308}))
    (rec / "loop_a.png").symlink_to("loop_b.png")
    (rec / "loop_b.png").symlink_to("loop_a.png")
    os.mkfifo(rec / "fifo.png")
    message = message.format(d=rec)
    opts = {"type": "files", "depth": f"{rec}/depth_*", "intrinsics": f"{rec}/K.json"}
    opts.update({k: v.format(d=rec) if isinstance(v, str) else v for k, v in kw.items()})
    data = {
        "backend": {"type": "none"},
        "sensor": opts,
        "scorer": {"type": "fge"},
        "execute": {"enabled": False},
    }
    with pytest.raises(ConfigError) as e:
        validate_config(data, source="c.yaml")
    assert "c.yaml: sensor" in str(e.value) and message in str(e.value), str(e.value)


def test_per_frame_size_checks(rec):
    cv2.imwrite(str(rec / "rgb_big.png"), np.zeros((H + 1, W, 3), np.uint8))
    s = sensor(
        depth=str(rec / "depth_000.png"),
        rgb=str(rec / "rgb_big.png"),
        intrinsics=str(rec / "K.json"),
    )
    with pytest.raises(ValueError, match=r"rgb_big.png: 32x25 differs from the depth image 32x24"):
        s.capture(None)
    (rec / "K_small.json").write_text(json.dumps({**K, "width": 16}))
    s = sensor(depth=str(rec / "depth_000.png"), intrinsics=str(rec / "K_small.json"))
    with pytest.raises(ValueError, match=r"intrinsics are for 16x24 but .*depth_000.png is 32x24"):
        s.capture(None)


# ----------------------------------------------------------------------------- depthio formats
def test_grey_png_with_three_equal_channels_and_8_bit(tmp_path):
    mm = _depth_mm(5)
    cv2.imwrite(str(tmp_path / "one.png"), mm)
    cv2.imwrite(str(tmp_path / "three.png"), np.repeat(mm[..., None], 3, axis=2))
    one, _ = read_depth(tmp_path / "one.png")
    three, _ = read_depth(tmp_path / "three.png")
    np.testing.assert_array_equal(one, three)
    grey8 = np.arange(H * W, dtype=np.uint32).reshape(H, W) % 200
    cv2.imwrite(str(tmp_path / "h3.png"), np.repeat(grey8.astype(np.uint8)[..., None], 3, axis=2))
    d, kind = read_depth(tmp_path / "h3.png", height_scale=0.001, camera_height=0.5)
    np.testing.assert_allclose(d, 0.5 - grey8 * 0.001, atol=1e-6)
    assert "8-bit height map" in kind
    assert read_grey_png(tmp_path / "three.png", "--stiffness").shape == (H, W)


def test_npy_float_metres_and_integer_units(tmp_path):
    m = np.linspace(0.3, 0.9, H * W, dtype=np.float64).reshape(H, W)
    m[1, 1], m[2, 2], m[3, 3] = np.nan, -1.0, np.inf  # all missing
    np.save(tmp_path / "f64.npy", m)
    d, kind = read_depth(tmp_path / "f64.npy")
    assert d.dtype == np.float32 and "float metres" in kind
    assert np.isnan(d[[1, 2, 3], [1, 2, 3]]).all()
    ok = np.isfinite(m) & (m > 0)
    np.testing.assert_allclose(d[ok], m[ok], rtol=1e-6)
    np.save(tmp_path / "u16.npy", (np.ones((H, W)) * 612).astype(np.uint16))
    d, _ = read_depth(tmp_path / "u16.npy", depth_scale=0.0005)
    np.testing.assert_allclose(d, 0.306, rtol=1e-6)
    np.save(tmp_path / "cube.npy", np.ones((2, H, W), np.float32))
    with pytest.raises(UserError, match=r"cube.npy: expected an \(H, W\) depth array"):
        read_depth(tmp_path / "cube.npy")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(UserError, match="obj.npy"):
        read_depth(tmp_path / "obj.npy")
    np.savez(tmp_path / "two.npz", a=np.ones((H, W)), b=np.ones((H, W)))
    with pytest.raises(UserError, match="none is named 'depth'"):
        read_depth(tmp_path / "two.npz")


def test_tiff_float_and_16_bit(tmp_path):
    m = np.full((H, W), 0.55, np.float32)
    m[4, 4] = np.nan
    cv2.imwrite(str(tmp_path / "f.tiff"), m)
    d, kind = read_depth(tmp_path / "f.tiff")
    assert "TIFF" in kind and np.isnan(d[4, 4]) and np.allclose(d[np.isfinite(d)], 0.55)
    cv2.imwrite(str(tmp_path / "u.tif"), np.full((H, W), 700, np.uint16))
    d, _ = read_depth(tmp_path / "u.tif")
    assert np.allclose(d, 0.7)


def test_exr_is_read_or_refused_clearly(tmp_path):
    (tmp_path / "d.exr").write_bytes(b"v/1\x01" + b"\x00" * 100)
    with pytest.raises(UserError, match=r"d.exr: (this OpenCV build cannot read OpenEXR|broken)"):
        read_depth(tmp_path / "d.exr")


def test_shipped_sample_data_reads():
    K_ = json.loads((DATA / "intrinsics.json").read_text())
    s = sensor(depth=str(DATA / "depth_*"), intrinsics=str(DATA / "intrinsics.json"))
    assert len(s) == 2
    for _ in range(2):
        f = s.capture(None)
        assert f.depth.shape == (K_["height"], K_["width"])
        valid = np.isfinite(f.depth)
        assert 0.9 < valid.mean() < 1.0  # SR305-like: a few missing pixels
        assert 0.4 < np.nanmedian(f.depth) < 0.8
