"""What happened to a case: the one status vocabulary of the loop, the runner, the store, the verdicts, the report
and ``cross_validate``.

A :class:`Status` is a ``str`` (``Status.OK == "ok"``), so stored tables and case records hold the same plain strings
as ever and compare equal to the members.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    """The status of one case (one run of a controller on a plant and an engine)."""

    #: the run finished; its trajectory is stored
    OK = "ok"
    #: the state left the finite range (or an engine reported it); the trajectory up to then is stored
    DIVERGED = "diverged"
    #: the engine does not hold the plant's reference model (``harness.checks.model_check``); never compared
    MODEL_MISMATCH = "model_mismatch"
    #: the engine lacks a capability the plant or the settings need
    UNSUPPORTED = "unsupported"
    #: the case could not be built or run (an engine that failed to build, a controller that raised, a crash)
    ERROR = "error"
    #: a stored case whose trajectory is missing, altered or unreadable (reported by the comparison, never stored)
    UNREADABLE = "unreadable"


#: Statuses a finished case can have that --resume keeps (a case with any other status is run again).
FINAL_STATUSES = (Status.OK, Status.DIVERGED, Status.MODEL_MISMATCH)
#: Statuses whose case folder holds a trajectory, and so take part in a cross-engine comparison.
WITH_TRAJECTORY = (Status.OK, Status.DIVERGED)
