"""ConstraintModel.evaluate: one Pinocchio pass a tick for phi, J, the logged violations and the controller (issue
22), bit for bit what the separate passes gave (``ReferenceDynamics.point_position`` / ``point_jacobian``)."""

from __future__ import annotations

import numpy as np
import pytest

import plants
from controllers.base import Measurement
from controllers.constrained_model_free import ConstrainedModelFree
from plants.builtin import pendulum
from plants.constraints import ConstraintModel, CoupleJoints, PinPoint


def _bits(x) -> np.ndarray:
    return np.asarray(x, dtype=float).view(np.uint64)


def _offset_pin_plant():
    """pendulum3 with a point off link2's origin pinned: a PinPoint whose point is not the frame's origin."""
    base = pendulum(3)
    q0 = np.array([0.4, -0.9, 1.1])
    point = (0.07, 0.01, -0.12)
    anchor = base.reference().point_position("link2", q0, point)
    return base.with_(
        name="pinned_offset",
        q0=tuple(q0),
        constraints=(PinPoint("link2", point, tuple(anchor)),),
    ), q0


def _separate_passes(model: ConstraintModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi and J as the model computed them before the single pass: one Pinocchio pass per quantity and constraint."""
    phi, jac = [], []
    for constraint, basis in zip(model.plant.constraints, model._bases):
        if basis is None:
            a, b = model._index[constraint.joint_a], model._index[constraint.joint_b]
            phi.append([q[b] - constraint.ratio * q[a] - constraint.offset])
            row = np.zeros((1, model.n))
            row[0, b], row[0, a] = 1.0, -constraint.ratio
            jac.append(row)
        else:
            p = model.ref.point_position(constraint.link, q, constraint.point_in_link)
            phi.append(basis @ (p - np.asarray(constraint.anchor_in_world)))
            jac.append(basis @ model.ref.point_jacobian(constraint.link, q, constraint.point_in_link))
    return np.concatenate(phi), np.vstack(jac)


@pytest.mark.parametrize("name", ["fourbar", "pendulum3_coupled", "offset"])
def test_one_pass_is_the_separate_passes_to_the_bit(name):
    plant = _offset_pin_plant()[0] if name == "offset" else plants.get(name)
    model = ConstraintModel(plant)
    rng = np.random.default_rng(22)
    for _ in range(300):
        q, qd = rng.uniform(-4.0, 4.0, plant.n), rng.normal(0.0, 2.0, plant.n)
        phi, jac = _separate_passes(model, q)
        got_phi, got_jac = model.evaluate(q)
        assert np.array_equal(_bits(got_phi), _bits(phi)) and np.array_equal(_bits(got_jac), _bits(jac))
        assert model.violation(q) == float(np.linalg.norm(phi))
        assert model.velocity_violation(q, qd) == float(np.linalg.norm(jac @ qd))


def test_the_kept_pass_follows_q_and_is_never_written():
    plant = plants.get("fourbar")
    model = ConstraintModel(plant)
    q = np.array(plant.q0, dtype=float)
    phi, jac = model.evaluate(q)
    assert model.evaluate(q.copy())[1] is jac  # the same q (bit for bit): the kept pass
    assert not phi.flags.writeable and not jac.flags.writeable
    mine = model.jacobian(q)
    mine[:] = 0.0  # a caller's copy: the kept pass is untouched
    assert np.array_equal(model.evaluate(q)[1], jac) and np.any(jac)
    q[0] += 1e-3  # the same array, changed in place: a new pass
    moved = model.evaluate(q)[1]
    assert moved is not jac and np.array_equal(moved, _separate_passes(model, q)[1])


def test_rows_are_the_single_passes():
    plant = plants.get("fourbar")
    model = ConstraintModel(plant)
    rows = np.random.default_rng(3).uniform(-2.0, 2.0, (5, plant.n))
    phi, jac = model.evaluate_rows(rows)
    assert phi.shape == (5, model.rows) and jac.shape == (5, model.rows, plant.n)
    for position, q in enumerate(rows):
        assert np.array_equal(phi[position], model.phi(q)) and np.array_equal(jac[position], model.jacobian(q))
    assert model.evaluate_rows(rows.copy())[1] is jac and model.evaluate_rows(rows[:4])[1] is not jac


def test_the_controller_at_the_logged_q_reuses_the_pass(monkeypatch):
    plant = plants.get("fourbar")
    model = plant.constraint_model()
    controller = ConstrainedModelFree(gamma=5.0, rho=50.0, kp=25.0, kd=10.0)
    controller.reset(plant, 1e-3)
    q = np.array(plant.q0) + 0.01
    model.evaluate_rows(q[None])  # the loop's log at this tick
    passes = []
    monkeypatch.setattr(model.ref, "model", None)  # a new Pinocchio pass would now fail
    model_evaluate = type(model).evaluate

    def counting(self, q):
        passes.append(q)
        return model_evaluate(self, q)

    monkeypatch.setattr(type(model), "evaluate", counting)
    zero = np.zeros(plant.n)
    controller.compute(
        Measurement(t=0.0, q=q, q_ref=q, qd_ref=zero, qdd_ref=zero, qd_true=zero, qdd_true=zero, tau_applied=zero)
    )
    assert len(passes) == 1  # served by the kept pass (no Pinocchio call: the model is gone)


def test_a_coupling_needs_no_pinocchio_pass(monkeypatch):
    plant = plants.get("pendulum3_coupled")
    model = ConstraintModel(plant)
    assert all(isinstance(c, CoupleJoints) for c in plant.constraints)
    monkeypatch.setattr(model.ref, "model", None)
    phi, jac = model.evaluate(np.array([0.3, 0.1, -0.2]))
    assert phi.tolist() == [0.1 - 0.3] and jac.tolist() == [[-1.0, 1.0, 0.0]]


def test_jacobian_rows_reuse_the_logged_pass_or_evaluate_only_their_rows(monkeypatch):
    plant = plants.get("fourbar")
    model = ConstraintModel(plant)
    q = np.array(plant.q0) + np.random.default_rng(5).normal(0.0, 0.05, (4, plant.n))
    want = [model.jacobian(row) for row in q]
    picked = np.array([1, 3])
    model.evaluate_rows(q)  # the loop's log at this tick
    passes = []
    model_evaluate = type(model).evaluate

    def counting(self, q):
        passes.append(q)
        return model_evaluate(self, q)

    monkeypatch.setattr(type(model), "evaluate", counting)
    got = model.jacobian_rows(q.copy(), picked)
    assert passes == [] and all(np.array_equal(_bits(got[i]), _bits(want[r])) for i, r in enumerate(picked))
    assert np.array_equal(model.jacobian_rows(q, slice(None)), np.array(want)) and passes == []
    moved = q + 1e-3  # a q the log did not see: one pass per picked row, none for the others
    got = model.jacobian_rows(moved, picked)
    assert len(passes) == len(picked) and got.shape == (2, model.rows, plant.n)
    assert all(np.array_equal(got[i], model.jacobian(moved[r])) for i, r in enumerate(picked))
