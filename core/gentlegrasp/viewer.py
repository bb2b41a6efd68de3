"""Browse grasp candidates in the browser (viser): the captured point cloud in the world frame,
coloured by RGB or by stiffness (estimated, ground truth, |error|; viridis with a legend), every
candidate drawn as a Robotiq 2F-140 at its 6-DoF pose with the fingertips at ``depth_m``
(coloured by score; the selected one opaque, the others faded), camera buttons, the selected
candidate's numbers and the executed grasp's outcome. See docs/viewer.md.

``gentlegrasp view OUT`` opens the output of ``run`` (``result.json`` + ``frame.npz``),
``demo``, ``detect`` or an evaluation (folder adapters in :mod:`gentlegrasp._viewer.sources`)
on http://127.0.0.1:8080 by default. The files are schema-checked before the server starts
(the npz without pickles, array sizes from its headers first); ``--host`` must be an IP
address of this machine (a non-loopback one warns: the viewer has no authentication) and
``--port`` 0-65535 (0 = any free port; a taken port moves to the next free one, with a
warning on stderr). Over HTTP only viser's client page is served, no file of the folder.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import logging
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ._viewer.files import MAX_POINTS, ViewerData, load_result  # public here
from .errors import UserError

__all__ = [
    "MAX_POINTS",
    "ViewerData",
    "build_scene",
    "check_bind",
    "load_result",
    "point_cloud",
    "serve",
]


def point_cloud(
    arrays: dict[str, np.ndarray], *, color_by: str = "rgb"
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame points (N, 3) float32 and colours (N, 3) uint8 of the valid depth pixels.

    ``color_by``: ``rgb``, ``stiffness`` (estimated), ``stiffness_gt`` or ``error``
    (|estimated - truth|); stiffness in viridis (see :mod:`gentlegrasp._viewer.scene`).
    """
    from ._viewer.scene import COLOUR_MODES, _backproject, colour_image, modes_of

    if color_by not in COLOUR_MODES:
        raise UserError(
            f"colour by: expected 'rgb', 'stiffness', 'stiffness_gt' or 'error', got {color_by!r}"
        )
    if color_by not in modes_of(arrays):
        raise UserError(f"colour by {color_by!r}: this result has no map for it")
    pts, ok = _backproject(arrays)
    cols = colour_image(arrays, color_by)[ok]
    return pts, np.ascontiguousarray(cols, dtype=np.uint8)


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    from .world.transforms import quat_wxyz

    q = quat_wxyz(R)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def build_scene(server: Any, data: ViewerData | Any, *, keep: bool = False) -> dict[str, Any]:
    """Populate a ``viser.ViserServer`` (replacing what it showed) with a result
    (:class:`ViewerData`) or an opened folder (``_viewer.sources.Collection``); returns the
    handles (for tests): ``cloud``, ``grasps`` (the drawn grippers), ``colour``, ``rank``,
    ``pick``, ``only``, ``info``, ``outcome`` and ``view`` (the state object). ``keep``: where
    the server shows a view already, update it in place keeping what its users set
    (colouring, point size, density, frustum, camera, rank, ...: ``SceneView.replace``), as
    ``run --view`` does at each stage."""
    from ._viewer.scene import build
    from ._viewer.sources import Collection, Pick, Scene

    if isinstance(data, ViewerData):
        sc = Scene("result", data.arrays, data.gripper, {"result": Pick("result", data.result)})
        data = Collection("run", Path("."), ["result"], {"result": lambda: sc})
    v = getattr(server, "_gentlegrasp_view", None) if keep else None
    if v is not None:
        v.replace(data)
    else:
        v = build(server, data)
    server.gentlegrasp = handles = {
        "cloud": v.cloud,
        "grasps": [h for h in v.grasps if h is not None],
        "colour": v.colour,
        "rank": v.rank,
        "pick": v.pick,
        "only": v.only,
        "info": v.info,
        "outcome": v.outcome,
        "view": v,
    }
    return handles


def _warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr, flush=True)


_ALLOWED_HOSTS = (
    "expected an IP address of this machine, e.g. 127.0.0.1 (local only, the default) or "
    "0.0.0.0 (all interfaces)"
)


def bind_address(host: str) -> str:
    """The address the server binds for ``--host``: ``localhost`` is 127.0.0.1 and an
    IPv4-mapped IPv6 address (``::ffff:127.0.0.1``) is its IPv4 address (asyncio's server
    binds IPv6 sockets IPv6-only, where a mapped address cannot be bound). UserError for
    anything that is not an IP address."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise UserError(f"--host {host!r}: not an IP address; {_ALLOWED_HOSTS}") from None
    mapped = getattr(ip, "ipv4_mapped", None)
    return str(mapped if mapped is not None else ip)


def check_bind(host: str, port: int, *, tries: int = 100) -> tuple[int, bool]:
    """Check ``host`` / ``port`` before the server starts (viser itself would hang or raise in
    its thread): ``host`` an IP address of this machine or ``localhost``, ``port`` 0-65535
    (0 = any free port). Returns ``(port, loopback)``: the first free port from ``port`` up
    (within ``tries``) and whether ``host`` is local-only. The test binds as the server will
    (the :func:`bind_address`, IPv6 sockets IPv6-only, as asyncio does). Raises UserError
    naming the option."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise UserError(f"--port {port!r}: expected a port number 0 to 65535 (0 = any free port)")
    allowed = _ALLOWED_HOSTS
    addr = bind_address(host)
    ip = ipaddress.ip_address(addr)
    family = socket.AF_INET6 if ip.version == 6 else socket.AF_INET

    def try_bind(p: int) -> OSError | None:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            if family == socket.AF_INET6 and hasattr(socket, "IPPROTO_IPV6"):
                s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)  # as asyncio does
            try:
                s.bind((addr, p))
            except OSError as e:
                return e
        return None

    err = try_bind(0)
    if err is not None:
        raise UserError(f"--host {host}: cannot listen on this address ({err.strerror}); {allowed}")
    if port == 0:
        return 0, ip.is_loopback
    for p in range(port, min(port + tries, 65536)):
        err = try_bind(p)
        if err is None:
            return p, ip.is_loopback
        if err.errno != errno.EADDRINUSE:
            raise UserError(
                f"--port {p}: cannot listen on it ({err.strerror}); expected a free port, e.g. 8080"
            )
    raise UserError(f"--port {port}: ports {port} to {p} are all in use; give a free port, or 0")


def start_server(host: str, port: int) -> tuple[Any, str]:
    """Check ``host`` / ``port`` (:func:`check_bind`), start a viser server with the viewer's
    theme and print the warnings (port moved, non-loopback host); returns ``(server, url)``."""
    free, loopback = check_bind(host, port)
    addr = bind_address(host)
    server = _start_viser(addr, free, host=host)
    actual = server.get_port()
    if port != 0 and actual != port:
        _warn(f"port {port} is in use; the viewer moved to port {actual}")
    if not loopback:
        _warn(
            f"--host {host} serves this result beyond this machine: the viewer has NO "
            f"authentication, anyone who can reach port {actual} here can see it; use the "
            "default 127.0.0.1 (with an SSH tunnel for remote viewing) unless that is intended"
        )
    shown = f"[{addr}]" if ":" in addr else addr
    return server, f"http://{shown}:{actual}"


#: Longest wait for viser's server to start (it normally takes about 0.1 s).
START_TIMEOUT_S = 20.0


def _start_viser(addr: str, port: int, *, host: str) -> Any:
    """``viser.ViserServer(addr, port)``, or a UserError within about a second when it cannot
    listen. viser's constructor waits forever for its server thread, which gives up silently
    when no port from ``port`` up can be bound (e.g. taken between :func:`check_bind` and
    here): the constructor runs in a helper thread, and when viser's own thread has ended
    without the server being ready, or after :data:`START_TIMEOUT_S`, this raises."""
    import viser

    _quiet_handshakes()
    box: dict[str, Any] = {}

    def make() -> None:
        try:
            box["server"] = viser.ViserServer(host=addr, port=port, verbose=False)
        except BaseException as e:  # reported by the caller's thread
            box["error"] = e

    before = set(threading.enumerate())
    helper = threading.Thread(target=make, name="gentlegrasp-viser-start", daemon=True)
    with _without_viser_banner(helper):
        helper.start()
        t0 = time.monotonic()
        seen = False  # whether viser's server thread was seen running
        while True:
            helper.join(0.005)
            if not helper.is_alive():
                break
            alive = [t for t in threading.enumerate() if t not in before and t is not helper]
            seen = seen or bool(alive)
            waited = time.monotonic() - t0
            if (not alive and (seen or waited > 3.0)) or waited > START_TIMEOUT_S:
                raise UserError(
                    f"--host {host} --port {port}: the viewer's server could not listen there "
                    f"(its start gave up after {waited:.1f} s); give a free port, or 0, and an "
                    f"address of this machine; {_ALLOWED_HOSTS}"
                )
    if "error" in box:
        e = box["error"]
        if isinstance(e, OSError):
            raise UserError(
                f"--host {host} --port {port}: the viewer's server cannot listen "
                f"({e.strerror or e})"
            ) from None
        raise e
    return box["server"]


_BANNER_LOCK = threading.Lock()


@contextlib.contextmanager
def _without_viser_banner(starter: threading.Thread) -> Iterator[None]:
    """While viser's server starts in ``starter``: drop the panel with its URLs that
    ``ViserServer.__init__`` prints with ``rich.print`` whatever ``verbose`` says (viser 1.1
    has no argument or logger for it), so that the viewer announces its URL once, in its own
    line. Only that one object is dropped (a ``rich`` Panel titled "viser", printed by
    ``starter``); anything else viser prints (a client build, a version mismatch) and every
    other thread's output pass, and errors are raised as ever."""
    import rich
    from rich.panel import Panel

    def banner(objects: tuple[Any, ...]) -> bool:
        if threading.current_thread() is not starter or len(objects) != 1:
            return False
        title = getattr(objects[0], "title", None)
        return isinstance(objects[0], Panel) and str(title or "").startswith("[bold]viser[/bold]")

    with _BANNER_LOCK:  # one patch at a time, so that each restores what it replaced
        real = rich.print

        def print_but_the_banner(*objects: Any, **kw: Any) -> None:
            if not banner(objects):
                real(*objects, **kw)

        rich.print = print_but_the_banner
        try:
            yield
        finally:
            rich.print = real


def serve(
    folder: str | Path, *, host: str = "127.0.0.1", port: int = 8080, block: bool = True
) -> Any:
    """Start a viser server showing the output in ``folder`` (any layout of
    :mod:`gentlegrasp._viewer.sources`); returns the server (its handles in
    ``server.gentlegrasp``).

    Everything is checked first (host, port, the first scene's files): bad input raises
    UserError before the server starts. Warns on stderr when the port was taken and another one
    is used, and when ``host`` is not a loopback address (the viewer has no authentication;
    then also naming a file read from outside ``folder``: a detect output's input depth).
    The server sends the scene over its websocket; over HTTP it serves only viser's own client
    files, no file of ``folder`` or anywhere else. With ``block`` it serves until Ctrl-C, then
    stops the server and raises the ``KeyboardInterrupt`` on (:func:`wait_forever`). SIGTERM /
    SIGHUP are left to the caller (by default they end the process by the signal, as before);
    the commands ``view`` and ``run --view`` turn them into ``terminated``, 143 / 129.
    """
    from ._viewer.sources import open_folder

    _, loopback = check_bind(host, port)
    data = open_folder(folder)
    server, url = start_server(host, port)
    for path in [] if loopback else data.scene(data.names[0]).outside:
        _warn(
            f"--host {host}: {path}, outside {folder} (the input that its candidates.json "
            "names), is read and sent to the viewer's clients as the point cloud"
        )
    try:
        build_scene(server, data)  # its handles in server.gentlegrasp (tests, `run --view`)
    except BaseException:  # Ctrl-C / SIGTERM while the scene is built, or bad input
        stop_quietly(server)  # the command's own line (``interrupted``, ...) is the only one
        raise
    if block:
        print(f"gentlegrasp viewer: {url}  (Ctrl-C to stop)", flush=True)
        wait_forever(server)
    return server


def stop_quietly(server: Any) -> None:
    """Stop ``server`` without viser's "(viser) Server stopped" line on stdout."""
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def _pause() -> None:
    time.sleep(1.0)


def wait_forever(server: Any) -> None:
    """Block until Ctrl-C, then stop ``server`` (quietly: without viser's "Server stopped"
    line) and raise the ``KeyboardInterrupt`` on, so that a command ends as every command does
    on Ctrl-C: one line ``interrupted``, status 130. The commands call it (and print the line
    before it) under :func:`gentlegrasp.io._terminate_raises`, so SIGTERM / SIGHUP end it the
    same way (``terminated``, 143 / 129)."""
    try:
        while True:
            _pause()
    finally:
        stop_quietly(server)


class _QuietHandshakes(logging.Filter):
    """Drops websockets' "opening handshake failed" records (a traceback chain each): a bare
    TCP connect (a port check, ``nc -z``, a load balancer's probe) or anything that is not an
    HTTP request. viser installs a filter like it only once the first HTTP request arrived."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.getMessage() != "opening handshake failed"


def _quiet_handshakes() -> None:
    log = logging.getLogger("websockets.server")
    if not any(isinstance(f, _QuietHandshakes) for f in log.filters):
        log.addFilter(_QuietHandshakes())
