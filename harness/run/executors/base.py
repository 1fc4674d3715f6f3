"""What every executor shares: the :class:`Executor` base class (the seam the runner and ``cross_validate`` run
tasks through), task timeouts, crash messages and the worker side of a task (dying with the parent, ignoring
interrupts, catching the task's exception, sending its reply).

See :mod:`harness.run.executors` for what every executor guarantees (timeouts, crashes, no orphan, interrupts).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from abc import ABC, abstractmethod
from typing import Any, Callable, ClassVar, Iterator, Sequence

EXECUTOR_NAMES = ("serial", "process", "dask")

#: Seconds a task may run before it is stopped and reported as an error. Far above any honest case: the
#: built-in experiments' longest (the 7-joint Kinova arm, 5 s simulated at dt = 1 ms) took at most 1.9 s
#: on a loaded 2-core machine, and a 10-minute simulation of such an arm at dt = 0.1 ms (6 million steps
#: at ~35k steps/s) takes about 3 minutes, so this only ever stops a case that hangs.
DEFAULT_CASE_TIMEOUT_S = 1800.0

#: The longest single wait (s) of an executor or alarm: a longer timeout is waited for in pieces of it (poll()
#: takes at most 2^31 ms, about 24.8 days, and setitimer at most a time_t; --case-timeout 86400 on a batch of 64
#: cases is 64 days).
MAX_WAIT_S = 3600.0

#: The status of a reply from the process that ran a task: fn returned (the value is its result), or not (a message).
OK, FAILED = "ok", "failed"
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


class ExecutorError(ValueError):
    """An executor that cannot be used as asked."""


class CaseTimedOut(BaseException):
    """Raised inside a task by the serial executor's alarm (a BaseException, so that a task's own
    ``except Exception`` cannot swallow it)."""


class Executor(ABC):
    """Runs ``fn`` on every task and yields ``(task, result)`` as tasks finish (in any order).

    ``fn`` must catch its own exceptions and return a result; an executor reports failures of the
    machinery (a crashed worker, a timed-out task, a lost cluster) through ``on_crash(task, message)``,
    whose return value stands for the task's result.

    Attributes:
        name: the executor's name in ``make_executor`` and ``--executor``.
        workers: tasks run at the same time (1 for the serial executor).
        case_timeout: seconds each case of a task may run (``task_timeout``); ``math.inf`` for none.
    """

    name: ClassVar[str]

    def __init__(self, workers: int | None = None, case_timeout: float | None = None):
        self.workers = workers or default_workers()
        if self.workers < 1:
            raise ExecutorError(f"workers = {self.workers}; it must be >= 1")
        self.case_timeout = check_timeout(case_timeout)

    def timeout_of(self, task: Any) -> float:
        """Seconds ``task`` may run: ``case_timeout`` for each case it holds (``task_timeout``)."""
        return task_timeout(self.case_timeout, task)

    @abstractmethod
    def run(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any], on_crash: Callable[[Any, str], Any]
    ) -> Iterator[tuple[Any, Any]]:
        """``(task, fn(task))`` for every task as it finishes, or ``(task, on_crash(task, message))``."""

    def describe(self) -> dict[str, Any]:
        """How this executor runs tasks: name, workers, what ``_placement`` adds, the case timeout in s."""
        return {
            "executor": self.name,
            "workers": self.workers,
            **self._placement(),
            "case_timeout_s": self.case_timeout,
        }

    def _placement(self) -> dict[str, Any]:
        """Where the workers are, for ``describe`` (the start method, a cluster's address); none by default."""
        return {}


def default_workers() -> int:
    """The cores this process may run on (at least 1): the default number of workers."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def check_timeout(case_timeout: float | None) -> float:
    """``case_timeout`` in s, checked (None: DEFAULT_CASE_TIMEOUT_S); ExecutorError for anything but a number > 0."""
    if case_timeout is None:
        return DEFAULT_CASE_TIMEOUT_S
    if isinstance(case_timeout, bool) or not isinstance(case_timeout, (int, float)) or not case_timeout > 0:
        raise ExecutorError(f"case timeout = {case_timeout!r}; give a number of seconds > 0 (inf for none)")
    return float(case_timeout)


def wait_for(deadline: float) -> float | None:
    """Seconds to wait now for a ``deadline`` on time.monotonic() (None: forever), at most MAX_WAIT_S."""
    if math.isinf(deadline):
        return None
    return min(MAX_WAIT_S, max(0.0, deadline - time.monotonic()))


def task_timeout(case_timeout: float, task: Any) -> float:
    """The timeout of ``task`` in s: ``case_timeout`` for each of the cases it holds (a task with a ``size``
    attribute, such as the runner's batches, holds that many; any other task one)."""
    size = getattr(task, "size", 1)
    return case_timeout * (size if isinstance(size, int) and size >= 1 else 1)


def timeout_message(seconds: float) -> str:
    """What a task stopped after ``seconds`` s reports."""
    return f"timed out after {seconds:g} s (case timeout)"


def crash_message(exitcode: int | None) -> str:
    """What killed a worker, from ``Process.exitcode`` (negative: the signal)."""
    if exitcode is not None and exitcode < 0:
        try:
            how = f"killed by signal {-exitcode} ({signal.Signals(-exitcode).name})"
        except ValueError:
            how = f"killed by signal {-exitcode}"
    else:
        how = f"exit code {exitcode}"
    return f"worker process crashed: {how} (engine segfault or out of memory?)"


def die_with_parent(parent_pid: int) -> None:
    """In a new worker process: be SIGKILLed by the kernel when the parent dies (Linux), and leave at
    once if it already has. Linux ties the death signal to the parent THREAD that forked us, so the
    thread that starts workers must outlive them (each executor waits for its workers on that thread)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
            pass
    if os.getppid() != parent_pid:
        os._exit(1)


def _ignore_interrupts() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def call(fn: Callable[[Any], Any], task: Any) -> tuple[str, Any]:
    """``(OK, fn(task))``, or ``(FAILED, message)`` when ``fn`` raises."""
    try:
        return OK, fn(task)
    except Exception as exc:  # fn should not raise; if it does, the task is a failure, not the run's end
        return FAILED, f"{type(exc).__name__}: {exc}"


def become_worker(parent_pid: int) -> None:
    """In a process forked to run tasks: die with the parent (``die_with_parent``) and leave Ctrl-C and SIGTERM to
    the main process, which stops its workers itself (so an interrupted task is never mistaken for a crash)."""
    die_with_parent(parent_pid)
    _ignore_interrupts()


def send_reply(conn: Any, reply: tuple[str, Any]) -> None:
    """Send ``reply`` (``call``'s) back to the parent over ``conn``; an unpicklable result is sent as a failure."""
    try:
        conn.send(reply)
    except Exception as exc:  # an unpicklable result
        conn.send((FAILED, f"the result cannot be sent back: {type(exc).__name__}: {exc}"))
