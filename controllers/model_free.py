"""The model-free controller of the paper (section IV, eq. 5 and 20), in discrete time.

Continuous time: k = q''_ref - kp (q - q_ref) - kd (q' - q'_ref), e = q'' - k, u' = -gamma e. With
estimates (eq. 20) e_hat = q''_hat - k(q, q'_hat), and with explicit Euler at the control period:

    u[k+1] = u[k] - gamma * control_dt * e_hat[k]

and u[k+1] is the torque applied over the next interval. The acceleration measured at tick k is the
response to u[k] (q'' = alpha + M^-1 u), so with the ``ideal`` or ``finite_difference`` estimator the
input error obeys e_u[k+1] = (I - gamma dt M^-1) e_u[k] + ..., which is stable only while

    gamma * control_dt * lambda_max(M(q)^-1) < 2            (see :func:`gamma_bound`)

(per-joint gains Gamma = diag(gamma), or a symmetric positive-definite matrix Gamma, for which the update is
u[k+1] = u[k] - control_dt * Gamma @ e_hat[k]: control_dt * lambda_max(Gamma^1/2 M^-1 Gamma^1/2) < 2). This is
the delay-only model: it ignores kp, kd, gravity, damping and the estimator. :mod:`controllers.stability`
linearises the whole discrete loop instead and gives the window of usable gains, upper AND lower end
(``gamma_window``) and the fastest one (``gamma_best``). A lagging estimator (savgol, kalman, levant) adds phase
lag to this loop and lowers the usable gamma far below the bound: on pendulum3 at 1 ms (bound 14.6), kp = 25,
kd = 10, no noise, savgol(15, 3) and kalman(1e4) no longer settle at gamma = 2 and levant(200) diverges at
gamma = 2; kalman(jerk_psd=1e7) still works at 5. The controller uses no model; only :func:`gamma_bound` and
:meth:`ModelFree.check` read M(q).
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from controllers._common import (
    ControllerError,
    check_dt,
    check_measurement,
    gain,
    gain_matrix,
    jsonable,
    not_reset,
    per_joint,
)
from controllers.base import BatchMeasurement, Measurement
from controllers.batch import batch_estimators, check_batch_shape, shared, stacked
from controllers.estimators import make_estimator
from controllers.stability import closed_loop

if TYPE_CHECKING:
    from plants import Plant

#: ``gamma_shape`` when not given: Gamma = gamma I (the experiment files' default too).
DEFAULT_GAMMA_SHAPE = "scalar"
#: The parameters of a model-free controller that are resolved from the plant's reference model at reset (and
#: by an experiment file before building the controller): see :func:`resolve_model_keys`.
MODEL_KEYS = ("gamma_fraction", "gamma_shape", "gamma", "u0")


class GammaWarning(UserWarning):
    """gamma exceeds the discrete-time stability bound 2 / (control_dt lambda_max(M^-1)): expect divergence."""


def _lambda_max_minv(plant: "Plant", q) -> float:
    m = plant.reference().mass_matrix(np.asarray(q, dtype=float))
    return 1.0 / float(np.linalg.eigvalsh(m)[0])


def gamma_bound(plant: "Plant", control_dt: float, q=None) -> float:
    """The largest stable scalar gamma of the delay-only model at one configuration: 2 / (control_dt *
    lambda_max(M(q)^-1)).

    It is the upper side only: a small gamma is stable but slow, so the usable range is a window, and the whole
    loop (kp, kd, gravity, damping, the estimator) moves its upper end; see :func:`controllers.gamma_window`
    (with the ideal or finite-difference estimator its upper end is close to this bound).

    Args:
        plant: the plant (its Pinocchio reference model gives M(q)).
        control_dt: control period in s.
        q: configuration (n,) in rad; default ``plant.q0``. The bound holds at that configuration only:
            M(q) changes along a trajectory, so use :func:`gamma_bound_over` for a set of configurations.

    Returns:
        gamma in 1/(kg m^2 s) (it multiplies acceleration errors into torque rates: N m / s per rad/s^2).
        pendulum3 at q = 0, 1 ms: 14.63 (lambda_max(M^-1) = 136.7).
    """
    dt = check_dt(control_dt, "gamma_bound")
    q = plant.q0 if q is None else q
    return 2.0 / (dt * _lambda_max_minv(plant, q))


def gamma_bound_over(plant: "Plant", control_dt: float, qs) -> float:
    """The minimum of :func:`gamma_bound` over configurations ``qs`` (m, n) in rad."""
    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    if qs.ndim != 2 or qs.shape[1] != plant.n or qs.shape[0] == 0:
        raise ControllerError(f"gamma_bound_over: qs has shape {qs.shape}, expected (m, {plant.n})")
    return min(gamma_bound(plant, control_dt, q) for q in qs)


def resolve_model_keys(
    plant: "Plant", control_dt: float, params: Mapping[str, Any], *, dt: float | None = None, q0=None, target=None
) -> tuple[dict[str, Any], dict[str, str]]:
    """Controller parameters with the model-derived keys resolved, and what the model told the controller: the
    one rule behind ``ModelFree(gamma="best")`` at reset and the experiment files'
    (``harness.spec.expand.resolve_controller``).

    - ``gamma_fraction`` f with the scalar shape: gamma = f x gamma_bound(plant, control_dt, plant.q0) (unchanged
      since the paper's experiment, so its case ids are too, and not listed as model knowledge, as before);
    - ``gamma_shape`` "inertia" or a per-joint pattern: Gamma = s x shape at ``target`` with s = f x the upper end
      of the shape's window (``gamma_fraction``), the shape's best gain (``gamma = "best"``) or a given number;
    - ``gamma = "best"`` (any shape): ``controllers.gamma_best`` (gain margin 2);
    - ``u0 = "gravity"``: g(q0) from the reference model.

    The window uses the controller's own kp, kd and estimator (default finite_difference), the physics step ``dt``
    (default control_dt) and the linearisation at ``target`` (default plant.q0); ``q0`` defaults to plant.q0.
    Returns (params, model_knowledge: parameter -> how the model gave it). Raises ValueError (ControllerError) for a
    window that cannot be predicted (a nonlinear estimator, a constrained plant, an unstable shape)."""
    resolved = dict(params)
    knowledge: dict[str, str] = {}
    start = np.asarray(plant.q0 if q0 is None else q0, dtype=float)
    if isinstance(resolved.get("u0"), str):
        if resolved["u0"] != "gravity":
            raise ValueError(f'u0 = {resolved["u0"]!r}; give one torque per joint (N m) or "gravity"')
        resolved["u0"] = plant.reference().gravity(start).tolist()
        knowledge["u0"] = "g(q0) from the reference model (Pinocchio)"
    shape = resolved.pop("gamma_shape", DEFAULT_GAMMA_SHAPE)
    fraction = resolved.pop("gamma_fraction", None)
    gamma = resolved.get("gamma")
    if fraction is not None and gamma is not None:
        raise ValueError("give gamma or gamma_fraction, not both")
    scalar = isinstance(shape, str) and shape == "scalar"
    if scalar and fraction is not None:
        resolved["gamma"] = float(fraction) * gamma_bound(plant, control_dt)
        return resolved, knowledge
    if scalar and gamma != "best":
        return resolved, knowledge
    loop = closed_loop(
        plant,
        control_dt,
        kp=resolved.get("kp", 1.0),
        kd=resolved.get("kd", 1.0),
        estimator=resolved.get("estimator", "finite_difference"),
        q=np.asarray(plant.q0 if target is None else target, dtype=float),
        shape=shape,
        dt=dt,
    )
    scale, how, where = _gamma_scale(loop, shape, gamma, fraction)
    value = loop.gain(scale)
    resolved["gamma"] = float(value) if np.ndim(value) == 0 else np.asarray(value).tolist()
    knowledge["gamma"] = f"{how}: {scale:.6g} x {where}"
    return resolved, knowledge


def _gamma_scale(loop, shape: Any, gamma: Any, fraction: Any) -> tuple[float, str, str]:
    """(scale s of the shape, how the model gave it, the shape as a matrix's name) for a shaped or "best" gain."""
    scalar = isinstance(shape, str) and shape == "scalar"
    name = shape if isinstance(shape, str) else f"pattern {list(shape)}"
    where = "diag M(target)" if shape == "inertia" else ("I" if scalar else "diag(pattern)")
    if gamma == "best":
        how = f"the best {name} gain of the loop linearised at the target (controllers.gamma_best, margin 2)"
        return loop.best(), how, where
    if fraction is not None:
        how = f"{float(fraction):g} x the upper end of the {name} shape's window at the target"
        return float(fraction) * loop.upper(), how, where
    if isinstance(gamma, (int, float)) and not isinstance(gamma, bool):
        return float(gamma), f"{float(gamma):g} x {where} at the target", where
    raise ValueError(
        f'gamma_shape = {shape!r} needs gamma_fraction, gamma = "best" or a number gamma (the '
        f"scale), got gamma = {gamma!r}"
    )


def _model_request(gamma, gamma_fraction, gamma_shape, u0) -> dict[str, Any]:
    """The model-derived keys a ModelFree was given ({} when its gamma and u0 are plain numbers)."""
    request: dict[str, Any] = {}
    if isinstance(gamma, str) or gamma_fraction is not None or gamma_shape is not None:
        if gamma is not None:
            request["gamma"] = gamma
        if gamma_fraction is not None:
            request["gamma_fraction"] = float(gamma_fraction)
        if gamma_shape is not None:
            request["gamma_shape"] = gamma_shape if isinstance(gamma_shape, str) else list(gamma_shape)
    if isinstance(u0, str):
        request["u0"] = u0
    return request


class ModelFree:
    """The paper's model-free controller: u[k+1] = u[k] - gamma control_dt (q''_hat - k), eq. 5 / 20.

    k = q''_ref - kp (q - q_ref) - kd (q'_hat - q'_ref), with q the measured position and (q'_hat,
    q''_hat) from the estimator. ``compute`` returns the updated u (N m). No model is used.

    Parameters:
        gamma: adaptation gain in N m/s per rad/s^2: a scalar, (n,) per joint or an (n, n) symmetric
            positive-definite matrix Gamma (then u[k+1] = u[k] - control_dt Gamma e_hat). A scalar is stable
            (with an ideal or finite-difference estimator) below :func:`gamma_bound`; reset warns with
            :class:`GammaWarning` when control_dt lambda_max(Gamma^1/2 M^-1 Gamma^1/2) / 2 >= 1 at
            ``plant.q0``. :func:`controllers.gamma_window` predicts the usable range of a gain's scale.
        kp: position gain of the target dynamics in 1/s^2, scalar or (n,), > 0.
        kd: velocity gain in 1/s, scalar or (n,), > 0.
        estimator: name, dict or instance (default ``"finite_difference"``: position-only).
        u0: initial torque (n,) or scalar in N m (default zeros). A nonzero u0 such as g(q0) is a model
            the caller brings in; the controller itself stays model-free.
        anti_windup: when True, the update starts from ``measurement.tau_applied`` (the torque the plant
            actually received after the harness's limits) instead of the unclipped u[k], so u cannot
            integrate past a torque limit. Default False: the paper's law.

    From the plant's reference model, as in an experiment file ([controller.params]), resolved at each
    :meth:`reset` (plant, control_dt) by :func:`resolve_model_keys`, the experiment files' own rule:

    - ``gamma="best"``: the fastest gain of the linearised loop that stays stable at twice the gain
      (:func:`controllers.gamma_best`);
    - ``gamma_fraction=f``: f x :func:`gamma_bound` (scalar shape), or f x the upper end of the shape's window;
    - ``gamma_shape="inertia"`` or one number per joint: Gamma = s x shape, s from ``gamma="best"``,
      ``gamma_fraction`` or a number ``gamma``;
    - ``u0="gravity"``: g(q0) from the reference model.

    The window is predicted about ``gamma_target`` (n,) rad (default ``plant.q0``; an experiment file uses the
    scenario's target, so give the same constant target for the same gain) with the physics step ``physics_dt`` s
    (default control_dt). After reset, ``gamma`` (and ``u0``) hold the numbers and ``model_knowledge`` says how the
    model gave them; :meth:`describe` adds the request as ``model_keys``.
    """

    name = "model_free"

    def __init__(
        self,
        gamma=None,
        kp=None,
        kd=None,
        estimator="finite_difference",
        u0=None,
        anti_windup: bool = False,
        *,
        gamma_fraction=None,
        gamma_shape=None,
        gamma_target=None,
        physics_dt: float | None = None,
    ) -> None:
        given = {"gamma": gamma if gamma_fraction is None else gamma_fraction, "kp": kp, "kd": kd}
        missing = [what for what, value in given.items() if value is None]
        if missing:
            raise ControllerError(
                f'controller {self.name!r} needs parameter(s) {", ".join(missing)} (gamma: a number, "best" or '
                "gamma_fraction=f)"
            )
        if isinstance(gamma, str) and gamma != "best":
            raise ControllerError(
                f"{self.name}: gamma must be a number, a 1-D per-joint array or a square matrix of numbers, or "
                f'"best", got {gamma!r}'
            )
        self._request = _model_request(gamma, gamma_fraction, gamma_shape, u0)
        numeric = gamma is not None and not isinstance(gamma, str)
        checked = gain_matrix(gamma, "gamma", self.name) if numeric else gamma  # a shape's scale is checked too
        self._gamma_from_model = isinstance(gamma, str) or gamma_fraction is not None or gamma_shape is not None
        self.gamma = gamma if self._gamma_from_model else checked
        self.kp = gain(kp, "kp", self.name)
        self.kd = gain(kd, "kd", self.name)
        self.u0 = u0 if "u0" in self._request else self._checked_u0(u0)
        self.anti_windup = bool(anti_windup)
        self.estimator = make_estimator(estimator)
        self._u = None
        self._where = {
            "dt": physics_dt,
            "target": None if gamma_target is None else np.asarray(gamma_target, dtype=float).copy(),
        }
        self.model_knowledge: dict[str, str] = {}

    def _checked_u0(self, u0):
        if u0 is None:
            return None
        a = np.array(u0, dtype=float)
        if a.ndim > 1 or not np.all(np.isfinite(a)):
            raise ControllerError(f"{self.name}: u0 must be None, a finite scalar or a (n,) array, got {u0!r}")
        return float(a) if a.ndim == 0 else a

    def _resolve(self, plant: "Plant", control_dt: float) -> None:
        """gamma and u0 from the plant's reference model (:func:`resolve_model_keys`), for a model-derived request."""
        params = {"kp": self.kp, "kd": self.kd, "estimator": self.estimator, **self._request}
        resolved, self.model_knowledge = resolve_model_keys(plant, control_dt, params, **self._where)
        if self._gamma_from_model:
            self.gamma = gain_matrix(resolved["gamma"], "gamma", self.name)
        if "u0" in self._request:
            self.u0 = self._checked_u0(resolved["u0"])

    def load(self, plant: "Plant", control_dt: float, q=None) -> float:
        """control_dt * lambda_max(Gamma^1/2 M(q)^-1 Gamma^1/2) / 2 at q (default plant.q0).

        Below 1 the gamma loop is stable at q (for a scalar gamma this is gamma / gamma_bound).
        """
        dt = check_dt(control_dt, self.name)
        gamma = per_joint(self.gamma, plant.n, "gamma", self.name, plant.name)
        m = plant.reference().mass_matrix(np.asarray(plant.q0 if q is None else q, dtype=float))
        if gamma.ndim == 2:  # the eigenvalues of Gamma M^-1: Gamma v = lambda M v
            from scipy.linalg import eigh

            s = eigh(gamma, m, eigvals_only=True)[-1]
        else:
            g = np.sqrt(gamma)
            s = np.linalg.eigvalsh(np.linalg.inv(m) * np.outer(g, g))[-1]
        return float(dt * s / 2.0)

    def check(self, plant: "Plant", control_dt: float, q=None) -> float:
        """Warn (:class:`GammaWarning`) if gamma exceeds the stability bound at q; returns :meth:`load`."""
        load = self.load(plant, control_dt, q)
        if load >= 1.0:
            where = "q0" if q is None else "q"
            warnings.warn(
                f"model_free: gamma = {jsonable(self.gamma)} is {load:.3g} x the discrete-time stability bound "
                f"(gamma_bound = {gamma_bound(plant, control_dt, q):.4g} = 2 / (control_dt lambda_max(M^-1)) "
                f"at {where} of {plant.name!r}, control_dt = {control_dt:g} s); expect divergence",
                GammaWarning,
                stacklevel=3,
            )
        return load

    def reset(self, plant: "Plant", control_dt: float) -> None:
        dt = check_dt(control_dt, self.name)
        if self._request:
            self._resolve(plant, dt)
        n = plant.n
        self._n = n
        self._dt = dt
        self._gamma = per_joint(self.gamma, n, "gamma", self.name, plant.name)
        self._gamma_dt = self._gamma * dt
        self._matrix = self._gamma.ndim == 2
        self._kp = per_joint(self.kp, n, "kp", self.name, plant.name)
        self._kd = per_joint(self.kd, n, "kd", self.name, plant.name)
        self._u = np.zeros(n) if self.u0 is None else per_joint(self.u0, n, "u0", self.name, plant.name)
        self._first = True
        self.estimator.reset(n, dt, np.asarray(plant.q0, dtype=float))
        self.check(plant, dt)

    def compute(self, measurement: Measurement) -> np.ndarray:
        if self._u is None:
            raise not_reset(self.name)
        e, u = self._error_and_input(measurement)
        self._u = u - (self._gamma_dt @ e if self._matrix else self._gamma_dt * e)
        return self._u.copy()

    def _error_and_input(self, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """The estimated acceleration error e_hat (eq. 20) and the input u[k] to update."""
        check_measurement(m, self._n, self.name)
        qd, qdd = self.estimator.update(m)
        # e = q''_hat - k with k = q''_ref - kp (q - q_ref) - kd (q'_hat - q'_ref), written without
        # temporaries for k (this runs every tick: each small-array operation costs ~0.5 us)
        e = qdd - m.qdd_ref + self._kp * (np.asarray(m.q) - m.q_ref) + self._kd * (qd - m.qd_ref)
        u = self._u
        if self.anti_windup and not self._first:
            u = np.asarray(m.tau_applied, dtype=float)
        self._first = False
        return e, u

    def batch_key(self) -> tuple:
        """Instances share a vectorised batch when both have a matrix gain or neither, and the same anti_windup."""
        if self._u is None:
            raise not_reset(self.name)
        return (self._matrix, self.anti_windup)

    @classmethod
    def batch(cls, instances: list["ModelFree"]) -> "ModelFreeBatch":
        """One :class:`controllers.base.BatchController` for B reset instances (gains, u0 and estimators may
        differ); row i is bit-identical to instance i's own compute."""
        return ModelFreeBatch(instances)

    def describe(self) -> dict[str, Any]:
        out = {
            "name": self.name,
            "gamma": _described(self.gamma),
            "kp": jsonable(self.kp),
            "kd": jsonable(self.kd),
            "estimator": self.estimator.describe(),
            "u0": _described(self.u0),
            "anti_windup": self.anti_windup,
        }
        if self._request:
            out["model_keys"] = dict(self._request)
            out["model_knowledge"] = dict(self.model_knowledge)
        return out

    def __repr__(self) -> str:
        return (
            f"ModelFree(gamma={_described(self.gamma)!r}, kp={jsonable(self.kp)!r}, kd={jsonable(self.kd)!r}, "
            f"estimator={self.estimator!r}, u0={_described(self.u0)!r}, anti_windup={self.anti_windup!r})"
        )


def _described(value):
    """jsonable, or a model-derived request (``"best"``, ``"gravity"``, None) not resolved yet as it is."""
    return value if value is None or isinstance(value, str) else jsonable(value)


class ModelFreeBatch:
    """B model-free controllers in one: the law of :meth:`ModelFree.compute` on (B, n) arrays.

    Scalar and per-joint gains are (B, n) and the update is elementwise; matrix gains are (B, n, n) and
    ``numpy.matmul`` of the stack makes, per case, the matrix-vector product the scalar form makes. The estimators
    are batched with :func:`controllers.batch.batch_estimators` (attribute ``estimator``)."""

    def __init__(self, instances: list[ModelFree]) -> None:
        for instance in instances:
            if instance._u is None:
                raise not_reset(instance.name)
        first = instances[0]
        self.name = first.name
        self._n = shared(instances, "_n", self.name)
        self._dt = shared(instances, "_dt", self.name)
        self._matrix = shared(instances, "_matrix", self.name)
        self.anti_windup = shared(instances, "anti_windup", self.name)
        self._first = shared(instances, "_first", self.name)
        self._gamma = stacked(instances, "_gamma")  # (B, n) or (B, n, n)
        self._gamma_dt = stacked(instances, "_gamma_dt")
        self._kp = stacked(instances, "_kp")
        self._kd = stacked(instances, "_kd")
        self._u = stacked(instances, "_u")
        self.estimator = batch_estimators([instance.estimator for instance in instances])
        self.size = len(instances)

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        e, u = self._error_and_input(measurement)
        self._u = u - (self._times(self._gamma_dt, e) if self._matrix else self._gamma_dt * e)
        return self._u.copy()

    @staticmethod
    def _times(matrices: np.ndarray, vectors: np.ndarray) -> np.ndarray:
        """(B, n, n) @ (B, n) row by row, as one stacked matrix-vector product."""
        return np.matmul(matrices, vectors[:, :, None])[:, :, 0]

    def _error_and_input(self, m: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        check_batch_shape(m, self.size, self._n, self.name)
        qd, qdd = self.estimator.update(m)
        e = qdd - m.qdd_ref + self._kp * (np.asarray(m.q) - m.q_ref) + self._kd * (qd - m.qd_ref)
        u = self._u
        if self.anti_windup and not self._first:
            u = np.asarray(m.tau_applied, dtype=float)
        self._first = False
        return e, u

    def keep(self, rows) -> None:
        for attribute in ("_gamma", "_gamma_dt", "_kp", "_kd", "_u"):
            setattr(self, attribute, getattr(self, attribute)[rows])
        self.estimator.keep(rows)
        self.size = len(rows)
