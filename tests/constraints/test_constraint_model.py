"""plants.constraints.ConstraintModel (pure Pinocchio, no engines) and ConstrainedModelFree's own contract."""

from __future__ import annotations

import json

import numpy as np
import pytest

import controllers
import plants
from controllers import ControllerError
from controllers.base import Measurement
from plants.constraints import ConstraintError, PinPoint

CONSTRAINED = ("fourbar", "pendulum3_coupled")
H = 1e-6


def _states(plant, count=5, seed=0):
    rng = np.random.default_rng(seed)
    model = plant.constraint_model()
    for _ in range(count):
        q = model.project(np.array(plant.q0) + rng.uniform(-0.3, 0.3, plant.n))
        # a feasible velocity: the null space of J
        _, _, vt = np.linalg.svd(model.jacobian(q))
        qd = vt[model.rows :].T @ rng.uniform(-1.0, 1.0, plant.n - model.rows)
        yield q, qd, rng.uniform(-3.0, 3.0, plant.n)


@pytest.mark.parametrize("name", CONSTRAINED)
def test_phi_zero_at_q0(name, ctol):
    plant = plants.get(name)
    assert plant.constraint_model().violation(plant.q0) <= ctol["project"]


@pytest.mark.parametrize("name", CONSTRAINED)
def test_jacobian_and_psi_match_finite_differences(name, ctol):
    plant = plants.get(name)
    model = plant.constraint_model()
    for q, qd, _ in _states(plant):
        fd = np.column_stack([(model.phi(q + H * e) - model.phi(q - H * e)) / (2 * H) for e in np.eye(plant.n)])
        assert np.max(np.abs(fd - model.jacobian(q))) <= ctol["fd_jacobian"]
        # psi = d/dt (J q') at fixed q' = (dJ/dq . q') q'
        fd_psi = (model.jacobian(q + H * qd) @ qd - model.jacobian(q - H * qd) @ qd) / (2 * H)
        assert np.max(np.abs(fd_psi - model.psi(q, qd))) <= ctol["fd_psi"]


@pytest.mark.parametrize("name", CONSTRAINED)
def test_forward_dynamics_satisfies_the_constraint(name, ctol):
    plant = plants.get(name)
    model = plant.constraint_model()
    for q, qd, tau in _states(plant):
        qdd, lam = model.forward_dynamics(q, qd, tau)
        assert np.max(np.abs(model.jacobian(q) @ qdd + model.psi(q, qd))) <= ctol["kkt"]
        assert lam.shape == (model.rows,)


@pytest.mark.parametrize("name", CONSTRAINED)
def test_project_lands_on_the_constraint(name, ctol):
    plant = plants.get(name)
    q = plant.project(np.array(plant.q0) + [0.3, -0.2, 0.1])
    assert plant.constraint_model().violation(q) <= ctol["project"]


def test_unreachable_anchor_is_a_one_line_constraint_error():
    far = plants.get("pendulum3").with_(name="far", constraints=(PinPoint("tip", (0, 0, 0), (10, 0, 0)),))
    with pytest.raises(ConstraintError) as info:
        far.project(far.q0)
    assert "\n" not in str(info.value) and "far" in str(info.value)


def test_projectors_split_the_torque_space():
    model = plants.get("fourbar").constraint_model()
    q = np.array(plants.get("fourbar").q0)
    p_phi, p_beta = model.projector_phi(q), model.projector_beta(q)
    assert np.allclose(p_phi + p_beta, np.eye(3)) and np.allclose(p_phi @ p_phi, p_phi)
    assert np.allclose(model.Phi(q) @ p_beta, 0.0, atol=1e-12)  # Phi acts only on Im(J^T)


# -- ConstrainedModelFree ---------------------------------------------------------------------------------
def test_registered_and_describable(gamma):
    assert "constrained_model_free" in controllers.controller_names()
    c = controllers.make_controller("constrained_model_free", gamma=gamma, rho=50.0, kp=25.0, kd=10.0)
    d = c.describe()
    assert d["name"] == "constrained_model_free" and d["rho"] == 50.0
    json.dumps(d)
    again = controllers.make_controller(d)
    assert again.describe() == d


def test_refuses_an_unconstrained_plant(cmf):
    with pytest.raises(ControllerError, match="has no constraints") as info:
        cmf().reset(plants.get("pendulum3"), 1e-3)
    assert "\n" not in str(info.value)


def test_rejects_a_negative_rho(gamma):
    from controllers.constrained_model_free import ConstrainedModelFree

    with pytest.raises(ControllerError, match="rho"):
        ConstrainedModelFree(gamma, -1.0, 25.0, 10.0)


def _drive(ctrl, plant, qs):
    ctrl.reset(plant, 1e-3)
    z = np.zeros(plant.n)
    return np.array(
        [ctrl.compute(Measurement(k * 1e-3, q, np.array(plant.q0), z, z, z, z, z)) for k, q in enumerate(qs)]
    )


def test_rho_zero_equals_model_free(gamma, cmf):
    plant = plants.get("fourbar")
    qs = np.array(plant.q0) + 1e-3 * np.random.default_rng(0).standard_normal((200, 3))
    ours = _drive(cmf(0.0), plant, qs)
    theirs = _drive(controllers.ModelFree(gamma, 25.0, 10.0), plant, qs)
    assert np.array_equal(ours, theirs)


def test_rho_term_is_eq_58(gamma, cmf):
    """One tick from u0 at rest: u1 = u0 - dt (gamma e + rho Phi(q) u0); with e = 0 only the rho term acts."""
    from controllers.constrained_model_free import ConstrainedModelFree

    plant = plants.get("fourbar")
    q = np.array(plant.q0)
    u0 = np.array([1.0, -2.0, 0.5])
    ctrl = ConstrainedModelFree(gamma, 50.0, 25.0, 10.0, u0=u0)
    ctrl.reset(plant, 1e-3)
    z = np.zeros(3)
    u1 = ctrl.compute(Measurement(0.0, q, q, z, z, z, z, z))
    assert np.allclose(u1, u0 - 1e-3 * 50.0 * plant.constraint_model().Phi(q) @ u0, atol=1e-15)


def test_passes_the_controller_conformance_kit(cmf):
    from controllers.testing import check_controller

    check_controller(cmf(), plants.get("fourbar"))
