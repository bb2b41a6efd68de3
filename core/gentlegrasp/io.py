"""File input and output: atomic writes (temp file + rename) so an interrupted run never leaves a
half-written file, and bounded reads (size- and depth-capped text and JSON) for user files."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, Terminated, UserError, a_or_an
from .validation import clip, parse_error_text

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "atomic_write_bytes",
    "atomic_write_files",
    "atomic_write_text",
    "check_input_file",
    "check_replaceable",
    "decode_image",
    "out_lock",
    "output_folder",
    "encode_png",
    "is_temporary",
    "DuplicateKeyError",
    "load_json_file",
    "loads_json",
    "read_png",
    "read_text_file",
    "unique_json_object",
    "write_failure",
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


def is_temporary(name: str) -> bool:
    """Whether a folder entry is one of the hidden temporary files or folders the project's
    writers make (``.NAME.xxxx.tmp``: atomic writes, output folders being built, write probes),
    which listings of an output folder pass over."""
    return name.startswith(".") and name.endswith(".tmp")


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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # a full disk (ENOSPC from write) names no file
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


def _in_the_way(exc: OSError, out: Path) -> str:
    """What stands where ``exc`` (ENOTDIR / EISDIR / EEXIST while writing under ``out``) needed
    a folder or a file: ``'X (a file where a folder belongs)'``; '' when nothing is."""
    names = [n for n in (exc.filename2, exc.filename) if n]
    if exc.errno == errno.EISDIR:  # os.replace(tmp, dst): dst, the second name, is the folder
        for n in names:
            if os.path.isdir(n) and not is_temporary(Path(n).name):
                return f"{n} (a folder where a file belongs)"
    elif exc.errno in (errno.ENOTDIR, errno.EEXIST):  # a file on the way to (or at) a folder
        for n in names:
            q = Path(n)
            for p in [*reversed(q.parents), q]:
                if p != out and not _inside(str(p), str(out)):
                    continue
                if os.path.lexists(p) and not p.is_dir():
                    return f"{p} (a file where a folder belongs)"
    return ""


def write_failure(
    exc: OSError,
    out: str | Path,
    *,
    kept: str,
    rerun: str = "run the same command again to finish",
    what: str = "the output",
    option: str = "--out",
) -> UserError | None:
    """The one-line error (exit 2) of an ``OSError`` met writing inside the output folder
    ``out`` (disk full, a folder turned read-only, a file or folder in the way): ``OPTION OUT:
    cannot write FILE (REASON); KEPT, RERUN``, where something in the way is named with what
    to remove, so that the rerun advice holds. None when ``exc`` is not about ``out`` (a file
    elsewhere, a broken pipe on stdout): the caller lets it propagate."""
    if exc.errno == errno.EPIPE and exc.filename is None:
        return None
    names = [str(n) for n in (exc.filename, exc.filename2) if n]
    name = next((n for n in names if not is_temporary(Path(n).name)), "")
    if not name and names:  # only the atomic write's temporary file: the file it would become
        tmp = Path(names[0])
        name = str(tmp.with_name(re.sub(r"^\.(.+)\.[^.]+\.tmp$", r"\1", tmp.name)))
    o = Path(out)
    with contextlib.suppress(OSError, ValueError):
        o = Path(os.path.abspath(o))
    if name and not _inside(os.path.abspath(name), str(o)):
        with contextlib.suppress(OSError, ValueError):  # OUT reached through a link
            if not _inside(os.path.realpath(name), os.path.realpath(o)):
                return None
    reason = exc.strerror or str(exc)
    way = _in_the_way(exc, o)
    if way:
        rerun = f"remove {way}, then {rerun}"
    return UserError(f"{option} {out}: cannot write {name or what} ({reason}); {kept}, {rerun}")


# ------------------------------------------------------------------------- whole output folders
#: Signals that end a command: while an output folder is built they raise, so it is removed.
_END_SIGNALS = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)


def _raise_terminated(signum: int, frame: Any) -> None:
    """Raise :class:`Terminated`, or, where the main thread runs a ``__del__`` (whose
    exceptions Python prints as "Exception ignored in ..." and drops), send the signal again
    20 ms later, until it lands outside: at the end of `run`, pybullet's ``BulletClient.__del__``
    took it in 3 of 4 tries, with that traceback and exit 0 (review 30 D1's fix)."""
    if _in_a_finalizer(frame):
        # not a daemon: the exit waits the 20 ms for it (then `_startup`'s handler takes it)
        threading.Timer(0.02, os.kill, (os.getpid(), signum)).start()
        return
    raise Terminated(signum)


def _in_a_finalizer(frame: Any) -> bool:
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _ends_the_command(handler: Any) -> bool:
    """Whether ``handler`` (a saved signal disposition) ends the command: the default (the
    process dies), Ctrl-C's ``KeyboardInterrupt`` or :class:`Terminated`."""
    return handler in (signal.SIG_DFL, None, signal.default_int_handler, _raise_terminated)


def _deliver(signum: int) -> None:
    """Act on ``signum`` as its (restored) disposition says: call the Python handler (which
    raises ``KeyboardInterrupt`` / :class:`Terminated`), or raise the signal for the default."""
    handler = signal.getsignal(signum)
    if handler == signal.SIG_IGN:
        return
    if callable(handler):
        handler(signum, None)
    else:  # SIG_DFL (or set outside Python): the process ends with the signal
        signal.raise_signal(signum)


class _Held(list):  # type: ignore[type-arg]
    """The signals :func:`_signals_deferred` held back (those that end the command, in order);
    while ``abortable`` (a slow removal that may be left unfinished) a second one raises
    :class:`_Abort` where the main thread is."""

    abortable = False


class _Abort(BaseException):
    """A second signal that ends the command came while a removal was ``abortable``."""


@contextlib.contextmanager
def _signals_deferred(note: str = "") -> Iterator[_Held]:
    """Hold back SIGINT / SIGTERM / SIGHUP: Python-level handlers only record them (the list
    yielded: those that would end the command), and when the block ends, whatever the way, the
    old handlers are restored and the first one recorded is delivered (so Ctrl-C then raises
    ``KeyboardInterrupt``). ``note`` is written to stderr (once) on the first one held back. A
    repeat is dropped, except while the list's ``abortable`` is set: then it raises
    :class:`_Abort` (the block stops what it was doing; the first one is still delivered at the
    end). Blocking them with ``pthread_sigmask`` does not work: it holds them
    back only from the calling thread and the kernel hands them to another one (OpenBLAS...),
    after which Python still runs the handler in the main thread. Only the main thread can set
    handlers; elsewhere signals are not held back (they reach the main thread's handlers)."""
    got = _Held()  # those whose handler ends the command
    other: list[int] = []  # those with a handler of someone else's, called at the end
    saved: dict[int, Any] = {}
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def record(signum: int, _frame: Any) -> None:
        handler = saved.get(signum)
        if handler == signal.SIG_IGN or signum in other:
            return
        if not _ends_the_command(handler):
            other.append(signum)
            return
        if got:
            if got.abortable:
                raise _Abort
            return
        got.append(signum)
        if note:
            sys.stderr.write(note + "\n")
            sys.stderr.flush()

    try:
        for sig in _END_SIGNALS:
            saved[sig] = signal.signal(sig, record)
        yield got
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        for sig in other:
            _deliver(sig)
        if got:
            _deliver(got[0])


@contextlib.contextmanager
def _terminate_raises() -> Iterator[None]:
    """In the main thread, let SIGTERM / SIGHUP raise :class:`Terminated` (where they would kill
    the process outright) so that ``finally`` / ``except`` clean-ups run; restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None and signal.getsignal(sig) == signal.SIG_DFL:
            saved[sig] = signal.signal(sig, _raise_terminated)
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


def _abspath(path: str | Path, option: str) -> str:
    """``os.path.abspath``, with a one-line ``UserError`` when the current folder is gone."""
    try:
        return os.path.abspath(path)
    except FileNotFoundError:
        raise UserError(
            f"{option} {path}: the current folder no longer exists (deleted?); "
            "cd to an existing folder"
        ) from None


def _realpath(path: str | Path, option: str) -> str:
    """``os.path.realpath`` (links resolved as the kernel does: ``link/..`` is the link
    target's parent, which ``abspath`` first would spell away), with a one-line ``UserError``
    when the current folder is gone."""
    try:
        return os.path.realpath(path)
    except FileNotFoundError:
        _abspath(path, option)  # raises the one-line error when the cwd is gone
        raise


def _folder_target(out: str | Path, option: str = "--out") -> Path:
    """The absolute path that is replaced: ``out`` (its folder's links resolved), or where
    ``out`` links to."""
    return Path(_realpath(out, option))


def _existing_folder(path: Path, out: str | Path, option: str) -> Path:
    """``path`` or its nearest existing parent; a missing one on the way that is a symbolic
    link (broken, or a loop) is refused in one line: a folder made there would be made at the
    link's target (``runs -> /mnt/disk/runs`` with the disk not mounted: on the root disk)."""
    anc = path
    while not anc.exists() and anc != anc.parent:
        if anc.is_symlink():
            raise UserError(
                f"{option} {clip(str(out))}: {clip(str(anc))} is a broken symbolic link "
                "(or a link loop); expected a folder (new or existing)"
            )
        anc = anc.parent
    return anc


def _inside(path: str, folder: str) -> bool:
    """Whether ``path`` is ``folder`` or lies under it (both absolute, links resolved)."""
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _foreign(
    folder: Path,
    patterns: Sequence[str],
    prefix: str = "",
    limit: int = 4,
    exclude: Sequence[str] = (),
) -> list[str]:
    """Entries of ``folder`` (relative names, a folder with a trailing ``/``) that no pattern
    owns, at most ``limit``. A pattern is a ``/``-separated path of ``fnmatch`` patterns: a file
    is owned by a pattern without ``/`` matching its name; a folder by ``NAME/**`` (all its
    contents), or when every entry in it is owned by the rest of the ``NAME/...`` patterns."""
    from fnmatch import fnmatchcase

    found: list[str] = []
    with os.scandir(folder) as it:
        entries = sorted((e for e in it if e.name not in exclude), key=lambda e: e.name)
    for e in entries:
        if len(found) >= limit:
            break
        if e.is_dir(follow_symlinks=False):
            subs = [
                pat.split("/", 1)[1]
                for pat in patterns
                if "/" in pat and fnmatchcase(e.name, pat.split("/", 1)[0])
            ]
            if "**" in subs:
                continue
            if not subs:
                found.append(f"{prefix}{e.name}/")
                continue
            found += _foreign(Path(e.path), subs, f"{prefix}{e.name}/", limit - len(found))
        elif not any("/" not in pat and fnmatchcase(e.name, pat) for pat in patterns):
            found.append(prefix + e.name)
    return found[:limit]


def check_replaceable(
    out: str | Path,
    markers: Sequence[str],
    *,
    owns: Sequence[str] = (),
    inputs: Sequence[str | Path | None] = (),
    option: str = "--out",
    choose: str = "",
) -> None:
    """Refuse (``UserError``) an ``out`` that replacing as a whole would lose files with
    (``choose``: what the messages tell the user to pick instead, default ``another OPTION``):

    * ``out`` exists and is not a folder (a file, a link to one);

    * ``out`` is, or holds, the current folder (the shell would be left in a deleted folder);
    * one of ``inputs`` (the command's input files or folders; None entries are skipped) lies
      inside ``out``;
    * an existing non-empty ``out`` is not an earlier output: it holds none of ``markers``
      (relative paths of regular files, e.g. ``result.json``), or an entry that the command
      does not write itself: every entry must match ``owns`` or ``markers`` (see
      :func:`_foreign` for the patterns), so that neither a mistyped ``--out ~`` nor a rerun
      into a folder holding the user's files (or another command's output) deletes them."""
    p = _folder_target(out, option)
    real = os.path.realpath(p)
    if os.path.lexists(p) and not p.is_dir():
        raise UserError(
            f"{option} {out}: is a file, not a folder; it would be replaced as a whole: "
            f"choose {choose or 'another ' + option} (or remove the file)"
        )
    try:
        cwd = os.path.realpath(os.getcwd())
    except FileNotFoundError:
        cwd = None  # the current folder is gone: it cannot lie in OUT
    if cwd is not None and _inside(cwd, real):
        raise UserError(
            f"{option} {out}: is or holds the current folder {cwd}; it would be replaced as a "
            "whole (and the shell left in a deleted folder): choose another folder"
        )
    for src in inputs:
        if src is None or str(src) == "":
            continue
        if _inside(_realpath(src, option), real):
            raise UserError(
                f"{option} {out}: the input {src} lies inside it, and {out} is replaced as a "
                f"whole: choose {choose or 'another ' + option} (or move the input out of it)"
            )
    why = _not_replaceable(p, markers, owns)
    if why:
        raise UserError(f"{option} {out}: {why}")


def _not_replaceable(
    p: Path, markers: Sequence[str], owns: Sequence[str], exclude: Sequence[str] = ()
) -> str:
    """Why the folder ``p`` may not be replaced as a whole ('' when it may): not empty and not
    an earlier output (no marker), or holding an entry that no pattern of ``markers`` /
    ``owns`` owns. Entries named in ``exclude`` (the command's own temporary folder) are
    skipped."""
    if not p.is_dir():
        return ""
    exclude = (*exclude, *(x.name for x in _leftovers(p)))
    try:
        entries = sorted(e.name for e in os.scandir(p) if e.name not in exclude)
        if not entries:
            return ""
        if not any((p / m).is_file() for m in markers):
            shown = ", ".join(entries[:3]) + (
                f" and {len(entries) - 3} more" if len(entries) > 3 else ""
            )
            return (
                f"not an earlier output (no file {' or '.join(markers)}) and "
                f"not empty ({shown}); it would be replaced as a whole: choose a new or empty "
                "folder"
            )
        foreign = _foreign(p, tuple(markers) + tuple(owns), exclude=exclude)
    except OSError as exc:
        return f"cannot list the folder ({exc.strerror or exc})"
    if foreign:
        shown = ", ".join(foreign[:3]) + (" and more" if len(foreign) > 3 else "")
        return (
            f"holds {shown}, not written by this command; it is replaced as "
            "a whole, which would delete them: choose another folder or remove them"
        )
    return ""


def _leftovers(folder: Path, where: Path | None = None) -> list[Path]:
    """The hidden folders ``.NAME.gentlegrasp-xxxx.tmp`` / ``.old`` that :func:`output_folder`
    makes for the output folder ``folder`` (named NAME; a shortened prefix for a long name,
    :func:`_temp_folder`) in ``where`` (default: inside it, a mount point; a plain OUT's are
    next to it), left there when a command was killed (``kill -9``, a crash) or is still
    running: its own entries, not the user's. The ``gentlegrasp-`` mark (:data:`_TEMP_MARK`)
    is in no name a user gives by accident, and the ``xxxx`` is exactly ``mkdtemp``'s random
    part (:data:`_TEMP_RANDOM`: 8 of ``[a-z0-9_]``, no dot), so those of a folder ``NAME.v2``
    next to it (``.NAME.v2.gentlegrasp-xxxx.tmp``, maybe being built right now) are not
    ``NAME``'s, nor a user's ``.NAME.original.tmp`` / ``.NAME.mynotes.old`` (never removed nor
    named)."""
    own = re.compile(
        re.escape(_hidden_prefix(folder.name, _TEMP_ROOM) + _TEMP_MARK)
        + _TEMP_RANDOM
        + r"\.(tmp|old)"
    )
    try:
        with os.scandir(folder if where is None else where) as it:
            return sorted(
                Path(e.path)
                for e in it
                if own.fullmatch(e.name) and e.is_dir(follow_symlinks=False)
            )
    except OSError:
        return []


def _keep_aside(tmp: Path, target: Path) -> Path:
    """Rename the finished new output ``tmp`` to a free visible name next to it
    (``OUT.new``, ``OUT.new-2``, ...; for a name too long for that, the cut + hash of
    :func:`_hidden_prefix` in place of ``OUT``) so that it survives; returns where it is
    (``tmp`` itself when even that rename fails, a hidden folder a rerun removes)."""
    base = _hidden_prefix(target.name, len(".new-999") - 2)[1:-1]  # the prefix without dots
    for i in range(1, 1000):
        dest = tmp.parent / (f"{base}.new" + (f"-{i}" if i > 1 else ""))
        if os.path.lexists(dest):
            continue
        try:
            os.rename(tmp, dest)
        except OSError:
            return tmp
        return dest
    return tmp


def _dir_mode(target: Path) -> int:
    """Mode of the new output folder: that of the folder it replaces, else 0o777 less the umask
    (what ``mkdir`` gives; ``mkdtemp`` alone would give 0o700)."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        return 0o777 & ~_umask()


def _remove_tree(path: Path) -> bool:
    """``rmtree`` that makes read-only sub-folders of our own writable first; True when gone."""

    def retry(func: Any, p: str, _exc: Any) -> None:
        with contextlib.suppress(OSError):
            os.chmod(os.path.dirname(p), 0o700)
            func(p)

    shutil.rmtree(path, onerror=retry)
    return not os.path.lexists(path)


def _mount_points() -> set[str]:
    """The mount points of this process's mount namespace (``/proc/self/mountinfo``; empty
    where there is none)."""
    try:
        with open("/proc/self/mountinfo", encoding="utf-8", errors="surrogateescape") as f:
            lines = f.read().splitlines()
    except OSError:
        return set()
    points = set()
    for line in lines:
        fields = line.split(" ")
        if len(fields) > 4:  # octal escapes: \040 space, \011 tab, \012 newline, \134 backslash
            points.add(re.sub(r"\\([0-7]{3})", lambda m: chr(int(m[1], 8)), fields[4]))
    return points


def _is_mount_point(path: Path) -> bool:
    """Whether ``path`` is a mount point: ``os.path.ismount`` (another device), or listed in
    the mount table (a bind mount from the same filesystem, which ``ismount`` misses)."""
    return os.path.ismount(path) or os.path.realpath(path) in _mount_points()


def _busy(out: str | Path, option: str, what: Path) -> UserError:
    return UserError(
        f"{option} {out}: another gentlegrasp command is writing {out} (it holds {what}); "
        "wait for it to finish or choose another folder"
    )


#: the longest file name (bytes) of the usual Linux filesystems (ext4, xfs, btrfs, tmpfs)
_NAME_MAX = 255


def _hidden_prefix(name: str, room: int) -> str:
    """How the hidden entries made for the folder ``name`` start (a lock file, the temporary
    folders of :func:`output_folder`), ``room`` bytes being what follows: ``.NAME.``, or where
    that would make an entry longer than a file name may be (``name`` of 240-255 bytes) ``.`` +
    the name cut short + ``.`` + 16 hex digits of its SHA-256 + ``.``, which always leaves the
    room and differs between names that share the cut."""
    raw = os.fsencode(name)
    if len(raw) + 2 + room <= _NAME_MAX:  # the name every version uses: commands exclude each other
        return f".{name}."
    import hashlib

    digest = hashlib.sha256(raw).hexdigest()[:16]
    cut = raw[: _NAME_MAX - len(digest) - 3 - room]
    while cut and cut[-1] & 0xC0 == 0x80:  # not inside a UTF-8 character
        cut = cut[:-1]
    if cut and cut[-1] >= 0xC0:
        cut = cut[:-1]
    return f".{os.fsdecode(cut)}.{digest}."


def _lock_name(name: str) -> str:
    """The lock file of folder ``name``: ``.NAME.lock``, or a shortened name where that is too
    long (:func:`_hidden_prefix`)."""
    return _hidden_prefix(name, len("lock")) + "lock"


def out_lock_file(out: str | Path) -> Path:
    """The lock file :func:`out_lock` makes next to ``out`` (links resolved as it resolves
    them): one of the command's own files, as everything under ``out`` is."""
    return _lock_path(Path(os.path.realpath(out)))


def _lock_path(target: Path) -> Path:
    """The lock file of the output folder ``target`` (resolved): ``.NAME.lock`` beside it."""
    return target.parent / _lock_name(target.name)


#: the random part of a temporary folder's name: what ``mkdtemp`` writes, exactly 8 of
#: ``[a-z0-9_]`` (``tempfile._RandomNameSequence``; a test checks it), so that a user's own
#: ``.NAME.scratch.tmp`` is no leftover of ours
_TEMP_RANDOM = r"[a-z0-9_]{8}"
#: what every temporary folder's name has after the prefix, before ``mkdtemp``'s random part:
#: a user's ``.NAME.original.tmp`` / ``.NAME.20251224.tmp`` is no leftover of ours (review 16 D5)
_TEMP_MARK = "gentlegrasp-"
#: what follows the prefix in a temporary folder's name: the mark, ``mkdtemp``'s 8 random
#: characters and the ``.tmp`` / ``.old`` suffix
_TEMP_ROOM = len(_TEMP_MARK) + 8 + 4


def _temp_folder(name: str, suffix: str, where: Path) -> Path:
    """A new empty hidden folder in ``where`` for the output folder ``name``:
    ``.NAME.gentlegrasp-xxxxxxxx`` + ``suffix`` (``.tmp``: being built; ``.old``: the output it
    replaces), unique (``mkdtemp``), its name at most 255 bytes (:func:`_hidden_prefix`)."""
    prefix = _hidden_prefix(name, _TEMP_ROOM) + _TEMP_MARK
    return Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=where))


@contextlib.contextmanager
def _out_lock(
    target: Path,
    out: str | Path,
    option: str,
    mounted: bool,
    in_place: bool = False,
    failed: list[str] | None = None,
    unmade: list[int] | None = None,
) -> Iterator[bool]:
    """Hold an exclusive ``flock`` so that a second command writing the same OUT at the same
    time is refused instead of both reporting success and the last one winning: on the mount
    point ``target`` itself (it is never renamed; no file is needed in a parent that may be
    read-only), else on ``.NAME.lock`` next to ``target`` (removed after; a hashed name where
    that is too long, :func:`_lock_name`). ``in_place`` (a
    command that writes into OUT, which is never renamed): an existing ``target`` is locked
    itself as well, so that a command that cannot make the lock file (a read-only parent) is
    still refused and refuses. Yields whether a lock is held (not where ``flock`` is not
    supported, or neither the lock file nor ``target`` can be opened; why: into ``failed``, and
    the errno of a lock file that could not be made into ``unmade``: not EACCES / EPERM where
    the lock file exists, someone else's)."""
    import fcntl

    def locked(path: Path, flags: int) -> int:
        """An fd of ``path`` holding the lock; -1 where it cannot be opened or locked."""
        try:
            fd = os.open(path, flags | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            if failed is not None:
                failed.append(f"{clip(str(path))}: {exc.strerror or exc}")
            # a lock file that is there (another user's: EACCES / EPERM, or a sticky /tmp with
            # fs.protected_regular) was not one that could not be made (review 39 D1)
            there = exc.errno in (errno.EACCES, errno.EPERM) and os.path.lexists(path)
            if unmade is not None and flags & os.O_CREAT and not there:
                unmade.append(exc.errno or 0)
            return -1
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _busy(out, option, path) from None
        except OSError as exc:  # no flock here (ENOLCK...): nobody holds the lock file
            os.close(fd)
            if flags & os.O_CREAT:
                with contextlib.suppress(OSError):
                    os.unlink(path)
            if failed is not None:
                failed.append(f"{clip(str(path))}: flock: {exc.strerror or exc}")
            return -1
        return fd

    fd = dfd = -1
    path = _lock_path(target)
    try:
        if not mounted:
            for _ in range(100):  # another command may remove the file between open and flock
                fd = locked(path, os.O_RDWR | os.O_CREAT)
                if fd < 0:
                    break
                try:
                    if os.fstat(fd).st_ino == os.stat(path).st_ino:
                        break  # locked the file that is there now
                except FileNotFoundError:
                    pass
                os.close(fd)
                fd = -1
        if mounted or (in_place and target.is_dir()):
            dfd = locked(target, os.O_RDONLY | os.O_DIRECTORY)
        yield fd >= 0 or dfd >= 0
    finally:
        if dfd >= 0:
            os.close(dfd)
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.unlink(path)
            os.close(fd)


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and its parents that do not exist yet, innermost first (what a ``mkdir
    -p`` makes, to be removed again while still empty)."""
    missing = []
    while not os.path.lexists(folder) and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


#: errnos of a lock file that could not be made next to OUT, where OUT cannot be made either
#: (EACCES / EPERM only where no lock file is there: :func:`_out_lock`'s ``unmade``)
_CANNOT_MAKE = frozenset({errno.ENOENT, errno.ENOTDIR, errno.EACCES, errno.EPERM, errno.EROFS})


@contextlib.contextmanager
def out_lock(out: str | Path, option: str = "--out") -> Iterator[bool]:
    """The lock :func:`output_folder` holds, for a command that writes into ``out`` in place
    (``evaluate grasps``, which resumes; ``evaluate stiffness``, ``train``, ``generate``) or one
    that takes it before its work and passes it on to :func:`output_folder` (``run``,
    ``detect``): a second command on the same ``out`` at the same time is refused with the same
    one-line ``UserError``. An
    existing ``out`` is locked itself as well, so the lock holds where the lock file cannot be
    made (a read-only parent); where no lock at all can be taken (no ``flock``) a warning line
    says so and the command goes on, as it did before it took one. A missing folder on the way
    that is a broken symbolic link is refused (nothing is made at its target). Parent folders it
    makes for the lock file are removed again if they are still empty at the end. Yields whether
    a lock is held."""
    target = _folder_target(out, option)
    _existing_folder(Path(out), out, option)  # before any mkdir follows a broken link
    created = _missing_folders(target.parent)
    with contextlib.suppress(OSError):  # unwritable: the command's own checks say why
        target.parent.mkdir(parents=True, exist_ok=True)
    try:
        mounted = target.is_dir() and _is_mount_point(target)
        failed: list[str] = []
        unmade: list[int] = []
        with _out_lock(target, out, option, mounted, True, failed, unmade) as held:
            # not where OUT cannot be made either (the command's own check gives the one line:
            # a read-only parent, one that is a file, or /proc, where even root's os.access
            # says writable: review 37 D6): the lock file next to it could not be made either
            writable = target.parent.is_dir() and os.access(target.parent, os.W_OK)
            writable = writable and not any(e in _CANNOT_MAKE for e in unmade)
            if not held and (target.is_dir() or writable):
                sys.stderr.write(
                    f"warning: {option} {clip(str(out))}: cannot be locked ({'; '.join(failed)}); "
                    f"a second command writing {clip(str(out))} at the same time is not refused\n"
                )
            yield held
    finally:
        for c in created:  # innermost first; only while still empty
            with contextlib.suppress(OSError):
                os.rmdir(c)


class _Cancelled(Exception):
    """A signal that ends the command came before the swap started: OUT is left as it was."""


@contextlib.contextmanager
def output_folder(
    out: str | Path,
    *,
    markers: Sequence[str] = (),
    owns: Sequence[str] = (),
    inputs: Sequence[str | Path | None] = (),
    option: str = "--out",
    locked: bool | None = None,
) -> Iterator[Path]:
    """Build an output folder in one go: yields a new, empty temporary folder next to ``out``
    (``.NAME.xxxx.tmp``) to write into; when the block ends without an error it replaces
    ``out`` in one swap (the old folder renamed away, the new one renamed in, the old removed),
    so ``out`` holds exactly one complete output, never a mix with an earlier one. On any error,
    Ctrl-C, SIGTERM or SIGHUP (which raise :class:`~gentlegrasp.errors.Terminated` meanwhile)
    the temporary folder is removed and ``out`` is left as it was.

    The swap and the removal of the old folder run with those signals held back (Python-level
    handlers that record them, :func:`_signals_deferred`): one that comes before the first
    rename cancels the swap (``out`` keeps the old output), a later one lets the swap and the
    removal finish; then it is delivered (``KeyboardInterrupt``, ``Terminated``: exit 130 / 143 /
    129 with the old or the new output complete in place). An error in the swap rolls it back.

    ``out`` must pass :func:`check_replaceable` (``markers``, ``owns``: what the command writes;
    ``inputs``: its input paths, which must not lie inside ``out``; not the current folder); a
    symbolic link is followed (its target is replaced). The new folder gets the old one's mode,
    else 0o777 less the umask. A mount point (which cannot be renamed) is built in a hidden folder
    inside it and its entries are exchanged instead (one rename each). Creating the folder or
    swapping it in raises ``UserError`` naming ``option``; errors of the block propagate
    unchanged.

    The lock on ``out`` (:func:`out_lock`) is taken here unless the caller holds it already:
    ``locked`` is then what :func:`out_lock` yielded (whether a lock is held). A command takes
    it so before its work (``run``, ``detect``), so that a second command on the same ``out``
    is refused at once, not after doing all of its work (review 30 D7)."""
    target = _folder_target(out, option)
    check_replaceable(out, markers, owns=owns, inputs=inputs, option=option)
    tmp: Path | None = None
    created: list[Path] = []  # parent folders made here, removed again if the output fails
    with _terminate_raises(), contextlib.ExitStack() as lock:
        try:
            # a mount point (a container's volume) cannot be renamed: built inside it instead
            mounted = target.is_dir() and _is_mount_point(target)
            where = target if mounted else target.parent
            with _signals_deferred():
                try:
                    created = _missing_folders(where)
                    where.mkdir(parents=True, exist_ok=True)
                    if locked is None:  # else the caller holds out_lock(out)
                        locked = lock.enter_context(_out_lock(target, out, option, mounted))
                    tmp = _temp_folder(target.name, ".tmp", where)
                except OSError as exc:
                    raise UserError(
                        f"{option} {out}: cannot create a folder in {where} "
                        f"({exc.strerror or exc}); choose a writable folder"
                    ) from None
            # what a killed command left (inside a mount point, else next to OUT): only under
            # the lock, which proves that no other command is building it now. A half-built
            # output is removed; an earlier output left aside is named (inside a mount point
            # it is replaced with the rest)
            for left in _leftovers(target, None if mounted else where) if locked else []:
                if left == tmp:
                    continue
                if left.name.endswith(".tmp"):
                    _remove_tree(left)
                else:
                    sys.stderr.write(
                        f"warning: {option} {out}: {left} holds an earlier output left by an "
                        "interrupted command; "
                        + (
                            "it is replaced with the rest (move it out of the folder first to "
                            "keep it)\n"
                            if mounted
                            else "it is kept (remove it when it is not needed)\n"
                        )
                    )
            yield tmp
            with _signals_deferred(f"{option} {out}: finishing the output folder...") as got:
                # files may have turned up in OUT while the command worked: never delete them
                why = _not_replaceable(target, markers, owns, exclude=(tmp.name,))
                if why:
                    kept = _keep_aside(tmp, target)
                    tmp = None
                    created = []
                    raise UserError(
                        f"{option} {out}: changed while the command worked, now {why}; {out} is "
                        f"left as it was and the new output kept in {kept}"
                    )
                try:
                    if mounted:
                        old = _move_in(tmp, target, got)
                    else:
                        os.chmod(tmp, _dir_mode(target))
                        try:
                            old = _swap_in(tmp, target, got)
                        except OSError as exc:
                            if exc.errno not in (errno.EBUSY, errno.EXDEV):
                                raise
                            # a mount point that was not recognised: exchange the entries
                            tmp = _copy_inside(tmp, target)
                            old = _move_in(tmp, target, got)
                except OSError as exc:
                    kept = _keep_aside(tmp, target)
                    tmp = None
                    created = []
                    raise UserError(
                        f"{option} {out}: could not put the new output in place "
                        f"({exc.strerror or exc}); the old one is unchanged, the new one kept "
                        f"in {kept}"
                    ) from None
                tmp = None
                created = []
                # the new output is in place: removing the old one is finished before a signal
                # held back meanwhile is delivered (never an "interrupted" exit with leftovers)
                if old is not None:
                    got.abortable = True  # a second signal stops the removal
                    aborted = False
                    try:
                        gone = _remove_tree(old)
                    except _Abort:
                        gone, aborted = False, True
                        sys.stderr.write(
                            f"{option} {out}: stopped removing the previous output (signalled "
                            f"again): it is left in {old}\n"
                        )
                    finally:
                        got.abortable = False
                    if not gone and not aborted:
                        sys.stderr.write(
                            f"warning: {option} {out}: could not remove the previous output, "
                            f"left in {old}\n"
                        )
        finally:
            with _signals_deferred() as held:
                if tmp is not None:
                    held.abortable = True
                    try:
                        shutil.rmtree(tmp, ignore_errors=True)
                    except _Abort:
                        sys.stderr.write(
                            f"{option} {out}: stopped removing the unfinished new output "
                            f"(signalled again): it is left in {tmp}\n"
                        )
                    held.abortable = False
                lock.close()  # the lock file out of the parent folders made here
                for c in created:  # innermost first; only while still empty
                    with contextlib.suppress(OSError):
                        os.rmdir(c)


def _copy_inside(tmp: Path, target: Path) -> Path:
    """A copy of the new output ``tmp`` in a hidden folder inside the mount point ``target``
    (renaming across a mount point fails), ``tmp`` removed once it is complete; returns it."""
    inner = _temp_folder(target.name, ".tmp", target)
    try:
        shutil.copytree(tmp, inner, symlinks=True, dirs_exist_ok=True)
    except BaseException:
        shutil.rmtree(inner, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)
    return inner


def _move_in(tmp: Path, target: Path, got: list[int]) -> Path:
    """For a mount point: the old entries moved into a hidden folder, the new ones moved in (one
    rename each), rolled back on any error (re-raised); returns the hidden folder with the old
    entries."""
    old = _temp_folder(target.name, ".old", target)
    moved_out: list[str] = []
    moved_in: list[str] = []
    try:
        if got:
            raise _Cancelled
        # another command's unfinished build (no lock could be taken) is not ours to remove
        others = {p.name for p in _leftovers(target) if p.name.endswith(".tmp")}
        for name in sorted(set(os.listdir(target)) - {tmp.name, old.name} - others):
            os.rename(target / name, old / name)
            moved_out.append(name)
        for name in sorted(os.listdir(tmp)):
            os.rename(tmp / name, target / name)
            moved_in.append(name)
    except BaseException:
        for name in moved_in:  # take out what came in, put back what was there
            with contextlib.suppress(OSError):
                os.rename(target / name, tmp / name)
        for name in moved_out:
            with contextlib.suppress(OSError):
                os.rename(old / name, target / name)
        with contextlib.suppress(OSError):
            old.rmdir()
        raise
    with contextlib.suppress(OSError):
        os.rmdir(tmp)
    return old


def _swap_in(tmp: Path, target: Path, got: list[int]) -> Path | None:
    """The old ``target`` renamed onto an empty hidden placeholder, ``tmp`` renamed to
    ``target``; rolled back on any error (re-raised). Returns the folder holding the old output,
    if any."""
    old: Path | None = None
    renamed = False
    try:
        if os.path.lexists(target):
            old = _temp_folder(target.name, ".old", target.parent)
        if got:
            raise _Cancelled
        if old is not None:
            os.rename(target, old)  # onto the empty placeholder: one rename
            renamed = True
        os.rename(tmp, target)
    except BaseException:
        if renamed and not os.path.lexists(target):
            with contextlib.suppress(OSError):
                os.rename(old, target)  # type: ignore[arg-type]
        if old is not None:
            with contextlib.suppress(OSError):
                old.rmdir()  # the placeholder, once empty again
        raise
    return old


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


_CV2_LOG_LOCK = threading.Lock()
#: [decodes now inside _cv2_quiet, OpenCV's log level before the first of them]
_CV2_LOG_STATE: list[int] = [0, 0]


@contextlib.contextmanager
def _cv2_quiet(cv2: Any) -> Iterator[None]:
    """OpenCV's own log lines (``[ WARN:0@0.1] global grfmt_png.cpp:792 ... PNG input buffer is
    incomplete``, ``[ERROR:...]``) silenced while the block runs: the caller says in one line
    what is wrong with the file. The level is process-wide, so concurrent blocks share one
    switch-off and the level is restored once, when the last of them ends, to what it was
    before the first (a user's own level stays)."""
    log = cv2.utils.logging
    with _CV2_LOG_LOCK:
        if _CV2_LOG_STATE[0] == 0:
            _CV2_LOG_STATE[1] = log.getLogLevel()
            log.setLogLevel(log.LOG_LEVEL_SILENT)
        _CV2_LOG_STATE[0] += 1
    try:
        yield
    finally:
        with _CV2_LOG_LOCK:
            _CV2_LOG_STATE[0] -= 1
            if _CV2_LOG_STATE[0] == 0:
                log.setLogLevel(_CV2_LOG_STATE[1])


def decode_image(data: bytes, flags: int | None = None) -> np.ndarray | None:
    """Decode image file bytes with OpenCV (``cv2.imdecode``; ``flags`` default
    ``IMREAD_UNCHANGED``); None when OpenCV cannot decode them. OpenCV's log lines are
    silenced during the decode (:func:`_cv2_quiet`); libpng's own ``libpng error: ...`` lines
    are not OpenCV's to silence, so PNG readers check the chunks first
    (:func:`gentlegrasp._png.check_png_data`).

    Read the bytes with Python (``Path.read_bytes``) and decode them here instead of passing a
    path to ``cv2.imread`` / ``cv2.imwrite`` / ``cv2.haveImageReader``: OpenCV's Python binding
    crashes the process (segmentation fault) on a file name that is not valid UTF-8."""
    import cv2

    if not data:
        return None
    buf = np.frombuffer(data, np.uint8)
    with _cv2_quiet(cv2):
        return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED if flags is None else flags)


def read_png(path: str | Path, *, flags: int | None = None) -> np.ndarray:
    """Read a PNG unchanged (8/16-bit, grey or RGB); raises ValueError naming the file. A PNG's
    chunks and image data are checked first (:func:`gentlegrasp._png.check_png_data`), so
    damaged image data is that one line, without libpng's or OpenCV's lines on stderr."""
    import cv2

    from ._png import check_png_data

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: file not found")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ValueError(f"{p}: cannot read ({e.strerror or e})") from None
    try:
        data = check_png_data(data, p)
    except UserError as e:
        raise ValueError(str(e)) from None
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


def check_input_file(path: str | Path, *, what: str = "file") -> Path:
    """``path`` as a Path if it is an existing regular file (or a link to one); otherwise a
    :class:`ConfigError` saying what it is instead: missing, a broken link, a directory, a
    device or pipe, or not accessible. Opens nothing."""
    p = Path(path)
    try:
        if not p.exists():
            if p.is_symlink():
                raise ConfigError(
                    f"{p}: a broken symbolic link (or a link loop), expected {a_or_an(what)}"
                )
            raise ConfigError(f"{p}: {what} not found")
        if p.is_dir():
            raise ConfigError(f"{p}: is a directory, expected {a_or_an(what)}")
        if not p.is_file():
            raise ConfigError(
                f"{p}: not a regular file (a device or pipe?), expected {a_or_an(what)}"
            )
    except (OSError, ValueError) as exc:  # e.g. a name too long, a NUL byte, no permission
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigError(f"{clip(str(p))}: cannot read the {what}: {clip(reason)}") from None
    return p


def read_text_file(path: str | Path, *, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> str:
    """Read a UTF-8 text file of at most ``max_bytes`` bytes.

    Every problem (missing, a folder, a device or pipe, unreadable, too large, not UTF-8) raises
    :class:`ConfigError` naming the file and ``what`` was expected; nothing unbounded is read.
    """
    p = Path(path)
    try:
        check_input_file(p, what=what)
        size = p.stat().st_size
        if size > max_bytes:
            raise ConfigError(
                f"{p}: {size} bytes is larger than the {_human(max_bytes)} allowed for {a_or_an(what)}"
            )
        with p.open("rb") as f:
            raw = f.read(max_bytes + 1)
    except (OSError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigError(f"{clip(str(p))}: cannot read the {what}: {clip(reason)}") from None
    if len(raw) > max_bytes:
        raise ConfigError(f"{p}: larger than the {_human(max_bytes)} allowed for {a_or_an(what)}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a UTF-8 text file (expected {a_or_an(what)})") from None


def _human(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n} bytes"


class DuplicateKeyError(ValueError):
    """A key given twice in one JSON object (raised by :func:`unique_json_object`); its text is
    ``duplicate key 'KEY'; each key may appear once``, for a one-line error naming the file."""

    def __init__(self, key: str) -> None:
        super().__init__(f"duplicate key {clip(repr(key))}; each key may appear once")
        self.key = key


def unique_json_object(items: list[tuple[str, Any]]) -> dict[str, Any]:
    """``object_pairs_hook`` for :func:`json.loads` that refuses a key given twice in one object
    (:class:`DuplicateKeyError`; ``json`` keeps the last one silently, YAML files' are refused).
    One ``dict`` and a length compare per object, the key looked for only when there is one:
    about 1.4x ``json.loads``'s time (0.4-0.6 ms more on a 178 kB evaluation scene record, read
    once per scene on resume; 2 us on a dataset.json)."""
    out = dict(items)
    if len(out) != len(items):
        seen: set[str] = set()
        for k, _ in items:
            if k in seen:
                raise DuplicateKeyError(k)
            seen.add(k)
    return out


def loads_json(text: str | bytes) -> Any:
    """``json.loads(text)`` refusing duplicate keys (:func:`unique_json_object`): what every
    reader of a JSON file a user may have written or edited uses. Raises ``ValueError``
    (``json.JSONDecodeError``, :class:`DuplicateKeyError`, Python's integer digit limit) and
    ``RecursionError``, for the caller to word with the file's name."""
    return json.loads(text, object_pairs_hook=unique_json_object)


def load_json_file(
    path: str | Path,
    *,
    what: str = "JSON file",
    max_bytes: int = MAX_FILE_BYTES,
) -> Any:
    """Read a JSON file with the same bounds as :func:`load_yaml_file` (size, nesting depth);
    ``max_bytes`` lowers the size cap for small files (e.g. camera intrinsics). A key given
    twice in one object is refused, as YAML files' are (``json`` keeps the last one silently;
    :func:`loads_json`)."""
    p = str(path)
    text = read_text_file(path, what=what, max_bytes=max_bytes)
    try:
        data = loads_json(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{p}: not valid JSON (truncated or corrupt?) at line {exc.lineno}, column "
            f"{exc.colno}: {exc.msg}"
        ) from None
    except DuplicateKeyError as exc:
        raise ConfigError(
            f"{p}: duplicate key {clip(repr(exc.key))} in the {what}; each key may appear once"
        ) from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply (at most {MAX_DEPTH} levels)") from None
    except ValueError as exc:
        raise ConfigError(f"{p}: invalid value in the {what}: {parse_error_text(exc)}") from None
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
