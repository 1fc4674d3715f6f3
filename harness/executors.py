"""Executors: where cases run. One seam, three implementations with the same results.

``serial`` runs in this process; ``process`` (the default) in local worker processes, one per core;
``dask`` on a Dask distributed cluster (a local one unless an address is given). Each case is a pure
function of its spec and seed, so every executor gives bit-identical trajectories.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterator, Protocol, Sequence

EXECUTOR_NAMES = ("serial", "process", "dask")


class ExecutorError(ValueError):
    """An executor that cannot be used as asked."""


class Executor(Protocol):
    """Runs ``fn`` on every task and yields ``(task, result)`` as cases finish (in any order).

    ``fn`` must catch its own exceptions and return a result; an executor only reports failures of
    the machinery itself (a crashed worker) through ``on_crash(task, message)``.
    """

    name: str

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any], on_crash: Callable[[Any, str], Any]) -> Iterator[tuple[Any, Any]]: ...

    def describe(self) -> dict[str, Any]: ...


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class SerialExecutor:
    name = "serial"

    def run(self, fn, tasks, on_crash):
        for task in tasks:
            yield task, fn(task)

    def describe(self) -> dict[str, Any]:
        return {"executor": "serial", "workers": 1}


class ProcessExecutor:
    """Local worker processes (``fork`` where available, so plants and controllers registered at run
    time in this process exist in the workers too). A crashed worker (segfault in an engine) breaks the
    pool: the cases in flight are recorded through ``on_crash`` and the pool is rebuilt for the rest."""

    name = "process"

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()
        if self.workers < 1:
            raise ExecutorError(f"workers = {self.workers}; it must be >= 1")
        methods = multiprocessing.get_all_start_methods()
        self._context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")

    def run(self, fn, tasks, on_crash):
        tasks = list(tasks)
        pending = list(range(len(tasks)))
        while pending:
            suspects: list[int] = []
            with ProcessPoolExecutor(max_workers=self.workers, mp_context=self._context) as pool:
                queue = list(pending)
                futures: dict[Any, int] = {}
                broken = False
                while queue or futures:
                    while queue and not broken and len(futures) < 2 * self.workers:
                        index = queue.pop(0)
                        futures[pool.submit(fn, tasks[index])] = index
                    if not futures:
                        break
                    done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
                    for future in done:
                        index = futures.pop(future)
                        try:
                            result = future.result()
                        except BrokenProcessPool:
                            broken = True
                            suspects.append(index)
                            continue
                        pending.remove(index)
                        yield tasks[index], result
                    if broken and not futures:
                        break
            # Every case in flight when the pool broke is a suspect: rerun each alone to find the culprit.
            for index in suspects:
                with ProcessPoolExecutor(max_workers=1, mp_context=self._context) as solo:
                    try:
                        result = solo.submit(fn, tasks[index]).result()
                    except BrokenProcessPool:
                        result = on_crash(tasks[index], "worker process crashed (engine segfault or out of memory)")
                pending.remove(index)
                yield tasks[index], result

    def describe(self) -> dict[str, Any]:
        return {"executor": "process", "workers": self.workers, "start_method": self._context.get_start_method()}


class DaskExecutor:
    """A Dask distributed cluster: ``address`` of a running scheduler, or a local cluster of
    ``workers`` single-threaded worker processes started (and closed) here."""

    name = "dask"

    def __init__(self, workers: int | None = None, address: str | None = None):
        self.workers = workers or default_workers()
        self.address = address

    def run(self, fn, tasks, on_crash):
        try:
            from distributed import Client, LocalCluster, as_completed
        except ImportError as exc:  # pragma: no cover - a dependency
            raise ExecutorError(f"the dask executor needs `distributed` ({exc}); pip install 'dask[distributed]'") from None
        cluster = None
        if self.address:
            client = Client(self.address)
        else:
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            futures = client.map(fn, list(tasks), pure=False)
            task_of = {f.key: t for f, t in zip(futures, tasks)}
            for future in as_completed(futures):
                task = task_of[future.key]
                try:
                    yield task, future.result()
                except Exception as exc:  # a worker died or the task could not be unpickled
                    yield task, on_crash(task, f"dask worker failed: {type(exc).__name__}: {exc}")
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def describe(self) -> dict[str, Any]:
        return {"executor": "dask", "workers": self.workers, "address": self.address}


def make_executor(name: str = "process", workers: int | None = None, address: str | None = None) -> Executor:
    """An executor by name (``serial``, ``process``, ``dask``)."""
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "dask":
        return DaskExecutor(workers, address)
    raise ExecutorError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTOR_NAMES)}")

