"""Silence C-level prints of simulator libraries (they bypass Python's sys.stdout)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

__all__ = ["quiet_c_output"]


@contextlib.contextmanager
def quiet_c_output() -> Iterator[None]:
    """Silence C-level prints on file descriptors 1 and 2 (PyBullet's build banner on stderr,
    ``argv[0]=`` on stdout); Python exceptions still propagate."""
    fds = []
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
            fds.append(stream.fileno())
        except (AttributeError, OSError, ValueError):  # pytest capture, notebooks
            pass
    saved = [os.dup(fd) for fd in fds]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(devnull, fd)
        yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        for fd, sv in zip(fds, saved, strict=True):
            os.dup2(sv, fd)
            os.close(sv)
        os.close(devnull)
