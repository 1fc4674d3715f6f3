"""DART's batch stepper: skeletons that need no solver are stepped as copies in one world (one ``world.step`` a
step for all), bit for bit as a world each (every state compared with ``np.array_equal`` to an engine of its own
stepped alike); a row left out of a step is taken out of the world with its state kept, and steps on from it when
asked again; each engine holds its row's state after ``close``; skeletons that need the solver (a constraint, a
kept limit) or damping keep a world each."""

from __future__ import annotations

import numpy as np
import pytest

import plants
from harness.engines import make_engine

PER_ENGINE = "dart: setForces + world.step per engine"


def test_one_world_steps_as_a_world_each():
    plant = plants.get("pendulum3")
    size = 6
    batched = [make_engine("dart", plant) for _ in range(size)]
    alone = [make_engine("dart", plant) for _ in range(size)]
    rng = np.random.default_rng(11)
    for engine, twin in zip(batched, alone):
        q, qd = rng.uniform(-1.0, 1.0, (2, plant.n))
        engine.set_state(q, qd)
        twin.set_state(q, qd)
    stepper = type(batched[0]).batch_stepper(batched)
    assert stepper.method == "dart: one world holding a copy of every case's skeleton (one world.step a step)"
    left_out = (1, 4)
    try:
        for call in range(40):
            rows = np.array([row for row in range(size) if not (10 <= call < 20 and row in left_out)])
            tau = rng.uniform(-2.0, 2.0, (len(rows), plant.n))
            substeps = 1 + call % 2
            q, qd, failures = stepper.step(rows, tau, substeps)
            assert not failures
            for position, row in enumerate(rows):
                alone[row].step(tau[position], substeps)
                q_alone, qd_alone = alone[row].get_state()
                assert np.array_equal(q[position], q_alone) and np.array_equal(qd[position], qd_alone), (call, row)
            if call == 15:  # a row left out still reads as it was
                q_out, qd_out = stepper.state(np.array([4]))
                assert np.array_equal(q_out[0], alone[4].get_state()[0])
                assert np.array_equal(qd_out[0], alone[4].get_state()[1])
    finally:
        stepper.close()
    for engine, twin in zip(batched, alone):  # each engine holds its row's state again
        assert all(np.array_equal(a, b) for a, b in zip(engine.get_state(), twin.get_state()))
    for engine in batched + alone:
        engine.close()


@pytest.mark.parametrize("plant_name", ["fourbar", "pendulum1_limit", "arm4"])
def test_skeletons_that_need_the_solver_keep_a_world_each(plant_name):
    """fourbar: a pin constraint; pendulum1_limit: a kept joint limit; arm4: joint damping."""
    engines = [make_engine("dart", plants.get(plant_name)) for _ in range(2)]
    stepper = type(engines[0]).batch_stepper(engines)
    try:
        assert stepper.method == PER_ENGINE and stepper._world is None
    finally:
        stepper.close()
        for engine in engines:
            engine.close()
