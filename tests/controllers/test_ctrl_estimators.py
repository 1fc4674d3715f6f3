"""Estimators on a known signal (bounds and their reasons in conftest.TOL), causality and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import ESTIMATORS, Estimator, make_estimator
from controllers.testing import check_estimator

SETTLE = {"finite_difference": 0.01, "savgol": 0.05, "kalman": 0.1, "levant": 0.5}  # s; see TOL


def _errors(out, sine, name):
    s = sine.t >= SETTLE[name]
    return out[s, 0] - sine.qd[s], out[s, 1] - sine.qdd[s]


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_conformance(name):
    check_estimator(make_estimator(name))


def test_ideal_passes_truth_through(run_estimator, sine):
    out = run_estimator(make_estimator("ideal"), sine.t, sine.noisy, sine.qd, sine.qdd)
    assert np.array_equal(out[:, 0], sine.qd) and np.array_equal(out[:, 1], sine.qdd)


def test_finite_difference_at_rest_reads_zero(meas):
    est = make_estimator("finite_difference")
    est.reset(3, 1e-3, [0.1, 0.2, 0.3])
    for k in range(3):
        qd, qdd = est.update(meas(k * 1e-3, [0.1, 0.2, 0.3]))
        assert np.all(qd == 0) and np.all(qdd == 0)


def test_finite_difference_clean(run_estimator, sine, tol):
    e1, e2 = _errors(run_estimator(make_estimator("finite_difference"), sine.t, sine.q), sine, "finite_difference")
    assert np.abs(e1).max() <= tol["fd_clean_qd"]
    assert np.abs(e2).max() <= tol["fd_clean_qdd"]


def test_finite_difference_noise_gain(run_estimator, sine, tol):
    _, e2 = _errors(run_estimator(make_estimator("finite_difference"), sine.t, sine.noisy), sine, "finite_difference")
    lo, hi = tol["fd_noise_rms_qdd"]
    assert lo <= np.sqrt(np.mean(e2**2)) <= hi


@pytest.mark.parametrize("name", ["savgol", "kalman", "levant"])
def test_clean(name, run_estimator, sine, tol):
    e1, e2 = _errors(run_estimator(make_estimator(name), sine.t, sine.q), sine, name)
    assert np.abs(e1).max() <= tol[f"{name}_clean_qd"]
    assert np.abs(e2).max() <= tol[f"{name}_clean_qdd"]


@pytest.mark.parametrize("name", ["savgol", "kalman", "levant"])
def test_noisy_beats_finite_difference(name, run_estimator, sine, tol):
    _, e2 = _errors(run_estimator(make_estimator(name), sine.t, sine.noisy), sine, name)
    _, e2_fd = _errors(run_estimator(make_estimator("finite_difference"), sine.t, sine.noisy), sine, name)
    rms, rms_fd = np.sqrt(np.mean(e2**2)), np.sqrt(np.mean(e2_fd**2))
    assert rms <= tol[f"{name}_noise_rms_qdd"]
    assert rms_fd / rms >= tol[f"{name}_gain_vs_fd"]


def test_levant_transient_then_converges(run_estimator, sine, tol):
    out = run_estimator(make_estimator("levant"), sine.t, sine.q)
    e2 = np.abs(out[:, 1] - sine.qdd)
    early = (sine.t >= 0.05) & (sine.t < 0.2)
    late = sine.t >= tol["levant_settle"]
    assert e2[early].max() > 10.0  # still converging (measured 31 rad/s^2): the transient is real
    assert e2[late].max() <= tol["levant_clean_qdd"]


def test_levant_needs_L_above_jerk(run_estimator, sine):
    # |q'''| = A w^3 = 124 rad/s^3 > L = 50: no convergence (measured q'' error 25 rad/s^2 after 1 s)
    out = run_estimator(make_estimator("levant", L=50.0), sine.t, sine.q)
    assert np.abs(out[sine.t >= 1.0, 1] - sine.qdd[sine.t >= 1.0]).max() > 10.0


def test_levant_interpolation_matters(run_estimator, sine):
    # holding q_k over the substeps acts like |q'| dt noise: measured 5.6 vs 0.41 rad/s^2
    e = {}
    for interp in (True, False):
        out = run_estimator(make_estimator("levant", interpolate=interp), sine.t, sine.q)
        e[interp] = np.abs(out[sine.t >= 1.0, 1] - sine.qdd[sine.t >= 1.0]).max()
    assert e[False] > 5 * e[True]


def test_savgol_exact_on_cubic(run_estimator):
    t = np.arange(100) * 1e-3
    q = 1.0 + 2.0 * t - 3.0 * t**2 + 4.0 * t**3
    est = make_estimator("savgol", window=9, order=3)
    est.reset(1, 1e-3, [1.0])
    from controllers.base import Measurement

    z = np.zeros(1)
    for k in range(t.size):
        qd, qdd = est.update(Measurement(t[k], np.array([q[k]]), z, z, z, z, z, z))
    assert qd[0] == pytest.approx(2.0 - 6.0 * t[-1] + 12.0 * t[-1] ** 2, abs=1e-9)
    assert qdd[0] == pytest.approx(-6.0 + 24.0 * t[-1], abs=1e-6)


@pytest.mark.parametrize("name", ["savgol", "kalman"])
def test_per_joint_independent(name, meas):
    # joints do not mix: a 2-joint run equals two 1-joint runs
    rng = np.random.default_rng(4)
    q = np.cumsum(rng.standard_normal((50, 2)) * 1e-3, axis=0)
    two, one = make_estimator(name), make_estimator(name)
    two.reset(2, 1e-3, [0.0, 0.0])
    outs = [two.update(meas(k * 1e-3, q[k]))[1] for k in range(50)]
    one.reset(1, 1e-3, [0.0])
    outs1 = [one.update(meas(k * 1e-3, q[k, 1:]))[1] for k in range(50)]
    assert np.allclose(np.array(outs)[:, 1], np.array(outs1)[:, 0], rtol=0, atol=1e-12)


def test_make_estimator_errors():
    with pytest.raises(ValueError, match="known estimators: finite_difference, ideal, kalman, levant, savgol"):
        make_estimator("butterworth")
    with pytest.raises(ValueError, match=r"'savgol' has no parameter\(s\) windw; valid params: window, order"):
        make_estimator("savgol", windw=11)
    with pytest.raises(ValueError, match="odd integer"):
        make_estimator("savgol", window=10)
    with pytest.raises(ValueError, match="order"):
        make_estimator("savgol", window=5, order=5)
    with pytest.raises(ValueError, match="L must be"):
        make_estimator("levant", L=-1.0)
    with pytest.raises(ValueError, match="jerk_psd"):
        make_estimator("kalman", jerk_psd=0.0)
    est = make_estimator("kalman")
    assert make_estimator(est) is est
    with pytest.raises(ValueError, match="already built"):
        make_estimator(est, noise_std=1.0)


def test_make_estimator_round_trips_describe():
    est = make_estimator("savgol", window=21, order=4)
    again = make_estimator(est.describe())
    assert again.describe() == {"name": "savgol", "window": 21, "order": 4}
    assert isinstance(again, Estimator)


def test_update_before_reset_and_shape_errors(meas):
    est = make_estimator("finite_difference")
    with pytest.raises(ValueError, match="before reset"):
        est.update(meas(0.0, [0.0]))
    est.reset(2, 1e-3, [0.0, 0.0])
    with pytest.raises(ValueError, match=r"shape \(3,\), expected \(2,\)"):
        est.update(meas(0.0, [0.0, 0.0, 0.0]))
