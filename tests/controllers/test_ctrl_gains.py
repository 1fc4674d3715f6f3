"""Model-free gains as a scalar, a per-joint vector or a symmetric positive-definite matrix (eq. 5 / 20 with a matrix
Gamma: u[k+1] = u[k] - control_dt Gamma e_hat). pendulum3 on the engine-free reference loop, dt = 1 ms."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import controllers
import plants
from controllers import ConstrainedModelFree, GammaWarning, ModelFree, gamma_bound, make_controller
from controllers.testing import check_controller, reference_loop, step_reference

DT = 1e-3
STEP = step_reference([0.5, 0.0, 0.0])
#: An SPD matrix gain of pendulum3 with coupling terms (eigenvalues 6.5, 11.7, 21.9), about the fastest scale of its
#: pattern (controllers.gamma_best: 2.71 x MATRIX / 2.5) and half its window's upper end.
MATRIX = [[20.0, 3.75, 1.25], [3.75, 12.5, 2.5], [1.25, 2.5, 7.5]]


def test_a_diagonal_matrix_runs_exactly_like_the_vector(pendulum3):
    # Gamma @ e with zeros off the diagonal adds exact zeros to g_i e_i: the same floats as the vector law
    vector = reference_loop(pendulum3, ModelFree([9.0, 6.0, 3.0], 25.0, 10.0), STEP, 1.0, DT)
    matrix = reference_loop(pendulum3, ModelFree(np.diag([9.0, 6.0, 3.0]), 25.0, 10.0), STEP, 1.0, DT)
    assert np.array_equal(vector.tau, matrix.tau)


def test_the_matrix_law_is_gamma_at_e(pendulum3, meas):
    # one tick from u0 at rest: e = kp (q - q_ref) (q_hat' = q_hat'' = 0), u1 = u0 - dt Gamma e
    u0 = np.array([0.5, -0.2, 0.1])
    c = ModelFree(MATRIX, 25.0, 10.0, u0=u0)
    c.reset(pendulum3, DT)
    m = meas(0.0, [0.0, 0.0, 0.0])
    m = type(m)(0.0, m.q, np.array([0.5, 0.2, -0.1]), m.qd_ref, m.qdd_ref, m.qd_true, m.qdd_true, m.tau_applied)
    e = 25.0 * (m.q - m.q_ref)
    assert np.allclose(c.compute(m), u0 - DT * np.asarray(MATRIX) @ e, rtol=0, atol=1e-15)


def test_a_matrix_gain_converges_and_describes_itself_as_json(pendulum3):
    c = ModelFree(MATRIX, 25.0, 10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GammaWarning)  # well inside the bound: no warning
        r = reference_loop(pendulum3, c, STEP, 5.0, DT)
    assert r.final_error() < 1e-5  # measured 2.4e-7 rad after 5 s
    d = json.loads(json.dumps(c.describe()))
    assert d["gamma"] == MATRIX
    assert make_controller(d).describe() == d
    check_controller(c, pendulum3)


def test_load_of_a_matrix_is_the_largest_eigenvalue_of_gamma_m_inverse(pendulum3):
    m = pendulum3.reference().mass_matrix(np.zeros(3))
    expected = DT * np.max(np.linalg.eigvals(np.asarray(MATRIX) @ np.linalg.inv(m)).real) / 2
    assert ModelFree(MATRIX, 25.0, 10.0).load(pendulum3, DT) == pytest.approx(expected, rel=1e-12)
    # for a diagonal Gamma the matrix and vector forms agree
    diag = [9.0, 6.0, 3.0]
    assert ModelFree(np.diag(diag), 1.0, 1.0).load(pendulum3, DT) == pytest.approx(
        ModelFree(diag, 1.0, 1.0).load(pendulum3, DT), rel=1e-12
    )


def test_a_matrix_above_the_bound_warns(pendulum3):
    big = 3.0 * gamma_bound(pendulum3, DT) * np.eye(3)
    with pytest.warns(GammaWarning, match="model_free: gamma = \\[\\["):
        ModelFree(big, 25.0, 10.0).reset(pendulum3, DT)


@pytest.mark.parametrize(
    "gamma, match",
    [
        ([[1.0, 2.0], [0.0, 1.0]], "gamma matrix must be symmetric"),
        ([[1.0, 2.0], [2.0, 1.0]], "gamma matrix must be positive definite; its smallest eigenvalue is -1"),
        ([[1.0, np.nan], [np.nan, 1.0]], "gamma matrix must be finite"),
        ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], r"square \(n, n\) matrix, got shape \(2, 3\)"),
        ([[[1.0]]], r"got shape \(1, 1, 1\)"),
        ([1.0, -1.0], "gamma must be finite and > 0"),
        ("fast", "gamma must be a number, a 1-D per-joint array or a square matrix"),
    ],
)
def test_bad_matrices_are_one_line_errors(gamma, match):
    with pytest.raises(controllers.ControllerError, match=match) as info:
        ModelFree(gamma, 25.0, 10.0)
    assert "\n" not in str(info.value)


def test_a_matrix_of_the_wrong_size_is_refused_at_reset(pendulum3):
    expected = r"gamma has shape \(2, 2\), expected a scalar, \(3,\) or \(3, 3\)"
    with pytest.raises(controllers.ControllerError, match=expected):
        ModelFree(np.eye(2), 25.0, 10.0).reset(pendulum3, DT)


def test_constrained_model_free_takes_a_matrix():
    fourbar = plants.get("fourbar")
    gamma = np.asarray(MATRIX)
    qs = [np.asarray(fourbar.q0) + 0.01 * k * np.array([1.0, -0.5, 0.2]) for k in range(5)]

    def drive(controller):
        controller.reset(fourbar, DT)
        out = []
        for k, q in enumerate(qs):
            z = np.zeros(3)
            m = controllers.Measurement(k * DT, q, np.asarray(fourbar.q0), z, z, z, z, z)
            out.append(controller.compute(m))
        return np.array(out)

    # rho = 0 is exactly ModelFree, rho > 0 adds -dt rho J^T J u (eq. 66) to -dt Gamma e
    assert np.array_equal(drive(ConstrainedModelFree(gamma, 0.0, 25.0, 10.0)), drive(ModelFree(gamma, 25.0, 10.0)))
    u0 = np.array([0.3, -0.2, 0.1])
    c = ConstrainedModelFree(gamma, 50.0, 25.0, 10.0, u0=u0)
    c.reset(fourbar, DT)
    q = np.asarray(fourbar.q0)
    z = np.zeros(3)
    target = q + np.array([0.01, 0.0, 0.0])
    u1 = c.compute(controllers.Measurement(0.0, q, target, z, z, z, z, z))
    jac = fourbar.constraint_model().jacobian(q)
    expected = u0 - DT * (gamma @ (25.0 * (q - target)) + 50.0 * jac.T @ (jac @ u0))
    assert np.allclose(u1, expected, rtol=0, atol=1e-14)
