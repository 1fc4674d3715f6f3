"""Every recorded constraint-stabilisation setting must act on the dynamics.

DART's pin once recorded ERP 0.8 while running with its default 0.01: the setting was applied to
JointConstraint (joint limits) instead of DynamicJointConstraint (the ball-joint pin), and nothing
noticed. Each engine's knob is varied here from a state that violates the constraint's velocity level
(q' = (0.5, 0, 0) on the fourbar): a knob that acts changes the trajectory.
"""

import numpy as np
import pytest

import controllers
import harness
import plants

pytestmark = pytest.mark.engines

#: (engine, option, loose value): the default is the tight value the engine records.
KNOBS = [
    ("dart", "dart_erp", 0.2),
    ("pybullet", "pybullet_global_erp", 0.2),
    ("mujoco", "mujoco_solref", (0.02, 1.0)),
]
#: Measured: 0.5 s from q' = (0.5, 0, 0) moves q by 8.7e-5 rad (DART, PyBullet erp 0.2 vs 0.8); any
#: effective knob moves it far more than round-off.
MIN_EFFECT_RAD = 1e-8


def _run(engine, **options):
    plant = plants.get("fourbar")
    return harness.simulate(
        plant,
        engine,
        controllers.PD(kp=1e-9, kd=1e-9),
        q_ref=list(plant.q0),
        duration=0.5,
        qd0=[0.5, 0.0, 0.0],
        **options,
    )


@pytest.mark.parametrize("engine, option, loose", KNOBS, ids=[k[0] for k in KNOBS])
def test_stabilisation_setting_acts(engine, option, loose):
    tight = _run(engine)
    relaxed = _run(engine, **{option: loose})
    assert tight.ok and relaxed.ok
    assert np.max(np.abs(tight.q - relaxed.q)) > MIN_EFFECT_RAD, f"{engine}: {option} = {loose} changed nothing"
    # and the tight default holds the constraint better than the loose value
    assert tight.constraint_violation.max() < relaxed.constraint_violation.max()
