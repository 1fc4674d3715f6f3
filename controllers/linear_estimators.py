"""Estimators as linear systems, for the stability window (:mod:`controllers.stability`): the per-sample
dynamics z+ = A z + B y, (q'_hat, q''_hat) = C z + D y of every linear built-in estimator."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from controllers._common import ControllerError

#: the function whose errors these are, for messages (the window is what the user asked for)
_OWNER = "gamma_window"


def estimator_model(estimator: Any, n: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linear dynamics of an estimator, per sample: z+ = A z + B y, (q'_hat, q''_hat) = C z + D y.

    y = (q, q'_true) (2n,) is what the estimator can read at a tick (only ``ideal`` reads q'_true; q''_true is the
    difference of q'_true kept in its state), z its state before the sample, the output (2n,) = (q'_hat, q''_hat).
    Deviations about a constant q are meant (every built-in estimator reads a constant q as q' = q'' = 0).

    Built in: ``ideal`` (z = q'_{k-1}), ``finite_difference`` (z = q_{k-1}, q_{k-2}), ``savgol`` (z = the last
    window - 1 samples), ``kalman`` (z = the filter's [q, q', q''] per joint; the steady-state gain it uses). Any
    other estimator may provide ``linear_model(n, dt) -> (A, B, C, D)`` with these shapes.

    Raises ControllerError for ``levant`` (a nonlinear sliding-mode differentiator: no linear model) and for an
    estimator without a linear model.
    """
    from controllers.estimators import FiniteDifference, Ideal, Kalman, Levant, SavitzkyGolay, make_estimator

    est = make_estimator(estimator)
    eye, zero = np.eye(n), np.zeros((n, n))
    if isinstance(est, Ideal):
        a = zero
        b = np.hstack([zero, eye])
        c = np.vstack([zero, -eye / dt])
        d = np.block([[zero, eye], [zero, eye / dt]])
        return a, b, c, d
    if isinstance(est, FiniteDifference):
        a = np.block([[zero, zero], [eye, zero]])  # (q_{k-1}, q_{k-2}) -> (q_k, q_{k-1})
        b = np.vstack([np.hstack([eye, zero]), np.zeros((n, 2 * n))])
        c = np.block([[-eye / dt, zero], [-2.0 * eye / dt**2, eye / dt**2]])
        d = np.block([[eye / dt, zero], [eye / dt**2, zero]])
        return a, b, c, d
    if isinstance(est, SavitzkyGolay):
        from scipy.signal import savgol_coeffs

        w = est.window
        c1 = savgol_coeffs(w, est.order, deriv=1, delta=dt, pos=w - 1, use="dot")
        c2 = savgol_coeffs(w, est.order, deriv=2, delta=dt, pos=w - 1, use="dot")
        m = w - 1  # z_j = q_{k-j}, j = 1 .. w-1; the newest sample q_k is weighted by c[w-1], q_{k-j} by c[w-1-j]
        a = np.kron(np.eye(m, k=-1), eye)
        b = np.hstack([np.kron(np.eye(m, 1), eye), np.zeros((m * n, n))])
        c = np.vstack([np.kron(c1[w - 2 :: -1][None, :], eye), np.kron(c2[w - 2 :: -1][None, :], eye)])
        d = np.block([[c1[w - 1] * eye, zero], [c2[w - 1] * eye, zero]])
        return a, b, c, d
    if isinstance(est, Kalman):
        filt = copy.deepcopy(est)
        filt.reset(n, dt, np.zeros(n))
        gains, transition = filt._K, filt._F  # (n, 3), (3, 3): the steady-state filter it runs
        h = np.array([[1.0, 0.0, 0.0]])
        a = np.zeros((3 * n, 3 * n))
        b = np.zeros((3 * n, 2 * n))
        c = np.zeros((2 * n, 3 * n))
        d = np.zeros((2 * n, 2 * n))
        for j in range(n):
            k = gains[j][:, None]
            update = (np.eye(3) - k @ h) @ transition  # x_k = (I - K H) F x_{k-1} + K q_k
            block = slice(3 * j, 3 * j + 3)
            a[block, block] = update
            b[block, j] = k[:, 0]
            c[[j, n + j], block] = update[1:3]
            d[[j, n + j], j] = k[1:3, 0]
        return a, b, c, d
    if isinstance(est, Levant):
        raise ControllerError(
            f"{_OWNER}: estimator 'levant' is a nonlinear (sliding-mode) differentiator with no linear model; "
            "the window is predicted for ideal, finite_difference, savgol and kalman"
        )
    model = getattr(est, "linear_model", None)
    if model is None:
        raise ControllerError(
            f"{_OWNER}: estimator {est.name!r} has no linear model; give it linear_model(n, dt) -> (A, B, C, D) "
            "or use ideal, finite_difference, savgol or kalman"
        )
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in model(n, dt))
    m = a.shape[0]
    if a.shape != (m, m) or b.shape != (m, 2 * n) or c.shape != (2 * n, m) or d.shape != (2 * n, 2 * n):
        raise ControllerError(
            f"{_OWNER}: {est.name}.linear_model({n}, dt) returned shapes {a.shape}, {b.shape}, {c.shape}, {d.shape}; "
            f"expected (m, m), (m, {2 * n}), ({2 * n}, m), ({2 * n}, {2 * n})"
        )
    return a, b, c, d
