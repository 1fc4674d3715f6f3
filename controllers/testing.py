"""Conformance checks for controllers and estimators, and an engine-free reference closed loop.

Authors of a new controller or estimator call these from their own tests::

    from controllers.testing import check_controller
    def test_conforms():
        check_controller(MyController(...), plants.get("pendulum3"))

:func:`reference_loop` simulates a plant with its Pinocchio reference model (semi-implicit Euler,
``ReferenceDynamics.step_euler``) and builds the :class:`Measurement` objects the harness would; it is
for unit tests of controllers, not a substitute for the engines.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from controllers.base import Controller, Estimator, Measurement

if TYPE_CHECKING:
    from plants import Plant

Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def step_reference(q_final) -> Reference:
    """A constant reference (q_ref, 0, 0): a step at t = 0 from the plant's initial state."""
    q_final = np.asarray(q_final, dtype=float)
    zero = np.zeros_like(q_final)
    return lambda t: (q_final, zero, zero)


@dataclass(frozen=True)
class LoopResult:
    """Arrays sampled at the control ticks: t (N,), q, qd, q_ref, tau (N, n); tau is the applied torque."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    tau: np.ndarray

    def iae(self) -> float:
        """Integrated absolute position error, sum over joints, rad s (``harness.metrics.integrated_absolute_error``,
        the definition every report uses)."""
        from harness.metrics import integrated_absolute_error

        return float(integrated_absolute_error(self.t, self.q - self.q_ref).sum())

    def final_error(self) -> float:
        """max |q - q_ref| at the last tick, rad."""
        return float(np.max(np.abs(self.q[-1] - self.q_ref[-1])))


def reference_loop(
    plant: "Plant",
    controller: Controller,
    reference: Reference,
    duration: float,
    dt: float = 1e-3,
    *,
    torque_limits=None,
    noise_std: float = 0.0,
    seed: int = 0,
    q0=None,
    qd0=None,
    blowup: float = 1e6,
) -> LoopResult:
    """Run ``controller`` on the reference dynamics, control_dt == dt, for ``duration`` s.

    torque_limits: None, ``"plant"`` (the plant's limits) or (n,) N m; torques are clipped to them.
    noise_std: std of seeded Gaussian noise on the measured q, rad. Stops early (arrays truncated) once
    |q| or |tau| exceeds ``blowup``, or a value is not finite.
    """
    ref = plant.reference()
    n = plant.n
    if isinstance(torque_limits, str):
        torque_limits = plant.torque_limits
    lim = None if torque_limits is None else np.asarray(torque_limits, dtype=float)
    rng = np.random.default_rng(seed)
    q = np.array(plant.q0 if q0 is None else q0, dtype=float)
    if qd0 is None:
        qd0 = plant.qd0 if len(plant.qd0) else np.zeros(n)
    qd = np.array(qd0, dtype=float)
    controller.reset(plant, dt)
    steps = int(round(duration / dt)) + 1
    ts, qs, qds, refs, taus = [], [], [], [], []
    qd_prev = None
    tau_applied = np.zeros(n)
    for k in range(steps):
        t = k * dt
        q_ref, qd_ref, qdd_ref = reference(t)
        qdd_true = np.zeros(n) if qd_prev is None else (qd - qd_prev) / dt
        q_meas = q + noise_std * rng.standard_normal(n) if noise_std else q.copy()
        m = Measurement(t, q_meas, q_ref, qd_ref, qdd_ref, qd.copy(), qdd_true, tau_applied.copy())
        tau = np.asarray(controller.compute(m), dtype=float)
        if lim is not None:
            tau = np.clip(tau, -lim, lim)
        ts.append(t), qs.append(q.copy()), qds.append(qd.copy()), refs.append(np.array(q_ref)), taus.append(tau)
        if not (np.all(np.isfinite(tau)) and np.max(np.abs(q)) < blowup and np.max(np.abs(tau)) < blowup):
            break
        qd_prev = qd
        q, qd = ref.step_euler(q, qd, tau, dt)
        tau_applied = tau
    return LoopResult(np.array(ts), np.array(qs), np.array(qds), np.array(refs), np.array(taus))


def _measurement(t: float, q, qd=None, qdd=None) -> Measurement:
    q = np.asarray(q, dtype=float)
    z = np.zeros_like(q)
    return Measurement(t, q, z, z, z, z if qd is None else np.asarray(qd, float), z if qdd is None else np.asarray(qdd, float), z)


def check_estimator(estimator: Estimator, n: int = 2, dt: float = 1e-3, steps: int = 200) -> None:
    """Protocol, shapes, JSON-friendly describe(), reset determinism and causality on a seeded signal."""
    assert isinstance(estimator, Estimator), f"{estimator!r} does not implement the Estimator protocol"
    assert isinstance(estimator.name, str) and estimator.name
    d = estimator.describe()
    assert d["name"] == estimator.name
    json.dumps(d)
    rng = np.random.default_rng(1)
    t = np.arange(steps) * dt
    q = np.sin(np.outer(t, np.arange(1, n + 1))) + 1e-4 * rng.standard_normal((steps, n))

    def run(signal):
        estimator.reset(n, dt, signal[0])
        out = []
        for k in range(steps):
            qd, qdd = estimator.update(_measurement(t[k], signal[k], np.cos(t[k]) * np.ones(n), np.zeros(n)))
            assert np.shape(qd) == (n,) and np.shape(qdd) == (n,), f"{estimator.name}: output shapes {np.shape(qd)}, {np.shape(qdd)}"
            out.append(np.concatenate([qd, qdd]))
        return np.array(out)

    a, b = run(q), run(q)
    assert np.array_equal(a, b), f"{estimator.name}: two runs after reset differ"
    changed = q.copy()
    changed[steps // 2 :] += 0.1
    c = run(changed)
    assert np.array_equal(a[: steps // 2], c[: steps // 2]), f"{estimator.name}: output depends on future samples"


def check_controller(controller: Controller, plant: "Plant", duration: float = 0.2, dt: float = 1e-3) -> None:
    """Protocol, name, JSON-friendly describe(), output shape, and identical reruns after reset."""
    assert isinstance(controller, Controller), f"{controller!r} does not implement the Controller protocol"
    assert isinstance(controller.name, str) and controller.name
    d = controller.describe()
    assert d["name"] == controller.name
    json.dumps(d)
    target = np.asarray(plant.q0, dtype=float) + 0.1
    a = reference_loop(plant, controller, step_reference(target), duration, dt, noise_std=1e-4, seed=3)
    b = reference_loop(plant, controller, step_reference(target), duration, dt, noise_std=1e-4, seed=3)
    assert a.tau.shape == (len(a.t), plant.n)
    assert np.array_equal(a.tau, b.tau), f"{controller.name}: two runs after reset differ"
