"""``detect`` / ``view`` defects from a hostile CLI review (f1 items 2-4): any registered scorer,
``view --host`` with an IPv4-mapped address, nothing left behind on a full disk, and messages
that name the option and what is allowed."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from _cli_helpers import checkout_env, detect_candidates, error_line, run_with_detect

from gentlegrasp.hookspecs import hookimpl

REPO = Path(__file__).resolve().parents[1]
H, W = 48, 64


@pytest.fixture
def d(tmp_path) -> Path:
    p = tmp_path / "in"
    p.mkdir()
    depth = np.full((H, W), 500, np.uint16)
    depth[20:28, 15:50] = 460
    cv2.imwrite(str(p / "depth.png"), depth)
    stiff = np.full((H, W), 60, np.uint8)
    stiff[20:28, 15:50] = 220
    cv2.imwrite(str(p / "stiff.png"), stiff)
    colour = np.zeros((H, W, 3), np.uint8)
    colour[..., 1] = 90
    cv2.imwrite(str(p / "colour.png"), colour)
    K = {"width": W, "height": H, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}
    (p / "K.json").write_text(json.dumps(K))
    return p


# ----------------------------------------------------------------------------- item 2: --scorer
def test_detect_runs_stiffness_stability(d, tmp_path, monkeypatch, capsys):
    """The registered stiffness_stability scorer runs (it was refused by a fixed choice list)."""
    doc = detect_candidates(
        ["detect", "--depth", d / "depth.png", "--intrinsics", d / "K.json"]
        + ["--scorer", "stiffness_stability", "--stiffness", d / "stiff.png"],
        tmp_path / "o",
        monkeypatch,
        capsys,
    )
    assert doc["scorer"] == "stiffness_stability" and doc["candidates"]
    assert "pool" in doc["options"]  # its own options model, not FGE's


def test_detect_runs_a_third_party_scorer(d, tmp_path, monkeypatch, capsys):
    """A scorer registered by another plugin is built through the registry with its options."""
    from pydantic import BaseModel, ConfigDict

    from gentlegrasp import grasp_pose_cam
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.types import GraspCandidate

    class Opts(BaseModel):
        model_config = ConfigDict(extra="forbid")
        top_k: int = 3

    seen = {}

    class Centre:
        def __init__(self, o):
            self.o = o

        def score(self, frame, stiffness, gripper):
            seen["top_k"], seen["stiffness"] = self.o.top_k, stiffness
            T = grasp_pose_cam(W // 2, H // 2, 0.0, 0.46, frame)  # every candidate needs one
            return [
                GraspCandidate(
                    row=H // 2,
                    col=W // 2,
                    angle=0.0,
                    opening=0.05,
                    depth=0.46,
                    score=1.0,
                    pose_cam=T,
                    pose_world=frame.T_world_cam @ T,
                )
            ]

    class Plugin:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("centre_test", Centre, config=Opts, description="test")

    reg = get_registry()
    reg.register_plugin(Plugin(), name="centre_test_plugin")
    try:
        doc = detect_candidates(
            ["detect", "--depth", d / "depth.png", "--intrinsics", d / "K.json"]
            + ["--scorer", "centre_test", "--top-k", 7],
            tmp_path / "o",
            monkeypatch,
            capsys,
        )
        assert seen == {"top_k": 7, "stiffness": None}
        assert doc["scorer"] == "centre_test" and doc["candidates"][0]["row"] == H // 2
        # a detect option the scorer has no option for names both
        line = error_line(
            *run_with_detect(
                ["detect", "--depth", d / "depth.png", "--intrinsics", d / "K.json"]
                + ["--scorer", "centre_test", "--margin", 2, "--out", tmp_path / "o2"],
                monkeypatch,
                capsys,
            )
        )
        assert "--margin" in line and "'centre_test' has no option 'margin'" in line
    finally:
        reg.unregister_plugin("centre_test_plugin")


@pytest.mark.parametrize(
    "args, names",
    [
        (["--scorer", "nosuch"], ["unknown grasp scorer 'nosuch'.", "Registered: fge,"]),
        (
            ["--scorer", "stiffness_stability"],
            ["--scorer stiffness_stability needs --stiffness"],
        ),
        (["--config", "{d}/seg.yaml"], ["contact_source: 'segmentation'", "depth image"]),
    ],
    ids=["unknown", "stability_without_stiffness", "segmentation"],
)
def test_detect_scorer_errors(d, tmp_path, monkeypatch, capsys, args, names):
    (d / "seg.yaml").write_text("contact_source: segmentation\n")
    args = [a.format(d=d) if isinstance(a, str) else a for a in args]
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.png", "--intrinsics", d / "K.json", *args]
            + ["--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    for n in names:
        assert n in line, line
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- item 4: messages
@pytest.mark.parametrize(
    "args, names, absent",
    [
        (
            ["--intrinsics", "{d}/K.json", "--heights", "10000"],
            ["--heights 10000:", "behind the camera", "must be below"],
            ["fge: fge:"],
        ),
        (
            ["--px-per-m", "1e9"],
            ["--px-per-m 1e+09", "at most 7500 px/m", "gaussian_sigma"],
            ["smoothing sigma"],
        ),
        (
            ["--intrinsics", "{d}/K.json", "--top-k", "1000000000"],
            ["--top-k 1000000000", "1000", "scorer 'fge'"],
            ["options.top_k"],
        ),
        (
            ["--intrinsics", "{d}/K.json", "--scorer", "stiffness_fge"]
            + ["--stiffness", "{d}/colour.png"],
            ["--stiffness", "not a grey stiffness image"],
            ["depth image)"],
        ),
    ],
    ids=["heights", "px_per_m", "top_k", "colour_stiffness"],
)
def test_detect_messages_name_the_option(d, tmp_path, monkeypatch, capsys, args, names, absent):
    args = [a.format(d=d) for a in args]
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", d / "depth.png", *args, "--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    for n in names:
        assert n in line, line
    for n in absent:
        assert n not in line, line


def test_px_per_m_limit_in_the_message_works(d, tmp_path, monkeypatch, capsys):
    """The limit the message gives is one that runs (and the next step above is refused)."""
    base = ["detect", "--depth", d / "depth.png", "--out", tmp_path / "o"]
    code, out, err = run_with_detect([*base, "--px-per-m", 7500], monkeypatch, capsys)
    assert code == 0, err
    line = error_line(*run_with_detect([*base, "--px-per-m", 7501], monkeypatch, capsys))
    assert "at most 7500 px/m" in line


def test_top_k_help_says_the_real_range(monkeypatch, capsys):
    code, out, err = run_with_detect(["detect", "--help"], monkeypatch, capsys)
    assert code == 0
    text = " ".join(out.split())
    assert "1 to the scorer's limit: 1000" in text
    assert "at most 1e9" not in text and "7500" in text  # --px-per-m's working limit


@pytest.mark.parametrize(
    "values, names",
    [
        (np.full((H, W), np.nan, np.float32), [f"{H * W} NaN", "metres > 0"]),
        (np.full((H, W), -0.5, np.float32), [f"{H * W} negative", "metres > 0"]),
        (
            np.concatenate([np.full((H // 2, W), np.inf), np.zeros((H // 2, W))]),
            [f"{H * W // 2} infinite", f"{H * W // 2} 0"],
        ),
        (np.full((H, W), -3, np.int16), [f"{H * W} negative", "--depth-scale units"]),
        # review 23 D7: valid float64 values that the float32 conversion makes inf or 0
        (np.full((H, W), 1e308), [f"{H * W} too large for float32 (inf after the conversion)"]),
        (
            np.concatenate([np.full((H // 2, W), 1e-60), np.full((H // 2, W), -1.0)]),
            [f"{H * W // 2} too small for float32 (0 after", f"{H * W // 2} negative"],
        ),
    ],
    ids=["nan", "negative", "inf_and_zero", "negative_int", "f64_overflow", "f64_underflow"],
)
def test_npy_without_valid_depth_says_what_is_wrong(
    d, tmp_path, monkeypatch, capsys, values, names
):
    np.save(tmp_path / "bad.npy", values)
    line = error_line(
        *run_with_detect(
            ["detect", "--depth", tmp_path / "bad.npy", "--intrinsics", d / "K.json"]
            + ["--out", tmp_path / "o"],
            monkeypatch,
            capsys,
        )
    )
    assert "no valid pixel" in line and "every pixel is 0" not in line, line
    for n in names:
        assert n in line, line


def test_no_valid_pixel_counts_the_depth_scale_underflow(d, tmp_path, monkeypatch, capsys):
    """Review 23 D7: integer depth x a tiny --depth-scale is 0 m in float32; the breakdown said
    only "1039 0" of 76800 pixels. Now every pixel is counted, as file zeros or underflow."""
    img = np.full((H, W), 500, np.uint16)
    img[: H // 4] = 0
    cv2.imwrite(str(tmp_path / "d.png"), img)
    args = ["detect", "--depth", tmp_path / "d.png", "--intrinsics", d / "K.json"]
    line = error_line(
        *run_with_detect(
            [*args, "--depth-scale", "1e-308", "--out", tmp_path / "o"], monkeypatch, capsys
        )
    )
    zeros = H // 4 * W
    assert f"of {H * W} pixels, {zeros} 0, {H * W - zeros} positive but 0 m in float32" in line
    assert "--depth-scale 1e-308" in line, line


def test_unknown_name_messages_have_a_separator(monkeypatch):
    from gentlegrasp.plugins import unknown_name_message
    from gentlegrasp.world.catalog import get_item

    msg = unknown_name_message("x", "backends", "nosuch", ["fake"])
    assert "unknown backend 'nosuch'. Registered: fake." in msg
    with pytest.raises(ValueError) as e:
        get_item("zzzzzzzzzzzz")
    assert "'zzzzzzzzzzzz'. Known items:" in str(e.value)


def test_disabled_plugin_is_named_in_unknown_name_error(monkeypatch):
    """``GENTLEGRASP_DISABLE_PLUGINS=pybullet`` and then ``backend: pybullet``: the error says
    the plugin is disabled by that variable (it said only "unknown backend")."""
    from gentlegrasp.errors import ConfigError
    from gentlegrasp.plugins import DISABLE_ENV, Registry

    monkeypatch.setenv(DISABLE_ENV, "pybullet")
    reg = Registry().load()
    with pytest.raises(ConfigError) as e:
        reg.get("backends", "pybullet", where="c.yaml: backend.type")
    msg = str(e.value)
    assert "unknown backend 'pybullet'." in msg
    assert f"Disabled by {DISABLE_ENV}: pybullet" in msg


# ----------------------------------------------------------------------------- item 4: full disk
def test_detect_full_disk_leaves_nothing(d, tmp_path, monkeypatch, capsys):
    """ENOSPC on the last file: no stiffness.png / stiffness.npy / grasps.png left behind, no
    temporary file, and the --out folder it created is gone (an existing one is unchanged)."""
    from gentlegrasp import io as gio

    real = gio._write_temp

    def full(path, data):
        if path.name == "candidates.json":
            raise OSError(28, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(gio, "_write_temp", full)
    out = tmp_path / "new" / "o"
    args = ["detect", "--depth", d / "depth.png", "--intrinsics", d / "K.json"]
    args += ["--scorer", "stiffness_fge", "--estimator", "constant"]
    line = error_line(*run_with_detect([*args, "--out", out], monkeypatch, capsys))
    assert "No space left on device" in line
    assert not (tmp_path / "new").exists()
    # an existing earlier output (before: a folder holding only grasps.png, which was refused
    # before any work, so the full disk on an existing output was never reached)
    old = tmp_path / "old"
    monkeypatch.setattr(gio, "_write_temp", real)
    detect_candidates(args, old, monkeypatch, capsys)
    before = {p.name: p.read_bytes() for p in old.iterdir()}
    assert sorted(before) == ["candidates.json", "grasps.png", "stiffness.npy", "stiffness.png"]
    monkeypatch.setattr(gio, "_write_temp", full)
    line = error_line(*run_with_detect([*args, "--out", old], monkeypatch, capsys))
    assert "No space left on device" in line
    assert {p.name: p.read_bytes() for p in old.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "old"]  # no .old.xxxx.tmp


# ------------------------------------------------------- a rerun never deletes what is not its own
def _detect_args(d: Path) -> list:
    return ["detect", "--depth", d / "depth.png", "--intrinsics", d / "K.json"]


def test_detect_refuses_an_out_holding_its_inputs(d, tmp_path, monkeypatch, capsys):
    """The review's repro: the inputs kept in OUT, `detect` once (an earlier output), then
    `detect --depth S/depth.png --out S` again: before, exit 0 and S held only candidates.json
    and grasps.png (the inputs deleted with the old folder)."""
    import gentlegrasp_fge._detect as det

    s = tmp_path / "S"
    shutil.copytree(d, s)
    inputs = sorted(p.name for p in s.iterdir())
    detect_candidates(_detect_args(d), tmp_path / "x", monkeypatch, capsys)
    for p in (tmp_path / "x").iterdir():  # S as the old code's first `detect --out S` left it
        p.rename(s / p.name)
    before = {p.name: p.read_bytes() for p in s.iterdir()}
    read, real_read = [], det.read_depth
    monkeypatch.setattr(det, "read_depth", lambda *a, **k: read.append(1) or real_read(*a, **k))
    args = ["detect", "--depth", s / "depth.png", "--intrinsics", s / "K.json", "--out", s]
    line = error_line(*run_with_detect(args, monkeypatch, capsys))
    assert f"--out {s}: the input {s / 'depth.png'} lies inside it" in line, line
    assert not read  # refused before any work
    assert {p.name: p.read_bytes() for p in s.iterdir()} == before
    assert set(inputs) < set(before)


@pytest.mark.parametrize("what", ["run output", "notes"])
def test_detect_refuses_an_out_holding_files_it_does_not_write(
    d, tmp_path, monkeypatch, capsys, what
):
    """Before: a `run` output (result.json, frame.npz, ... and a candidates.json of an earlier
    `detect --depth R/depth_mm.png --out R`) or a user's notes next to a detect output were
    deleted by a detect rerun, silently."""
    out = tmp_path / "R"
    detect_candidates(_detect_args(d), out, monkeypatch, capsys)
    extra = ["result.json", "frame.npz"] if what == "run output" else ["notes.txt"]
    for name in extra:
        (out / name).write_text("keep me")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    line = error_line(*run_with_detect([*_detect_args(d), "--out", out], monkeypatch, capsys))
    assert f"--out {out}: holds {', '.join(sorted(extra))}, not written by this command" in line
    assert "choose another folder or remove them" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R", "in"]


def test_detect_checks_that_the_parent_of_out_is_writable_up_front(
    d, tmp_path, monkeypatch, capsys
):
    """OUT is built next to it: an existing, writable OUT in a folder where no new folder can
    be made is refused before any work (before: only `os.access(OUT)` was checked, so the whole
    detection ran and failed at the end). The parent is made unwritable by refusing
    ``mkdtemp`` there (root, who runs these tests, passes any ``chmod``)."""
    import tempfile

    import gentlegrasp_fge._detect as det

    out = tmp_path / "ro" / "o"
    detect_candidates(_detect_args(d), out, monkeypatch, capsys)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = tempfile.mkdtemp

    def read_only(*a, dir=None, **k):
        if dir is not None and Path(dir) == out.parent:
            raise PermissionError(13, "Permission denied")
        return real(*a, dir=dir, **k)

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    read = []
    real_read = det.read_depth
    monkeypatch.setattr(det, "read_depth", lambda *a, **k: read.append(1) or real_read(*a, **k))
    line = error_line(*run_with_detect([*_detect_args(d), "--out", out], monkeypatch, capsys))
    assert f"cannot write in {out.parent} (Permission denied)" in line, line
    assert not read  # before: read, scored, then "cannot create a folder" at the end
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("unshare") is None, reason="needs root and unshare"
)
def test_detect_full_tmpfs_for_real(d, tmp_path):
    """The review's repro: a 300 KiB tmpfs, pix2stiffness + stiffness_fge: nothing written."""
    full = tmp_path / "full"
    full.mkdir()
    env = checkout_env()
    cmd = (
        f"mount -t tmpfs -o size=300k t {full} && {sys.executable} -m gentlegrasp.cli detect "
        f"--depth {REPO}/tests/data/real/depth_000.png --intrinsics "
        f"{REPO}/tests/data/real/intrinsics.json --estimator pix2stiffness --scorer "
        f"stiffness_fge --out {full}/o; echo rc=$?; ls -A {full}"
    )
    r = subprocess.run(
        ["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, timeout=300, env=env
    )
    if "mount" in r.stderr and "rc=" not in r.stdout:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    assert "rc=2" in r.stdout, (r.stdout, r.stderr)
    assert r.stdout.strip().endswith("rc=2"), r.stdout  # `ls -A` printed nothing
    assert "No space left on device" in r.stderr


@pytest.mark.skipif(shutil.which("chattr") is None, reason="needs chattr")
def test_detect_in_an_immutable_parent_is_refused_up_front(d, tmp_path, monkeypatch, capsys):
    """For real: an earlier output, itself writable, in a folder made immutable (chattr +i, so
    also as root). Before: the whole detection ran, then "cannot create a folder" at the end."""
    import gentlegrasp_fge._detect as det

    out = tmp_path / "p" / "o"
    detect_candidates(_detect_args(d), out, monkeypatch, capsys)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    if subprocess.run(["chattr", "+i", str(out.parent)], capture_output=True).returncode:
        pytest.skip("chattr +i refused (not root, or a file system without it)")
    try:
        read, real_read = [], det.read_depth
        monkeypatch.setattr(det, "read_depth", lambda *a, **k: read.append(1) or real_read(*a, **k))
        line = error_line(*run_with_detect([*_detect_args(d), "--out", out], monkeypatch, capsys))
    finally:
        subprocess.run(["chattr", "-i", str(out.parent)], check=True)
    assert f"--out {out}: cannot write in {out.parent}" in line, line
    assert not read and {p.name: p.read_bytes() for p in out.iterdir()} == before
