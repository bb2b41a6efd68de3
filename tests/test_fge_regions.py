"""The regions the pruned evaluation (``_engine.evaluate``) searches must hold every valid point.

Phase 1 crops each orientation to the contact's extent on its lattice plus the contact
template's reach (``g`` rows, ``h`` columns) and each map to its contact's bounding box plus
the same margins. A grasp whose template touches the contact only with its first row and first
column lies exactly on those margins; these hand-built scenes make such a grasp the unique
answer (the lattice-order tie break), so a margin cut by one row or column returns another one.

One orientation (the identity lattice: lattice point ``(li, lj)`` samples pixel
``(H // 2 + li, W // 2 + lj)``), contact template 7 x 21 cells (``g = 3``, ``h = 10``), fingers
2 cells thick, stiffness 1 everywhere, so the G_st score is ``A_t / 147``.

Mutations this file catches (checked by hand): the orientation box without its ``g``-row or
``h``-column margin before the contact, the map region with ``g`` rows or ``h`` columns of view
margin instead of ``2 g`` / ``2 h``.
"""

from __future__ import annotations

import numpy as np
import pytest

from gentlegrasp_fge import HandTemplates, LevelSpec, encode_levels, evaluate, quantize_stiffness

H, W = 40, 120
T = HandTemplates(10, 3, 2, 1, px_per_m=1000.0, opening=21 / 1000.0)  # h=10, g=3, t=2
STIFF = quantize_stiffness(np.ones((H, W)))


@pytest.mark.parametrize("row,col0,length", [(20, 50, 5), (6, 30, 7), (33, 80, 1)])
@pytest.mark.parametrize("kind", ["g_st", "mean_stiffness"])
def test_the_first_grasp_touching_a_short_bar_is_on_the_margin(row, col0, length, kind):
    """A bar of ``length`` pixels on one row, shorter than the opening: the valid grasps are
    those whose template covers all of it (a finger on it collides: rows ``row - 3 .. row + 3``,
    columns ``col0 + length - 1 - 10 .. col0 + 10``), all scoring the same (G_st ``length / 147``,
    mean of stiffness 1), so the first in lattice order, at row ``row - g`` and column
    ``col0 + length - 1 - h``, wins; it must also be the answer of the full maps."""
    contact = np.zeros((H, W), bool)
    contact[row, col0 : col0 + length] = True
    codes = encode_levels([contact], [contact])
    levels = [LevelSpec(T, min_contact_px=1)]
    got, _ = evaluate(codes, levels, kind=kind, stiffness_q=STIFF, top_k=1)
    want, _ = evaluate(codes, levels, kind=kind, stiffness_q=STIFF, top_k=1, keep_maps=True)
    assert [(p.row, p.col) for p in got] == [(row - 3, col0 + length - 1 - 10)]
    assert [(p.row, p.col, p.score) for p in got] == [(p.row, p.col, p.score) for p in want]
    if kind == "g_st":
        assert got[0].score == pytest.approx(length / 147, abs=1e-12)
    else:
        assert got[0].score == 1.0


@pytest.mark.parametrize("where", [(6, 8), (6, 0), (0, 8), (12, 16)])
def test_one_cell_templates_keep_the_whole_box(where):
    """A template of one lattice cell (h = g = 0: an opening under 2 px) takes the uncropped
    boxes: the pruned top-k equals the full maps' for a single contact pixel anywhere, also
    at the border (the contact-cropped boxes once returned points without any contact)."""
    con = np.zeros((13, 17), bool)
    con[where] = True
    codes = encode_levels([con], [np.zeros_like(con)])
    lv = [LevelSpec(HandTemplates(0, 0, 2, 1, 1000.0, 1e-3))]
    full, _ = evaluate(codes, lv, top_k=3, outside_collision=False, keep_maps=True)
    got, _ = evaluate(codes, lv, top_k=3, outside_collision=False)
    assert [(p.li, p.lj, p.score) for p in got] == [(p.li, p.lj, p.score) for p in full]
    assert len(full) == 1
