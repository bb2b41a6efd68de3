"""view re-reading a detect output's depth with an edited ``depth_read`` (review 16 D6)."""

from __future__ import annotations

import json

import cv2
import numpy as np
from click.testing import CliRunner


def _detect_a_box(tmp_path):
    """A 16-bit depth PNG of one box on a table and ``detect``'s output for it."""
    from gentlegrasp_fge._detect import detect_command

    d = np.full((96, 128), 600, np.uint16)
    d[30:60, 40:80] = 550
    src = tmp_path / "box.png"
    cv2.imwrite(str(src), d)
    out = tmp_path / "det"
    r = CliRunner().invoke(
        detect_command, ["--depth", str(src), "--px-per-m", "300", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    return d, src, out


def test_a_huge_integer_scale_falls_back_to_the_image_plane(tmp_path):
    from gentlegrasp._viewer.sources import open_folder

    d, src, out = _detect_a_box(tmp_path)
    doc = json.loads((out / "candidates.json").read_text())
    doc["depth_read"]["depth_scale"] = 10**400  # float() of it: OverflowError
    (out / "candidates.json").write_text(json.dumps(doc))
    sc = open_folder(out).scene("detect")  # used to raise OverflowError
    assert "cannot be read again" in sc.note and "depth_scale" in sc.note, sc.note
    assert "image plane" in sc.note, sc.note


def test_an_input_edited_to_the_same_size_since_detect_is_not_drawn(tmp_path):
    """Review 16 D7: only the shape was checked, so an input changed since detect was drawn
    silently with the old candidates."""
    import os

    from gentlegrasp._viewer.sources import open_folder

    d, src, out = _detect_a_box(tmp_path)
    assert open_folder(out).scene("detect").note.startswith(f"depth from {src}")
    st = src.stat()
    d[30:60, 40:80] = 500  # the same size, another depth
    cv2.imwrite(str(src), d)
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    sc = open_folder(out).scene("detect")
    assert "changed since detect" in sc.note and "image plane" in sc.note, sc.note
