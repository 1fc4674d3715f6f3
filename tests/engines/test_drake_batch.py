"""Drake's batch stepper beyond the shared plant's common rules (``test_batch_shared``): a shared update that
raises hands the cases over to their own plants from the states before its interval; TAMSI and the continuous
plant keep a plant each, and a batch of the continuous plant steps each engine's Simulator."""

from __future__ import annotations

import numpy as np
import pytest
from batch_twins import close_and_compare, keeps_one_each, step_both, twins

import plants

PER_ENGINE = "drake: each engine's step"


def test_a_raising_shared_update_hands_the_cases_to_their_own_plants():
    batched, alone = twins("drake", plants.get("pendulum3"), 4, seed=3)
    stepper = type(batched[0]).batch_stepper(batched)
    data, update, set_state, context, read = stepper._forest_calls
    updates = []

    def raises_on_the_12th(ctx):  # as Drake's update raises for a solver failure
        updates.append(1)
        if len(updates) == 12:
            raise RuntimeError("the shared update fails on cue")
        return update(ctx)

    stepper._forest_calls = (data, raises_on_the_12th, set_state, context, read)
    try:
        step_both(stepper, alone, 30, np.random.default_rng(6))  # the 12th update is inside a 2-step interval
        assert stepper.method.endswith(", then each engine's step (the shared update raised)")
        assert stepper._forest is None and len(updates) == 12
    finally:
        close_and_compare(stepper, batched, alone)


@pytest.mark.parametrize("settings", [{"drake_discrete_approximation": "tamsi"}, {"integrator": "rk3"}])
def test_tamsi_and_the_continuous_plant_keep_a_plant_each(settings):
    keeps_one_each("drake", plants.get("pendulum3"), PER_ENGINE, **settings)


def test_a_batch_of_the_continuous_plant_is_its_cases_alone():
    """The continuous plant has no discrete update: its batch steps each engine's Simulator (a batch of it raised
    AttributeError before, so the runner ran such cases one by one)."""
    import controllers
    from harness.sim.batch import BatchCase, simulate_batch

    plant = plants.get("pendulum3")

    def cases():
        return [BatchCase(controllers.ComputedTorque(kp=25.0, kd=10.0), [0.5, 0.0, 0.0]) for _ in range(2)]

    batched = simulate_batch(plant, "drake", cases(), duration=0.05, integrator="rk3")
    for case, trajectory in zip(cases(), batched):
        alone = simulate_batch(plant, "drake", [case], duration=0.05, integrator="rk3")[0]
        assert np.array_equal(trajectory.q, alone.q) and np.array_equal(trajectory.qd, alone.qd)
    assert batched[0].settings["loop"]["batch"]["stepping"] == PER_ENGINE
