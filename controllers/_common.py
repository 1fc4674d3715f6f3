"""Helpers shared by the controllers: gain validation (scalar, per-joint, matrix) and JSON-friendly values. Private
to the package."""

from __future__ import annotations

from typing import Any

import numpy as np


class ControllerError(ValueError):
    """A bad controller parameter or use (a ValueError, so ``except ValueError`` catches it)."""


def gain(value: Any, what: str, owner: str, *, allow_zero: bool = False) -> float | np.ndarray:
    """Validate a gain given as a scalar or a 1-D per-joint array; returns a float or a copied (n,) array."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"{owner}: {what} must be a number or a 1-D array of numbers, got {value!r}") from None
    if a.ndim > 1 or a.size == 0:
        raise ControllerError(f"{owner}: {what} must be a scalar or a 1-D per-joint array, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or (np.any(a < 0) if allow_zero else np.any(a <= 0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ControllerError(f"{owner}: {what} must be finite and {bound}, got {value!r}")
    return float(a) if a.ndim == 0 else a


def gain_matrix(value: Any, what: str, owner: str) -> float | np.ndarray:
    """Validate a gain given as a scalar, a 1-D per-joint array or a symmetric positive-definite matrix.

    Returns a float, a copied (n,) array or a copied (n, n) array. A scalar or vector must be finite and > 0; a
    matrix must be square, finite, symmetric (to 1e-12 of its largest entry) and positive definite.
    """
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(
            f"{owner}: {what} must be a number, a 1-D per-joint array or a square matrix of numbers, got {value!r}"
        ) from None
    if a.ndim < 2:
        return gain(value, what, owner)
    if a.ndim > 2 or a.shape[0] != a.shape[1] or a.size == 0:
        raise ControllerError(
            f"{owner}: {what} must be a scalar, a 1-D per-joint array or a square (n, n) matrix, got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ControllerError(f"{owner}: {what} matrix must be finite, got {a.tolist()!r}")
    asymmetry = float(np.max(np.abs(a - a.T)))
    if asymmetry > 1e-12 * float(np.max(np.abs(a))):
        raise ControllerError(f"{owner}: {what} matrix must be symmetric; |{what} - {what}^T| reaches {asymmetry:.3g}")
    smallest = float(np.linalg.eigvalsh(a)[0])
    if not smallest > 0:
        raise ControllerError(
            f"{owner}: {what} matrix must be positive definite; its smallest eigenvalue is {smallest:.6g}"
        )
    return a


def per_joint(value: float | np.ndarray, n: int, what: str, owner: str, plant: str) -> np.ndarray:
    """Broadcast a validated gain to (n,) (a matrix stays (n, n)), refusing an array of the wrong size."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.ndim == 2:
        if a.shape != (n, n):
            raise ControllerError(
                f"{owner}: {what} has shape {a.shape}, expected a scalar, ({n},) or ({n}, {n}) for plant {plant!r}"
            )
        return a.copy()
    if a.shape != (n,):
        raise ControllerError(f"{owner}: {what} has shape {a.shape}, expected a scalar or ({n},) for plant {plant!r}")
    return a.copy()


def jsonable(value: Any) -> Any:
    """float for scalars, (nested) lists for arrays, None passes through."""
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


def check_measurement(m, n: int, owner: str) -> None:
    q = np.shape(m.q)
    if q != (n,):
        raise ControllerError(f"{owner}: measurement.q has shape {q}, expected ({n},)")


def not_reset(owner: str) -> ControllerError:
    return ControllerError(f"{owner}: compute() called before reset(plant, control_dt)")


def check_dt(control_dt: float, owner: str) -> float:
    dt = float(control_dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ControllerError(f"{owner}: control_dt must be a positive number of seconds, got {control_dt!r}")
    return dt
