"""The batched candidate build (``FGEScorer._candidates``, ``gentlegrasp.types.grasp_candidates``
/ ``grasp_poses_cam``, ``gentlegrasp.metrics.mean_of_stiffness_many``) against the one-at-a-time
path it replaces: the same candidates, bit for bit in every field, and the same errors."""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
import pytest

from gentlegrasp import CameraIntrinsics, Frame, GraspCandidate, GripperSpec, StiffnessMap
from gentlegrasp.metrics import mean_of_stiffness, mean_of_stiffness_many
from gentlegrasp.types import grasp_candidates, grasp_pose_cam, grasp_poses_cam
from gentlegrasp_fge import FGEOptions, FGEScorer, StiffnessFGEOptions, StiffnessFGEScorer
from gentlegrasp_fge._engine import Peak
from gentlegrasp_fge._lattice import lattice_source_pixel, lattice_to_image, quantized_rotation

H, W = 120, 140
_Rect = namedtuple("_Rect", "row col angle opening")


def _frame(rng) -> tuple[Frame, StiffnessMap]:
    """Boxes of three heights on a table 0.5 m away (clutter mode finds several heights)."""
    depth = np.full((H, W), 0.5, np.float32)
    for r, c, hgt in ((30, 35, 0.03), (70, 90, 0.06), (95, 30, 0.09), (20, 110, 0.06)):
        depth[r - 12 : r + 12, c - 9 : c + 9] = 0.5 - hgt
    depth[:20, :15] = (
        0.40  # the tallest item on pixel 0, which the masked cells outside the image read
    )
    depth += rng.normal(0, 0.0005, depth.shape).astype(np.float32)
    seg = (depth < 0.49).astype(np.int32)
    stiff = np.where(seg > 0, rng.uniform(0.1, 1.0, depth.shape), 0.0).astype(np.float32)
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    T[:3, 3] = [0.1, -0.2, 0.8]
    frame = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=depth,
        intrinsics=CameraIntrinsics(W, H, 150.0, 151.0, W / 2 - 0.3, H / 2 + 0.7),
        T_world_cam=T,
        segmentation=seg,
    )
    return frame, StiffnessMap(stiff)


def _key(c: GraspCandidate):
    """Every field, with types and the poses' bytes."""
    scalars = (c.row, c.col, c.angle, c.opening, c.depth, c.score)
    return (
        repr(scalars),
        tuple(type(v) for v in scalars),
        None if c.pose_cam is None else (c.pose_cam.dtype, c.pose_cam.shape, c.pose_cam.tobytes()),
        None
        if c.pose_world is None
        else (c.pose_world.dtype, c.pose_world.shape, c.pose_world.tobytes()),
        repr(c.info),
        repr([(k, type(v)) for k, v in c.info.items()]),
    )


def _random_peaks(rng, prep, n) -> list[Peak]:
    """Peaks anywhere on the lattices, many with hand cells outside the image."""
    out = []
    for _ in range(n):
        level = int(rng.integers(len(prep.levels)))
        T = prep.levels[level].templates
        k = int(rng.integers(len(T.angles)))
        angle = float(T.angles[k])
        cq, sq = quantized_rotation(angle)
        li, lj = (int(v) for v in rng.integers(-80, 81, 2))
        y, x = lattice_to_image(li, lj, cq, sq, (H, W))
        row, col = lattice_source_pixel(li, lj, cq, sq, (H, W))
        score = float(rng.uniform(0, 1))
        out.append(Peak(level, k, angle, li, lj, float(y), float(x), score, int(row), int(col)))
    return out


@pytest.mark.parametrize("missing", ["collision", "free"])
@pytest.mark.parametrize("stiffness", [True, False])
def test_batched_candidates_are_the_per_candidate_ones(missing, stiffness):
    rng = np.random.default_rng(5)
    frame, stiff = _frame(rng)
    g = GripperSpec()
    opts = {"mode": "clutter", "missing": missing, "clutter_levels": 3, "orientations": 8}
    for scorer in (FGEScorer(FGEOptions(**opts)), StiffnessFGEScorer(StiffnessFGEOptions(**opts))):
        if not stiffness and scorer.needs_stiffness:
            continue
        prep = scorer.prepare(frame, stiff if stiffness else None, g)
        assert len(prep.levels) >= 2  # peaks of several heights in one batch
        peaks = scorer._peaks(frame, prep) + _random_peaks(rng, prep, 60)
        got = scorer._candidates(peaks, prep, frame, g)
        want = [scorer._candidate_of(p, prep, frame, g) for p in peaks]
        assert [_key(c) for c in got] == [_key(c) for c in want]
        outside = sum(
            c.info["contact_area"] < (2 * prep.levels[0].templates.half_width + 1) for c in got
        )
        assert outside > 5  # the masked cells are exercised
        # known means are taken as they are
        means = [float(i) / 7 for i in range(len(peaks))]
        got = scorer._candidates(peaks, prep, frame, g, means)
        want = [
            scorer._candidate_of(p, prep, frame, g, m) for p, m in zip(peaks, means, strict=True)
        ]
        assert [_key(c) for c in got] == [_key(c) for c in want]
    assert scorer._candidates([], prep, frame, g) == []


def test_poses_are_the_single_pose_stacked():
    rng = np.random.default_rng(2)
    frame, _ = _frame(rng)
    n = 40
    xs, ys = rng.uniform(-20, 160, n), rng.uniform(-20, 140, n)
    angles = [0.0, math.pi / 2] + [float(a) for a in rng.uniform(0, math.pi, n - 2)]
    depths = rng.uniform(0.2, 0.9, n)
    got = grasp_poses_cam(xs, ys, angles, depths, frame)
    want = np.stack(
        [
            grasp_pose_cam(float(x), float(y), a, float(d), frame)
            for x, y, a, d in zip(xs, ys, angles, depths, strict=True)
        ]
    )
    assert got.tobytes() == want.tobytes()  # also the sign of -0.0
    assert (frame.T_world_cam @ got).tobytes() == np.stack(
        [frame.T_world_cam @ p for p in want]
    ).tobytes()


def _fields(n, rng):
    P = np.stack([grasp_pose_cam(10.0 * i, 5.0, 0.3 * i % math.pi, 0.5, _FRAME) for i in range(n)])
    return {
        "rows": list(range(n)),
        "cols": list(range(2, n + 2)),
        "angles": [0.3 * i % math.pi for i in range(n)],
        "openings": [0.05] * n,
        "depths": [0.5] * n,
        "scores": [float(v) for v in rng.uniform(0, 1, n)],
        "poses_cam": P,
        "poses_world": _FRAME.T_world_cam @ P,
        "infos": [{"i": i} for i in range(n)],
    }


_FRAME = _frame(np.random.default_rng(0))[0]


def _one_by_one(f):
    return [
        GraspCandidate(
            f["rows"][i],
            f["cols"][i],
            f["angles"][i],
            f["openings"][i],
            f["depths"][i],
            f["scores"][i],
            None if f["poses_cam"] is None else f["poses_cam"][i],
            None if f["poses_world"] is None else f["poses_world"][i],
            f["infos"][i],
        )
        for i in range(len(f["rows"]))
    ]


def _reflect(P):
    P = P.copy()
    P[2, :3, 0] *= -1  # det -1: orthonormal, not a rotation
    return P


def _skew(P):
    P = P.copy()
    P[1, 0, 1] += 1e-3
    return P


def _last_row(P):
    P = P.copy()
    P[3, 3, 2] = 1e-6
    return P


def _nan(P):
    P = P.copy()
    P[0, 1, 3] = np.nan
    return P


@pytest.mark.parametrize(
    "field, bad",
    [
        ("rows", lambda v: v[:1] + [56.7] + v[2:]),  # a pixel index with a fraction
        ("cols", lambda v: v[:5] + [np.float64(3.5)]),
        ("scores", lambda v: v[:3] + [math.inf] + v[4:]),
        ("scores", lambda v: v[:1] + [math.nan] + v[2:]),
        ("angles", lambda v: v[:2] + [math.pi + 1e-6] + v[3:]),
        ("angles", lambda v: v[:2] + [-1e-12] + v[3:]),
        ("openings", lambda v: v[:4] + [0.0] + v[5:]),
        ("openings", lambda v: v[:4] + [math.nan] + v[5:]),
        ("poses_cam", _reflect),
        ("poses_cam", _skew),
        ("poses_cam", _last_row),
        ("poses_cam", _nan),
        ("poses_cam", lambda P: P.astype(np.float32)),
        ("poses_world", _reflect),
        ("poses_world", _skew),
        ("poses_world", _last_row),
        ("poses_world", _nan),
    ],
)
def test_grasp_candidates_raise_what_the_constructor_raises(field, bad):
    f = _fields(6, np.random.default_rng(1))
    f[field] = bad(f[field])
    with pytest.raises(ValueError) as want:
        _one_by_one(f)
    with pytest.raises(ValueError) as got:
        grasp_candidates(**f)
    assert str(got.value) == str(want.value)


@pytest.mark.parametrize("poses", [True, False])
def test_grasp_candidates_are_the_constructed_ones(poses):
    f = _fields(7, np.random.default_rng(3))
    if not poses:
        f["poses_cam"] = f["poses_world"] = None
    got, want = grasp_candidates(**f), _one_by_one(f)
    assert [_key(c) for c in got] == [_key(c) for c in want]
    assert all(type(c) is GraspCandidate for c in got)
    assert got[0].to_dict() == want[0].to_dict()
    assert grasp_candidates([], [], [], [], [], [], None, None, []) == []


def test_mean_of_stiffness_many_is_mean_of_stiffness_bit_for_bit():
    rng = np.random.default_rng(0)
    n_cases = 0
    for trial in range(150):
        h, w = (int(v) for v in rng.integers(20, 200, 2))
        S = rng.random((h, w)).astype(np.float32 if trial % 2 else np.float64)
        S[rng.random((h, w)) < 0.3] = 0
        contact = None if trial % 3 == 0 else rng.random((h, w)) < 0.7
        ppm, fw = float(rng.uniform(100, 1500)), float(rng.uniform(0.005, 0.03))
        cands = [
            _Rect(
                int(rng.integers(-10, h + 10)),  # some regions clipped or off the image
                int(rng.integers(-10, w + 10)),
                0.0 if k == 0 else float(rng.uniform(0, math.pi)),
                float(rng.uniform(0.01, 0.12)),
            )
            for k in range(int(rng.integers(1, 10)))
        ]
        want = [
            mean_of_stiffness(c, S, px_per_m=ppm, finger_width=fw, contact=contact) for c in cands
        ]
        got = mean_of_stiffness_many(cands, S, px_per_m=ppm, finger_width=fw, contact=contact)
        assert np.array(got).tobytes() == np.array(want).tobytes(), trial
        assert all(type(v) is float for v in got)
        n_cases += sum(v != 0.0 for v in want)
    assert n_cases > 300
    S = np.zeros((10, 10), np.float32)
    assert mean_of_stiffness_many([], S, px_per_m=100.0, finger_width=0.01) == []
    with pytest.raises(ValueError, match="contact: expected shape"):
        mean_of_stiffness_many(
            cands, S, px_per_m=100.0, finger_width=0.01, contact=np.ones((3, 3), bool)
        )
