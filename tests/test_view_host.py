"""``gentlegrasp view --host`` (hostile CLI review, f1 item 3): an IPv4-mapped loopback address
is served (it hung silently: asyncio binds IPv6 sockets IPv6-only, viser then waited for ever for
its server thread), and a server that cannot bind is one error within seconds, never a hang."""

from __future__ import annotations

import select
import subprocess
import sys
import time

import pytest
from _cli_helpers import checkout_env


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


def test_view_ipv4_mapped_host_prints_the_url(tmp_path):
    """``gentlegrasp view OUT --host ::ffff:127.0.0.1`` prints its URL and serves (it hung
    silently); the process is stopped after the URL appears."""
    from test_bad_input_detect_view import write_result

    folder = write_result(tmp_path / "run")
    p = subprocess.Popen(
        [sys.executable, "-m", "gentlegrasp.cli", "view", str(folder)]
        + ["--host", "::ffff:127.0.0.1", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=checkout_env(),
    )
    try:
        deadline = time.monotonic() + 60
        line = ""
        while time.monotonic() < deadline:
            ready, _, _ = select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break  # the hang: nothing printed
            line = p.stdout.readline()
            if line.startswith("gentlegrasp viewer: ") or not line:
                break
        assert line.startswith("gentlegrasp viewer: http://127.0.0.1:"), (line, p.poll())
    finally:
        p.kill()
        p.communicate(timeout=10)
