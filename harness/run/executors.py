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
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from typing import Any, Callable, Iterator, Protocol, Sequence

EXECUTOR_NAMES = ("serial", "process", "dask")

#: Seconds a task may run before it is stopped and reported as an error. Far above any honest case: the
#: built-in experiments' longest (the 7-joint Kinova arm, 5 s simulated at dt = 1 ms) took at most 1.9 s
#: on a loaded 2-core machine, and a 10-minute simulation of such an arm at dt = 0.1 ms (6 million steps
#: at ~35k steps/s) takes about 3 minutes, so this only ever stops a case that hangs.
DEFAULT_CASE_TIMEOUT_S = 1800.0
#: Seconds to wait for a Dask scheduler given by address before giving up (a scheduler on the same
#: network answers in milliseconds; distributed's own default is 30 s).
DASK_CONNECT_TIMEOUT_S = 5.0
#: Seconds a Dask cluster may have no worker while cases wait before they are reported lost. A killed
#: local worker is back in about 3 s, 7 s on a 2-core machine loaded 3.5 times over.
DASK_NO_WORKERS_GRACE_S = 30.0
#: The environment variable that overrides DASK_NO_WORKERS_GRACE_S (seconds > 0), for a cluster whose workers
#: take longer to come back, or a test that need not wait for a nanny that does not exist.
DASK_NO_WORKERS_GRACE_ENV = "SIMXVAL_DASK_NO_WORKERS_GRACE_S"
#: Seconds a finished run gives its client and local cluster to close cleanly (under three concurrent test
#: suites on a 2-core machine a clean close took over 5 s) before the workers are stopped at once.
DASK_CLOSE_TIMEOUT_S = 30.0
#: Seconds a local Dask worker gets to stop after an interruption before it is killed.
DASK_STOP_TIMEOUT_S = 0.5
#: Seconds between health checks of a Dask cluster while no case finishes.
DASK_POLL_S = 0.5

#: The longest single wait (s) of an executor or alarm: a longer timeout is waited for in pieces of it (poll()
#: takes at most 2^31 ms, about 24.8 days, and setitimer at most a time_t; --case-timeout 86400 on a batch of 64
#: cases is 64 days).
MAX_WAIT_S = 3600.0

_OK, _FAILED = "ok", "failed"
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


class ExecutorError(ValueError):
    """An executor that cannot be used as asked."""


class CaseTimedOut(BaseException):
    """Raised inside a task by the serial executor's alarm (a BaseException, so that a task's own
    ``except Exception`` cannot swallow it)."""


class Executor(Protocol):
    """Runs ``fn`` on every task and yields ``(task, result)`` as tasks finish (in any order).

    ``fn`` must catch its own exceptions and return a result; an executor reports failures of the
    machinery (a crashed worker, a timed-out task, a lost cluster) through ``on_crash(task, message)``,
    whose return value stands for the task's result.
    """

    name: str

    def run(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any], on_crash: Callable[[Any, str], Any]
    ) -> Iterator[tuple[Any, Any]]: ...

    def describe(self) -> dict[str, Any]: ...


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def _check_timeout(case_timeout: float | None) -> float:
    if case_timeout is None:
        return DEFAULT_CASE_TIMEOUT_S
    if isinstance(case_timeout, bool) or not isinstance(case_timeout, (int, float)) or not case_timeout > 0:
        raise ExecutorError(f"case timeout = {case_timeout!r}; give a number of seconds > 0 (inf for none)")
    return float(case_timeout)


def _wait_for(deadline: float) -> float | None:
    """Seconds to wait now for a ``deadline`` on time.monotonic() (None: forever), at most MAX_WAIT_S."""
    if math.isinf(deadline):
        return None
    return min(MAX_WAIT_S, max(0.0, deadline - time.monotonic()))


def task_timeout(case_timeout: float, task: Any) -> float:
    """The timeout of ``task`` in s: ``case_timeout`` for each of the cases it holds (a task with a ``size``
    attribute, such as the runner's batches, holds that many; any other task one)."""
    size = getattr(task, "size", 1)
    return case_timeout * (size if isinstance(size, int) and size >= 1 else 1)


def no_workers_grace() -> float:
    """DASK_NO_WORKERS_GRACE_S, or the number of seconds in the environment variable DASK_NO_WORKERS_GRACE_ENV."""
    text = os.environ.get(DASK_NO_WORKERS_GRACE_ENV, "").strip()
    if not text:
        return DASK_NO_WORKERS_GRACE_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0:
        raise ExecutorError(f"{DASK_NO_WORKERS_GRACE_ENV} = {text!r}; give a number of seconds > 0")
    return value


def timeout_message(seconds: float) -> str:
    return f"timed out after {seconds:g} s (case timeout)"


def _crash_message(exitcode: int | None) -> str:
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


def _call(fn: Callable[[Any], Any], task: Any) -> tuple[str, Any]:
    try:
        return _OK, fn(task)
    except Exception as exc:  # fn should not raise; if it does, the task is a failure, not the run's end
        return _FAILED, f"{type(exc).__name__}: {exc}"


# ---- serial


class SerialExecutor:
    """In this process, one task after another. The case timeout is an alarm (SIGALRM) that raises
    CaseTimedOut inside the task: only on the main thread (elsewhere there is no timeout), and only when
    the task is running Python code."""

    name = "serial"

    def __init__(self, case_timeout: float | None = None):
        self.case_timeout = _check_timeout(case_timeout)

    def _alarm_available(self) -> bool:
        return (
            math.isfinite(self.case_timeout)
            and hasattr(signal, "setitimer")
            and threading.current_thread() is threading.main_thread()
        )

    def run(self, fn, tasks, on_crash):
        if not self._alarm_available():
            for task in tasks:
                yield task, fn(task)
            return
        deadline = [math.inf]

        def on_alarm(signum, frame):
            remaining = deadline[0] - time.monotonic()
            if remaining > 1e-3:  # a timeout longer than one alarm: set the next piece (never a 0 s one: that disarms)
                signal.setitimer(signal.ITIMER_REAL, min(MAX_WAIT_S, remaining))
                return
            raise CaseTimedOut()

        previous = signal.signal(signal.SIGALRM, on_alarm)
        try:
            for task in tasks:
                try:
                    seconds = task_timeout(self.case_timeout, task)
                    deadline[0] = time.monotonic() + seconds
                    signal.setitimer(signal.ITIMER_REAL, min(MAX_WAIT_S, seconds))
                    try:
                        result = fn(task)
                    finally:
                        signal.setitimer(signal.ITIMER_REAL, 0)
                except CaseTimedOut:
                    result = on_crash(task, timeout_message(task_timeout(self.case_timeout, task)))
                yield task, result
        finally:
            signal.signal(signal.SIGALRM, previous if previous is not None else signal.SIG_DFL)

    def describe(self) -> dict[str, Any]:
        return {
            "executor": "serial",
            "workers": 1,
            "case_timeout_s": self.case_timeout,
            "case_timeout_enforced": self._alarm_available(),
        }


# ---- process


def _worker_loop(conn, fn, parent_pid: int, inherited: list) -> None:
    """A worker process: run ``fn`` on each task received, send back ``(status, value)``."""
    die_with_parent(parent_pid)
    _ignore_interrupts()
    for other in inherited:  # copies of the parent's pipe ends, made by fork
        other.close()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            break
        if task is None:
            break
        reply = _call(fn, task)
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable result
            conn.send((_FAILED, f"the result cannot be sent back: {type(exc).__name__}: {exc}"))
    os._exit(0)  # no atexit handlers or stdio flushes inherited from the parent


class _Worker:
    """One worker process and the parent's end of its pipe; ``task`` and ``deadline`` while busy."""

    def __init__(self, context, fn, others: list["_Worker"]):
        parent_end, child_end = context.Pipe()
        # with fork the child gets copies of the parent's pipe ends (its own and its siblings'): it closes them
        inherited = [parent_end, *(w.conn for w in others)] if context.get_start_method() == "fork" else []
        self.process = context.Process(
            target=_worker_loop, args=(child_end, fn, os.getpid(), inherited), name="simxval-worker"
        )
        self.process.start()
        child_end.close()
        self.conn = parent_end
        self.task: Any = None
        self.deadline = math.inf

    def stop(self) -> None:
        if self.process.exitcode is None:
            self.process.kill()
        self.process.join()
        self.conn.close()


class ProcessExecutor:
    """Local worker processes (``fork`` where available, so plants and controllers registered at run
    time in this process exist in the workers too), each running one task at a time, so the executor
    always knows which worker runs which task: a worker that dies takes only its own task with it
    (reported through ``on_crash``) and is replaced; a task past its deadline has its worker killed."""

    name = "process"

    def __init__(self, workers: int | None = None, case_timeout: float | None = None):
        self.workers = workers or default_workers()
        if self.workers < 1:
            raise ExecutorError(f"workers = {self.workers}; it must be >= 1")
        self.case_timeout = _check_timeout(case_timeout)
        methods = multiprocessing.get_all_start_methods()
        self._context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")

    def run(self, fn, tasks, on_crash):
        from multiprocessing.connection import wait

        queue = deque(tasks)
        idle: list[_Worker] = []
        busy: list[_Worker] = []
        try:
            while queue or busy:
                while queue and len(busy) < self.workers:
                    worker = idle.pop() if idle else _Worker(self._context, fn, idle + busy)
                    try:
                        worker.conn.send(queue[0])
                    except (BrokenPipeError, ConnectionResetError):  # it died while idle: take another
                        worker.stop()
                        continue
                    worker.task = queue.popleft()
                    worker.deadline = time.monotonic() + task_timeout(self.case_timeout, worker.task)
                    busy.append(worker)
                wait(
                    [w.conn for w in busy] + [w.process.sentinel for w in busy],
                    _wait_for(min(w.deadline for w in busy)),
                )
                for worker in list(busy):
                    task, result = worker.task, None
                    if worker.conn.poll():
                        try:
                            status, value = worker.conn.recv()
                        except (EOFError, OSError):  # it died: its exit code tells how
                            worker.process.join(timeout=5)
                            status, value = _FAILED, _crash_message(worker.process.exitcode)
                            worker.stop()
                        else:
                            idle.append(worker)
                        result = value if status == _OK else on_crash(task, value)
                    elif worker.process.exitcode is not None:
                        worker.stop()
                        result = on_crash(task, _crash_message(worker.process.exitcode))
                    elif time.monotonic() >= worker.deadline:
                        worker.stop()
                        result = on_crash(task, timeout_message(task_timeout(self.case_timeout, task)))
                    else:
                        continue
                    busy.remove(worker)
                    worker.task = None
                    yield task, result
        finally:
            for worker in idle + busy:
                worker.stop()

    def describe(self) -> dict[str, Any]:
        return {
            "executor": "process",
            "workers": self.workers,
            "start_method": self._context.get_start_method(),
            "case_timeout_s": self.case_timeout,
        }


# ---- dask


def dask_setup(worker) -> None:  # pragma: no cover - runs inside Dask worker processes
    """Dask preload hook (``dask worker --preload harness.run.executors``; the local cluster uses it): Ctrl-C
    is the main process's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def dask_teardown(worker) -> None:  # pragma: no cover - runs inside Dask worker processes
    """Dask preload hook: a worker that closes (restarted, retired) takes the cases it runs with it at once,
    so none of them finishes after the scheduler has given it up."""
    for pid in list(_children):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


#: pids of the forked children running cases in this (Dask worker) process
_children: set[int] = set()
_warm = threading.Lock()
_warmed = False


def _warm_up() -> None:
    """Import what every case needs into this Dask worker process once, before its first case's child is
    forked, so that each child inherits it instead of importing it again (python-control alone takes ~2 s).
    Not at worker start: that would block the worker's event loop and make restarts slow."""
    global _warmed
    with _warm:
        if _warmed:
            return
        _warmed = True
        try:
            import harness.sim.loop  # noqa: F401
            import harness.verdict.metrics  # noqa: F401
            from harness.engines import engine_names
            from harness.run.runner import preload

            preload(engine_names())
        except Exception:  # an engine that cannot load fails its own cases, with its own message
            pass


def _run_in_child(fn: Callable[[Any], Any], task: Any, timeout: float) -> tuple[str, Any]:
    """Run ``fn(task)`` in a forked child of this (Dask worker) process and return ``(status, value)``:
    the child is killed past ``timeout`` seconds, and a child that dies costs its task, not the worker.
    Where fork is missing the task runs here, without either guard."""
    if not hasattr(os, "fork"):  # pragma: no cover
        return _call(fn, task)
    import warnings
    from multiprocessing.connection import Connection, wait

    _warm_up()
    parent_pid = os.getpid()
    read_fd, write_fd = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Python >= 3.12 warns of fork with threads
        pid = os.fork()
    if pid == 0:  # the child: run, send, leave without running anything of the parent's
        try:
            os.close(read_fd)
            die_with_parent(parent_pid)
            _ignore_interrupts()
            reply = _call(fn, task)
            with Connection(write_fd, readable=False) as conn:
                try:
                    conn.send(reply)
                except Exception as exc:  # an unpicklable result
                    conn.send((_FAILED, f"the result cannot be sent back: {type(exc).__name__}: {exc}"))
        finally:
            os._exit(0)
    _children.add(pid)
    os.close(write_fd)
    # A pidfd becomes readable when the child exits, even while a sibling forked by another thread
    # holds a copy of the pipe's write end (which would keep an EOF from ever arriving).
    pidfd = os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None
    deadline = time.monotonic() + timeout
    reply, wait_status = None, None
    with Connection(read_fd, writable=False) as conn:
        try:
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    reply = (_FAILED, timeout_message(timeout))
                    break
                watch = [conn] if pidfd is None else [conn, pidfd]
                wait(watch, None if math.isinf(remaining) and pidfd is not None else min(remaining, 1.0))
                if conn.poll(0):  # a reply (or EOF: the child died)
                    try:
                        reply = conn.recv()
                    except EOFError:
                        pass
                    break
                reaped, status = os.waitpid(pid, os.WNOHANG)
                if reaped:
                    wait_status = status
                    break
        finally:
            if wait_status is None:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:  # pragma: no cover
                    pass
                wait_status = os.waitpid(pid, 0)[1]
            _children.discard(pid)
            if pidfd is not None:
                os.close(pidfd)
    if reply is None:
        how = _crash_message(os.waitstatus_to_exitcode(wait_status))
        reply = (_FAILED, how.replace("worker process", "the process running the case", 1))
    return reply


async def _close_nannies(nannies: list, timeout: float) -> None:
    import asyncio

    await asyncio.gather(*(nanny.close(timeout=timeout) for nanny in nannies), return_exceptions=True)


class DaskExecutor:
    """A Dask distributed cluster: ``address`` of a running scheduler, or a local cluster of ``workers``
    single-threaded worker processes started (and closed) here. At most one task per worker thread is
    handed to the cluster at a time, so a worker that dies takes only its running task with it: on the
    local cluster that task is an error case at once; a scheduler given by address retries it on another
    worker as often as its own ``distributed.scheduler.allowed-failures`` says. Workers of a cluster given
    by address should preload this module (``dask worker --preload harness.run.executors``) so that they
    import the engines once rather than once per case."""

    name = "dask"

    def __init__(self, workers: int | None = None, address: str | None = None, case_timeout: float | None = None):
        self.workers = workers or default_workers()
        if self.workers < 1:
            raise ExecutorError(f"workers = {self.workers}; it must be >= 1")
        self.address = address
        self.case_timeout = _check_timeout(case_timeout)

    def _connect(self, distributed):
        import dask

        if self.address:
            try:
                return distributed.Client(self.address, timeout=DASK_CONNECT_TIMEOUT_S), None
            except (OSError, ValueError, TypeError) as exc:
                reason = " ".join(str(exc).split()) or type(exc).__name__
                raise ExecutorError(
                    f"cannot reach a Dask scheduler at --address {self.address!r} within {DASK_CONNECT_TIMEOUT_S:g} s "
                    f"({reason}); give the tcp://host:port of a running `dask scheduler`, or leave --address out "
                    f"for a local cluster"
                ) from None
        import logging

        # The local scheduler retries nothing: a case whose worker dies is an error case, as with the
        # process executor (crashes inside a case are caught by its forked child before that).
        with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
            cluster = distributed.LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # no dashboard, and the scheduler's HTTP endpoints on a free port, not on 8787 (which another
                # cluster may hold: distributed then warns on stderr)
                scheduler_kwargs={"dashboard_address": ":0"},
                silence_logs=logging.CRITICAL,
                preload=["harness.run.executors"],
            )
        return distributed.Client(cluster), cluster

    def run(self, fn, tasks, on_crash):
        queue = deque(tasks)
        if not queue:
            return
        import asyncio
        import concurrent.futures
        import logging

        try:
            import distributed
            from distributed.utils import silence_logging_cmgr
        except ImportError as exc:  # pragma: no cover - a dependency
            raise ExecutorError(
                f"the dask executor needs `distributed` ({exc}); pip install 'dask[distributed]'"
            ) from None

        cancelled = (asyncio.CancelledError, concurrent.futures.CancelledError)
        # distributed logs each lost connection or worker with a traceback; here each is reported once,
        # through on_crash, instead
        import dask

        # A SpecCluster drops a worker for good when it is not back 15 s after it was lost
        # (distributed.deploy.lost-worker-timeout); a restart on a loaded machine may take that long, and
        # a cluster without workers is this executor's to notice (DASK_NO_WORKERS_GRACE_S).
        with silence_logging_cmgr(logging.CRITICAL), dask.config.set({"distributed.deploy.lost-worker-timeout": "1h"}):
            yield from self._run(distributed, cancelled, fn, queue, on_crash)

    def _run(self, distributed, cancelled, fn, queue, on_crash):
        grace = no_workers_grace()
        client, cluster = self._connect(distributed)
        in_flight: dict[Any, Any] = {}  # future -> task
        no_workers_since: float | None = None
        ended = lost = False
        try:
            while queue or in_flight:
                if client.status != "running":
                    lost = True
                    yield from self._give_up(in_flight, queue, on_crash, "lost the connection to the Dask scheduler")
                    break
                threads = self._threads(client)
                if threads == 0:
                    no_workers_since = no_workers_since or time.monotonic()
                    if time.monotonic() - no_workers_since > grace:
                        lost = True
                        why = f"the Dask cluster had no workers for {grace:g} s"
                        yield from self._give_up(in_flight, queue, on_crash, why)
                        break
                else:
                    no_workers_since = None
                while queue and len(in_flight) < max(1, threads or 0):
                    task = queue.popleft()
                    in_flight[
                        client.submit(_run_in_child, fn, task, task_timeout(self.case_timeout, task), pure=False)
                    ] = task
                try:
                    done, _ = distributed.wait(list(in_flight), timeout=DASK_POLL_S, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    continue
                except cancelled:  # a lost scheduler cancels every future (FuturesCancelledError)
                    done = [future for future in in_flight if future.done()]
                for future in done:
                    task = in_flight.pop(future)
                    result = self._outcome(future, task, on_crash)
                    future.release()  # the cluster forgets it: a worker lost later is not asked to recompute it
                    yield task, result
                del done
            ended = True
        finally:  # interrupted or the cluster lost: close without distributed's chatter
            self._close(client, cluster, quietly=lost or not ended)

    @staticmethod
    def _threads(client) -> int | None:
        """Worker threads in the cluster now (None when the scheduler does not answer in time)."""
        try:
            return sum(client.nthreads(callback_timeout=DASK_CONNECT_TIMEOUT_S).values())
        except Exception:
            return None

    @staticmethod
    def _outcome(future, task, on_crash):
        try:
            status, value = future.result()
        except BaseException as exc:
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            name = type(exc).__name__
            if name == "KilledWorker":
                message = "the Dask worker running the case died (KilledWorker)"
            elif "Cancelled" in name:
                message = f"lost the connection to the Dask scheduler ({name})"
            else:
                message = f"the Dask task failed ({name}: {' '.join(str(exc).split())})"
            return on_crash(task, message)
        return value if status == _OK else on_crash(task, value)

    @staticmethod
    def _give_up(in_flight, queue, on_crash, why):
        for future, task in list(in_flight.items()):
            future.release()
            yield task, on_crash(task, why)
        in_flight.clear()
        while queue:
            task = queue.popleft()
            yield task, on_crash(task, why)

    @staticmethod
    def _close(client, cluster, quietly: bool) -> None:
        """Close the client and the local cluster; after an interruption or a lost cluster without
        distributed's shutdown chatter (its loggers and warnings are silenced for good: the run is over)."""
        if quietly:
            import logging
            import warnings

            warnings.filterwarnings("ignore", module="distributed")
            for name in ("distributed", "tornado", "asyncio"):
                logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        # the cases are stored by now: a shutdown that is slow or fails is not the run's failure, but it must
        # not leave the cluster's processes behind
        try:
            client.close(timeout=DASK_CLOSE_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - any failure to close a client of a finished run
            pass
        if cluster is None:
            return
        try:
            if quietly:  # stop the workers at once: a busy worker would otherwise get 4 s to finish its case
                cluster.sync(_close_nannies, list(cluster.workers.values()), DASK_STOP_TIMEOUT_S)
            cluster.close(timeout=DASK_CONNECT_TIMEOUT_S if quietly else DASK_CLOSE_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - too slow (a loaded machine) or broken: stop the workers at once
            try:
                cluster.sync(_close_nannies, list(cluster.workers.values()), DASK_STOP_TIMEOUT_S)
                cluster.close(timeout=DASK_CONNECT_TIMEOUT_S)
            except Exception:  # noqa: BLE001
                pass

    def describe(self) -> dict[str, Any]:
        return {
            "executor": "dask",
            "workers": self.workers,
            "address": self.address,
            "case_timeout_s": self.case_timeout,
        }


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
