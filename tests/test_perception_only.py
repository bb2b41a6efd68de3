"""Perception-only pipelines (issue 15 item 2): no simulator backend, the ``files`` sensor,
``gentlegrasp validate`` naming what such a config cannot have, ``gentlegrasp run`` writing
result.json / frame.npz / pictures / depth_mm.png per frame, and ``view`` loading them."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from _cli_helpers import run_main

from gentlegrasp.viewer import load_result

DATA = Path(__file__).resolve().parent / "data" / "real"


def _cfg(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


SENSOR = "sensor: {{type: files, depth: '{d}/depth_00*', intrinsics: '{d}/intrinsics.json'}}\n"


def call(args, capsys) -> tuple[int, str, str]:
    return run_main(args, capsys)


@pytest.mark.parametrize(
    "body, names",
    [
        ("scorer: {type: fge}\n", ["execute.enabled", "execute: {enabled: false}"]),
        (
            "sensor_sr305: true\nscorer: {type: fge}\nexecute: {enabled: false}\n",
            ["sensor.type", "'sr305' needs a simulator backend", "files"],
        ),
        (
            "estimator: {type: ground_truth}\nscorer: {type: stiffness_fge}\n"
            "execute: {enabled: false}\n",
            ["estimator.type", "'ground_truth' needs a simulator backend"],
        ),
        (
            "scorer: {type: fge, contact_source: segmentation}\nexecute: {enabled: false}\n",
            ["scorer.contact_source", "'segmentation' needs the simulator"],
        ),
    ],
    ids=["execute", "sr305", "ground_truth", "segmentation"],
)
def test_validate_names_what_needs_a_simulator(tmp_path, capsys, body, names):
    sensor = SENSOR.format(d=DATA)
    if body.startswith("sensor_sr305"):
        sensor, body = "sensor: {type: sr305}\n", body.split("\n", 1)[1]
    cfg = _cfg(tmp_path, "backend: {type: none}\n" + sensor + body)
    code, out, err = call(["validate", cfg], capsys)
    assert code == 2, out + err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in names:
        assert n in lines[0], lines[0]


def test_backend_none_takes_no_options_and_may_be_left_out(tmp_path, capsys):
    cfg = _cfg(
        tmp_path,
        "backend: {type: none, gui: true}\n" + SENSOR.format(d=DATA) + "scorer: {type: fge}\n"
        "execute: {enabled: false}\n",
    )
    code, _, err = call(["validate", cfg], capsys)
    assert code == 2 and "backend" in err and "takes no options" in err, err
    cfg = _cfg(tmp_path, SENSOR.format(d=DATA) + "scorer: {type: fge}\nexecute: {enabled: false}\n")
    code, out, err = call(["validate", cfg], capsys)
    assert code == 0, err
    assert "perception only" in out and "sensor=files" in out


def test_run_writes_each_frame_and_view_loads_it(tmp_path, capsys):
    cfg = _cfg(
        tmp_path,
        "backend: {type: none}\n"
        + SENSOR.format(d=DATA)
        + "estimator: {type: constant, value: 0.7}\nscorer: {type: stiffness_fge}\n"
        "execute: {enabled: false}\n",
    )
    out = tmp_path / "out"
    code, stdout, err = call(["run", cfg, "--out", out], capsys)
    assert code == 0, stdout + err
    assert sorted(p.name for p in out.iterdir()) == ["frame_000", "frame_001"]
    for i, src in enumerate(["depth_000.png", "depth_001.npz"]):
        f = out / f"frame_{i:03d}"
        res = json.loads((f / "result.json").read_text())
        assert res["frame_meta"]["depth_file"].endswith(src)
        assert res["scene"] is None and res["outcome"] is None and res["chosen"] is not None
        assert res["depth_mm"] == "depth_mm.png" and (f / "grasps.png").is_file()
        data = load_result(f)  # what `gentlegrasp view` opens
        assert np.allclose(data.arrays["stiffness"], 0.7)
        # depth_mm.png is the captured depth in mm, 0 = missing (independent decode)
        mm = cv2.imread(str(f / "depth_mm.png"), cv2.IMREAD_UNCHANGED)
        d = data.arrays["depth"]
        assert mm.dtype == np.uint16 and mm.shape == d.shape
        assert np.array_equal(mm == 0, ~np.isfinite(d))
        np.testing.assert_allclose(mm[mm > 0] / 1000.0, d[np.isfinite(d)], atol=5.1e-4)
    # the first frame was a 16-bit PNG in mm: depth_mm.png gives it back bit for bit
    assert np.array_equal(
        cv2.imread(str(out / "frame_000" / "depth_mm.png"), cv2.IMREAD_UNCHANGED),
        cv2.imread(str(DATA / "depth_000.png"), cv2.IMREAD_UNCHANGED),
    )
    assert "view it: gentlegrasp view" in stdout


def test_one_file_writes_the_usual_layout_and_feeds_detect(tmp_path, capsys, monkeypatch):
    from gentlegrasp.cli import cli
    from gentlegrasp_fge._detect import detect_command

    # other tests may have loaded the root CLI against a registry without the fge plugin
    monkeypatch.setitem(cli.commands, "detect", detect_command)
    shutil.copy(DATA / "depth_000.png", tmp_path / "one.png")
    cfg = _cfg(
        tmp_path,
        f"sensor: {{type: files, depth: '{tmp_path}/one.png', intrinsics: "
        f"'{DATA}/intrinsics.json'}}\nscorer: {{type: fge}}\nexecute: {{enabled: false}}\n",
    )
    out = tmp_path / "out"
    code, stdout, err = call(["run", cfg, "--out", out], capsys)
    assert code == 0, stdout + err
    assert (out / "result.json").is_file() and (out / "frame.npz").is_file()
    res = json.loads((out / "result.json").read_text())
    # run's depth_mm.png and intrinsics.json go straight into detect (the line docs/fge.md
    # gives) and give the same best grasp
    assert res["intrinsics_json"] == "intrinsics.json"
    K = json.loads((out / "intrinsics.json").read_text())
    assert json.loads((DATA / "intrinsics.json").read_text()) == K
    # the documented line, exactly (docs/fge.md: RUN and DET are the folders)
    doc = (DATA.parents[2] / "docs" / "fge.md").read_text()
    line = re.search(r"`gentlegrasp (detect --depth RUN/depth_mm\.png [^`]*)`", doc).group(1)
    argv = [str(out) + a[3:] if a.startswith("RUN/") else a for a in line.split()]
    argv = [str(tmp_path / "det") if a == "DET" else a for a in argv]
    code, stdout, err = call(argv, capsys)
    assert code == 0, err
    det = json.loads((tmp_path / "det" / "candidates.json").read_text())
    best, chosen = det["candidates"][0], res["chosen"]
    assert (best["row"], best["col"]) == (chosen["row"], chosen["col"])
    assert best["angle_deg"] == pytest.approx(chosen["angle_deg"])


def test_documented_example_config_runs_from_the_repo_root(tmp_path, capsys, monkeypatch):
    repo = DATA.parents[2]
    monkeypatch.chdir(repo)
    code, out, err = call(["validate", "docs/examples/real_images.yaml"], capsys)
    assert code == 0 and "sensor=files" in out, out + err
    code, out, err = call(
        ["run", "docs/examples/real_images.yaml", "--out", tmp_path / "r"], capsys
    )
    assert code == 0, out + err
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["frame_000", "frame_001"]
