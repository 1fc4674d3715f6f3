"""Shared fixtures and the one tolerance table of the controller tests.

Every bound below was measured (numbers in the comments: pendulum3 / a 1 Hz sine, dt = 1 ms, numpy 2.4,
scipy 1.17, pin 3.x) and is set with a margin of about 1.5-2x, so a real regression fails and rounding does
not. The test signal is q = A sin(w t), A = 0.5 rad, w = 2 pi rad/s, sampled at 1 ms for 3 s, with and
without seeded Gaussian noise of 1e-4 rad; errors are taken after each estimator's settle time.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

# An editable install made before controllers/__init__.py existed resolves `controllers` to an empty
# namespace package when the repo root is not on sys.path (plain `pytest`); rerunning `pip install -e .`
# fixes that, and until then the repo root goes first.
_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

import plants  # noqa: E402
from controllers.base import Measurement  # noqa: E402

DT = 1e-3  # s
A, W = 0.5, 2 * np.pi  # rad, rad/s
NOISE = 1e-4  # rad

#: name -> (value, reason). Units: rad/s for *_qd, rad/s^2 for *_qdd, s for settle, rad for errors.
TOL = {
    # finite differences: theory |q''| dt/2 = A w^2 dt/2 = 9.87e-3 on q', |q'''| dt = A w^3 dt = 0.124 on q''
    # (measured 9.87e-3 and 0.124: the bound is attained), plus O(dt^2) terms
    "fd_clean_qd": (1.02 * A * W**2 * DT / 2, "A w^2 dt/2 + O(dt^2)"),
    "fd_clean_qdd": (1.02 * A * W**3 * DT, "A w^3 dt + O(dt^2)"),
    # noise s: rms sqrt(2) s/dt = 0.141 on q' (measured 0.143), sqrt(6) s/dt^2 = 245 on q'' (measured 247)
    "fd_noise_rms_qdd": (
        (0.9 * np.sqrt(6) * NOISE / DT**2, 1.1 * np.sqrt(6) * NOISE / DT**2),
        "sqrt(6) s / dt^2 +-10 %",
    ),
    # savgol(15, 3): clean 2.31e-5 / 0.016, noisy rms q'' 18.0 (theory: 1e-4 * ||c2|| = 17.8)
    "savgol_clean_qd": (5e-5, "measured 2.3e-5: 4th-derivative bias of an end-point cubic fit"),
    "savgol_clean_qdd": (0.03, "measured 0.016"),
    "savgol_noise_rms_qdd": (22.0, "measured 18.0, theory 17.8"),
    # kalman(jerk_psd=1e4, noise_std=1e-4): clean 2.1e-3 / 0.73 (lag), noisy rms q'' 3.28
    "kalman_clean_qd": (4e-3, "measured 2.1e-3: lag of the steady-state filter"),
    "kalman_clean_qdd": (1.2, "measured 0.73"),
    "kalman_noise_rms_qdd": (5.0, "measured 3.28"),
    # levant(L=200, 10 substeps, interpolated input): converges between 0.2 s and 0.5 s from a 3.14 rad/s
    # initial velocity error; then clean 3.3e-3 / 0.41, noisy rms q'' 1.61
    "levant_settle": (0.5, "measured: errors still 1.05 / 15.6 over [0.2, 0.5) s, converged after 0.5 s"),
    "levant_clean_qd": (7e-3, "measured 3.3e-3"),
    "levant_clean_qdd": (0.8, "measured 0.41"),
    "levant_noise_rms_qdd": (2.5, "measured 1.61"),
    # noisy q'' rms ratios vs finite differences (247): savgol 13.7x, kalman 75x, levant 150x
    "savgol_gain_vs_fd": (10.0, "measured 13.7x"),
    "kalman_gain_vs_fd": (50.0, "measured 75x"),
    "levant_gain_vs_fd": (100.0, "measured 150x"),
    # FD vs ideal in a semi-implicit-Euler loop: equal up to rounding (measured 9e-13 N m)
    "fd_equals_ideal_tau": (1e-9, "semi-implicit Euler makes backward differences exact; measured 9e-13 N m"),
    # gamma_bound(pendulum3, 1 ms) at q = 0: 2 / (1e-3 * 136.714) = 14.629
    "gamma_bound_pendulum3": (14.629, "lambda_max(M(0)^-1) = 136.714 for pendulum3"),
    # computed torque kp = 100, kd = 20 is critically damped (w = 10 rad/s): e(t) = 0.5 (1 + 10 t) e^-10t,
    # 2.50e-4 rad at 1 s; the discrete loop's one-tick delay gives 2.75e-4 (+10 %)
    "ct_error_1s_rel": (0.2, "measured +10 % vs the continuous-time solution"),
    "ct_final_2s": (1e-6, "measured 3.4e-8 rad; continuous theory 2.2e-8"),
    # model-free at 0.75 gamma_bound, kp = 25, kd = 10: final error 9.9e-6 rad after 5 s (brief: < 1e-3)
    "mf_final_5s": (1e-4, "measured 9.9e-6 rad"),
    "mf_final_5s_noisy": (1e-3, "measured 1.3e-4 rad with 1e-4 rad noise and finite differences"),
}


@pytest.fixture(scope="session")
def tol():
    return {k: v[0] for k, v in TOL.items()}


@pytest.fixture(scope="session")
def pendulum3():
    return plants.get("pendulum3")


@pytest.fixture(scope="session")
def sine():
    t = np.arange(int(round(3.0 / DT)) + 1) * DT
    q = A * np.sin(W * t)
    noisy = q + NOISE * np.random.default_rng(0).standard_normal(t.size)
    return SimpleNamespace(t=t, q=q, qd=A * W * np.cos(W * t), qdd=-A * W**2 * np.sin(W * t), noisy=noisy, dt=DT)


def measurement(t: float, q, qd=None, qdd=None) -> Measurement:
    q = np.atleast_1d(np.asarray(q, dtype=float))
    z = np.zeros_like(q)
    qd = z if qd is None else np.atleast_1d(np.asarray(qd, dtype=float))
    qdd = z if qdd is None else np.atleast_1d(np.asarray(qdd, dtype=float))
    return Measurement(t, q, z, z, z, qd, qdd, z)


@pytest.fixture(scope="session")
def run_estimator():
    """run(estimator, t, q, qd_true=None, qdd_true=None) -> (N, 2) array of (qd_hat, qdd_hat), 1 joint."""

    def run(est, t, q, qd_true=None, qdd_true=None):
        est.reset(1, t[1] - t[0], [q[0] * 0.0])
        out = np.empty((t.size, 2))
        for k in range(t.size):
            m = measurement(
                t[k], q[k], None if qd_true is None else qd_true[k], None if qdd_true is None else qdd_true[k]
            )
            a, b = est.update(m)
            out[k] = a[0], b[0]
        return out

    return run


@pytest.fixture(scope="session")
def meas():
    """measurement(t, q, qd=None, qdd=None) -> Measurement with zero reference and torque."""
    return measurement
