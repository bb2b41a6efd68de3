"""``gentlegrasp view --host`` (hostile CLI review, f1 item 3): an IPv4-mapped loopback address
is served (it hung silently: asyncio binds IPv6 sockets IPv6-only, viser then waited for ever for
its server thread), and a server that cannot bind is one error within seconds, never a hang.
``view`` announces its URL once: viser's own URL panel is not printed."""

from __future__ import annotations

import select
import subprocess
import sys
import threading
import time

import pytest
from _cli_helpers import checkout_env, reaped


def test_check_bind_and_viewer_take_an_ipv4_mapped_loopback():
    """``::ffff:127.0.0.1`` is loopback: bound as 127.0.0.1 (the server used to hang on it)."""
    from gentlegrasp.viewer import bind_address, check_bind, start_server

    assert bind_address("::ffff:127.0.0.1") == "127.0.0.1"
    assert bind_address("::1") == "::1" and bind_address("localhost") == "127.0.0.1"
    port, loopback = check_bind("::ffff:127.0.0.1", 0)
    assert loopback
    t0 = time.monotonic()
    server, url = start_server("::ffff:127.0.0.1", 0)
    try:
        assert url == f"http://127.0.0.1:{server.get_port()}"
        assert time.monotonic() - t0 < 10
    finally:
        server.stop()


def test_server_that_cannot_bind_is_an_error_not_a_hang():
    """When viser cannot bind (here: an address not on this machine, past check_bind) its
    constructor would wait forever; start gives a UserError within a few seconds."""
    from gentlegrasp.errors import UserError
    from gentlegrasp.viewer import _start_viser

    t0 = time.monotonic()
    with pytest.raises(UserError, match=r"--host 192\.0\.2\.1 --port 8190: .*could not listen"):
        _start_viser("192.0.2.1", 8190, host="192.0.2.1")
    assert time.monotonic() - t0 < 5


def _view_until_url(folder, host: str) -> tuple[subprocess.Popen, list[str]]:
    """Start ``gentlegrasp view FOLDER --host HOST --port 0`` and read its stdout until the
    viewer's URL line, the end of the output or 60 s of silence (a hang); the lines read (the
    last one "" when nothing more came)."""
    return _until_url(["view", str(folder), "--host", host, "--port", "0"])


def _until_url(
    argv: list[str], until: str = "gentlegrasp viewer: "
) -> tuple[subprocess.Popen, list[str]]:
    """Start ``gentlegrasp ARGV`` and read its stdout as :func:`_view_until_url` does, up to
    the first line that holds ``until``."""
    p = subprocess.Popen(
        [sys.executable, "-m", "gentlegrasp", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=checkout_env(),
    )
    deadline = time.monotonic() + 60
    seen: list[str] = []
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))
            line = p.stdout.readline() if ready else ""  # not ready: the hang, nothing printed
            seen.append(line)
            if until in line or not line:
                break
    except BaseException:
        p.kill()
        p.communicate(timeout=10)
        raise
    return p, seen or [""]


def test_view_ipv4_mapped_host_prints_the_url(tmp_path):
    """``gentlegrasp view OUT --host ::ffff:127.0.0.1`` prints its URL and serves (it hung
    silently); the process is stopped after the URL appears."""
    from test_bad_input_detect_view import write_result

    p, seen = _view_until_url(write_result(tmp_path / "run"), "::ffff:127.0.0.1")
    try:
        line = seen[-1]
        assert line.startswith("gentlegrasp viewer: http://127.0.0.1:"), (line, p.poll())
    finally:
        p.kill()
        p.communicate(timeout=10)


@pytest.mark.parametrize("host", ["127.0.0.1", "0.0.0.0"])
def test_view_announces_its_url_once(tmp_path, host):
    """``gentlegrasp view`` printed two announcements of where it serves: viser's own panel
    (``HTTP http://...``, ``Websocket ws://...``, printed by its constructor even with
    ``verbose=False``) and then the viewer's line. Now the viewer's line is the only URL in
    the whole output (stdout and stderr, until Ctrl-C), and a non-loopback host still warns."""
    import re
    import signal

    from gentlegrasp._viewer.synthetic import write_synthetic_run

    p, seen = _view_until_url(write_synthetic_run(tmp_path / "run", width=32, height=24, n=2), host)
    with reaped(p):
        assert seen[-1].startswith(f"gentlegrasp viewer: http://{host}:"), (seen, p.poll())
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        rest, err = p.communicate(timeout=30)
    out = "".join(seen) + rest
    urls = re.findall(r"\b(?:https?|wss?)://\S+", out + err)
    port = seen[-1].split()[2].rsplit(":", 1)[1]
    assert urls == [f"http://{host}:{port}"], (out, err)
    assert "viser" not in out, out
    warned = f"warning: --host {host} serves this result beyond this machine" in err
    assert warned == (host == "0.0.0.0") and ("NO authentication" in err) == warned, err
    assert err.strip().splitlines()[-1] == "interrupted", err


@pytest.mark.parametrize(
    ("command", "sig"), [("view", "SIGTERM"), ("view", "SIGHUP"), ("run --view", "SIGTERM")]
)
def test_sigterm_or_sighup_while_it_serves_prints_terminated(tmp_path, command, sig):
    """Was: SIGTERM / SIGHUP while `view` (or `run --view`, after its `wrote ...`) served
    killed it outright: status 143 / 129 by the signal and no line. Now it ends as Ctrl-C
    does, with the line the commands give for these signals earlier: `terminated`, 143 / 129,
    the server stopped."""
    import signal

    from gentlegrasp._viewer.synthetic import write_synthetic_run

    if command == "view":
        folder = write_synthetic_run(tmp_path / "run", width=32, height=24, n=1)
        argv = ["view", str(folder), "--port", "0"]
    else:
        cfg = tmp_path / "c.yaml"  # the shipped example, as small and quick as it goes
        cfg.write_text(
            "backend: {type: pybullet}\nsensor: {type: sr305, width: 64, height: 64, seed: 0}\n"
            "estimator: {type: ground_truth}\nscorer: {type: fge}\n"
            "scene: {mode: table, split: unknown, items: [snack_box], seed: 0}\n"
        )
        argv = ["run", str(cfg), "--out", str(tmp_path / "out"), "--view", "--view-port", "0"]
    p, seen = _until_url(argv, until="Ctrl-C to stop")  # `run --view`: after the run
    with reaped(p):
        assert seen[-1].startswith("gentlegrasp viewer: http://"), (seen, p.poll())
        if command != "view":
            assert any(x.startswith("wrote ") for x in seen), seen
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=30)
    assert p.returncode == 128 + getattr(signal, sig), (p.returncode, err)  # before: -15 / -1
    assert err.strip().splitlines()[-1] == "terminated", err
    assert "Traceback" not in err


def test_the_serve_api_leaves_sigterm_to_its_caller(tmp_path):
    """Was (review15 D4): `gentlegrasp.viewer.serve()` called from a user's script turned
    SIGTERM into a `Terminated: 15` traceback and exit 1. Now only the commands install that
    handling: the script ends by the signal, as before (-15), with no traceback."""
    import signal

    from gentlegrasp._viewer.synthetic import write_synthetic_run

    folder = write_synthetic_run(tmp_path / "run", width=32, height=24, n=1)
    code = f"from gentlegrasp.viewer import serve; serve({str(folder)!r}, port=0)"
    p = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=checkout_env(),
    )
    with reaped(p):
        deadline, line = time.monotonic() + 60, ""
        while time.monotonic() < deadline and "Ctrl-C to stop" not in line:
            ready, _, _ = select.select([p.stdout], [], [], 1)
            line = p.stdout.readline() if ready else line
            assert ready == [] or line, p.stderr.read()
        assert "Ctrl-C to stop" in line
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    assert p.returncode == -signal.SIGTERM, (p.returncode, err)  # before: 1
    assert "Traceback" not in err and "Terminated" not in err, err


def test_only_viser_s_url_panel_is_dropped_and_only_while_it_starts(capsys):
    """The filter drops one object: the panel titled viser printed by the starting thread.
    Other prints from that thread (viser's client build or version messages, any error),
    the same panel from any other thread and everything after the start are printed."""
    import rich
    from rich.panel import Panel

    from gentlegrasp.viewer import _without_viser_banner

    real = rich.print
    banner = Panel("HTTP http://127.0.0.1:1", title="[bold]viser[/bold]")
    other = []
    with _without_viser_banner(threading.current_thread()):
        rich.print(banner)
        rich.print("(viser) Version mismatch - connection rejected")
        rich.print(Panel("something else", title="other"))
        t = threading.Thread(
            target=lambda: rich.print(Panel("from elsewhere", title="[bold]viser[/bold]"))
        )
        t.start()
        t.join()
        other.append(rich.print is not real)
    assert other == [True] and rich.print is real
    rich.print(Panel("after the start", title="[bold]viser[/bold]"))
    out = capsys.readouterr().out
    assert "http://127.0.0.1:1" not in out
    for text in ("Version mismatch", "something else", "from elsewhere", "after the start"):
        assert text in out, out


@pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit])
def test_a_signal_during_the_scene_build_leaves_no_viser_line(tmp_path, monkeypatch, capsys, exc):
    """Review 37 D4: Ctrl-C (KeyboardInterrupt) or SIGTERM (the commands' SystemExit) while
    ``serve`` builds the scene stopped the server with viser's "(viser) Server stopped" line
    before the command's own ``interrupted`` / ``terminated``; it is silenced as after serving.
    The interruption is raised from ``build_scene`` itself (no timing)."""
    from gentlegrasp import viewer
    from gentlegrasp._viewer.synthetic import write_synthetic_run

    folder = write_synthetic_run(tmp_path / "run", width=32, height=24, n=1)
    stopped = []

    def interrupted(server, data, **kw):
        stopped.append(server)
        raise exc()

    monkeypatch.setattr(viewer, "build_scene", interrupted)
    capsys.readouterr()
    with pytest.raises(exc):
        viewer.serve(folder, port=0, block=False)
    out, err = capsys.readouterr()
    assert stopped and "Server stopped" not in out + err, (out, err)
