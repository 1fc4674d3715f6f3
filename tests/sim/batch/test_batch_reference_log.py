"""The logged reference of a constant target, which the lock-step loop fills once instead of every tick: the same
trajectories as the per-tick log of the same target given as a function of t, for cases that stop at different
ticks (a shorter duration, a divergence) and for decimated logs."""

from __future__ import annotations

import numpy as np
import pytest
from batch_helpers import NaNAfter

import controllers
import plants
from harness.sim.batch import BatchCase, simulate_batch

pytestmark = pytest.mark.engines

PLANT = plants.get("pendulum3")
TARGET = np.array([0.5, 0.0, 0.0])


def _cases(reference) -> list[BatchCase]:
    gamma = 0.5 * controllers.gamma_bound(PLANT, 1e-3)
    return [
        BatchCase(controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0), reference),
        BatchCase(controllers.ComputedTorque(kp=25.0, kd=10.0), reference, duration=0.037),  # stops first
        BatchCase(NaNAfter(kp=25.0, kd=10.0, at=0.021), reference),  # diverges at t = 0.021 s
        BatchCase(controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0), reference, torque_limits="plant"),
    ]


@pytest.mark.parametrize("log_every", [1, 4])
def test_a_constant_target_logs_what_the_same_target_as_a_function_logs(log_every):
    constant = simulate_batch(PLANT, "mujoco", _cases(TARGET), duration=0.05, log_every=log_every)
    function = simulate_batch(PLANT, "mujoco", _cases(lambda t: TARGET), duration=0.05, log_every=log_every)
    assert [len(run.t) for run in constant] == [len(run.t) for run in function]
    assert len({len(run.t) for run in constant}) == 3  # the cases stopped at different ticks
    assert constant[2].status == "diverged"
    for a, b in zip(constant, function):
        for name in ("t", "q", "qd", "q_ref", "tau_cmd", "tau"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
        assert np.array_equal(a.q_ref, np.tile(TARGET, (len(a.t), 1)))  # every recorded row, none beyond
