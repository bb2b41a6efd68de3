"""``gentlegrasp detect --estimator NAME`` (issue 15 item 3): the estimator is built by name
through the core registry, runs its own preprocessing on the user's raw depth, and its map is
written beside the candidates; plus the README's detect line on the shipped sample."""

from __future__ import annotations

import ast
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from _cli_helpers import detect_candidates, run_with_detect

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "real"


BASE = ["detect", "--depth", DATA / "depth_000.png", "--intrinsics", DATA / "intrinsics.json"]


def test_pix2stiffness_on_a_recorded_depth_png(tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    code, stdout, err = run_with_detect(
        BASE + ["--estimator", "pix2stiffness", "--scorer", "stiffness_fge", "--out", out],
        monkeypatch,
        capsys,
    )
    assert code == 0, stdout + err
    assert sorted(p.name for p in out.iterdir()) == [
        "candidates.json",
        "grasps.png",
        "stiffness.npy",
        "stiffness.png",
    ]
    # the closing line names every file written (review 22: it left out stiffness.*)
    assert stdout.splitlines()[-1] == (
        f"wrote {out / 'candidates.json'}, {out / 'grasps.png'}, {out / 'stiffness.png'} and "
        f"{out / 'stiffness.npy'}"
    )
    S = np.load(out / "stiffness.npy", allow_pickle=False)
    png = cv2.imread(str(out / "stiffness.png"), cv2.IMREAD_UNCHANGED)
    assert S.shape == png.shape == (240, 320) and S.dtype == np.float32
    assert np.array_equal(png, np.rint(S * 255).astype(np.uint8))
    # the simulator's segmentation of this render (saved beside it) tells item from background;
    # raw depth fed to the network without the checkpoint's preprocessing gives no such split
    seg = np.load(DATA / "truth_000.npz")["segmentation"] > 0
    ring = cv2.dilate(seg.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    assert np.median(S[seg]) > 0.2 and (S[seg] > 0.05).mean() > 0.9
    assert np.percentile(S[~ring], 99) < 0.05
    doc = json.loads((out / "candidates.json").read_text())
    assert doc["estimator"] == "pix2stiffness" and doc["stiffness_source"] == "pix2stiffness"
    assert doc["candidates"] and all("mean_stiffness" in c["info"] for c in doc["candidates"])


def test_any_registered_estimator_and_the_scorer_sees_its_map(tmp_path, monkeypatch, capsys):
    out = tmp_path / "c"
    code, _, err = run_with_detect(
        BASE + ["--estimator", "constant", "--scorer", "stiffness_fge", "--out", out],
        monkeypatch,
        capsys,
    )
    assert code == 0, err
    assert np.all(np.load(out / "stiffness.npy") == np.float32(0.5))
    doc = json.loads((out / "candidates.json").read_text())
    assert doc["candidates"][0]["info"]["mean_stiffness"] == pytest.approx(0.5)


def test_the_checkpoint_an_estimator_file_sets_is_recorded(tmp_path, monkeypatch, capsys):
    """Review 19 D6: ``--estimator FILE.yaml`` whose file sets ``checkpoint`` wrote
    ``"checkpoint": null`` (read as the shipped weights); the checkpoint read is recorded now
    (absolute, as the estimator opens it), as ``--checkpoint``'s is; none for the default."""
    import shutil

    from gentlegrasp_pix2pix._estimator import DEFAULT_CHECKPOINT

    (tmp_path / "ck").mkdir()
    shutil.copy(DEFAULT_CHECKPOINT, tmp_path / "ck" / "model.safetensors")
    shutil.copy(DEFAULT_CHECKPOINT.with_suffix(".json"), tmp_path / "ck" / "model.json")
    (tmp_path / "p2s.yaml").write_text("type: pix2stiffness\ncheckpoint: ck\n")
    monkeypatch.chdir(tmp_path)
    cases = [
        (["--estimator", "p2s.yaml"], str(tmp_path / "ck")),
        (["--estimator", "pix2stiffness", "--checkpoint", "ck"], str(tmp_path / "ck")),
        (["--estimator", "pix2stiffness"], None),
    ]
    for i, (extra, want) in enumerate(cases):
        doc = detect_candidates(BASE + extra, tmp_path / f"o{i}", monkeypatch, capsys)
        assert doc["checkpoint"] == want, extra


@pytest.mark.parametrize(
    "extra, names",
    [
        (["--estimator", "pix2stifness"], ["--estimator", "pix2stifness", "pix2stiffness"]),
        (["--estimator", "constant", "--checkpoint", "x.safetensors"], ["takes no checkpoint"]),
        (["--estimator", "pix2stiffness", "--checkpoint", "nope.safetensors"], ["not found"]),
        (["--checkpoint", "x.safetensors"], ["--checkpoint needs --estimator"]),
        (["--estimator", "ground_truth"], ["ground_truth", "ground-truth stiffness"]),
        (
            ["--estimator", "constant", "--stiffness", str(DATA / "depth_000.png")],
            ["--stiffness", "--estimator", "not both"],
        ),
        (["--rgb", "{t}/small.png"], ["--rgb", "10x10 differs from the depth image 320x240"]),
        (
            ["--estimator", "pix2stiffness", "--checkpoint", "{t}/bad.safetensors"],
            ["bad.safetensors"],
        ),
    ],
)
def test_bad_estimator_input(tmp_path, monkeypatch, capsys, extra, names):
    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((10, 10, 3), np.uint8))
    (tmp_path / "bad.safetensors").write_bytes(b"not a checkpoint")
    extra = [e.format(t=tmp_path) for e in extra]
    out = tmp_path / "o"
    code, stdout, err = run_with_detect(BASE + extra + ["--out", out], monkeypatch, capsys)
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, stdout + err
    for n in names:
        assert n in lines[0], lines[0]
    assert not out.exists()


def test_npy_metres_and_png_millimetres_give_the_same_grasps(tmp_path, monkeypatch, capsys):
    mm = cv2.imread(str(DATA / "depth_000.png"), cv2.IMREAD_UNCHANGED)
    np.save(tmp_path / "d.npy", np.where(mm > 0, mm / 1000.0, np.nan).astype(np.float32))
    cv2.imwrite(str(tmp_path / "d3.png"), np.repeat(mm[..., None], 3, axis=2))
    docs = []
    for src in (DATA / "depth_000.png", tmp_path / "d.npy", tmp_path / "d3.png"):
        out = tmp_path / src.stem
        code, stdout, err = run_with_detect(
            ["detect", "--depth", src, "--intrinsics", DATA / "intrinsics.json", "--inpaint"]
            + ["--out", out],
            monkeypatch,
            capsys,
        )
        assert code == 0, err
        # no estimator: the two files, both named
        assert (
            stdout.splitlines()[-1] == f"wrote {out / 'candidates.json'} and {out / 'grasps.png'}"
        )
        docs.append(json.loads((tmp_path / src.stem / "candidates.json").read_text()))
    key = [[(c["row"], c["col"], round(c["angle_deg"], 6)) for c in d["candidates"]] for d in docs]
    assert key[0] == key[1] == key[2] and key[0]


def test_readme_detect_line_runs_as_written(tmp_path):
    """The README's `gentlegrasp detect ...` line, run from the repository root."""
    readme = (REPO / "README.md").read_text()
    lines = [ln for ln in readme.splitlines() if ln.startswith("gentlegrasp detect ")]
    assert lines, "README has no detect line"
    args = shlex.split(lines[0].split("#")[0])
    i = args.index("--out")
    args[i + 1] = str(tmp_path / "readme")
    env_path = ":".join(str(REPO / p) for p in _SRC)
    r = subprocess.run(
        [sys.executable, "-m", "gentlegrasp.cli", *args[1:]],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "readme" / "candidates.json").is_file()


_SRC = (
    "core",
    "plugins/stiffness_pix2pix",
    "plugins/grasp_fge",
    "plugins/backend_pybullet",
    "plugins/backend_mujoco",
)


def test_no_plugin_imports_another():
    """The FGE plugin reaches pix2stiffness through the registry only."""
    pkgs = {
        "gentlegrasp_pix2pix": "plugins/stiffness_pix2pix",
        "gentlegrasp_fge": "plugins/grasp_fge",
        "gentlegrasp_pybullet": "plugins/backend_pybullet",
        "gentlegrasp_mujoco": "plugins/backend_mujoco",
    }
    for pkg, root in pkgs.items():
        for py in (REPO / root / pkg).rglob("*.py"):
            tree = ast.parse(py.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names = [node.module]
                for n in names:
                    top = n.split(".")[0]
                    assert top == pkg or top not in pkgs, f"{py} imports {n}"
            assert not re.search(
                r"import_module\(\s*['\"]gentlegrasp_(?!" + pkg[12:] + ")", py.read_text()
            )
