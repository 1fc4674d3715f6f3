"""Executors: where cases run. One seam, three implementations with the same results.

``serial`` runs in this process; ``process`` (the default) in local worker processes, one per core;
``dask`` on a Dask distributed cluster (a local one unless an address is given). Each case is a pure
function of its spec and seed, so every executor gives bit-identical trajectories.

An executor is generic over its tasks (a task may be one case or, later, a batch of cases) and never
hangs or leaves a process behind:

- A task running longer than ``case_timeout`` seconds (default DEFAULT_CASE_TIMEOUT_S) is stopped and
  reported through ``on_crash(task, "timed out after N s (case timeout)")``; the others go on. The process
  executor kills the worker running it; the dask executor runs every task in a forked child of the Dask
  worker and kills the child; the serial executor raises CaseTimedOut inside the task from SIGALRM, which
  works only on the main thread and only while the task runs Python code (a call stuck inside an engine's
  C code is not interrupted until it returns).
- A task whose process dies (engine segfault, os._exit, the OOM killer) is reported through ``on_crash``.
- Worker processes never outlive the process that started them: on Linux they ask the kernel for
  SIGKILL when their parent dies (prctl PR_SET_PDEATHSIG), so even SIGKILL of the main process leaves no
  orphan; Dask's local workers exit through distributed's own parent-alive pipe.
- Workers ignore SIGINT and SIGTERM. Ctrl-C reaches the whole process group, but stopping is the main
  process's job: it kills its workers itself, so an interrupted case is never mistaken for a crashed one.
- dask: a case whose worker dies is an error case (the local cluster retries nothing, like the process
  executor); a cluster left without workers for DASK_NO_WORKERS_GRACE_S, or a lost scheduler, ends the
  run with the remaining cases reported through ``on_crash``; an unreachable ``address`` is an
  ExecutorError after DASK_CONNECT_TIMEOUT_S.

Layout: :mod:`.base` (the :class:`Executor` base class, timeouts, crash messages, the worker side of a task),
:mod:`.serial`, :mod:`.process`, :mod:`.dask` (one subclass each), and :func:`make_executor` here.
"""

from __future__ import annotations

from harness.run.executors.base import (
    DEFAULT_CASE_TIMEOUT_S,
    EXECUTOR_NAMES,
    MAX_WAIT_S,
    CaseTimedOut,
    Executor,
    ExecutorError,
    default_workers,
    die_with_parent,
    task_timeout,
    timeout_message,
)
from harness.run.executors.dask import (
    DASK_CLOSE_TIMEOUT_S,
    DASK_CONNECT_TIMEOUT_S,
    DASK_NO_WORKERS_GRACE_ENV,
    DASK_NO_WORKERS_GRACE_S,
    DASK_POLL_S,
    DASK_STOP_TIMEOUT_S,
    DaskExecutor,
    dask_setup,
    dask_teardown,
    no_workers_grace,
)
from harness.run.executors.process import ProcessExecutor
from harness.run.executors.serial import SerialExecutor

__all__ = [
    "DASK_CLOSE_TIMEOUT_S",
    "DASK_CONNECT_TIMEOUT_S",
    "DASK_NO_WORKERS_GRACE_ENV",
    "DASK_NO_WORKERS_GRACE_S",
    "DASK_POLL_S",
    "DASK_STOP_TIMEOUT_S",
    "DEFAULT_CASE_TIMEOUT_S",
    "EXECUTOR_NAMES",
    "MAX_WAIT_S",
    "CaseTimedOut",
    "DaskExecutor",
    "Executor",
    "ExecutorError",
    "ProcessExecutor",
    "SerialExecutor",
    "dask_setup",
    "dask_teardown",
    "default_workers",
    "die_with_parent",
    "make_executor",
    "no_workers_grace",
    "task_timeout",
    "timeout_message",
]


def make_executor(
    name: str = "process", workers: int | None = None, address: str | None = None, case_timeout: float | None = None
) -> Executor:
    """An executor by name (``serial``, ``process``, ``dask``); ``case_timeout`` in s (default
    DEFAULT_CASE_TIMEOUT_S, ``math.inf`` for none)."""
    if name == "serial":
        return SerialExecutor(case_timeout)
    if name == "process":
        return ProcessExecutor(workers, case_timeout)
    if name == "dask":
        return DaskExecutor(workers, address, case_timeout)
    raise ExecutorError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTOR_NAMES)}")
