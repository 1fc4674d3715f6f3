"""Wall time of a run's phases, for ``simxval bench``'s whole-run figures. Measurement only: nothing here changes a
result, and outside a recording a phase costs one list check.

The runner marks its phases with :func:`timed` (imports, model check, cases, store, audit, compare, report); while
:func:`recording` is active in the process, each phase's seconds are summed under its name. A phase inside another
(a case's store inside the cases) counts for itself only: its time is taken out of the enclosing phase, so the
phases of a recording add up to at most the wall time around them.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

#: The phases the runner marks, in the order a run passes them (``simxval bench`` reports them so).
PHASES = ("imports", "model check", "cases", "store", "audit", "compare", "report")

_recordings: list[dict[str, float]] = []
#: the open phases, innermost last: [name, start (perf_counter s), seconds spent in phases nested inside]
_open: list[list] = []


@contextmanager
def timed(name: str) -> Iterator[None]:
    """Add the seconds spent inside (less those of phases nested inside) to ``name`` in every active recording."""
    if not _recordings:
        yield
        return
    entry = [name, time.perf_counter(), 0.0]
    _open.append(entry)
    try:
        yield
    finally:
        _open.remove(entry)
        elapsed = time.perf_counter() - entry[1]
        if _open:
            _open[-1][2] += elapsed
        for recording_ in _recordings:
            recording_[name] = recording_.get(name, 0.0) + elapsed - entry[2]


@contextmanager
def recording() -> Iterator[dict[str, float]]:
    """A dict filled, while the block runs, with phase name -> seconds (s) of every :func:`timed` phase in this
    process (a worker process records nothing: measure with the serial executor)."""
    phases: dict[str, float] = {}
    _recordings.append(phases)
    try:
        yield phases
    finally:
        _recordings.remove(phases)
