"""`gentlegrasp train` refusing what would damage a run or a dataset, and bad input reported
in one line before torch is imported (a hostile CLI review): a finished run without its
checkpoint, --resume on a complete run, --out a dataset, inside --data or holding it, or a
foreign folder, --seed -1, malformed --config values, bad dataset.json fields and sample
files, torchrun's summary."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np
import pytest
from _cli_helpers import refused_before_torch
from test_pix2pix_hostile import _run, _tree, assert_one_line_error
from test_pix2pix_train import tiny_config, write_dataset

import gentlegrasp
import gentlegrasp.cli
from gentlegrasp.io import write_png
from gentlegrasp_pix2pix import plugin as p2p_plugin
from gentlegrasp_pix2pix._data import StiffnessDataset


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from gentlegrasp_pix2pix import train

    root = tmp_path_factory.mktemp("guard")
    data = write_dataset(root / "data", n=3)
    run = root / "run"  # complete: 1 of 1 epochs
    train(data, run, tiny_config(n_epochs=1, n_epochs_decay=0), device="cpu", progress=False)
    return {"root": root, "data": data, "run": run}


@pytest.fixture
def run_cli(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[[list[str]], tuple[int, str]]:
    root = click.Group("gentlegrasp")
    p2p_plugin.register_commands(root)
    monkeypatch.setattr(gentlegrasp.cli, "cli", root)
    return lambda args: _run([str(a) for a in args], capsys)


def _copy_run(setup: dict[str, Path], tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(setup["run"], run)
    return run


TINY = ["--preset", "tiny", "--input", "depth", "--device", "cpu", "--no-progress"]


def test_finished_run_without_checkpoint_is_never_overwritten(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was: exit 0, model.safetensors and loss_log.csv replaced by a new run (only
    checkpoints/last.safetensors was looked at); --resume silently started a new run."""
    run = _copy_run(setup, tmp_path)
    shutil.rmtree(run / "checkpoints")
    before = _tree(run)
    for extra in ([], ["--resume"]):
        code, text = run_cli(
            ["train", "--data", setup["data"], "--out", run, "--epochs", "3", *TINY, *extra]
        )
        assert_one_line_error(code, text, "holds a trained model", "model.safetensors", "new --out")
        assert _tree(run) == before
    from gentlegrasp_pix2pix import train

    with pytest.raises(ValueError, match="never overwritten"):  # the Python API too
        train(setup["data"], run, tiny_config(), device="cpu", progress=False)
    assert _tree(run) == before


def test_resume_of_a_complete_run_is_refused(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was: exit 0 ("(-50 to go)" for fewer epochs) and model.safetensors rewritten."""
    run = _copy_run(setup, tmp_path)
    before = _tree(run)
    code, text = run_cli(
        ["train", "--data", setup["data"], "--out", run, "--resume", "--epochs", "1", *TINY]
    )
    assert_one_line_error(code, text, "already trained for 1 epochs", "--epochs above 1")
    assert _tree(run) == before
    code, text = run_cli(["train", "--data", setup["data"], "--out", run, "--epochs", "2", *TINY])
    assert_one_line_error(code, text, "already holds a training run", "pass --resume")
    assert _tree(run) == before


def test_out_that_is_a_dataset_or_foreign_is_refused(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was: exit 0, the run written into the dataset (samples/epoch_001.png), after which
    `generate --out` refused the folder."""
    ds = tmp_path / "D"
    shutil.copytree(setup["data"], ds)
    before = _tree(ds)
    code, text = run_cli(["train", "--data", ds, "--out", ds, "--epochs", "1", *TINY])
    assert_one_line_error(code, text, f"--out {ds}: holds a dataset (dataset.json)")
    assert _tree(ds) == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    code, text = run_cli(["train", "--data", ds, "--out", other, "--epochs", "1", *TINY])
    assert_one_line_error(code, text, "not empty and not a training run (holds notes.txt)")
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]


def test_out_inside_data_or_data_inside_out_is_refused(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was: `--out D/samples/run` trained (exit 0) and wrote the run into the dataset, after
    which `train --data D` failed on `D/samples/run/stiffness.png: missing`. Now an --out inside
    --data (also through a link) and a --data inside --out are refused in one line, exit 2,
    and nothing is written."""
    ds = tmp_path / "D"
    shutil.copytree(setup["data"], ds)
    (tmp_path / "link").symlink_to(ds / "samples")
    before = _tree(ds)
    for out in (ds / "samples" / "run", ds / "new", tmp_path / "link" / "run"):
        code, text = run_cli(["train", "--data", ds, "--out", out, "--epochs", "1", *TINY])
        assert_one_line_error(
            code, text, f"--out {out}: lies inside the dataset --data {ds}", "outside it"
        )
        assert _tree(ds) == before and not out.exists()
    outer = tmp_path  # the folder that holds D
    code, text = run_cli(["train", "--data", ds, "--out", outer, "--epochs", "1", *TINY])
    assert_one_line_error(code, text, f"--data {ds}: lies inside --out {outer}")
    assert _tree(ds) == before
    from gentlegrasp_pix2pix._cli import _check_out_apart_from_data

    for out in (tmp_path / "D2", tmp_path / "D-run", ds):  # apart (ds itself: dataset.json's)
        _check_out_apart_from_data(out, ds)


BAD_CONFIGS = [
    ("seed: -5", "seed: Input should be greater than or equal to 0"),
    ("model: 5", "model: expected a mapping of options, got int 5"),
    ("augment: [1]", "augment: expected a mapping"),
    ("model: {preprocess: 3}", "model.preprocess: expected a mapping"),
    ("batch_size: true", "batch_size: expected an integer, got the boolean true"),
    ("lr: true", "lr: expected a number, got the boolean true"),
    ("l1_item_weight: 0.5", "l1_item_weight: Input should be greater than or equal to 1"),
    ("l1_item_weight: 0", "l1_item_weight: Input should be greater than or equal to 1"),
    ("l1_item_weight: .nan", "l1_item_weight: Input should be a finite number"),
    ("l1_item_weight: .inf", "l1_item_weight: Input should be a finite number"),
    ("l1_item_weight: true", "l1_item_weight: expected a number, got the boolean true"),
    # review 23 D5: no upper bound let 1e308 reach the float32 loss (exit 1, a run folder left)
    ("lambda_L1: 1.0e+308", "lambda_L1: Input should be less than or equal to 10000"),
    ("l1_item_weight: 1.0e+308", "l1_item_weight: Input should be less than or equal to 1000"),
    ("lr: 2", "lr: Input should be less than or equal to 1"),
    ("model: {init_gain: 10.5}", "model.init_gain: Input should be less than or equal to 10"),
    ("lr: 1.01", "lr: Input should be less than or equal to 1"),
    ("lambda_L1: 10000.5", "lambda_L1: Input should be less than or equal to 10000"),
    ("l1_item_weight: 1000.5", "l1_item_weight: Input should be less than or equal to 1000"),
    (
        "model: {preprocess: {depth_far: 1.0e+308}}",
        "depth_far: Input should be less than or equal to 100",
    ),
    (
        "model: {preprocess: {depth_far: 100.5}}",
        "depth_far: Input should be less than or equal to 100",
    ),
    ("model: {ngf: false}", "model.ngf: expected an integer, got the boolean false"),
    ("model: {preset: paper}", "--preset tiny conflicts with"),
    ("model: {preset: [1]}", "model.preset: expected a preset name"),
]


@pytest.mark.parametrize(("text", "needle"), BAD_CONFIGS, ids=[t for t, _ in BAD_CONFIGS])
def test_bad_config_values(
    setup: dict[str, Path],
    run_cli: Callable[[list[str]], tuple[int, str]],
    tmp_path: Path,
    text: str,
    needle: str,
) -> None:
    """Was: `model: 5` a TypeError traceback, `batch_size: true` read as 1, a config's
    model.preset silently ignored under --preset, `seed: -5` failing late without a name."""
    cfg = tmp_path / "c14.yaml"
    cfg.write_text(text + "\n")
    out = tmp_path / "never"
    code, msg = run_cli(
        ["train", "--data", setup["data"], "--out", out, "--config", cfg, "--epochs", "1", *TINY]
    )
    assert_one_line_error(code, msg, needle)
    if "preset tiny" not in needle:
        assert "c14.yaml" in msg
    assert not out.exists()


#: Review 27 D1 / D7: one value just inside every train float bound is accepted (an upper bound
#: that is too strict, e.g. init_gain <= 1 refusing a ReLU gain sqrt(2), fails here).
GOOD_CONFIGS = [
    "model: {init_type: orthogonal, init_gain: 1.4142135623730951}",
    "model: {init_type: xavier, init_gain: 10.0}",
    "lr: 1.0",
    "lambda_L1: 10000.0",
    "l1_item_weight: 1000.0",
    "model: {preprocess: {contrast: false, depth_near: 99.5, depth_far: 100.0}}",
]


@pytest.mark.parametrize("text", GOOD_CONFIGS)
def test_train_floats_accept_values_inside_their_bounds(tmp_path: Path, text: str) -> None:
    import yaml

    from gentlegrasp_pix2pix._cli import build_train_config

    cfg = tmp_path / "ok.yaml"
    cfg.write_text(text + "\n")
    got = build_train_config(
        config_file=cfg, preset="tiny", model_opts={}, train_opts={}
    ).model_dump()
    want = yaml.safe_load(text)
    for key, value in want.items():
        if isinstance(value, dict):
            for k, v in value.items():
                assert got[key][k] == (v if not isinstance(v, dict) else {**got[key][k], **v})
        else:
            assert got[key] == value


def test_seed_option_is_checked(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    out = tmp_path / "rs1"
    code, text = run_cli(["train", "--data", setup["data"], "--out", out, "--seed", "-1", *TINY])
    assert_one_line_error(code, text, "--seed: expected an integer >= 0, got '-1'")
    assert not out.exists()


def _bad_sample(tmp_path: Path, setup: dict[str, Path], kind: str) -> tuple[Path, str]:
    ds = tmp_path / f"data_{kind}"
    shutil.copytree(setup["data"], ds)
    s = ds / "samples" / "000001"
    stiff, depth = s / "stiffness.png", s / "depth_noisy.png"
    if kind == "text":
        stiff.write_text("this is not a PNG\n" * 10)
        return ds, "000001/stiffness.png: not a PNG file"
    if kind == "truncated":
        stiff.write_bytes(stiff.read_bytes()[:-20])
        return ds, "000001/stiffness.png: truncated PNG"
    if kind == "missing":
        stiff.unlink()
        return ds, "000001/stiffness.png: missing"
    if kind == "uint8_depth":
        write_png(depth, np.full((40, 40), 60, np.uint8))
        return ds, "000001/depth_noisy.png: 8-bit PNG of colour type 0 (uint8"
    if kind == "wrong_size":
        write_png(depth, np.full((20, 40), 600, np.uint16))
        return ds, "000001/depth_noisy.png: size 40x20 differs from stiffness.png 40x40"
    meta = json.loads((ds / "dataset.json").read_text())
    key, value, needle = {
        "scale_nan": ("depth_scale_mm", float("nan"), "'depth_scale_mm' must be a finite"),
        "size_big": ("size", "big", "'size' must be [width, height]"),
        "scenes_neg": ("scenes", -3, "'scenes' must be an integer >= 0"),
    }[kind]
    meta[key] = value
    (ds / "dataset.json").write_text(json.dumps(meta))
    return ds, f"dataset.json: {needle}"


BAD_DATA = ["text", "truncated", "missing", "uint8_depth", "wrong_size"]
BAD_DATA += ["scale_nan", "size_big", "scenes_neg"]


@pytest.mark.parametrize("kind", BAD_DATA)
def test_bad_sample_files_and_dataset_json(
    setup: dict[str, Path],
    run_cli: Callable[[list[str]], tuple[int, str]],
    tmp_path: Path,
    kind: str,
) -> None:
    """Was: found during the first epoch (2-4 s), leaving a half-made run folder; NaN
    depth_scale_mm blamed on the depth PNG; `size: "big"`, `scenes: -3` accepted."""
    ds, needle = _bad_sample(tmp_path, setup, kind)
    out = tmp_path / "never"
    code, text = run_cli(["train", "--data", ds, "--out", out, "--epochs", "1", *TINY])
    assert_one_line_error(code, text, needle)
    assert not out.exists()


def test_png_header_accepts_what_the_reader_reads(tmp_path: Path) -> None:
    from gentlegrasp_pix2pix._data import png_header

    for arr, dtype, ch in (
        (np.zeros((5, 7), np.uint8), np.uint8, 1),
        (np.zeros((5, 7), np.uint16), np.uint16, 1),
        (np.zeros((5, 7, 3), np.uint8), np.uint8, 3),
    ):
        p = tmp_path / f"{arr.dtype}{arr.ndim}.png"
        write_png(p, arr)
        assert png_header(p, dtype=dtype, channels=ch) == (7, 5)


def test_data_that_is_a_file_is_named(
    run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was: "dataset folder not found; make one with `... --out afile`" (which fails too)."""
    (tmp_path / "afile").touch()
    code, text = run_cli(["train", "--data", tmp_path / "afile", "--out", tmp_path / "o"])
    assert_one_line_error(code, text, "afile: is a file, not a dataset folder")
    assert "generate --backend" not in text


def test_missing_sample_folder_is_noted(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was: trained on 2 of 3 samples without a word."""
    ds = tmp_path / "D"
    shutil.copytree(setup["data"], ds)
    shutil.rmtree(ds / "samples" / "000001")
    note = StiffnessDataset(ds, tiny_config().model).missing_note()
    assert note is not None and "lists 3 scenes" in note and "holds 2 sample folders" in note
    assert StiffnessDataset(setup["data"], tiny_config().model).missing_note() is None
    run = _copy_run(setup, tmp_path)  # resume on the short data: the note, then the error
    code, text = run_cli(["train", "--data", ds, "--out", run, "--resume", "--epochs", "2"])
    assert code == 2
    assert "note: " in text and "holds 2 sample folders" in text
    assert "trained on 3 samples" in text


def test_failure_during_training_leaves_no_half_made_run(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    """A sample that only fails when decoded (all depth missing) stops a new run in its
    first epoch: the folder this call made is removed; an empty folder given is emptied."""
    from gentlegrasp_pix2pix import train

    ds = tmp_path / "D"
    shutil.copytree(setup["data"], ds)
    write_png(ds / "samples" / "000001" / "depth_noisy.png", np.zeros((40, 40), np.uint16))
    out = tmp_path / "new"
    with pytest.raises(ValueError, match="every depth pixel is missing.*removed the new run"):
        train(ds, out, tiny_config(), device="cpu", progress=False)
    assert not out.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="emptied the run folder"):
        train(ds, empty, tiny_config(), device="cpu", progress=False)
    assert list(empty.iterdir()) == []


@pytest.mark.parametrize("case", ["cuda", "holds_run", "resume_lr", "resume_data", "bad_png"])
def test_errors_come_before_importing_torch(
    setup: dict[str, Path], tmp_path: Path, case: str
) -> None:
    """Was 1.5-4.2 s (torch imported and the run set up first). Checked by module."""
    from gentlegrasp_pix2pix._cli import _no_cuda_possible

    if case == "cuda" and not _no_cuda_possible():
        pytest.skip("this machine may have a CUDA GPU")
    run = _copy_run(setup, tmp_path)
    data, out, extra = setup["data"], tmp_path / "never", []
    needle = {
        "cuda": "--device cuda: this machine has no",
        "holds_run": "already holds a training run",
        "resume_lr": "cannot resume with a different configuration: lr: 0.0002 -> 0.001",
        "resume_data": "the run was trained on other data",
        "bad_png": "stiffness.png: not a PNG file",
    }[case]
    if case == "cuda":
        extra = ["--device", "cuda"]
    elif case == "holds_run":
        out = run
    elif case in ("resume_lr", "resume_data"):
        out, extra = run, ["--resume", "--epochs", "2"]
        if case == "resume_lr":
            extra += ["--lr", "1e-3"]
        else:
            data = write_dataset(tmp_path / "other", n=3, seed=5)
    else:
        data = _bad_sample(tmp_path, setup, "text")[0]
    before = _tree(run)
    args = ["train", "--data", str(data), "--out", str(out), *extra]
    proc = refused_before_torch(args)
    assert proc.stderr.startswith("error: ") and needle in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert _tree(run) == before
    if out != run:
        assert not out.exists()


def test_another_ranks_write_probe_is_not_a_foreign_entry(tmp_path, monkeypatch):
    """Under torchrun every rank checks the same --out at once: one rank's write probe (left
    in place here, as the other rank sees it) must not make the folder "not empty and not a
    training run" (was: the 2-process DDP test failed now and then in CI)."""
    import gentlegrasp.pipeline as pipeline_mod
    from gentlegrasp_pix2pix._cli import _check_train_out

    out = tmp_path / "run"
    out.mkdir()
    monkeypatch.setattr(pipeline_mod.os, "rmdir", lambda p: None)  # the probe stays
    assert _check_train_out(out, resume=False) is None
    assert [p.name for p in out.iterdir()]  # the first rank's probe is there
    assert _check_train_out(out, resume=False) is None


def _linked_dataset(ds: Path, m: Path, names: list[str]) -> None:
    """``m``: a dataset whose samples link to ``ds``'s (as data/train_mixed to train_mj's):
    absolute links, and a relative one for the last name."""
    (m / "samples").mkdir(parents=True)
    shutil.copy(ds / "dataset.json", m / "dataset.json")
    for i, name in enumerate(names):
        link = m / "samples" / f"d_{name}"
        if i == len(names) - 1:
            link.symlink_to(Path("..", "..", ds.name, "samples", name))
        else:
            link.symlink_to(ds / "samples" / name)


def test_out_inside_the_samples_folder_a_linked_dataset_points_to_is_refused(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """Was (review12 #2): M/samples/d_* -> D/samples/* (data/train_mixed's layout); `train
    --data M --out D/samples/run` trained (exit 0) into D's samples folder, after which `train
    --data D` failed on `D/samples/run/stiffness.png: missing`. Now an --out inside the folder
    that holds a resolved sample (relative links and a link to the samples folder too) is
    refused in one line naming that dataset, exit 2, nothing written; `--out D/runX` is not."""
    from gentlegrasp_pix2pix._cli import _check_out_apart_from_data

    ds = tmp_path / "D"
    shutil.copytree(setup["data"], ds)
    names = sorted(p.name for p in (ds / "samples").iterdir())
    m = tmp_path / "M"
    _linked_dataset(ds, m, names)
    whole = tmp_path / "W"  # W/samples -> D/samples
    whole.mkdir()
    shutil.copy(ds / "dataset.json", whole / "dataset.json")
    (whole / "samples").symlink_to(ds / "samples")
    before = _tree(ds)
    for data, out in ((m, ds / "samples" / "run"), (m, ds / "samples" / names[0] / "r"),
                      (whole, ds / "samples" / "run")):  # fmt: skip
        code, text = run_cli(["train", "--data", data, "--out", out, "--epochs", "1", *TINY])
        assert_one_line_error(
            code, text, f"--out {out}: lies inside {ds / 'samples'}, the samples folder of the "
            f"dataset {ds} that --data {data} links its samples to", "choose an --out outside it",
        )  # fmt: skip
        assert _tree(ds) == before and not out.exists()
    for out in (ds / "runX", tmp_path / "runs" / "r"):  # apart from every sample folder
        _check_out_apart_from_data(out, m)
    code, text = run_cli(["train", "--data", m, "--out", m / "run", "--epochs", "1", *TINY])
    assert_one_line_error(code, text, f"--out {m / 'run'}: lies inside the dataset --data {m}")


def test_the_links_of_a_large_mixed_dataset_are_resolved_in_well_under_a_second(
    tmp_path: Path,
) -> None:
    """3,200 links (data/train_mixed's size), into two datasets: the check stays cheap."""
    import time

    from gentlegrasp_pix2pix._cli import _check_out_apart_from_data, _linked_sample_folders

    m = tmp_path / "M"
    (m / "samples").mkdir(parents=True)
    for i in range(3200):
        src = tmp_path / ("A" if i % 2 else "B") / "samples" / f"{i:06d}"
        (m / "samples" / f"x_{i:06d}").symlink_to(src)
    t0 = time.perf_counter()
    _check_out_apart_from_data(tmp_path / "runs" / "r", m)
    took = time.perf_counter() - t0
    assert _linked_sample_folders(m / "samples") == {
        str(m / "samples"),
        str(tmp_path / "A" / "samples"),
        str(tmp_path / "B" / "samples"),
    }
    assert took < 0.5, took


def test_samples_linked_from_plain_folders_do_not_fence_off_those_folders(tmp_path: Path) -> None:
    """Was (review 13 #1): F/samples/s* -> home/scan_* (scans kept in an ordinary folder) made
    every --out under home 'inside the samples folder of the dataset home'. Only a dataset's
    samples folder (named samples, its parent holding dataset.json) is read as samples, so only
    that is refused; the same layout with home/samples and home/dataset.json still is."""
    from gentlegrasp_pix2pix._cli import _check_out_apart_from_data

    home = tmp_path / "home"
    f = tmp_path / "F"
    (f / "samples").mkdir(parents=True)
    (f / "dataset.json").write_text("{}")
    for i in range(3):
        (home / f"scan_{i}").mkdir(parents=True)
        (f / "samples" / f"s{i}").symlink_to(home / f"scan_{i}")
    _check_out_apart_from_data(home / "runs" / "r1", f)  # accepted
    # a folder named samples but in no dataset: accepted too
    (home / "samples").mkdir()
    (f / "samples" / "s9").symlink_to(home / "samples")
    (f / "samples" / "s8").symlink_to(home / "samples" / "..")  # resolved as a whole
    _check_out_apart_from_data(home / "samples" / "run", f)
    # a real dataset's samples folder is refused
    (home / "dataset.json").write_text("{}")
    (f / "samples" / "s7").symlink_to(home / "samples" / "x")
    from gentlegrasp.errors import UserError

    with pytest.raises(UserError, match="the samples folder of the dataset"):
        _check_out_apart_from_data(home / "samples" / "run", f)
