"""The web viewer: loads a run's output, builds the viser scene, serves it on loopback."""

from __future__ import annotations

import urllib.request

import numpy as np
import pytest

import gentlegrasp.plugins as plugins_mod
from gentlegrasp.cli import main
from gentlegrasp.errors import UserError
from gentlegrasp.viewer import build_scene, load_result, point_cloud, serve

CFG = """
backend: {type: fake}
sensor: {type: fake_cam, width: 64, height: 48}
estimator: {type: ground_truth}
scorer: {type: highest}
"""


@pytest.fixture
def run_dir(tmp_path, registry, monkeypatch):
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CFG)
    out = tmp_path / "out"
    main(["run", str(cfg), "--out", str(out)])
    return out


def test_point_cloud_is_the_backprojected_depth(run_dir):
    data = load_result(run_dir)
    pts, cols = point_cloud(data.arrays)
    d = data.arrays["depth"]
    assert pts.shape == (np.isfinite(d).sum(), 3) and cols.dtype == np.uint8
    # the fake camera looks straight down from 0.5 m: world z = 0.5 - depth
    assert np.allclose(np.sort(pts[:, 2]), np.sort(0.5 - d[np.isfinite(d)]), atol=1e-5)
    _, c2 = point_cloud(data.arrays, color_by="stiffness_gt")
    assert c2.shape == cols.shape
    with pytest.raises(UserError, match="expected 'rgb', 'stiffness' or 'stiffness_gt'"):
        point_cloud(data.arrays, color_by="heat")


def test_serves_on_loopback_with_candidates(run_dir):
    # port 0: the OS picks a free port at bind time (no probe-then-bind race between tests)
    server = serve(run_dir, port=0, block=False)
    try:
        port = server.get_port()
        html = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read()
        assert b"<html" in html.lower() or b"<!doctype" in html.lower()
        handles = build_scene(server, load_result(run_dir))
        assert len(handles["grasps"]) == 1 and handles["colour"].value == "rgb"
        assert "score" in handles["info"].content
    finally:
        server.stop()


def test_bad_folder_errors(tmp_path):
    with pytest.raises(UserError, match="result.json: not found"):
        load_result(tmp_path)
    (tmp_path / "result.json").write_text('{"format": "gentlegrasp.result/1"}')
    (tmp_path / "frame.npz").write_bytes(b"garbage")
    with pytest.raises(UserError, match="frame.npz: unreadable"):
        load_result(tmp_path)
