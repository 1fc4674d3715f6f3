"""The linearised discrete closed loop of the model-free controller (controllers.stability) against the engine-free
reference loop (Pinocchio ABA + semi-implicit Euler, control_dt = dt = 1 ms, controllers.testing.reference_loop).
The same predictions are confirmed on every engine in tests/run/test_runner_arms.py."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import controllers
import plants
from controllers import ControllerError, GammaWarning, ModelFree, closed_loop, gamma_best, gamma_bound, gamma_window
from controllers.base import Measurement
from controllers.estimators import make_estimator
from controllers.stability import estimator_model
from controllers.testing import reference_loop, step_reference

DT = 1e-3
KP, KD = 25.0, 10.0
LINEAR = ["ideal", "finite_difference", "savgol", "kalman"]

#: Bounds of this file, each measured (values in brackets).
TOL = {
    # the linear loop's response vs the nonlinear reference loop after a step of 1e-3 rad, relative to the step:
    # second order in the step [5.2e-6 pendulum3, 5.1e-6 kinova; savgol 1.9e-5 / 4.6e-5, kalman 1.9e-5 / 4.4e-5,
    # the kinova ones with a 6.5e-10 rad rounding floor: positions near 3 rad through 1/dt^2 coefficients]
    "linear_vs_nonlinear_rel": 1e-4,
    # doubling the step multiplies that deviation by 4 (second order) [3.98 .. 4.00 without the floor]
    "second_order": (3.5, 4.5),
    # the estimators' own outputs vs their linear models on a random signal: rounding only [< 1e-9 relative]
    "estimator_rel": 1e-9,
}


def _plant(name):
    return plants.get(name)


def _loop(plant, shape, estimator, **kw):
    return closed_loop(plant, DT, kp=KP, kd=KD, estimator=estimator, shape=shape, **kw)


def _quiet(plant, controller, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GammaWarning)
        return reference_loop(plant, controller, *args, **kw)


def _deviation(plant, loop, estimator, size):
    """max |linear - nonlinear| error (rad) after a step of ``size`` rad (a different size on every joint), at the
    best gain of ``loop``, from u0 = g(q0)."""
    target = np.asarray(plant.q0)
    s = loop.best()
    step = size * np.linspace(1.0, -1.0, plant.n)
    q0 = target - step
    ref = plant.reference()
    u0 = ref.gravity(q0)
    run = _quiet(
        plant.with_(q0=tuple(q0)),
        ModelFree(loop.gain(s), KP, KD, estimator=estimator, u0=u0),
        step_reference(target),
        0.5,
        DT,
    )
    linear = loop.response(s, q0 - target, u0 - ref.gravity(target), len(run.t) - 1)
    return float(np.abs(linear - (run.q - run.q_ref)).max())


#: savgol's 14 states per joint make the kinova's loop 102-dimensional; a 7-sample window keeps it at 54
SHORT_SAVGOL = {"name": "savgol", "window": 7, "order": 2}


@pytest.mark.parametrize(
    "name, estimator",
    [("pendulum3", e) for e in LINEAR]
    + [("kinova", e) for e in ("ideal", "finite_difference", SHORT_SAVGOL, "kalman")],
)
def test_the_linear_loop_is_the_nonlinear_loop_to_first_order(name, estimator):
    plant = _plant(name)
    loop = _loop(plant, "inertia", estimator)
    small, double = _deviation(plant, loop, estimator, 1e-3), _deviation(plant, loop, estimator, 2e-3)
    assert small / 1e-3 <= TOL["linear_vs_nonlinear_rel"], small
    low, high = TOL["second_order"]
    assert low <= double / small <= high, (small, double)


def _measurements(n, steps, seed=0):
    """Measurements as the loop builds them from a random smooth-ish state sequence starting at rest at 0."""
    rng = np.random.default_rng(seed)
    qd = np.cumsum(rng.standard_normal((steps, n)), axis=0) * 1e-2
    qd[0] = 0.0
    q = np.cumsum(qd, axis=0) * DT
    z = np.zeros(n)
    out = []
    for k in range(steps):
        qdd = (qd[k] - qd[k - 1]) / DT if k else z
        out.append(Measurement(k * DT, q[k], z, z, z, qd[k], qdd, z))
    return out, q, qd


@pytest.mark.parametrize(
    "estimator",
    [
        *LINEAR,
        {"name": "savgol", "window": 9, "order": 2},
        {"name": "kalman", "jerk_psd": [1e4, 1e6], "noise_std": 1e-4},
    ],
)
def test_estimator_linear_models_reproduce_the_estimators(estimator):
    n, steps = 2, 300
    est = make_estimator(estimator)
    a, b, c, d = estimator_model(est, n, DT)
    measurements, q, qd = _measurements(n, steps)
    est.reset(n, DT, np.zeros(n))
    z = np.zeros(a.shape[0])
    for k, m in enumerate(measurements):
        y = np.concatenate([q[k], qd[k]])
        predicted = c @ z + d @ y
        z = a @ z + b @ y
        qd_hat, qdd_hat = est.update(m)
        actual = np.concatenate([qd_hat, qdd_hat])
        assert np.allclose(
            predicted, actual, rtol=TOL["estimator_rel"], atol=TOL["estimator_rel"] * np.abs(actual).max()
        ), k


def test_upper_end_is_close_to_gamma_bound_and_confirmed_on_the_reference_loop(pendulum3):
    loop = _loop(pendulum3, None, "finite_difference")
    high = loop.upper()
    # the delay-only bound ignores kp, kd, gravity: the whole loop's upper end is 0.5 % lower [14.556 vs 14.629]
    assert 0.99 * gamma_bound(pendulum3, DT) < high < gamma_bound(pendulum3, DT)
    assert loop.spectral_radius(0.99 * high) < 1.0 < loop.spectral_radius(1.01 * high)
    step = step_reference([0.05, 0.0, 0.0])
    below = _quiet(pendulum3, ModelFree(0.97 * high, KP, KD), step, 1.0, DT)
    above = _quiet(pendulum3, ModelFree(1.03 * high, KP, KD), step, 1.0, DT, blowup=1e3)
    assert below.final_error() < 0.25 * 0.05  # measured 4.7e-3 rad (the slow modes decay at 2.4/s)
    assert len(above.t) < len(below.t)  # stopped: |tau| passed 1e3 N m (a Nyquist-rate oscillation that grows)


def test_lagging_estimators_shrink_the_scalar_window(pendulum3):
    # the model_free docstring's measurements, now predicted: savgol(15, 3) and kalman(1e4) have no stable scalar
    # gain on pendulum3 at 1 ms (they "no longer settle at gamma = 2"), kalman(jerk_psd = 1e7) "still works at 5"
    for estimator in ("savgol", "kalman"):
        with pytest.raises(ControllerError, match="no gain of this shape is stable"):
            _loop(pendulum3, None, estimator).upper()
    fast_kalman = {"name": "kalman", "jerk_psd": 1e7}
    loop = _loop(pendulum3, None, fast_kalman)
    assert loop.spectral_radius(5.0) < 1.0 < loop.spectral_radius(2.0)
    drifts = _quiet(pendulum3, ModelFree(2.0, KP, KD, estimator="savgol"), step_reference([0.05, 0.0, 0.0]), 1.5, DT)
    assert np.abs(drifts.q[-300:] - drifts.q_ref[-300:]).max() > 0.05  # rho(2) = 1.0025: grows past the step


def test_small_gains_are_unstable_on_the_undamped_pendulum(pendulum3):
    # the lower side is not only slow: at 0.1 x gamma_bound the loop grows by 0.15/s (the notes' "still oscillates
    # 0.2 rad after 5 s" at 0.1 of the bound is this slow growth)
    loop = _loop(pendulum3, None, "finite_difference")
    gamma = 0.1 * gamma_bound(pendulum3, DT)
    assert loop.spectral_radius(gamma) > 1.0
    run = _quiet(pendulum3, ModelFree(gamma, KP, KD), step_reference([0.01, 0.0, 0.0]), 6.0, DT)
    early, late = np.abs(run.q - run.q_ref)[500:2000].max(), np.abs(run.q - run.q_ref)[4500:].max()
    assert late > early


def test_the_lower_end_is_a_settling_requirement(pendulum3):
    # the lower end is where a step's response stops leaving reduction x step after settling_time; every engine
    # confirms it in tests/run/test_runner_arms.py
    settling, reduction = 2.0, 0.1
    loop = _loop(pendulum3, "inertia", "finite_difference")
    low, high = loop.window(settling, reduction)
    assert 0 < low < high
    assert (
        loop.settling_time(0.9 * low, reduction=reduction)
        > settling
        >= loop.settling_time(1.1 * low, reduction=reduction)
    )
    # the step's size does not matter, its direction does
    assert loop.lower(settling, reduction, step=[0.3, 0.3, 0.3]) == pytest.approx(low, rel=1e-5)
    assert loop.lower(settling, reduction, step=[0.3, 0.0, 0.0]) != pytest.approx(low, rel=1e-3)
    # decay_time is rho's view alone: how long the slowest mode takes to shrink by the factor
    assert loop.decay_time(low, reduction) == pytest.approx(DT * np.log(reduction) / np.log(loop.spectral_radius(low)))


def test_best_keeps_a_gain_margin(pendulum3):
    loop = _loop(pendulum3, "inertia", "finite_difference")
    high = loop.upper()
    best = loop.best()
    assert best * 2.0 <= high * (1 + 1e-9)
    # the plain argmin sits at the cliff: the slow modes speed up until the fast mode goes unstable
    assert loop.best(1.0) > 0.99 * high
    assert loop.spectral_radius(loop.best(1.0)) <= loop.spectral_radius(best)
    assert gamma_best(pendulum3, DT, kp=KP, kd=KD, estimator="finite_difference", shape="inertia") == best


def test_the_kinova_has_no_scalar_window_at_1ms():
    # its wrist (0.78 g m^2) caps a scalar gamma at 1.5, far too slow for the shoulder against gravity (the arm
    # at q0 falls away at 5.7 rad/s): the least unstable scalar gain still grows by 0.9/s
    kinova = _plant("kinova")
    loop = _loop(kinova, None, "finite_difference")
    with pytest.raises(ControllerError, match="no gain of this shape is stable"):
        loop.upper()
    # the inertia shape has a window
    low, high = gamma_window(
        kinova, DT, kp=KP, kd=KD, estimator="finite_difference", shape="inertia", settling_time=2.0, reduction=0.1
    )
    assert 0 < low < high


def test_spectral_radius_of_a_given_gain():
    pendulum3 = _plant("pendulum3")
    loop = _loop(pendulum3, [3.0, 2.0, 1.0], "ideal")
    assert controllers.spectral_radius(
        pendulum3, DT, [6.0, 4.0, 2.0], kp=KP, kd=KD, estimator="ideal"
    ) == pytest.approx(loop.spectral_radius(2.0), rel=1e-12)
    matrix = np.array([[3.0, 0.5, 0.0], [0.5, 2.0, 0.2], [0.0, 0.2, 1.0]])
    assert controllers.spectral_radius(pendulum3, DT, 2.0 * matrix, kp=KP, kd=KD, estimator="ideal") == pytest.approx(
        _loop(pendulum3, matrix, "ideal").spectral_radius(2.0), rel=1e-12
    )


class _Linear:
    """A user estimator with a linear model: the finite differences under another name."""

    name = "my_fd"

    def __init__(self):
        self._inner = make_estimator("finite_difference")

    def reset(self, n, dt, q0):
        self._inner.reset(n, dt, q0)

    def update(self, m):
        return self._inner.update(m)

    def describe(self):
        return {"name": self.name}

    def linear_model(self, n, dt):
        return estimator_model("finite_difference", n, dt)


def test_a_user_estimator_with_a_linear_model_is_used(pendulum3):
    mine = _loop(pendulum3, None, _Linear()).upper()
    assert mine == _loop(pendulum3, None, "finite_difference").upper()


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda p: _loop(p, None, "levant"), "estimator 'levant' is a nonlinear"),
        (lambda p: _loop(plants.get("fourbar"), None, "ideal"), "plant 'fourbar' has constraints"),
        (lambda p: _loop(p, "diagonal", "ideal"), "unknown gain shape 'diagonal'"),
        (lambda p: _loop(p, [1.0, 2.0], "ideal"), r"shape has shape \(2,\)"),
        (lambda p: closed_loop(p, 2.5e-3, kp=KP, kd=KD, dt=1e-3), "not a whole multiple"),
        (lambda p: _loop(p, None, "ideal").lower(0.0), "settling_time = 0.0 s"),
        (lambda p: _loop(p, None, "ideal").best(0.5), "margin = 0.5"),
        (lambda p: _loop(p, None, "ideal").lower(0.05, 1e-3), "no gain of this shape settles within 0.05 s"),
    ],
)
def test_what_cannot_be_predicted_is_a_one_line_error(pendulum3, make, match):
    with pytest.raises(ControllerError, match=match) as info:
        make(pendulum3)
    assert "\n" not in str(info.value)


def test_a_user_estimator_without_a_linear_model_is_refused(pendulum3):
    class Opaque(_Linear):
        name = "opaque"
        linear_model = None

    with pytest.raises(ControllerError, match="estimator 'opaque' has no linear model"):
        _loop(pendulum3, None, Opaque())
