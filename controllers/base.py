"""The controller and estimator protocols: what the closed loop hands a controller, and what it gets back.

A controller never sees an engine. Each control tick (every ``control_dt`` seconds) the harness gives it a
:class:`Measurement` and applies the torque it returns (after the harness's own torque limits) until the
next tick. Model-based controllers may use the plant's Pinocchio reference model (``plant.reference()``).

The batched closed loop (``harness.simulate_batch``) runs B cases in lock-step and hands a whole tick of them to
one :class:`BatchController` as a :class:`BatchMeasurement` (the same fields with a leading batch axis). A
controller class opts in with a classmethod ``batch(instances) -> BatchController`` that builds one batched
controller from B instances already reset (their parameters may differ: a gain sweep is one batch); a class
without it runs case by case, with the same results (``controllers.batch``). Estimators follow the same pattern
(``batch(instances) -> BatchEstimator``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from plants import Plant


class _Fields:
    """``of``: an instance of the frozen dataclass from its eight fields, positional, as the constructor makes it
    but without the frozen ``__init__``'s ``object.__setattr__`` per field (0.45 us against 1.2 us a call: the
    closed loop builds one to three a tick). Equal to the constructor's, and as frozen."""

    @classmethod
    def of(cls, t, q, q_ref, qd_ref, qdd_ref, qd_true, qdd_true, tau_applied):
        instance = object.__new__(cls)
        instance.__dict__.update(
            t=t,
            q=q,
            q_ref=q_ref,
            qd_ref=qd_ref,
            qdd_ref=qdd_ref,
            qd_true=qd_true,
            qdd_true=qdd_true,
            tau_applied=tau_applied,
        )
        return instance


@dataclass(frozen=True)
class Measurement(_Fields):
    """What a controller receives at one control tick.

    Attributes:
        t: time of the tick in s.
        q: measured joint positions (n,) in rad: the true positions plus the harness's seeded noise and
            quantisation. A position-only controller uses nothing else of the plant's state.
        q_ref, qd_ref, qdd_ref: the reference trajectory at t, (n,) in rad, rad/s, rad/s^2.
        qd_true: the engine's true joint velocities (n,) in rad/s. Only the ``"ideal"`` estimator (the
            paper's full-state case) and full-state baselines may read it.
        qdd_true: the true mean acceleration over the last control interval, (qd_true - previous qd_true)
            / control_dt, (n,) in rad/s^2 (zeros at the first tick). Same restriction as ``qd_true``.
        tau_applied: the torque (n,) in N m that the plant received during the last interval (after
            the harness's torque limits), zeros at the first tick.
    """

    t: float
    q: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    qd_true: np.ndarray
    qdd_true: np.ndarray
    tau_applied: np.ndarray


@dataclass(frozen=True)
class BatchMeasurement(_Fields):
    """One control tick of B cases in lock-step: the fields of :class:`Measurement` with a leading batch axis.

    Attributes:
        t: time of the tick in s (shared: the cases tick together).
        q, q_ref, qd_ref, qdd_ref, qd_true, qdd_true, tau_applied: (B, n) arrays, row i being case i's
            :class:`Measurement` field (same units and restrictions). The arrays are fresh every tick and never
            written afterwards, so a controller may keep them.
    """

    t: float
    q: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    qd_true: np.ndarray
    qdd_true: np.ndarray
    tau_applied: np.ndarray

    @property
    def size(self) -> int:
        """B, the number of cases."""
        return len(self.q)

    def row(self, i: int) -> Measurement:
        """Case i's :class:`Measurement` (row views of the batch's arrays)."""
        return Measurement.of(
            self.t,
            self.q[i],
            self.q_ref[i],
            self.qd_ref[i],
            self.qdd_ref[i],
            self.qd_true[i],
            self.qdd_true[i],
            self.tau_applied[i],
        )

    def take(self, rows) -> "BatchMeasurement":
        """The measurement of the cases ``rows`` (an index array into the batch, or a slice: views), in order."""
        return BatchMeasurement.of(
            self.t,
            self.q[rows],
            self.q_ref[rows],
            self.qd_ref[rows],
            self.qdd_ref[rows],
            self.qd_true[rows],
            self.qdd_true[rows],
            self.tau_applied[rows],
        )


@runtime_checkable
class Controller(Protocol):
    """A discrete-time joint torque controller.

    Lifecycle: ``reset(plant, control_dt)`` once before a run (it must clear every internal state, so one
    instance can run many times with identical results), then ``compute(measurement)`` once per tick.
    ``describe()`` returns the JSON-friendly parameters recorded in results.
    """

    name: str

    def reset(self, plant: "Plant", control_dt: float) -> None: ...

    def compute(self, measurement: Measurement) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...


@runtime_checkable
class Estimator(Protocol):
    """A causal estimator of q' and q'' from sampled positions.

    ``reset(n, dt, q0)`` before a run (``dt`` is the sample period in s, ``q0`` (n,) the first sample's
    expected value), then ``update(measurement)`` once per sample, returning ``(qd_hat, qdd_hat)``, each
    (n,) in rad/s and rad/s^2, using only this and earlier samples.
    """

    name: str

    def reset(self, n: int, dt: float, q0: np.ndarray) -> None: ...

    def update(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]: ...

    def describe(self) -> dict[str, Any]: ...


@runtime_checkable
class BatchController(Protocol):
    """B controllers evaluated together, built by a controller class's ``batch(instances)`` classmethod from B
    instances that were each ``reset`` for their own case (same plant and control_dt, any parameters).

    ``compute(m)`` takes a :class:`BatchMeasurement` of the B cases still running and returns their torques
    (B, n) in N m; row i must equal what instance i's own ``compute`` would return for ``m.row(i)``, bit for bit
    where the arithmetic is elementwise. ``keep(rows)`` drops every case but ``rows`` (increasing indices into the
    current batch), keeping their internal state: the loop calls it when cases stop (diverged, or at their end),
    so later ticks carry fewer rows. ``size`` is the current B.
    """

    size: int

    def compute(self, measurement: BatchMeasurement) -> np.ndarray: ...

    def keep(self, rows: np.ndarray) -> None: ...


@runtime_checkable
class BatchEstimator(Protocol):
    """B estimators updated together (an estimator class's ``batch(instances)`` classmethod, from reset
    instances): ``update(m)`` returns ``(qd_hat, qdd_hat)``, each (B, n), row i equal to instance i's own update
    for ``m.row(i)``; ``keep(rows)`` as for :class:`BatchController`."""

    size: int

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]: ...

    def keep(self, rows: np.ndarray) -> None: ...
