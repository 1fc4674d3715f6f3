"""Controllers against a pure-Pinocchio closed loop: pendulum3 stepped by ReferenceDynamics.step_euler at
dt = control_dt = 1 ms (controllers.testing.reference_loop). Bounds and reasons in conftest.TOL."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from controllers import PD, ComputedTorque, GammaWarning, ModelFree, gamma_bound, gamma_bound_over
from controllers.testing import reference_loop, step_reference

STEP = step_reference([0.5, 0.0, 0.0])  # 0.5 rad step of joint 1 from rest at q = 0
DT = 1e-3


def _mf(gamma, **kw):
    return ModelFree(gamma, 25.0, 10.0, **kw)


def _loop(plant, controller, *args, **kw):
    """reference_loop without the GammaWarning that reset raises above the bound (tested separately)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GammaWarning)
        return reference_loop(plant, controller, *args, **kw)


def test_gamma_bound_pendulum3(pendulum3, tol):
    assert gamma_bound(pendulum3, DT) == pytest.approx(tol["gamma_bound_pendulum3"], rel=1e-4)
    # halving the period doubles the bound; the bound depends on q, the minimum over a set is the smallest
    assert gamma_bound(pendulum3, DT / 2) == pytest.approx(2 * gamma_bound(pendulum3, DT))
    qs = np.array([[0.0, 0.0, 0.0], [0.0, 1.5, 1.5], [0.5, -1.0, 2.0]])
    per_q = [gamma_bound(pendulum3, DT, q) for q in qs]
    assert gamma_bound_over(pendulum3, DT, qs) == min(per_q)
    assert len(set(np.round(per_q, 6))) == 3


def test_computed_torque_step(pendulum3, tol):
    r = reference_loop(pendulum3, ComputedTorque(100.0, 20.0), STEP, 2.0, DT)
    # critically damped at 10 rad/s: e(t) = 0.5 (1 + 10 t) exp(-10 t)
    e1 = np.abs(r.q[1000] - r.q_ref[1000]).max()
    assert e1 == pytest.approx(0.5 * 11.0 * np.exp(-10.0), rel=tol["ct_error_1s_rel"])
    assert r.final_error() <= tol["ct_final_2s"]


@pytest.mark.parametrize("cls", ["computed_torque", "model_free"])
def test_finite_difference_equals_ideal(cls, pendulum3, tol):
    make = (
        (lambda est: ComputedTorque(25.0, 10.0, estimator=est))
        if cls == "computed_torque"
        else (lambda est: _mf(10.0, estimator=est))
    )
    a = reference_loop(pendulum3, make("ideal"), STEP, 1.0, DT)
    b = reference_loop(pendulum3, make("finite_difference"), STEP, 1.0, DT)
    assert np.abs(a.tau - b.tau).max() <= tol["fd_equals_ideal_tau"]


def test_model_free_converges_below_bound(pendulum3, tol):
    g = 0.75 * gamma_bound(pendulum3, DT)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GammaWarning)  # below the bound: no warning
        r = reference_loop(pendulum3, ModelFree(g, 25.0, 10.0), STEP, 5.0, DT)
    assert r.final_error() <= tol["mf_final_5s"]


def test_model_free_converges_with_noise(pendulum3, tol):
    g = 0.75 * gamma_bound(pendulum3, DT)
    r = reference_loop(pendulum3, ModelFree(g, 25.0, 10.0), STEP, 5.0, DT, noise_std=1e-4, seed=0)
    assert r.final_error() <= tol["mf_final_5s_noisy"]


def test_model_free_diverges_above_bound(pendulum3):
    g = 3.0 * gamma_bound(pendulum3, DT)
    with pytest.warns(GammaWarning, match=r"gamma_bound = 14\.63"):
        c = ModelFree(g, 25.0, 10.0)
        r = reference_loop(pendulum3, c, STEP, 1.0, DT, blowup=1e3)
    # measured: |q| passes 1e3 within 14 ticks (an oscillation at the Nyquist rate of the fast mode)
    assert len(r.t) < 100
    assert np.abs(r.q).max() > 1e3 or np.abs(r.tau).max() > 1e3


def test_model_free_bound_is_sharp(pendulum3):
    # measured: 0.95 x bound -> 1.8e-5 rad error in the last second; 1.05 x -> 0.56 rad (no convergence)
    gb = gamma_bound(pendulum3, DT)
    below = _loop(pendulum3, _mf(0.95 * gb), STEP, 5.0, DT)
    above = _loop(pendulum3, _mf(1.05 * gb), STEP, 5.0, DT)
    assert np.abs(below.q[-1000:] - below.q_ref[-1000:]).max() < 1e-4
    assert np.abs(above.q[-1000:] - above.q_ref[-1000:]).max() > 0.1


def test_larger_gamma_lowers_error(pendulum3):
    # measured IAE (rad s): 0.949, 0.451, 0.260, 0.237 at gamma = 2, 5, 10, 14.5; computed torque 0.200
    gb = gamma_bound(pendulum3, DT)
    iae = [reference_loop(pendulum3, _mf(f * gb), STEP, 5.0, DT).iae() for f in (0.15, 0.35, 0.7, 0.99)]
    assert all(a > b for a, b in zip(iae, iae[1:]))
    ct = reference_loop(pendulum3, ComputedTorque(25.0, 10.0), STEP, 5.0, DT).iae()
    assert ct < iae[-1]  # without torque limits the exact model wins


def test_torque_limits_favour_model_free(pendulum3):
    # torque limits (8, 4, 1.5) N m: measured IAE computed torque 0.444, model-free at 0.75 x bound 0.2545
    # (43 % lower). The advantage depends strongly on gamma: -26 % (worse) at 6, 0 % at 7, 20 % at 8,
    # 39 % at 10, 47 % at 14.5; the engines note's "about 20 % lower" matches gamma ~ 8.
    gb = gamma_bound(pendulum3, DT)
    ct = reference_loop(pendulum3, ComputedTorque(25.0, 10.0), STEP, 5.0, DT, torque_limits="plant").iae()
    mf = reference_loop(pendulum3, _mf(0.75 * gb), STEP, 5.0, DT, torque_limits="plant").iae()
    assert mf < 0.7 * ct


def test_anti_windup_helps_under_limits(pendulum3):
    # gamma = 5 with limits: measured IAE 0.651 (plain) vs 0.417 (anti_windup); identical without limits
    plain = reference_loop(pendulum3, _mf(5.0), STEP, 5.0, DT, torque_limits="plant")
    aw = reference_loop(pendulum3, _mf(5.0, anti_windup=True), STEP, 5.0, DT, torque_limits="plant")
    assert aw.iae() < 0.8 * plain.iae()
    free_a = reference_loop(pendulum3, _mf(5.0), STEP, 1.0, DT)
    free_b = reference_loop(pendulum3, _mf(5.0, anti_windup=True), STEP, 1.0, DT)
    assert np.array_equal(free_a.tau, free_b.tau)


def test_model_free_uses_no_model(pendulum3, monkeypatch, meas):
    # compute() must not touch the reference model (reset's gamma check may)
    c = _mf(5.0)
    c.reset(pendulum3, DT)
    ref = pendulum3.reference()
    for attr in ("mass_matrix", "bias", "gravity", "coriolis", "inverse_dynamics", "forward_dynamics"):
        monkeypatch.setattr(ref, attr, lambda *a, **k: (_ for _ in ()).throw(AssertionError("model used")))
    for k in range(5):
        c.compute(meas(k * DT, [0.01 * k, 0.0, 0.0]))


def test_model_free_first_tick(pendulum3, meas):
    # at rest with q0 history (q''_hat = 0): u1 = u0 - gamma dt (0 - k), k = -kp (q - q_ref) = +12.5
    c = ModelFree(4.0, 25.0, 10.0, u0=[1.0, 2.0, 3.0])
    c.reset(pendulum3, DT)
    m = meas(0.0, [0.0, 0.0, 0.0])
    m = type(m)(0.0, m.q, np.array([0.5, 0.0, 0.0]), m.qd_ref, m.qdd_ref, m.qd_true, m.qdd_true, m.tau_applied)
    u = c.compute(m)
    assert np.allclose(u, [1.0 + 4.0 * DT * 25.0 * 0.5, 2.0, 3.0], rtol=0, atol=1e-12)


def test_pd_gravity_compensation(pendulum3):
    # hanging pendulum: gravity compensation removes the steady-state error that plain PD keeps
    # (measured after 5 s with kp = 20 N m/rad, kd = 5 N m s/rad: 0.197 rad plain, 1.6e-4 rad compensated)
    plain = reference_loop(pendulum3, PD(20.0, 5.0), STEP, 5.0, DT)
    comp = reference_loop(pendulum3, PD(20.0, 5.0, gravity_compensation=True), STEP, 5.0, DT)
    assert plain.final_error() > 0.1
    assert comp.final_error() < 1e-3


def test_pd_law(pendulum3, meas):
    c = PD([1.0, 2.0, 3.0], 0.5)
    c.reset(pendulum3, DT)
    m = meas(0.0, [0.1, 0.2, 0.3], qd=[1.0, 1.0, 1.0])
    assert np.allclose(c.compute(m), [-0.1 - 0.5, -0.4 - 0.5, -0.9 - 0.5])
