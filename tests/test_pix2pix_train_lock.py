"""`gentlegrasp train` holds the `.OUT.lock` the other commands take on `--out`: a second
`train` (or a `--resume` of a run still training) is refused in one line, exit 2, before torch
is imported; the lock is held through the run and a Ctrl-C's checkpoint and released after;
under torchrun only the process that writes the run folder (rank 0) takes it."""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace

import click
import pytest
from _cli_helpers import refused_before_torch, run_main
from test_ddp import _torchrun
from test_out_lock import read_only  # noqa: F401 (the fixture, used by name)
from test_pix2pix_train import write_dataset

import gentlegrasp.cli
from gentlegrasp.errors import UserError
from gentlegrasp.io import out_lock
from gentlegrasp_pix2pix import plugin as p2p_plugin
from gentlegrasp_pix2pix._launch import TORCHRUN_ENV, writes_run_folder

#: 6 samples at batch 4: 2 steps an epoch
TINY = ["--preset", "tiny", "--input", "depth", "--device", "cpu", "--threads", "1",
        "--batch-size", "4", "--no-progress"]  # fmt: skip


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("lock") / "data", n=6)


@pytest.fixture
def cli(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., tuple[int, str, str]]:
    """``gentlegrasp train ARGS`` in-process on a root group holding this plugin's commands,
    outside torchrun (the caller's torchrun variables removed)."""
    root = click.Group("gentlegrasp")
    p2p_plugin.register_commands(root)
    monkeypatch.setattr(gentlegrasp.cli, "cli", root)
    for var in TORCHRUN_ENV:
        monkeypatch.delenv(var, raising=False)
    return lambda *args: run_main(["train", *args], capsys)


def _busy_line(out: Path) -> str:
    lock = out.parent / f".{out.name}.lock"
    return (
        f"error: --out {out}: another gentlegrasp command is writing {out} (it holds {lock}); "
        "wait for it to finish or choose another folder"
    )


def _tree(p: Path) -> dict[str, bytes]:
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()}


def _held_elsewhere(out: Path) -> bool:
    """Whether another open of the lock (a second command) would be refused now. (Where it is
    free, this takes and releases it.)"""
    try:
        with out_lock(out):
            return False
    except UserError:
        return True


def test_a_second_train_on_a_held_out_is_refused(data: Path, cli, tmp_path: Path) -> None:
    """Was: a second `train` on the --out of a running one (or its `--resume`) trained too,
    both writing checkpoints, loss_log.csv and model.safetensors into one folder. Now it is
    refused with the line the other commands give, and the folder is left as it was."""
    new = tmp_path / "new"
    with out_lock(new) as held:  # as a running `train` (or any command) holds it
        assert held
        code, out, err = cli("--data", data, "--out", new, "--epochs", "1", *TINY)
    assert (code, out, err.strip()) == (2, "", _busy_line(new))
    assert not new.exists() and not (tmp_path / ".new.lock").exists()

    run = tmp_path / "run"  # a run of 1 epoch, then a --resume to 2 while it is held
    assert cli("--data", data, "--out", run, "--epochs", "1", *TINY)[0] == 0
    before = _tree(run)
    with out_lock(run):
        code, out, err = cli("--data", data, "--out", run, "--epochs", "2", "--resume", *TINY)
    assert (code, out, err.strip()) == (2, "", _busy_line(run))
    assert _tree(run) == before
    code, _, err = cli("--data", data, "--out", run, "--epochs", "2", "--resume", *TINY)
    assert code == 0, err  # free again: the resume runs
    assert "resuming" in err and not (tmp_path / ".run.lock").exists()


def test_the_refusal_comes_before_torch_is_imported(data: Path, tmp_path: Path) -> None:
    """Another process holds the lock (flock across processes): the refusal imports no torch."""
    new = tmp_path / "r"
    with out_lock(new):
        proc = refused_before_torch(["train", "--data", str(data), "--out", str(new), *TINY])
    assert proc.stderr.strip() == _busy_line(new)
    assert not new.exists()


def test_held_through_the_run_and_ctrl_c_checkpoint_then_released(
    data: Path, cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C in step 1 (mid-epoch): the step finishes, the checkpoint is saved, exit 130. A
    second command is refused at every step and while every checkpoint is written (the
    interrupt's included); after the exit the lock is free and `--resume` finishes the run,
    which releases it again."""
    import gentlegrasp_pix2pix._train as t

    run = tmp_path / "run"
    probes: list[tuple[str, bool]] = []
    check, save = t._check_losses, t.save_checkpoint
    ctrl_c = [True]

    def check_losses(*a, **k):
        probes.append(("step", _held_elsewhere(run)))
        if ctrl_c:  # the first loss check: step 1's D
            ctrl_c.pop()
            os.kill(os.getpid(), signal.SIGINT)
        return check(*a, **k)

    def save_checkpoint(path, *a, **k):
        probes.append((Path(path).name, _held_elsewhere(run)))
        return save(path, *a, **k)

    monkeypatch.setattr(t, "_check_losses", check_losses)
    monkeypatch.setattr(t, "save_checkpoint", save_checkpoint)
    code, _, err = cli("--data", data, "--out", run, "--epochs", "2", *TINY)
    assert code == 130, err
    assert "interrupted after step 1" in err
    # step 1's two loss checks (D, G), its checkpoint and the generator saved after it
    want = [("step", True), ("step", True), ("last.safetensors", True)]
    assert probes == [*want, ("model.safetensors", True)]
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)

    probes.clear()
    code, _, err = cli("--data", data, "--out", run, "--epochs", "2", "--resume", *TINY)
    assert code == 0, err
    assert "resuming" in err and (run / "model.safetensors").is_file()
    # steps 2-4 (two loss checks each), then per epoch the state and the model
    names = ["step"] * 6 + ["last.safetensors", "model.safetensors"] * 2
    assert sorted(probes) == sorted((name, True) for name in names)
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)


def test_the_train_api_is_refused_on_a_held_out(data: Path, tmp_path: Path) -> None:
    """Was: the Python API `train()` took no lock (only the command did): a `train()` on the
    --out of a running `train` (or another `train()`, in another process) trained too, both
    writing into one folder. Now it is refused with the command's line, nothing written."""
    from test_pix2pix_train import tiny_config

    from gentlegrasp_pix2pix import train

    run = tmp_path / "run"
    with out_lock(run) as held:  # as a running `train` (or any command) holds it
        assert held
        with pytest.raises(UserError) as e:
            train(data, run, tiny_config(), device="cpu", progress=False, verbose=False)
    assert f"error: {e.value}" == _busy_line(run)
    assert not run.exists()


def test_the_train_api_holds_the_lock_through_the_run(
    data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`train()` holds the lock at every step (a second command or `train()` is refused
    meanwhile) and releases it at the end, lock file removed; the next `train()` runs."""
    from test_pix2pix_train import tiny_config

    from gentlegrasp_pix2pix import train

    for var in TORCHRUN_ENV:
        monkeypatch.delenv(var, raising=False)
    run = tmp_path / "run"
    probes: list[bool] = []
    cfg = tiny_config(n_epochs_decay=0)
    res = train(data, run, cfg, device="cpu", progress=False, verbose=False,
                on_step=lambda step, losses: probes.append(_held_elsewhere(run)))  # fmt: skip
    assert res.steps == 3 and probes == [True] * 3  # before: [False] * 3
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)
    cfg = tiny_config(n_epochs=2, n_epochs_decay=0)
    assert train(data, run, cfg, resume=True, device="cpu", progress=False, verbose=False).steps


def test_held_where_the_parent_is_read_only(
    data: Path, cli, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """Was (review11): in a read-only parent no `.OUT.lock` could be made and no lock was
    taken: two `train --resume` on a pre-made folder both trained into it and exited 0. Now the
    folder itself is locked: the second is refused (naming the folder), nothing is written."""
    run = tmp_path / "imm" / "own"
    run.mkdir(parents=True)
    request.getfixturevalue("read_only")(run.parent)
    with out_lock(run) as held:  # as a running `train` holds it
        assert held
        code, out, err = cli("--data", data, "--out", run, "--epochs", "1", "--resume", *TINY)
    want = _busy_line(run).replace(str(run.parent / ".own.lock"), str(run))
    assert (code, out, err.strip()) == (2, "", want)
    assert list(run.iterdir()) == []


def test_a_broken_link_in_the_out_path_is_refused(data: Path, cli, tmp_path: Path) -> None:
    """Was (review11, a regression of the lock): `runs -> mnt/disk/runs` with the disk not
    mounted, and `train --out runs/exp1` made mnt/disk/runs/exp1 and trained there (exit 0). Now
    the line of before, exit 2, and nothing is made at the link's target."""
    (tmp_path / "mnt" / "disk").mkdir(parents=True)
    (tmp_path / "runs").symlink_to(tmp_path / "mnt" / "disk" / "runs")
    out = tmp_path / "runs" / "exp1"
    code, stdout, err = cli("--data", data, "--out", out, "--epochs", "1", *TINY)
    assert (code, stdout, err.strip()) == (
        2, "", f"error: --out {out}: {tmp_path / 'runs'} is a broken symbolic link (or a link "
        "loop); expected a folder (new or existing)",
    )  # fmt: skip
    assert list((tmp_path / "mnt" / "disk").iterdir()) == []


#: ``gentlegrasp train ARGV`` in a fresh interpreter that sends itself ``SIG`` from ``WHERE``:
#: the dataset's file check (setup, before torch), step 1's first loss check (training; with
#: AT_CALL=N in the environment the Nth loss check) or the progress bar's stop (bar); with
#: IGNORE_SIG set in the environment, SIG is ignored first (as nohup does with SIGHUP); with
#: TWICE set, SIG is sent twice in a row (the second one aborts)
_SIGNAL_ITSELF = """
import os, signal, sys
import rich.progress
import gentlegrasp_pix2pix._data as d
import gentlegrasp_pix2pix._train as t
from gentlegrasp.cli import main

sig, where = getattr(signal, sys.argv[1]), sys.argv[2]
if os.environ.get("IGNORE_SIG"):  # as nohup / `trap '' HUP` leave it
    signal.signal(sig, signal.SIG_IGN)
hooked = {"setup": (d.StiffnessDataset, "check_files"), "bar": (rich.progress.Progress, "stop")}
cls, name = hooked.get(where, (t, "_check_losses"))
orig, calls, at = getattr(cls, name), [], int(os.environ.get("AT_CALL", "1"))

def hook(*a, **k):
    calls.append(1)
    if len(calls) == at:
        os.kill(os.getpid(), sig)
        if os.environ.get("TWICE"):
            os.kill(os.getpid(), sig)
    return orig(*a, **k)

setattr(cls, name, hook)
main(sys.argv[3:])
"""


@pytest.mark.parametrize("sig", ["SIGHUP", "SIGTERM"])
@pytest.mark.parametrize(
    ("where", "line"),
    [("setup", "terminated"), ("training", "terminated after step 1")],
)
def test_sighup_ends_train_as_sigterm_does(
    data: Path, tmp_path: Path, sig: str, where: str, line: str
) -> None:
    """Was (review11): SIGHUP (a closed terminal or ssh session) killed `train` outright: exit
    129 by the signal, nothing printed, the steps since the last checkpoint lost and the lock
    file left; SIGTERM before training (setup) did the same. Now, as in the other commands,
    during setup both end the command ("terminated", 128 + the signal) and once training runs
    the step finishes and the checkpoint is saved; the lock is released. Both exit 128 + the
    signal (143 / 129; in training it was 130, as for Ctrl-C, until session 10), as every
    command does, so that a supervisor reads "stopped as asked"."""
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    run = tmp_path / "run"
    argv = ["train", "--data", str(data), "--out", str(run), "--epochs", "2", *TINY]
    proc = subprocess.run(
        [sys.executable, "-c", _SIGNAL_ITSELF, sig, where, *argv],
        env=checkout_env(), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 128 + getattr(signal, sig), proc.stderr
    assert line in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert (run / "checkpoints" / "last.safetensors").is_file() is (where == "training")
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)


@pytest.mark.parametrize("sig", ["SIGHUP", "SIGINT"])
def test_an_ignored_signal_leaves_train_running(data: Path, tmp_path: Path, sig: str) -> None:
    """Was (review12 #1, a regression): under `nohup` (SIGHUP ignored) a SIGHUP stopped the
    training at the next step ("interrupted", exit 130): `_StopFlag` set its handler on every
    signal that ends a command, also on one the caller ignores. Now an ignored signal stays
    ignored (SIGINT too, as a background job's): the run trains to the end, exit 0."""
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    run = tmp_path / "run"
    argv = ["train", "--data", str(data), "--out", str(run), "--epochs", "2", *TINY]
    proc = subprocess.run(
        [sys.executable, "-c", _SIGNAL_ITSELF, sig, "training", *argv],
        env=checkout_env(IGNORE_SIG="1"), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "interrupt" not in proc.stderr, proc.stderr
    assert (run / "model.safetensors").is_file()
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGHUP", "SIGTERM"])
def test_a_signal_in_the_last_step_still_ends_with_its_status(
    data: Path, tmp_path: Path, sig: str
) -> None:
    """Was (review 30 D10): a Ctrl-C / SIGHUP in the last step was taken ("interrupt:
    finishing this step and saving a checkpoint"), and then the run finished as if none had
    come: `done: ...`, exit 0. Now the step and its epoch's saves finish, the run is complete,
    and the command says so and exits 128 + the signal as elsewhere (docs/pix2stiffness.md)."""
    import json
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    run = tmp_path / "run"
    argv = ["train", "--data", str(data), "--out", str(run), "--epochs", "2", *TINY]
    proc = subprocess.run(  # 2 epochs of 2 steps; loss check 7 of 8: step 4's (D's)
        [sys.executable, "-c", _SIGNAL_ITSELF, sig, "training", *argv],
        env=checkout_env(AT_CALL="7"), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 128 + getattr(signal, sig), proc.stderr  # before: 0
    ended = "interrupted" if sig == "SIGINT" else "terminated"  # review 39 D4: all interrupted
    assert f"{ended} after the last step (4): the training is complete" in proc.stderr
    assert "done:" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    state = json.loads((run / "checkpoints" / "last.json").read_text())["state"]
    assert (state["step"], state["epoch"]) == (4, 2)
    assert (run / "model.safetensors").is_file()
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)


@pytest.mark.parametrize(
    ("sig", "ended"),
    [("SIGTERM", "terminated"), ("SIGHUP", "terminated"), ("SIGINT", "interrupted")],
)
def test_a_second_signal_aborts_with_that_signals_status(
    data: Path, tmp_path: Path, sig: str, ended: str
) -> None:
    """Review 39 D4: a second SIGTERM (or SIGHUP) raised KeyboardInterrupt whatever the signal
    was: `interrupted`, exit 130, where a supervisor reads 143 as "stopped as asked". Now the
    second signal ends the command as that signal ends every command: `terminated` and 143 /
    129, or `interrupted` and 130 for Ctrl-C; no checkpoint of the unfinished step, the lock
    released."""
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    run = tmp_path / "run"
    argv = ["train", "--data", str(data), "--out", str(run), "--epochs", "2", *TINY]
    proc = subprocess.run(
        [sys.executable, "-c", _SIGNAL_ITSELF, sig, "training", *argv],
        env=checkout_env(TWICE="1"), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 128 + getattr(signal, sig), proc.stderr
    assert proc.stderr.splitlines()[-1] == ended, proc.stderr
    assert "Traceback" not in proc.stderr and "after step" not in proc.stderr, proc.stderr
    assert not (run / "checkpoints" / "last.safetensors").is_file()
    assert not (tmp_path / ".run.lock").exists() and not _held_elsewhere(run)


def test_sigterm_while_the_bar_stops_ends_its_line_first(data: Path, tmp_path: Path) -> None:
    """Was (review 30 D9): SIGTERM as train's progress bar stopped (its line drawn on a
    terminal, not yet ended) raised there, and `terminated` was glued to the bar: `... 4/4
    0:00:00 eta 0:00:00 L1 53.8terminated`. Now the bar stops first, then the signal ends the
    command: `terminated` on a line of its own, 143 (the run is complete)."""
    import pty
    import re
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    run = tmp_path / "run"
    opts = [o for o in TINY if o != "--no-progress"]
    argv = ["train", "--data", str(data), "--out", str(run), "--epochs", "2", *opts]
    master, slave = pty.openpty()  # stderr a terminal: the bar is drawn as a user sees it
    with subprocess.Popen(
        [sys.executable, "-c", _SIGNAL_ITSELF, "SIGTERM", "bar", *argv],
        env=checkout_env(COLUMNS="100"), stdout=subprocess.DEVNULL, stderr=slave,
    ) as proc:  # fmt: skip
        os.close(slave)
        chunks = []
        with contextlib.suppress(OSError):  # EIO once the command has ended
            while chunk := os.read(master, 65536):
                chunks.append(chunk)
        os.close(master)
        proc.wait(timeout=300)
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", b"".join(chunks).decode(errors="replace"))
    lines = [ln.strip() for ln in re.split(r"[\r\n]+", text) if ln.strip()]
    assert proc.returncode == 143, text
    assert lines[-1] == "terminated", lines[-3:]  # before: '... L1 76.3terminated'
    assert any("4/4" in ln for ln in lines), lines  # the bar's last frame, whole
    assert (run / "model.safetensors").is_file()


@pytest.fixture
def fake_train(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """``_train.train`` replaced by a recorder (no process group, no training)."""
    import gentlegrasp_pix2pix._train as t

    calls: list[Path] = []

    def train(data: Path, out: Path, cfg: object, **kw: object) -> SimpleNamespace:
        calls.append(Path(out))
        return SimpleNamespace(interrupted=False, stop_requested=False)

    monkeypatch.setattr(t, "train", train)
    return calls


def _torchrun_env(monkeypatch: pytest.MonkeyPatch, rank: int | None, **only: str) -> None:
    """torchrun's variables of worker ``rank`` of 2; with ``rank`` None just ``only``."""
    env = only
    if rank is not None:
        env = {"RANK": str(rank), "WORLD_SIZE": "2", "LOCAL_RANK": str(rank)}
        env.update(MASTER_ADDR="127.0.0.1", MASTER_PORT="29999")
    for k, v in env.items():
        monkeypatch.setenv(k, v)


@pytest.mark.parametrize(
    ("env", "takes"),
    [
        ({}, True),  # one process: it writes the run
        ({"rank": 0}, True),  # torchrun's rank 0 writes the run
        ({"rank": 1}, False),  # torchrun's other ranks write nothing
        ({"rank": None, "RANK": "1"}, True),  # RANK alone is no torchrun job: it trains alone
    ],
    ids=["one-process", "rank0", "rank1", "RANK-without-torchrun"],
)
def test_only_the_process_that_writes_the_run_takes_the_lock(
    data: Path, cli, fake_train: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    env: dict, takes: bool,
) -> None:  # fmt: skip
    """Every torchrun rank runs the same command on the same --out: a lock in every rank would
    refuse rank 1. Rank 1 (held by its rank 0) goes on; the others are refused."""
    if env:
        _torchrun_env(monkeypatch, **env)
    assert writes_run_folder() is takes
    out = tmp_path / "o"
    with out_lock(out):
        code, _, err = cli("--data", data, "--out", out, "--epochs", "1", *TINY)
    if takes:
        assert (code, err.strip(), fake_train) == (2, _busy_line(out), [])
    else:
        assert (code, fake_train) == (0, [out]), err
    assert not out.exists()


def test_a_torchrun_job_on_a_held_out_is_refused_by_its_rank_0(data: Path, tmp_path: Path) -> None:
    """2 torchrun processes on a --out another command holds: rank 0 gives the line and exit 2,
    torchrun ends rank 1 (which took no lock and wrote nothing)."""
    out, log = tmp_path / "o", tmp_path / "t.log"
    with out_lock(out):
        code = _torchrun(["--data", str(data), "--out", str(out), "--epochs", "1", *TINY], log)
    text = log.read_text()
    assert code != 0, text
    assert _busy_line(out) in text.splitlines(), text
    assert not out.exists()


#: 2 processes (mp.spawn) in a gloo group they set up themselves (no torchrun variables),
#: each calling ``train(ddp=True)`` on one --out; the parent prints each rank's outcome
SPAWNED_GROUP = """
import os, sys
from pathlib import Path
import torch.multiprocessing as mp

def worker(rank, store, data, out, q):
    import torch.distributed as dist
    from test_pix2pix_train import tiny_config
    from gentlegrasp_pix2pix import train
    dist.init_process_group("gloo", init_method="file://" + store, rank=rank, world_size=2)
    try:
        res = train(data, out, tiny_config(n_epochs_decay=0), device="cpu", progress=False,
                    verbose=False, threads=1, ddp=True)
        q.put((rank, "ok", str(res.steps)))
    except Exception as e:
        q.put((rank, type(e).__name__, str(e)))
    dist.destroy_process_group()

if __name__ == "__main__":
    store, data, out = sys.argv[1:4]
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    ps = [ctx.Process(target=worker, args=(r, store, data, out, q), daemon=True) for r in range(2)]
    for p in ps:
        p.start()
    got = sorted(q.get(timeout=60) for _ in ps)  # a hung rank: queue.Empty, rc 1
    for p in ps:
        p.join(10)
    for r, what, text in got:
        print(r, what, text, sep="\t")
"""


@pytest.mark.parametrize("held", [False, True], ids=["free", "held"])
def test_train_ddp_in_a_group_the_caller_set_up(data: Path, tmp_path: Path, held: bool) -> None:
    """Was: in a process group the caller initialised (mp.spawn + init_process_group, no
    torchrun variables) every rank took `.OUT.lock` on the one --out: one rank was refused and
    the other hung in its first collective or died. Now rank 0 alone takes it; where it is
    refused, every rank raises its line (no rank waits)."""
    import subprocess
    import sys

    script, out = tmp_path / "spawned.py", tmp_path / "o"
    script.write_text(SPAWNED_GROUP)
    env = {k: v for k, v in os.environ.items() if k not in TORCHRUN_ENV}
    tests = str(Path(__file__).parent)
    env.update(OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join([tests, env.get("PYTHONPATH", "")]))
    cmd = [sys.executable, str(script), str(tmp_path / "store"), str(data), str(out)]
    with out_lock(out) if held else contextlib.nullcontext():
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=150)
    assert p.returncode == 0, p.stderr[-3000:]
    got = [line.split("\t") for line in p.stdout.splitlines()]
    if held:
        busy = _busy_line(out).removeprefix("error: ")
        assert got == [["0", "UserError", busy], ["1", "UserError", busy]], p.stderr[-3000:]
        assert not out.exists()
    else:
        assert got == [["0", "ok", "3"], ["1", "ok", "3"]], p.stderr[-3000:]
        assert (out / "model.safetensors").is_file()
        assert (out / "checkpoints" / "last.safetensors").is_file()


@pytest.fixture(autouse=True)
def _no_leftover_locks(tmp_path: Path) -> Iterator[None]:
    yield
    assert not list(tmp_path.glob(".*.lock"))
