"""The tick written once (harness.sim.tick, harness.sim.lockstep): the tick count both loops (and the runner) use,
and a rule the two loops once applied differently.

Fast: pendulum3 on MuJoCo, runs of at most 0.01 s.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from controllers import PD
from harness.sim.batch import BatchCase, simulate_batch
from harness.sim.loop import control_ticks

pytestmark = pytest.mark.engines


@pytest.mark.parametrize(
    ("duration", "control_dt", "ticks"),
    [(1.0, 1e-3, 1000), (0.3, 0.1, 3), (0.25, 0.1, 2), (5.0, 2e-3, 2500), (1e-3, 1e-3, 1), (9e-4, 1e-3, 0)],
)
def test_control_ticks_rounds_down_to_whole_periods(duration, control_dt, ticks):
    """0.3 / 0.1 is 2.9999999999999996 in floating point: the slack keeps that third tick."""
    assert control_ticks(duration, control_dt) == ticks


def test_simulate_records_control_ticks_plus_one_samples():
    trajectory = harness.simulate("pendulum1", "mujoco", PD(kp=10.0, kd=1.0), q_ref=[0.1], duration=0.3, control_dt=0.1)
    assert len(trajectory.t) == control_ticks(0.3, 0.1) + 1 == 4


class _Huge:
    """Finite torques of 1e308 N m on every joint: their sum overflows to inf, no entry is NaN or infinite."""

    name = "test_huge"

    def reset(self, plant, control_dt: float) -> None:
        self._n = plant.n

    def compute(self, measurement):
        return np.full(self._n, 1e308)

    def describe(self):
        return {"name": self.name}


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the sum, the fast test of finiteness
def test_an_overflowing_sum_of_finite_torques_is_not_a_divergence_in_either_loop():
    """Divergence is a NaN or infinite commanded torque. simulate() once tested the sum of the torque and called an
    overflow "a non-finite torque" at t = 0, where simulate_batch() (which checks each entry) ran the case on."""
    plant = plants.get("pendulum3")
    single = harness.simulate(plant, "mujoco", _Huge(), q_ref=plant.q0, duration=0.01, torque_limits="plant")
    batched = simulate_batch(plant, "mujoco", [BatchCase(_Huge(), plant.q0, torque_limits="plant")], duration=0.01)[0]
    for trajectory in (single, batched):
        assert trajectory.status == "ok", trajectory.message
        assert len(trajectory.t) == 11
        assert np.array_equal(np.abs(trajectory.tau[:-1]), np.tile(plant.torque_limits, (10, 1)))
    assert np.array_equal(single.q, batched.q)
