"""Run gentlegrasp's console entry point in-process, for the CLI tests."""

from __future__ import annotations

from typing import Any

from gentlegrasp.cli import main


def run_main(args: list[Any], capsys: Any) -> tuple[int, str, str]:
    """``main(args)`` in this process; returns (exit status, stdout, stderr). Any exception
    other than SystemExit escapes and fails the test with its traceback."""
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err
