"""A write that fails inside a command's output folder (review 30 D4 / D5): a folder turned
read-only, a full disk, a file or folder standing where the command writes. One line naming the
file and the errno text, exit 2, what is kept and how to go on (and, for something in the way,
what to remove, so that the rerun advice holds); never a traceback or a "plugin failed"."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_out_lock import read_only  # noqa: F401 (the fixture, used by name)

from gentlegrasp.cli import main
from gentlegrasp.errors import UserError

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def _gg(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gentlegrasp", *argv],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=ROOT,
        timeout=timeout,
    )


def _one_line(r: subprocess.CompletedProcess, code: int = 2) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith(("note", "/"))]
    assert r.returncode == code, r.stderr
    assert "Traceback" not in r.stderr and "failed in" not in r.stderr, r.stderr
    assert len(lines) == 1 and lines[0].startswith("error: --out "), r.stderr
    return lines[0]


# ------------------------------------------------------------------------ the shared message
def test_write_failure_names_the_target_and_what_is_in_the_way(tmp_path):
    from gentlegrasp.io import write_failure

    out = tmp_path / "o"
    (out / "summary.json").mkdir(parents=True)
    tmp = out / ".summary.json.abcd1234.tmp"
    exc = OSError(errno.EISDIR, "Is a directory", str(tmp), None, str(out / "summary.json"))
    err = write_failure(exc, out, kept="the finished scenes are kept")
    assert isinstance(err, UserError) and err.exit_code == 2
    assert str(err) == (
        f"--out {out}: cannot write {out / 'summary.json'} (Is a directory); the finished "
        f"scenes are kept, remove {out / 'summary.json'} (a folder where a file belongs), then "
        "run the same command again to finish"
    )
    # the temporary file of an atomic write is named by the file it becomes
    exc = OSError(errno.EACCES, "Permission denied", str(out / "scenes" / ".000002.npz.x1y.tmp"))
    assert f"cannot write {out / 'scenes' / '000002.npz'} (Permission denied)" in str(
        write_failure(exc, out, kept="k")
    )
    # a file where a folder belongs, on the way to the file written
    (out / "checkpoints").write_text("x")
    exc = OSError(errno.ENOTDIR, "Not a directory", str(out / "checkpoints" / "last"))
    assert f"remove {out / 'checkpoints'} (a file where a folder belongs)" in str(
        write_failure(exc, out, kept="k")
    )
    # not about OUT: a file elsewhere, a broken pipe on stdout
    assert write_failure(OSError(errno.EACCES, "Permission denied", "/etc/x"), out, kept="") is None
    assert write_failure(BrokenPipeError(errno.EPIPE, "Broken pipe"), out, kept="") is None


# ------------------------------------------------------------------------- evaluate grasps
EVAL = [
    "evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scorer", "fge",
    "--estimator", "ground_truth", "--size", "96", "--scenes", "3", "--no-progress",
]  # fmt: skip


def _without_seconds(path: Path) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    for r in rows:
        r.pop("seconds")
    return rows


@pytest.fixture(scope="module")
def eval_ref(tmp_path_factory):
    out = tmp_path_factory.mktemp("wf") / "ref"
    r = _gg(*EVAL, "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def test_evaluate_grasps_scenes_folder_turned_read_only(eval_ref, tmp_path, read_only):  # noqa: F811
    """Before: a 57-76-line traceback (``_RemoteTraceback ... PermissionError``), exit 1, with
    1 or 2 workers. Now one line, exit 2; the finished scene is kept, the run recorded as
    failed with the errno text, and the rerun gives the uninterrupted run's records."""
    out = tmp_path / "e"
    shutil.copytree(eval_ref, out)
    for name in ("000001.json", "000001.npz", "000002.json", "000002.npz"):
        (out / "scenes" / name).unlink()
    read_only(out / "scenes")
    r = _gg(*EVAL, "--workers", "2", "--out", str(out))
    line = _one_line(r)
    assert line.startswith(f"error: --out {out}: cannot write {out / 'scenes'}/00000"), line
    assert "the finished scenes are kept, run the same command again to finish" in line, line
    assert sorted(os.listdir(out / "scenes")) == ["000000.json", "000000.npz"]
    last = json.loads((out / "run.json").read_text())["runs"][-1]
    assert last["ended"] == "failed" and "[Errno" in last["error"], last
    subprocess.run(["chattr", "-i", str(out / "scenes")], capture_output=True)
    os.chmod(out / "scenes", 0o755)  # writable again (the fixture's undo finds it so)
    r = _gg(*EVAL, "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert _without_seconds(out / "attempts.jsonl") == _without_seconds(eval_ref / "attempts.jsonl")


def test_evaluate_grasps_folder_in_place_of_the_summary(eval_ref, tmp_path):
    """Before: an ``IsADirectoryError`` traceback after all scenes. Now one line naming the
    folder in the way; once it is removed the same command finishes."""
    out = tmp_path / "e"
    shutil.copytree(eval_ref, out)
    (out / "summary.json").unlink()
    (out / "summary.json").mkdir()
    line = _one_line(_gg(*EVAL, "--out", str(out)))
    assert line == (
        f"error: --out {out}: cannot write {out / 'summary.json'} (Is a directory); the finished "
        f"scenes are kept, remove {out / 'summary.json'} (a folder where a file belongs), then "
        "run the same command again to finish"
    ), line
    (out / "summary.json").rmdir()
    assert _gg(*EVAL, "--out", str(out)).returncode == 0
    assert json.loads((out / "summary.json").read_text()) == json.loads(
        (eval_ref / "summary.json").read_text()
    )


# ------------------------------------------------------------------------------- generate
def test_generate_file_in_place_of_a_sample_names_it(tmp_path):
    """Before: ``cannot write .../000001 (Not a directory) ... run the same command again to
    finish``, and the rerun failed the same way (the file is in the way)."""
    out = tmp_path / "d"
    gen = ["generate", "--backend", "pybullet", "--size", "32", "--no-progress", "--out", str(out)]
    assert _gg(*gen, "--scenes", "1").returncode == 0
    (out / "samples" / "000001").write_text("in the way")
    gen += ["--scenes", "2"]
    line = _one_line(_gg(*gen))
    assert f"remove {out / 'samples' / '000001'} (a file where a folder belongs), then run" in line
    (out / "samples" / "000001").unlink()  # what the line says: then the rerun finishes
    r = _gg(*gen)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(out / "samples")) == ["000000", "000001"]


# ---------------------------------------------------------------------------------- train
@pytest.fixture(scope="module")
def train_data(tmp_path_factory):
    from test_pix2pix_train import write_dataset

    return write_dataset(tmp_path_factory.mktemp("wfd") / "data", n=3)


TRAIN = ["--preset", "tiny", "--input", "depth", "--device", "cpu", "--no-progress"]


def test_train_checkpoint_write_failure_says_resume(train_data, tmp_path, monkeypatch, capsys):
    """Before: ``command 'train' (plugin pix2pix ...) failed in train_cmd(): PermissionError``.
    Now the disk-error line: the last checkpoint is kept, ``--resume`` continues (and does)."""
    from test_pix2pix_hostile import _run

    import gentlegrasp.io as gio

    real, calls = gio.atomic_write_bytes, []

    def fails_second(path, data):  # the second checkpoint of the run
        calls.extend([path] if Path(path).name == "last.safetensors" else [])
        if len(calls) == 2 and Path(path).name == "last.safetensors":
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        real(path, data)

    out = tmp_path / "run"
    argv = [
        "train",
        "--data",
        train_data,
        "--out",
        out,
        *TRAIN,
        "--epochs",
        "2",
        "--save-every",
        "1",
    ]
    monkeypatch.setattr(gio, "atomic_write_bytes", fails_second)
    code, text = _run([str(a) for a in argv], capsys)
    lines = [ln for ln in text.splitlines() if ln.startswith("error")]
    assert code == 2 and "Traceback" not in text and "failed in" not in text, text
    assert lines == [
        f"error: --out {out}: cannot write {out / 'checkpoints' / 'last.safetensors'} "
        "(Permission denied); the last checkpoint is kept, run the same command with --resume "
        "to continue"
    ], text
    monkeypatch.undo()
    main([str(a) for a in [*argv, "--resume"]])  # returns: status 0
    assert (out / "model.safetensors").is_file()


def test_train_file_in_place_of_checkpoints(train_data, tmp_path, capsys):
    """Before: the plugin-failure frame with ``FileExistsError``."""
    from test_pix2pix_hostile import _run

    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoints").write_text("x")
    argv = ["train", "--data", train_data, "--out", out, *TRAIN, "--epochs", "1"]
    code, text = _run([str(a) for a in argv], capsys)
    lines = [ln for ln in text.splitlines() if ln.startswith("error")]
    assert code == 2 and "failed in" not in text, text
    assert len(lines) == 1 and lines[0].startswith(f"error: --out {out}: cannot write "), text
    assert f"remove {out / 'checkpoints'} (a file where a folder belongs), then run" in lines[0]


def test_evaluate_stiffness_metrics_write_failure(train_data, tmp_path, monkeypatch, capsys):
    """Before: the plugin-failure frame (``PermissionError``) when OUT turned read-only before
    the metrics file was written. Now the disk-error line, after the table (the result)."""
    import gentlegrasp.io as gio

    real = gio.atomic_write_text

    def refuses(path, text):
        if Path(path).name == "stiffness_metrics.json":
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        real(path, text)

    out = tmp_path / "m"
    monkeypatch.setattr(gio, "atomic_write_text", refuses)
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(
            [
                "evaluate",
                "stiffness",
                "--device",
                "cpu",
                "--data",
                str(train_data),
                "--out",
                str(out),
            ]
        )
    cap = capsys.readouterr()
    assert e.value.code == 2, cap.err
    assert cap.err.splitlines() == [
        f"error: --out {out}: cannot write {out / 'stiffness_metrics.json'} (Permission denied); "
        "the table above is the result, run the same command again to finish"
    ], cap.err
    assert "RMSE" in cap.out
