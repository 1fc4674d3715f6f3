"""The batch steppers' shared worlds: cases that need no solver step as copies in one simulator (DART: one world,
Drake: one plant holding every case's model, PyBullet: clients of up to BODIES_PER_CLIENT bodies), bit for bit as
one each (every state compared with ``np.array_equal`` to an engine of its own stepped alike, with one or two
physics steps a call); a row left out of a step keeps its state and steps on from it when asked again; each engine
holds its row's state after ``close``. Cases that need the solver (a constraint, a kept limit) or damping keep one
each."""

from __future__ import annotations

import numpy as np
import pytest
from batch_twins import close_and_compare, keeps_one_each, step_both, twins

import plants
from harness.engines.pybullet_batch import BODIES_PER_CLIENT

SHARED = {
    "dart": "dart: one world holding a copy of every case's skeleton (one world.step a step)",
    "drake": "drake: one plant holding every case's model (one discrete update a step)",
    "pybullet": f"pybullet: shared clients of up to {BODIES_PER_CLIENT} bodies, stepSimulation per client",
}
PER_ENGINE = {
    "dart": "dart: setForces + world.step per engine",
    "drake": "drake: each engine's step",
    "pybullet": "pybullet: setJointMotorControlArray + stepSimulation per client",
}


@pytest.mark.parametrize("engine", sorted(SHARED))
def test_one_shared_simulator_steps_as_one_each(engine):
    size = BODIES_PER_CLIENT + 3  # PyBullet: two shared clients, of 5 and 6 bodies
    batched, alone = twins(engine, plants.get("pendulum3"), size, seed=7)
    stepper = type(batched[0]).batch_stepper(batched)
    assert stepper.method == SHARED[engine]
    try:
        step_both(stepper, alone, 40, np.random.default_rng(8), left_out=(3, 9))
    finally:
        close_and_compare(stepper, batched, alone)


@pytest.mark.parametrize("engine", sorted(SHARED))
@pytest.mark.parametrize("plant_name", ["fourbar", "pendulum1_limit", "arm4"])
def test_cases_that_need_the_solver_keep_one_each(engine, plant_name):
    """fourbar: a pin constraint; pendulum1_limit: a kept joint limit; arm4: joint damping."""
    keeps_one_each(engine, plants.get(plant_name), PER_ENGINE[engine])
