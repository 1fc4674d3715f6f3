"""Causal estimators of q' and q'' from sampled joint positions (the paper's section IV-C, eq. 20).

Every estimator implements :class:`controllers.base.Estimator`: ``reset(n, dt, q0)`` once per run, then
``update(measurement)`` once per sample, returning ``(qd_hat, qdd_hat)``, (n,) each in rad/s and rad/s^2,
from this and earlier samples only. ``reset`` clears every state, so a run repeated gives identical output.

- ``ideal``: the engine's true q' and mean q'' (the paper's full-state case; not position-only). No lag.
- ``finite_difference``: backward differences of q. Lag dt/2 on q', dt on q''; noise gain 1/dt, 1/dt^2.
- ``savgol``: causal end-point Savitzky-Golay fit over the last ``window`` samples. No lag for
  polynomials of degree <= order; moderate noise gain.
- ``levant``: Levant's second-order robust exact differentiator (sliding mode). Exact after a
  finite-time transient if |q'''| <= L; lowest noise gain of the set on smooth signals.
- ``kalman``: per-joint constant-acceleration Kalman filter (steady-state gain). Lag set by jerk_psd.

Measured on q = 0.5 sin(2 pi t) rad at 1 ms with 1e-4 rad noise, rms error of q'' (rad/s^2): finite
differences 247, savgol 18.0, kalman 3.3, levant 1.6 (tests/controllers/conftest.py). In the model-free
loop, though, a lagging estimator lowers the usable gamma far below ``gamma_bound`` (see model_free).

Use :func:`make_estimator` to build one from a name (``ESTIMATORS`` lists them) and keyword parameters.
scipy is imported only by the estimators that need it, when they are reset.

Every built-in estimator also has a vectorised form for the batched loop: ``Cls.batch(instances)`` builds one
:class:`controllers.base.BatchEstimator` from B reset instances (``batch_key()`` says which instances can share
one: the same time step, savgol window and order, Levant substeps). Its rows are bit-identical to the instances'
own updates: the arithmetic is elementwise, and the savgol and Kalman products run as stacked ``numpy.matmul``
calls, which make the same BLAS call per case as the scalar form.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

import numpy as np

from controllers.base import BatchMeasurement, Estimator, Measurement
from controllers.batch import check_batch_shape, shared, stacked
from simxval.registry import Registry, UnknownNameError, accept_class

__all__ = [
    "ESTIMATORS",
    "EstimatorError",
    "FiniteDifference",
    "Ideal",
    "Kalman",
    "Levant",
    "SavitzkyGolay",
    "UnknownEstimatorError",
    "estimator_names",
    "make_estimator",
    "register_estimator",
    "unregister_estimator",
]


class EstimatorError(ValueError):
    """A bad estimator name, parameter or use (a ValueError, so ``except ValueError`` catches it)."""


class _Base:
    """Shared bookkeeping: ``n``, ``dt`` and ``q0`` after reset, and a guard against update-before-reset."""

    name = "base"

    def __init__(self) -> None:
        self._n: int | None = None
        self._dt = 0.0
        self._q0 = np.zeros(0)

    def reset(self, n: int, dt: float, q0) -> None:
        n = int(n)
        dt = float(dt)
        if n < 1:
            raise EstimatorError(f"{self.name}: n must be >= 1, got {n}")
        if not (np.isfinite(dt) and dt > 0.0):
            raise EstimatorError(f"{self.name}: dt must be a positive number of seconds, got {dt!r}")
        q0 = np.asarray(q0, dtype=float).reshape(-1) if np.ndim(q0) else np.full(n, float(q0))
        if q0.shape != (n,):
            raise EstimatorError(f"{self.name}: q0 has shape {q0.shape}, expected ({n},)")
        self._n, self._dt, self._q0 = n, dt, q0.copy()

    def _q(self, measurement: Measurement) -> np.ndarray:
        if self._n is None:
            raise EstimatorError(f"{self.name}: update() called before reset(n, dt, q0)")
        q = np.asarray(measurement.q, dtype=float)
        if q.shape != (self._n,):
            raise EstimatorError(f"{self.name}: measurement.q has shape {q.shape}, expected ({self._n},)")
        return q

    def _params(self) -> dict[str, Any]:
        return {}

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, **self._params()}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"{type(self).__name__}({args})"


class Ideal(_Base):
    """The full-state case of the paper: returns ``measurement.qd_true`` and ``measurement.qdd_true``.

    No parameters. qd_hat is the engine's true q' (rad/s) at the tick; qdd_hat is the true *mean*
    acceleration over the last control interval (rad/s^2; zeros at the first tick), so it lags the
    instantaneous q'' by about control_dt / 2 for a smooth signal. Not a position-only estimator.
    """

    name = "ideal"

    def update(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        self._q(measurement)
        return (np.array(measurement.qd_true, dtype=float), np.array(measurement.qdd_true, dtype=float))

    @classmethod
    def batch(cls, instances: list["Ideal"]) -> "_IdealBatch":
        """The vectorised form of B reset instances (see :class:`controllers.base.BatchEstimator`)."""
        return _IdealBatch(instances)


class FiniteDifference(_Base):
    """Backward differences of the measured positions.

    qd_hat = (q_k - q_{k-1}) / dt, qdd_hat = (q_k - 2 q_{k-1} + q_{k-2}) / dt^2, with ``q0`` (from reset)
    standing in for the samples before the first, so a run that starts at rest at q0 reads zeros.

    No parameters. Lag: dt/2 on q', dt on q''. Error on a smooth noise-free signal: |q''| dt / 2 on q'
    and |q'''| dt on q''. Noise of std s on q becomes std sqrt(2) s / dt on q' and sqrt(6) s / dt^2 on
    q'' (1e-4 rad at 1 ms: 0.14 rad/s and 245 rad/s^2).

    For a plant integrated by semi-implicit Euler (q+ = q + dt q'+) sampled noise-free at its own step
    (control_dt == dt), these differences equal the engine's q' and mean q'' exactly, i.e. the
    ``ideal`` estimator up to rounding.
    """

    name = "finite_difference"

    def reset(self, n: int, dt: float, q0) -> None:
        super().reset(n, dt, q0)
        self._q1 = self._q0.copy()  # q_{k-1}
        self._q2 = self._q0.copy()  # q_{k-2}

    def update(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        q = self._q(measurement)
        qd = (q - self._q1) / self._dt
        qdd = (q - 2.0 * self._q1 + self._q2) / self._dt**2
        self._q2, self._q1 = self._q1, q.copy()
        return qd, qdd

    def batch_key(self) -> tuple:
        return (self._dt,)

    @classmethod
    def batch(cls, instances: list["FiniteDifference"]) -> "_FiniteDifferenceBatch":
        """The vectorised form of B reset instances with one time step."""
        return _FiniteDifferenceBatch(instances)


class SavitzkyGolay(_Base):
    """Causal end-point Savitzky-Golay differentiator.

    Fits a polynomial of degree ``order`` to the last ``window`` samples (least squares) and returns its
    first and second derivatives at the newest sample: ``scipy.signal.savgol_coeffs(window, order,
    deriv=d, delta=dt, pos=window - 1, use="dot")`` for d = 1, 2 dotted with the ring buffer, which
    reset pre-fills with q0.

    Parameters:
        window: odd number of samples, > order (default 15: 14 ms of history at 1 ms).
        order: polynomial degree, 2 <= order (default 3).

    Lag: none for signals that are polynomials of degree <= order over the window; for others the bias
    grows like window^(order+1-d) dt^(order+1-d). Noise gain at 1 ms, window 15, order 3: a std of
    1e-4 rad on q gives std 0.053 rad/s on q' and 17.8 rad/s^2 on q'' (end-point fits amplify noise
    more than centred ones).
    """

    name = "savgol"

    def __init__(self, window: int = 15, order: int = 3) -> None:
        super().__init__()
        if isinstance(window, bool) or int(window) != window or window < 3 or window % 2 == 0:
            raise EstimatorError(f"savgol: window must be an odd integer >= 3, got {window!r}")
        if isinstance(order, bool) or int(order) != order or not 2 <= order < window:
            raise EstimatorError(f"savgol: order must be an integer with 2 <= order < window ({window}), got {order!r}")
        self.window = int(window)
        self.order = int(order)

    def _params(self) -> dict[str, Any]:
        return {"window": self.window, "order": self.order}

    def reset(self, n: int, dt: float, q0) -> None:
        from scipy.signal import savgol_coeffs

        super().reset(n, dt, q0)
        w = self.window
        self._c1 = savgol_coeffs(w, self.order, deriv=1, delta=dt, pos=w - 1, use="dot")
        self._c2 = savgol_coeffs(w, self.order, deriv=2, delta=dt, pos=w - 1, use="dot")
        self._buf = np.tile(self._q0, (w, 1))  # (window, n) ring buffer
        self._head = 0  # index of the oldest sample

    def update(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        q = self._q(measurement)
        w = self.window
        self._buf[self._head] = q
        self._head = (self._head + 1) % w
        # chronological order: oldest first, newest (q) last
        order = (np.arange(w) + self._head) % w
        hist = self._buf[order]
        return self._c1 @ hist, self._c2 @ hist

    def batch_key(self) -> tuple:
        return (self.window, self.order, self._dt)

    @classmethod
    def batch(cls, instances: list["SavitzkyGolay"]) -> "_SavitzkyGolayBatch":
        """The vectorised form of B reset instances with one window, order and time step."""
        return _SavitzkyGolayBatch(instances)


class Levant(_Base):
    """Levant's second-order robust exact differentiator (A. Levant, Int. J. Control 76(9/10), 2003).

    States z0 ~ q, z1 ~ q', z2 ~ q'' per joint, driven by the sample f = q_k held over the interval:

        v0  = -l2 L^(1/3) |z0 - f|^(2/3) sgn(z0 - f) + z1,     z0' = v0
        v1  = -l1 L^(1/2) |z1 - v0|^(1/2) sgn(z1 - v0) + z2,   z1' = v1
        z2' = -l0 L sgn(z2 - v1)

    with (l2, l1, l0) = (3, 1.5, 1.1), integrated by explicit Euler with ``substeps`` steps of
    dt / substeps per sample. Returns (z1, z2) after the update. Starts from z0 = q0, z1 = z2 = 0.

    Over the interval [t_{k-1}, t_k] the input f is interpolated linearly between q_{k-1} and q_k (both
    known at t_k, so still causal and without lag). Holding q_k instead makes the substeps harmful: z0
    settles on the stale sample and the staircase acts like noise of amplitude |q'| dt (measured on a
    1 Hz, 0.5 rad sine: q'' error 5.6 rad/s^2 held vs 0.41 interpolated, and 0.42 with one substep).

    Parameters:
        L: Lipschitz constant of q'', i.e. an upper bound on |q'''| in rad/s^3 (default 200: a 1 Hz sine
            has |q'''| = 248 A, so amplitudes up to 0.8 rad). A step reference has unbounded jerk at the
            step, so the differentiator loses exactness for a transient there. Exactness needs |q'''| <= L; a larger
            L converges faster but passes more noise (error on q'' ~ L^(2/3) s^(1/3) for noise std s) and chatters more
            (~ L dt on q'').
        substeps: explicit-Euler substeps per sample (default 10), integer >= 1.
        interpolate: interpolate the input over the substeps (default True) rather than hold q_k.

    Lag: none after finite-time convergence (a transient of roughly (|initial error| / L)^(1/3) s);
    residual error after convergence is O(L dt) on q'' and O(L dt^2) on q' without noise.
    """

    name = "levant"
    GAINS = (3.0, 1.5, 1.1)  # (l2, l1, l0) of Levant 2003 for the 2nd-order differentiator

    def __init__(self, L: float = 200.0, substeps: int = 10, interpolate: bool = True) -> None:
        super().__init__()
        if not (np.isfinite(L) and L > 0):
            raise EstimatorError(f"levant: L must be a positive bound on |q'''| in rad/s^3, got {L!r}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise EstimatorError(f"levant: substeps must be an integer >= 1, got {substeps!r}")
        self.L = float(L)
        self.substeps = int(substeps)
        self.interpolate = bool(interpolate)

    def _params(self) -> dict[str, Any]:
        return {"L": self.L, "substeps": self.substeps, "interpolate": self.interpolate}

    def reset(self, n: int, dt: float, q0) -> None:
        super().reset(n, dt, q0)
        self._z0 = self._q0.copy()
        self._z1 = np.zeros(n)
        self._z2 = np.zeros(n)
        self._f_prev = None

    def update(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        f = self._q(measurement)
        l2, l1, l0 = self.GAINS
        L = self.L
        a2, a1, a0 = l2 * L ** (1.0 / 3.0), l1 * L**0.5, l0 * L
        h = self._dt / self.substeps
        z0, z1, z2 = self._z0, self._z1, self._z2
        f_prev = self._f_prev if self._f_prev is not None else f
        for i in range(self.substeps):
            # the input over the interval: linear between the previous and this sample (causal: both are
            # known now); a held sample would act like noise of amplitude |q'| dt on the differentiator
            e0 = z0 - (f_prev + (i + 1) / self.substeps * (f - f_prev) if self.interpolate else f)
            v0 = -a2 * np.abs(e0) ** (2.0 / 3.0) * np.sign(e0) + z1
            e1 = z1 - v0
            v1 = -a1 * np.sqrt(np.abs(e1)) * np.sign(e1) + z2
            z0 = z0 + h * v0
            z1 = z1 + h * v1
            z2 = z2 - h * a0 * np.sign(z2 - v1)
        self._z0, self._z1, self._z2 = z0, z1, z2
        self._f_prev = f
        return z1.copy(), z2.copy()

    def _scaled_gains(self) -> tuple[float, float, float]:
        """(l2 L^(1/3), l1 L^(1/2), l0 L), as update computes them."""
        l2, l1, l0 = self.GAINS
        L = self.L
        return l2 * L ** (1.0 / 3.0), l1 * L**0.5, l0 * L

    def batch_key(self) -> tuple:
        return (self.substeps, self.interpolate, self._dt)

    @classmethod
    def batch(cls, instances: list["Levant"]) -> "_LevantBatch":
        """The vectorised form of B reset instances with one substep count, input mode and time step (L may
        differ)."""
        return _LevantBatch(instances)


class Kalman(_Base):
    """Per-joint constant-acceleration Kalman filter with its steady-state gain.

    State [q, q', q''] per joint, driven by white jerk of spectral density ``jerk_psd`` (the exact
    discretisation: Q = jerk_psd [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2,
    dt]]) and measured through q with white noise of std ``noise_std``. The gain is the steady-state one
    (``scipy.linalg.solve_discrete_are`` at reset), so the filter is a fixed linear filter: no
    initial-covariance parameter, deterministic and cheap. It starts from [q0, 0, 0].

    Parameters:
        jerk_psd: white-jerk spectral density in rad^2/s^5 (default 1e4); scalar or (n,) per joint.
        noise_std: position noise std in rad (default 1e-4); scalar or (n,) per joint.

    Lag: the filter's bandwidth is about (jerk_psd / (noise_std^2 dt))^(1/6) rad/s (defaults at 1 ms:
    ~ 316 rad/s, i.e. a few ms of lag on q''); raise jerk_psd for less lag and more noise.
    """

    name = "kalman"

    def __init__(self, jerk_psd=1e4, noise_std=1e-4) -> None:
        super().__init__()
        for what, v in (("jerk_psd", jerk_psd), ("noise_std", noise_std)):
            a = np.asarray(v, dtype=float)
            if a.ndim > 1 or a.size == 0 or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise EstimatorError(f"kalman: {what} must be a positive scalar or (n,) array, got {v!r}")
        self.jerk_psd = jerk_psd
        self.noise_std = noise_std

    def _params(self) -> dict[str, Any]:
        return {"jerk_psd": _jsonable(self.jerk_psd), "noise_std": _jsonable(self.noise_std)}

    def reset(self, n: int, dt: float, q0) -> None:
        from scipy.linalg import solve_discrete_are

        super().reset(n, dt, q0)
        psd = _per_joint(self.jerk_psd, n, "kalman: jerk_psd")
        std = _per_joint(self.noise_std, n, "kalman: noise_std")
        F = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        Q1 = np.array(
            [
                [dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                [dt**3 / 6.0, dt**2 / 2.0, dt],
            ]
        )
        H = np.array([[1.0, 0.0, 0.0]])
        gains = np.empty((n, 3))
        cache: dict[tuple[float, float], np.ndarray] = {}
        for j in range(n):
            key = (psd[j], std[j])
            if key not in cache:
                # the filter's a-priori covariance solves the DARE of the dual (estimation) problem
                P = solve_discrete_are(F.T, H.T, psd[j] * Q1, np.array([[std[j] ** 2]]))
                cache[key] = (P @ H.T / (H @ P @ H.T + std[j] ** 2)).ravel()
            gains[j] = cache[key]
        self._F = F
        self._K = gains  # (n, 3)
        self._x = np.zeros((n, 3))
        self._x[:, 0] = self._q0
        self._first = True

    def update(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        q = self._q(measurement)
        # predict (the first sample is the one the initial state describes: no prediction before it)
        x = self._x if self._first else self._x @ self._F.T
        self._first = False
        x = x + self._K * (q - x[:, 0])[:, None]
        self._x = x
        return x[:, 1].copy(), x[:, 2].copy()

    def batch_key(self) -> tuple:
        return (self._dt,)

    @classmethod
    def batch(cls, instances: list["Kalman"]) -> "_KalmanBatch":
        """The vectorised form of B reset instances with one time step (the gains may differ)."""
        return _KalmanBatch(instances)


# -- vectorised forms (one object for B reset instances; row i behaves as instance i)


class _EstimatorBatchBase:
    def __init__(self, instances: list[_Base]) -> None:
        for instance in instances:
            if instance._n is None:
                raise EstimatorError(f"{instance.name}: batch() called before reset(n, dt, q0)")
        self.name = instances[0].name
        self._n = shared(instances, "_n", self.name)
        self._dt = shared(instances, "_dt", self.name)
        self.size = len(instances)

    def _q(self, measurement: BatchMeasurement) -> np.ndarray:
        check_batch_shape(measurement, self.size, self._n, self.name)
        return np.asarray(measurement.q, dtype=float)

    def _take(self, rows, *attributes: str) -> None:
        for attribute in attributes:
            setattr(self, attribute, getattr(self, attribute)[rows])
        self.size = len(rows)


class _IdealBatch(_EstimatorBatchBase):
    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        self._q(measurement)
        return (np.array(measurement.qd_true, dtype=float), np.array(measurement.qdd_true, dtype=float))

    def keep(self, rows) -> None:
        self.size = len(rows)


class _FiniteDifferenceBatch(_EstimatorBatchBase):
    def __init__(self, instances: list[FiniteDifference]) -> None:
        super().__init__(instances)
        self._q1 = stacked(instances, "_q1")
        self._q2 = stacked(instances, "_q2")

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        q = self._q(measurement)
        qd = (q - self._q1) / self._dt
        qdd = (q - 2.0 * self._q1 + self._q2) / self._dt**2
        self._q2, self._q1 = self._q1, q.copy()
        return qd, qdd

    def keep(self, rows) -> None:
        self._take(rows, "_q1", "_q2")


class _SavitzkyGolayBatch(_EstimatorBatchBase):
    def __init__(self, instances: list[SavitzkyGolay]) -> None:
        super().__init__(instances)
        self.window = shared(instances, "window", self.name)
        self._head = shared(instances, "_head", self.name)
        self._c1, self._c2 = instances[0]._c1, instances[0]._c2
        self._buf = stacked(instances, "_buf")  # (B, window, n)

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        q = self._q(measurement)
        w = self.window
        self._buf[:, self._head] = q
        self._head = (self._head + 1) % w
        order = (np.arange(w) + self._head) % w
        hist = np.ascontiguousarray(self._buf[:, order])  # (B, window, n); C order, as the scalar form's hist
        return self._c1 @ hist, self._c2 @ hist  # stacked: the scalar form's product, once per case

    def keep(self, rows) -> None:
        self._take(rows, "_buf")


class _LevantBatch(_EstimatorBatchBase):
    def __init__(self, instances: list[Levant]) -> None:
        super().__init__(instances)
        self.substeps = shared(instances, "substeps", self.name)
        self.interpolate = shared(instances, "interpolate", self.name)
        if len({instance._f_prev is None for instance in instances}) > 1:
            raise EstimatorError("levant: instances of one batch must all have had the same number of samples")
        self._started = instances[0]._f_prev is not None
        self._f_prev = stacked(instances, "_f_prev") if self._started else None
        gains = np.array([instance._scaled_gains() for instance in instances])  # (B, 3), each as update computes it
        self._a2, self._a1, self._a0 = (gains[:, i : i + 1] for i in range(3))
        self._z0, self._z1, self._z2 = (stacked(instances, name) for name in ("_z0", "_z1", "_z2"))

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        f = self._q(measurement)
        a2, a1, a0 = self._a2, self._a1, self._a0
        h = self._dt / self.substeps
        z0, z1, z2 = self._z0, self._z1, self._z2
        f_prev = self._f_prev if self._f_prev is not None else f
        for i in range(self.substeps):  # Levant.update, row by row in one expression
            e0 = z0 - (f_prev + (i + 1) / self.substeps * (f - f_prev) if self.interpolate else f)
            v0 = -a2 * np.abs(e0) ** (2.0 / 3.0) * np.sign(e0) + z1
            e1 = z1 - v0
            v1 = -a1 * np.sqrt(np.abs(e1)) * np.sign(e1) + z2
            z0 = z0 + h * v0
            z1 = z1 + h * v1
            z2 = z2 - h * a0 * np.sign(z2 - v1)
        self._z0, self._z1, self._z2 = z0, z1, z2
        self._f_prev = f
        return z1.copy(), z2.copy()

    def keep(self, rows) -> None:
        self._take(rows, "_a2", "_a1", "_a0", "_z0", "_z1", "_z2")
        if self._f_prev is not None:
            self._f_prev = self._f_prev[rows]


class _KalmanBatch(_EstimatorBatchBase):
    def __init__(self, instances: list[Kalman]) -> None:
        super().__init__(instances)
        self._first = shared(instances, "_first", self.name)
        self._F = instances[0]._F
        self._K = stacked(instances, "_K")  # (B, n, 3)
        self._x = stacked(instances, "_x")  # (B, n, 3)

    def update(self, measurement: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        q = self._q(measurement)
        x = self._x if self._first else self._x @ self._F.T  # stacked: the scalar form's product, once per case
        self._first = False
        x = x + self._K * (q - x[:, :, 0])[:, :, None]
        self._x = x
        return x[:, :, 1].copy(), x[:, :, 2].copy()

    def keep(self, rows) -> None:
        self._take(rows, "_K", "_x")


def _per_joint(value, n: int, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise EstimatorError(f"{what} has shape {a.shape}, expected a scalar or ({n},)")
    return a


def _jsonable(value):
    a = np.asarray(value, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


# -- registry


class UnknownEstimatorError(EstimatorError, UnknownNameError):
    """An unknown estimator name; the message suggests the closest and lists the known ones."""


#: name -> estimator class or lazy "module:Class" (entry-point group ``simxval.estimators``).
_REGISTRY: Registry[type] = Registry(
    "estimator",
    error=EstimatorError,
    unknown_error=UnknownEstimatorError,
    group="simxval.estimators",
    accept=accept_class(EstimatorError, "estimator"),
)
for _cls in (Ideal, FiniteDifference, SavitzkyGolay, Levant, Kalman):
    _REGISTRY.register(_cls.name, _cls, builtin=True)

#: name -> estimator class (read-only view; use :func:`register_estimator` to add).
ESTIMATORS: Mapping[str, type] = _REGISTRY.resolved()


def register_estimator(name: str, cls: type | str, *, overwrite: bool = False) -> None:
    """Add an estimator class (or a lazy ``"module:Class"`` entry point) under ``name``."""
    _REGISTRY.register(name, cls, overwrite=overwrite)


def unregister_estimator(name: str) -> None:
    """Remove a registered estimator; unknown and built-in names raise."""
    _REGISTRY.unregister(name)


def estimator_names() -> list[str]:
    return _REGISTRY.names()


def make_estimator(spec="ideal", **params) -> Estimator:
    """Build an estimator from a name (``"savgol"``), a dict (``{"name": "savgol", "window": 21}``, e.g. a
    ``describe()`` output) or an existing instance (returned as is; no params allowed then).

    Raises:
        EstimatorError (a ValueError): unknown name (the message lists the valid names) or unknown params
            (the message names the estimator and its valid params).
    """
    if isinstance(spec, Mapping):
        spec = dict(spec)
        if "name" not in spec:
            raise EstimatorError(f"estimator spec {spec!r} has no 'name'; valid names: {', '.join(estimator_names())}")
        name = spec.pop("name")
        return make_estimator(name, **{**spec, **params})
    if not isinstance(spec, str):
        if isinstance(spec, Estimator):
            if params:
                raise EstimatorError(f"estimator {spec!r} is already built; pass params only with a name")
            return spec
        raise EstimatorError(f"estimator must be a name, a dict or an Estimator, got {spec!r}")
    cls = _REGISTRY.get(spec)
    valid = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise EstimatorError(
            f"estimator {spec!r} has no parameter(s) {', '.join(unknown)}; valid params: {', '.join(valid) or '(none)'}"
        )
    return cls(**params)
