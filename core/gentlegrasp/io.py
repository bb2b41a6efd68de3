"""Atomic file writes (temp file + rename) so an interrupted run never leaves a half-written file."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_write_bytes", "atomic_write_text", "encode_png", "write_png", "read_png"]


def _umask() -> int:
    """The process's umask, read without changing it where Linux allows (``/proc/self/status``);
    elsewhere by setting and restoring it."""
    with contextlib.suppress(OSError, ValueError), open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _target_mode(path: Path) -> int:
    """Permission bits the written file gets: those of the file it replaces, else what
    ``open()`` would give a new file (0o666 less the umask)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``.

    The file gets the usual permissions (those of the file it replaces, else 0o666 less the
    umask), not ``mkstemp``'s 0o600. On any error the temporary file is removed and the error
    (e.g. ``OSError`` ENOSPC) propagates; ``path`` is then unchanged."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _target_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            if hasattr(os, "fchmod"):
                os.fchmod(f.fileno(), mode)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def encode_png(image: np.ndarray) -> bytes:
    """The PNG bytes of an (H, W) uint8/uint16 or (H, W, 3) uint8 RGB image (OpenCV's encoder
    at its default settings, as :func:`write_png` writes them)."""
    import cv2

    img = image
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise ValueError(f"could not encode PNG from array {image.shape} {image.dtype}")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write an (H, W) uint8/uint16 or (H, W, 3) uint8 RGB image as PNG, atomically."""
    try:
        data = encode_png(image)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    atomic_write_bytes(path, data)


def read_png(path: str | Path, *, flags: int | None = None) -> np.ndarray:
    """Read a PNG unchanged (8/16-bit, grey or RGB); raises ValueError naming the file."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: file not found")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED if flags is None else flags)
    if img is None:
        raise ValueError(f"{p}: not a readable image")
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)
    return img
