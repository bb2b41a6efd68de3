"""The progress bar of the core's long commands (``generate``, ``evaluate grasps``, ``demo``):
drawn on stderr, as ``train``'s and ``evaluate stiffness``'s are, so that stdout holds the
results alone (review 30 D9: the bar's final frame was a stdout line in a pipe)."""

from __future__ import annotations

import os
import sys
from typing import Any


def same_terminal() -> bool:
    """Whether stdout and stderr are the same terminal: then a line the command prints while
    its bar is shown goes through the bar's console (``bar.console.print``: above the bar)
    instead of into the bar's line; stdout elsewhere (a pipe, a file) is left alone. (rich's
    own ``redirect_stdout`` does not catch ``click.echo``, which wraps rich's proxy of stdout
    in a stream of its own, and would send stdout to stderr where they differ.)"""
    try:
        a, b = sys.stdout.fileno(), sys.stderr.fileno()
        return os.isatty(a) and os.isatty(b) and os.path.samestat(os.fstat(a), os.fstat(b))
    except (AttributeError, OSError, ValueError):  # a captured stream has no descriptor
        return False


def progress_bar(*, enabled: bool = True) -> Any:
    """A rich ``Progress`` on stderr with description, bar, done/total and time left;
    ``enabled=False`` gives the same object with its display switched off (``--no-progress``),
    and so does a stderr that is not a terminal (a pipe, a CI log), as ``evaluate stiffness``'s
    bars: rich ends a non-interactive display with its last frame, a line that would stand
    before the one-line error of a command that fails."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    console = Console(stderr=True)
    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        redirect_stdout=False,
        disable=not (enabled and console.is_interactive),
    )
