"""`evaluate stiffness` refuses an --out that would damage another folder (the dataset itself,
a folder inside it, any folder holding other files), names --batch-size in its error, and
reports bad --data (a file, no dataset.json) before importing torch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import refused_before_torch, run_main
from test_pix2pix_train import write_dataset

from gentlegrasp.cli import main
from gentlegrasp.io import read_png, write_png


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("evout") / "data", n=2)


def _tree(p: Path) -> dict[str, bytes]:
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()}


def _error(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "stiffness", "--device", "cpu", *args])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_out_must_be_new_empty_or_its_own_output(data, tmp_path, capsys) -> None:
    """Was: `--data D --out D` wrote stiffness_metrics.json into the dataset, after which
    `generate --out D` refused D (\"holds foreign files\")."""
    before = _tree(data)
    err = _error(["--data", str(data), "--out", str(data)], capsys)
    assert f"--out {data}: inside the dataset --data {data}" in err
    err = _error(["--data", str(data), "--out", str(data / "metrics")], capsys)
    assert "inside the dataset" in err
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    err = _error(["--data", str(data), "--out", str(other)], capsys)
    assert f"--out {other}: folder is not empty and is not an `evaluate stiffness` output" in err
    assert "(notes.txt)" in err
    assert _tree(data) == before and not (data / "metrics").exists()
    assert _tree(other) == {"notes.txt": b"mine"}


def test_batch_size_error_names_the_option(data, tmp_path, capsys) -> None:
    """Was: `error: Input should be less than or equal to 1024` (pydantic's text alone)."""
    err = _error(["--data", str(data), "--out", str(tmp_path / "o"), "--batch-size", "1000000000"],
                 capsys)  # fmt: skip
    assert err == "error: --batch-size: expected 1-1024, got 1000000000"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("bad", ["file", "no_dataset_json"])
def test_bad_data_is_reported_before_importing_torch(tmp_path, bad) -> None:
    """A file given as --data said "dataset folder not found; make one with ... --out afile";
    a folder without dataset.json was found only after torch and the model loaded (1.2-2.4 s)."""
    target = tmp_path / "afile"
    if bad == "file":
        target.write_text("x")
    else:
        target.mkdir()
        (target / "samples").mkdir()
    args = ["evaluate", "stiffness", "--data", str(target), "--out", str(tmp_path / "o")]
    proc = refused_before_torch(args)
    needle = {
        "file": f"error: --data {target}: is a file, not a dataset folder",
        "no_dataset_json": f"error: {target / 'dataset.json'}: missing; not a gentlegrasp dataset",
    }[bad]
    assert proc.stderr.startswith(needle), proc.stderr
    assert "make a test split" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_its_own_output_folder_is_accepted(data, tmp_path, capsys, monkeypatch) -> None:
    """An earlier output (stiffness_metrics.json and .md alone) passes the --out check; the run then
    goes on (stopped here at the first model load, to stay fast)."""
    from gentlegrasp_pix2pix import _evaluate

    own = tmp_path / "own"
    own.mkdir()
    (own / "stiffness_metrics.json").write_text(json.dumps({"results": []}))
    (own / "stiffness_metrics.md").write_text("# gentlegrasp evaluate stiffness\n")  # its table

    class Reached(BaseException):  # not an Exception: plugin commands turn those into one line
        pass

    def stop(*a, **k):
        raise Reached

    monkeypatch.setattr(_evaluate, "evaluate_checkpoint", stop)
    with pytest.raises(Reached):
        main(["evaluate", "stiffness", "--device", "cpu", "--data", str(data), "--out", str(own)])


@pytest.mark.parametrize("command", ["evaluate", "train"])
@pytest.mark.parametrize("threads", ["100000", "257", "0"])
def test_threads_is_bounded_before_any_work(data, tmp_path, command, threads) -> None:
    """Was: `--threads 100000` ended in `RuntimeError: can't start new thread` and a
    segmentation fault (rc 139) after the evaluation ran, and `train` left config.json and
    loss_log.csv behind."""
    out = tmp_path / "o"
    args = {
        "evaluate": ["evaluate", "stiffness", "--estimator", "constant"],
        "train": ["train", "--input", "depth", "--preset", "cpu", "--epochs", "1"],
    }[command] + ["--data", str(data), "--out", str(out), "--threads", threads]
    proc = refused_before_torch(args)
    assert proc.stderr == f"error: --threads: expected an integer 1-256, got '{threads}'\n"
    assert not out.exists()


@pytest.mark.parametrize(
    "case", ["checkpoint", "checkpoint_yaml", "run_folder", "train_data", "train_file", "no_items"]
)
def test_every_checkpoint_and_train_data_is_checked_before_the_first_row(
    data, tmp_path, case
) -> None:
    """Was: a bad second --checkpoint, or a --train-data folder without dataset.json, was
    refused only after the earlier rows had been evaluated (3.4-4.2 s on 6 samples, minutes on
    the 200-scene split), and the --train-data error did not name the option. Now each is one
    line naming the option and the value, before torch is imported (so before any row)."""
    from gentlegrasp_pix2pix._estimator import DEFAULT_CHECKPOINT

    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "notes.json").write_text("{}")
    (bad / "notes.yaml").write_text("{type: ones}")
    empty = write_dataset(tmp_path / "no_items", n=1)  # a dataset whose items have stiffness 0
    for png in empty.rglob("stiffness.png"):
        write_png(png, np.zeros_like(read_png(png)))
    extra, needle = {
        "checkpoint": (["--checkpoint", "nowhere"], "error: --checkpoint nowhere: checkpoint not found"),
        "checkpoint_yaml": (["--checkpoint", str(bad / "notes.yaml")], f"error: --checkpoint {bad / 'notes.yaml'}: not a readable safetensors checkpoint"),
        "run_folder": (["--checkpoint", str(bad)], f"error: --checkpoint {bad}: {bad / 'model.safetensors'}: checkpoint not found"),
        "train_data": (["--train-data", str(bad)], f"error: --train-data {bad}: {bad / 'dataset.json'}: missing; not a gentlegrasp dataset"),
        "train_file": (["--train-data", str(bad / "notes.json")], f"error: --train-data {bad / 'notes.json'}: is a file, not a dataset folder"),
        "no_items": (["--train-data", str(empty)], f"error: --train-data {empty}: no item pixel"),
    }[case]  # fmt: skip
    out = tmp_path / "o"
    args = ["evaluate", "stiffness", "--data", str(data), "--out", str(out), "--device", "cpu",
            "--checkpoint", str(DEFAULT_CHECKPOINT), *extra]  # fmt: skip
    proc = refused_before_torch(args)
    assert proc.stderr.startswith(needle) and proc.stderr.count("\n") == 1, proc.stderr
    assert not out.exists()


#: Where the intruder estimator writes (review 9 defect 6), set by the test.
_INTRUDE: dict[str, Path] = {}


class _Intruder:
    """Another command's file turns up in --out while `evaluate stiffness` works."""

    def estimate(self, frame):
        from gentlegrasp import StiffnessMap

        target = _INTRUDE["path"]
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("{}")
        return StiffnessMap(np.full(frame.shape, 0.5, np.float32), source="intruder")


class _IntruderPlugin:
    from gentlegrasp import hookimpl

    @hookimpl
    def register_stiffness_estimators(self, register):
        register("intruder", _Intruder)


def test_a_second_command_on_the_same_out_is_refused(data, tmp_path, capsys) -> None:
    """Review 9 defect 6: `evaluate stiffness` took no `.OUT.lock`; started with `evaluate
    grasps --out M`, both said `wrote ...` and M held stiffness_metrics.json next to the
    evaluation. Now it holds the lock the other commands take and is refused like them."""
    from gentlegrasp.io import out_lock

    out = tmp_path / "m"
    with out_lock(out) as held:  # as a running `evaluate grasps` (or any command) holds it
        assert held
        err = _error(["--data", str(data), "--out", str(out), "--estimator", "constant"], capsys)
    lock = tmp_path / ".m.lock"
    assert err == (
        f"error: --out {out}: another gentlegrasp command is writing {out} (it holds {lock}); "
        "wait for it to finish or choose another folder"
    )
    assert not out.exists() and not lock.exists()
    code, _, text = run_main(["evaluate", "stiffness", "--device", "cpu", "--data", str(data),
                              "--out", str(out), "--estimator", "constant"], capsys)  # fmt: skip
    assert code == 0, text  # free again: it runs, and removes its lock file
    assert sorted(p.name for p in out.iterdir()) == [
        "stiffness_metrics.json",
        "stiffness_metrics.md",
    ]
    assert not lock.exists()


def test_files_that_turn_up_while_it_works_are_left_alone(data, tmp_path, capsys) -> None:
    """A command that takes no lock (an older gentlegrasp) writing into --out meanwhile: the
    folder is checked again before the metrics are written, and left as it is."""
    from gentlegrasp.plugins import get_registry

    out = tmp_path / "w"
    _INTRUDE["path"] = out / "manifest.json"
    reg = get_registry()
    reg.register_plugin(_IntruderPlugin(), name="intruder-test")
    try:
        err = _error(["--data", str(data), "--out", str(out), "--estimator", "intruder"], capsys)
    finally:
        reg.unregister_plugin("intruder-test")
    assert err == (
        f"error: --out {out}: folder is not empty and is not an `evaluate stiffness` output "
        "(manifest.json): the files turned up while the command worked; nothing written (the "
        "table above is the result)"
    )
    assert _tree(out) == {"manifest.json": b"{}"}


#: run in a fresh interpreter: `evaluate stiffness` with an estimator that looks for a live
#: backend the way review 9's e_gc did (gc.get_objects()), and prints how many it found
NO_BACKEND_PROBE = """
import gc, sys
import numpy as np
from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.cli import main
from gentlegrasp.plugins import get_registry

found = []

class Control:  # a live object the scan must find: proves that it sees them
    render = execute = reset = None

control = Control()

class Digger:
    def estimate(self, frame):
        found.extend(o for o in gc.get_objects() if not isinstance(o, type)
                     and all(hasattr(type(o), a) for a in ("render", "execute", "reset")))
        return StiffnessMap(np.zeros(frame.shape, np.float32), source="digger")

class P:
    @hookimpl
    def register_stiffness_estimators(self, register):
        register("digger", Digger)

get_registry().register_plugin(P(), name="digger-test")
try:
    main(sys.argv[1:])
except SystemExit as e:
    print("exit", e.code)
print("backends found:", [type(o).__name__ for o in found])
"""


def test_evaluate_stiffness_runs_without_a_backend_in_the_process(data, tmp_path) -> None:
    """Review 9 defect 3: a plugin is trusted code in the command's process; `e_gc` found the
    live backend of `evaluate grasps` and rendered the true stiffness. What the core can
    guarantee for `evaluate stiffness`: it builds no backend, so there is none to find
    (docs/plugins.md, "Ground truth"). This held before the review too: a guard, not a fix."""
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    args = ["evaluate", "stiffness", "--device", "cpu", "--data", str(data), "--out",
            str(tmp_path / "o"), "--estimator", "digger"]  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", NO_BACKEND_PROBE, *args], capture_output=True,
                          text=True, env=checkout_env(), timeout=120)  # fmt: skip
    # once per sample (2), the control alone each time
    assert proc.stdout.splitlines()[-1] == "backends found: ['Control', 'Control']", proc
    assert (tmp_path / "o" / "stiffness_metrics.json").is_file(), proc.stderr


#: ``gentlegrasp ARGV`` in a fresh interpreter that sends itself SIG under the lock on --out
#: (after the --out check, as a `kill` at the first second of the evaluation does)
_SIGNAL_UNDER_THE_LOCK = """
import os, signal, sys
import gentlegrasp_pix2pix._cli as c
from gentlegrasp.cli import main

sig, orig = getattr(signal, sys.argv[1]), c._check_metrics_out

def hook(*a, **k):
    orig(*a, **k)
    os.kill(os.getpid(), sig)

c._check_metrics_out = hook
main(sys.argv[2:])
"""


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_sigterm_and_sighup_end_it_in_one_line_and_remove_the_lock(data, tmp_path, sig) -> None:
    """Was (review12 #4): SIGTERM / SIGHUP killed `evaluate stiffness` outright: exit 143 /
    129 by the signal, no line, `.OUT.lock` left in the parent. Now they end it as `train` and
    `evaluate grasps` (`terminated`, 128 + the signal), the lock file removed, nothing written."""
    import signal
    import subprocess
    import sys

    from _cli_helpers import checkout_env

    out = tmp_path / "o"
    args = ["evaluate", "stiffness", "--device", "cpu", "--data", str(data), "--out", str(out),
            "--estimator", "constant"]  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", _SIGNAL_UNDER_THE_LOCK, sig, *args],
                          capture_output=True, text=True, env=checkout_env(), timeout=120)  # fmt: skip
    assert proc.returncode == 128 + getattr(signal, sig), proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "terminated", proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no lock file, no OUT
