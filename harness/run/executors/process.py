"""The process executor: local worker processes, one task each at a time, killed past their task's deadline."""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections import deque
from typing import Any

from harness.run.executors.base import (
    FAILED,
    OK,
    Executor,
    become_worker,
    call,
    crash_message,
    send_reply,
    timeout_message,
    wait_for,
)


def _worker_loop(conn, fn, parent_pid: int, inherited: list) -> None:
    """A worker process: run ``fn`` on each task received, send back ``(status, value)``."""
    become_worker(parent_pid)
    for other in inherited:  # copies of the parent's pipe ends, made by fork
        other.close()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            break
        if task is None:
            break
        send_reply(conn, call(fn, task))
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
        """Kill the process if it still runs, wait for it, close the pipe."""
        if self.process.exitcode is None:
            self.process.kill()
        self.process.join()
        self.conn.close()


class ProcessExecutor(Executor):
    """Local worker processes (``fork`` where available, so plants and controllers registered at run
    time in this process exist in the workers too), each running one task at a time, so the executor
    always knows which worker runs which task: a worker that dies takes only its own task with it
    (reported through ``on_crash``) and is replaced; a task past its deadline has its worker killed."""

    name = "process"

    def __init__(self, workers: int | None = None, case_timeout: float | None = None):
        super().__init__(workers, case_timeout)
        methods = multiprocessing.get_all_start_methods()
        self._context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")

    def run(self, fn, tasks, on_crash):
        from multiprocessing.connection import wait

        queue = deque(tasks)
        idle: list[_Worker] = []
        busy: list[_Worker] = []
        try:
            while queue or busy:
                self._hand_out(fn, queue, idle, busy)
                wait(
                    [w.conn for w in busy] + [w.process.sentinel for w in busy], wait_for(min(w.deadline for w in busy))
                )
                for worker in list(busy):
                    task = worker.task
                    over, result = self._outcome(worker, idle, on_crash)
                    if not over:
                        continue
                    busy.remove(worker)
                    worker.task = None
                    yield task, result
        finally:
            for worker in idle + busy:
                worker.stop()

    def _hand_out(self, fn, queue: deque, idle: list[_Worker], busy: list[_Worker]) -> None:
        """Give the next tasks of ``queue`` to idle (or new) workers until all ``workers`` are busy or none is left."""
        while queue and len(busy) < self.workers:
            worker = idle.pop() if idle else _Worker(self._context, fn, idle + busy)
            try:
                worker.conn.send(queue[0])
            except (BrokenPipeError, ConnectionResetError):  # it died while idle: take another
                worker.stop()
                continue
            worker.task = queue.popleft()
            worker.deadline = time.monotonic() + self.timeout_of(worker.task)
            busy.append(worker)

    def _outcome(self, worker: _Worker, idle: list[_Worker], on_crash) -> tuple[bool, Any]:
        """Whether ``worker``'s task is over (it replied, its process died, or its deadline passed) and then its
        result; a worker that replied goes back to ``idle``, any other is stopped."""
        task = worker.task
        if worker.conn.poll():
            try:
                status, value = worker.conn.recv()
            except (EOFError, OSError):  # it died: its exit code tells how
                worker.process.join(timeout=5)
                status, value = FAILED, crash_message(worker.process.exitcode)
                worker.stop()
            else:
                idle.append(worker)
            return True, (value if status == OK else on_crash(task, value))
        if worker.process.exitcode is not None:
            worker.stop()
            return True, on_crash(task, crash_message(worker.process.exitcode))
        if time.monotonic() >= worker.deadline:
            worker.stop()
            return True, on_crash(task, timeout_message(self.timeout_of(task)))
        return False, None

    def _placement(self) -> dict[str, Any]:
        return {"start_method": self._context.get_start_method()}
