"""Cross-engine agreement of the closed loop: the same controller on the same plant gives the same trajectory
on every engine (and the same as the engine-free Pinocchio loop), to round-off."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import harness
import plants
from controllers import ComputedTorque, ModelFree, gamma_bound
from controllers.testing import reference_loop, step_reference

pytestmark = pytest.mark.engines

ENGINES = harness.engine_names()
PAIRS = list(itertools.combinations(ENGINES, 2))

DT = 1e-3  # s, physics and control
PENDULUM3_STEP = (0.5, 0.0, 0.0)  # rad from q0 = 0
PENDULUM3_DURATION = 5.0  # s
PANDA_STEP_JOINT1 = 0.3  # rad, added to plant.q0
PANDA_DURATION = 3.0  # s


def _pendulum3_controller(case: str):
    gamma = 0.75 * gamma_bound(plants.get("pendulum3"), DT)
    return {
        "computed_torque": lambda: ComputedTorque(kp=100.0, kd=20.0),
        "model_free-ideal": lambda: ModelFree(gamma=gamma, kp=25.0, kd=10.0, estimator="ideal"),
        "model_free-finite_difference": lambda: ModelFree(gamma=gamma, kp=25.0, kd=10.0, estimator="finite_difference"),
    }[case]()


PENDULUM3_CASES = ["computed_torque", "model_free-ideal", "model_free-finite_difference"]


def _panda_target():
    q_ref = np.array(plants.get("panda").q0, dtype=float)
    q_ref[0] += PANDA_STEP_JOINT1
    return q_ref


@pytest.mark.parametrize("pair", PAIRS, ids="-".join)
@pytest.mark.parametrize("case", PENDULUM3_CASES, ids=str)
def test_pendulum3_engines_agree(case, pair, runs, ltol):
    a, b = (
        runs(e, _pendulum3_controller(case), q_ref=PENDULUM3_STEP, duration=PENDULUM3_DURATION, dt=DT) for e in pair
    )
    assert a.ok and b.ok, (a.message, b.message)
    assert a.q.shape == b.q.shape == (5001, 3)
    deviation = np.abs(a.q - b.q).max()
    assert deviation <= ltol.AGREEMENT_PENDULUM3, f"{case} {pair}: {deviation:.3g} rad"
    # the runs did something: the step was tracked
    assert np.abs(a.error[-1]).max() < 1e-3


@pytest.mark.parametrize("engine", ENGINES, ids=str)
@pytest.mark.parametrize("case", PENDULUM3_CASES, ids=str)
def test_pendulum3_matches_the_pinocchio_loop(case, engine, runs, ltol):
    plant = plants.get("pendulum3")
    tr = runs(engine, _pendulum3_controller(case), q_ref=PENDULUM3_STEP, duration=PENDULUM3_DURATION, dt=DT)
    ref = reference_loop(plant, _pendulum3_controller(case), step_reference(PENDULUM3_STEP), PENDULUM3_DURATION, DT)
    assert ref.q.shape == tr.q.shape
    deviation = np.abs(ref.q - tr.q).max()
    assert deviation <= ltol.REFERENCE_PENDULUM3, f"{case} {engine} vs Pinocchio: {deviation:.3g} rad"


@pytest.mark.parametrize("pair", PAIRS, ids="-".join)
def test_panda_computed_torque_engines_agree(pair, runs, ltol):
    a, b = (
        runs(e, ComputedTorque(kp=100.0, kd=20.0), plant="panda", q_ref=_panda_target(), duration=PANDA_DURATION, dt=DT)
        for e in pair
    )
    assert a.ok and b.ok, (a.message, b.message)
    assert a.q.shape == (3001, 7)
    deviation = np.abs(a.q - b.q).max()
    assert deviation <= ltol.AGREEMENT_PANDA, f"panda {pair}: {deviation:.3g} rad"
    assert np.abs(a.error[-1]).max() < 1e-6
