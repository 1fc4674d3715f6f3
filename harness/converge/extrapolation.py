"""The numerics of a convergence study, on plain arrays: observed orders of convergence, Richardson and Romberg
extrapolation to dt -> 0, the order used to extrapolate, and the orders each built-in integrator should show."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

#: Within this of an integer, the observed order is taken as that integer for the extrapolation.
ORDER_SNAP = 0.3
#: Below this finest-level error (rad) a row is at the round-off floor: its order and extrapolation say
#: nothing (semi-implicit Euler and RK4 over 1e3..1e4 steps accumulate ~1e-14..1e-13 rad of round-off).
ROUNDOFF_FLOOR = 1e-12
#: The order each built-in integrator converges with; an ok row far from it is "not applicable".
NOMINAL_ORDER = {
    "euler": 1.0,
    "implicitfast": 1.0,
    "rk4": 4.0,
    # Drake's continuous plant: error-controlled, so these hold while the step dt binds rather than the
    # accuracy (rk3 at Drake's default 1e-4 on pendulum3: 2.99 .. 3.00)
    "rk3": 3.0,
    "implicit_euler": 1.0,
}
#: Largest distance of the observed order from the nominal one before a row is "not applicable"
#: (measured: semi-implicit Euler 0.9989 .. 1.0001, MuJoCo RK4 3.98 .. 3.99 on pendulum3).
APPLICABLE_ORDER_TOL = 0.3


def observed_orders(dts: Sequence[float], errors: Sequence[float]) -> tuple[list[float], float]:
    """Successive observed orders log(e_i / e_i+1) / log(h_i / h_i+1) and the least-squares slope of
    log e against log h (NaN where an error is zero or not finite)."""
    h = np.asarray(dts, dtype=float)
    e = np.asarray(errors, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        pairs = np.log(e[:-1] / e[1:]) / np.log(h[:-1] / h[1:])
    good = np.isfinite(e) & (e > 0)
    fit = float(np.polyfit(np.log(h[good]), np.log(e[good]), 1)[0]) if good.sum() >= 2 else math.nan
    return [float(p) if math.isfinite(p) else math.nan for p in pairs], fit


def order_for_extrapolation(order_finest: float, order_fit: float) -> float:
    """The finest pair's order rounded to an integer if within ``ORDER_SNAP`` of it, else the fitted order."""
    if (
        math.isfinite(order_finest)
        and round(order_finest) >= 1
        and abs(order_finest - round(order_finest)) <= ORDER_SNAP
    ):
        return float(round(order_finest))
    return order_fit


def richardson(q_coarse: np.ndarray, q_fine: np.ndarray, ratio: float, order: float) -> np.ndarray:
    """q(h/r) + (q(h/r) - q(h)) / (r^p - 1): the dt -> 0 extrapolation of a method of order p."""
    return q_fine + (q_fine - q_coarse) / (ratio**order - 1.0)


def romberg(qs: Sequence[np.ndarray], ratio: float, order: float) -> np.ndarray:
    """Repeated Richardson over all levels (coarse to fine, each ``ratio`` finer), assuming the global error
    expands in powers order, order + 1, ...: removes len(qs) - 1 terms instead of one."""
    table = [np.asarray(q, dtype=float) for q in qs]
    for k in range(1, len(table)):
        factor = ratio ** (order + k - 1) - 1.0
        table = [table[i] + (table[i] - table[i - 1]) / factor for i in range(1, len(table))]
    return table[-1]
