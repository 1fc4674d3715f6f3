"""Free swing with zero torque: the engines agree with each other and with Pinocchio + semi-implicit Euler
(the rule all three integrate with), and every run is bit-for-bit repeatable."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import harness
import plants
from harness.engines import EngineSettings

pytestmark = pytest.mark.engines

DT = 1e-3  # s
#: plant -> (q0 rad, q'0 rad/s or None for plant.q0/qd0, duration s, tolerance name in tolerances.py)
CASES = {
    "pendulum3": ((0.5, -0.3, 0.8), (0.2, -0.5, 1.0), 2.0, "FREE_SWING_PENDULUM3"),
    # q0 is arm4's default pose; the continuous shoulder_yaw and the damped shoulder_pitch both move
    "arm4": (None, (0.3, -0.2, 0.5, -0.4), 0.5, "FREE_SWING_ARM4"),
}


def _initial(plant, q0, qd0):
    return np.array(plant.q0 if q0 is None else q0, dtype=float), np.array(qd0, dtype=float)


def swing(engine, q0, qd0, duration: float) -> np.ndarray:
    """Positions (steps + 1, n) in rad of a zero-torque run from (q0, qd0)."""
    steps = int(round(duration / engine.settings.dt))
    engine.set_state(q0, qd0)
    out = np.empty((steps + 1, engine.n))
    out[0] = engine.get_state()[0]
    tau = np.zeros(engine.n)
    for k in range(steps):
        engine.step(tau)
        out[k + 1] = engine.get_state()[0]
    return out


def reference_swing(plant, q0, qd0, duration: float) -> np.ndarray:
    ref = plant.reference()
    steps = int(round(duration / DT))
    q, qd, tau = q0.copy(), qd0.copy(), np.zeros(plant.n)
    out = np.empty((steps + 1, plant.n))
    out[0] = q
    for k in range(steps):
        q, qd = ref.step_euler(q, qd, tau, DT)
        out[k + 1] = q
    return out


@pytest.fixture(scope="module")
def trajectories():
    """plant -> {"reference": (steps + 1, n), engine name: (steps + 1, n)} (computed once per module)."""
    out = {}
    for name, (q0, qd0, duration, _) in CASES.items():
        plant = plants.get(name)
        q0, qd0 = _initial(plant, q0, qd0)
        runs = {"reference": reference_swing(plant, q0, qd0, duration)}
        for engine_name in harness.engine_names():
            with harness.make_engine(engine_name, plant, EngineSettings(dt=DT)) as engine:
                runs[engine_name] = swing(engine, q0, qd0, duration)
        out[name] = runs
    return out


@pytest.mark.parametrize("plant_name", list(CASES))
def test_engine_matches_reference(trajectories, engine_name, plant_name, tol):
    runs = trajectories[plant_name]
    deviation = np.max(np.abs(runs[engine_name] - runs["reference"]))
    assert deviation <= getattr(tol, CASES[plant_name][3]), f"{engine_name} vs Pinocchio: {deviation:.3g} rad"


@pytest.mark.parametrize("plant_name", list(CASES))
@pytest.mark.parametrize("pair", list(itertools.combinations(harness.engine_names(), 2)), ids="-".join)
def test_engines_agree_pairwise(trajectories, pair, plant_name, tol):
    runs = trajectories[plant_name]
    a, b = pair
    deviation = np.max(np.abs(runs[a] - runs[b]))
    assert deviation <= getattr(tol, CASES[plant_name][3]), f"{a} vs {b}: {deviation:.3g} rad"


def test_swing_actually_moves(trajectories):
    # guards the tests above against a run that never left q0 (every engine "agreeing" trivially)
    for runs in trajectories.values():
        assert np.ptp(runs["reference"], axis=0).min() > 0.1


@pytest.mark.parametrize("plant_name", list(CASES))
def test_deterministic(engine_name, plant_name):
    plant = plants.get(plant_name)
    q0, qd0, _, _ = CASES[plant_name]
    q0, qd0 = _initial(plant, q0, qd0)
    duration = 0.3  # s: long enough for every engine's warm-started / cached quantities to matter
    settings = EngineSettings(dt=DT)
    with harness.make_engine(engine_name, plant, settings) as engine:
        first = swing(engine, q0, qd0, duration)
        reused = swing(engine, q0, qd0, duration)  # same instance, state reset with set_state
    with harness.make_engine(engine_name, plant, settings) as fresh_engine:
        fresh = swing(fresh_engine, q0, qd0, duration)
    assert np.array_equal(first, reused), "re-running on the same engine instance changed the trajectory"
    assert np.array_equal(first, fresh), "a freshly built engine gave a different trajectory"
