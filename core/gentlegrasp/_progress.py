"""The progress bar of the core's long commands (``generate``, ``evaluate grasps``)."""

from __future__ import annotations

from typing import Any


def progress_bar(*, enabled: bool = True) -> Any:
    """A rich ``Progress`` with description, bar, done/total and time left; ``enabled=False``
    gives the same object with its display switched off (``--no-progress``)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
    )
