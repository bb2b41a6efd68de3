"""``generate --profile fast``: deterministic given the seed (1 or 2 workers), a valid dataset,
the preset reaching the backend, no fsync per file, and bad values rejected in one line.

The default profile's bytes are pinned by tests/test_dataset_reference.py; here the fast
dataset is checked for what it promises instead (same files, loadable, items in the bin and
labelled as meta.json lists them, stiffness only on items)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import gentlegrasp.dataset as ds
from gentlegrasp.cli import main
from gentlegrasp.dataset import (
    FAST_BACKEND_OPTIONS,
    SAMPLE_FILES,
    GenerateArgs,
    generate,
    iter_samples,
    load_sample,
)
from gentlegrasp.errors import UserError
from gentlegrasp.world import item_in_bin

SIZE = 64


def _args(profile: str = "fast", scenes: int = 3, **kw) -> GenerateArgs:
    return GenerateArgs(
        backend="mujoco", split="train", scenes=scenes, seed=5, size=SIZE, profile=profile, **kw
    )


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted((root / "samples").rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def fast_ds(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fast") / "ds"
    generate(_args(), out, workers=1, progress=False)
    return out


def test_fast_dataset_is_deterministic_for_any_worker_count(fast_ds, tmp_path):
    generate(_args(), tmp_path / "two", workers=2, progress=False)
    a, b = _files(fast_ds), _files(tmp_path / "two")
    assert sorted(a) == sorted(b) and len(a) == 3 * len(SAMPLE_FILES)
    assert a == b


def test_fast_dataset_is_valid(fast_ds):
    info = json.loads((fast_ds / "dataset.json").read_text())
    assert info["args"]["profile"] == "fast"
    samples = list(iter_samples(fast_ds))
    assert len(samples) == 3
    for d in samples:
        s = load_sample(d)
        items = s["meta"]["items"]
        assert len(items) == 4
        assert all(item_in_bin(it["name"], np.array(it["pose"])) for it in items)
        labels = set(np.unique(s["segmentation"]))
        assert labels <= set(range(len(items) + 1)) and len(labels) >= 3
        on_items = s["segmentation"] > 0
        assert (s["stiffness"][~on_items] == 0).all() and (s["stiffness"][on_items] > 0).all()
        assert s["rgb"].shape == (SIZE, SIZE, 3)
        assert np.isfinite(s["depth"][on_items]).all()


def test_fast_profile_reaches_the_backend_and_skips_per_file_fsync(monkeypatch, tmp_path):
    """The fast dataset settles other poses than the default one for the same seed (the preset
    reached the backend), and writes without fsync per file but flushes once at the end."""
    calls = {"fsync": 0, "syncfs": 0}
    real_fsync = ds.os.fsync

    def fsync(fd: int) -> None:
        # only this test's folder counts: os.fsync is patched process-wide, and a thread left
        # by an earlier test in the same process (a lock, a writer) may flush its own file
        if os.readlink(f"/proc/self/fd/{fd}").startswith(str(tmp_path)):
            calls["fsync"] += 1
        real_fsync(fd)

    monkeypatch.setattr(ds.os, "fsync", fsync)
    monkeypatch.setattr(ds, "_sync_filesystem", lambda p: calls.__setitem__("syncfs", 1))
    poses, seen = {}, {}
    for profile in ("default", "fast"):
        calls.update(fsync=0, syncfs=0)
        generate(_args(profile, scenes=2), tmp_path / profile, workers=1, progress=False)
        meta = json.loads((tmp_path / profile / "samples" / "000000" / "meta.json").read_text())
        poses[profile] = np.array([it["pose"] for it in meta["items"]])
        seen[profile] = dict(calls)
    # dataset.json is written atomically (with fsync) twice in both profiles
    assert seen["default"]["fsync"] - seen["fast"]["fsync"] == 2 * len(SAMPLE_FILES)
    assert (seen["default"]["syncfs"], seen["fast"]["syncfs"]) == (0, 1)
    assert not np.allclose(poses["default"], poses["fast"], atol=1e-4)


def test_backend_config_puts_explicit_options_over_the_preset():
    a = _args(backend_options=(("settle_timestep", 0.002),))
    assert a.backend_config() == {**FAST_BACKEND_OPTIONS["mujoco"], "settle_timestep": 0.002}
    assert _args("default").backend_config() == {}
    assert "profile" not in _args("default").identity()  # old datasets keep their identity


def _cli_error(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as e:
        main(["generate", "--scenes", "1", "--size", "32", "--no-progress", *argv])
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_bad_profile_values_are_one_line_errors(tmp_path, capsys):
    out = tmp_path / "o"
    err = _cli_error(capsys, "--backend", "mujoco", "--profile", "turbo", "--out", str(out))
    assert "'--profile'" in err and "'turbo'" in err and "default" in err and "fast" in err
    err = _cli_error(capsys, "--backend", "pybullet", "--profile", "fast", "--out", str(out))
    assert "--profile fast: defined for --backend mujoco only, got --backend 'pybullet'" in err
    assert not out.exists()
    with pytest.raises(UserError, match=r"--profile: expected one of default, fast, got 'Fast'"):
        generate(_args("Fast"), out, progress=False)
    assert not out.exists()


def test_resuming_with_another_profile_is_refused(fast_ds, capsys):
    err = _cli_error(capsys, "--backend", "mujoco", "--seed", "5", "--out", str(fast_ds))
    assert '--profile: folder has "fast", command asks "default"' in err


def test_a_fast_dataset_of_an_older_revision_is_not_resumed(fast_ds, tmp_path):
    """A fast dataset made before FAST_PROFILE_VERSION (no such key in its dataset.json: the
    piles of the earlier fast profile) is refused in one line; the current one resumes."""
    import shutil

    out = tmp_path / "old"
    shutil.copytree(fast_ds, out)
    info = json.loads((out / "dataset.json").read_text())
    assert info["args"]["fast_profile"] == ds.FAST_PROFILE_VERSION
    generate(_args(scenes=4), out, workers=1, progress=False)  # the current revision resumes
    del info["args"]["fast_profile"]
    (out / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(
        UserError,
        match=r"was made by another gentlegrasp version \(the fast profile's version: folder none, "
        r"this version 2, so its piles would differ\); finish it with the gentlegrasp",
    ):
        generate(_args(scenes=5), out, workers=1, progress=False)


def test_a_mujoco_dataset_of_another_lighting_is_not_resumed(fast_ds, tmp_path):
    """Review 40 D2: review 38 D4 changed MuJoCo's lights (RGB up to 95 / 255 apart) and a
    dataset made before resumed silently, mixing two renderings. Its dataset.json records the
    lighting's revision (2, written out here); one without it (or another) is refused."""
    import shutil

    out = tmp_path / "lit"
    shutil.copytree(fast_ds, out)
    info = json.loads((out / "dataset.json").read_text())
    assert info["args"]["mjcf_lighting"] == 2
    del info["args"]["mjcf_lighting"]
    (out / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(
        UserError,
        match=r"another gentlegrasp version \(the MuJoCo lighting revision: folder none, this "
        r"version 2, so its RGB would differ\); finish it",
    ):
        generate(_args(scenes=5), out, workers=1, progress=False)
    pb = GenerateArgs(backend="pybullet", split="train", scenes=1)
    assert "mjcf_lighting" not in pb.identity()  # PyBullet's lights are its renderer's own


def test_resume_remakes_a_sample_left_with_empty_files(fast_ds, tmp_path):
    """What a power cut during a fast run leaves (the sample folder renamed into place, its
    files not yet on disk: empty) is made again on resume, byte for byte, not counted done."""
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(fast_ds, out)
    want = _files(out)
    for f in ("rgb.png", "meta.json"):
        (out / "samples" / "000001" / f).write_bytes(b"")
    generate(_args(), out, workers=1, progress=False)
    assert _files(out) == want


def test_a_failed_flush_is_an_error_not_silence(monkeypatch, tmp_path):
    """syncfs failing (a write-back error) raises instead of being ignored, and generate says
    so in one line instead of reporting a finished dataset; the flush comes before dataset.json
    is completed (its intrinsics)."""
    import ctypes
    import errno

    class Libc:
        @staticmethod
        def syncfs(fd: int) -> int:
            ctypes.set_errno(errno.EIO)
            return -1

    monkeypatch.setattr(ds.ctypes, "CDLL", lambda *a, **k: Libc())
    with pytest.raises(OSError) as e:
        ds._sync_filesystem(tmp_path)
    assert e.value.errno == errno.EIO
    with pytest.raises(UserError, match=r"flushing the samples to disk failed \(Input/output"):
        generate(_args(scenes=1), tmp_path / "ds", workers=1, progress=False)
    assert "intrinsics" not in json.loads((tmp_path / "ds" / "dataset.json").read_text())


def test_fast_profile_pngs_hold_the_same_pixels(fast_ds):
    """The fast profile's RGB and depth PNGs use another row filter and zlib strategy (other
    bytes than OpenCV's default encoding of the same image) and decode to the very same
    pixels; the default profile's bytes are OpenCV's default."""
    import cv2

    from gentlegrasp.io import encode_png, read_png

    for d in iter_samples(fast_ds):
        for name in ds.FAST_PNG:
            data = (d / name).read_bytes()
            img = read_png(d / name)  # RGB for rgb.png, as load_sample reads it
            assert img.shape[:2] == (SIZE, SIZE) and img.any()
            assert data != encode_png(img)
            assert data == ds._png(name, img, "fast")
            assert ds._png(name, img, "default") == encode_png(img)
            for enc in (ds._png(name, img, "fast"), encode_png(img)):  # both lossless
                back = cv2.imdecode(np.frombuffer(enc, np.uint8), cv2.IMREAD_UNCHANGED)
                if back.ndim == 3:
                    back = cv2.cvtColor(back, cv2.COLOR_BGR2RGB)
                assert back.dtype == img.dtype and np.array_equal(back, img)
