"""`gentlegrasp generate` on bad input: a one-line ``error:`` naming the option, file or value and
what is allowed, exit status 2, no traceback, and nothing half-written (no folder created for a
bad option, no partial sample left visible after a write error)."""

from __future__ import annotations

import errno
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import gentlegrasp.dataset as ds
from gentlegrasp.cli import main
from gentlegrasp.dataset import SAMPLE_FILES, GenerateArgs, generate, iter_samples
from gentlegrasp.errors import UserError

BASE = ["generate", "--backend", "pybullet", "--size", "32", "--mode", "table", "--no-progress"]


def _cli(capsys, *argv: str) -> tuple[int, str]:
    """Run the CLI in-process; returns (exit status, stderr)."""
    with pytest.raises(SystemExit) as e:
        main([*BASE, *argv])
        raise SystemExit(0)
    return e.value.code, capsys.readouterr().err


def _one_line_error(code: int, err: str) -> str:
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--items-per-scene", "10000"], "--items-per-scene: expected 1-20 (the scene limit), got 10000"),
        (["--items-per-scene", "0"], "--items-per-scene: expected 1-20 (the scene limit), got 0"),
        (["--items-per-scene", "-3"], "--items-per-scene: expected 1-20 (the scene limit), got -3"),
        (["--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
        (["--scenes", "0"], "--scenes: expected 1-1000000, got 0"),
        (["--scenes", "1000001"], "--scenes: expected 1-1000000, got 1000001"),
        (["--workers", "0"], "--workers: expected 1-"),
        (["--size", "4"], "--size: expected 16-2048 pixels, got 4"),
        # were dropped, and the scenes drawn from --split as if --items had not been given
        (["--items", ""], "--items: empty item name in ''; give catalog names separated by commas"),
        (["--items", ","], "--items: empty item name in ','"),
        (["--items", "soft_ball,,soft_ball"], "--items: empty item name in 'soft_ball,,soft_ball'"),
    ],
)  # fmt: skip
def test_bad_option_is_one_line_and_writes_nothing(tmp_path, capsys, argv, msg):
    out = tmp_path / "o"
    argv = ["--scenes", "1", *argv] if "--scenes" not in argv else argv
    err = _one_line_error(*_cli(capsys, *argv, "--out", str(out)))
    assert msg in err
    assert not out.exists()


@pytest.mark.parametrize(
    "content, msg",
    [
        ("[]", "expected a JSON object with 'format': 'gentlegrasp.dataset/1' and 'args', got a JSON array"),
        ("3", "got a JSON number"),
        ("{oops", "corrupt dataset.json"),
        ('{"format": "gentlegrasp.dataset/1", "args": []}', "'args' must be an object of the generating arguments, got a JSON array"),
        ('{"format": "other/2", "args": {}}', "not a gentlegrasp.dataset/1 dataset (format: 'other/2')"),
        ('{"format": "gentlegrasp.dataset/1", "args": {}, "scenes": "7"}', "'scenes' must be an integer >= 0, got '7'"),
    ],
)  # fmt: skip
def test_malformed_dataset_json(tmp_path, capsys, content, msg):
    out = tmp_path / "o"
    out.mkdir()
    (out / "dataset.json").write_text(content)
    err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(out)))
    assert f"{out / 'dataset.json'}: " in err and msg in err
    assert sorted(p.name for p in out.iterdir()) == ["dataset.json"]
    assert (out / "dataset.json").read_text() == content


def test_dataset_json_that_is_a_folder(tmp_path, capsys):
    out = tmp_path / "o"
    (out / "dataset.json").mkdir(parents=True)
    err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(out)))
    assert "dataset.json: cannot read dataset.json (Is a directory)" in err


# ------------------------------------------------------------------ folders that cannot be written
# (the `unwritable` fixture lives in conftest.py)


def test_unwritable_existing_empty_out(unwritable, capsys):
    err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(unwritable)))
    assert f"--out {unwritable}: cannot write there (" in err and "choose a writable folder" in err
    assert list(unwritable.iterdir()) == []


def test_out_below_an_unwritable_folder(unwritable, capsys):
    out = unwritable / "new" / "data"
    err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(out)))
    assert f"--out {out}: cannot write there (" in err
    assert list(unwritable.iterdir()) == []


def test_out_below_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    out = tmp_path / "f" / "data"
    err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(out)))
    assert f"--out {out}: cannot write there (" in err and "Not a directory" in err


def test_resume_into_a_dataset_folder_turned_unwritable(tmp_path, capsys):
    """The folder passes the up-front check (samples/ is writable) but dataset.json cannot be
    replaced: the write error is reported, the complete sample is kept, nothing partial added."""
    out = tmp_path / "o"
    assert _cli(capsys, "--scenes", "1", "--out", str(out))[0] == 0
    before = (out / "dataset.json").read_bytes()
    if subprocess.run(["chattr", "+i", str(out)], capture_output=True).returncode != 0:
        pytest.skip("needs chattr +i")
    try:
        err = _one_line_error(*_cli(capsys, "--scenes", "2", "--out", str(out)))
    finally:
        subprocess.run(["chattr", "-i", str(out)], check=True)
    assert f"--out {out}: cannot write " in err and "run the same command again" in err
    assert (out / "dataset.json").read_bytes() == before
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000"]


# ------------------------------------------------------------------ disk full
def _enospc_on(index: int, name: str):
    """A sample-file writer that fails like a full disk when writing ``name`` of sample
    ``index``."""
    real = ds._write_new

    def write_new(path, data):
        p = Path(path)
        if p.name == name and p.parent.name.startswith(f".tmp-{index:06d}-"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(p))
        real(path, data)

    return write_new


def _complete(out: Path) -> list[str]:
    return [d.name for d in iter_samples(out) if all((d / f).is_file() for f in SAMPLE_FILES)]


def test_disk_full_is_a_clean_error_and_resume_finishes(tmp_path, capsys, monkeypatch):
    out, ref = tmp_path / "o", tmp_path / "ref"
    monkeypatch.setattr(ds, "_write_new", _enospc_on(2, "stiffness.png"))
    err = _one_line_error(*_cli(capsys, "--scenes", "4", "--out", str(out)))
    assert "No space left on device" in err and "stiffness.png" in err, err
    assert "run the same command again to finish" in err
    samples = out / "samples"
    assert sorted(p.name for p in samples.iterdir()) == ["000000", "000001"]  # no .tmp-* left
    assert _complete(out) == ["000000", "000001"]
    monkeypatch.undo()
    assert _cli(capsys, "--scenes", "4", "--out", str(out))[0] == 0
    generate(GenerateArgs("pybullet", "train", 4, size=32, mode="table"), ref, progress=False)
    files = sorted(str(p.relative_to(ref)) for p in ref.rglob("*") if p.is_file())
    assert files == sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    for f in files:
        assert (ref / f).read_bytes() == (out / f).read_bytes(), f


def test_disk_full_while_writing_dataset_json(tmp_path, monkeypatch):
    def full(path, text):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(ds, "atomic_write_text", full)
    with pytest.raises(UserError, match=r"cannot write .*dataset.json \(No space left on device\)"):
        generate(GenerateArgs("pybullet", "train", 1, size=32), tmp_path / "o", progress=False)
    assert list((tmp_path / "o" / "samples").iterdir()) == []


#: patched into every process (parent and spawned workers) through sitecustomize
ENOSPC_IN_WORKERS = """
import errno, os
from pathlib import Path
import gentlegrasp.dataset as d
_real = d._write_new
def _write_new(path, data):
    p = Path(path)
    if p.name == "depth_noisy.png" and int(p.parent.name.split("-")[1]) >= 2:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(p))
    _real(path, data)
d._write_new = _write_new
"""


def test_disk_full_in_worker_processes(tmp_path):
    site, out = tmp_path / "site", tmp_path / "o"
    site.mkdir()
    (site / "sitecustomize.py").write_text(ENOSPC_IN_WORKERS)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(site), *filter(None, env.get("PYTHONPATH", "").split(os.pathsep))]
    )
    cmd = [
        sys.executable,
        "-m",
        "gentlegrasp.cli",
        *BASE,
        "--scenes",
        "8",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    with open(tmp_path / "log", "wb") as log:
        rc = subprocess.run(
            cmd, stdout=subprocess.DEVNULL, stderr=log, env=env, timeout=300
        ).returncode
    err = (tmp_path / "log").read_text()
    _one_line_error(rc, err)
    assert "depth_noisy.png (No space left on device)" in err
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000", "000001"]
    assert _complete(out) == ["000000", "000001"]


#: a worker that dies without a Python exception (like a simulator segfault or the OOM killer)
CRASH_IN_WORKERS = """
import os
import gentlegrasp.dataset as d
_real = d._make_sample
def _make_sample(index, out):
    if index == 3:
        os._exit(139)
    return _real(index, out)
d._make_sample = _make_sample
"""


def test_a_crashing_worker_is_one_line_naming_the_scene(tmp_path):
    """A worker that dies (broken process pool) gives one short line naming the scene, exit 1
    (not the input's fault), no traceback; complete samples stay, nothing partial."""
    site, out = tmp_path / "site", tmp_path / "o"
    site.mkdir()
    (site / "sitecustomize.py").write_text(CRASH_IN_WORKERS)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(site), *filter(None, env.get("PYTHONPATH", "").split(os.pathsep))]
    )
    cmd = [sys.executable, "-m", "gentlegrasp.cli", *BASE, "--scenes", "6", "--workers", "2"]
    with open(tmp_path / "log", "wb") as log:
        rc = subprocess.run(
            [*cmd, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=log, env=env, timeout=300
        ).returncode
    err = (tmp_path / "log").read_text()
    assert rc == 1, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert "a worker process died" in err and "--workers 1" in err
    # names the scenes that were running (at most workers + 1), among them the one that died
    named = re.search(r"while making (?:scene|one of scenes) ([\d, ]+);", err)
    assert named, err
    scenes = [int(x) for x in named.group(1).split(", ")]
    assert 3 in scenes and len(scenes) <= 3, err
    done = _complete(out)
    assert "000003" not in done and set(done) <= {f"{i:06d}" for i in range(6)}
    assert not [p.name for p in (out / "samples").iterdir() if p.name.startswith(".tmp-")]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes")
def test_dataset_json_that_is_a_pipe_is_refused_not_waited_on(tmp_path):
    """A FIFO named dataset.json in --out: reading it blocked for ever (the "resume" check
    opened it). Run in a subprocess: the timeout is the "does not hang" check."""
    out = tmp_path / "o"
    out.mkdir()
    os.mkfifo(out / "dataset.json")
    cmd = [sys.executable, "-m", "gentlegrasp.cli", *BASE, "--scenes", "1", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    err = _one_line_error(proc.returncode, proc.stderr)
    assert "dataset.json: not a regular file (a device or pipe?)" in err
    assert sorted(p.name for p in out.iterdir()) == ["dataset.json"]


def test_huge_dataset_json_is_refused_unread(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    with open(out / "dataset.json", "wb") as f:
        f.truncate(ds.MAX_INFO_BYTES + 1)  # sparse: no disk used
    err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(out)))
    assert "is too large for a dataset.json" in err


def test_resume_remakes_a_sample_missing_a_file(tmp_path, capsys):
    """A sample folder with meta.json but a deleted image counted as done: the resumed run
    said "3 samples" with one of them unusable. Now it is made again, identical."""
    out = tmp_path / "o"
    assert _cli(capsys, "--scenes", "3", "--out", str(out))[0] == 0
    s1 = out / "samples" / "000001"
    want = {f: (s1 / f).read_bytes() for f in SAMPLE_FILES if f != "meta.json"}
    (s1 / "depth_noisy.png").unlink()
    assert _cli(capsys, "--scenes", "3", "--out", str(out))[0] == 0
    assert _complete(out) == ["000000", "000001", "000002"]
    assert {f: (s1 / f).read_bytes() for f in want} == want


@pytest.mark.parametrize("how", ["file", "unwritable"])
def test_export_aligned_write_error_is_one_line(tmp_path, capsys, unwritable, how):
    """--export-aligned into an `aligned` that is a file, or a folder nobody may write: a
    FileExistsError / PermissionError traceback before."""
    out = tmp_path / "o"
    assert _cli(capsys, "--scenes", "1", "--out", str(out))[0] == 0
    if how == "file":
        (out / "aligned").write_text("x")
    else:
        (out / "aligned").symlink_to(unwritable)
    err = _one_line_error(
        *_cli(capsys, "--scenes", "1", "--out", str(out), "--export-aligned", "depth")
    )
    assert "--export-aligned: cannot write " in err and "the dataset itself is complete" in err
    assert list(unwritable.iterdir()) == [] and _complete(out) == ["000000"]


def test_a_second_command_on_the_same_out_is_refused_at_once(tmp_path, capsys):
    """Was (review 30 D6): `generate` took no lock. Two on one new --out: both made every
    sample, or one deleted the other's `.dataset.json.xxx.tmp` (its atomic write in flight:
    `cannot write ... (No such file or directory)`) while the other was refused for the
    `samples/` it found, and the folder was left without dataset.json. Now the lock `train` /
    `evaluate` take (held here, as a running command holds it) refuses it before it looks at
    the folder: one line, exit 2, nothing touched."""
    from gentlegrasp.io import out_lock

    out = tmp_path / "ds"
    out.mkdir()
    pending = out / ".dataset.json.k1ll3d00.tmp"  # the running command's write in flight
    pending.write_text("{}")
    new = tmp_path / "new" / "ds"  # a new --out (and its parent): not made
    with out_lock(out) as held, out_lock(new):
        assert held
        for o in (out, new):
            err = _one_line_error(*_cli(capsys, "--scenes", "1", "--out", str(o)))
            lock = o.parent / f".{o.name}.lock"
            assert err == (
                f"error: --out {o}: another gentlegrasp command is writing {o} (it holds "
                f"{lock}); wait for it to finish or choose another folder\n"
            )
        assert sorted(p.name for p in out.iterdir()) == [pending.name]
    assert not (tmp_path / "new").exists()
    pending.unlink()
    assert _cli(capsys, "--scenes", "1", "--out", str(out))[0] == 0  # free: it runs
    assert (out / "dataset.json").is_file() and sorted(os.listdir(tmp_path)) == ["ds"]
