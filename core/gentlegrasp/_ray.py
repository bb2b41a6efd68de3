"""Ray execution of the per-scene work of ``generate --ray`` and ``evaluate grasps --ray``.

Workers compute, the driver writes. Each Ray actor (one CPU) builds the stages once with the
same initialiser as a local worker process, runs the unchanged per-scene function into a
private temporary folder on its own node, and returns the files that function wrote as bytes.
The driver writes them into ``--out`` with the local run's layout, atomicity and resume rules.
So a cluster needs no shared filesystem, the output is byte for byte the local run's (the
per-scene function and its seed are the same; only the folder it writes into differs), and a
killed driver leaves exactly what a killed local run leaves: complete scenes, which the same
command skips. See docs/scaling.md.

Ray is an optional extra (``pip install 'gentlegrasp[ray]'``); it is imported only here, when
``--ray`` is given. This module knows no application: the per-scene functions for Ray and the
writing of their results live beside the local ones (``dataset``, ``evaluation._runner``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections import deque
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Any

import click

from .errors import Terminated, UserError

__all__ = [
    "INSTALL_HINT",
    "import_ray",
    "ray_map",
    "ray_option",
    "ray_session",
]

INSTALL_HINT = "pip install 'gentlegrasp[ray]'"
#: object store of a local Ray (``--ray`` without an address)
LOCAL_OBJECT_STORE_BYTES = 512 * 2**20
#: tasks kept queued per actor, so an actor never waits for the driver between two scenes
_IN_FLIGHT_PER_ACTOR = 2


def ray_option(f: Any) -> Any:
    """``--workers N`` and ``--ray [ADDRESS]``: alone (or ``--ray local``) a private local Ray,
    else the address of a running cluster; the values reach the command as ``workers`` (None
    when not given) and ``ray`` (None without the flag)."""
    f = click.option(
        "--workers",
        type=int,
        default=None,
        help="Worker processes [1]; with --ray: Ray actors [every CPU of the local Ray or cluster].",
    )(f)
    return click.option(
        "--ray",
        "ray",
        is_flag=False,
        flag_value="local",
        default=None,
        metavar="[ADDRESS]",
        help="Run the scenes as Ray tasks (the 'ray' extra): alone, a local Ray of --workers "
        "CPUs; or a cluster's ADDRESS (HOST:PORT, auto, ray://HOST:10001). The driver writes "
        "every result (docs/scaling.md).",
    )(f)


def import_ray() -> ModuleType:
    """The ``ray`` module, or a one-line :class:`UserError` naming the extra to install."""
    try:
        import ray
    except ImportError as e:
        raise UserError(
            f"--ray: Ray is not installed ({e}); install the 'ray' extra: {INSTALL_HINT}"
        ) from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None, *, num_cpus: int | None) -> Iterator[ModuleType]:
    """Connect to Ray for the duration of the block and disconnect afterwards.

    Args:
        address: a running cluster (``HOST:PORT``, ``auto``, ``ray://HOST:10001``); None or ""
            starts a private local Ray limited to ``num_cpus`` CPUs, unless ``RAY_ADDRESS`` is
            set (``ray job submit`` sets it), which then names the cluster.
        num_cpus: CPUs of a local Ray (None: ``os.cpu_count()``); ignored for a cluster.

    A session that the caller already opened (``ray.init`` in a notebook, a test, a Ray job's
    own script) is used as it is and left open.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        _probe(address)
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    # the driver reports the first failed task itself; the results of the tasks cancelled
    # after it would otherwise be printed as "unhandled errors" with their tracebacks
    os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")
    old_sigterm = signal.getsignal(signal.SIGTERM)
    try:
        if address is None:
            with _loopback_only(ray):
                ray.init(
                    num_cpus=num_cpus or os.cpu_count() or 1,
                    include_dashboard=False,
                    # results are a few scenes' files in flight (~55 kB a 256 px sample): a
                    # small object store instead of Ray's default of 30 % of the RAM
                    object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                    **quiet,
                )
            _warn_unless_loopback(ray)
        else:
            ray.init(address=address, **quiet)
    except SystemExit as e:  # Ray's own SIGTERM handler, while ray.init runs
        if e.code != signal.SIGTERM:
            raise
        with contextlib.suppress(Exception):
            ray.shutdown()
        signal.signal(signal.SIGTERM, old_sigterm)
        raise Terminated() from None
    except (ConnectionError, ValueError, RuntimeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        where = f"--ray {address}" if address else "--ray (a local Ray)"
        raise UserError(
            f"{where}: cannot start or connect to Ray ({first}); give the address of a running "
            "cluster (`ray start --head` prints it) or no address for a local Ray"
        ) from None
    _raise_on_sigterm()
    try:
        yield ray
    except KeyboardInterrupt:
        _reraise_sigterm()
        raise
    finally:
        try:
            ray.shutdown()
        finally:
            if threading.current_thread() is threading.main_thread() and old_sigterm is not None:
                signal.signal(signal.SIGTERM, old_sigterm)


#: set by the driver's SIGTERM handler (see :func:`_raise_on_sigterm`)
_SIGTERM_CAME = threading.Event()


def _reraise_sigterm() -> None:
    """Called in ``except KeyboardInterrupt``: raise :class:`Terminated` if a SIGTERM, not a
    Ctrl-C, was the interrupt."""
    if _SIGTERM_CAME.is_set():
        raise Terminated() from None


def _raise_on_sigterm() -> None:
    """SIGTERM interrupts the driver like Ctrl-C, so the actors are ended and Ray is shut
    down; :func:`ray_map` and :func:`ray_session` then raise :class:`Terminated` (one line,
    status 143, as without ``--ray``).

    ``ray.init`` leaves two handlers of its own: Python's ``sys.exit(15)`` and, once the
    driver's core worker runs, a C++ failure handler that prints a stack trace and aborts
    (exit 134). A Python handler installed after ``ray.init`` replaces both. It raises a
    ``KeyboardInterrupt`` because Ray's blocking calls (``ray.wait``, ``ray.get``) pass that on
    and turn any other exception of a signal handler into a ``SystemError``. A second SIGTERM
    during the clean-up ends the process at once (the default action)."""
    _SIGTERM_CAME.clear()
    if threading.current_thread() is not threading.main_thread():
        return

    def on_sigterm(signum: int, frame: Any) -> None:
        _SIGTERM_CAME.set()
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)


#: Ray's switch for a node whose IP is the loopback address (its default on macOS / Windows)
_RAY_CLUSTER_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


@contextlib.contextmanager
def _loopback_only(ray: ModuleType) -> Iterator[None]:
    """Start a local Ray on 127.0.0.1 only: its GCS, raylet, agents, workers and the driver
    listen on loopback instead of every interface (Ray has no authentication).

    Ray's servers bind the wildcard address unless the node's IP is loopback, and
    ``ray.init(_node_ip_address="127.0.0.1")`` is turned back into the external IP
    (``resolve_ip_for_localhost``); the node IP is loopback where Ray's cluster support is off
    (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read once at import, hence also the module
    constant). Both are set while the local Ray starts (its processes inherit the variable)
    and restored afterwards, so a later session in this process may still join a cluster."""
    consts = getattr(getattr(ray, "_private", None), "ray_constants", None)
    old_env = os.environ.get(_RAY_CLUSTER_ENV)
    old_const = getattr(consts, "ENABLE_RAY_CLUSTER", None)
    os.environ[_RAY_CLUSTER_ENV] = "0"
    if old_const is not None:
        consts.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if old_env is None:
            os.environ.pop(_RAY_CLUSTER_ENV, None)
        else:
            os.environ[_RAY_CLUSTER_ENV] = old_env
        if old_const is not None:
            consts.ENABLE_RAY_CLUSTER = old_const


def _warn_unless_loopback(ray: ModuleType) -> None:
    """One warning line if the local Ray did not come up on a loopback address (a Ray version
    that ignores the switch above): its unauthenticated servers are then reachable from the
    network."""
    import ipaddress

    try:
        ip = ray.util.get_node_ip_address()
        loopback = ipaddress.ip_address(ip).is_loopback
    except (AttributeError, ValueError):
        ip, loopback = "an unknown address", False
    if not loopback:
        click.echo(
            f"warning: --ray: the local Ray listens on {ip}, not only 127.0.0.1; Ray has no "
            "authentication, so anyone who reaches this machine can run code in it",
            err=True,
        )


#: what a client sends first on an HTTP/2 connection (RFC 9113, 3.4): the preface and an
#: empty SETTINGS frame (length 0, type 4, no flags, stream 0)
_H2_CLIENT_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _probe(address: str, timeout_s: float = 3.0) -> None:
    """Refuse within ``timeout_s`` (about) a ``HOST:PORT`` (or ``ray://HOST:PORT``) where no Ray
    server answers; Ray itself would retry for minutes. ``auto`` and the like are left to Ray.

    A Ray GCS (``HOST:PORT``) and a Ray Client server (``ray://HOST:10001``) are gRPC servers,
    so they speak HTTP/2: after the client's connection preface the first frame they send is a
    SETTINGS frame (RFC 9113, 3.4). Anything else (nothing listens, an HTTP/1 server such as the
    dashboard on 8265, a listener that never answers) is refused. With ``RAY_USE_TLS`` set the
    handshake is TLS, so only the TCP connection is checked."""
    import socket
    import time

    hostport = address.removeprefix("ray://").rsplit("/", 1)[0]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return
    host = host.strip("[]") or "127.0.0.1"
    deadline = time.monotonic() + timeout_s
    try:
        conn = socket.create_connection((host, int(port)), timeout=timeout_s)
    except OSError as e:
        raise UserError(
            f"--ray {address}: no Ray cluster answers there ({e.strerror or e}); start one with "
            "`ray start --head` (it prints the address) or give --ray alone for a local Ray"
        ) from None
    if os.environ.get("RAY_USE_TLS", "0").strip().lower() in ("1", "true"):
        conn.close()
        return
    buf, head = b"", None  # head: the server's first 9 bytes; None if it said nothing in time
    with conn:
        try:
            conn.sendall(_H2_CLIENT_PREFACE)
            while len(buf) < 9:
                conn.settimeout(max(0.01, deadline - time.monotonic()))
                chunk = conn.recv(9 - len(buf))
                if not chunk:
                    break
                buf += chunk
            head = buf
        except TimeoutError:
            pass
        except OSError:  # reset by the peer
            head = buf
    if not _is_h2_settings(head):
        got = (
            f"it said nothing in {timeout_s:g} s"
            if head is None
            else "it closed the connection"
            if not head
            else "it answered, but not in HTTP/2"
        )
        raise UserError(
            f"--ray {address}: this is not a Ray cluster: a service listens there, but not Ray's "
            f"gRPC ({got}); give the GCS address that `ray start --head` prints (HOST:6379 by "
            "default, not the dashboard's 8265) or ray://HOST:10001"
        )


def _is_h2_settings(head: bytes | None) -> bool:
    """Whether ``head`` is the 9-byte header of an HTTP/2 server's first frame: SETTINGS (type
    4), not an ACK, on stream 0, with a length that is a multiple of 6."""
    if head is None or len(head) != 9:
        return False
    length = int.from_bytes(head[:3], "big")
    return head[3] == 4 and not head[4] & 1 and head[5:] == bytes(4) and length % 6 == 0


def cluster_cpus(ray: ModuleType) -> int:
    """Whole CPUs of the connected Ray cluster (at least 1)."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


class _Actor:
    """One Ray worker: ``init(*init_args)`` once, then ``work(item)`` per task; ``close`` at
    the end (the backend's simulator is closed before the process goes)."""

    def __init__(self, init: Callable[..., None], init_args: tuple[Any, ...]) -> None:
        # an error of init is raised by the first task, as a task error that keeps its cause
        # (Ray reports an actor that died in __init__ with its traceback text only)
        self._error: Exception | None = None
        try:
            init(*init_args)
        except Exception as e:  # noqa: BLE001 - re-raised by run()
            self._error = e

    def run(self, work: Callable[[int], Any], item: int) -> Any:
        if self._error is not None:
            raise self._error
        return work(item)

    def close(self, close: Callable[[], None] | None) -> None:
        if close is not None:
            close()


def _task_error(ray: ModuleType, e: BaseException) -> BaseException:
    """The error a failed task should raise in the driver: a worker's :class:`UserError` as
    itself (one line, exit 2), anything else with its first line and a hint."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, UserError):
        return cause
    if isinstance(e, ray.exceptions.RayTaskError) and isinstance(cause, BaseException):
        msg = f"{type(cause).__name__}: {cause}"
    else:
        lines = [ln for ln in str(e).splitlines() if ln.strip()]
        msg = lines[-1] if lines else type(e).__name__
    return UserError(
        f"--ray: a Ray worker failed ({msg}); the complete results are kept, run the same "
        "command again to finish (without --ray to see the full error)",
        exit_code=1,  # not the input's fault
    )


def ray_map(
    ray: ModuleType,
    *,
    init: Callable[..., None],
    init_args: tuple[Any, ...],
    work: Callable[[int], Any],
    items: list[int],
    actors: int,
    on_result: Callable[[int, Any], None],
    close: Callable[[], None] | None = None,
) -> None:
    """Run ``work(item)`` for every item on ``actors`` Ray actors of one CPU each.

    ``init``, ``work`` and ``close`` must be module-level functions (Ray sends them by
    reference: every node needs the same gentlegrasp installed). ``on_result(item, result)``
    runs in the driver as each task finishes, in completion order. The first failure cancels
    the rest and is raised (see :func:`_task_error`); the actors are always ended.
    """
    if not items:
        return
    remote = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Actor)
    pool = [remote.remote(init, init_args) for _ in range(max(1, min(actors, len(items))))]
    queue = deque(items)
    pending: dict[Any, tuple[Any, int]] = {}

    def submit(actor: Any) -> None:
        item = queue.popleft()
        pending[actor.run.remote(work, item)] = (actor, item)

    ok = False
    try:
        for _ in range(_IN_FLIGHT_PER_ACTOR):
            for actor in pool:
                if queue:
                    submit(actor)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            actor, item = pending.pop(ref)
            try:
                result = ray.get(ref)
            except (ray.exceptions.RayError, UserError) as e:
                raise _task_error(ray, e) from None
            on_result(item, result)
            if queue:
                submit(actor)
        with contextlib.suppress(ray.exceptions.RayError):
            ray.get([a.close.remote(close) for a in pool], timeout=60)
        ok = True
    except KeyboardInterrupt:
        _reraise_sigterm()
        raise
    finally:
        if not ok:
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
        for a in pool:
            with contextlib.suppress(Exception):
                ray.kill(a)
