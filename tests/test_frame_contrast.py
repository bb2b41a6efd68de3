"""``benchmarks/frame_contrast.py``: the boxes' edge-frame contrast of a stiffness map, against a
hand computation on a synthetic split; its refusal of a split without boxes."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
from _cli_helpers import benchmark_script

ROOT = Path(__file__).resolve().parents[1]
N = 64


def _script(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """benchmarks/frame_contrast.py in a subprocess, this checkout's code on its path."""
    return benchmark_script("frame_contrast.py", argv)


def _split(root: Path, items: list[tuple[str, np.ndarray]]) -> Path:
    """One N x N scene: (item name, stiffness on its pixels, 0 off it); labels 1.. in order."""
    from PIL import Image

    d = root / "samples" / "000000"
    d.mkdir(parents=True)
    (root / "dataset.json").write_text("{}")
    s = np.zeros((N, N), np.uint8)
    seg = np.zeros((N, N), np.uint8)
    for k, (_, m) in enumerate(items):
        s[m > 0] = m[m > 0]
        seg[m > 0] = k + 1
    Image.fromarray(s).save(d / "stiffness.png")
    Image.fromarray(seg).save(d / "seg.png")
    (d / "meta.json").write_text(json.dumps({"items": [{"name": n} for n, _ in items]}))
    return root


def _square(top: int, side: int, by_offset: dict[range, int]) -> np.ndarray:
    """A side x side square at (top, top) whose pixel k rows / columns in from its nearest side
    (k = 0 on the outline: 1 px from the outside) has stiffness ``by_offset[range holding k]``."""
    m = np.zeros((N, N), np.uint8)
    r = np.arange(side)
    k = np.minimum.outer(np.minimum(r, side - 1 - r), np.minimum(r, side - 1 - r))
    block = np.zeros((side, side), np.uint8)
    for rg, v in by_offset.items():
        block[(k >= rg.start) & (k < rg.stop)] = v
    m[top : top + side, top : top + side] = block
    return m


def test_frame_contrast_matches_a_hand_computation(tmp_path: Path) -> None:
    cat = tmp_path / "cat.yaml"
    cat.write_text(
        "items:\n  - {name: b1, category: box}\n  - {name: b2, category: box}\n"
        "  - {name: t1, category: bottle}\n"
    )
    # b1: 40 x 40; 1-4 px inside (offsets 0-3) 200, 5-12 px 150, 13-20 px (offsets 12-19) 100
    # -> contrast 200 - 100 = 100. The bottle (a frame of 250 on 10) would change it if it were
    # counted; b2 (15 x 15: no pixel more than 8 px inside) has no inner ring and is skipped.
    b1 = _square(2, 40, {range(0, 4): 200, range(4, 12): 150, range(12, 20): 100})
    t1 = np.zeros((N, N), np.uint8)
    t1[44:64, 44:64] = _square(0, 20, {range(0, 4): 250, range(4, 10): 10})[:20, :20]
    b2 = np.zeros((N, N), np.uint8)
    b2[46:61, 2:17] = 90
    b2[46, 2:17] = 250
    data = _split(tmp_path / "d", [("b1", b1), ("t1", t1), ("b2", b2)])
    out = tmp_path / "f.json"
    r = _script(["--data", str(data), "--catalog", str(cat), "--out", str(out)])
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["boxes"] == 1
    assert abs(res["ground truth"] - 100.0) < 1e-9
    assert "| ground truth | 100.0 |" in r.stdout


def test_frame_contrast_refuses_a_split_without_boxes(tmp_path: Path) -> None:
    cat = tmp_path / "cat.yaml"
    cat.write_text("items:\n  - {name: t1, category: bottle}\n")
    data = _split(tmp_path / "d", [("t1", _square(2, 40, {range(0, 20): 120}))])
    r = _script(["--data", str(data), "--catalog", str(cat)])
    assert r.returncode == 2
    assert "no box with pixels more than 12 px inside" in r.stderr
    assert r.stderr.count("\n") == 1
