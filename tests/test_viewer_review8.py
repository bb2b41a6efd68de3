"""Review 8 of the viewer: a detect output's picture and stiffness map (defect 2), framing left
of the GUI panel (5), a bare TCP connect (6), Ctrl-C while serving (7) and the messages for a
half-written or missing folder (8)."""

from __future__ import annotations

import json
import math
import select
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from _cli_helpers import checkout_env, reaped
from _viewer_helpers import (
    DETECT_H,
    DETECT_W,
    detect_doc,
    project_look_at,
    write_detect_input,
)
from test_viewer import CFG

from gentlegrasp._viewer.geometry import camera_views
from gentlegrasp._viewer.scene import modes_of
from gentlegrasp._viewer.sources import open_folder
from gentlegrasp._viewer.synthetic import write_synthetic_run
from gentlegrasp.cli import main
from gentlegrasp.errors import UserError
from gentlegrasp.viewer import load_result, point_cloud


def _detect_folder(tmp_path, *, scale=2):
    """A detect output the way `gentlegrasp detect` writes it: grasps.png ``scale`` times the
    depth's size (each pixel a scale x scale block), stiffness.npy at the depth's size."""
    import cv2

    H, W = DETECT_H, DETECT_W
    src, out = write_detect_input(tmp_path)
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)  # RGB
    big = np.repeat(np.repeat(small, scale, axis=0), scale, axis=1)
    cv2.imwrite(str(out / "grasps.png"), cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    S = np.zeros((H, W), np.float32)
    S[8:16, 10:20] = 0.75
    np.save(out / "stiffness.npy", S)
    doc = detect_doc(src, "stiffness_fge")
    doc.update(stiffness_npy=str(out / "stiffness.npy"), stiffness_source="pix2stiffness")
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


def test_missing_folder_and_evaluation_without_scenes_say_so(tmp_path):
    with pytest.raises(UserError, match=r"nonexist: does not exist; expected the --out folder"):
        open_folder(tmp_path / "nonexist")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(UserError, match=r"afile: not a folder"):
        open_folder(tmp_path / "afile")
    ev = tmp_path / "ev"
    ev.mkdir()
    (ev / "manifest.json").write_text(json.dumps({"format": "gentlegrasp.evaluate/1"}))
    with pytest.raises(UserError, match=r"ev: scenes/ is missing; an `evaluate grasps` output"):
        open_folder(ev)
    (ev / "manifest.json").write_text(json.dumps({"format": "other.tool/1"}))
    with pytest.raises(UserError, match="no result.json found"):  # not an evaluation's
        open_folder(ev)


def _url_of(p: subprocess.Popen, timeout: float = 60.0) -> str:
    """The URL a ``gentlegrasp view`` process prints, once it serves."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))
        line = p.stdout.readline() if ready else ""
        if line.startswith("gentlegrasp viewer: ") or not line:
            break
    assert line.startswith("gentlegrasp viewer: http://127.0.0.1:"), (line, p.poll())
    return line.split()[2]


def test_bare_tcp_connects_are_quiet_and_ctrl_c_says_interrupted(tmp_path):
    """A port check (connect, close) printed websockets' "opening handshake failed" and three
    chained tracebacks; Ctrl-C while serving printed "(viser) Server stopped" and ended with
    status 0, where every other command prints ``interrupted`` and ends with 130 (README)."""
    folder = write_synthetic_run(tmp_path / "run", width=32, height=24, n=2)
    p = subprocess.Popen(
        [sys.executable, "-m", "gentlegrasp", "view", str(folder), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=checkout_env(),
    )
    with reaped(p):
        port = int(_url_of(p).rsplit(":", 1)[1])
        for _ in range(3):
            socket.create_connection(("127.0.0.1", port), timeout=10).close()
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"not http\r\n\r\n")
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30).read()
        assert b"<html" in page.lower()  # still serving
        time.sleep(0.5)  # the server's log of those connections, if any, is written by now
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    assert "Traceback" not in err and "handshake" not in err, err
    assert err.strip().splitlines()[-1] == "interrupted", err
    assert p.returncode == 130, (p.returncode, err)
    assert "Server stopped" not in out, out


def test_run_view_ctrl_c_while_serving_is_interrupted(tmp_path, registry, monkeypatch, capsys):
    """`run --view` serves the result until Ctrl-C: then ``interrupted``, status 130, and the
    written OUT stays."""
    import gentlegrasp.plugins as plugins_mod
    import gentlegrasp.viewer as viewer_mod

    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    stopped = []

    def ctrl_c() -> None:
        stopped.append(True)
        raise KeyboardInterrupt

    monkeypatch.setattr(viewer_mod, "_pause", ctrl_c)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CFG)
    with pytest.raises(SystemExit) as exc:
        main(["run", str(cfg), "--out", str(tmp_path / "out"), "--view", "--view-port", "0"])
    captured = capsys.readouterr()
    assert exc.value.code == 130 and stopped == [True]
    assert captured.err.strip().splitlines()[-1] == "interrupted"
    assert "Server stopped" not in captured.out
    assert (tmp_path / "out" / "result.json").is_file()


@pytest.mark.parametrize("panel", [0.0, 350 / 1000, 350 / 1200])
def test_framed_views_leave_the_panel_free(tmp_path, panel):
    """The framed views frame the bounds box in the canvas part left of the GUI panel (image x
    in [-1, 1 - 2 panel], projected with an independent look-at camera), tightly (a corner
    touches an edge of that part), the box centre in its middle; the sensor view is the
    capturing camera's whatever the panel. The old views centred the box on the whole canvas:
    13.5 % of the scene was under the panel at 1200 x 800 (24 % at 1000 x 700)."""
    folder = write_synthetic_run(tmp_path / "run", width=64, height=48, n=2)
    data = load_result(folder)
    pts, _ = point_cloud(data.arrays)
    T = data.arrays["T_world_cam"]
    fov, aspect = math.radians(50), 1.45
    views = camera_views(pts, T, fov=fov, aspect=aspect, margin=1.0, panel=panel)
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])  # fmt: skip
    for name in ("initial", "top", "side"):
        xy, zc = project_look_at(views[name], fov, aspect, corners)
        assert (zc > 0).all()
        slack = (xy[:, 0].min() + 1, 1 - 2 * panel - xy[:, 0].max(), 1 - np.abs(xy[:, 1]).max())
        assert min(slack) == pytest.approx(0, abs=1e-9), (name, slack)  # inside, and tight
        c_xy, _ = project_look_at(views[name], fov, aspect, ((lo + hi) / 2)[None])
        assert c_xy[0, 0] == pytest.approx(-panel, abs=1e-9) and abs(c_xy[0, 1]) < 1e-9
    np.testing.assert_allclose(views["sensor"].position, T[:3, 3])
