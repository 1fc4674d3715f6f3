"""Helpers of the tests that stop runs from outside or time cases out: the gate (a sweep that stops at a
known point, see gate_plugin.py), checks that processes are gone, and the console script.

Every wait here is for an event (a marker file appearing, a process ending), polled, with a deadline that
only guards against a hang and is never reached when things work.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest
from gate_plugin import GATE_ENV, GatedPD

import controllers

#: This folder, where gate_plugin.py lives (importable in subprocesses through PYTHONPATH).
RUNNER_TESTS = Path(__file__).resolve().parent
#: Failure guard (s) for waiting on an event; never reached when things work.
EVENT_DEADLINE = 180.0


def alive(pids: list[int]) -> list[int]:
    """The pids of ``pids`` that still run (a zombie, exited but not yet reaped, counts as gone)."""
    import psutil

    out = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
        except psutil.NoSuchProcess:
            pass
    return out


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children, grandchildren, ...)."""
    import psutil

    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def wait_until_gone(pids: list[int], what: str, deadline: float = 30.0) -> None:
    """Wait (polling, with a failure deadline) until none of ``pids`` runs."""
    end = time.monotonic() + deadline
    while alive(pids):
        if time.monotonic() > end:
            raise AssertionError(f"{what} still running {deadline:g} s later: {alive(pids)}")
        time.sleep(0.05)


class Gate:
    """One gate folder: ``$SIMXVAL_TEST_GATE`` for the cases of one run (see gate_plugin.py)."""

    def __init__(self, folder: Path, plugin_dir: Path):
        self.folder = folder
        self.plugin_dir = plugin_dir
        folder.mkdir(parents=True, exist_ok=True)

    def env(self) -> dict[str, str]:
        """The environment of a CLI subprocess that knows ``test_gate`` and uses this gate."""
        inherited = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        path = [str(self.plugin_dir), str(RUNNER_TESTS), *inherited]
        return {**os.environ, "PYTHONPATH": os.pathsep.join(path), GATE_ENV: str(self.folder)}

    def blocked(self) -> dict[int, Path]:
        """pid -> marker of every gated case that has stopped at the gate so far."""
        return {int(p.read_text()): p for p in self.folder.glob("blocked.*")}

    def wait_blocked(self, count: int = 1, proc: subprocess.Popen | None = None) -> list[int]:
        """Wait until ``count`` gated cases have stopped (an event: their marker files appear); returns the
        pids of the processes running them. Fails if ``proc`` (the run) ends first."""
        end = time.monotonic() + EVENT_DEADLINE
        while len(self.blocked()) < count:
            if proc is not None and proc.poll() is not None:
                out, err = proc.communicate()
                raise AssertionError(
                    f"the run ended (code {proc.returncode}) before {count} cases reached the gate:\n{out}\n{err}"
                )
            if time.monotonic() > end:
                raise AssertionError(f"{count} cases did not reach the gate in {EVENT_DEADLINE:g} s: {self.blocked()}")
            time.sleep(0.02)
        return sorted(self.blocked())

    def release(self) -> None:
        """Let every gated case (waiting now or started later) go on."""
        (self.folder / "release").touch()

    @contextlib.contextmanager
    def active(self) -> Iterator["Gate"]:
        """In this process: ``test_gate`` registered, the gate in the environment, the plugin importable by
        spawned processes (Dask workers take sys.path and the environment from here)."""
        with pytest.MonkeyPatch.context() as patch:
            controllers.register_controller(GatedPD.name, GatedPD, overwrite=True)
            patch.syspath_prepend(str(self.plugin_dir))
            for key in ("PYTHONPATH", GATE_ENV):
                patch.setenv(key, self.env()[key])
            try:
                yield self
            finally:
                controllers.unregister_controller(GatedPD.name)


def console_script() -> list[str]:
    """The ``simxval`` console script of this interpreter's environment."""
    script = Path(sys.executable).with_name("simxval")
    return [str(script)] if script.exists() else [sys.executable, "-m", "harness.cli"]
