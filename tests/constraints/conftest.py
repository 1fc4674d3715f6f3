"""Fixtures and the one tolerance table of the constraint tests.

Measured with mujoco 4.0.1, pybullet 3.2.7, dartpy 6.20.0, pin 4.1.0 on the 2-core test machine, with the
engines' default constraint settings (MuJoCo solref (2 dt, 1), solimp (0.99, 0.999, 0.001, 0.5, 2),
tolerance 1e-12; PyBullet erp 0.8 per constraint and global, maxForce 1e8, 200 solver iterations;
DART DynamicJointConstraint ERP 0.8 (the class of its BallJointConstraint pin; the numbers before that fix,
when ERP stayed at DART's default 0.01, are kept in brackets). The closed loop is
ConstrainedModelFree(gamma = 0.5 gamma_bound(pendulum3, 1 ms) = 7.31, rho, kp = 25, kd = 10), finite differences,
no torque limits, control_dt = dt.
"""

from __future__ import annotations

import numpy as np
import pytest

import controllers
import plants
from controllers.base import Measurement

DURATION = 5.0  # s
KP, KD = 25.0, 10.0
RHO = 50.0  # 1/s per unit of Phi: P_Phi u decays with time constant 1 / (rho lambda(Phi)), 13-40 ms here

#: name -> (value, reason)
TOL = {
    # 5 s step runs at dt = 1 ms, max over the run of ||phi(q)||. Measured fourbar (m): MuJoCo 1.96e-7,
    # PyBullet 1.8e-8, DART 1.9e-8 [1.23e-6]; pendulum3_coupled (rad): MuJoCo 6.7e-6, PyBullet 9.4e-10,
    # DART 1.2e-3 (xfail: its CouplerConstraint, see test_constraint_engines.py).
    "violation_fourbar": (1e-5, "the issue's bound, m"),
    "violation_coupled": (1e-5, "the issue's bound, rad"),
    # halving dt: fourbar MuJoCo 1.96e-7 -> 4.9e-8, PyBullet 1.8e-8 -> 4.4e-9, DART 1.9e-8 -> 4.7e-9;
    # coupled MuJoCo 6.7e-6 -> 1.7e-6, PyBullet 9.4e-10 -> 4.7e-10 (about dt^2, PyBullet dt).
    "dt_shrink_factor": (0.75, "violation at dt/2 must be below 0.75 x the violation at dt (measured 0.25-0.5)"),
    # fourbar step, 5 s: pairwise max |q_a - q_b| MuJoCo-PyBullet 6.0e-7, MuJoCo-DART 6.0e-7,
    # PyBullet-DART 2.4e-9 [3.0e-6] rad: what is left is MuJoCo's soft pin (solref 2 dt), which holds a
    # 6e-7 rad offset under load; each engine vs the exact constrained reference (KKT + semi-implicit
    # Euler, no drift correction: its own ||phi|| reaches 5.4e-6 m) 1.29e-5 .. 1.34e-5 rad.
    "cross_engine": (2e-6, "measured <= 6.0e-7 rad (MuJoCo's soft pin); the brief's bar is 1e-3"),
    "vs_reference": (5e-5, "measured <= 1.34e-5 rad, dominated by the reference's own drift"),
    # rho study (fourbar step, 5 s, no noise): ||P_Phi u|| peak 0.339 N m at 0.24 s; final 0.0824 (rho = 0,
    # 24 % of the peak, flat from 1.25 s on); rho = 50: peak 0.201, final 2e-5 (MuJoCo) / 4e-8 (PyBullet, DART)
    "rho0_final_over_peak_min": (0.1, "measured 0.24-0.25 on every engine: the transient's residue stays"),
    "rho_final_over_peak_max": (1e-3, "measured 1e-4 (MuJoCo), 2e-7 (PyBullet, DART)"),
    # IAE (sum over joints, rad s): rho = 0: 0.1282, rho = 50: 0.1284 on every engine (+0.16 %)
    "iae_ratio": (1.02, "rho changes the tracking error by 0.16 %"),
    # noise 1e-5 rad, ideal estimator (noise enters through kp only, so it integrates): noise-induced
    # ||P_Phi u|| change at 5 s, seeds 0..2 on MuJoCo: rho = 0: 7.8e-5, 1.7e-4, 2.1e-4 N m;
    # rho = 50: 4.6e-6, 9.6e-6, 9.2e-6 N m (ratio 17, 18, 23)
    "noise_rho_ratio_min": (4.0, "measured 17-23x less constraint-space drift with rho = 50"),
    "noise_rho_bound": (5e-5, "measured <= 1e-5 N m with rho = 50"),
    # pure-Pinocchio checks of plants.constraints.ConstraintModel
    "fd_jacobian": (1e-7, "central differences, h = 1e-6"),
    "fd_psi": (1e-6, "central differences of J q' along q', h = 1e-6"),
    "kkt": (1e-12, "J q'' + psi = 0 from the KKT solve"),
    "project": (1e-12, "Gauss-Newton tolerance"),
}


@pytest.fixture(scope="session")
def ctol():
    return {k: v[0] for k, v in TOL.items()}


@pytest.fixture(scope="session")
def gamma():
    """0.5 x the unconstrained pendulum3's discrete-time bound at 1 ms (14.63 -> 7.31)."""
    return 0.5 * controllers.gamma_bound(plants.get("pendulum3"), 1e-3)


@pytest.fixture(scope="session")
def fourbar():
    return plants.get("fourbar")


@pytest.fixture(scope="session")
def fourbar_target(fourbar):
    return fourbar.project(np.array(fourbar.q0) + [0.3, 0.0, 0.0])


def _controller(gamma: float, rho: float = RHO, estimator: str = "finite_difference"):
    from controllers.constrained_model_free import ConstrainedModelFree

    return ConstrainedModelFree(gamma, rho, KP, KD, estimator=estimator)


def _reference_run(plant, ctrl, q_ref, duration: float, dt: float):
    """The exact constrained closed loop: the same controller on ``ConstraintModel.step_euler`` (KKT,
    semi-implicit Euler, no drift correction), with the harness loop's measurement conventions.
    Returns q (K+1, n)."""
    model = plant.constraint_model()
    n = plant.n
    q, qd = np.array(plant.q0, dtype=float), np.array(plant.qd0, dtype=float)
    ctrl.reset(plant, dt)
    qd_prev, tau_prev, zeros = qd.copy(), np.zeros(n), np.zeros(n)
    ticks = int(round(duration / dt))
    out = np.empty((ticks + 1, n))
    target = np.asarray(q_ref, dtype=float)
    for k in range(ticks + 1):
        out[k] = q
        if k == ticks:
            break
        m = Measurement(k * dt, q, target, zeros, zeros, qd, (qd - qd_prev) / dt if k else zeros, tau_prev)
        tau = ctrl.compute(m)
        qd_prev, tau_prev = qd, tau
        q, qd = model.step_euler(q, qd, tau, dt)
    return out


def _constraint_torque(plant, trajectory) -> np.ndarray:
    """P_Phi tau per tick (K, n) in N m: the applied torque's component the constraint absorbs."""
    model = plant.constraint_model()
    ticks = len(trajectory.t) - 1
    return np.array([model.projector_phi(trajectory.q[k]) @ trajectory.tau[k] for k in range(ticks)])


@pytest.fixture(scope="session")
def cmf(gamma):
    """cmf(rho=RHO, estimator="finite_difference") -> ConstrainedModelFree(gamma, rho, KP, KD)."""
    return lambda rho=RHO, estimator="finite_difference": _controller(gamma, rho, estimator)


@pytest.fixture(scope="session")
def reference_run():
    return _reference_run


@pytest.fixture(scope="session")
def constraint_torque():
    return _constraint_torque
