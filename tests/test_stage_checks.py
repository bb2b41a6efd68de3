"""A plugin's failure or bad return value is the same one-line error, naming the stage and the
plugin, in `run`, `evaluate grasps`, `detect` and `demo` (one core helper,
`gentlegrasp.pipeline.StageCalls`): an exception raised in the plugin exits with 2 when it
points at the input (ValueError, OSError, a user error) and 1 otherwise; a bad return value
(wrong type, a map of the wrong shape or with NaN, a candidate centred outside the image or
with a field set past the constructor's checks (a NaN score or depth) and, where it is
executed, one without `pose_world` or with a `pose_world` that is not the grasp of its
row/col/angle/depth) exits with 1 everywhere; a tuple of candidates is accepted everywhere."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from _cli_helpers import REPO, checkout_env, run_main, run_with_detect
from conftest import FakeBackend, FakeSensor, FakeSensorConfig

from gentlegrasp import Frame, RenderOutput, hookimpl
from gentlegrasp import plugins as plugins_mod
from gentlegrasp.pipeline import StageError
from gentlegrasp.plugins import PluginRecord

PLUGIN_SOURCE = """\
import os

import numpy as np
from typing import Literal

from gentlegrasp import GraspCandidate, StiffnessMap, UserError, grasp_pose_cam, hookimpl
from gentlegrasp.config import StrictModel


class EstOpts(StrictModel):
    bad: Literal["none", "raise", "valueerror", "type", "shape", "nan", "exit0"] = "none"


class BadEstimator:
    def __init__(self, o):
        self.bad = os.environ.get("GG_BAD_EST", o.bad)  # detect builds it with its defaults

    def estimate(self, frame):
        v = np.full(frame.shape, 0.5, np.float32)
        if self.bad == "raise":
            raise RuntimeError("boom in estimate")
        if self.bad == "exit0":
            raise SystemExit(0)  # sys.exit(0)
        if self.bad == "valueerror":
            raise ValueError("cannot read this frame")
        if self.bad == "type":
            return v
        if self.bad == "shape":
            return StiffnessMap(v[::2, ::2].copy(), source="bad")
        if self.bad == "nan":
            v[0, 0] = np.nan
        return StiffnessMap(v, source="bad")


class ScOpts(StrictModel):
    bad: Literal[
        "none", "raise", "valueerror", "tuple", "dict", "nopose", "outside", "nanrow", "empty",
        "liar", "tilted", "deeper", "nanscore", "nandepth", "subpixel", "twofaced", "wide",
        "infoset", "infonan", "infonparray", "infonp", "exit0", "kbd", "badcam",
    ] = "none"


class TwoFaced(np.ndarray):  # shows `shown` to indexing, holds another pose in its buffer
    def __getitem__(self, k):
        return np.asarray(self.shown)[k]


class BadScorer:
    # the nearest pixel; misbehaves as `bad` after GG_BAD_AFTER good calls (default 0)

    def __init__(self, o):
        self.bad, self.calls = o.bad, 0

    def score(self, frame, stiffness, gripper):
        self.calls += 1
        bad = self.bad if self.calls > int(os.environ.get("GG_BAD_AFTER", "0")) else "none"
        if bad == "raise":
            raise RuntimeError("boom in score")
        if bad == "exit0":
            raise SystemExit(0)  # sys.exit(0)
        if bad == "kbd":
            raise KeyboardInterrupt
        if bad == "valueerror":
            raise ValueError("cannot score this frame")
        if bad == "empty":
            return []
        d = np.nan_to_num(frame.depth, nan=np.inf)
        r, c = np.unravel_index(np.argmin(d), d.shape)
        z = float(d[r, c]) + 0.01
        T = grasp_pose_cam(float(c), float(r), 0.0, z, frame)
        row, col = (10_000, -5) if bad == "outside" else (int(r), int(c))
        row = float("nan") if bad == "nanrow" else row
        pose = frame.T_world_cam @ T
        if bad == "liar":  # claims the pixel 8 columns away, executes the nearest pixel
            col = int(c) + 8 if c + 8 < frame.shape[1] else int(c) - 8
        if bad == "deeper":  # the claimed depth 5 mm above the executed fingertips
            z -= 0.005
        if bad == "tilted":  # approach tilted by 3 degrees about the closing axis
            a = np.radians(3.0)
            R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
            pose[:3, :3] = pose[:3, :3] @ R
        if bad == "subpixel":  # posed at a sub-pixel centre, closing axis turned by pi: fine
            pose = frame.T_world_cam @ grasp_pose_cam(c + 0.4, r - 0.4, np.pi, z, frame)
        if bad == "twofaced":  # indexing shows the nearest pixel's pose, the buffer (what
            # np.asarray hands a backend) holds the pose 8 columns away
            other = int(c) + 8 if c + 8 < frame.shape[1] else int(c) - 8
            shown = pose
            pose = (frame.T_world_cam @ grasp_pose_cam(other, r, 0.0, z, frame)).view(TwoFaced)
            pose.shown = shown
        cam = T  # pose_cam: the claimed grasp, only pose_world lies (but for badcam)
        if bad in ("liar", "deeper"):
            cam = grasp_pose_cam(float(col), float(row), 0.0, z, frame)
        if bad == "badcam":  # review 29: pose_cam 100 mm off, pose_world right
            cam = T.copy()
            cam[0, 3] += 0.1
        g = GraspCandidate(
            row, col, 0.0, 0.6 if bad == "wide" else 0.05, z, 1.0, pose_cam=cam,
            pose_world=None if bad == "nopose" else pose,
        )
        if bad in ("nanscore", "nandepth"):  # past the constructor's checks
            object.__setattr__(g, bad[3:], float("nan"))
        if bad == "infoset":  # review 17: no JSON for a set (a traceback while writing)
            g.info["s"] = {1, 2}
        if bad == "infonan":  # review 17: written as a bare NaN, which is not JSON
            g.info["x"] = float("nan")
        if bad == "infonparray":
            g.info["deep"] = {"a": [1.0, np.array([0.5, np.inf], np.float32)]}
        if bad == "infonp":  # NumPy arrays and scalars are converted: fine
            g.info.update(arr=np.arange(3), f=np.float32(1.5), ok=[None, True, "x", 2.5])
        if bad == "dict":
            return [g.to_dict()]
        return (g,) if bad == "tuple" else [g]


def boom(options):
    raise RuntimeError("factory exploded")


def reject(options):
    raise UserError("bad_reject needs a GPU")


def leave(options):
    raise SystemExit(0)  # sys.exit(0) in a factory


@hookimpl
def register_stiffness_estimators(register):
    register("bad_est", BadEstimator, config=EstOpts)


@hookimpl
def register_grasp_scorers(register):
    register("bad_sc", BadScorer, config=ScOpts)
    register("bad_boom", boom, config=ScOpts)
    register("bad_reject", reject, config=ScOpts)
    register("bad_exit", leave, config=ScOpts)
"""

WHO_EST = "estimator 'bad_est' (plugin bad (gg-bad 1.2.3))"
WHO_SC = "scorer 'bad_sc' (plugin bad (gg-bad 1.2.3))"
HINT = "(a bug in the plugin? GENTLEGRASP_TRACEBACK=1 shows where)"

#: (stage, misbehaviour) -> (exit status, what the one line says after the stage's name)
CASES = {
    ("est", "raise"): (1, "failed in estimator.estimate(): RuntimeError: boom in estimate " + HINT),
    ("est", "valueerror"): (
        2,
        "failed in estimator.estimate(): ValueError: cannot read this frame",
    ),
    ("est", "type"): (1, ": estimate() returned ndarray, expected StiffnessMap"),
    ("est", "shape"): (1, ": estimate() returned a ("),
    ("est", "nan"): (1, "ValueError: StiffnessMap.values: contains NaN or inf " + HINT),
    ("sc", "raise"): (1, "failed in scorer.score(): RuntimeError: boom in score " + HINT),
    # review 29: a plugin's sys.exit(0) ended every command silently with exit status 0
    ("est", "exit0"): (1, "failed in estimator.estimate(): SystemExit: 0 " + HINT),
    ("sc", "exit0"): (1, "failed in scorer.score(): SystemExit: 0 " + HINT),
    ("sc", "valueerror"): (2, "failed in scorer.score(): ValueError: cannot score this frame"),
    ("sc", "dict"): (1, ": score() returned dict, expected GraspCandidate"),
    ("sc", "nopose"): (1, ": score() returned candidate 0 without pose_world"),
    ("sc", "outside"): (1, ": score() returned candidate 0 centred at pixel (row 10000, col -5)"),
    ("sc", "nanrow"): (1, ": score() returned candidate 0 centred at pixel (row nan,"),
    ("sc", "nanscore"): (
        1,
        ": score() returned candidate 0 with an invalid field: GraspCandidate.score: expected a "
        "finite number, got nan",
    ),
    ("sc", "nandepth"): (
        1,
        ": score() returned candidate 0 with an invalid field: GraspCandidate.depth: expected a "
        "positive finite number, got nan",
    ),
    ("sc", "liar"): (1, ": score() returned candidate 0 whose pose_world (origin ["),
    ("sc", "deeper"): (1, ": score() returned candidate 0 whose pose_world (origin ["),
    ("sc", "tilted"): (1, "approach 3.00 deg, closing axis 0.00 deg off; allowed "),
    # review 29: pose_cam (what detect writes and the viewer draws) was never checked
    ("sc", "badcam"): (
        1,
        ": score() returned candidate 0 whose pose_cam (origin [",
    ),
    # review 9: an ndarray subclass whose indexing shows another pose than its buffer holds
    ("sc", "twofaced"): (1, ": score() returned candidate 0 whose pose_world (origin ["),
    # review 17: info must be strict JSON (result.json, candidates.json; no set, no NaN)
    ("sc", "infoset"): (
        1,
        ": score() returned candidate 0 with an invalid field: GraspCandidate.info['s']: a set "
        "is not JSON (expected dicts, lists, strings, finite numbers, booleans or None",
    ),
    ("sc", "infonan"): (
        1,
        ": score() returned candidate 0 with an invalid field: GraspCandidate.info['x']: nan is "
        "not a finite number (JSON has no NaN or inf; use None)",
    ),
    ("sc", "infonparray"): (
        1,
        "GraspCandidate.info['deep']['a'][1][1]: inf is not a finite number",
    ),
    # review 9: an opening the gripper cannot open to (a backend would clip it)
    ("sc", "wide"): (
        1,
        ": score() returned candidate 0 with opening 600.0 mm, wider than the gripper's "
        "max_opening 140.0 mm",
    ),
}
#: the pose_world checks: only where a grasp is executed
POSE_CASES = (
    ("sc", "nopose"),
    ("sc", "liar"),
    ("sc", "deeper"),
    ("sc", "tilted"),
    ("sc", "twofaced"),
)
IDS = [f"{s}-{b}" for s, b in CASES]


@pytest.fixture
def bad_plugin(tmp_path_factory):
    """The misbehaving plugin's module (also installed as distribution gg-bad by the
    subprocess test)."""
    path = tmp_path_factory.mktemp("plugin") / "gg_bad_plugin.py"
    path.write_text(PLUGIN_SOURCE)
    spec = importlib.util.spec_from_file_location("gg_bad_plugin", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def world(registry, bad_plugin, monkeypatch):
    """The fake world (conftest) plus the misbehaving plugin, as the process-wide registry."""
    rec = PluginRecord(name="bad", distribution="gg-bad", version="1.2.3", module="gg_bad_plugin")
    registry.register_plugin(bad_plugin, record=rec)
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    monkeypatch.delenv("GG_BAD_AFTER", raising=False)
    return registry


def _one_line(code: int, out: str, err: str, want_code: int, *parts: str) -> str:
    assert code == want_code, f"exit {code}\nstdout: {out}\nstderr: {err}"
    assert "Traceback" not in out + err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for p in parts:
        assert p in lines[0], lines[0]
    return lines[0]


def _stages_yaml(stage: str, bad: str) -> tuple[str, str]:
    est = f"{{type: bad_est, bad: {bad}}}" if stage == "est" else "{type: bad_est}"
    sc = f"{{type: bad_sc, bad: {bad}}}" if stage == "sc" else "{type: bad_sc}"
    return est, sc


def _fake_config(path: Path, stages: str) -> Path:
    """A `run` / `demo` config of the fake world with ``stages`` (estimator, scorer...)."""
    path.write_text(
        "backend: {type: fake}\nsensor: {type: fake_cam, width: 64, height: 48}\n"
        f"{stages}scene: {{mode: table, split: unknown, seed: 0}}\n"
    )
    return path


@pytest.mark.parametrize("case", list(CASES), ids=IDS)
def test_run(world, tmp_path, capsys, case):
    est, sc = _stages_yaml(*case)
    cfg = _fake_config(tmp_path / "cfg.yaml", f"estimator: {est}\nscorer: {sc}\n")
    code, want = CASES[case]
    who = WHO_EST if case[0] == "est" else WHO_SC
    res = run_main(["run", cfg, "--out", tmp_path / "out"], capsys)
    line = _one_line(*res, code, f"error: {who}", want)
    assert "backend" not in line  # a missing pose is the scorer's fault, not the backend's
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", list(CASES), ids=IDS)
def test_evaluate_grasps(world, tmp_path, capsys, case):
    est, sc = _stages_yaml(*case)
    (tmp_path / "e.yaml").write_text(est)
    (tmp_path / "s.yaml").write_text(sc)
    code, want = CASES[case]
    label = "--estimator e: " + WHO_EST if case[0] == "est" else "--scorer s: " + WHO_SC
    out = tmp_path / "ev"
    res = _evaluate_fake(tmp_path / "s.yaml", tmp_path / "e.yaml", out, capsys)
    _one_line(*res, code, f"error: {label}", want)
    assert not out.exists()  # a run that failed before its first scene leaves no trace


@pytest.mark.parametrize("case", list(CASES), ids=IDS)
def test_demo(world, tmp_path, capsys, case):
    est, sc = _stages_yaml(*case)
    # the misbehaving scorer is the compared one: its name carries the compare label
    stages = f"estimator: {est}\nscorer: {{type: bad_sc}}\ncompare:\n  other: {sc}\n"
    cfg = _fake_config(tmp_path / "demo.yaml", stages)
    code, want = CASES[case]
    who = WHO_EST if case[0] == "est" else "compare.other: " + WHO_SC
    res = run_main(
        ["demo", "--config", cfg, "--item", "snack_box", "--out", tmp_path / "out"], capsys
    )
    _one_line(*res, code, f"error: {who}", want)
    assert not (tmp_path / "out").exists()


DEPTH = ["--depth", REPO / "tests/data/real/depth_000.png"]
DEPTH += ["--intrinsics", REPO / "tests/data/real/intrinsics.json"]


#: detect executes nothing, so a candidate without pose_world, or with one that is not its
#: grasp, is fine there (tested below)
DETECT_CASES = [c for c in CASES if c not in POSE_CASES]


@pytest.mark.parametrize("case", DETECT_CASES, ids=[f"{s}-{b}" for s, b in DETECT_CASES])
def test_detect(world, tmp_path, monkeypatch, capsys, case):
    stage, bad = case
    (tmp_path / "sc.yaml").write_text(f"bad: {bad}\n" if stage == "sc" else "{}\n")
    code, want = CASES[case]
    args = ["detect", *DEPTH, "--scorer", "bad_sc", "--config", tmp_path / "sc.yaml"]
    if stage == "est":
        args += ["--estimator", "bad_est"]
        monkeypatch.setenv("GG_BAD_EST", bad)
    res = run_with_detect([*args, "--out", tmp_path / "out"], monkeypatch, capsys)
    _one_line(*res, code, f"error: {WHO_EST if stage == 'est' else WHO_SC}", want)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("bad", [b for _, b in POSE_CASES])
def test_pose_world_is_needed_only_where_a_grasp_is_executed(
    world, tmp_path, monkeypatch, capsys, bad
):
    """Review: perception-only `run` (nothing executed) and `detect` refused a scorer's
    candidates without pose_world, which only a backend's execute() needs; nor do they check
    that pose_world is the candidate's grasp."""
    stages = f"scorer: {{type: bad_sc, bad: {bad}}}\nexecute: {{enabled: false}}\n"
    cfg = _fake_config(tmp_path / "cfg.yaml", stages)
    assert run_main(["run", cfg, "--out", tmp_path / "r"], capsys)[0] == 0
    assert (tmp_path / "r" / "result.json").exists()
    res = _detect_bad_scorer(bad, tmp_path, monkeypatch, capsys)
    assert res[0] == 0, res
    assert (tmp_path / "d" / "candidates.json").exists()


def test_a_sub_pixel_pose_and_a_closing_axis_turned_by_pi_are_the_candidates_grasp(
    world, tmp_path, capsys
):
    """pose_world at (col + 0.4, row - 0.4) with the closing axis reversed: within the
    tolerance (whole-pixel row/col; a parallel gripper closes the same either way), accepted
    by an executing `run`, `evaluate grasps` and `demo`."""
    sc = "{type: bad_sc, bad: subpixel}"
    cfg = _fake_config(tmp_path / "cfg.yaml", f"scorer: {sc}\n")
    assert run_main(["run", cfg, "--out", tmp_path / "r"], capsys)[0] == 0
    assert json.loads((tmp_path / "r" / "result.json").read_text())["outcome"] is not None
    (tmp_path / "s.yaml").write_text(sc)
    res = _evaluate_fake(tmp_path / "s.yaml", "bad_est", tmp_path / "ev", capsys)
    assert res[0] == 0, res
    cfg = _fake_config(tmp_path / "demo.yaml", f"scorer: {sc}\ncompare:\n  other: {sc}\n")
    res = run_main(
        ["demo", "--config", cfg, "--item", "snack_box", "--out", tmp_path / "demo"], capsys
    )
    assert res[0] == 0, res


def test_the_pose_world_tolerances(fake_frame):
    """`StageCalls.check_pose_world` against poses moved by hand: 2 mm + 1 px across the
    optical axis, 2 mm along it, 1 degree for the approach and the closing axis."""
    import numpy as np

    from gentlegrasp import GraspCandidate, grasp_pose_cam
    from gentlegrasp.pipeline import StageCalls

    f = fake_frame
    row, col, z = 20, 30, 0.5
    px = z / min(f.intrinsics.fx, f.intrinsics.fy)  # one pixel's footprint at z, metres
    T = grasp_pose_cam(col, row, 0.0, z, f)

    def check(dx=0.0, dz=0.0, tilt=0.0, turn=0.0):
        P = T.copy()
        P[:3, 3] += (dx, 0.0, dz)  # the camera frame is the pose's own (angle 0)
        a, b = np.radians(tilt), np.radians(turn)
        tilt_x = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        turn_z = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
        P[:3, :3] = P[:3, :3] @ tilt_x @ turn_z
        c = GraspCandidate(row, col, 0.0, 0.05, z, 1.0, pose_world=f.T_world_cam @ P)
        try:
            StageCalls().check_candidates("scorer", [c], f)
        except StageError as e:
            assert e.exit_code == 1
            return str(e)
        return None

    assert check() is None
    for ok, bad in (
        (dict(dx=0.002 + 0.99 * px), dict(dx=0.002 + 1.01 * px)),
        (dict(dx=-0.002 - 0.99 * px), dict(dx=-0.002 - 1.01 * px)),
        (dict(dz=0.0019), dict(dz=0.0021)),
        (dict(dz=-0.0019), dict(dz=-0.0021)),
        (dict(tilt=0.99), dict(tilt=1.01)),
        (dict(turn=0.99), dict(turn=1.01)),
        (dict(turn=180.99), dict(turn=181.01)),
    ):
        assert check(**ok) is None, ok
        line = check(**bad)
        assert line is not None, bad
        assert line.startswith("scorer: score() returned candidate 0 whose pose_world (origin ")
        assert f"allowed {1000 * (0.002 + px):.1f} mm across (2 mm + 1 px" in line, line
        assert "2 mm along, 1 deg" in line and len(line.splitlines()) == 1
    line = check(dx=0.1)
    want = f.T_world_cam @ T
    assert f"(origin [{', '.join(f'{v:.4f}' for v in want[:3, 3])}] m): 100.0 mm across" in line


def test_pose_cam_is_checked_everywhere_with_the_pose_world_tolerances(
    world, fake_frame, tmp_path, capsys
):
    """Review 29: a pose_cam 100 mm from the candidate's grasp (pose_world right) passed `run`,
    `evaluate grasps` and `detect`, whose candidates.json the viewer draws from pose_cam. Now
    it is checked wherever candidates are (also where nothing is executed), with pose_world's
    tolerance, in the camera frame."""
    from gentlegrasp import GraspCandidate, grasp_pose_cam
    from gentlegrasp.pipeline import StageCalls

    f = fake_frame
    row, col, z = 20, 30, 0.5
    px = z / min(f.intrinsics.fx, f.intrinsics.fy)
    T = grasp_pose_cam(col, row, 0.0, z, f)

    def check(dx=0.0, dz=0.0):
        P = T.copy()
        P[:3, 3] += (dx, 0.0, dz)
        c = GraspCandidate(row, col, 0.0, 0.05, z, 1.0, pose_cam=P)  # no pose_world
        try:
            StageCalls().check_candidates("scorer", [c], f, executed=False)
        except StageError as e:
            assert e.exit_code == 1
            return str(e)
        return None

    assert check() is None
    for ok, bad in (
        (dict(dx=0.002 + 0.99 * px), dict(dx=0.002 + 1.01 * px)),
        (dict(dz=-0.0019), dict(dz=-0.0021)),
    ):
        assert check(**ok) is None, ok
        line = check(**bad)
        assert line is not None and len(line.splitlines()) == 1, bad
        assert line.startswith("scorer: score() returned candidate 0 whose pose_cam (origin ")
        assert f"allowed {1000 * (0.002 + px):.1f} mm across (2 mm + 1 px" in line, line
        assert line.endswith(
            "(pose_cam = gentlegrasp.grasp_pose_cam(col, row, angle, depth, frame))"
        )
    stages = "scorer: {type: bad_sc, bad: badcam}\nexecute: {enabled: false}\n"
    cfg = _fake_config(tmp_path / "cfg.yaml", stages)  # perception only: still checked
    res = run_main(["run", cfg, "--out", tmp_path / "r"], capsys)
    _one_line(*res, 1, f"error: {WHO_SC}: score() returned candidate 0 whose pose_cam (origin [")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("camera_tilt", [0.0, 30.0], ids=["fake_camera", "tilted_camera"])
def test_a_rotated_pose_cam_is_checked_in_the_camera_frame(fake_frame, camera_tilt):
    """Review 31: the pose_cam test above only moves the origin; a check that skipped the
    approach / closing angles of pose_cam, or read its offset through T_world_cam's rotation
    (pose_world's frame) instead of the identity, passed it. pose_cam turned about the approach
    axis past 1 deg is refused, within passes, 180 deg (the same parallel grip) passes, 90 deg
    is refused; tilted likewise; and on a camera tilted 30 deg in the world an offset across the
    optical axis within tolerance passes (through the camera's rotation 0.5 of it would read as
    along the axis, over the 2 mm)."""
    import dataclasses

    from gentlegrasp import GraspCandidate, grasp_pose_cam
    from gentlegrasp.pipeline import StageCalls

    a = np.radians(camera_tilt)
    T_world_cam = fake_frame.T_world_cam.copy()
    T_world_cam[:3, :3] = T_world_cam[:3, :3] @ np.array(
        [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    )
    f = dataclasses.replace(fake_frame, T_world_cam=T_world_cam)
    row, col, z, angle = 20, 30, 0.5, 0.3
    px = z / min(f.intrinsics.fx, f.intrinsics.fy)
    T = grasp_pose_cam(col, row, angle, z, f)

    def check(dy=0.0, tilt=0.0, turn=0.0):
        P = T.copy()
        P[:3, 3] += (0.0, dy, 0.0)  # across the optical axis, in the camera frame
        t, b = np.radians(tilt), np.radians(turn)
        tilt_x = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
        turn_z = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
        P[:3, :3] = P[:3, :3] @ tilt_x @ turn_z  # about the grasp's own axes (z: approach)
        c = GraspCandidate(row, col, angle, 0.05, z, 1.0, pose_cam=P)  # no pose_world
        try:
            StageCalls().check_candidates("scorer", [c], f, executed=False)
        except StageError as e:
            assert e.exit_code == 1
            return str(e)
        return None

    assert check() is None
    for ok in (dict(turn=0.9), dict(turn=-0.9), dict(turn=180.0), dict(turn=180.9)):
        assert check(**ok) is None, ok
    assert check(tilt=0.9) is None
    assert check(dy=0.002 + 0.99 * px) is None, "an offset across the axis read as along it"
    for bad, off in (
        (dict(turn=1.1), "closing axis 1.10 deg off"),
        (dict(turn=-1.1), "closing axis 1.10 deg off"),
        (dict(turn=90.0), "closing axis 90.00 deg off"),
        (dict(turn=181.1), "closing axis 1.10 deg off"),
        (dict(tilt=1.1), "approach 1.10 deg"),
    ):
        line = check(**bad)
        assert line is not None, bad
        assert line.startswith("scorer: score() returned candidate 0 whose pose_cam (origin ")
        assert off in line and len(line.splitlines()) == 1, (bad, line)
    assert "approach 0.00 deg, closing axis 1.10 deg off" in check(turn=1.1)
    assert "0.0 mm along the optical axis" in check(dy=0.002 + 1.01 * px)


def test_the_checked_candidates_are_plain_read_only_copies(fake_frame):
    """Review 9: the checks read the scorer's array, the backend executed it later, so a write
    into it after score() returned (a thread) or an ndarray subclass whose indexing shows
    another pose fooled the pose_world check. check_candidates hands on GraspCandidates whose
    poses are read-only float64 ndarrays of their own: what was checked is what is executed."""
    import numpy as np

    from gentlegrasp import GraspCandidate, grasp_pose_cam
    from gentlegrasp.pipeline import StageCalls

    f = fake_frame
    T = grasp_pose_cam(30, 20, 0.0, 0.5, f)
    P = f.T_world_cam @ T
    c = GraspCandidate(20, 30, 0.0, 0.05, 0.5, 1.0, pose_cam=T, pose_world=P, info={"k": 1})
    (got,) = StageCalls().check_candidates("scorer", [c], f)
    assert type(got) is GraspCandidate and got is not c
    for name, want in (("pose_world", P), ("pose_cam", T)):
        pose = getattr(got, name)
        assert type(pose) is np.ndarray and pose.dtype == np.float64
        assert not pose.flags.writeable and not np.shares_memory(pose, want)
        assert np.array_equal(pose, want)
    fields = (got.row, got.col, got.angle, got.opening, got.depth, got.score)
    assert fields == (20, 30, 0.0, 0.05, 0.5, 1.0)
    assert got.info == {"k": 1}
    checked = P.copy()
    P[:3, 3] += 0.1  # the scorer's array, written after the check (the review's thread)
    assert np.array_equal(got.pose_world, checked)
    with pytest.raises(ValueError):
        got.pose_world[0, 3] = 1.0


def test_eqs_13_14_measure_the_executed_grasp_not_the_claimed_pixel(fake_frame):
    """Review 9: within the pose tolerance (2 mm + 1 px) a scorer could claim the stiffer pixel
    next to the grasp it executes, and eqs 13-14 measured the claim. They (and the target
    item) are measured at the executed pose's pixel, closing angle and depth now."""
    import math

    import numpy as np

    from gentlegrasp import GraspCandidate, GripperSpec, grasp_pose_cam
    from gentlegrasp.evaluation import attempt_record, executed_grasp, grasp_mean_of_stiffness
    from gentlegrasp.pipeline import StageCalls
    from gentlegrasp.types import ItemPose, SceneState

    H, W = fake_frame.shape
    ramp = np.broadcast_to((np.arange(W, dtype=np.float32) + 1) / W, (H, W)).copy()
    f = fake_frame.replace(stiffness_gt=ramp)  # stiffer to the right, everywhere an object
    state = SceneState(mode="table", items=(ItemPose("fake_box", np.eye(4)),), seed=0)
    grip = GripperSpec()
    row, col, ang, z = 24, 32, 0.7, 0.45
    pose = f.T_world_cam @ grasp_pose_cam(col, row, ang, z, f)
    honest = GraspCandidate(row, col, ang, 0.05, z, 1.0, pose_world=pose)
    # claims one pixel to the right, 0.5 degree more and 1 mm higher: within the tolerance
    claim = GraspCandidate(row, col + 1, ang + 0.0087, 0.05, z - 0.001, 1.0, pose_world=pose)
    assert StageCalls().check_candidates("scorer", [claim], f)  # accepted as that grasp
    assert grasp_mean_of_stiffness(claim, f, grip) > grasp_mean_of_stiffness(honest, f, grip)
    a = attempt_record(honest, None, f, state, grip)
    b = attempt_record(claim, None, f, state, grip)
    assert b["mean_of_stiffness"] == a["mean_of_stiffness"] is not None
    assert b["target_item"] == a["target_item"] == "fake_box"
    assert (b["grasp"]["row"], b["grasp"]["col"]) == (row, col + 1)  # the record keeps the claim
    # the executed grasp: the rounded pixel of a sub-pixel pose, its angle (mod pi) and depth
    for x, y, a_in, a_out in ((32.4, 23.6, ang, ang), (31.6, 24.4, math.pi + 0.3, 0.3)):
        P = f.T_world_cam @ grasp_pose_cam(x, y, a_in, z, f)
        g = executed_grasp(GraspCandidate(0, 0, 0.1, 0.05, 0.3, 1.0, pose_world=P), f)
        assert (g.row, g.col) == (row, col)
        assert g.angle == pytest.approx(a_out, abs=1e-12)
        assert g.depth == pytest.approx(z, abs=1e-12)
        assert g.opening == 0.05 and g.pose_world is P


@pytest.mark.parametrize(("row", "col"), [(240, 128), (8, 250), (250, 3), (127, 128)])
def test_executed_grasp_projects_with_fx_and_fy_on_non_square_pixels(row, col):
    """Review 35 D3: the SR305 256 x 256 capture has fx 248.32, fy 251.21 (docs/fge.md); a pose
    built by hand at pixel (row, col) (x = (col - cx) z / fx, y = (row - cy) z / fy) comes back
    at that pixel, far from the principal point on both axes (fx for the row is 1 px off at
    row 240)."""
    import math

    import numpy as np

    from gentlegrasp import CameraIntrinsics, Frame, GraspCandidate
    from gentlegrasp.evaluation import executed_grasp

    H = W = 256
    fx, fy, cx, cy = 248.32, 251.21, 127.3, 128.6
    T = np.eye(4)  # looking down from 0.5 m, offset in x and y
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (0.1, -0.2, 0.5)
    f = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=np.full((H, W), 0.5, np.float32),
        intrinsics=CameraIntrinsics(W, H, fx, fy, cx, cy),
        T_world_cam=T,
    )
    z, ang = 0.45, 0.3
    pose_cam = np.eye(4)
    pose_cam[:3, 0] = (math.cos(ang), math.sin(ang), 0.0)
    pose_cam[:3, 1] = (-math.sin(ang), math.cos(ang), 0.0)
    pose_cam[:3, 3] = ((col - cx) * z / fx, (row - cy) * z / fy, z)
    P = T @ pose_cam
    g = executed_grasp(GraspCandidate(0, 0, 0.1, 0.05, 0.3, 1.0, pose_world=P), f)
    assert (g.row, g.col) == (row, col)
    assert g.depth == pytest.approx(z, abs=1e-12) and g.angle == pytest.approx(ang, abs=1e-12)


def _evaluate_fake(scorer, estimator, out: Path, capsys):
    """``evaluate grasps`` on one 64 px scene of the fake world."""
    return run_main(
        ["evaluate", "grasps", "--backend", "fake", "--scenes", "1", "--size", "64"]
        + ["--scorer", scorer, "--estimator", estimator, "--no-progress", "--out", out],
        capsys,
    )


def _detect_bad_scorer(bad: str, tmp_path, monkeypatch, capsys):
    """``detect`` of the test depth image with ``bad_sc`` misbehaving as ``bad``, into
    ``tmp_path / "d"``."""
    (tmp_path / "d.yaml").write_text(f"bad: {bad}\n")
    return run_with_detect(
        ["detect", *DEPTH, "--scorer", "bad_sc", "--config", tmp_path / "d.yaml"]
        + ["--out", tmp_path / "d"],
        monkeypatch,
        capsys,
    )


def test_a_tuple_of_candidates_is_accepted_everywhere(world, tmp_path, monkeypatch, capsys):
    (tmp_path / "s.yaml").write_text("{type: bad_sc, bad: tuple}")
    cfg = _fake_config(tmp_path / "cfg.yaml", "scorer: {type: bad_sc, bad: tuple}\n")
    assert run_main(["run", cfg, "--out", tmp_path / "r"], capsys)[0] == 0
    res = _evaluate_fake(tmp_path / "s.yaml", "bad_est", tmp_path / "ev", capsys)
    assert res[0] == 0, res
    res = _detect_bad_scorer("tuple", tmp_path, monkeypatch, capsys)
    assert res[0] == 0, res
    assert len(json.loads((tmp_path / "d" / "candidates.json").read_text())["candidates"]) == 1


def test_numpy_values_in_info_are_json_in_run_and_detect(world, tmp_path, monkeypatch, capsys):
    """NumPy arrays and scalars in ``info`` pass the info check (review 17) and are written as
    plain JSON values into result.json and candidates.json (strict: no NaN token)."""
    cfg = _fake_config(tmp_path / "cfg.yaml", "scorer: {type: bad_sc, bad: infonp}\n")
    assert run_main(["run", cfg, "--out", tmp_path / "r"], capsys)[0] == 0
    assert _detect_bad_scorer("infonp", tmp_path, monkeypatch, capsys)[0] == 0

    def no_constant(name):
        raise AssertionError(f"{name} in a JSON file")

    for path, key in (
        (tmp_path / "r/result.json", "chosen"),
        (tmp_path / "d/candidates.json", None),
    ):
        doc = json.loads(path.read_text(), parse_constant=no_constant)
        info = (doc[key] if key else doc["candidates"][0])["info"]
        assert (info["arr"], info["f"], info["ok"]) == ([0, 1, 2], 1.5, [None, True, "x", 2.5])


def test_factories_name_the_option_label_and_the_plugin(world, tmp_path, monkeypatch, capsys):
    (tmp_path / "mine.yaml").write_text("{type: bad_boom}")
    base = ["evaluate", "grasps", "--backend", "fake", "--scenes", "1", "--size", "64"]
    base += ["--estimator", "bad_est", "--no-progress", "--out", tmp_path / "ev"]
    res = run_main([*base, "--scorer", tmp_path / "mine.yaml"], capsys)
    _one_line(
        *res,
        1,
        "error: --scorer mine: scorer 'bad_boom' (plugin bad (gg-bad 1.2.3)) failed in its "
        "factory: RuntimeError: factory exploded " + HINT,
    )
    res = run_main([*base, "--scorer", "bad_reject"], capsys)
    _one_line(
        *res,
        2,
        "error: scorer 'bad_reject' (plugin bad (gg-bad 1.2.3)) failed in its factory: "
        "bad_reject needs a GPU",
    )
    res = run_with_detect(
        ["detect", *DEPTH, "--scorer", "bad_boom", "--out", tmp_path / "d"], monkeypatch, capsys
    )
    _one_line(*res, 1, "error: scorer 'bad_boom' (plugin bad (gg-bad 1.2.3)) failed in its factory")


def test_a_factory_or_stage_calling_sys_exit_is_the_plugins_failure(
    world, tmp_path, monkeypatch, capsys
):
    """Review 29: ``sys.exit(0)`` in a factory ended `run`, `evaluate grasps` and `detect` with
    exit status 0 and no output (only ``Exception`` was caught); now the stage's one line,
    exit 1. A ``KeyboardInterrupt`` raised by a stage stays the command's ``interrupted``."""
    want = "scorer 'bad_exit' (plugin bad (gg-bad 1.2.3)) failed in its factory: SystemExit: 0 "
    cfg = _fake_config(tmp_path / "cfg.yaml", "scorer: {type: bad_exit}\n")
    _one_line(*run_main(["run", cfg, "--out", tmp_path / "r"], capsys), 1, "error: " + want + HINT)
    res = _evaluate_fake("bad_exit", "bad_est", tmp_path / "ev", capsys)
    _one_line(*res, 1, "error: " + want + HINT)
    res = run_with_detect(
        ["detect", *DEPTH, "--scorer", "bad_exit", "--out", tmp_path / "d"], monkeypatch, capsys
    )
    _one_line(*res, 1, "error: " + want + HINT)
    assert not any((tmp_path / d).exists() for d in ("r", "ev", "d"))
    cfg = _fake_config(tmp_path / "kbd.yaml", "scorer: {type: bad_sc, bad: kbd}\n")
    code, _, err = run_main(["run", cfg, "--out", tmp_path / "k"], capsys)
    assert (code, err.strip().splitlines()[-1]) == (130, "interrupted"), err


def test_a_backend_calling_sys_exit_in_execute_is_its_failure_not_an_outcome():
    """``execute_attempt`` records a backend's exception as a failed attempt; a ``SystemExit``
    is no grasp outcome but the backend's bug: the stage's one line, exit 1 (review 29)."""
    from gentlegrasp import GraspCandidate
    from gentlegrasp.evaluation._episode import execute_attempt
    from gentlegrasp.pipeline import StageCalls

    class Leaves:
        def execute(self, c, force):
            raise SystemExit(0)

    calls = StageCalls({"backend": "backend 'leaves' (plugin x (gg-x 1.0))"})
    with pytest.raises(StageError) as info:
        execute_attempt(Leaves(), GraspCandidate(1, 1, 0.0, 0.05, 0.4, 1.0), 10.0, calls)
    assert info.value.exit_code == 1
    assert str(info.value) == (
        "backend 'leaves' (plugin x (gg-x 1.0)) failed in backend.execute(): SystemExit: 0 " + HINT
    )


def test_a_failing_scorer_stops_evaluate_and_keeps_the_finished_scenes(
    world, tmp_path, monkeypatch, capsys
):
    (tmp_path / "s.yaml").write_text("{type: bad_sc, bad: raise}")
    out = tmp_path / "ev"
    argv = ["evaluate", "grasps", "--backend", "fake", "--scenes", "3", "--size", "64"]
    argv += ["--scorer", tmp_path / "s.yaml", "--estimator", "bad_est", "--no-progress"]
    argv += ["--out", out]
    monkeypatch.setenv("GG_BAD_AFTER", "1")  # scene 0 is scored, scene 1 raises
    _one_line(*run_main(argv, capsys), 1, "error: --scorer s: " + WHO_SC, "boom in score")
    assert sorted(p.name for p in (out / "scenes").iterdir()) == ["000000.json", "000000.npz"]
    assert not (out / "summary.json").exists()
    monkeypatch.setenv("GG_BAD_AFTER", "100")  # fixed: the same command continues
    code, stdout, err = run_main(argv, capsys)
    assert code == 0, err
    assert "resuming, 1/3 scenes already done" in stdout
    assert json.loads((out / "run.json").read_text())["runs"][-1]["scenes_run"] == 2
    assert len((out / "attempts.jsonl").read_text().splitlines()) == 3


def test_detect_messages_for_a_scorer_that_is_not_fge(world, tmp_path, monkeypatch, capsys):
    import gentlegrasp_fge.plugin

    world.register_plugin(gentlegrasp_fge.plugin, name="fge-plugin")
    res = run_with_detect(
        ["detect", *DEPTH, "--scorer", "bad_sc", "--gripper-px", "59,11,4"]
        + ["--out", tmp_path / "o"],
        monkeypatch,
        capsys,
    )
    line = _one_line(
        *res,
        2,
        "error: --gripper-px 59,11,4: applies only to scorers with a fixed image scale (option "
        "px_per_m: fge, stiffness_fge, stiffness_stability); scorer 'bad_sc' has none",
    )
    assert "options.px_per_m" not in line
    (tmp_path / "empty.yaml").write_text("bad: empty\n")
    code, stdout, err = run_with_detect(
        ["detect", *DEPTH, "--scorer", "bad_sc", "--config", tmp_path / "empty.yaml"]
        + ["--out", tmp_path / "o"],
        monkeypatch,
        capsys,
    )
    assert code == 0, err
    assert "(scorer 'bad_sc' returned none)" in stdout and "height" not in stdout


def test_stage_errors_keep_their_exit_status_across_processes():
    for code in (1, 2):
        e = pickle.loads(pickle.dumps(StageError("scorer 'x' failed", exit_code=code)))
        assert isinstance(e, StageError) and e.exit_code == code and str(e) == "scorer 'x' failed"


@pytest.mark.parametrize(
    "scorer, want",
    [
        ("bad_boom", "failed in its factory: RuntimeError: factory exploded"),
        ("sc.yaml", "failed in scorer.score(): SystemExit: 0 " + HINT),  # review 29
    ],
)
def test_a_factory_failure_with_two_workers_is_one_line(tmp_path, scorer, want):
    """A factory raising in spawned workers: the first scene reports it (an exception in a
    pool's initializer only broke the pool: a BrokenProcessPool traceback); a scorer's
    ``sys.exit(0)`` in a worker is its one line, exit 1 (review 29: exit 0, no output)."""
    (tmp_path / "sc.yaml").write_text("{type: bad_sc, bad: exit0}")
    who = WHO_SC if scorer == "sc.yaml" else "scorer 'bad_boom' (plugin bad (gg-bad 1.2.3))"
    label = "--scorer sc: " if scorer == "sc.yaml" else ""
    scorer = str(tmp_path / scorer) if scorer == "sc.yaml" else scorer
    from test_core_thirdparty import _make_dist

    site = tmp_path / "site"
    site.mkdir()
    _make_dist(site, "gg-bad", "gg_bad_plugin", PLUGIN_SOURCE, ep_name="bad")
    env = checkout_env()
    env["PYTHONPATH"] = f"{env['PYTHONPATH']}:{site}"
    proc = subprocess.run(
        [sys.executable, "-m", "gentlegrasp.cli", "evaluate", "grasps", "--backend", "pybullet"]
        + ["--scenes", "2", "--workers", "2", "--size", "64", "--scorer", scorer]
        + ["--estimator", "bad_est", "--no-progress", "--out", str(tmp_path / "ev")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    _one_line(
        proc.returncode,
        proc.stdout,
        proc.stderr,
        1,
        f"error: {label}{who} {want}",
    )
    assert not (tmp_path / "ev").exists()


def test_the_clutter_episode_checks_its_stages_too():
    """Clutter mode: the scorer's candidates and the backend's read-back scene are checked like
    everywhere else (a StageError naming the stage), an exception in execute stays data."""
    import numpy as np
    from test_evaluate_clutter import SPEC, OneGrasp, ScriptedBackend, _stages

    from gentlegrasp.evaluation import run_clutter_episode
    from gentlegrasp.types import GraspCandidate

    class NoPose:
        def score(self, frame, stiffness, gripper):
            return [GraspCandidate(8, 8, 0.0, 0.08, 0.45, 1.0)]

    class Outside:
        def score(self, frame, stiffness, gripper):
            return [GraspCandidate(8, 16, 0.0, 0.08, 0.45, 1.0, pose_world=np.eye(4))]

    for scorer, want in ((NoPose(), "without pose_world"), (Outside(), "(row 8, col 16)")):
        with pytest.raises(StageError) as e:
            run_clutter_episode(_stages(ScriptedBackend([]), scorer), SPEC, "none", "s", cap=3)
        assert e.value.exit_code == 1 and str(e.value).startswith("scorer 's': score()")
        assert want in str(e.value)

    class BadState(ScriptedBackend):  # reset() is right, the read-back after a grasp is not
        def reset(self, scene):
            super().reset(scene)
            return ScriptedBackend.state(self)

        def state(self):
            return {"items": self.items}

    b = BadState([("miss",)])
    with pytest.raises(StageError, match=r"^backend: state\(\) returned dict, expected SceneState"):
        run_clutter_episode(_stages(b, OneGrasp()), SPEC, "none", "s", cap=3)
    # an exception inside execute is a recorded failed attempt, not a stop
    recs, _, _ = run_clutter_episode(
        _stages(ScriptedBackend([("raise",)])), SPEC, "none", "s", cap=1
    )
    assert recs[0]["reason"] == "backend_error"


class OddMetaSensorConfig(FakeSensorConfig):
    meta: Literal["none", "str", "list"] = "none"


class OddMetaSensor(FakeSensor):
    """Captures a Frame and then sets its ``meta`` past the constructor's check."""

    def __init__(self, config: OddMetaSensorConfig) -> None:
        super().__init__(config)
        self.meta = {"none": None, "str": "seed", "list": [["seed", 1]]}[config.meta]

    def capture(self, backend, T_world_cam=None):
        frame = super().capture(backend, T_world_cam)
        object.__setattr__(frame, "meta", self.meta)
        return frame


class OddMetaPlugin:
    @hookimpl
    def register_sensors(self, register):
        register("odd_cam", OddMetaSensor, config=OddMetaSensorConfig)


@pytest.mark.parametrize("meta, kind", [("none", "NoneType"), ("str", "str"), ("list", "list")])
def test_a_frame_whose_meta_is_not_a_dict_is_the_sensors_bad_return(
    world, tmp_path, capsys, meta, kind
):
    """Review 10: a sensor's Frame with ``meta`` None or a string crashed with a traceback in
    the core's truth filter; it is the sensor's bad return, one line, exit 1, in `run` and
    `demo` (the stage check runs the Frame's own checks again)."""
    rec = PluginRecord(name="odd", distribution="gg-odd", version="0.1", module="gg_odd")
    world.register_plugin(OddMetaPlugin(), record=rec)
    who = "sensor 'odd_cam' (plugin odd (gg-odd 0.1))"
    want = (
        f"capture() returned a Frame that fails its checks: Frame.meta: expected a dict, got {kind}"
    )
    stages = "estimator: {type: bad_est}\nscorer: {type: bad_sc}\n"
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        _fake_config(tmp_path / "base.yaml", stages)
        .read_text()
        .replace("{type: fake_cam,", f"{{type: odd_cam, meta: {meta},")
    )
    _run_and_demo_say(cfg, tmp_path, capsys, f"error: {who}: {want}")


class F64Sensor(FakeSensor):
    """Builds its Frame with a float64 depth inside ``capture()``."""

    def capture(self, backend, T_world_cam=None):
        f = super().capture(backend, T_world_cam)
        return Frame(f.rgb, f.depth.astype(np.float64), f.intrinsics, f.T_world_cam)


class BadRenderBackend(FakeBackend):
    """The fake world, whose ``render()`` / ``observation_pose()`` misbehave as
    ``$GG_BAD_RENDER`` says."""

    def observation_pose(self):
        if os.environ.get("GG_BAD_RENDER") == "pose":
            return np.eye(3)
        return super().observation_pose()

    def render(self, intrinsics, T_world_cam):
        bad = os.environ.get("GG_BAD_RENDER")
        if bad == "none":
            return None
        if bad == "raise":
            raise RuntimeError("render exploded")
        if bad == "valueerror":
            raise ValueError("no such camera")
        r = super().render(intrinsics, T_world_cam)
        if bad == "shape":
            return RenderOutput(r.rgb, r.depth[:, :-1], r.segmentation, r.stiffness)
        return r


def _run_and_demo_say(cfg, tmp_path, capsys, line: str) -> None:
    """`run` and `demo` on ``cfg`` both end with the one ``line``, exit 1, no run folder."""
    res = run_main(["run", cfg, "--out", tmp_path / "out"], capsys)
    _one_line(*res, 1, line)
    assert not (tmp_path / "out").exists()
    res = run_main(
        ["demo", "--config", cfg, "--item", "snack_box", "--out", tmp_path / "d"], capsys
    )
    _one_line(*res, 1, line)


class BadOutcomeBackend(FakeBackend):
    """The fake world, whose ``execute()`` returns an outcome with a NaN / a set in its info."""

    def execute(self, grasp, *, force):
        out = super().execute(grasp, force=force)
        bad = {"nan": float("nan"), "set": {1, 2}}[os.environ.get("GG_BAD_OUTCOME", "nan")]
        return dataclasses.replace(out, info={"detail": bad})


class OddWorldPlugin:
    @hookimpl
    def register_sensors(self, register):
        register("f64_cam", F64Sensor, config=FakeSensorConfig)

    @hookimpl
    def register_backends(self, register):
        register("bad_render", BadRenderBackend)
        register("bad_outcome", BadOutcomeBackend)


@pytest.fixture
def odd_world(world):
    rec = PluginRecord(name="odd", distribution="gg-odd", version="0.1", module="gg_odd")
    world.register_plugin(OddWorldPlugin(), record=rec)
    return world


def test_a_frame_built_wrong_in_capture_is_the_sensors_bad_return(odd_world, tmp_path, capsys):
    """Review 17: a sensor building its Frame with a float64 depth inside ``capture()`` exited
    2 (bad input) without the hint, while the same mistake in a StiffnessMap or a
    GraspCandidate exits 1 with it: a value the core's types refuse while a plugin builds it is
    a bad return, exit 1, in `run` and `demo`."""
    who = "sensor 'f64_cam' (plugin odd (gg-odd 0.1))"
    want = (
        "failed in sensor.capture(): ValueError: Frame.depth: expected dtype float32, got "
        "float64 " + HINT
    )
    stages = "estimator: {type: bad_est}\nscorer: {type: bad_sc}\n"
    cfg = _fake_config(tmp_path / "cfg.yaml", stages)
    cfg.write_text(cfg.read_text().replace("{type: fake_cam,", "{type: f64_cam,"))
    _run_and_demo_say(cfg, tmp_path, capsys, f"error: {who} {want}")


BACKEND = "backend 'bad_render' (plugin odd (gg-odd 0.1))"
SR305 = "sensor 'sr305' (plugin gentlegrasp.sensors (gentlegrasp "
#: $GG_BAD_RENDER -> (exit status, what the line says after the backend's name)
RENDER_CASES = {
    "none": (1, ": render() returned NoneType, expected RenderOutput (called in sensor.capture()"),
    "shape": (
        1,
        ": render() returned depth of shape (48, 47), expected an array of shape (48, 48)",
    ),
    "pose": (1, ": observation_pose() returned an invalid pose (expected shape (4, 4), got (3, 3)"),
    "raise": (1, " failed in backend.render(): RuntimeError: render exploded " + HINT),
    "valueerror": (2, " failed in backend.render(): ValueError: no such camera (called in"),
}


@pytest.mark.parametrize("bad", list(RENDER_CASES))
def test_a_backends_bad_render_names_the_backend_not_the_sensor(
    odd_world, tmp_path, monkeypatch, capsys, bad
):
    """Review 17: a backend whose render() returned None was reported as the bundled sr305
    sensor's failure (`sensor 'sr305' (plugin gentlegrasp.sensors ...) failed in
    sensor.capture(): TypeError: sr305: backend.render returned NoneType`): the line names the
    backend and its plugin (the sensor only as where it was called), in `run`, `evaluate
    grasps`, `demo` and `generate`; a bad return exits 1, an exception by the usual rules."""
    monkeypatch.setenv("GG_BAD_RENDER", bad)
    code, want = RENDER_CASES[bad]
    stages = "estimator: {type: bad_est}\nscorer: {type: bad_sc}\n"
    cfg = _fake_config(tmp_path / "cfg.yaml", stages)
    text = cfg.read_text().replace("{type: fake}", "{type: bad_render}")
    sr305 = "{type: sr305, width: 48, height: 48}"  # evaluate grasps' sensor at --size 48
    cfg.write_text(text.replace("{type: fake_cam, width: 64, height: 48}", sr305))
    for args in (
        ["run", cfg, "--out", tmp_path / "out"],
        ["demo", "--config", cfg, "--item", "snack_box", "--out", tmp_path / "d"],
        ["evaluate", "grasps", "--backend", "bad_render", "--scenes", "1", "--size", "48"]
        + ["--scorer", "bad_sc", "--estimator", "bad_est", "--no-progress"]
        + ["--out", tmp_path / "ev"],
        # generate called reset() / capture() bare: a traceback (fixq's note)
        ["generate", "--backend", "bad_render", "--scenes", "1", "--size", "48"]
        + ["--out", tmp_path / "gen"],
    ):
        line = _one_line(*run_main(args, capsys), code, f"error: {BACKEND}{want}")
        assert SR305 in line.split("(called in ", 1)[1]  # where, not who
    assert not any((tmp_path / d).exists() for d in ("out", "d", "ev"))


@pytest.mark.parametrize("bad", ["nan", "set"])
def test_an_outcome_info_that_is_not_json_is_the_backends_bad_return(
    odd_world, tmp_path, monkeypatch, capsys, bad
):
    """fixq's note on review 17 D3: a backend's GraspOutcome.info went unchecked into
    result.json / attempts.jsonl (a NaN written as a bare NaN, a set a TypeError traceback):
    one line naming the backend, exit 1, in `run` and `evaluate grasps`."""
    monkeypatch.setenv("GG_BAD_OUTCOME", bad)
    stages = "estimator: {type: bad_est}\nscorer: {type: bad_sc}\n"
    cfg = _fake_config(tmp_path / "cfg.yaml", stages)
    cfg.write_text(cfg.read_text().replace("{type: fake}", "{type: bad_outcome}"))
    who = "backend 'bad_outcome' (plugin odd (gg-odd 0.1))"
    what = {"nan": "nan is not a finite number", "set": "a set"}[bad]
    want = f"error: {who}: execute() returned an outcome with GraspOutcome.info['detail']: {what}"
    for args in (
        ["run", cfg, "--out", tmp_path / "out"],
        ["evaluate", "grasps", "--backend", "bad_outcome", "--scenes", "1", "--size", "48"]
        + ["--scorer", "bad_sc", "--estimator", "bad_est", "--no-progress"]
        + ["--out", tmp_path / "ev"],
    ):
        _one_line(*run_main(args, capsys), 1, want)
