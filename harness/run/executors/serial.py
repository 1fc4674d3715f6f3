"""The serial executor: every task in this process, one after another, under an alarm."""

from __future__ import annotations

import math
import signal
import threading
import time
from typing import Any

from harness.run.executors.base import MAX_WAIT_S, CaseTimedOut, Executor, timeout_message


class SerialExecutor(Executor):
    """In this process, one task after another. The case timeout is an alarm (SIGALRM) that raises
    CaseTimedOut inside the task: only on the main thread (elsewhere there is no timeout), and only when
    the task is running Python code."""

    name = "serial"

    def __init__(self, case_timeout: float | None = None):
        super().__init__(workers=1, case_timeout=case_timeout)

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
                    seconds = self.timeout_of(task)
                    deadline[0] = time.monotonic() + seconds
                    signal.setitimer(signal.ITIMER_REAL, min(MAX_WAIT_S, seconds))
                    try:
                        result = fn(task)
                    finally:
                        signal.setitimer(signal.ITIMER_REAL, 0)
                except CaseTimedOut:
                    result = on_crash(task, timeout_message(self.timeout_of(task)))
                yield task, result
        finally:
            signal.signal(signal.SIGALRM, previous if previous is not None else signal.SIG_DFL)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "case_timeout_enforced": self._alarm_available()}
