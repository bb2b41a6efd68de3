"""Review 37 D5 / D6: ``detect``'s ``--gripper-px`` "too large" hint fits the scale it used,
and an ``--out`` that cannot be made gives its one error line, without a lock warning first."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import error_line, run_with_detect

H, W = 48, 64
F = 240.0  # px: at the 0.6 m table 400 px/m


@pytest.fixture
def d(tmp_path) -> Path:
    p = tmp_path / "in"
    p.mkdir()
    depth = np.full((H, W), 0.6, np.float32)
    depth[16:32, 20:44] = 0.55
    np.save(p / "depth.npy", depth)
    K = {"width": W, "height": H, "fx": F, "fy": F, "cx": 31.5, "cy": 23.5}
    (p / "K.json").write_text(json.dumps(K))
    return p


@pytest.mark.parametrize(
    "scale, want",
    [
        (
            ["--intrinsics", "K.json"],
            "(1 m is 400 px at the scale of --intrinsics at the median depth; ",
        ),
        (["--px-per-m", "500"], "(1 m is 500 px at the scale of --px-per-m; give fewer pixels)"),
        ([], "(give --px-per-m or --intrinsics for the image scale)"),
    ],
    ids=["intrinsics", "px_per_m", "nominal"],
)
def test_gripper_px_too_large_hint_fits_the_scale(d, tmp_path, monkeypatch, capsys, scale, want):
    """D5: with --intrinsics or --px-per-m given, the line told the user to give them; the
    scale is theirs then, and the hint says how many pixels 1 m is at it. Only the nominal scale
    (neither given) asks for one."""
    scale = [str(d / a) if a.endswith(".json") else a for a in scale]
    argv = ["detect", "--depth", d / "depth.npy", *scale, "--gripper-px", "1000000,11,4"]
    line = error_line(*run_with_detect([*argv, "--out", tmp_path / "o"], monkeypatch, capsys))
    assert line.startswith("error: --gripper-px '1000000,11,4': 1000000 px at "), line
    assert "(max_opening); at most 1 m " + want in line, line
    if scale:  # the user gave the scale: not asked for it again
        assert "give --px-per-m or --intrinsics" not in line, line


def test_out_in_proc_is_one_error_line(d, monkeypatch, capsys):
    """D6: ``--out /proc/x`` printed 'warning: --out /proc/x: cannot be locked ...' and then the
    error: as root, ``os.access`` says /proc is writable, yet nothing can be made in it."""
    if not Path("/proc").is_dir():
        pytest.skip("no /proc")
    argv = ["detect", "--depth", d / "depth.npy", "--px-per-m", "400", "--out", "/proc/x"]
    code, out, err = run_with_detect(argv, monkeypatch, capsys)
    line = error_line(code, out, err)
    assert line.startswith("error: --out /proc/x: cannot write in /proc"), line
    assert "warning" not in err, err


@pytest.mark.parametrize("code", [errno.ENOENT, errno.EACCES, errno.EROFS])
def test_no_lock_warning_where_the_lock_file_cannot_be_made(tmp_path, monkeypatch, capsys, code):
    """D6, without /proc or root: ``os.access`` says the parent is writable but the lock file
    cannot be made there (so neither can OUT, whose own check gives the one line)."""
    from gentlegrasp.io import out_lock

    real_open = os.open

    def refuse_lock_file(path, flags, *a, **k):
        if str(path).endswith(".lock") and flags & os.O_CREAT:
            raise OSError(code, os.strerror(code))
        return real_open(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", refuse_lock_file)
    with out_lock(tmp_path / "new") as held:
        assert not held
    assert capsys.readouterr().err == ""


def test_the_lock_warning_stays_where_out_can_be_made(tmp_path, monkeypatch, capsys):
    """The warning is kept where the command goes on unlocked: here the lock file's name is
    taken by a folder (EISDIR), OUT itself can be made."""
    from gentlegrasp.io import out_lock, out_lock_file

    out = tmp_path / "new"
    out_lock_file(out).mkdir()
    with out_lock(out) as held:
        assert not held
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"warning: --out {out}: cannot be locked (") and "directory" in line
