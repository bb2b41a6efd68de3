"""``benchmarks/stiffness_bounds.py``: oracle stiffness maps that bound the item-pixel RMSE a
depth-only model can reach (issue 10 item 4), against hand computations; its bad arguments."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import benchmark_script

ROOT = Path(__file__).resolve().parents[1]


def _bounds_script(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """benchmarks/stiffness_bounds.py in a subprocess, this checkout's code on its path."""
    return benchmark_script("stiffness_bounds.py", argv)


def _write_split(root: Path, scenes: list[list[tuple[str, np.ndarray]]]) -> Path:
    """A dataset folder of 8 x 8 scenes, each a list of (item name, stiffness on its pixels
    (8, 8) uint8 with 0 off the item); labels 1.. in list order."""
    from PIL import Image

    (root / "samples").mkdir(parents=True)
    (root / "dataset.json").write_text("{}")
    for i, items in enumerate(scenes):
        d = root / "samples" / f"{i:06d}"
        d.mkdir()
        s = np.zeros((8, 8), np.uint8)
        seg = np.zeros((8, 8), np.uint8)
        for k, (_, m) in enumerate(items):
            s[m > 0] = m[m > 0]
            seg[m > 0] = k + 1
        Image.fromarray(s).save(d / "stiffness.png")
        Image.fromarray(seg).save(d / "seg.png")
        (d / "meta.json").write_text(json.dumps({"items": [{"name": n} for n, _ in items]}))
    return root


def _patch(rows: slice, cols: slice, values: list[int]) -> np.ndarray:
    m = np.zeros((8, 8), np.uint8)
    block = m[rows, cols]
    block[...] = np.resize(np.array(values, np.uint8), block.shape)
    return m


def test_bounds_match_a_hand_computation(tmp_path: Path) -> None:
    cat = tmp_path / "cat.yaml"
    cat.write_text(
        "items:\n  - {name: b1, category: box}\n  - {name: b2, category: box}\n"
        "  - {name: t1, category: bottle}\n"
    )
    # train: box pixels 100 x 4 and 200 x 4 -> box mean 150; bottle 60 x 8 -> 60
    train = _write_split(
        tmp_path / "train",
        [
            [("b1", _patch(slice(0, 2), slice(0, 2), [100])), ("t1", _patch(slice(4, 6), slice(0, 4), [60]))],
            [("b2", _patch(slice(0, 2), slice(0, 2), [200]))],
        ],
    )  # fmt: skip
    # test: a box with pixels 120, 80, 120, 80 (mean 100) and a bottle 50, 70 (mean 60)
    test = _write_split(
        tmp_path / "test",
        [[("b2", _patch(slice(0, 2), slice(0, 2), [120, 80])),
          ("t1", _patch(slice(6, 7), slice(0, 2), [50, 70]))]],
    )  # fmt: skip
    out = tmp_path / "b.json"
    r = _bounds_script(
        ["--data", str(test), "--train-data", str(train), "--catalog", str(cat), "--out", str(out)]
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["train"]["class_means"] == {"bottle": 60.0, "box": 150.0}
    assert res["train"]["median"] == 80.0  # 8 x 60, 4 x 100, 4 x 200: middle pair 60 / 100
    rows = res["rows"]
    n = 6  # item pixels of the test scene
    # structure + class mean: box shifted 100 -> 150 (error 50 on 4 px), bottle 60 -> 60 (0)
    assert rows["structure + class mean (train)"]["rmse_items"] == pytest.approx(
        math.sqrt(4 * 50**2 / n)
    )
    # own mean: box 100 on 120/80 (error 20 x 4), bottle 60 on 50/70 (10 x 2)
    assert rows["own mean (oracle)"]["rmse_items"] == pytest.approx(
        math.sqrt((4 * 20**2 + 2 * 10**2) / n)
    )
    # class mean flat: box 150 on 120/80 (30, 70), bottle 60 (10)
    assert rows["class mean (train)"]["rmse_items"] == pytest.approx(
        math.sqrt((2 * 30**2 + 2 * 70**2 + 2 * 10**2) / n)
    )
    # global train mean (60*8 + 100*4 + 200*4) / 16 = 105: box 100 -> 105, bottle 60 -> 105
    assert rows["structure + global mean (train)"]["rmse_items"] == pytest.approx(
        math.sqrt((4 * 5**2 + 2 * 45**2) / n)
    )
    # the split's own class means: the structure is exact
    assert rows["structure + class mean (this split)"]["rmse_items"] == pytest.approx(0.0)
    # the constant: 80 on 120, 80, 120, 80, 50, 70
    assert rows["0.314 on true items (train median)"]["rmse_items"] == pytest.approx(
        math.sqrt((2 * 40**2 + 30**2 + 10**2) / n)
    )
    lo, hi = rows["own mean (oracle)"]["rmse_items_ci95"]  # one scene: no spread
    assert lo == pytest.approx(hi)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--data", "{missing}", "--train-data", "{missing}"], "not a dataset folder"),
        (["--data", "{empty}", "--train-data", "{empty}"], "no samples"),
        (["--data", "{empty}"], "the following arguments are required: --train-data"),
        (["--data", "{empty}", "--train-data", "{empty}", "--out", "{empty}"], "is a folder"),
    ],
)
def test_bounds_bad_arguments(tmp_path: Path, args: list[str], needle: str) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "dataset.json").write_text("{}")
    paths = {"missing": tmp_path / "missing", "empty": tmp_path / "empty"}
    argv = [a.format(**paths) for a in args]
    r = _bounds_script(argv)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "stiffness_bounds.py: error:" in lines[0] and needle in lines[0]
    assert "Traceback" not in r.stderr


def test_decompose_splits_item_error_into_level_and_within_item() -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from stiffness_bounds import decompose

    s = np.zeros((4, 4))
    s[0, :2] = [100, 140]  # item 1, mean 120
    s[2, :3] = [60, 60, 90]  # item 2, mean 70
    seg = np.zeros((4, 4), np.int64)
    seg[0, :2], seg[2, :3] = 1, 2
    pred = s.copy()
    pred[0, :2] = [130, 130]  # residual +30, -10: level +10, within +-20
    pred[2, :3] = [50, 50, 50]  # residual -10, -10, -40: level -20, within +10, +10, -20
    sc = {"s": s, "seg": seg, "cats": {1: "box", 2: "bottle"}}
    r = decompose([sc], [pred])
    assert r["level"] == pytest.approx(math.sqrt((2 * 10**2 + 3 * 20**2) / 5))
    assert r["within_item"] == pytest.approx(math.sqrt((2 * 20**2 + 2 * 10**2 + 20**2) / 5))
    assert r["rmse_items_labelled"] == pytest.approx(
        math.sqrt((30**2 + 10**2 + 10**2 + 10**2 + 40**2) / 5)
    )


def test_checkpoint_rows_match_evaluate(tmp_path: Path) -> None:
    """--checkpoint scores a model's maps: its item RMSE equals `evaluate stiffness`'s on the
    same split, and level**2 + within**2 adds up to it."""
    from test_pix2pix_train import write_dataset

    from gentlegrasp_pix2pix import TrainConfig, evaluate_checkpoint, train
    from gentlegrasp_pix2pix._config import model_config_from_preset

    data = write_dataset(tmp_path / "data", n=4)
    for d in sorted((data / "samples").iterdir()):  # name the two discs of each scene
        meta = json.loads((d / "meta.json").read_text())
        meta["items"] = [{"name": "b1"}, {"name": "t1"}]
        (d / "meta.json").write_text(json.dumps(meta))
    cat = tmp_path / "cat.yaml"
    cat.write_text("items:\n  - {name: b1, category: box}\n  - {name: t1, category: bottle}\n")
    cfg = TrainConfig(
        model=model_config_from_preset("tiny"), n_epochs=1, n_epochs_decay=0, batch_size=2,
        sample_images=0,
    )  # fmt: skip
    train(data, tmp_path / "run", cfg, device="cpu", progress=False, verbose=False)
    cfg2 = cfg.model_copy(update={"seed": 5})
    train(data, tmp_path / "run2", cfg2, device="cpu", progress=False, verbose=False)
    out = tmp_path / "b.json"
    r = _bounds_script(
        ["--data", str(data), "--train-data", str(data), "--catalog", str(cat),
         "--checkpoint", str(tmp_path / "run"), "--checkpoint", str(tmp_path / "run2"),
         "--out", str(out)]
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    models = json.loads(out.read_text())["models"]
    m, m2 = models[str(tmp_path / "run")], models[str(tmp_path / "run2")]
    assert "minus_first" not in m
    d = m2["minus_first"]
    assert d["rmse_items"] == pytest.approx(m2["rmse_items"] - m["rmse_items"], abs=1e-9)
    assert d["rmse"] == pytest.approx(m2["rmse"] - m["rmse"], abs=1e-9)
    assert d["rmse_items"] != 0.0
    lo, hi = d["rmse_items_ci95"]
    assert lo <= hi
    ev = evaluate_checkpoint(data, tmp_path / "run", device="cpu")["metrics"]
    assert m["rmse_items"] == pytest.approx(ev["rmse_items"], rel=1e-6)
    assert m["rmse_items_labelled"] == pytest.approx(m["rmse_items"], rel=1e-9)
    assert m["level"] ** 2 + m["within_item"] ** 2 == pytest.approx(m["rmse_items"] ** 2)
    assert m["level"] > 0 and m["within_item"] > 0


def test_it_uses_only_the_plugins_public_api() -> None:
    """--checkpoint imported the private ``gentlegrasp_pix2pix._evaluate._open_dataset``: each
    name the benchmark takes from the plugin is the package's own (in its ``__all__``), none
    comes from an underscore module or has an underscore itself."""
    import ast

    import gentlegrasp_pix2pix

    tree = ast.parse((ROOT / "benchmarks/stiffness_bounds.py").read_text(encoding="utf-8"))
    taken = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("gentlegrasp_"):
            assert node.module == "gentlegrasp_pix2pix", node.module
            taken += [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            assert not any(a.name.startswith("gentlegrasp_pix2pix.") for a in node.names)
    assert taken, "the --checkpoint path takes the estimator from the plugin"
    assert set(taken) <= set(gentlegrasp_pix2pix.__all__), set(taken) - set(
        gentlegrasp_pix2pix.__all__
    )
    for name in taken:
        assert getattr(gentlegrasp_pix2pix, name).__doc__, name  # documented where it is public
