"""PyBullet's batch stepper: bodies that need no solver step in shared physics clients, bit for bit as one client
per case (every body's state compared with ``np.array_equal`` to an engine of its own stepped alike), a row left
out of a step keeps its state and steps on from it when asked again, and each engine holds its row's state after
``close``; bodies that need the solver (a constraint, a kept limit, damping) keep a client each."""

from __future__ import annotations

import numpy as np
import pytest

import plants
from harness.engines import make_engine
from harness.engines.pybullet_batch import BODIES_PER_CLIENT


def _engines(plant, count):
    return [make_engine("pybullet", plant) for _ in range(count)]


def test_shared_clients_step_as_one_client_each():
    plant = plants.get("pendulum3")
    size = BODIES_PER_CLIENT + 3  # two shared clients, of 5 and 6 bodies
    batched, alone = _engines(plant, size), _engines(plant, size)
    rng = np.random.default_rng(7)
    starts = rng.uniform(-1.0, 1.0, (size, 2, plant.n))
    for engine, twin, (q, qd) in zip(batched, alone, starts):
        engine.set_state(q, qd)
        twin.set_state(q, qd)
    stepper = type(batched[0]).batch_stepper(batched)
    assert stepper.method.startswith("pybullet: shared clients")
    every, without = np.arange(size), np.array([row for row in range(size) if row != 3])
    try:
        for call in range(120):
            rows = without if 40 <= call < 80 else every  # row 3 left out for 40 calls, then stepped again
            tau = rng.uniform(-2.0, 2.0, (len(rows), plant.n))
            substeps = 1 + call % 2
            q, qd, failures = stepper.step(rows, tau, substeps)
            assert not failures
            for position, row in enumerate(rows):
                alone[row].step(tau[position], substeps)
                q_alone, qd_alone = alone[row].get_state()
                assert np.array_equal(q[position], q_alone) and np.array_equal(qd[position], qd_alone), (call, row)
            if call == 60:  # the row left out still reads as it was
                q_out, qd_out = stepper.state(np.array([3]))
                assert np.array_equal(q_out[0], alone[3].get_state()[0])
                assert np.array_equal(qd_out[0], alone[3].get_state()[1])
    finally:
        stepper.close()
    for engine, twin in zip(batched, alone):  # each engine holds its row's state again
        assert all(np.array_equal(a, b) for a, b in zip(engine.get_state(), twin.get_state()))
    for engine in batched + alone:
        engine.close()


@pytest.mark.parametrize("plant_name", ["fourbar", "pendulum1_limit", "arm4"])
def test_bodies_that_need_the_solver_keep_a_client_each(plant_name):
    """fourbar: a pin constraint; pendulum1_limit: a kept joint limit; arm4: joint damping."""
    engines = _engines(plants.get(plant_name), 3)
    stepper = type(engines[0]).batch_stepper(engines)
    try:
        assert stepper.method == "pybullet: setJointMotorControlArray + stepSimulation per client"
    finally:
        stepper.close()
        for engine in engines:
            engine.close()
