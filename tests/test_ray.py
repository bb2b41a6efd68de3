"""``generate --ray`` and ``evaluate grasps --ray`` on a local Ray of 2 CPUs: the files of the
local run byte for byte, resumable after the driver is SIGKILLed, and clear one-line errors
when Ray is missing or no cluster answers at the address."""

from __future__ import annotations

import contextlib
import http.server
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from _cli_helpers import run_main

from gentlegrasp.dataset import SAMPLE_FILES, GenerateArgs, generate

GEN = ["--backend", "pybullet", "--split", "train", "--size", "48", "--mode", "mixed",
       "--items-per-scene", "2"]  # fmt: skip
GEN_ARGS = GenerateArgs(
    backend="pybullet", split="train", scenes=3, size=48, mode="mixed", items_per_scene=2
)

#: loaded by the generating subprocess only (its parent is this test process): the driver
#: SIGKILLs itself as it is about to write its second returned sample
KILL_DRIVER = """
import os, signal
if os.getppid() == int(os.environ.get("GG_TEST_PARENT", "-1")):
    import gentlegrasp.dataset as d
    _orig, _n = d._write_ray_sample, []
    def _write(out, index, files):
        if _n:
            os.kill(os.getpid(), signal.SIGKILL)
        _n.append(index)
        _orig(out, index, files)
    d._write_ray_sample = _write
"""

#: as KILL_DRIVER, but a SIGTERM to itself (what `timeout`, systemd or a batch system send)
TERM_DRIVER = KILL_DRIVER.replace("signal.SIGKILL", "signal.SIGTERM")


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _ray_processes_of(session_dir_marker: str) -> list[int]:
    """PIDs of live processes whose command line mentions ``session_dir_marker``."""
    pids = []
    for d in Path("/proc").glob("[0-9]*"):
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if session_dir_marker in cmd:
            pids.append(int(d.name))
    return pids


def _generate_on_ray(site: Path, driver: str, out: Path, **run: Any) -> subprocess.CompletedProcess:
    """``generate --ray`` of 3 scenes on 2 workers into ``out``, in a subprocess that loads
    ``driver`` as its ``sitecustomize`` (from folder ``site``, made here) and has its own Ray
    session folder; returns once that session's processes are gone (asserted: Ray's reaper ends
    the local cluster of a dead driver, within 30 s). ``run``: ``subprocess.run``'s output
    arguments."""
    site.mkdir()
    (site / "sitecustomize.py").write_text(driver)
    env = dict(os.environ, GG_TEST_PARENT=str(os.getpid()))
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    # this run's own Ray session folder, to find its processes (short: Ray's socket paths)
    tmp_ray = Path(tempfile.mkdtemp(prefix="ggray-", dir="/tmp"))
    env["RAY_TMPDIR"] = str(tmp_ray)
    cmd = [sys.executable, "-m", "gentlegrasp.cli", "generate", *GEN, "--scenes", "3",
           "--out", str(out), "--no-progress", "--ray", "--workers", "2"]  # fmt: skip
    try:
        proc = subprocess.run(cmd, env=env, timeout=240, **run)
        deadline = time.time() + 30
        while _ray_processes_of(str(tmp_ray)) and time.time() < deadline:
            time.sleep(0.5)
        assert not _ray_processes_of(str(tmp_ray)), "the driver's Ray processes live on"
    finally:
        shutil.rmtree(tmp_ray, ignore_errors=True)
    return proc


def test_generate_on_ray_is_the_local_dataset_and_resumes_after_a_killed_driver(tmp_path, capsys):
    ref, cut, site = tmp_path / "ref", tmp_path / "cut", tmp_path / "site"
    generate(GEN_ARGS, ref, progress=False)  # the local run, one process

    with open(tmp_path / "cut.log", "wb") as log:
        proc = _generate_on_ray(site, KILL_DRIVER, cut, stdout=log, stderr=subprocess.STDOUT)
    assert proc.returncode == -signal.SIGKILL, (tmp_path / "cut.log").read_text()
    samples = cut / "samples"
    done = sorted(d.name for d in samples.glob("[0-9]*"))
    assert len(done) == 1  # the driver wrote one sample, then died before the second
    assert all((samples / done[0] / f).is_file() for f in SAMPLE_FILES)
    assert (samples / done[0] / "rgb.png").read_bytes() == (
        ref / "samples" / done[0] / "rgb.png"
    ).read_bytes()
    kept = (samples / done[0] / "meta.json").stat().st_mtime_ns

    # the same command finishes the dataset: the local run's files byte for byte
    argv = ["generate", *GEN, "--scenes", "3", "--out", cut, "--ray", "--workers", "2"]
    code, out, err = run_main(argv, capsys)
    assert code == 0, err
    # the kept sample and the two new ones (the bar is drawn on a terminal's stderr only since
    # review 30 D9, so the result line says it; the kept one is not made again, below)
    assert out.strip().splitlines()[-1] == f"{cut}: 3 samples (pybullet, train, 48x48)", out
    assert (samples / done[0] / "meta.json").stat().st_mtime_ns == kept  # not made again
    a, b = _tree(ref), _tree(cut)
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k] == b[k], f"{k} differs from the local run"


def _eval_argv(out: Path, *extra: str) -> list[str]:
    return ["evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scenes", "3",
            "--scorer", "fge", "--scorer", "eq8", "--estimator", "ground_truth", "--size", "64",
            "--no-progress", "--out", str(out), *extra]  # fmt: skip


def _scene(path: Path) -> dict:
    d = json.loads(path.read_text())
    d.pop("seconds")
    for r in d["attempts"]:
        r.pop("seconds")
    return d


def test_without_ray_the_flag_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    for argv in (
        ["generate", *GEN, "--scenes", "2", "--out", tmp_path / "g", "--ray"],
        _eval_argv(tmp_path / "e", "--ray"),
    ):
        t0 = time.perf_counter()
        code, _, err = run_main(argv, capsys)
        assert code == 2
        assert err.startswith("error: --ray: Ray is not installed")
        assert "pip install 'gentlegrasp[ray]'" in err and len(err.strip().splitlines()) == 1
        assert time.perf_counter() - t0 < 5
    assert not (tmp_path / "g").exists() and not (tmp_path / "e").exists()


def test_an_address_where_no_cluster_answers_is_refused_quickly(tmp_path, capsys):
    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    code, _, err = run_main(
        ["generate", *GEN, "--scenes", "2", "--out", tmp_path / "g", "--ray", f"127.0.0.1:{port}"],
        capsys,
    )
    assert code == 2
    assert f"--ray 127.0.0.1:{port}: no Ray cluster answers there" in err
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "g").exists()


@contextlib.contextmanager
def _not_ray(kind: str) -> Iterator[int]:
    """A port on 127.0.0.1 where something other than Ray listens: an HTTP/1 server (as the
    dashboard on 8265 is) or a listener that accepts and never answers; yields the port."""
    if kind == "http":
        server = http.server.ThreadingHTTPServer(
            ("127.0.0.1", 0), http.server.BaseHTTPRequestHandler
        )
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        try:
            yield server.server_address[1]
        finally:
            server.shutdown()
            server.server_close()
    else:
        with socket.socket() as s:  # the kernel completes the handshake; nobody reads
            s.bind(("127.0.0.1", 0))
            s.listen()
            yield s.getsockname()[1]


@pytest.mark.parametrize("kind", ["http", "silent"])
def test_an_address_where_another_service_listens_is_refused_quickly(tmp_path, kind):
    """A listening port that is not a Ray GCS (the dashboard's HTTP port, a silent one) is
    refused in one line, before Ray is started; Ray itself retried for minutes, logging."""
    with _not_ray(kind) as port:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "gentlegrasp.cli", "generate", *GEN, "--scenes", "1",
             "--out", str(tmp_path / "g"), "--no-progress", "--ray", f"127.0.0.1:{port}"],
            capture_output=True, text=True, timeout=90,
        )  # fmt: skip
        took = time.perf_counter() - t0
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(f"error: --ray 127.0.0.1:{port}: this is not a Ray cluster")
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr  # no Ray log lines
    assert took < 30  # a hang guard: the probe's own limit is 3 s
    assert not (tmp_path / "g").exists()


def test_the_probe_accepts_a_ray_gcs_and_a_grpc_server(local_ray):
    """What the probe lets through: the GCS of a running Ray (``HOST:PORT``) and a gRPC server
    as a Ray Client server is (``ray://HOST:10001``)."""
    from concurrent.futures import ThreadPoolExecutor

    import grpc

    from gentlegrasp._ray import _probe

    _probe(local_ray.get_runtime_context().gcs_address)
    server = grpc.server(ThreadPoolExecutor(max_workers=1))
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    try:
        _probe(f"ray://127.0.0.1:{port}")
    finally:
        server.stop(None)


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray of 2 CPUs for the tests below (the CLI uses an open session as it is;
    the generate test above starts and stops the CLI's own)."""
    from gentlegrasp._ray import ray_session

    with ray_session(None, num_cpus=2) as ray:
        yield ray


def test_evaluate_on_ray_resumes_a_local_run_to_the_same_summary(tmp_path, capsys, local_ray):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    code, _, err = run_main(_eval_argv(ref), capsys)
    assert code == 0, err
    shutil.copytree(ref, cut)
    for name in ("000000.json", "000000.npz", "000002.json", "000002.npz", "summary.json"):
        (cut / "scenes" / name if name != "summary.json" else cut / name).unlink()
    code, out, err = run_main(_eval_argv(cut, "--ray", "--workers", "2"), capsys)
    assert code == 0, err
    assert "resuming, 1/3 scenes already done" in out
    assert "2 scene(s), 4 attempt(s)" in out and "2 Ray actor(s)" in out
    assert (cut / "summary.json").read_bytes() == (ref / "summary.json").read_bytes()
    for i in (0, 2):  # the scenes the Ray workers made, as the driver wrote them
        assert _scene(cut / "scenes" / f"{i:06d}.json") == _scene(ref / "scenes" / f"{i:06d}.json")
        assert (cut / "scenes" / f"{i:06d}.npz").read_bytes() == (
            ref / "scenes" / f"{i:06d}.npz"
        ).read_bytes()
    run = json.loads((cut / "run.json").read_text())["runs"][-1]
    assert run["executor"] == "ray" and run["workers"] == 2 and run["attempts_run"] == 4


def test_worker_errors_reach_the_driver_as_one_line(local_ray):
    """A UserError in an actor's set-up or task is the driver's one-line error (exit 2);
    any other exception becomes a one-line error with exit status 1. (The generate and
    evaluate tests above cover the results of tasks that work.)"""
    import math

    from gentlegrasp._ray import ray_map
    from gentlegrasp.dataset import check_args
    from gentlegrasp.errors import UserError

    bad = GenerateArgs(backend="pybullet", split="train", scenes=0)  # check_args refuses it
    got: list[tuple[int, float]] = []
    ray = local_ray
    with pytest.raises(UserError) as e:
        ray_map(ray, init=check_args, init_args=(bad, 1), work=math.sqrt, items=[4, 9],
                actors=2, on_result=lambda i, r: None)  # fmt: skip
    assert str(e.value) == "--scenes: expected 1-1000000, got 0" and e.value.exit_code == 2
    with pytest.raises(UserError) as e:
        ray_map(ray, init=check_args, init_args=(GEN_ARGS, 1), work=math.sqrt,
                items=[4, -1, 9], actors=2, on_result=lambda i, r: got.append((i, r)))  # fmt: skip
    assert e.value.exit_code == 1
    assert "a Ray worker failed (ValueError: math domain error)" in str(e.value)
    assert set(got) <= {(4, 2.0), (9, 3.0)}  # what finished before the failure, if anything


def _listening_sockets_of(pids: set[int]) -> list[tuple[int, str, int]]:
    """``(pid, ip, port)`` of every TCP socket in LISTEN state that one of ``pids`` holds
    (linux ``/proc/net/tcp`` and ``tcp6``, decoded here independently of Ray)."""
    import ipaddress

    listening: dict[str, tuple[str, int]] = {}  # socket inode -> (ip, port)
    for name in ("tcp", "tcp6"):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            f = line.split()
            if f[3] != "0A":  # TCP_LISTEN
                continue
            hexip, hexport = f[1].split(":")
            raw = bytes.fromhex(hexip)  # 32-bit words in host (little-endian) order
            raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
            ip = ipaddress.ip_address(raw)
            ip = getattr(ip, "ipv4_mapped", None) or ip  # ::ffff:127.0.0.1 is 127.0.0.1
            listening[f[9]] = (str(ip), int(hexport, 16))
    found = []
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:[") and target[8:-1] in listening:
                found.append((pid, *listening[target[8:-1]]))
    return found


def _descendants(root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for d in Path("/proc").glob("[0-9]*"):
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(d.name))
    out, todo = {root}, [root]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs linux /proc/net/tcp")
def test_the_local_ray_listens_on_loopback_only(local_ray):
    """Ray has no authentication: the local Ray that `--ray` starts (GCS, raylet, agents,
    the actors and this driver) must not listen on any other interface."""
    import ipaddress
    import math

    from gentlegrasp._ray import ray_map
    from gentlegrasp.dataset import check_args

    seen: list[list[tuple[int, str, int]]] = []

    def look(_item: int, _result: float) -> None:  # runs while the actors are alive
        seen.append(_listening_sockets_of(_descendants(os.getpid())))

    ray_map(local_ray, init=check_args, init_args=(GEN_ARGS, 1), work=math.sqrt,
            items=[4, 9], actors=2, on_result=look)  # fmt: skip
    socks = [s for found in seen for s in found]
    pids = {pid for pid, _, _ in socks}
    assert len(pids) >= 4, socks  # driver, gcs_server, raylet, actors: really looked at them
    assert [s for s in socks if not ipaddress.ip_address(s[1]).is_loopback] == []


def test_sigterm_ends_a_ray_driver_with_one_line_and_resumable_output(tmp_path, capsys):
    """SIGTERM to `generate --ray` ends it like the local run: exit 143, one line, the
    complete samples kept, no Ray process left; it was a C++ stack trace and exit 134."""
    cut, site = tmp_path / "cut", tmp_path / "site"
    proc = _generate_on_ray(site, TERM_DRIVER, cut, capture_output=True, text=True)
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.strip() == "terminated", proc.stderr
    done = sorted(d.name for d in (cut / "samples").iterdir())
    assert 1 <= len(done) <= 3 and all(n.isdigit() for n in done), done  # no temporary left
    for n in done:
        assert all((cut / "samples" / n / f).is_file() for f in SAMPLE_FILES)


def test_a_local_ray_off_loopback_is_warned_about(capsys):
    """Should a Ray version ignore the loopback switch, the command says where it listens."""
    from types import SimpleNamespace

    from gentlegrasp._ray import _warn_unless_loopback

    for ip, warned in (("127.0.0.1", False), ("::1", False), ("192.0.2.2", True)):
        fake = SimpleNamespace(util=SimpleNamespace(get_node_ip_address=lambda ip=ip: ip))
        _warn_unless_loopback(fake)
        err = capsys.readouterr().err
        assert (
            f"warning: --ray: the local Ray listens on {ip}, not only 127.0.0.1" in err
        ) is warned
