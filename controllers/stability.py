"""The stability window of the model-free gain: the whole discrete closed loop, linearised about a target.

The paper proves (Theorem 4.1) that the continuous loop is stable for gamma large enough; the discrete loop the
harness runs is stable only below an upper bound, and a small gain is slow or even unstable. This module predicts both
sides from the model. About a target q* (at rest, u* = g(q*)) the loop of ``harness.sim.loop.simulate`` is linear in the
deviations x = q - q*, v = q', w = u - g(q*):

- the plant, one physics step h (semi-implicit Euler, the rule of every engine; joint damping D explicit, as the
  harness applies it): v+ = v + h M^-1 (w - D v - G x), x+ = x + h v+, with M = M(q*) and G = dg/dq(q*) from
  Pinocchio (``plant.reference()``); Coriolis terms are quadratic in q' and vanish;
- zero-order hold: w is held for control_dt / h physics steps;
- the measurement: tick k reads (q_k, q'_k) after those steps, so the acceleration it sees is the response to the
  torque of the previous tick (the loop's one-step delay);
- the estimator's own linear dynamics (:func:`estimator_model`: ideal, finite_difference, savgol and kalman are
  linear; levant is a sliding-mode differentiator and is refused);
- the controller: e = q''_hat + kp x + kd q'_hat (a constant reference) and w+ = w - control_dt Gamma e (eq. 5/20).

With Gamma = s P for a gain *shape* P, the tick map is affine in s: Phi(s) = Phi0 + s Phi1, and every deviation
decays like rho(s)^k, rho the spectral radius (:meth:`LinearLoop.spectral_radius`). The window is
(:func:`gamma_window`):

- high: the smallest s > 0 where rho reaches 1 (past it the loop diverges, typically at the Nyquist rate);
- low: a settling requirement, since a small gain is slow (rho -> 1 as s -> 0: the joints swing almost unforced
  while u adapts) or even unstable (an undamped pendulum, or an arm held against gravity, drifts away faster than
  a slow u catches it): the smallest s whose response to a step settles within ``settling_time`` into
  ``reduction`` x the step (the response of the linear loop, from rest with u0 = g(q0); a step of any size, only
  its direction matters). It is what a run of that length shows as "tracked" with a band of reduction x step
  (``harness.verdict.metrics.tracking_metrics``). :meth:`LinearLoop.decay_time` is rho's view alone (how long the
  slowest
  mode takes to shrink by the factor): it ignores the transient of the target dynamics and how much of the slowest
  mode a step excites, so it misses a run's settling either way;
- best (:func:`gamma_best`): the s of smallest rho, the fastest predicted decay, among the gains that keep a gain
  margin (default 2: twice the gain is still stable). Without a margin the argmin sits at the upper end, since the
  slow modes keep speeding up (towards the target dynamics' own rate) until the fast mode goes unstable.

Shapes (``shape``): ``None`` or ``"scalar"`` (Gamma = s I, s is the paper's gamma); ``"inertia"`` (Gamma =
s diag(M(q))): it divides out each joint's inertia, so s (in 1/s) means the same for every joint and the window
no longer follows the lightest link; an (n,) pattern p (Gamma = s diag(p)); or an (n, n) symmetric
positive-definite pattern P.

:func:`controllers.gamma_bound` is the upper side of the delay-only model (e_u+ = (I - control_dt gamma M^-1) e_u),
which ignores kp, kd, the plant's own dynamics and the estimator; with the ideal or finite-difference estimator it
lies close to ``high`` (pendulum3: within 1 %). Noise, quantisation, torque limits and the nonlinear transient of a
large step are outside the linear model. Constrained plants are refused (their linearisation lives on the
constraint manifold). scipy is imported when a window is computed.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import ControllerError, check_dt, gain_matrix, per_joint
from controllers.linear_estimators import _OWNER, estimator_model

if TYPE_CHECKING:
    from plants import Plant

__all__ = [
    "LinearLoop",
    "SHAPES",
    "closed_loop",
    "estimator_model",
    "gain_pattern",
    "gamma_best",
    "gamma_window",
    "spectral_radius",
]

#: The named gain shapes (besides an explicit (n,) or (n, n) pattern).
SHAPES = ("scalar", "inertia")
#: Defaults of the settling requirement that defines the window's lower end.
SETTLING_TIME = 5.0  # s
REDUCTION = 1e-3
#: The default gain margin of :meth:`LinearLoop.best`: the gain may double (6 dB, the classical rule) and stay stable.
MARGIN = 2.0
#: A spectral radius within this of 1 counts as neutral, not stable: an undamped plant at s -> 0 has modes on the
#: unit circle (semi-implicit Euler is symplectic) that rounding puts a hair inside or outside.
_NEUTRAL = 1e-9
#: The scan of s before the roots are refined: from 1e-6 to 1e2 times the delay-only bound of the shape, 15 points
#: a decade (each point is one eigenvalue problem of size 3n + the estimator's states).
_SCAN = np.geomspace(1e-6, 1e2, 121)


# ---------------------------------------------------------------------------------------------------------
# the plant


def _plant_model(plant: "Plant", q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M(q) (n, n) kg m^2, dg/dq(q) (n, n) N m/rad (central differences of Pinocchio's g, step 1e-6 rad:
    error ~1e-10 relative) and the damping matrix (n, n) N m s/rad."""
    ref = plant.reference()
    mass = ref.mass_matrix(q)
    step = 1e-6
    stiffness = np.empty((plant.n, plant.n))
    for j in range(plant.n):
        dq = np.zeros(plant.n)
        dq[j] = step
        stiffness[:, j] = (ref.gravity(q + dq) - ref.gravity(q - dq)) / (2.0 * step)
    return mass, stiffness, np.diag(np.asarray(plant.damping, dtype=float))


def _held_plant(mass, stiffness, damping, h: float, substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of X = (x, v) over one control period: ``substeps`` semi-implicit Euler steps of h with w held."""
    n = mass.shape[0]
    inv = np.linalg.inv(mass)
    eye = np.eye(n)
    vel = eye - h * inv @ damping  # v+ = vel v - h M^-1 G x + h M^-1 w;  x+ = x + h v+
    a_step = np.block([[eye - h * h * inv @ stiffness, h * vel], [-h * inv @ stiffness, vel]])
    b_step = np.vstack([h * h * inv, h * inv])
    a, b = np.eye(2 * n), np.zeros((2 * n, n))
    for _ in range(substeps):
        a, b = a_step @ a, a_step @ b + b_step
    return a, b


# ---------------------------------------------------------------------------------------------------------
# gain shapes


def _configuration(plant: "Plant", q) -> np.ndarray:
    q = np.asarray(plant.q0 if q is None else q, dtype=float)
    if q.shape != (plant.n,) or not np.all(np.isfinite(q)):
        raise ControllerError(f"{_OWNER}: q has shape {q.shape} or non-finite values; expected ({plant.n},) finite rad")
    return q


def gain_pattern(plant: "Plant", shape: Any = None, q=None) -> np.ndarray:
    """The (n, n) pattern P of a gain shape (Gamma = s P): ``None``/``"scalar"`` I, ``"inertia"`` diag(M(q))
    (q default plant.q0), an (n,) pattern diag(p) or an (n, n) symmetric positive-definite P."""
    n = plant.n
    if shape is None or (isinstance(shape, str) and shape == "scalar"):
        return np.eye(n)
    if isinstance(shape, str):
        if shape == "inertia":
            return np.diag(np.diag(plant.reference().mass_matrix(_configuration(plant, q))))
        raise ControllerError(
            f"{_OWNER}: unknown gain shape {shape!r}; use 'scalar', 'inertia', (n,) or (n, n) numbers"
        )
    pattern = per_joint(gain_matrix(shape, "shape", _OWNER), n, "shape", _OWNER, plant.name)
    return pattern if pattern.ndim == 2 else np.diag(pattern)


def _shape_name(shape: Any) -> str:
    if shape is None or isinstance(shape, str):
        return shape or "scalar"
    return "pattern"


# ---------------------------------------------------------------------------------------------------------
# the closed loop


@dataclass(frozen=True, eq=False)
class LinearLoop:
    """The discrete closed loop linearised about q, as a function of the gain scale s (Gamma = s ``pattern``).

    Attributes:
        plant: the plant's name; q: (n,) rad, the linearisation point (the target).
        control_dt: s; substeps: physics steps per control period (dt = control_dt / substeps).
        shape: ``"scalar"``, ``"inertia"`` or ``"pattern"``; pattern: (n, n) P.
        estimator: the estimator's ``describe()``.
        base, slope: Phi0 and Phi1 ((3n + m) square, m the estimator's states): Phi(s) = base + s slope maps the
            state (x, v, estimator state, w) of one tick to the next.
        reference_scale: 2 / (control_dt lambda_max(P^1/2 M^-1 P^1/2)), the delay-only bound of this shape (for a
            scalar shape, ``gamma_bound``); the scans run relative to it.
        gravity_stiffness: dg/dq at q, (n, n) N m/rad (a step's initial torque error, u0 = g(q0), is -G step).
    """

    plant: str
    q: tuple[float, ...]
    control_dt: float
    substeps: int
    shape: str
    pattern: np.ndarray
    estimator: dict
    base: np.ndarray
    slope: np.ndarray
    reference_scale: float
    gravity_stiffness: np.ndarray

    # -- the map
    def matrix(self, s: float) -> np.ndarray:
        """Phi(s), the tick-to-tick map of the deviations."""
        return self.base + float(s) * self.slope

    def spectral_radius(self, s: float) -> float:
        """max |eig Phi(s)|: every deviation decays like rho^k per tick when < 1."""
        return float(np.max(np.abs(np.linalg.eigvals(self.matrix(s)))))

    def decay_time(self, s: float, reduction: float = REDUCTION) -> float:
        """Time in s for the slowest mode to shrink by ``reduction``: control_dt ln(reduction) / ln(rho(s));
        inf if rho >= 1. Not the settling of a particular step (see :meth:`settling_time`)."""
        rho = self.spectral_radius(s)
        if rho >= 1.0:
            return math.inf
        return self.control_dt * math.log(reduction) / math.log(rho) if rho > 0 else self.control_dt

    def settling_time(self, s: float, step=None, reduction: float = REDUCTION, horizon: float | None = None) -> float:
        """When the linear loop's response to ``step`` enters the band reduction x max|step| for good, in s.

        The response starts at rest at q - step with u = g(q - step) (linearised: the model-free loop given
        ``u0 = "gravity"``; for a plant hanging at rest that is u0 = 0) and heads for q. ``step`` (n,) rad, default
        the same step on every joint; only its direction matters (the loop is linear). "For good" is checked up to
        ``horizon`` s (default: 10 x the time the slowest mode needs to shrink by 10, at least 1 s). inf if the
        loop is unstable."""
        n = len(self.q)
        step = np.ones(n) if step is None else np.asarray(step, dtype=float).reshape(n)
        size = float(np.max(np.abs(step)))
        if not size > 0:
            raise ControllerError(f"{_OWNER}: step = {step.tolist()} must not be zero")
        if self.spectral_radius(s) >= 1.0 - _NEUTRAL:
            return math.inf
        if horizon is None:
            horizon = max(1.0, 10.0 * self.decay_time(s, 0.1))
        errors = self._errors(s, -step, -self.gravity_stiffness @ step, int(math.ceil(horizon / self.control_dt)))
        outside = np.flatnonzero(errors > reduction * size)
        return 0.0 if not len(outside) else float((outside[-1] + 1) * self.control_dt)

    def _errors(self, s: float, q_error, u_error, ticks: int, block: int = 512) -> np.ndarray:
        """max_j |x_j| at ticks 0 .. ticks of the response from :meth:`initial_state`: ``block`` ticks by stepping,
        the rest a block at a time through Phi^block (a few matrix products instead of a Python loop per tick)."""
        n = len(self.q)
        phi = self.matrix(s)
        states = np.empty((phi.shape[0], block))
        states[:, 0] = self.initial_state(q_error, u_error)
        for k in range(1, block):
            states[:, k] = phi @ states[:, k - 1]
        jump = np.linalg.matrix_power(phi, block)
        out = [np.max(np.abs(states[:n]), axis=0)]
        for _ in range(ticks // block):
            states = jump @ states
            out.append(np.max(np.abs(states[:n]), axis=0))
        return np.concatenate(out)[: ticks + 1]

    def gain(self, s: float) -> float | np.ndarray:
        """Gamma = s P in the controller's form: a float for the scalar shape, (n,) for a diagonal pattern,
        (n, n) otherwise."""
        if self.shape == "scalar":
            return float(s)
        diagonal = np.diag(self.pattern)
        if np.array_equal(self.pattern, np.diag(diagonal)):
            return float(s) * diagonal
        return float(s) * self.pattern

    def initial_state(self, q_error, u_error) -> np.ndarray:
        """The loop's state at rest at x = ``q_error`` (n,) rad with w = ``u_error`` (n,) N m: the estimator holds
        what it would read at rest there (its fixed point), as after ``reset`` with q0 = q* + q_error."""
        n = len(self.q)
        x0 = np.asarray(q_error, dtype=float).reshape(n)
        y0 = np.concatenate([x0, np.zeros(n)])
        m = self.base.shape[0] - 3 * n
        a_est = self.base[2 * n : 2 * n + m, 2 * n : 2 * n + m]
        b_est = self.base[2 * n : 2 * n + m, : 2 * n]
        z0 = np.linalg.solve(np.eye(m) - a_est, b_est @ y0) if m else np.zeros(0)
        return np.concatenate([y0, z0, np.asarray(u_error, dtype=float).reshape(n)])

    def response(self, s: float, q_error, u_error, ticks: int) -> np.ndarray:
        """Position errors (ticks + 1, n) rad of the linear loop from :meth:`initial_state` (a step of -q_error to
        the target starts at q_error), one row per control tick as ``harness.simulate`` records them."""
        n = len(self.q)
        phi = self.matrix(s)
        state = self.initial_state(q_error, u_error)
        out = np.empty((int(ticks) + 1, n))
        out[0] = state[:n]
        for k in range(1, int(ticks) + 1):
            state = phi @ state
            out[k] = state[:n]
        return out

    # -- the window
    def _scan(self) -> tuple[np.ndarray, np.ndarray]:
        cached = self.__dict__.get("_scan_cache")
        if cached is None:
            s = self.reference_scale * _SCAN
            rho = np.array([self.spectral_radius(v) for v in s])
            cached = (s, rho)
            object.__setattr__(self, "_scan_cache", cached)
        return cached

    def upper_bracket(self) -> tuple[float, float]:
        """(low, high): two neighbouring scan gains with rho(low) < 1 <= rho(high), the first such pair above the
        stable small gains; :meth:`upper` lies in [low, high]. No root finding (no scipy)."""
        s, i = self._upper_index()
        return float(s[i - 1]), float(s[i])

    def upper(self) -> float:
        """The window's upper end: the smallest s above the stable small gains where rho(s) reaches 1."""
        from scipy.optimize import brentq

        low, high = self.upper_bracket()
        return float(brentq(lambda v: self.spectral_radius(v) - 1.0, low, high, xtol=1e-12 * high, rtol=1e-12))

    def _upper_index(self) -> tuple[np.ndarray, int]:
        """The scan's gains s and the index i of the first gain with rho >= 1 above the stable small gains."""
        s, rho = self._scan()
        stable = np.flatnonzero(rho < 1.0 - _NEUTRAL)
        if not len(stable):
            raise ControllerError(
                f"{_OWNER}: {self._what()}: no gain of this shape is stable (smallest rho "
                f"{rho.min():.6g} over s = {s[0]:.3g} .. {s[-1]:.3g})"
            )
        after = np.flatnonzero((rho >= 1.0) & (np.arange(len(s)) > stable[0]))
        if not len(after):
            raise ControllerError(
                f"{_OWNER}: {self._what()}: rho < 1 up to s = {s[-1]:.3g} (100 x the delay-only "
                "bound); no upper end found"
            )
        return s, int(after[0])

    def best(self, margin: float = MARGIN) -> float:
        """The fastest predicted decay (smallest rho) among the gains that stay stable when multiplied by
        ``margin`` (s <= upper / margin). margin = 1 gives the plain argmin, which sits at the cliff: the slow modes
        speed up until the fast mode goes unstable, so it has no room for M(q) changing along a trajectory."""
        from scipy.optimize import minimize_scalar

        if not (margin >= 1 and math.isfinite(margin)):
            raise ControllerError(f"{_OWNER}: margin = {margin!r} must be a number >= 1 (a gain margin)")
        top = self.upper() / margin
        s, rho = self._scan()
        inside = np.flatnonzero(s < top)
        if not len(inside):
            return top
        i = inside[np.argmin(rho[inside])]
        lo, hi = math.log(s[max(i - 1, 0)]), math.log(min(s[min(i + 1, len(s) - 1)], top))
        found = minimize_scalar(
            lambda x: self.spectral_radius(math.exp(x)), bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}
        )
        candidates = [
            (rho[i], float(s[i])),
            (float(found.fun), float(math.exp(found.x))),
            (self.spectral_radius(top), top),
        ]
        return min(candidates)[1]

    def lower(self, settling_time: float = SETTLING_TIME, reduction: float = REDUCTION, step=None) -> float:
        """The window's lower end: the smallest s whose response to ``step`` settles into reduction x max|step|
        within ``settling_time`` s (see :meth:`settling_time`; found on the scan below the upper end, then
        bisected to 1e-6 relative)."""
        if not (settling_time > 0 and math.isfinite(settling_time)):
            raise ControllerError(f"{_OWNER}: settling_time = {settling_time!r} s must be a positive number")
        if not (0 < reduction < 1):
            raise ControllerError(f"{_OWNER}: reduction = {reduction!r} must be in (0, 1)")
        high = self.upper()
        s, rho = self._scan()
        candidates = s[(s < high) & (rho < 1.0 - _NEUTRAL)]
        grid = candidates[:: max(1, len(candidates) // 60)]  # ~60 responses; each costs a few ms

        def settles(v: float) -> bool:
            return self.settling_time(v, step, reduction) <= settling_time

        first = next((i for i, v in enumerate(grid) if settles(v)), None)
        if first is None:
            fastest = min(grid, key=lambda v: self.settling_time(v, step, reduction))
            raise ControllerError(
                f"{_OWNER}: {self._what()}: no gain of this shape settles within {settling_time:g} s to {reduction:g} "
                f"of its step; the fastest on the scan (s = {fastest:.4g}) needs "
                f"{self.settling_time(fastest, step, reduction):.3g} s"
            )
        if first == 0:
            below = np.flatnonzero(s < grid[0])
            lo = s[below[-1]] if len(below) else 0.0
            if lo == 0.0 or settles(lo):
                raise ControllerError(
                    f"{_OWNER}: {self._what()}: even s = {grid[0]:.3g} settles within "
                    f"{settling_time:g} s; no lower end on the scan"
                )
        else:
            lo = grid[first - 1]
        hi = grid[first]
        while hi - lo > 1e-6 * hi:  # bisection: settles(hi), not settles(lo)
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if settles(mid) else (mid, hi)
        return float(hi)

    def window(
        self, settling_time: float = SETTLING_TIME, reduction: float = REDUCTION, step=None
    ) -> tuple[float, float]:
        """(lower, upper)."""
        return self.lower(settling_time, reduction, step), self.upper()

    def _what(self) -> str:
        return f"plant {self.plant!r}, {self.shape} gain, estimator {self.estimator.get('name')!r}"


def closed_loop(
    plant: "Plant",
    control_dt: float,
    *,
    kp,
    kd,
    estimator: Any = "finite_difference",
    q=None,
    shape: Any = None,
    dt: float | None = None,
) -> LinearLoop:
    """The linearised discrete closed loop of the model-free controller (see the module docstring).

    Args:
        plant: an unconstrained plant (its Pinocchio reference model gives M, dg/dq and the damping).
        control_dt: control period in s; dt: physics step in s (default control_dt), control_dt a multiple of it.
        kp (1/s^2), kd (1/s): scalar or (n,), the controller's target-dynamics gains.
        estimator: a name, dict or instance (see :func:`estimator_model`).
        q: the target (n,) rad to linearise about (default ``plant.q0``); also where ``"inertia"`` reads M.
        shape: the gain shape (see :func:`gain_pattern`).
    """
    from controllers._common import gain
    from controllers.estimators import make_estimator

    period = check_dt(control_dt, _OWNER)
    step = period if dt is None else check_dt(dt, _OWNER)
    ratio = period / step
    substeps = int(round(ratio))
    if substeps < 1 or abs(ratio - substeps) > 1e-9 * ratio:
        raise ControllerError(f"{_OWNER}: control_dt = {period:g} s is not a whole multiple of dt = {step:g} s")
    if plant.constraints:
        raise ControllerError(
            f"{_OWNER}: plant {plant.name!r} has constraints; the window is predicted for unconstrained plants only"
        )
    n = plant.n
    qstar = _configuration(plant, q)
    kp_diag = np.diag(per_joint(gain(kp, "kp", _OWNER), n, "kp", _OWNER, plant.name))
    kd_diag = np.diag(per_joint(gain(kd, "kd", _OWNER), n, "kd", _OWNER, plant.name))
    est = make_estimator(copy.deepcopy(estimator) if not isinstance(estimator, (str, dict)) else estimator)
    a_est, b_est, c_est, d_est = estimator_model(est, n, period)
    pattern = gain_pattern(plant, shape, qstar)
    mass, stiffness, damping = _plant_model(plant, qstar)
    a_plant, b_plant = _held_plant(mass, stiffness, damping, step, substeps)
    m = a_est.shape[0]
    # e = q''_hat + kp x + kd q'_hat = e_y y + e_z z with y = (x, v) and (q'_hat, q''_hat) = C z + D y
    select = np.hstack([kd_diag, np.eye(n)])  # (q'_hat, q''_hat) -> kd q'_hat + q''_hat
    e_y = select @ d_est + np.hstack([kp_diag, np.zeros((n, n))])
    e_z = select @ c_est
    size = 3 * n + m
    base = np.zeros((size, size))
    X, Z, W = slice(0, 2 * n), slice(2 * n, 2 * n + m), slice(2 * n + m, size)
    base[X, X] = a_plant
    base[X, W] = b_plant
    base[Z, X] = b_est
    base[Z, Z] = a_est
    base[W, W] = np.eye(n)
    # w+ = w - control_dt s P e;  X+ = A X + B w+
    slope = np.zeros((size, size))
    dw = -period * pattern @ np.hstack([e_y, e_z])  # d(w+)/d(X, z) per unit s
    slope[W, : 2 * n + m] = dw
    slope[X, : 2 * n + m] = b_plant @ dw
    root = np.linalg.cholesky(pattern)
    load = float(np.linalg.eigvalsh(root.T @ np.linalg.inv(mass) @ root)[-1])
    return LinearLoop(
        plant=plant.name,
        q=tuple(float(v) for v in qstar),
        control_dt=period,
        substeps=substeps,
        shape=_shape_name(shape),
        pattern=pattern,
        estimator=est.describe(),
        base=base,
        slope=slope,
        reference_scale=2.0 / (period * load),
        gravity_stiffness=stiffness,
    )


def gamma_window(
    plant: "Plant",
    control_dt: float,
    *,
    kp,
    kd,
    estimator: Any = "finite_difference",
    q=None,
    shape: Any = None,
    dt: float | None = None,
    settling_time: float = SETTLING_TIME,
    reduction: float = REDUCTION,
    step=None,
) -> tuple[float, float]:
    """(low, high): the gain scales s (Gamma = s P for ``shape``) that keep the linearised loop stable and settle.

    high: where the spectral radius reaches 1. low: the smallest s whose response to ``step`` (n,) rad (default the
    same step on every joint; only its direction matters) stays within ``reduction`` (default 1e-3) of the step
    from ``settling_time`` (default 5 s) on, started at rest with u0 = g(q0) (see
    :meth:`LinearLoop.settling_time`). For the scalar shape s is gamma in N m/s per rad/s^2; for ``"inertia"`` it
    is in 1/s (Gamma = s diag M(q)). Other arguments as :func:`closed_loop`. Raises ControllerError when the
    window is empty (the message says how long the fastest gain needs) or the loop cannot be linearised (levant,
    a constrained plant).

    >>> low, high = gamma_window(plants.get("pendulum3"), 1e-3, kp=25.0, kd=10.0)   # doctest: +SKIP
    """
    loop = closed_loop(plant, control_dt, kp=kp, kd=kd, estimator=estimator, q=q, shape=shape, dt=dt)
    return loop.window(settling_time, reduction, step)


def gamma_best(
    plant: "Plant",
    control_dt: float,
    *,
    kp,
    kd,
    estimator: Any = "finite_difference",
    q=None,
    shape: Any = None,
    dt: float | None = None,
    margin: float = MARGIN,
) -> float:
    """The gain scale s with the fastest predicted decay (smallest spectral radius) among those that stay stable
    when multiplied by ``margin`` (default 2; see :meth:`LinearLoop.best`); arguments as :func:`closed_loop`.
    ``closed_loop(...).gain(s)`` turns it into the controller's gamma."""
    loop = closed_loop(plant, control_dt, kp=kp, kd=kd, estimator=estimator, q=q, shape=shape, dt=dt)
    return loop.best(margin)


def spectral_radius(
    plant: "Plant",
    control_dt: float,
    gamma,
    *,
    kp,
    kd,
    estimator: Any = "finite_difference",
    q=None,
    dt: float | None = None,
) -> float:
    """The spectral radius of the linearised loop for a given gamma (scalar, (n,) or (n, n)); < 1 is stable."""
    value = gain_matrix(gamma, "gamma", _OWNER)
    shape = None if np.ndim(value) == 0 else value
    scale = float(value) if np.ndim(value) == 0 else 1.0
    loop = closed_loop(plant, control_dt, kp=kp, kd=kd, estimator=estimator, q=q, shape=shape, dt=dt)
    return loop.spectral_radius(scale)
