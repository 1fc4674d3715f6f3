"""Fixtures of the experiment-runner suite: tiny experiment files, the CLI as a function, and controllers
registered for one test that raise or kill their worker on cue.

Every experiment here is a TOML string on pendulum1/pendulum2 of at most a few simulated seconds, so a
case costs 5-300 ms; the engines come from the registry (``harness.engine_names(builtin_only=True)``:
test files elsewhere may register fake engines, which must not join a cross-engine sweep).
"""

from __future__ import annotations

import faulthandler
import json
import os
import signal
from pathlib import Path
from typing import Any, Callable

import pytest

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
