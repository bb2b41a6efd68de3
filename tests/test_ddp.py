"""Data-parallel training under torchrun (2 CPU processes, gloo) against the single-process run,
resume of a DDP run, the batch sampler's sharding, and the CUDA precision choice (selection
logic only: no GPU here)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from _cli_helpers import run_main
from safetensors.torch import load_file
from test_pix2pix_train import write_dataset

from gentlegrasp_pix2pix._checkpoint import load_checkpoint, load_state_into
from gentlegrasp_pix2pix._dist import DistributedBatchSampler, resolve_precision
from gentlegrasp_pix2pix._networks import define_G

#: 7 samples at a global batch of 4: batches of 4 and 3, so the second batch splits 2 + 1
#: and the share weighting of an uneven batch is exercised. Instance norm and no dropout: the
#: model has no per-process statistics or random masks, so 2 processes must agree with 1.
TRAIN = ["--preset", "tiny", "--norm", "instance", "--no-dropout", "--batch-size", "4",
         "--seed", "3", "--device", "cpu", "--threads", "1", "--no-progress"]  # fmt: skip
#: per-step losses (relative) and generator outputs in [-1, 1] (absolute): 2 processes vs 1;
#: only the order of float sums differs (measured: losses within 1e-7 relative)
RTOL_LOSS, ATOL_OUTPUT = 1e-4, 1e-4


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("ddp") / "data", n=7)


#: a sitecustomize for the worker of rank 1 only: SIGTERM itself during step 2 (the 4th loss
#: check: D, then G, per step)
SIGTERM_RANK1_AT_STEP_2 = """
import os, signal
if os.environ.get("RANK") == "1":
    import gentlegrasp_pix2pix._train as t
    _orig, _n = t._check_losses, [0]
    def _check(*a, **k):
        _n[0] += 1
        if _n[0] == 4:
            os.kill(os.getpid(), signal.SIGTERM)
        return _orig(*a, **k)
    t._check_losses = _check
"""


def _torchrun(args: list[str], log: Path, *, site: Path | None = None) -> int:
    """``torchrun --standalone --nproc_per_node 2 -m gentlegrasp train ARGS``; returns its
    status (output in ``log``); ``site`` is put first on the path (a sitecustomize)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")  # PYTHONPATH (this checkout) is inherited
    if site is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
           "2", "-m", "gentlegrasp", "train", *args]  # fmt: skip
    with open(log, "wb") as f:  # its own session: a hung run is killed with all its workers
        p = subprocess.Popen(
            cmd, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        try:
            return p.wait(timeout=150)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            raise AssertionError(f"torchrun hung, killed: {log.read_text()[-2000:]}") from None


def _generator(path: Path) -> torch.nn.Module:
    ck = load_checkpoint(path, kinds=("model",))
    g = define_G(ck.model_config)
    load_state_into(g, ck.group("G"), source=path, what="generator")
    return g.eval()


def _log(run: Path) -> list[dict[str, str]]:
    with (run / "loss_log.csv").open() as f:
        return list(csv.DictReader(f))


def test_two_processes_stopped_by_one_rank_and_resumed_match_one_process(
    data: Path, tmp_path: Path, capsys
) -> None:
    one, two, site = tmp_path / "one", tmp_path / "two", tmp_path / "site"
    code, _, err = run_main(
        ["train", "--data", data, "--out", one, "--epochs", "4", *TRAIN], capsys
    )
    assert code == 0, err
    # 2 processes; rank 1 alone gets a SIGTERM during step 2: both stop after step 3 (the
    # request is agreed on at the next step), mid-epoch, and rank 0 saves the checkpoint
    site.mkdir()
    (site / "sitecustomize.py").write_text(SIGTERM_RANK1_AT_STEP_2)
    run = ["--data", str(data), "--out", str(two), "--epochs", "4", *TRAIN]
    log = tmp_path / "a.log"
    assert _torchrun(run, log, site=site) != 0  # the workers exit 130 (interrupted)
    assert "interrupted after step 3" in log.read_text(), log.read_text()  # rank 0's message
    assert "FutureWarning" not in log.read_text()  # was: DDP's deprecated broadcast_buffers
    assert len(_log(two)) == 3  # rank 0 alone logs: 3 rows, not 6
    ck = load_file(two / "checkpoints" / "last.safetensors")
    assert "rng.torch.rank1" in ck  # every rank's generator is kept for the resume
    state = json.loads((two / "checkpoints" / "last.json").read_text())["state"]
    assert (state["step"], state["epoch"], state["batch"], state["world_size"]) == (3, 1, 1, 2)
    log = tmp_path / "b.log"
    assert _torchrun([*run, "--resume", "--ddp"], log) == 0, log.read_text()
    assert "resuming" in log.read_text()

    a, b = _log(one), _log(two)
    assert [r["step"] for r in b] == [r["step"] for r in a] == [str(i) for i in range(1, 9)]
    for ra, rb in zip(a, b, strict=True):
        assert ra["lr"] == rb["lr"]
        for k in ("G_GAN", "G_L1", "D_real", "D_fake"):
            assert float(rb[k]) == pytest.approx(float(ra[k]), rel=RTOL_LOSS), (ra["step"], k)
    # the generators compute the same function. (Not every weight agrees: a conv bias right
    # before an instance norm has a true gradient of 0, so Adam turns float noise of either
    # run into +-lr steps; such a bias cannot change the output.)
    ga, gb = _generator(one / "model.safetensors"), _generator(two / "model.safetensors")
    x = torch.rand(3, 1, 32, 32, generator=torch.Generator().manual_seed(0)) * 2 - 1
    with torch.no_grad():
        worst = float((ga(x) - gb(x)).abs().max())
    assert worst < ATOL_OUTPUT
    assert a[0]["G_L1"] != a[-1]["G_L1"]  # it trained: the runs compared are not just the init
    assert not list(two.glob("**/*rank1*"))  # no per-rank files in the run folder


def test_sampler_shards_are_the_single_process_batches() -> None:
    n, bs, seed = 7, 4, 3
    for world in (1, 2, 3, 5):  # 5 > the last batch of 3: two ranks get nothing of it
        samplers = [
            DistributedBatchSampler(n, bs, seed=seed, num_replicas=world, rank=r)
            for r in range(world)
        ]
        for epoch in (0, 1):
            order = np.random.default_rng([seed, epoch]).permutation(n)  # the run's order
            want = [order[i : i + bs] for i in range(0, n, bs)]
            for s in samplers:
                s.set_epoch(epoch)
            for b, batch in enumerate(want):
                parts = [s.shard(s.batches()[b]) for s in samplers]
                got = np.concatenate([p for p, share in parts if share > 0])
                assert got.tolist() == batch.tolist()  # every sample once, in order
                assert sum(share for _, share in parts) == pytest.approx(1.0)
                for p, share in parts:
                    assert share == (len(p) / len(batch) if share else 0.0)
            assert sorted(i for s in samplers for i in s) == list(range(n))
            assert sum(len(s) for s in samplers) == n
    s0 = DistributedBatchSampler(n, bs, seed=seed, num_replicas=1, rank=0)
    s0.set_epoch(0)
    e0 = list(s0)
    s0.set_epoch(1)
    assert list(s0) != e0  # set_epoch reshuffles


def test_precision_choice_without_a_gpu() -> None:
    cpu = resolve_precision("cpu", "auto")
    assert cpu.autocast is None and not cpu.scaler and not cpu.channels_last
    for amp in ("bf16", "fp16"):
        with pytest.raises(ValueError, match=f"--amp {amp}: mixed precision needs --device cuda"):
            resolve_precision("cpu", amp)
    with pytest.raises(ValueError, match="--channels-last: only with --device cuda"):
        resolve_precision("cpu", "auto", True)
    bf = resolve_precision("cuda", "auto", bf16_supported=True)
    assert (bf.autocast, bf.scaler, bf.channels_last) == (torch.bfloat16, False, True)
    fp = resolve_precision("cuda", "auto", bf16_supported=False)  # e.g. a V100 or T4
    assert (fp.autocast, fp.scaler, fp.channels_last) == (torch.float16, True, True)
    assert resolve_precision("cuda", "fp16", bf16_supported=True).scaler
    off = resolve_precision("cuda", "off")
    assert (off.autocast, off.scaler, off.channels_last) == (None, False, False)
    assert not resolve_precision("cuda", "bf16", False).channels_last
    with pytest.raises(ValueError, match="amp: expected one of auto, off, bf16, fp16"):
        resolve_precision("cuda", "fp8")


def test_cli_refuses_gpu_precision_on_cpu_and_ddp_outside_torchrun(
    data: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    for var in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(var, raising=False)
    base = ["train", "--data", data, "--out", tmp_path / "r", *TRAIN]
    code, _, err = run_main([*base, "--amp", "bf16"], capsys)
    assert code == 2 and "--amp bf16: mixed precision needs --device cuda" in err
    code, _, err = run_main([*base, "--ddp"], capsys)
    assert code == 2 and "--ddp: not started by torchrun" in err
    assert "Traceback" not in err and not (tmp_path / "r").exists()


def test_mixed_precision_step_runs_end_to_end_with_cpu_bf16_standing_in(
    data: Path, tmp_path: Path
) -> None:
    """The CUDA step (autocast, GradScaler, channels-last, scaler state in the checkpoint,
    resume) on the CPU: CPU autocast does bf16, and the CUDA GradScaler disables itself
    without CUDA, so only the numbers' precision differs from a GPU run."""
    import time
    import warnings

    from gentlegrasp_pix2pix import TrainConfig, model_config_from_preset
    from gentlegrasp_pix2pix._dist import Precision
    from gentlegrasp_pix2pix._train import _train

    cfg = TrainConfig(
        model=model_config_from_preset("tiny", input="depth"),
        n_epochs=1,
        n_epochs_decay=1,
        batch_size=4,
        seed=3,
        sample_images=1,
    )
    prec = Precision(autocast=torch.bfloat16, scaler=True, channels_last=True)
    seen: list[dict[str, float]] = []
    kw = dict(dev=torch.device("cpu"), threads=1, progress=False, verbose=False,
              export_dtype="float32", console=None, dist_ctx=None, prec=prec)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "GradScaler is enabled, but CUDA is not available"
        half = cfg.model_copy(update={"n_epochs_decay": 0})
        _train(data, tmp_path / "r", half, resume=False, on_step=lambda s, v: seen.append(v),
               t_start=time.perf_counter(), **kw)  # fmt: skip
        ck = load_checkpoint(tmp_path / "r" / "checkpoints" / "last.safetensors")
        assert "amp_scaler" in ck.info["state"]
        res = _train(data, tmp_path / "r", cfg, resume=True, on_step=lambda s, v: seen.append(v),
                     t_start=time.perf_counter(), **kw)  # fmt: skip
    assert res.steps == 4 and res.epochs_done == 2
    assert len(seen) == 4 and all(np.isfinite(list(v.values())).all() for v in seen)
    assert len(_log(tmp_path / "r")) == 4


def test_torchrun_summary_gets_the_error_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Under torchrun ($TORCHELASTIC_ERROR_FILE set) the one-line error also goes into the
    worker's error file, in the format torchrun's summary prints (was: "To enable traceback
    see: ...")."""
    err = tmp_path / "attempt_0" / "1" / "error.json"
    monkeypatch.setenv("TORCHELASTIC_ERROR_FILE", str(err))
    code, out, text = run_main(
        ["train", "--data", tmp_path / "nonexist", "--out", tmp_path / "tt2"], capsys
    )
    assert code == 2 and text.startswith("error: ") and "dataset folder not found" in text
    assert len(text.strip().splitlines()) == 1 and not out, text
    msg = json.loads(err.read_text())["message"]
    assert msg["message"] == text.strip()
    assert msg["extraInfo"]["py_callstack"] == text.strip()
    int(msg["extraInfo"]["timestamp"])


def test_torchrun_bad_input_fails_before_the_group_with_one_line_per_rank(tmp_path: Path) -> None:
    """Each rank's error is its one line, and torchrun's summary box names it (torchrun's own
    traceback above the box cannot be changed; docs/scaling.md says how to read it)."""
    log = tmp_path / "t.log"
    args = ["--preset", "tiny", "--data", str(tmp_path / "nonexist"), "--out", str(tmp_path / "o")]
    assert _torchrun([*args, "--epochs", "1"], log) == 1
    text = log.read_text()
    want = "error: --data " + str(tmp_path / "nonexist") + ": dataset folder not found"
    assert any(ln.startswith(want) for ln in text.splitlines()), text
    assert f"traceback : {want}" in text, text  # the Root Cause entry of the summary
    assert "To enable traceback see" not in text.split("Root Cause")[-1], text
    assert not (tmp_path / "o").exists()
