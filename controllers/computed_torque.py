"""Computed-torque (feedback-linearising) control with the plant's Pinocchio reference model."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import check_dt, check_measurement, gain, jsonable, not_reset, per_joint
from controllers.base import BatchMeasurement, Measurement
from controllers.batch import batch_estimators, check_batch_shape, shared, stacked
from controllers.estimators import make_estimator

if TYPE_CHECKING:
    from plants import Plant


class ComputedTorque:
    """tau = M(q) (q''_ref - kd (q'_hat - q'_ref) - kp (q - q_ref)) + C(q, q'_hat) q'_hat + g(q) + damping q'_hat.

    That is ``plant.reference().inverse_dynamics(q, qd_hat, qdd_cmd)``: q is the measured position,
    q'_hat the estimator's velocity. With an exact model and the ``"ideal"`` estimator the closed loop
    is e'' + kd e' + kp e = 0 up to the one-tick delay of the discrete loop.

    Parameters:
        kp: position gain in 1/s^2, scalar or (n,) per joint, > 0.
        kd: velocity gain in 1/s, scalar or (n,) per joint, > 0.
        estimator: an estimator name, a ``{"name": ..., **params}`` dict or an Estimator instance
            (default ``"ideal"``, the full-state case); see ``controllers.estimators``.
    """

    name = "computed_torque"

    def __init__(self, kp, kd, estimator="ideal") -> None:
        self.kp = gain(kp, "kp", self.name)
        self.kd = gain(kd, "kd", self.name)
        self.estimator = make_estimator(estimator)
        self._ref = None

    def reset(self, plant: "Plant", control_dt: float) -> None:
        dt = check_dt(control_dt, self.name)
        self._n = plant.n
        self._kp = per_joint(self.kp, plant.n, "kp", self.name, plant.name)
        self._kd = per_joint(self.kd, plant.n, "kd", self.name, plant.name)
        self._ref = plant.reference()
        self.estimator.reset(plant.n, dt, np.asarray(plant.q0, dtype=float))

    def compute(self, measurement: Measurement) -> np.ndarray:
        if self._ref is None:
            raise not_reset(self.name)
        m = measurement
        check_measurement(m, self._n, self.name)
        qd, _ = self.estimator.update(m)
        q = np.asarray(m.q, dtype=float)
        qdd_cmd = np.asarray(m.qdd_ref) - self._kd * (qd - np.asarray(m.qd_ref)) - self._kp * (q - np.asarray(m.q_ref))
        return self._ref.inverse_dynamics(q, qd, qdd_cmd)

    @classmethod
    def batch(cls, instances: list["ComputedTorque"]) -> "ComputedTorqueBatch":
        """One :class:`controllers.base.BatchController` for B reset instances (gains and estimators may differ)."""
        return ComputedTorqueBatch(instances)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kp": jsonable(self.kp),
            "kd": jsonable(self.kd),
            "estimator": self.estimator.describe(),
        }

    def __repr__(self) -> str:
        return f"ComputedTorque(kp={jsonable(self.kp)!r}, kd={jsonable(self.kd)!r}, estimator={self.estimator!r})"


class ComputedTorqueBatch:
    """B computed-torque controllers in one: the commanded acceleration on (B, n) arrays, then the reference
    model's ``inverse_dynamics_batch`` (Pinocchio's RNEA per case, in one call where Pinocchio offers it), so each
    row is bit-identical to the scalar form."""

    def __init__(self, instances: list[ComputedTorque]) -> None:
        for instance in instances:
            if instance._ref is None:
                raise not_reset(instance.name)
        self.name = instances[0].name
        self._n = shared(instances, "_n", self.name)
        self._ref = instances[0]._ref
        self._kp = stacked(instances, "_kp")
        self._kd = stacked(instances, "_kd")
        self.estimator = batch_estimators([instance.estimator for instance in instances])
        self.size = len(instances)

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        m = measurement
        check_batch_shape(m, self.size, self._n, self.name)
        qd, _ = self.estimator.update(m)
        q = np.asarray(m.q, dtype=float)
        qdd_cmd = np.asarray(m.qdd_ref) - self._kd * (qd - np.asarray(m.qd_ref)) - self._kp * (q - np.asarray(m.q_ref))
        return self._ref.inverse_dynamics_batch(q, qd, qdd_cmd)

    def keep(self, rows) -> None:
        self._kp, self._kd = self._kp[rows], self._kd[rows]
        self.estimator.keep(rows)
        self.size = len(rows)
