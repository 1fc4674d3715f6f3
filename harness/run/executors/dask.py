"""The dask executor: tasks on a Dask distributed cluster (a local one unless an address is given), each in a
forked child of its Dask worker, killed past its deadline. This module is also the workers' preload
(``dask worker --preload harness.run.executors``, which re-exports its hooks).
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections import deque
from multiprocessing.connection import Connection, wait
from typing import Any, Callable

from harness.run.executors.base import (
    FAILED,
    OK,
    Executor,
    ExecutorError,
    become_worker,
    call,
    crash_message,
    send_reply,
    timeout_message,
)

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
            from harness.run.preflight import preload

            preload(engine_names())
        except Exception:  # an engine that cannot load fails its own cases, with its own message
            pass


def _run_in_child(fn: Callable[[Any], Any], task: Any, timeout: float) -> tuple[str, Any]:
    """Run ``fn(task)`` in a forked child of this (Dask worker) process and return ``(status, value)``:
    the child is killed past ``timeout`` seconds, and a child that dies costs its task, not the worker.
    Where fork is missing the task runs here, without either guard."""
    if not hasattr(os, "fork"):  # pragma: no cover
        return call(fn, task)
    import warnings

    _warm_up()
    parent_pid = os.getpid()
    read_fd, write_fd = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Python >= 3.12 warns of fork with threads
        pid = os.fork()
    if pid == 0:  # the child: run, send, leave without running anything of the parent's
        _child(fn, task, parent_pid, read_fd, write_fd)
    _children.add(pid)
    os.close(write_fd)
    reply, wait_status = _await_child(pid, read_fd, timeout)
    if reply is None:
        how = crash_message(os.waitstatus_to_exitcode(wait_status))
        reply = (FAILED, how.replace("worker process", "the process running the case", 1))
    return reply


def _child(fn: Callable[[Any], Any], task: Any, parent_pid: int, read_fd: int, write_fd: int) -> None:
    """The forked child of ``_run_in_child``: run the task, send its reply, leave (never returns)."""
    try:
        os.close(read_fd)
        become_worker(parent_pid)
        reply = call(fn, task)
        with Connection(write_fd, readable=False) as conn:
            send_reply(conn, reply)
    finally:
        os._exit(0)


def _await_child(pid: int, read_fd: int, timeout: float) -> tuple[tuple[str, Any] | None, int]:
    """Wait for the child ``pid`` to reply on ``read_fd`` or die, at most ``timeout`` s (then it is killed); the
    child is reaped either way. Returns its reply (None if it died without one) and its wait status."""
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
                    reply = (FAILED, timeout_message(timeout))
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
    return reply, wait_status


async def _close_nannies(nannies: list, timeout: float) -> None:
    import asyncio

    await asyncio.gather(*(nanny.close(timeout=timeout) for nanny in nannies), return_exceptions=True)


class DaskExecutor(Executor):
    """A Dask distributed cluster: ``address`` of a running scheduler, or a local cluster of ``workers``
    single-threaded worker processes started (and closed) here. At most one task per worker thread is
    handed to the cluster at a time, so a worker that dies takes only its running task with it: on the
    local cluster that task is an error case at once; a scheduler given by address retries it on another
    worker as often as its own ``distributed.scheduler.allowed-failures`` says. Workers of a cluster given
    by address should preload this module (``dask worker --preload harness.run.executors``) so that they
    import the engines once rather than once per case."""

    name = "dask"

    def __init__(self, workers: int | None = None, address: str | None = None, case_timeout: float | None = None):
        super().__init__(workers, case_timeout)
        self.address = address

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
                    in_flight[client.submit(_run_in_child, fn, task, self.timeout_of(task), pure=False)] = task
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
        return value if status == OK else on_crash(task, value)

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

    def _placement(self) -> dict[str, Any]:
        return {"address": self.address}
