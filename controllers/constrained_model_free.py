"""The model-free controller for constrained plants (the paper's section V, eq. 58 and 66), in discrete time.

Continuous time: u' = -gamma e_hat - rho Phi(q) u, Phi = J^T J with J = dphi/dq (eq. 58; eq. 66 with the
estimated acceleration error e_hat of eq. 20). Explicit Euler at the control period:

    u[k+1] = u[k] - control_dt * (gamma * e_hat[k] + rho * Phi(q[k]) u[k])

with q[k] the measured position. Why rho: torque in Im(J^T) (the constraint-force space, projector P_Phi) is
absorbed by the constraint and never shows in q'', so the gamma loop cannot see it; without rho it stays
wherever the transient left it and random-walks under noise. The rho term decays it at rate
rho * lambda(Phi) (discrete: stable while rho * control_dt * lambda_max(Phi) < 2), leaving P_beta u to the
gamma loop. With rho = 0 this is exactly :class:`controllers.ModelFree`.

The controller reads the constraint model (``plant.constraint_model()``: J at the measured q, from
Pinocchio) and nothing else of the plant's dynamics; the paper assumes the constraint equations are known.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import ControllerError, check_dt, gain, not_reset
from controllers.base import BatchMeasurement, Measurement
from controllers.model_free import ModelFree, ModelFreeBatch

if TYPE_CHECKING:
    from plants import Plant


class ConstrainedModelFree(ModelFree):
    """u[k+1] = u[k] - control_dt (gamma e_hat + rho J(q)^T J(q) u[k]), eq. 58 / 66.

    Parameters (as :class:`ModelFree`, plus rho):
        gamma: adaptation gain in N m/s per rad/s^2, scalar, (n,) or an (n, n) symmetric positive-definite
            matrix (stable below :func:`controllers.gamma_bound` of the unconstrained plant).
        rho: constraint-space decay gain, scalar >= 0, in 1/s per unit of Phi (Phi = J^T J has units
            m^2/rad^2 for PinPoint rows and 1 for CoupleJoints rows). rho = 0 gives ModelFree.
        kp, kd: target-dynamics gains in 1/s^2 and 1/s.
        estimator: name, dict or instance (default ``"finite_difference"``).
        u0: initial torque (n,) or scalar in N m (default zeros).
        anti_windup: as in ModelFree (default False: the paper's law).

    ``reset`` raises ControllerError for a plant without constraints (use ``model_free`` there).
    """

    name = "constrained_model_free"

    def __init__(self, gamma, rho, kp, kd, estimator="finite_difference", u0=None, anti_windup: bool = False) -> None:
        super().__init__(gamma, kp, kd, estimator=estimator, u0=u0, anti_windup=anti_windup)
        rho_value = gain(rho, "rho", self.name, allow_zero=True)
        if np.ndim(rho_value) != 0:
            raise ControllerError(f"{self.name}: rho must be a scalar >= 0, got {rho!r}")
        self.rho = float(rho_value)
        self._constraints = None

    def reset(self, plant: "Plant", control_dt: float) -> None:
        check_dt(control_dt, self.name)
        if not plant.constraints:
            raise ControllerError(
                f"{self.name}: plant {plant.name!r} has no constraints; use 'model_free' for unconstrained plants"
            )
        self._constraints = plant.constraint_model()
        super().reset(plant, control_dt)

    def compute(self, measurement: Measurement) -> np.ndarray:
        if self._u is None or self._constraints is None:
            raise not_reset(self.name)
        e, u = self._error_and_input(measurement)
        if self.rho:
            jac = self._constraints.evaluate(np.asarray(measurement.q, dtype=float))[1]  # the loop's pass at this q
            gamma_e = self._gamma @ e if self._matrix else self._gamma * e
            self._u = u - self._dt * (gamma_e + self.rho * (jac.T @ (jac @ u)))  # eq. 66
        else:
            self._u = u - (self._gamma_dt @ e if self._matrix else self._gamma_dt * e)  # rho = 0: exactly ModelFree
        return self._u.copy()

    @classmethod
    def batch(cls, instances: list["ConstrainedModelFree"]) -> "ConstrainedModelFreeBatch":
        """One batched controller for B reset instances; row i bit-identical to instance i's compute."""
        return ConstrainedModelFreeBatch(instances)

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["name"] = self.name
        out["rho"] = self.rho
        return out

    def __repr__(self) -> str:
        return super().__repr__().replace("ModelFree(", f"ConstrainedModelFree(rho={self.rho!r}, ", 1)


class ConstrainedModelFreeBatch(ModelFreeBatch):
    """B constrained model-free controllers in one: eq. 66 on (B, n) arrays. rho = 0 and rho > 0 cases share one
    batch (one estimator batch, one pass over the rows a tick); each row takes its own instance's formula, chosen
    with ``numpy.where``: rho = 0 is ModelFree's ``u - gamma_dt e``, which is not bitwise ``u - dt (gamma e +
    0 Phi u)``. J(q) comes from the constraint model case by case (``ConstraintModel.jacobian_rows``: Pinocchio
    has no batched Jacobian here), with the scalar form's own products."""

    def __init__(self, instances: list[ConstrainedModelFree]) -> None:
        for instance in instances:
            if instance._constraints is None:
                raise not_reset(instance.name)
        super().__init__(instances)
        self._constraints = instances[0]._constraints
        self._rho = np.array([[instance.rho] for instance in instances])  # (B, 1)
        self._split_rows()

    def _split_rows(self) -> None:
        """The rows with rho > 0 (index array and (B, 1) mask), whether that is every row, and a zero Phi u for
        the others (their eq. 66 value is computed and then not chosen)."""
        has_rho = self._rho[:, 0] != 0
        self._rho_rows, self._has_rho = np.flatnonzero(has_rho), has_rho[:, None]
        self._all_rho = bool(has_rho.all())
        self._phi_u = np.zeros(self._u.shape)  # (B, n); the rho rows are written every tick

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        e, u = self._error_and_input(measurement)
        plain = None if self._all_rho else u - (self._times(self._gamma_dt, e) if self._matrix else self._gamma_dt * e)
        if not len(self._rho_rows):  # rho = 0 everywhere: exactly ModelFree
            self._u = plain
            return self._u.copy()
        phi_u = self._phi_u
        for i, jac in zip(self._rho_rows, self._constraints.jacobian_rows(measurement.q, self._rho_rows)):
            phi_u[i] = jac.T @ (jac @ u[i])  # J at the measured q: the loop's pass at these q
        gamma_e = self._times(self._gamma, e) if self._matrix else self._gamma * e
        constrained = u - self._dt * (gamma_e + self._rho * phi_u)  # eq. 66
        self._u = constrained if plain is None else np.where(self._has_rho, constrained, plain)
        return self._u.copy()

    def keep(self, rows) -> None:
        super().keep(rows)
        self._rho = self._rho[rows]
        self._split_rows()
