"""My arm and my controller, tested on every engine simxval knows (the how-to: docs/howto-pytest.md).

Run: ``pytest examples/user_tests`` (or ``pytest examples/user_tests --simxval-engines mujoco,dart``). simxval's
pytest plugin is active once simxval is installed: it gives the fixtures simxval_plant, simxval_engine,
simxval_engine_pair and simxval_engines, and the marker @pytest.mark.simxval.
"""

from pathlib import Path

import numpy as np
import pytest
from my_controllers import GravityPD

import harness
from harness import get_engine_class

URDF = Path(__file__).parent / "robots" / "two_link_arm.urdf"
STEP = [0.4, -0.3]  # rad, from the plant's q0 = 0 (arm horizontal)
SETTLED = 1e-3  # rad: the final error I accept after 2 s (measured 1.2e-7 rad)
SAME = 1e-8  # rad: engines set up alike agree to this on a contact-free plant (measured 2e-14 rad here)


@pytest.fixture
def arm(simxval_plant):
    return simxval_plant(URDF, name="two_link_arm", torque_limits="urdf")


def controller():
    return GravityPD(kp=[60.0, 30.0], kd=[8.0, 4.0])


def test_reaches_the_step(arm, simxval_engine):
    run = harness.simulate(arm, simxval_engine, controller(), q_ref=STEP, duration=2.0, torque_limits="plant")
    assert run.ok, run.message
    assert np.max(np.abs(run.error[-1])) < SETTLED


def test_behaves_the_same_on_every_engine(arm, simxval_engines):
    result = harness.cross_validate(
        arm, controller(), q_ref=STEP, duration=2.0, engines=simxval_engines, torque_limits="plant"
    )
    result.assert_engine_independent()


def test_each_pair_of_engines_agrees(arm, simxval_engine_pair):
    runs = [harness.simulate(arm, engine, controller(), q_ref=STEP, duration=1.0) for engine in simxval_engine_pair]
    deviation = harness.compare_trajectories(*runs)
    assert deviation.max_abs < SAME, deviation.describe()


@pytest.mark.simxval(requires=["integrators"])  # engines with one integrator only are skipped, with the reason
def test_another_integrator_settles_too(arm, simxval_engine):
    integrator = next(i for i in get_engine_class(simxval_engine).integrators if i != "euler")  # rk4, rk3, ...
    run = harness.simulate(arm, simxval_engine, controller(), q_ref=STEP, duration=2.0, integrator=integrator)
    assert run.ok, run.message
    assert np.max(np.abs(run.error[-1])) < SETTLED
