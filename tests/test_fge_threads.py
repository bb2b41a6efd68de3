"""The opt-in threads of ``_engine.evaluate``: the worker pool kept between calls.

The pool is lent to one call at a time; a second call at the same time, a call from a worker
thread and a forked child get pools of their own, and every case returns what one thread
returns (the candidates themselves are checked against the brute force, on 1 and 2 threads, in
tests/test_fge_reference.py).
"""

from __future__ import annotations

import multiprocessing
import os
import threading

import numpy as np
import pytest

from gentlegrasp.types import GripperSpec
from gentlegrasp_fge import LevelSpec, _engine, encode_levels, evaluate, make_templates


def _scene(seed: int = 3):
    """Three heights of random blobs on a 96 x 128 image (nested collision images)."""
    rng = np.random.default_rng(seed)
    depth = 0.5 - 0.06 * (rng.random((12, 16)) > 0.6)
    depth = np.kron(depth, np.ones((8, 8))) + rng.normal(0, 0.002, (96, 128))
    tips = [0.49, 0.5, 0.51]
    contacts = [depth < t - 0.02 for t in tips]
    collisions = [depth < t for t in tips]
    T = make_templates(GripperSpec(), px_per_m=300.0, orientations=6)
    levels = [LevelSpec(T, min_contact_px=3, sigma_px=4.0, smoothing="box3") for _ in tips]
    return encode_levels(contacts, collisions), levels


def _run(codes, levels, threads):
    peaks, _ = evaluate(codes, levels, top_k=4, nms_radius_px=6.0, threads=threads)
    return [(p.level, p.angle_index, p.li, p.lj, p.score) for p in peaks]


def test_pool_is_kept_and_results_match_one_thread():
    codes, levels = _scene()
    want = _run(codes, levels, 1)
    assert want  # the scene has grasps
    assert _run(codes, levels, 2) == want
    key = (os.getpid(), 1)
    ex = _engine._EXECUTORS.get(key)
    assert ex is not None  # the worker of threads=2 went back on the shelf
    assert _run(codes, levels, 2) == want
    assert _engine._EXECUTORS.get(key) is ex  # and was lent again, not replaced
    assert _run(codes, levels, 3) == want


def test_concurrent_calls_each_get_workers():
    codes, levels = _scene()
    want = _run(codes, levels, 1)
    got: list = [None] * 4
    start = threading.Barrier(4)

    def call(i):
        start.wait()
        for _ in range(3):
            got[i] = _run(codes, levels, 2)

    ts = [threading.Thread(target=call, args=(i,)) for i in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(timeout=60)
    assert all(not t.is_alive() for t in ts)
    assert got == [want] * 4


def test_call_from_a_worker_thread_does_not_wait_on_itself():
    codes, levels = _scene()
    want = _run(codes, levels, 1)
    workers = _engine._executor(1)
    try:
        fut = workers.ex.submit(_run, codes, levels, 2)
        assert fut.result(timeout=60) == want
    finally:
        workers.release()


def test_in_parallel_waits_for_every_item_and_raises():
    workers = _engine._executor(2)
    done = []
    lock = threading.Lock()

    def fn(x):
        if x == 1:
            raise RuntimeError("item 1")
        with lock:
            done.append(x)
        return x * 10

    try:
        assert _engine._in_parallel(workers, lambda x: x * 10, [0, 1, 2]) == [0, 10, 20]
        with pytest.raises(RuntimeError, match="item 1"):
            _engine._in_parallel(workers, fn, [0, 1, 2])
        assert sorted(done) == [0, 2]  # the others ran to the end before the raise
    finally:
        workers.release()


def _child(q):
    codes, levels = _scene()
    q.put(_run(codes, levels, 2))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def _forked_child_result(hold_lock: bool = False):
    """What ``_child`` computes in a forked child (``hold_lock``: forked while the pool lock is
    held, as if another thread were lending workers at that moment)."""
    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(q,))
    if hold_lock:
        with _engine._EXECUTORS_LOCK:
            p.start()
    else:
        p.start()
    try:
        return q.get(timeout=60)
    finally:
        p.join(timeout=60)
        if p.is_alive():
            p.kill()


def test_forked_child_gets_its_own_workers():
    codes, levels = _scene()
    want = _run(codes, levels, 2)  # the parent's pool exists when the child is forked
    assert _forked_child_result() == want


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_child_forked_while_another_thread_holds_the_pool_lock_does_not_hang():
    """Another thread inside ``_executor`` / ``release`` at the fork leaves the parent's lock
    held in the child for ever: the child must start with a lock of its own."""
    codes, levels = _scene()
    want = _run(codes, levels, 2)
    assert _forked_child_result(hold_lock=True) == want


@pytest.mark.parametrize("L", [2, 3, 5, 7])
def test_nested_collisions_matches_per_pixel_definition(L):
    """``_nested_collisions``: no pixel collides at a level and not at the next one."""
    rng = np.random.default_rng(L)
    for trial in range(30):
        depth = rng.random((9, 11))
        tips = np.sort(rng.random(L))
        collisions = [depth < t for t in tips]  # nested by construction
        if trial % 2:  # break the nesting at one pixel of one level (or not, by chance)
            lv = int(rng.integers(0, L - 1))
            r, c = int(rng.integers(0, 9)), int(rng.integers(0, 11))
            collisions[lv][r, c] = True
            collisions[lv + 1][r, c] = bool(rng.integers(0, 2))
        contacts = [rng.random((9, 11)) < 0.3 for _ in range(L)]
        codes = encode_levels(contacts, collisions)
        want = all(
            not (collisions[lv][r, c] and not collisions[lv + 1][r, c])
            for lv in range(L - 1)
            for r in range(9)
            for c in range(11)
        )
        assert _engine._nested_collisions(codes, L) == want


def test_scorer_shares_only_large_maps(monkeypatch):
    """The scorer passes its ``threads`` to the engine only for large maps (the mean contact box
    of its heights grown by the template's reach), and the candidates are the same."""
    from gentlegrasp import CameraIntrinsics, Frame
    from gentlegrasp_fge import FGEOptions, FGEScorer, _scorer

    H, W = 120, 160
    depth = np.full((H, W), 0.5, np.float32)
    depth[40:70, 50:120] = 0.44  # one box, 30 x 70 pixels
    frame = Frame(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=depth,
        intrinsics=CameraIntrinsics(W, H, 120.0, 120.0, (W - 1) / 2, (H - 1) / 2),
        T_world_cam=np.eye(4),
    )
    gripper = GripperSpec()
    seen = []
    real = _engine.evaluate
    monkeypatch.setattr(
        _scorer, "evaluate", lambda *a, **k: seen.append(k["threads"]) or real(*a, **k)
    )
    one = FGEScorer(FGEOptions()).score(frame, None, gripper)
    assert one
    scorer = FGEScorer(FGEOptions(threads=2))
    prep = scorer.prepare(frame, None, gripper)
    T = prep.levels[0].templates
    ones = np.argwhere(prep.contacts[0])
    (r0, c0), (r1, c1) = ones.min(axis=0), ones.max(axis=0)
    points = (r1 - r0 + 1 + 2 * T.reach) * (c1 - c0 + 1 + 2 * T.reach)
    for limit, want in ((points, 2), (points + 1, 1)):  # at the limit: shared
        monkeypatch.setattr(_scorer, "THREADS_MIN_MAP_POINTS", limit)
        seen.clear()
        got = scorer.score(frame, None, gripper)
        assert seen == [want]
        assert [(c.row, c.col, c.angle, c.score) for c in got] == [
            (c.row, c.col, c.angle, c.score) for c in one
        ]
