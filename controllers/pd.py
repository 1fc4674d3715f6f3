"""Joint-space PD control, optionally with gravity compensation from the reference model."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import check_dt, check_measurement, gain, jsonable, not_reset, per_joint
from controllers.base import BatchMeasurement, Measurement
from controllers.batch import batch_estimators, check_batch_shape, shared, stacked
from controllers.estimators import make_estimator

if TYPE_CHECKING:
    from plants import Plant


class PD:
    """tau = -kp (q - q_ref) - kd (q'_hat - q'_ref) [+ g(q) if gravity_compensation].

    Parameters:
        kp: position gain in N m/rad, scalar or (n,) per joint, > 0.
        kd: velocity gain in N m s/rad, scalar or (n,) per joint, > 0.
        gravity_compensation: add g(q) from ``plant.reference()`` (default False: model-free PD).
        estimator: an estimator name, dict or instance (default ``"ideal"``).

    Note the units: unlike computed torque and the model-free controller, these gains multiply errors
    directly into torques (no mass matrix in between).
    """

    name = "pd"

    def __init__(self, kp, kd, gravity_compensation: bool = False, estimator="ideal") -> None:
        self.kp = gain(kp, "kp", self.name)
        self.kd = gain(kd, "kd", self.name)
        self.gravity_compensation = bool(gravity_compensation)
        self.estimator = make_estimator(estimator)
        self._n = None

    def reset(self, plant: "Plant", control_dt: float) -> None:
        dt = check_dt(control_dt, self.name)
        self._n = plant.n
        self._kp = per_joint(self.kp, plant.n, "kp", self.name, plant.name)
        self._kd = per_joint(self.kd, plant.n, "kd", self.name, plant.name)
        self._ref = plant.reference() if self.gravity_compensation else None
        self.estimator.reset(plant.n, dt, np.asarray(plant.q0, dtype=float))

    def compute(self, measurement: Measurement) -> np.ndarray:
        if self._n is None:
            raise not_reset(self.name)
        m = measurement
        check_measurement(m, self._n, self.name)
        qd, _ = self.estimator.update(m)
        q = np.asarray(m.q, dtype=float)
        tau = -self._kp * (q - np.asarray(m.q_ref)) - self._kd * (qd - np.asarray(m.qd_ref))
        if self._ref is not None:
            tau = tau + self._ref.gravity(q)
        return tau

    @classmethod
    def batch(cls, instances: list["PD"]) -> "PDBatch":
        """One :class:`controllers.base.BatchController` for B reset instances (gains, gravity compensation and
        estimators may differ)."""
        return PDBatch(instances)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kp": jsonable(self.kp),
            "kd": jsonable(self.kd),
            "gravity_compensation": self.gravity_compensation,
            "estimator": self.estimator.describe(),
        }

    def __repr__(self) -> str:
        return (
            f"PD(kp={jsonable(self.kp)!r}, kd={jsonable(self.kd)!r}, "
            f"gravity_compensation={self.gravity_compensation!r}, estimator={self.estimator!r})"
        )


class PDBatch:
    """B PD controllers in one: the PD law on (B, n) arrays; g(q) from the reference model case by case for the
    cases that compensate gravity (the scalar form's own call)."""

    def __init__(self, instances: list[PD]) -> None:
        for instance in instances:
            if instance._n is None:
                raise not_reset(instance.name)
        self.name = instances[0].name
        self._n = shared(instances, "_n", self.name)
        self._kp = stacked(instances, "_kp")
        self._kd = stacked(instances, "_kd")
        self._refs = [instance._ref for instance in instances]
        self.estimator = batch_estimators([instance.estimator for instance in instances])
        self.size = len(instances)

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        m = measurement
        check_batch_shape(m, self.size, self._n, self.name)
        qd, _ = self.estimator.update(m)
        q = np.asarray(m.q, dtype=float)
        tau = -self._kp * (q - np.asarray(m.q_ref)) - self._kd * (qd - np.asarray(m.qd_ref))
        for i, ref in enumerate(self._refs):
            if ref is not None:
                tau[i] = tau[i] + ref.gravity(q[i])
        return tau

    def keep(self, rows) -> None:
        self._kp, self._kd = self._kp[rows], self._kd[rows]
        self._refs = [self._refs[i] for i in rows]
        self.estimator.keep(rows)
        self.size = len(rows)
