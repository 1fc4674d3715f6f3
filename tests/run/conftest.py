"""Fixtures of the experiment-runner suite: tiny experiment files, the CLI as a function, controllers
registered for one test that raise or kill their worker on cue, and the gate (gate_plugin.py): a controller
that stops a sweep at a known point, registered in this process and, through an entry point, in CLI
subprocesses and Dask workers.

Every experiment here is a TOML string on pendulum1/pendulum2 of at most a few simulated seconds, so a
case costs 5-300 ms; the engines come from the registry (``harness.engine_names(builtin_only=True)``:
test files elsewhere may register fake engines, which must not join a cross-engine sweep).
"""

from __future__ import annotations

import faulthandler
import json
import os
import signal
import textwrap
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest
from stopping import Gate

import controllers
import harness
from controllers.pd import PD

#: The simulators under test, as a TOML array.
ENGINES_TOML = json.dumps(harness.engine_names(builtin_only=True))


@pytest.fixture(scope="session")
def engines_toml() -> str:
    """``["dart", "mujoco", "pybullet"]`` (the built-in simulators) as a TOML array."""
    return ENGINES_TOML


@pytest.fixture
def write_experiment(tmp_path) -> Callable[[str, str], Path]:
    """``write_experiment(text, name="exp.toml") -> path`` of the file written into tmp_path."""

    def write(text: str, name: str = "exp.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


class FaultyPD(PD):
    """PD that misbehaves from t >= 0.05 s when ``fail`` is non-zero: ``mode`` "raise" raises
    RuntimeError, "exit" ends the worker with os._exit(1), "segv" sends itself SIGSEGV."""

    name = "test_faulty"

    def __init__(self, kp, kd, fail: float = 0.0, mode: str = "raise", estimator: Any = "ideal") -> None:
        super().__init__(kp, kd, estimator=estimator)
        if mode not in ("raise", "exit", "segv"):
            raise ValueError(f"mode = {mode!r}")
        self.fail, self.mode = float(fail), mode

    def compute(self, measurement):
        if self.fail and measurement.t >= 0.05:
            if self.mode == "raise":
                raise RuntimeError(f"test_faulty raises for fail={self.fail:g}")
            if self.mode == "exit":
                os._exit(1)
            faulthandler.disable()  # pytest's handler, inherited by the fork, would dump every stack
            os.kill(os.getpid(), signal.SIGSEGV)
        return super().compute(measurement)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "name": self.name, "fail": self.fail, "mode": self.mode}


@pytest.fixture
def faulty_controller() -> str:
    """Registers FaultyPD as "test_faulty" for one test (forked workers inherit it); yields the name."""
    controllers.register_controller(FaultyPD.name, FaultyPD, overwrite=True)
    yield FaultyPD.name
    controllers.unregister_controller(FaultyPD.name)


# ---- the gate: a sweep that stops at a known point (stopping.py)


@pytest.fixture(scope="session")
def gate_plugin_dir(tmp_path_factory) -> Path:
    """A folder holding only the metadata of a plugin distribution that declares the entry point
    ``simxval.controllers: test_gate = gate_plugin:GatedPD`` (the class stays in gate_plugin.py)."""
    folder = tmp_path_factory.mktemp("gate_plugin")
    info = folder / "simxval_test_gate-0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: simxval-test-gate\nVersion: 0\n")
    (info / "entry_points.txt").write_text(
        textwrap.dedent("""
        [simxval.controllers]
        test_gate = gate_plugin:GatedPD
    """)
    )
    return folder


@pytest.fixture(scope="session")
def make_gate(gate_plugin_dir) -> Callable[[Path], Gate]:
    """``make_gate(folder) -> Gate`` (for module-scoped fixtures; tests use ``gate``)."""
    return lambda folder: Gate(Path(folder), gate_plugin_dir)


@pytest.fixture
def gate(tmp_path, make_gate) -> Iterator[Gate]:
    """A gate active in this process for one test; released at teardown (never leave a case waiting)."""
    with make_gate(tmp_path / "gate").active() as active:
        yield active
        active.release()
