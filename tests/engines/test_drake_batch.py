"""Drake's batch stepper: cases that need no solver are stepped as the models of one plant (one discrete update a
step for all), bit for bit as one plant each (every state compared with ``np.array_equal`` to an engine of its own
stepped alike); a row left out of a step keeps its state; a shared update that raises hands the cases over to
their own plants from the states before it; each engine holds its row's state after ``close``; cases that need the
solver (a constraint, a kept limit), damping, TAMSI or the continuous plant keep a plant each."""

from __future__ import annotations

import numpy as np
import pytest

import plants
from harness.engines import make_engine

PER_ENGINE = "drake: each engine's step"


def _twins(plant, count, **settings):
    """``count`` batched engines and ``count`` alone, from the same random states."""
    batched = [make_engine("drake", plant, **settings) for _ in range(count)]
    alone = [make_engine("drake", plant, **settings) for _ in range(count)]
    rng = np.random.default_rng(3)
    for engine, twin in zip(batched, alone):
        q, qd = rng.uniform(-1.0, 1.0, (2, plant.n))
        engine.set_state(q, qd)
        twin.set_state(q, qd)
    return batched, alone


def _step_both(stepper, alone, calls, rng, left_out=()):
    """``calls`` steps of the stepper and of the engines alone (the rows ``left_out`` skipped in calls 10-19),
    compared bit for bit after each."""
    size = len(alone)
    for call in range(calls):
        rows = np.array([row for row in range(size) if not (10 <= call < 20 and row in left_out)])
        tau = rng.uniform(-2.0, 2.0, (len(rows), alone[0].n))
        substeps = 1 + call % 2
        q, qd, failures = stepper.step(rows, tau, substeps)
        assert not failures
        for position, row in enumerate(rows):
            alone[row].step(tau[position], substeps)
            q_alone, qd_alone = alone[row].get_state()
            assert np.array_equal(q[position], q_alone) and np.array_equal(qd[position], qd_alone), (call, row)
        if call == 15 and left_out:  # a row left out still reads as it was
            row = left_out[0]
            q_out, qd_out = stepper.state(np.array([row]))
            assert np.array_equal(q_out[0], alone[row].get_state()[0])
            assert np.array_equal(qd_out[0], alone[row].get_state()[1])


def _close_all(stepper, batched, alone):
    stepper.close()
    for engine, twin in zip(batched, alone):  # each engine holds its row's state again
        assert all(np.array_equal(a, b) for a, b in zip(engine.get_state(), twin.get_state()))
    for engine in batched + alone:
        engine.close()


def test_one_plant_steps_as_a_plant_each():
    batched, alone = _twins(plants.get("pendulum3"), 6)
    stepper = type(batched[0]).batch_stepper(batched)
    assert stepper.method == "drake: one plant holding every case's model (one discrete update a step)"
    _step_both(stepper, alone, 40, np.random.default_rng(5), left_out=(2, 5))
    _close_all(stepper, batched, alone)


def test_a_raising_shared_update_hands_the_cases_to_their_own_plants():
    batched, alone = _twins(plants.get("pendulum3"), 4)
    stepper = type(batched[0]).batch_stepper(batched)
    data, update, set_state, context, read = stepper._forest_calls
    updates = []

    def raises_on_the_12th(ctx):  # as Drake's update raises for a solver failure
        updates.append(1)
        if len(updates) == 12:
            raise RuntimeError("the shared update fails on cue")
        return update(ctx)

    stepper._forest_calls = (data, raises_on_the_12th, set_state, context, read)
    _step_both(stepper, alone, 30, np.random.default_rng(6))  # the 12th update is inside a 2-step interval
    assert stepper.method.endswith(", then each engine's step (the shared update raised)")
    assert stepper._forest is None and len(updates) == 12
    _close_all(stepper, batched, alone)


@pytest.mark.parametrize(
    "plant_name, settings",
    [
        ("fourbar", {}),  # a pin constraint
        ("pendulum1_limit", {}),  # a kept joint limit
        ("arm4", {}),  # joint damping
        ("pendulum3", {"drake_discrete_approximation": "tamsi"}),
        ("pendulum3", {"integrator": "rk3"}),  # the continuous plant
    ],
)
def test_cases_that_need_the_solver_keep_a_plant_each(plant_name, settings):
    engines = [make_engine("drake", plants.get(plant_name), **settings) for _ in range(2)]
    stepper = type(engines[0]).batch_stepper(engines)
    try:
        assert stepper.method == PER_ENGINE and stepper._forest is None
    finally:
        stepper.close()
        for engine in engines:
            engine.close()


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
