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


def test_a_relative_depth_file_is_looked_up_in_the_output_folder_only(tmp_path, monkeypatch):
    """Review 16 D7: a relative ``depth_file`` was tried against the viewer's current folder
    first, so an unrelated file of the same name there was drawn. Now only the output folder
    is looked in: a decoy in the current folder is not read, a copy in the output folder is."""
    import shutil

    from gentlegrasp._viewer.sources import open_folder

    d, src, out = _detect_a_box(tmp_path)
    doc = json.loads((out / "candidates.json").read_text())
    doc["depth_file"] = "box.png"  # as older detect outputs recorded a relative --depth
    del doc["depth_stat"]  # (nor did they record its size / mtime)
    (out / "candidates.json").write_text(json.dumps(doc))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    decoy = np.full_like(d, 700)
    decoy[10:20, 10:20] = 650
    cv2.imwrite(str(elsewhere / "box.png"), decoy)  # of the recorded size: it would be drawn
    monkeypatch.chdir(elsewhere)
    sc = open_folder(out).scene("detect")
    assert "was not found in" in sc.note and "image plane" in sc.note, sc.note
    assert not np.isclose(sc.arrays["depth"], 0.7).any()  # the decoy's table: not read
    monkeypatch.chdir(tmp_path)  # where detect ran: not looked in either
    assert "was not found in" in open_folder(out).scene("detect").note
    shutil.copy(src, out / "box.png")  # a copy in the output folder is read
    sc = open_folder(out).scene("detect")
    assert sc.note.startswith(f"depth from {out / 'box.png'}"), sc.note
    np.testing.assert_allclose(sc.arrays["depth"], d / 1000.0, rtol=1e-6)
    assert sc.outside == ()


def test_detect_records_its_inputs_absolute_and_view_finds_them_from_anywhere(
    tmp_path, monkeypatch
):
    """``detect --depth box.png`` (relative) records the absolute path, so ``view`` of its
    output from another folder still draws the depth; the file is outside the output folder
    (detect refuses inputs inside it): named in the panel, and on stderr when ``view`` serves
    beyond this machine."""
    from gentlegrasp._viewer.sources import open_folder
    from gentlegrasp.viewer import serve
    from gentlegrasp_fge._detect import detect_command

    d = np.full((96, 128), 600, np.uint16)
    d[30:60, 40:80] = 550
    work = tmp_path / "work"
    work.mkdir()
    cv2.imwrite(str(work / "box.png"), d)
    monkeypatch.chdir(work)
    r = CliRunner().invoke(detect_command, ["--depth", "box.png", "--px-per-m", "300",
                                            "--out", "det"])  # fmt: skip
    assert r.exit_code == 0, r.output
    doc = json.loads((work / "det" / "candidates.json").read_text())
    assert doc["depth_file"] == str(work / "box.png")
    monkeypatch.chdir(tmp_path)
    sc = open_folder(work / "det").scene("detect")
    assert sc.note.startswith(f"depth from {work / 'box.png'}"), sc.note
    assert sc.outside == (str(work / "box.png"),)
    np.testing.assert_allclose(sc.arrays["depth"], d / 1000.0, rtol=1e-6)
    import contextlib
    import io

    for host, warned in (("127.0.0.1", False), ("0.0.0.0", True)):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            server = serve(work / "det", host=host, port=0, block=False)
        server.stop()
        line = f"{work / 'box.png'}, outside {work / 'det'} (the input that its candidates.json"
        assert (line in err.getvalue()) == warned, err.getvalue()


def test_detect_records_the_files_it_read_through_a_link_and_dotdot(tmp_path, monkeypatch):
    """Review 18 D2: ``--depth lnk/../x.png`` with ``lnk`` a link to another folder reads
    ``TARGET/../x.png`` (the kernel follows the link before ``..``), but detect recorded
    ``os.path.abspath``'s ``CWD/x.png``, another (here missing) file, so ``view`` showed the
    flat plane. The depth, rgb and stiffness inputs are recorded as the files read."""
    from gentlegrasp._viewer.sources import open_folder
    from gentlegrasp_fge._detect import detect_command

    d = np.full((96, 128), 600, np.uint16)
    d[30:60, 40:80] = 550
    work, other = tmp_path / "proj" / "work", tmp_path / "elsewhere"
    work.mkdir(parents=True)
    (other / "sub").mkdir(parents=True)
    (work / "lnk").symlink_to("../../elsewhere/sub")
    cv2.imwrite(str(other / "x.png"), d)
    cv2.imwrite(str(other / "c.png"), np.full((96, 128, 3), 90, np.uint8))
    cv2.imwrite(str(other / "s.png"), np.full((96, 128), 128, np.uint8))
    monkeypatch.chdir(work)
    args = ["--depth", "lnk/../x.png", "--rgb", "lnk/../c.png", "--px-per-m", "300"]
    args += ["--scorer", "stiffness_fge", "--stiffness", "lnk/../s.png", "--out", "../det"]
    r = CliRunner().invoke(detect_command, args)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "proj" / "det" / "candidates.json").read_text())
    assert doc["depth_file"] == str(other / "x.png"), doc["depth_file"]
    assert doc["rgb_file"] == str(other / "c.png"), doc["rgb_file"]
    assert doc["stiffness_file"] == str(other / "s.png"), doc["stiffness_file"]
    monkeypatch.chdir(tmp_path)
    sc = open_folder(tmp_path / "proj" / "det").scene("detect")
    assert sc.note.startswith(f"depth from {other / 'x.png'}"), sc.note
    np.testing.assert_allclose(sc.arrays["depth"], d / 1000.0, rtol=1e-6)


def _relative_old_output(tmp_path, recorded):
    """A detect output whose ``depth_file`` is ``recorded`` and without ``depth_stat``, as
    older outputs were, and a different depth of the same size (it would be drawn) at
    ``tmp_path / 'decoy.png'``."""
    d, src, out = _detect_a_box(tmp_path)
    doc = json.loads((out / "candidates.json").read_text())
    doc["depth_file"] = recorded
    del doc["depth_stat"]
    (out / "candidates.json").write_text(json.dumps(doc))
    decoy = np.full_like(d, 700)
    decoy[10:20, 10:20] = 650
    cv2.imwrite(str(tmp_path / "decoy.png"), decoy)
    return d, src, out


def test_a_relative_depth_file_leading_out_of_the_output_folder_is_not_read(tmp_path):
    """Review 18 D3: a relative ``depth_file`` was read as ``OUT / path`` wherever that
    resolved: ``../x.png`` (older outputs recorded paths relative to detect's folder) met
    another folder's file, and so did a link in OUT leading out of it. Neither is read: the
    panel names the file it resolves to and shows the image plane."""
    from gentlegrasp._viewer.sources import open_folder

    d, src, out = _relative_old_output(tmp_path, "../decoy.png")
    sc = open_folder(out).scene("detect")
    assert sc.note.startswith(
        f"the depth input ../decoy.png resolves to {tmp_path / 'decoy.png'}, outside {out}: "
        "not read"
    ), sc.note
    assert "image plane" in sc.note and sc.outside == (), sc.note
    assert not np.isclose(sc.arrays["depth"], 0.7).any()  # the decoy's table: not read
    # a link inside OUT leading out of it: not read either, by its path or by its name
    (out / "box.png").symlink_to(tmp_path / "decoy.png")
    for recorded in ("box.png", "data/box.png"):
        doc = json.loads((out / "candidates.json").read_text())
        doc["depth_file"] = recorded
        (out / "candidates.json").write_text(json.dumps(doc))
        sc = open_folder(out).scene("detect")
        assert f"resolves to {tmp_path / 'decoy.png'}, outside {out}: not read" in sc.note
        assert not np.isclose(sc.arrays["depth"], 0.7).any() and sc.outside == ()
    # a relative path resolving inside OUT is read, and named resolved
    (out / "box.png").unlink()
    (out / "sub").mkdir()
    cv2.imwrite(str(out / "box.png"), d)
    doc["depth_file"] = "sub/../box.png"
    (out / "candidates.json").write_text(json.dumps(doc))
    sc = open_folder(out).scene("detect")
    assert sc.note.split("  \n")[0] == f"depth from {out / 'box.png'}", sc.note
    np.testing.assert_allclose(sc.arrays["depth"], d / 1000.0, rtol=1e-6)


def test_outside_and_the_host_warning_name_the_file_links_resolved(tmp_path):
    """Review 18 D3: ``Scene.outside`` and ``view --host``'s warning showed the recorded path
    unresolved; they name the file that is read."""
    import contextlib
    import io

    from gentlegrasp._viewer.sources import open_folder
    from gentlegrasp.viewer import serve

    d, src, out = _detect_a_box(tmp_path)
    (tmp_path / "lnk").symlink_to(tmp_path)
    doc = json.loads((out / "candidates.json").read_text())
    doc["depth_file"] = str(tmp_path / "lnk" / "box.png")
    (out / "candidates.json").write_text(json.dumps(doc))
    sc = open_folder(out).scene("detect")
    assert sc.note.startswith(f"depth from {src}"), sc.note
    assert sc.outside == (str(src),)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        serve(out, host="0.0.0.0", port=0, block=False).stop()
    assert f"--host 0.0.0.0: {src}, outside {out} (the input" in err.getvalue(), err.getvalue()
