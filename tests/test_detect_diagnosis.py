"""detect's no-grasp diagnosis (review 16 D1): bounded against the scoring, and best-effort."""

from __future__ import annotations

import json

import cv2
import numpy as np
from _cli_helpers import run_with_detect


def _ridges(path, size=1000):
    """A noisy table at 600 mm with 60 mm ridges 200 px wide and 5-10 px gaps: no grasp (the
    opening is narrower than the ridges, the fingers wider than the gaps)."""
    rng = np.random.default_rng(0)
    d = 600 + rng.integers(-1, 2, (size, size))
    x, k = 0, 0
    while x < size:
        d[:, x : x + 200] -= 60
        x += 200 + (5, 10)[k % 2]
        k += 1
    cv2.imwrite(str(path), d.astype(np.uint16))
    return path


def test_the_diagnosis_of_a_large_frame_asks_the_engine_on_a_grid_first(tmp_path, monkeypatch):
    """With the collisions lifted nearly every centre is valid, and asking the engine at every
    centre cost 10-25x the scoring's time and memory on large frames (bad_alloc at 1000 x 1000,
    28 heights). The lifted questions go to a grid of at most _DIAGNOSIS_CENTRES centres first.
    Counted, not timed (the time is measured by hand in docs/fge.md §8)."""
    import gentlegrasp_fge._detect as D
    import gentlegrasp_fge._engine as E

    depth = _ridges(tmp_path / "ridges.png")
    real, asked = E.evaluate, []

    def counting(*a, centres=None, **k):  # the diagnosis's engine (the scorer has its own)
        asked.append(None if centres is None else int(centres.sum()))
        return real(*a, centres=centres, **k)

    monkeypatch.setattr(E, "evaluate", counting)
    doc = D.run_detect(out=tmp_path / "b", depth=depth, px_per_m=300.0, threads=1)
    assert doc["candidates"] == [] and doc["no_grasp_reason"], doc.get("no_grasp_reason")
    assert asked and asked[0] is None, asked  # first as the scoring: every centre, real images
    lifted = asked[1:]
    assert lifted and all(n is not None and n <= D._DIAGNOSIS_CENTRES for n in lifted), asked


def test_a_failing_diagnosis_gives_the_generic_line_and_every_file(tmp_path, capsys, monkeypatch):
    import gentlegrasp_fge._engine as E

    depth = _ridges(tmp_path / "ridges.png")
    calls = []

    def evaluate(*a, **k):  # the diagnosis asks the engine (the scorer has its own import)
        calls.append(1)
        raise cv2.error("std::bad_alloc")

    monkeypatch.setattr(E, "evaluate", evaluate)
    out = tmp_path / "o"
    code, stdout, err = run_with_detect(
        ["detect", "--depth", depth, "--px-per-m", "300", "--out", out], monkeypatch, capsys
    )
    assert code == 0, err
    assert calls and "Traceback" not in err
    assert "scorer 'fge' returned none" in stdout
    assert (out / "grasps.png").is_file()
    assert json.loads((out / "candidates.json").read_text())["candidates"] == []


def test_items_covering_the_image_are_not_blamed_on_the_heights_units(
    tmp_path, capsys, monkeypatch
):
    """Review 16 D3: 96 % of the image under 200 px ridges, the automatic height: the reason is
    the opening / the gaps, not "--heights are millimetres"."""
    depth = _ridges(tmp_path / "ridges.png", 420)
    code, stdout, err = run_with_detect(
        ["detect", "--depth", depth, "--px-per-m", "300", "--out", tmp_path / "o"],
        monkeypatch,
        capsys,
    )
    assert code == 0, err
    assert "no grasp found" in stdout and "narrower than the items" in stdout, stdout
    assert "millimetres" not in stdout


def test_a_long_heights_value_is_cut_short_in_its_error():
    """Review 16 D8: the error line repeated the whole value (6.9 MB for a million values)."""
    import pytest

    from gentlegrasp.errors import UserError
    from gentlegrasp_fge._detect import parse_heights

    value = ",".join(str(i) for i in range(1, 100001))
    with pytest.raises(UserError) as e:
        parse_heights(value)
    msg = str(e.value)
    assert "at most 10000 mm" in msg and len(msg) < 600, len(msg)
    assert f"({len(repr(value))} characters)" in msg
    with pytest.raises(UserError, match=r"--heights '10,x': expected"):
        parse_heights("10,x")  # a short value is shown whole
