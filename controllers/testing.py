"""Conformance checks for controllers and estimators, and an engine-free reference closed loop.

Authors of a new controller or estimator call these from their own tests::

    from controllers.testing import check_controller
    def test_conforms():
        check_controller(MyController(...), plants.get("pendulum3"))

    def test_batch_form():  # a controller with a vectorised ``batch`` form (controllers.batch)
        check_batch(lambda: [MyController(gain=g) for g in (1.0, 2.0, 3.0)], plants.get("pendulum3"))

:func:`reference_loop` simulates a plant with its Pinocchio reference model (semi-implicit Euler,
``ReferenceDynamics.step_euler``) and builds the :class:`Measurement` objects the harness would; it is
for unit tests of controllers, not a substitute for the engines.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from controllers.base import BatchMeasurement, Controller, Estimator, Measurement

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
        """Integrated absolute position error, sum over joints, rad s
        (``harness.verdict.metrics.integrated_absolute_error``,
        the definition every report uses)."""
        from harness.verdict.metrics import integrated_absolute_error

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
    return Measurement(
        t, q, z, z, z, z if qd is None else np.asarray(qd, float), z if qdd is None else np.asarray(qdd, float), z
    )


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
            assert np.shape(qd) == (n,) and np.shape(qdd) == (n,), (
                f"{estimator.name}: output shapes {np.shape(qd)}, {np.shape(qdd)}"
            )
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


def _walk(size: int, n: int, ticks: int, q0, seed: int) -> list[BatchMeasurement]:
    """Seeded measurements of ``size`` cases: a random walk of q around q0 and random true velocities,
    accelerations and applied torques (every field the loop fills)."""
    rng = np.random.default_rng(seed)
    q = np.asarray(q0, dtype=float) + np.cumsum(rng.normal(0.0, 2e-3, (ticks, size, n)), axis=0)
    target = np.asarray(q0, dtype=float) + 0.3
    out = []
    for k in range(ticks):
        ref = np.broadcast_to(target + 0.1 * np.sin(k * 1e-2), (size, n)).copy()
        out.append(
            BatchMeasurement(
                t=k * 1e-3,
                q=q[k],
                q_ref=ref,
                qd_ref=np.full((size, n), 0.1),
                qdd_ref=np.full((size, n), -0.2),
                qd_true=rng.normal(size=(size, n)),
                qdd_true=rng.normal(size=(size, n)),
                tau_applied=rng.normal(size=(size, n)),
            )
        )
    return out


def check_batch(
    make: Callable[[], list], plant: "Plant", control_dt: float = 1e-3, ticks: int = 200, seed: int = 0
) -> list[str]:
    """The batch contract of :class:`controllers.base.BatchController`: ``make()`` returns B fresh controllers
    (any parameters); one set runs case by case through each instance's own ``compute``, another as one batch
    (``controllers.batch.batch_controllers``). At every tick row i must equal instance i's torque bit for bit,
    also after ``keep`` drops every other case halfway. Engine-free: the measurements are a seeded random walk
    around ``plant.q0``. Returns the per-case paths ("vectorised" / "per-case")."""
    from controllers.batch import batch_controllers

    scalar, batched = make(), make()
    assert len(scalar) == len(batched) >= 1, "make() must return the same number of controllers each call"
    for controller in scalar + batched:
        controller.reset(plant, control_dt)
    batch = batch_controllers(batched)
    paths = list(batch.paths)
    rows = np.arange(len(scalar))
    for k, measurement in enumerate(_walk(len(scalar), plant.n, ticks, plant.q0, seed)):
        if k == ticks // 2 and len(rows) > 1:
            kept = np.arange(0, len(rows), 2)
            batch.keep(kept)
            rows = rows[kept]
        measurement = measurement.take(rows)
        got = np.asarray(batch.compute(measurement))
        assert got.shape == (len(rows), plant.n), f"batch returned shape {got.shape} for {len(rows)} cases"
        for position, case in enumerate(rows):
            want = np.asarray(scalar[case].compute(measurement.row(position)), dtype=float)
            assert np.array_equal(got[position], want, equal_nan=True), (
                f"{scalar[case]!r} at tick {k}: batched {got[position].tolist()} != own {want.tolist()}"
            )
    return paths


def check_batch_estimator(
    make: Callable[[], list], n: int = 3, dt: float = 1e-3, ticks: int = 200, seed: int = 0
) -> list[str]:
    """:func:`check_batch` for estimators (``controllers.batch.batch_estimators``): (qd_hat, qdd_hat) of every
    row bit-identical to each instance's own ``update``, also after ``keep``."""
    from controllers.batch import batch_estimators

    scalar, batched = make(), make()
    assert len(scalar) == len(batched) >= 1, "make() must return the same number of estimators each call"
    q0 = np.linspace(-0.5, 0.5, n)
    for estimator in scalar + batched:
        estimator.reset(n, dt, q0)
    batch = batch_estimators(batched)
    paths = list(batch.paths)
    rows = np.arange(len(scalar))
    for k, measurement in enumerate(_walk(len(scalar), n, ticks, q0, seed)):
        if k == ticks // 2 and len(rows) > 1:
            kept = np.arange(0, len(rows), 2)
            batch.keep(kept)
            rows = rows[kept]
        measurement = measurement.take(rows)
        qd, qdd = batch.update(measurement)
        for position, case in enumerate(rows):
            want_qd, want_qdd = scalar[case].update(measurement.row(position))
            assert np.array_equal(qd[position], want_qd) and np.array_equal(qdd[position], want_qdd), (
                f"{scalar[case]!r} at tick {k}: batched estimates differ from its own"
            )
    return paths
