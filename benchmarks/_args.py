"""Shared command-line checks of the benchmark scripts (imported by the scripts in this folder).

A bad value is one error line (:class:`ArgumentParser`'s ``ap.error``: argparse's message without
the usage lines, exit status 2) before any work starts;
output paths are checked up front; the project's own user errors (``UserError``) become one
line, exit 2, instead of a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NoReturn

#: The largest ``--seed``: scene seeds come from ``numpy.random.SeedSequence([seed, index])``,
#: which takes non-negative integers; the harness's seeds are 32-bit.
SEED_MAX = 2**32 - 1


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser whose errors are one line, ``PROG: error: MESSAGE (see --help)``, exit
    status 2 (argparse prints the usage lines first); its subparsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        msg = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {msg} (see --help)\n")


def int_range(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[lo, hi]`` (``hi`` None: no upper bound)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer") from None
        if v < lo or (hi is not None and v > hi):
            allowed = f">= {lo}" if hi is None else f"from {lo} to {hi}"
            raise argparse.ArgumentTypeError(f"{v}: expected an integer {allowed}")
        return v

    parse.__name__ = "int"  # argparse names the type in its "invalid int value" message
    return parse


#: ``--seed``: 0 .. 2**32-1 (a negative seed was a SeedSequence traceback)
seed_type = int_range(0, SEED_MAX)
#: a count of at least one (scenes, repeats, iterations, workers, threads, ...)
positive = int_range(1)


def check_out_file(ap: argparse.ArgumentParser, path: Path, option: str = "--out") -> Path:
    """``ap.error`` unless ``path`` can become an output file: not a folder, its folder is (or
    can be created as) a writable folder, not a path under a file. Creates nothing."""
    from gentlegrasp.errors import UserError
    from gentlegrasp.pipeline import check_out_dir

    if str(path).strip() == "":
        ap.error(f"{option}: empty path; expected an output file")
    if path.is_dir():
        ap.error(f"{option} {path}: is a folder; expected an output file")
    try:
        check_out_dir(path.parent, option=f"{option} {path}: its folder")
    except UserError as e:
        ap.error(str(e))
    return path


def check_out_folder(ap: argparse.ArgumentParser, path: Path, option: str = "--out") -> Path:
    """``ap.error`` unless ``path`` can become an output folder (see ``check_out_dir``)."""
    from gentlegrasp.errors import UserError
    from gentlegrasp.pipeline import check_out_dir

    try:
        check_out_dir(path, option=option)
    except UserError as e:
        ap.error(str(e))
    return path


def check_backends(
    ap: argparse.ArgumentParser, names: Iterable[str], option: str = "--backend"
) -> None:
    """``ap.error`` for a backend name that is not registered."""
    from gentlegrasp.plugins import get_registry

    known = get_registry().names("backends")
    for b in names:
        if b not in known:
            ap.error(f"{option}: unknown backend {b!r}; registered: {', '.join(known)}")


@contextlib.contextmanager
def user_errors(prog: str) -> Iterator[None]:
    """Turn the project's user errors (``UserError``: bad config, options, files) raised inside
    the block into one line on stderr and exit status 2."""
    from gentlegrasp.errors import UserError

    try:
        yield
    except UserError as e:
        msg = " ".join(str(e).split())
        print(f"{prog}: error: {msg}", file=sys.stderr)
        raise SystemExit(2) from None


def json_lines(
    path: Path, text: str, error: type[Exception] = ValueError
) -> Iterator[tuple[int, Any]]:
    """``(line number, value)`` for each line of JSON-lines ``text`` (the contents of ``path``),
    blank lines skipped; ``error`` naming the file and line for a line that is not JSON (a
    truncated or foreign file)."""
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            value = json.loads(line)
        except ValueError as e:
            raise error(f"{path}:{n}: not a JSON record (truncated?) ({e})") from None
        yield n, value
