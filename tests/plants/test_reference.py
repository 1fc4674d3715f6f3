"""The Pinocchio reference dynamics obey the identities of a Lagrangian mechanism, on every plant.

All identities are exact up to floating point; the bounds are round-off (measured <= 1e-12 relative on
the built-in plants) with finite-difference steps where a derivative is involved.
"""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import plants

PLANTS = [name for name in plants.names() if not plants.get(name).constraints]
RTOL = 1e-10  # round-off on the Panda's largest terms (measured 2e-13)
FD_STEP = 1e-6  # rad; central differences then agree to ~1e-9 relative
FD_RTOL = 1e-6


def _state(plant, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, plant.n) + np.array(plant.q0), rng.uniform(-1.0, 1.0, plant.n)


@pytest.mark.parametrize("name", PLANTS)
def test_bias_is_coriolis_plus_gravity_and_dynamics_invert(name):
    plant = plants.get(name)
    ref = plant.reference()
    q, qd = _state(plant)
    mass = ref.mass_matrix(q)
    assert np.allclose(mass, mass.T, rtol=0, atol=RTOL * np.abs(mass).max())
    assert np.all(np.linalg.eigvalsh(mass) > 0)
    bias = ref.bias(q, qd)
    assert np.allclose(ref.coriolis(q, qd) @ qd + ref.gravity(q), bias, rtol=RTOL, atol=RTOL * np.abs(bias).max())
    tau = np.linspace(-2.0, 2.0, plant.n)
    qdd = ref.forward_dynamics(q, qd, tau)
    assert np.allclose(ref.inverse_dynamics(q, qd, qdd), tau, rtol=RTOL, atol=RTOL)
    # damping is part of the reference: M q'' + bias = tau - damping q'
    assert np.allclose(mass @ qdd + bias, tau + ref.damping_torque(qd), rtol=RTOL, atol=RTOL)


@pytest.mark.parametrize("name", PLANTS)
def test_mdot_minus_2c_is_skew_symmetric(name):
    plant = plants.get(name)
    ref = plant.reference()
    q, qd = _state(plant, 1)
    mdot = (ref.mass_matrix(q + FD_STEP * qd) - ref.mass_matrix(q - FD_STEP * qd)) / (2 * FD_STEP)
    n = mdot - 2 * ref.coriolis(q, qd)
    assert np.allclose(n, -n.T, atol=FD_RTOL * max(np.abs(mdot).max(), 1.0))


@pytest.mark.parametrize("name", PLANTS)
def test_power_balance(name):
    """dE/dt = q' . (tau - damping q') for the total energy E = T + V."""
    plant = plants.get(name)
    ref = plant.reference()
    q, qd = _state(plant, 2)
    tau = np.linspace(1.0, -1.0, plant.n)
    qdd = ref.forward_dynamics(q, qd, tau)

    def energy(h):
        return sum(ref.energy(q + h * qd + 0.5 * h * h * qdd, qd + h * qdd))

    rate = (energy(FD_STEP) - energy(-FD_STEP)) / (2 * FD_STEP)
    power = qd @ (tau + ref.damping_torque(qd))
    assert abs(rate - power) <= FD_RTOL * max(abs(power), 1.0)


@pytest.mark.parametrize("name", PLANTS)
def test_point_jacobian_and_drift_match_finite_differences(name):
    plant = plants.get(name)
    ref = plant.reference()
    frame = plant.prepared.engine_links[-1]
    point = (0.01, -0.02, 0.05)
    q, qd = _state(plant, 3)
    jac = ref.point_jacobian(frame, q, point)
    numeric = np.column_stack(
        [
            (ref.point_position(frame, q + FD_STEP * e, point) - ref.point_position(frame, q - FD_STEP * e, point))
            / (2 * FD_STEP)
            for e in np.eye(plant.n)
        ]
    )
    assert np.allclose(jac, numeric, atol=FD_RTOL)
    drift = ref.point_acceleration_drift(frame, q, qd, point)
    jdot_qd = (
        (ref.point_jacobian(frame, q + FD_STEP * qd, point) - ref.point_jacobian(frame, q - FD_STEP * qd, point))
        @ qd
        / (2 * FD_STEP)
    )
    assert np.allclose(drift, jdot_qd, atol=FD_RTOL * max(np.abs(jdot_qd).max(), 1.0))


def test_a_link_named_like_a_joint_is_the_link(tmp_path):
    """so100 names a link and a joint "gripper"; Pinocchio's getFrameId(name) refused ("Several frames match")."""
    text = (Path(plants.__file__).parent / "models" / "pendulum2.urdf").read_text().replace('"link2"', '"joint2"')
    path = tmp_path / "same_names.urdf"
    path.write_text(text)
    plant = plants.Plant.from_urdf(path, name="same_names")
    reference = plant.reference()
    frame = reference.model.frames[reference.frame_id("joint2")]
    assert frame.type == pin.FrameType.BODY
