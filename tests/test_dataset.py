"""The dataset generator: complete samples only, resumable after SIGKILL, same data as an
uninterrupted run, and careful with existing folders."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gentlegrasp.dataset import (
    SAMPLE_FILES,
    GenerateArgs,
    export_aligned,
    generate,
    iter_samples,
    load_sample,
    scene_seed,
)
from gentlegrasp.errors import UserError

ARGS = [
    "--backend",
    "pybullet",
    "--split",
    "train",
    "--size",
    "48",
    "--mode",
    "mixed",
    "--items-per-scene",
    "2",
]


def _gen(out: Path, scenes: int, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "gentlegrasp.cli",
        "generate",
        *ARGS,
        "--scenes",
        str(scenes),
        "--out",
        str(out),
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.mark.slow
def test_sigkill_then_rerun_gives_the_uninterrupted_dataset(tmp_path):
    n = 6
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    assert _gen(ref, n).wait(timeout=300) == 0
    proc = _gen(cut, n)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((cut / "samples").glob("[0-9]*"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = list((cut / "samples").glob("[0-9]*"))
    assert 0 < len(done) < n, "kill should land mid-run"
    for d in done:  # whatever survived a SIGKILL is complete
        assert all((d / f).is_file() for f in SAMPLE_FILES)
    assert _gen(cut, n, "--workers", "2").wait(timeout=300) == 0
    a, b = _tree(ref), _tree(cut)
    assert sorted(a) == sorted(b)
    assert not any(".tmp" in k for k in b)
    for k in a:
        assert a[k] == b[k], f"{k} differs after resume"


def test_sample_content(tmp_path):
    out = tmp_path / "d"
    info = generate(
        GenerateArgs("pybullet", "unknown", 2, seed=3, size=48, mode="table"), out, progress=False
    )
    assert info["format"] == "gentlegrasp.dataset/1" and info["intrinsics"]["width"] == 48
    samples = list(iter_samples(out))
    assert [s.name for s in samples] == ["000000", "000001"]
    s = load_sample(samples[0])
    assert s["rgb"].shape == (48, 48, 3) and s["rgb"].dtype == np.uint8
    items = s["segmentation"] > 0
    assert items.any()
    # stiffness is on items only, in the 10 tones; depth is metres with the item nearer than the table
    st = s["stiffness"][items]
    assert st.min() > 0 and np.all(s["stiffness"][~items] == 0)
    tones = np.round(st * 255)
    assert np.all(np.isin(tones, np.round(np.arange(1, 11) / 10 * 255)))
    assert np.nanmedian(s["depth"][items]) < np.nanmedian(s["depth"][~items])
    meta = s["meta"]
    assert meta["seed"] == scene_seed(3, 0) and meta["items"][0]["name"] in (
        "flask_bottle",
        "lotion_bottle",
        "vitamin_bottle",
        "big_water_bottle",
        "gift_box",
        "snack_box",
        "soap_box",
    )
    a = export_aligned(out, input="depth")
    from gentlegrasp.io import read_png

    ab = read_png(a / "000000.png")
    assert ab.shape == (48, 96, 3)
    assert np.array_equal(ab[:, 48:, 0], (s["stiffness"] * 255).round().astype(np.uint8))


def test_refuses_foreign_and_mismatched_folders(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="refusing to write into a folder with foreign files"):
        generate(GenerateArgs("pybullet", "train", 1, size=32), foreign, progress=False)
    assert (foreign / "notes.txt").read_text() == "mine"
    out = tmp_path / "d"
    generate(GenerateArgs("pybullet", "train", 1, size=32, mode="table"), out, progress=False)
    with pytest.raises(UserError, match=r"other arguments \(seed: folder has 0, command asks 5\)"):
        generate(
            GenerateArgs("pybullet", "train", 1, seed=5, size=32, mode="table"), out, progress=False
        )
    (out / "extra.bin").write_bytes(b"x")
    with pytest.raises(UserError, match="foreign files next to the dataset: extra.bin"):
        generate(GenerateArgs("pybullet", "train", 2, size=32, mode="table"), out, progress=False)


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(scenes=0), "--scenes: expected >= 1, got 0"),
        (dict(backend="bulletpy"), "unknown backend 'bulletpy'; did you mean 'pybullet'"),
        (dict(size=4), "--size: expected 16-2048"),
    ],
)
def test_bad_arguments(tmp_path, kw, msg):
    args = dict(backend="pybullet", split="train", scenes=1, size=32)
    args.update(kw)
    with pytest.raises(UserError) as e:
        generate(GenerateArgs(**args), tmp_path / "x", progress=False)
    assert msg in str(e.value)


def test_cli_reports_user_errors_with_status_2(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gentlegrasp.cli",
            "generate",
            "--backend",
            "nope",
            "--scenes",
            "1",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        env={**os.environ},
        timeout=120,
    )
    assert (
        r.returncode == 2 and "unknown backend 'nope'" in r.stderr and "Traceback" not in r.stderr
    )
