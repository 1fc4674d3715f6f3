"""The controller and estimator protocols: what the closed loop hands a controller, and what it gets back.

A controller never sees an engine. Each control tick (every ``control_dt`` seconds) the harness gives it a
:class:`Measurement` and applies the torque it returns (after the harness's own torque limits) until the
next tick. Model-based controllers may use the plant's Pinocchio reference model (``plant.reference()``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from plants import Plant


@dataclass(frozen=True)
class Measurement:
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
