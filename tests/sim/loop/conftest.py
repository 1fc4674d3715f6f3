"""Fixtures of the closed-loop suite: the tolerance table and a session-wide cache of closed-loop runs.

A 5 s run of pendulum3 costs 0.1-0.3 s per engine; many tests read the same run (the agreement tests
read every engine's run of one case, the paper-claim tests read the gamma sweep), so each distinct run is
simulated once per session and handed out read-only.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import harness
import plants


def _load_tolerances():
    # Loaded by path under a unique name: tests/ folders are not packages (see tests/conftest.py).
    path = Path(__file__).parent / "loop_tolerances.py"
    spec = importlib.util.spec_from_file_location("simxval_loop_tolerances", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


LOOP_TOLERANCES = _load_tolerances()


@pytest.fixture(scope="session")
def ltol():
    """The closed-loop tolerance table (tests/sim/loop/loop_tolerances.py)."""
    return LOOP_TOLERANCES


def _key(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=lambda v: np.asarray(v).tolist())


class RunCache:
    """``runs(engine, controller, plant=..., **simulate_kwargs) -> Trajectory``, each distinct run once.

    The key is the plant name, the engine, ``controller.describe()`` and the keyword arguments, so two
    controllers with equal parameters share a run. The returned Trajectory is shared: do not modify it.
    Runs that must show a warning (GammaWarning) should call ``harness.simulate`` directly, since a
    cached run warns only the first time.
    """

    def __init__(self) -> None:
        self._runs: dict[str, Any] = {}

    def __call__(self, engine: str, controller, *, plant: str = "pendulum3", **kwargs: Any):
        key = _key([plant, engine, controller.describe(), kwargs])
        if key not in self._runs:
            trajectory = harness.simulate(plants.get(plant), engine, controller, **kwargs)
            for arr in (
                trajectory.t,
                trajectory.q,
                trajectory.qd,
                trajectory.q_ref,
                trajectory.tau_cmd,
                trajectory.tau,
            ):
                arr.flags.writeable = False
            self._runs[key] = trajectory
        return self._runs[key]


@pytest.fixture(scope="session")
def runs() -> RunCache:
    """The session's cache of closed-loop runs (see :class:`RunCache`)."""
    return RunCache()
