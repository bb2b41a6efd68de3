"""File input and output: atomic writes (temp file + rename) so an interrupted run never leaves a
half-written file, and bounded reads (size- and depth-capped text and JSON) for user files."""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .validation import clip

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "atomic_write_bytes",
    "atomic_write_files",
    "atomic_write_text",
    "decode_image",
    "encode_png",
    "load_json_file",
    "read_png",
    "read_text_file",
    "write_png",
]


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


def _write_temp(path: Path, data: bytes) -> str:
    """``data`` written and fsynced to a new temporary file next to ``path`` (with the
    permissions ``path`` will get); returns its name. On any error it is removed."""
    mode = _target_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            if hasattr(os, "fchmod"):
                os.fchmod(f.fileno(), mode)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return tmp


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``.

    The file gets the usual permissions (those of the file it replaces, else 0o666 less the
    umask), not ``mkstemp``'s 0o600. On any error the temporary file is removed and the error
    (e.g. ``OSError`` ENOSPC) propagates; ``path`` is then unchanged."""
    atomic_write_files({path: data})


def atomic_write_files(files: dict[str | Path, bytes]) -> None:
    """Write several files all or nothing (as far as the file system allows): every file goes
    to a temporary file first (in its own folder, created if missing), and only when all are
    written are they renamed into place, in the order given. On an error while writing (e.g.
    ``OSError`` ENOSPC: a full disk) the temporary files, and the folders this call created,
    are removed and the error propagates; no target is changed."""
    paths = [Path(p) for p in files]
    created: list[Path] = []
    for parent in dict.fromkeys(p.parent for p in paths):
        missing = []
        q = parent
        while not q.exists() and q.parent != q:
            missing.append(q)
            q = q.parent
        parent.mkdir(parents=True, exist_ok=True)
        created.extend(missing)  # deepest first
    temps: list[str] = []
    try:
        for path, data in zip(paths, files.values(), strict=True):
            temps.append(_write_temp(path, data))
        for tmp, path in zip(temps, paths, strict=True):
            os.replace(tmp, path)
    except BaseException:
        for tmp in temps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        for q in created:
            with contextlib.suppress(OSError):
                q.rmdir()  # only when still empty
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def encode_png(image: np.ndarray, params: Sequence[int] = ()) -> bytes:
    """The PNG bytes of an (H, W) uint8/uint16 or (H, W, 3) uint8 RGB image: OpenCV's encoder
    at its default settings (as :func:`write_png` writes them), or with ``params``, OpenCV's
    ``imencode`` flags (``IMWRITE_PNG_*`` name / value pairs)."""
    import cv2

    img = image
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img, list(params)) if params else cv2.imencode(".png", img)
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


def decode_image(data: bytes, flags: int | None = None) -> np.ndarray | None:
    """Decode image file bytes with OpenCV (``cv2.imdecode``; ``flags`` default
    ``IMREAD_UNCHANGED``); None when OpenCV cannot decode them.

    Read the bytes with Python (``Path.read_bytes``) and decode them here instead of passing a
    path to ``cv2.imread`` / ``cv2.imwrite`` / ``cv2.haveImageReader``: OpenCV's Python binding
    crashes the process (segmentation fault) on a file name that is not valid UTF-8."""
    import cv2

    if not data:
        return None
    buf = np.frombuffer(data, np.uint8)
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED if flags is None else flags)


def read_png(path: str | Path, *, flags: int | None = None) -> np.ndarray:
    """Read a PNG unchanged (8/16-bit, grey or RGB); raises ValueError naming the file."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: file not found")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ValueError(f"{p}: cannot read ({e.strerror or e})") from None
    img = decode_image(data, flags)
    if img is None:
        raise ValueError(f"{p}: not a readable image")
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)
    return img


# ---------------------------------------------------------------------------- bounded file input
#: Largest input file read (bytes); a config is a few hundred bytes.
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of mappings / sequences accepted in a YAML or JSON file.
MAX_DEPTH = 32


def read_text_file(path: str | Path, *, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> str:
    """Read a UTF-8 text file of at most ``max_bytes`` bytes.

    Every problem (missing, a folder, a device or pipe, unreadable, too large, not UTF-8) raises
    :class:`ConfigError` naming the file and ``what`` was expected; nothing unbounded is read.
    """
    p = Path(path)
    try:
        if not p.exists():
            if p.is_symlink():
                raise ConfigError(
                    f"{p}: a broken symbolic link (or a link loop), expected a {what}"
                )
            raise ConfigError(f"{p}: {what} not found")
        if p.is_dir():
            raise ConfigError(f"{p}: is a directory, expected a {what}")
        if not p.is_file():
            raise ConfigError(f"{p}: not a regular file (a device or pipe?), expected a {what}")
        size = p.stat().st_size
        if size > max_bytes:
            raise ConfigError(
                f"{p}: {size} bytes is larger than the {_human(max_bytes)} allowed for a {what}"
            )
        with p.open("rb") as f:
            raw = f.read(max_bytes + 1)
    except (OSError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigError(f"{clip(str(p))}: cannot read the {what}: {clip(reason)}") from None
    if len(raw) > max_bytes:
        raise ConfigError(f"{p}: larger than the {_human(max_bytes)} allowed for a {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a UTF-8 text file (expected a {what})") from None


def _human(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n} bytes"


def load_json_file(
    path: str | Path, *, what: str = "JSON file", max_bytes: int = MAX_FILE_BYTES
) -> Any:
    """Read a JSON file with the same bounds as :func:`load_yaml_file` (size, nesting depth);
    ``max_bytes`` lowers the size cap for small files (e.g. camera intrinsics)."""
    p = str(path)
    text = read_text_file(path, what=what, max_bytes=max_bytes)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{p}: not valid JSON (truncated or corrupt?) at line {exc.lineno}, column "
            f"{exc.colno}: {exc.msg}"
        ) from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply (at most {MAX_DEPTH} levels)") from None
    except ValueError as exc:
        raise ConfigError(f"{p}: invalid value in the {what}: {clip(str(exc))}") from None
    if _json_depth(data) > MAX_DEPTH:
        raise ConfigError(f"{p}: nested deeper than {MAX_DEPTH} levels")
    return data


def _json_depth(data: Any) -> int:
    depth, level = 0, [data]
    while level:
        nxt: list[Any] = []
        for v in level:
            if isinstance(v, dict):
                nxt.extend(v.values())
            elif isinstance(v, list):
                nxt.extend(v)
        if not nxt and not any(isinstance(v, dict | list) for v in level):
            break
        depth += 1
        if depth > MAX_DEPTH:
            return depth
        level = nxt
    return depth
