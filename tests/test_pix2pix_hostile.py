"""Hostile input to `gentlegrasp train` / `evaluate stiffness` and to checkpoint loading:
every case exits with status 2 and one line starting with 'error:' (no traceback), and
leaves nothing behind (no run / output folder, an existing run untouched)."""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np
import pytest
import torch
from _cli_helpers import checkout_env, refused_before_torch
from safetensors.torch import save as st_save
from test_pix2pix_train import tiny_config, write_dataset

import gentlegrasp
import gentlegrasp.cli
from gentlegrasp.cli import main
from gentlegrasp_pix2pix import (
    Pix2StiffnessConfig,
    Pix2StiffnessEstimator,
    load_checkpoint,
    train,
)
from gentlegrasp_pix2pix import plugin as p2p_plugin

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("hostile")
    data = write_dataset(root / "data", n=3)
    run = root / "run"
    train(data, run, tiny_config(n_epochs=1, n_epochs_decay=0), device="cpu", progress=False)
    empty = root / "empty"
    empty.mkdir()
    nosamples = root / "nosamples"
    nosamples.mkdir()
    (nosamples / "dataset.json").write_text(json.dumps({"format": "gentlegrasp.dataset/1"}))
    return {"root": root, "data": data, "run": run, "empty": empty, "nosamples": nosamples}


def _tree(p: Path) -> dict[str, tuple[int, int]]:
    return {
        str(f.relative_to(p)): (f.stat().st_size, f.stat().st_mtime_ns)
        for f in p.rglob("*")
        if f.is_file()
    }


@pytest.fixture
def run_cli(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[[list[str]], tuple[int, str]]:
    """The console entry point ``gentlegrasp.cli.main`` in-process (its error handling), on a
    root group holding just this plugin's commands (the global group's plugin state depends
    on which tests ran before): returns (exit status, stderr + stdout)."""
    root = click.Group("gentlegrasp")
    p2p_plugin.register_commands(root)
    monkeypatch.setattr(gentlegrasp.cli, "cli", root)
    return lambda args: _run(args, capsys)


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as ei:
        main(args)
    cap = capsys.readouterr()
    code = ei.value.code if isinstance(ei.value.code, int) else 1
    return code, cap.err + cap.out


def assert_one_line_error(code: int, text: str, *needles: str) -> None:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert code == 2, text
    assert len(lines) == 1 and lines[0].startswith("error: "), text
    assert "Traceback" not in text
    for n in needles:
        assert n in lines[0], (n, lines[0])


TRAIN_BAD = [
    (["--lr", "nan"], "--lr: expected a finite number > 0 and <= 1, got 'nan'"),
    (["--lr", "inf"], "--lr: expected a finite number > 0"),
    (["--lr", "-1e-4"], "--lr: expected a finite number > 0"),
    (["--lr", "0"], "--lr"),
    (["--lambda-L1", "inf"], "--lambda-L1: expected a finite number 0-10000, got 'inf'"),
    (["--lambda-L1", "-1"], "--lambda-L1"),
    (["--l1-item-weight", "0.5"], "--l1-item-weight: expected a finite number 1-1000, got '0.5'"),
    (["--l1-item-weight", "nan"], "--l1-item-weight: expected a finite number 1-1000, got 'nan'"),
    (["--l1-item-weight", "inf"], "--l1-item-weight: expected a finite number 1-1000"),
    # review 23 D5: 1e308 passed and failed after the first step (exit 1 for the item weight)
    (["--l1-item-weight", "1e308"], "--l1-item-weight: expected a finite number 1-1000"),
    (["--l1-item-weight", "1001"], "--l1-item-weight: expected a finite number 1-1000"),
    (["--lambda-L1", "1e308"], "--lambda-L1: expected a finite number 0-10000, got '1e308'"),
    (["--lr", "1e308"], "--lr: expected a finite number > 0 and <= 1, got '1e308'"),
    (["--lr", "1.5"], "--lr: expected a finite number > 0 and <= 1"),
    (["--beta1", "1.5"], "beta1"),
    (["--epochs", "0"], "--epochs: expected an integer >= 1, got '0'"),
    (["--epochs", "two"], "--epochs: expected an integer"),
    (["--n-epochs", "0", "--n-epochs-decay", "0"], "n_epochs + n_epochs_decay"),
    (["--batch-size", "0"], "--batch-size"),
    (["--size", "48"], "--size 48: must be a multiple of 2**5 = 32"),
]


@pytest.mark.parametrize(("extra", "needle"), TRAIN_BAD, ids=[" ".join(a) for a, _ in TRAIN_BAD])
def test_train_bad_numbers(
    setup: dict[str, Path],
    run_cli: Callable[[list[str]], tuple[int, str]],
    extra: list[str],
    needle: str,
) -> None:
    out = setup["root"] / "never"
    code, text = run_cli(
        ["train", "--data", str(setup["data"]), "--out", str(out), "--preset", "tiny", *extra]
    )
    assert_one_line_error(code, text, needle)
    assert not out.exists()


def test_train_bad_data_folders(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]]
) -> None:
    out = setup["root"] / "never"
    cases = [
        (
            setup["root"] / "missing",
            "dataset folder not found; make one with `gentlegrasp generate",
        ),
        (setup["empty"], "dataset.json: missing"),
        (setup["nosamples"], "no samples found"),
    ]
    pipe = setup["root"] / "pipe_data"
    if hasattr(os, "mkfifo") and not pipe.exists():
        pipe.mkdir()
        os.mkfifo(pipe / "dataset.json")  # exists, so "missing" was a lie
        cases.append((pipe, "dataset.json: not a regular file"))
    for data, needle in cases:
        code, text = run_cli(["train", "--data", str(data), "--out", str(out)])
        assert_one_line_error(code, text, needle)
        assert not out.exists()


def test_resume_with_damaged_state_leaves_run_untouched(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(setup["run"], run)
    state = run / "checkpoints" / "last.safetensors"
    state.write_bytes(state.read_bytes()[:1000])  # truncated
    before = _tree(run)
    code, text = run_cli(
        ["train", "--data", str(setup["data"]), "--out", str(run), "--resume", "--epochs", "3"]
    )
    assert_one_line_error(code, text, "last.safetensors: not a readable safetensors checkpoint")
    assert _tree(run) == before


def _relabel_dtype(src: Path, dst: Path, key: str, dtype: str) -> Path:
    """``src`` with tensor ``key``'s dtype in the safetensors header set to ``dtype`` (the same
    bytes and shape: I32 for F32 reads the float bits as integers), written with json and
    struct alone, not the code under test."""
    import struct

    raw = src.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    assert header[key]["dtype"] == "F32"
    header[key]["dtype"] = dtype
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    dst.write_bytes(struct.pack("<Q", len(text)) + text + raw[8 + n :])
    return dst


def _write_raw_checkpoint(path: Path, tensors: dict[str, torch.Tensor], info: str) -> Path:
    """A safetensors file written without the code under test (safetensors' own writer)."""
    meta = {"format": "gentlegrasp.pix2stiffness/1", "kind": "model", "info": info}
    path.write_bytes(st_save(tensors, metadata=meta))
    return path


@pytest.fixture(scope="module")
def bad_checkpoints(setup: dict[str, Path]) -> dict[str, tuple[Path, str]]:
    root = setup["root"] / "bad"
    root.mkdir()
    good = setup["run"] / "model.safetensors"
    ck = load_checkpoint(good)
    info = json.dumps(ck.info)
    g = {k: v.clone() for k, v in ck.tensors.items()}
    key = "G.model.model.0.weight"

    def with_value(v: float) -> dict[str, torch.Tensor]:
        t = {k: v_.clone() for k, v_ in g.items()}
        t[key].view(-1)[3] = v
        return t

    (root / "folder").mkdir()
    trunc = root / "trunc.safetensors"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    junk = root / "junk.safetensors"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    pkl = root / "weights.pt"
    pkl.write_bytes(pickle.dumps({"G.model.model.0.weight": [1.0, 2.0]}))
    other = root / "other.safetensors"
    other.write_bytes(st_save({"x": torch.zeros(2)}, metadata={"format": "someone/else"}))
    info_d = ck.info
    ngf_neg = {**info_d, "model": {**info_d["model"], "ngf": -4}}
    median_nan = {**info_d, "trained": {**info_d["trained"], "item_stiffness_median": math.nan}}
    return {
        # review 23 D2: integers in a float tensor's place were cast and loaded without a word
        "dtype_i32": (
            _relabel_dtype(good, root / "i32.safetensors", key, "I32"),
            f"i32.safetensors: tensor {key}: dtype I32, expected F32/F16/BF16",
        ),
        # review 23 D10: pydantic's text with a URL; now the key, the value and the range
        "ngf_neg": (
            _write_raw_checkpoint(root / "ngf_neg.safetensors", g, json.dumps(ngf_neg)),
            "ngf_neg.safetensors: invalid checkpoint metadata: info.model.ngf: Input should be "
            "greater than or equal to 1 (got -4)",
        ),
        # review 23 D4: a NaN median reached stiffness_metrics.json as a bare NaN
        "median_nan": (
            _write_raw_checkpoint(root / "median_nan.safetensors", g, json.dumps(median_nan)),
            "median_nan.safetensors: invalid checkpoint metadata: "
            "info.trained.item_stiffness_median: expected null or a number 0-1",
        ),
        "folder": (root / "folder", "folder/model.safetensors: checkpoint not found"),
        "missing": (root / "nope.safetensors", "nope.safetensors: checkpoint not found"),
        "truncated": (trunc, "trunc.safetensors: not a readable safetensors checkpoint"),
        "junk": (junk, "junk.safetensors: not a readable safetensors checkpoint"),
        "pickle": (pkl, "weights.pt: not a readable safetensors checkpoint"),
        "foreign": (other, "not a pix2stiffness checkpoint"),
        "info_list": (
            _write_raw_checkpoint(root / "info_list.safetensors", g, "[1, 2]"),
            "'info' must be a JSON object, got list",
        ),
        "info_model_int": (
            _write_raw_checkpoint(root / "info_model.safetensors", g, '{"model": 3}'),
            "'info.model' must be a JSON object, got int",
        ),
        "info_not_json": (
            _write_raw_checkpoint(root / "info_bad.safetensors", g, "{model"),
            "corrupt checkpoint metadata",
        ),
        "nan": (
            _write_raw_checkpoint(root / "nan.safetensors", with_value(float("nan")), info),
            f"tensor {key} holds 1 non-finite value(s)",
        ),
        "inf": (
            _write_raw_checkpoint(root / "inf.safetensors", with_value(float("inf")), info),
            "non-finite",
        ),
        "huge": (
            _write_raw_checkpoint(root / "huge.safetensors", with_value(1e30), info),
            "magnitude 1e+30, beyond the plausible bound",
        ),
    }


CASES = [
    "dtype_i32",
    "ngf_neg",
    "median_nan",
    "folder",
    "missing",
    "truncated",
    "junk",
    "pickle",
    "foreign",
    "info_list",
    "info_model_int",
    "info_not_json",
    "nan",
    "inf",
    "huge",
]


@pytest.mark.parametrize("case", CASES)
def test_evaluate_bad_checkpoints(
    setup: dict[str, Path],
    bad_checkpoints: dict[str, tuple[Path, str]],
    run_cli: Callable[[list[str]], tuple[int, str]],
    case: str,
) -> None:
    path, needle = bad_checkpoints[case]
    out = setup["root"] / "ev_never"
    args = ["evaluate", "stiffness", "--data", str(setup["data"]), "--checkpoint", str(path)]
    code, text = run_cli([*args, "--out", str(out), "--device", "cpu"])
    assert_one_line_error(code, text, needle)
    assert "pydantic" not in text and "validation error" not in text
    assert not out.exists()
    # the Python API raises ValueError with the same message (the estimator factory too)
    with pytest.raises(ValueError, match="checkpoint|metadata|tensor"):
        Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(path), device="cpu"))


def _stored_as(src: Path, dst: Path, key: str, dtype: torch.dtype) -> Path:
    """``src`` with tensor ``key`` stored as ``dtype`` (the same values; safetensors' writer)."""
    from safetensors import safe_open

    with safe_open(str(src), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open API
    tensors[key] = tensors[key].to(dtype)
    dst.write_bytes(st_save(tensors, metadata=meta))
    return dst


@pytest.mark.parametrize("dtype", ["I32", "F64", "F32"])
@pytest.mark.parametrize("command", ["detect", "evaluate", "train_resume"])
def test_a_bad_tensor_dtype_is_refused_before_torch(
    setup: dict[str, Path], tmp_path: Path, command: str, dtype: str
) -> None:
    """An I32 or F64 weight (or BatchNorm's I64 step counter stored as F32) was refused only
    after torch loaded, 2-2.5 s (the tensors' dtypes were checked against the built network);
    the safetensors header says the dtypes, so the refusal now comes from it, without torch."""
    import shutil

    run = shutil.copytree(setup["run"], tmp_path / "run")
    ck = run / (
        "checkpoints/last.safetensors" if command == "train_resume" else "model.safetensors"
    )
    src = tmp_path / "orig.safetensors"
    shutil.copy(ck, src)
    key, want = "G.model.model.0.weight", "F32/F16/BF16"
    if dtype == "I32":  # the float bits read as integers
        _relabel_dtype(src, ck, key, "I32")
    elif dtype == "F64":
        _stored_as(src, ck, key, torch.float64)
    else:
        key, want = "G.model.model.1.model.2.num_batches_tracked", "I64"
        _stored_as(src, ck, key, torch.float32)
    if command == "detect":
        np.save(tmp_path / "d.npy", np.full((64, 64), 0.5, np.float32))
        k = {"width": 64, "height": 64, "fx": 80.0, "fy": 80.0, "cx": 32.0, "cy": 32.0}
        (tmp_path / "K.json").write_text(json.dumps(k))
        args = ["detect", "--depth", str(tmp_path / "d.npy"), "--intrinsics"]
        args += [str(tmp_path / "K.json"), "--estimator", "pix2stiffness", "--checkpoint", str(ck)]
        args += ["--out", str(tmp_path / "o")]
    elif command == "evaluate":
        args = ["evaluate", "stiffness", "--data", str(setup["data"]), "--checkpoint", str(ck)]
        args += ["--out", str(tmp_path / "o")]
    else:
        args = ["train", "--data", str(setup["data"]), "--out", str(run), "--resume"]
        args += ["--epochs", "3"]
    before = _tree(run)
    proc = refused_before_torch(args)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert f"{ck}: tensor {key}: dtype {dtype}, expected {want} (a damaged" in lines[0], lines[0]
    assert not (tmp_path / "o").exists() and _tree(run) == before


@pytest.mark.parametrize(
    ("init_type", "gain"),
    [("orthogonal", math.sqrt(2)), ("xavier", 1e308), ("lsuv", "big")],
    ids=["relu_gain", "gain_1e308", "unknown_init"],
)
def test_training_only_options_never_refuse_a_checkpoint(
    setup: dict[str, Path], tmp_path: Path, init_type: str, gain: object
) -> None:
    """Review 27 D1: ``init_gain`` sqrt(2) (a ReLU gain) was refused on every load by the
    training bound; init options play no part at inference, so no value of them refuses a
    checkpoint, and the predictions equal the original's."""
    from gentlegrasp_pix2pix._config import checked_model_config

    ck = load_checkpoint(setup["run"] / "model.safetensors")
    info = {**ck.info, "model": {**ck.info["model"], "init_type": init_type, "init_gain": gain}}
    path = _write_raw_checkpoint(tmp_path / "gain.safetensors", ck.tensors, json.dumps(info))
    cfg = checked_model_config(info, path)
    assert cfg.model_dump(exclude={"init_type", "init_gain"}) == ck.model_config.model_dump(
        exclude={"init_type", "init_gain"}
    )
    if gain == math.sqrt(2):  # a valid value is kept as saved
        assert (cfg.init_type, cfg.init_gain) == (init_type, gain)
    x = np.random.default_rng(0).random((1, 1, 32, 32), np.float32)
    a = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(path), device="cpu"))
    b = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(setup["run"]), device="cpu"))
    np.testing.assert_array_equal(a.predict(x), b.predict(x))


def test_checkpoint_error_names_the_value_once(bad_checkpoints: dict) -> None:
    """Review 27 D1: the estimator's option error ended in "(got -4) (got 'PATH')"."""
    from pydantic import ValidationError

    from gentlegrasp.validation import format_validation_error

    path, needle = bad_checkpoints["ngf_neg"]
    with pytest.raises(ValidationError) as e:
        Pix2StiffnessConfig(checkpoint=str(path), device="cpu")
    msg = format_validation_error(e.value, Pix2StiffnessConfig, where="--estimator pix2stiffness")
    assert msg == f"--estimator pix2stiffness.checkpoint: {path}: {needle.split(': ', 1)[1]}"
    assert msg.count("(got ") == 1


def test_evaluate_bad_options_and_data(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]]
) -> None:
    out = setup["root"] / "ev_never"
    ck = str(setup["run"])
    base = ["evaluate", "stiffness", "--checkpoint", ck, "--out", str(out), "--device", "cpu"]
    missing = setup["root"] / "unknown_split"
    cases = [
        (["--data", str(missing)], "`gentlegrasp generate --backend pybullet --split unknown"),
        (["--data", str(setup["empty"])], "dataset.json: missing"),
        (["--data", str(setup["nosamples"])], "no samples found"),
        (["--data", str(setup["data"]), "--batch-size", "0"], "--batch-size: expected an integer"),
        (["--data", str(setup["data"]), "--max-samples", "x"], "--max-samples"),
        (["--data", str(setup["data"]), "--train-data", str(missing)], "--train-data"),
    ]
    for extra, needle in cases:
        code, text = run_cli([*base, *extra])
        assert_one_line_error(code, text, needle)
        assert not out.exists()


def test_nonfinite_network_output_is_an_error(setup: dict[str, Path]) -> None:
    est = Pix2StiffnessEstimator(Pix2StiffnessConfig(checkpoint=str(setup["run"]), device="cpu"))
    x = np.zeros((1, 1, 32, 32), np.float32)
    assert np.isfinite(est.predict(x)).all()
    est.G = lambda t: torch.full((t.shape[0], 1, 32, 32), float("nan"))  # type: ignore[assignment]
    with pytest.raises(ValueError, match="produced NaN/inf stiffness"):
        est.predict(x)


def test_real_process_prints_one_line(setup: dict[str, Path], tmp_path: Path) -> None:
    """The console script itself (not CliRunner): one stderr line, status 2."""
    env = checkout_env()
    out = tmp_path / "never"
    args = ["train", "--data", str(setup["data"]), "--out", str(out), "--lambda-L1", "inf"]
    proc = subprocess.run(
        [sys.executable, "-m", "gentlegrasp.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: --lambda-L1: expected a finite number 0-10000, got 'inf'"
    ]
    assert not out.exists()


VALIDATE_CASES = [
    "folder",
    "missing",
    "truncated",
    "junk",
    "pickle",
    "foreign",
    "ngf_neg",
    "median_nan",
]


@pytest.mark.parametrize("case", [*VALIDATE_CASES, "empty"])
def test_validate_checks_the_checkpoint(
    setup: dict[str, Path],
    bad_checkpoints: dict[str, tuple[Path, str]],
    registry,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    case: str,
) -> None:
    """`gentlegrasp validate` refuses a checkpoint that `run` could not load (missing, a folder
    without model.safetensors, not safetensors, another format) without loading torch weights;
    before, validate said ok and `run` failed after building the simulator."""
    import gentlegrasp.plugins as plugins_mod

    registry.register_plugin(p2p_plugin, name="pix2pix")
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    path, needle = bad_checkpoints[case] if case != "empty" else ("", "empty path")
    cfg = setup["root"] / f"validate_{case}.yaml"
    cfg.write_text(
        "backend: {type: fake}\nsensor: {type: fake_cam}\nscorer: {type: highest}\n"
        f"estimator: {{type: pix2stiffness, checkpoint: {json.dumps(str(path))}}}\n"
    )
    code, text = _run(["validate", str(cfg)], capsys)
    assert_one_line_error(code, text, f"{cfg}: estimator.checkpoint: ", needle)
    # the good run folder and its model file pass
    for good in (setup["run"], setup["run"] / "model.safetensors"):
        cfg.write_text(cfg.read_text().replace(json.dumps(str(path)), json.dumps(str(good))))
        main(["validate", str(cfg)])  # returns (no SystemExit) when the config is fine
        assert ": ok (" in capsys.readouterr().out
        cfg.write_text(cfg.read_text().replace(json.dumps(str(good)), json.dumps(str(path))))


@pytest.mark.parametrize("cmd", ["train", "evaluate"])
@pytest.mark.parametrize("bad", ["file", "loop", "empty"])
def test_bad_out_is_refused_before_any_work(
    setup: dict[str, Path],
    run_cli: Callable[[list[str]], tuple[int, str]],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    cmd: str,
    bad: str,
) -> None:
    """`--out` an existing file, a symlink loop or '' (= the current folder): one line, exit 2,
    before training or evaluating (was a FileExistsError traceback after the work, or '' wrote
    the run into the current folder)."""
    (tmp_path / "a_file").write_text("keep me")
    (tmp_path / "loop_a").symlink_to(tmp_path / "loop_b")
    (tmp_path / "loop_b").symlink_to(tmp_path / "loop_a")
    out = {"file": str(tmp_path / "a_file"), "loop": str(tmp_path / "loop_a"), "empty": ""}[bad]
    needle = {
        "file": "a_file: exists and is not a folder",
        "loop": "loop_a is a broken symbolic link",
        "empty": "Invalid value for '--out': empty path",
    }[bad]
    data = str(setup["data"])
    if cmd == "train":
        args = ["train", "--data", data, "--out", out, "--epochs", "1", "--device", "cpu"]
    else:
        args = ["evaluate", "stiffness", "--data", data, "--checkpoint", str(setup["run"])]
        args += ["--out", out, "--device", "cpu"]
    monkeypatch.chdir(tmp_path)  # where '' would have put the run
    before = sorted(p.name for p in tmp_path.iterdir())
    code, text = run_cli(args)
    assert_one_line_error(code, text, needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "a_file").read_text() == "keep me"


@pytest.mark.parametrize("bad", ["data", "option"])
def test_train_reports_bad_data_and_options_before_importing_torch(
    setup: dict[str, Path], tmp_path: Path, bad: str
) -> None:
    """Bad --data / options are reported before torch is imported (seconds on a busy
    machine): the "within about a second" rule. Checked by module, not by a timer."""
    data = setup["empty"] if bad == "data" else setup["data"]
    args = ["train", "--data", str(data), "--out", str(tmp_path / "never")]
    if bad == "option":
        args += ["--beta1", "1"]
    proc = refused_before_torch(args)
    needle = "dataset.json: missing" if bad == "data" else "beta1"
    assert proc.stderr.startswith("error: ") and needle in proc.stderr, proc.stderr


def _copy_dataset(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize(
    ("file", "damage", "rows", "needle"),
    [
        # the last sample cut short: found before any sample is scored (review 23 D6a)
        ("stiffness.png", "truncate", [], "stiffness.png: truncated PNG (no IEND chunk"),
        # the 8-byte PNG signature alone: one line, no OpenCV WARN / ERROR lines (D6b)
        ("depth_noisy.png", "signature", [], "depth_noisy.png: not a PNG file"),
        ("stiffness.png", "signature", [], "stiffness.png: not a PNG file"),
        ("rgb.png", "signature", ["--estimator", "constant"], "rgb.png: not a PNG file"),
        ("depth.png", "signature", ["--estimator", "constant"], "depth.png: not a PNG file"),
    ],
)
def test_evaluate_prescans_sample_files_before_torch(
    setup: dict[str, Path], tmp_path: Path, file: str, damage: str, rows: list[str], needle: str
) -> None:
    """`evaluate stiffness` checks every used sample's PNGs from their headers before a model
    is loaded, as `train` does; before, it failed only when it reached the sample (after the
    others were scored), and a signature-only PNG printed OpenCV's WARN and ERROR lines."""
    data = _copy_dataset(setup["data"], tmp_path / "data")
    last = sorted(p for p in (data / "samples").iterdir())[-1]
    assert (last / file).is_file()
    raw = (last / file).read_bytes()
    (last / file).write_bytes(raw[:8] if damage == "signature" else raw[: len(raw) // 2])
    rows = rows or ["--checkpoint", str(setup["run"])]
    out = tmp_path / "ev"
    proc = refused_before_torch(
        ["evaluate", "stiffness", "--data", str(data), *rows, "--out", str(out)]
    )
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], proc.stderr
    assert str(last) in lines[0]
    assert not out.exists()


def test_evaluate_writes_strict_json(
    setup: dict[str, Path], run_cli: Callable[[list[str]], tuple[int, str]], tmp_path: Path
) -> None:
    """stiffness_metrics.json parses with a reader that refuses NaN / Infinity (review 23 D4)."""
    out = tmp_path / "ev"
    args = ["evaluate", "stiffness", "--data", str(setup["data"]), "--checkpoint"]
    main([*args, str(setup["run"]), "--out", str(out), "--device", "cpu"])  # run_cli's group

    def refuse(tok: str) -> None:
        raise ValueError(f"non-finite {tok} in stiffness_metrics.json")

    doc = json.loads((out / "stiffness_metrics.json").read_text(), parse_constant=refuse)
    assert doc["item_median"]["value"] is not None
    for f in (setup["run"] / "model.json", setup["run"] / "config.json"):
        json.loads(f.read_text(), parse_constant=refuse)
