"""Hand-built scenes for the early stop of the pruned top-k evaluation (``_engine.evaluate``).

One orientation (the identity lattice: lattice point ``(li, lj)`` samples pixel
``(H // 2 + li, W // 2 + lj)``), no collision pixels, stiffness 1 everywhere, so the G_st score
of a grasp is exactly ``A_t / |T_t|`` and a map's bound (largest A_t over its valid points) is
exactly its best score. Contact template 3 x 21 cells (63).

Height 1 ("A") holds a 3 x 23 bar (score 63/63 at three centres) and a second bar whose best
score is ``a / 63``; height 0 ("B") holds one bar whose best score is ``b / 63``, elsewhere. A's
bound is larger, so A is scored first; after it the picks are (bar 1, A's second bar) and the
next map's bound is ``b / 63``. With top-k = 2 the right answer is (bar 1, B's bar) whenever
``b > a`` (B scores more, though A's pick is within 3 % of its bound) or ``b == a`` (an exact
tie: B's lower height ranks first). Expected picks are written down from the construction.

Mutations this file catches (checked by hand): stopping at picks >= 0.97 x the next bound (with
the NMS floor loosened alike), dropping the tie clause (``p.score >= nxt``), and skipping maps
whose bound only equals the pool's bound (``ub > bound``). On 2 threads A and B are scored in
one wave, so those cases only check the result, not the stop rule.

A third scene (heights 0, 1, 2) pins the order the tie clause relies on: maps of one bound
scored lowest height first. Ordering them ``(-ub, -level, k)`` instead stops with a tied pick
of height 1 before height 0's equal candidate is scored (1 thread; checked by hand).
"""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp_fge import HandTemplates, LevelSpec, encode_levels, evaluate, quantize_stiffness

H, W = 40, 120
T = HandTemplates(10, 1, 2, 1, px_per_m=1000.0, opening=21 / 1000.0)  # h=10, g=1, t=2, K=1
AREA = 3 * 21


def _bar(img: np.ndarray, row: int, col0: int, length: int, missing: int) -> None:
    """Rows ``row-1..row+1``, columns ``col0..col0+length-1``, minus ``missing`` pixels of the
    middle row taken from its centre outwards (so the best centre stays the bar's middle)."""
    img[row - 1 : row + 2, col0 : col0 + length] = True
    mid = col0 + length // 2
    for i in range(missing):
        img[row, mid + (i + 1) // 2 * (1 if i % 2 else -1)] = False


def _scene(a: int, b: int):
    """Codes for heights 0 (B: one bar of best A_t ``b``) and 1 (A: a full bar, a bar of best
    A_t ``a``), and the pixels (row, col) of the three expected centres."""
    t0 = np.zeros((H, W), bool)
    t1 = np.zeros((H, W), bool)
    _bar(t1, 8, 10, 23, 0)  # centres at columns 20, 21, 22 score 63 (the first wins ties)
    _bar(t1, 30, 10, 21, AREA - a)  # centre column 20
    _bar(t0, 20, 80, 21, AREA - b)  # centre column 90
    none = np.zeros((H, W), bool)
    codes = encode_levels([t0, t1], [none, none])
    return codes, {"bar1": (8, 20), "A2": (30, 20), "B": (20, 90)}


LEVELS = [LevelSpec(T, min_contact_px=1), LevelSpec(T, min_contact_px=1)]
STIFF = quantize_stiffness(np.ones((H, W)))


def _two_picks(codes, levels, threads):
    """The engine's two best G_st picks (NMS radius 6 px) and its stats."""
    stats: dict = {}
    got, _ = evaluate(
        codes,
        levels,
        kind="g_st",
        stiffness_q=STIFF,
        top_k=2,
        nms_radius_px=6.0,
        threads=threads,
        stats=stats,
    )
    return got, stats


@pytest.mark.parametrize("a,b", [(61, 62), (62, 62), (60, 61)])
@pytest.mark.parametrize("threads", [1, 2])
def test_a_later_map_that_beats_or_ties_the_picks_wins(a, b, threads):
    """The map scored last (lower bound) must replace a pick within 3 % of its bound (b > a)
    and an exactly tied pick of a higher height (b == a); a loosened stop rule (picks >= 0.97
    x the next bound) or a dropped tie clause returns A's second bar instead of B's bar."""
    codes, at = _scene(a, b)
    assert a / b >= 0.97  # the loosened rule would stop before B
    got, stats = _two_picks(codes, LEVELS, threads)
    assert [(p.level, (p.row, p.col)) for p in got] == [(1, at["bar1"]), (0, at["B"])]
    assert got[0].score == 1.0
    assert got[1].score == pytest.approx(b / AREA, abs=1e-12)
    assert stats["maps"] == 2 and stats["exact"] == 2  # B really came after A
    # the full maps give the same picks (every point scored, no early stop)
    want, _ = evaluate(
        codes, LEVELS, kind="g_st", stiffness_q=STIFF, top_k=2, nms_radius_px=6.0, keep_maps=True
    )
    assert [(p.level, p.row, p.col, p.score) for p in got] == [
        (p.level, p.row, p.col, p.score) for p in want
    ]


def test_a_later_map_below_the_picks_changes_nothing():
    """Control: with B's best below A's second bar, the picks are A's two bars."""
    codes, at = _scene(62, 58)
    got, _ = evaluate(codes, LEVELS, kind="g_st", stiffness_q=STIFF, top_k=2, nms_radius_px=6.0)
    assert [(p.level, (p.row, p.col)) for p in got] == [(1, at["bar1"]), (1, at["A2"])]
    assert got[1].score == pytest.approx(62 / AREA, abs=1e-12)


def _three_level_scene(tie: int):
    """Heights 0, 1 and 2 (the same template): height 1 holds a full bar (63) and a bar of best
    A_t ``tie``, heights 0 and 2 one bar each of best A_t ``tie``, all far apart. Height 1's bound
    (63) is the largest; heights 0 and 2 share the bound ``tie / 63``."""
    t = [np.zeros((H, W), bool) for _ in range(3)]
    _bar(t[1], 8, 10, 23, 0)  # centres 20-22 score 63 (the first wins ties)
    _bar(t[1], 30, 10, 21, AREA - tie)  # centre column 20
    _bar(t[0], 20, 80, 21, AREA - tie)  # centre column 90
    _bar(t[2], 8, 80, 21, AREA - tie)  # centre column 90
    none = np.zeros((H, W), bool)
    codes = encode_levels(t, [none] * 3)
    return codes, {"bar1": (8, 20), "A2": (30, 20), "L0": (20, 90), "L2": (8, 90)}


@pytest.mark.parametrize("threads", [1, 2])
def test_maps_at_one_bound_are_scored_lowest_height_first(threads):
    """Three scores tie at ``62 / 63``: height 1's second bar, height 0's bar and height 2's bar.
    The documented tie order (lower height first) makes the answer (height 1's full bar, height
    0's bar), written down from the construction.

    The early stop's tie clause compares a tied pick with the first map left only, which is
    sound only if maps of one bound come lowest height first. After height 1 (bound 1) the next
    bound is 62 / 63, and the first map left must be height 0: its bar then replaces height 1's
    tied bar, and the search stops before height 2 (which can no longer win). Had height 2 come
    first at that bound (maps ordered ``(-ub, -level, k)``), height 1's tied pick would rank
    before it and the search would stop with height 1's bar, never scoring height 0.
    With one orientation this needs a pick from a map of a larger bound: if every map had the
    same bound, each tied pick would come from a higher height than the first map left."""
    codes, at = _three_level_scene(62)
    levels = [LevelSpec(T, min_contact_px=1)] * 3
    got, stats = _two_picks(codes, levels, threads)
    assert [(p.level, (p.row, p.col)) for p in got] == [(1, at["bar1"]), (0, at["L0"])]
    assert got[0].score == 1.0
    assert got[1].score == pytest.approx(62 / AREA, abs=1e-12)
    assert stats["maps"] == 3
    if threads == 1:  # height 2 (a tie that ranks last) is never scored
        assert stats["exact"] == 2 and stats["stopped_early"]
    want, _ = evaluate(
        codes, levels, kind="g_st", stiffness_q=STIFF, top_k=2, nms_radius_px=6.0, keep_maps=True
    )
    assert [(p.level, p.row, p.col, p.score) for p in got] == [
        (p.level, p.row, p.col, p.score) for p in want
    ]
