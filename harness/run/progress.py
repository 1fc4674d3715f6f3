"""What a run shows on the terminal while it works: a progress bar over the cases, then one line per phase after
them (comparison, report). Display only: nothing here changes a result."""

from __future__ import annotations

import time
from contextlib import contextmanager, nullcontext
from typing import Any

from harness.run.timing import timed


@contextmanager
def phase(enabled: bool, what: str, timing: str | None = None):
    """While the work after the cases runs: a spinner saying ``what`` (on a terminal), then one line with its
    duration, so a long comparison or report is never silence after the progress bar. ``timing``: the phase's name
    in ``harness.run.timing`` (its seconds are recorded under it, shown or not)."""
    with timed(timing) if timing else nullcontext():
        if not enabled:
            yield
            return
        from rich.console import Console

        console, started = Console(), time.perf_counter()
        with console.status(f"{what}..."):
            yield
        console.print(f"{what}: done in {time.perf_counter() - started:.1f} s", highlight=False)


class _NoBar:
    """The progress bar of a run that shows none (not asked for, or no case to run)."""

    def advance(self, row: dict[str, Any]) -> None:
        pass

    def close(self) -> None:
        pass


class _Bar:
    """A rich progress bar over ``total`` cases."""

    def __init__(self, total: int):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(
            TextColumn("[bold]cases"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.description}"),
            transient=False,
        )
        self._bar.start()
        self._task = self._bar.add_task("", total=total)

    def advance(self, row: dict[str, Any]) -> None:
        """One more case done; ``row``: its cases.parquet row (shown: scenario, controller, engine, status)."""
        self._bar.update(
            self._task, advance=1, description=f"{row['scenario']}/{row['controller']}/{row['engine']}: {row['status']}"
        )

    def close(self) -> None:
        self._bar.stop()


def progress_bar(enabled: bool, total: int) -> _Bar | _NoBar:
    """A progress bar over ``total`` cases: a rich one when ``enabled`` and there is a case, else one that shows
    nothing (both have ``advance(row)`` and ``close()``)."""
    return _Bar(total) if enabled and total > 0 else _NoBar()
