"""The reference "engine": Pinocchio's dynamics stepped by simxval itself, no simulator involved.

It answers the question a convergence study needs answered: what would a *perfect* engine do with the same
plant, the same zero-order-hold torques and the same time grid? Two integrators:

``"euler"`` (the ``EngineSettings`` default)
    The discrete reference: one semi-implicit Euler step per physics step, exactly
    ``plant.reference().step_euler`` (``ConstraintModel.step_euler`` for constrained plants), the rule all
    three simulators use. Joint damping is evaluated at the start of each step and held over it by
    ``EngineBase.step``, as on every engine.

``"dop853"``
    The continuous reference: the ODE q' = v, v' = q''(q, v, tau) integrated by
    ``scipy.integrate.solve_ivp(method="DOP853")`` to ``reference_rtol`` / ``reference_atol`` (engine options,
    default 1e-12 each; ``reference_max_step`` in s, default unlimited). The torque is held constant over each
    ``step`` call (zero-order hold, exactly as engines see it; the ``_integrate_interval`` hook of
    ``EngineBase``), but joint damping -damping * v is *inside* the ODE, i.e. continuous: that is
    the continuous truth, whereas every engine holds the damping torque of the step's start over the step
    (an O(dt) difference that vanishes with dt). Because the torque is constant over a whole ``step(tau,
    n_steps)`` call, the call is integrated as one interval [t, t + n_steps dt]: the result does not depend
    on dt beyond the tolerance, so a convergence study can run it once at the control period.

Constrained plants (``pin_point``, ``couple_joints``): q'' and the multipliers come from the exact KKT system
of ``plants.constraints.ConstraintModel.forward_dynamics`` (eq. 28, 31): J q'' = -psi. Without stabilisation
phi drifts only as fast as the integration error, so with DOP853 phi stays at the integrator tolerance and
Baumgarte stabilisation is OFF by default. Engine option ``reference_baumgarte`` = omega (1/s) replaces the
acceleration constraint by J q'' = -psi - 2 omega J q' - omega^2 phi (critically damped drift decay); it is
mostly useful with ``"euler"``, whose drift grows like dt.

Nothing here clamps torques, enforces joint limits or adds contacts: there is nothing to neutralise, but
the record lists what the model assumes.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from harness.engines.base import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    EngineBase,
    EngineError,
    EngineOption,
    EngineSettings,
    PhysicsError,
    number,
)

#: Default solve_ivp tolerances of the "dop853" integrator (relative, absolute in rad and rad/s).
DEFAULT_RTOL = 1e-12
DEFAULT_ATOL = 1e-12
#: scipy raises the relative tolerance to 100 * eps (2.2e-14) with a warning below this.
_MIN_RTOL = 100 * np.finfo(float).eps


class ReferenceEngine(EngineBase):
    """A plant simulated by Pinocchio + semi-implicit Euler (``"euler"``) or + DOP853 (``"dop853"``)."""

    name: ClassVar[str] = "reference"
    capabilities: ClassVar[frozenset[str]] = frozenset({CAP_AUDIT, CAP_INTEGRATORS, CAP_PIN_POINT, CAP_COUPLE_JOINTS})
    integrators: ClassVar[tuple[str, ...]] = ("euler", "dop853")
    options = {
        "reference_rtol": EngineOption(
            DEFAULT_RTOL, number(_MIN_RTOL, 1.0, high_open=True), "DOP853 relative tolerance (dop853 only)"
        ),
        "reference_atol": EngineOption(
            DEFAULT_ATOL,
            number(0.0, 1.0, low_open=True, high_open=True),
            "DOP853 absolute tolerance, rad and rad/s (dop853 only)",
        ),
        "reference_max_step": EngineOption(
            None,
            number(0.0, low_open=True, allow_none=True),
            "DOP853 largest step in s, none = unlimited (dop853 only)",
        ),
        "reference_baumgarte": EngineOption(
            0.0,
            number(0.0, math.inf, high_open=True),
            "Baumgarte drift correction omega, 1/s, 0 = off (constrained plants only; mostly useful with euler)",
        ),
    }

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)
        from plants.reference import ReferenceDynamics

        s = self.settings
        path = plant.prepared.reference_path
        try:
            # own instances: own pinocchio.Data, and the settings' gravity (plant.reference() uses the default)
            self._dyn = ReferenceDynamics(path, plant.joints, plant.damping, gravity=s.gravity)
            self._tree = (
                ReferenceDynamics(path, plant.joints, np.zeros(plant.n), gravity=s.gravity)
                if self._has_damping
                else self._dyn
            )
        except ValueError as exc:
            raise EngineError(f"Pinocchio could not load {plant.urdf}: {exc}") from None
        self.rtol = self.option_values["reference_rtol"]
        self.atol = self.option_values["reference_atol"]
        max_step = self.option_values["reference_max_step"]
        self.max_step = math.inf if max_step is None else max_step
        self.baumgarte = self.option_values["reference_baumgarte"]
        self._euler = s.integrator == "euler"
        self._integrates_interval = not self._euler  # dop853: EngineBase.step calls _integrate_interval
        # euler: EngineBase.step adds the damping torque held over each physics step, so q'' is the tree's
        # (undamped); dop853: damping is continuous, inside the ODE
        self._model = self._tree if self._euler else self._dyn
        self._cm = self._constraint_model() if plant.constraints else None
        self._enforced: list = []  # the constraints handed to the hooks (by EngineBase, after __init__)
        self._first_step: float | None = None
        self._tau = np.zeros(self.n)
        self._closed = False
        self.time = 0.0
        if self._euler:
            self.neutralised.append(
                "semi-implicit Euler, q'' from Pinocchio; joint damping held over each step (as on every engine)"
            )
        else:
            self.neutralised += [
                f"scipy.integrate.solve_ivp DOP853, rtol {self.rtol:g}, atol {self.atol:g}, over each step call",
                "torque held constant over each step call (zero-order hold); joint damping continuous inside the ODE "
                "(engines hold it over each physics step)",
            ]
        self.neutralised.append("no torque clamp, no joint limits, no contacts")
        if self._cm is not None:
            self.neutralised.append(
                "constraints exact (KKT of ConstraintModel.forward_dynamics), "
                + (f"Baumgarte omega {self.baumgarte:g} 1/s" if self.baumgarte else "no Baumgarte stabilisation")
            )

    def _constraint_model(self):
        from plants.constraints import ConstraintError, ConstraintModel

        try:
            model = ConstraintModel(self.plant)  # a fresh instance (plant.constraint_model() is shared)
        except ConstraintError as exc:
            raise EngineError(f"engine 'reference': {exc}") from None
        model.ref = self._model  # same model, this engine's gravity, damping convention and scratch data
        return model

    # -- constraints: ConstraintModel(plant) already holds a row block for each of the plant's constraints;
    # the hooks record which ones its exact KKT system enforces
    def _add_pin_point(self, constraint) -> None:
        self._enforced.append(constraint)

    def _add_couple_joints(self, constraint) -> None:
        self._enforced.append(constraint)

    # -- dynamics
    def _qdd(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' (n,) rad/s^2 for torque tau, constrained if the plant is; joint damping included only for
        dop853 (see ``_model``)."""
        cm = self._cm
        if cm is None:
            return self._model.forward_dynamics(q, qd, tau)
        if not self.baumgarte:
            return cm.forward_dynamics(q, qd, tau)[0]
        w = self.baumgarte
        ref = cm.ref
        mass = ref.mass_matrix(q)
        h = ref.bias(q, qd) - ref.damping_torque(qd)
        jac = cm.jacobian(q)
        m = jac.shape[0]
        kkt = np.block([[mass, -jac.T], [jac, np.zeros((m, m))]])
        rhs = np.concatenate([tau - h, -cm.psi(q, qd) - 2.0 * w * (jac @ qd) - w * w * cm.phi(q)])
        return np.linalg.solve(kkt, rhs)[: self.n]

    # -- state and stepping (the hooks of EngineBase)
    def _write_state(self, q, qd) -> None:
        self._q = q.copy()
        self._qd = qd.copy()
        self._first_step = None  # so a re-run from the same state repeats bit for bit

    def _read_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._q.copy(), self._qd.copy()

    def _apply_torque(self, tau: np.ndarray) -> None:
        self._tau = tau

    def _physics_step(self) -> None:
        """One semi-implicit Euler step (the "euler" integrator)."""
        dt = self.settings.dt
        qd = self._qd + dt * self._qdd(self._q, self._qd, self._tau)
        self._q = self._q + dt * qd
        self._qd = qd
        self.time += dt

    def _integrate_interval(self, tau: np.ndarray, n_steps: int) -> None:
        """DOP853 over the whole call (only with integrator "dop853", see ``_integrates_interval``)."""
        self._integrate(tau, n_steps * self.settings.dt)
        self.time += n_steps * self.settings.dt

    def _integrate(self, tau: np.ndarray, span: float) -> None:
        from scipy.integrate import solve_ivp

        n = self.n

        def rhs(_t, y):
            return np.concatenate((y[n:], self._qdd(y[:n], y[n:], tau)))

        y0 = np.concatenate((self._q, self._qd))
        first = self._first_step
        if first is not None and not first < min(span, self.max_step):
            first = None
        with np.errstate(all="ignore"):  # a diverging state is reported below, not as a warning
            sol = solve_ivp(
                rhs,
                (0.0, span),
                y0,
                method="DOP853",
                rtol=self.rtol,
                atol=self.atol,
                first_step=first,
                max_step=self.max_step,
            )
        if sol.status != 0:
            raise PhysicsError(f"engine 'reference': DOP853 failed at t = {self.time:.6g} s: {sol.message}")
        y = sol.y[:, -1]
        if sol.t.size > 2:  # the last step is cut to hit the end; the one before is the solver's own choice
            self._first_step = float(sol.t[-2] - sol.t[-3])
        self._q, self._qd = y[:n].copy(), y[n:].copy()  # EngineBase.step checks them

    # -- audit: the tree model straight from Pinocchio (no damping, constraints switched off)
    def mass_matrix(self, q) -> np.ndarray:
        return self._dyn.mass_matrix(self._vector(q, self.n, "q")).copy()

    def bias(self, q, qd) -> np.ndarray:
        return self._dyn.bias(self._vector(q, self.n, "q"), self._vector(qd, self.n, "qd"))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        return self._tree.forward_dynamics(
            self._vector(q, self.n, "q"), self._vector(qd, self.n, "qd"), self._vector(tau, self.n, "tau")
        )

    # -- records
    @classmethod
    def version(cls) -> str:
        import pinocchio
        import scipy

        return f"pin {pinocchio.__version__}, scipy {scipy.__version__}"

    def settings_record(self) -> dict[str, Any]:
        record = super().settings_record()
        native: dict[str, Any] = {
            "integrator": self.settings.integrator,
            "method": (
                "semi-implicit Euler (ReferenceDynamics.step_euler)"
                if self._euler
                else "scipy.integrate.solve_ivp DOP853"
            ),
            "damping": "held over each physics step" if self._euler else "continuous (inside the ODE)",
            "gravity": list(self.settings.gravity),
        }
        if not self._euler:
            max_step = self.max_step if np.isfinite(self.max_step) else None
            native.update(
                rtol=self.rtol, atol=self.atol, max_step=max_step, interval="one solve_ivp call per step() call"
            )
        if self._cm is not None:
            native["constraints"] = {
                "method": "exact KKT (ConstraintModel.forward_dynamics)",
                "baumgarte_omega": self.baumgarte,
                "constraints": [c.describe() for c in self._enforced],
            }
        record["native"] = native
        return record

    def close(self) -> None:
        self._closed = True
