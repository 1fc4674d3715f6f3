"""Two trajectories compared: :func:`compare_trajectories` gives the :class:`TrajectoryDeviation` of one quantity
over the ticks both have. Comparing by hand trips over two things, which it handles:

- the last row of ``tau`` and ``tau_cmd`` is NaN (no torque is applied after the last state), so
  ``max |tau_a - tau_b|`` is NaN: rows where either value is not finite are skipped (and counted);
- a run that diverged stops early (2999 rows against 3000): only the rows both have are compared (and the
  lengths are kept), so numpy never has to broadcast unequal shapes.

Two time grids (a 500 Hz log against a 1 kHz simulation) are compared only when asked (``resample="linear"`` or
``"cubic"``): the finer trajectory is interpolated onto the coarser one's samples within the overlap, and the
result states the interpolation and the error it adds, measured on the finer signal itself
(:attr:`TrajectoryDeviation.interpolation_error`).

``harness.crossval`` (one case on several engines) and the report's deviation figures use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from harness.sim.loop import Trajectory

#: Quantities of a Trajectory that compare_trajectories accepts (all (K, n) arrays; the constraint records (K,)).
QUANTITIES = ("q", "qd", "q_ref", "error", "tau_cmd", "tau", "constraint_violation", "constraint_velocity")
#: How compare_trajectories may put two time grids on one: piecewise linear (numpy.interp) or a not-a-knot cubic
#: spline (scipy.interpolate.CubicSpline), each through the finite rows of the finer trajectory.
RESAMPLE_METHODS = ("linear", "cubic")
#: Relative and absolute slack (s) under which two sample times are the same time.
TIME_TOLERANCE = 1e-12


class CrossValidationError(ValueError):
    """Arguments of cross_validate or compare_trajectories that cannot be used (one line)."""


@dataclass(frozen=True)
class TrajectoryDeviation:
    """``quantity`` of trajectory a minus that of trajectory b, over the rows both have where both are finite.

    Attributes:
        quantity: the compared attribute of :class:`harness.Trajectory` (``"q"``, ``"tau"``, ...).
        labels: (a, b) names of the two trajectories (their engines, unless given).
        joints: (n,) joint names (``("value",)`` for the 1-D constraint records).
        t: (K,) s, the compared ticks.
        difference: (K, n) a - b, in the quantity's unit (rad, rad/s, N m).
        rows_a, rows_b: rows each trajectory has (unequal when one run diverged and stopped early).
        skipped_rows: rows within the common length left out because a value was NaN or infinite (the last
            tick's torque row, which is NaN in every trajectory; a diverged run's last row).
        interpolation: None when both were compared on their own (one) time grid, else ``"linear"`` or
            ``"cubic"``: the finer trajectory (``resampled``, "a" or "b") interpolated onto the coarser one's
            samples within the overlap of the two time spans.
        interpolation_error: what the interpolation adds, measured (in the quantity's unit): the finer signal
            sampled at the coarser step and interpolated back onto its own samples in between, max over time and
            joints of the difference to those samples. 0.0 without interpolation.
    """

    quantity: str
    labels: tuple[str, str]
    joints: tuple[str, ...]
    t: np.ndarray
    difference: np.ndarray
    rows_a: int
    rows_b: int
    skipped_rows: int
    interpolation: str | None = None
    resampled: str | None = None
    interpolation_error: float = 0.0

    @property
    def rows_compared(self) -> int:
        return int(len(self.t))

    @property
    def abs(self) -> np.ndarray:
        """(K, n) |a - b|."""
        return np.abs(self.difference)

    @property
    def over_time(self) -> np.ndarray:
        """(K,) max over joints of |a - b| at each compared tick."""
        return self.abs.max(axis=1) if self.rows_compared else np.zeros(0)

    @property
    def per_joint_max(self) -> np.ndarray:
        """(n,) max over time of |a - b| per joint (NaN when no row could be compared)."""
        return self.abs.max(axis=0) if self.rows_compared else np.full(len(self.joints), math.nan)

    @property
    def max_abs(self) -> float:
        """max over time and joints of |a - b| (NaN when no row could be compared)."""
        return float(self.abs.max()) if self.rows_compared else math.nan

    @property
    def rms(self) -> float:
        """RMS over the compared ticks and joints of a - b."""
        return float(np.sqrt(np.mean(self.difference**2))) if self.rows_compared else math.nan

    @property
    def worst_joint(self) -> str | None:
        """The joint where |a - b| is largest, or None when nothing was compared."""
        return self.joints[int(np.argmax(self.per_joint_max))] if self.rows_compared else None

    @property
    def worst_time(self) -> float | None:
        """When |a - b| is largest (s), or None when nothing was compared."""
        return float(self.t[int(np.argmax(self.over_time))]) if self.rows_compared else None

    def describe(self) -> str:
        """One line: the largest deviation, where and when, and what was left out."""
        a, b = self.labels
        if not self.rows_compared:
            return f"{a} vs {b}: no row of {self.quantity} to compare ({self.rows_a} and {self.rows_b} rows)"
        text = (
            f"{a} vs {b}: max |{self.quantity}_a - {self.quantity}_b| = {self.max_abs:.3g} on joint "
            f"{self.worst_joint!r} at t = {self.worst_time:.6g} s"
        )
        notes = []
        if self.interpolation:
            fine, coarse = (a, b) if self.resampled == "a" else (b, a)
            notes.append(
                f"{fine} interpolated ({self.interpolation}) onto {coarse}'s {self.rows_compared + self.skipped_rows} "
                f"samples within the overlap, adding an interpolation error of {self.interpolation_error:.3g}"
            )
        elif self.rows_a != self.rows_b:
            notes.append(f"compared the first {min(self.rows_a, self.rows_b)} of {self.rows_a} and {self.rows_b} rows")
        if self.skipped_rows:
            notes.append(f"{self.skipped_rows} row(s) with NaN skipped")
        return text + (f" ({'; '.join(notes)})" if notes else "")


def compare_trajectories(
    a: "Trajectory",
    b: "Trajectory",
    quantity: str = "q",
    *,
    labels: tuple[str, str] | None = None,
    resample: str | None = None,
) -> TrajectoryDeviation:
    """The deviation ``a.<quantity> - b.<quantity>`` over the ticks both trajectories have.

    Only the first ``min(len(a.t), len(b.t))`` rows are compared (a diverged run stops early), and of those
    only the rows where both values are finite (the last row of ``tau``/``tau_cmd`` is NaN by design). Raises
    :class:`CrossValidationError` when the two cannot be compared: different joints, or different time grids
    (another control period) with ``resample=None``.

    Args:
        a: a :class:`harness.Trajectory` (or anything with ``t``, ``joints`` and the quantity).
        b: the trajectory to subtract, sampled on the same time grid unless ``resample`` is given.
        quantity: one of :data:`QUANTITIES`.
        labels: names for the two in messages (default: their engines).
        resample: None (default: one time grid, as before), ``"linear"`` or ``"cubic"`` (see
            :data:`RESAMPLE_METHODS`): when the grids differ, the trajectory with the finer median time step is
            interpolated onto the other's samples within the overlap of the two time spans (t in s), and the
            result records the method and the interpolation error it adds (:class:`TrajectoryDeviation`).
            On one grid nothing is interpolated and the result is the one of ``resample=None``.
    """
    if quantity not in QUANTITIES:
        raise CrossValidationError(f"quantity = {quantity!r}; compare one of {', '.join(QUANTITIES)}")
    if resample is not None and resample not in RESAMPLE_METHODS:
        raise CrossValidationError(f"resample = {resample!r}; give None, {' or '.join(map(repr, RESAMPLE_METHODS))}")
    labels = labels or (str(getattr(a, "engine", "a")), str(getattr(b, "engine", "b")))
    if tuple(a.joints) != tuple(b.joints):
        raise CrossValidationError(
            f"{labels[0]} and {labels[1]} have different joints: {list(a.joints)} and {list(b.joints)}"
        )
    values = [_values(trajectory, quantity, name) for name, trajectory in zip(labels, (a, b))]
    joints = tuple(a.joints) if values[0].shape[1] == len(a.joints) else ("value",)
    rows = min(len(a.t), len(b.t))
    ta, tb = np.asarray(a.t[:rows], dtype=float), np.asarray(b.t[:rows], dtype=float)
    if not np.allclose(ta, tb, rtol=TIME_TOLERANCE, atol=TIME_TOLERANCE):
        if resample is not None:
            return _resampled_deviation(a, b, values, quantity, labels, joints, resample)
        step_a = a.t[1] - a.t[0] if len(a.t) > 1 else math.nan
        step_b = b.t[1] - b.t[0] if len(b.t) > 1 else math.nan
        raise CrossValidationError(
            f"{labels[0]} and {labels[1]} are sampled on different time grids "
            f"(control periods {step_a:g} s and {step_b:g} s); compare runs of one control_dt, or give "
            f"resample={' or '.join(map(repr, RESAMPLE_METHODS))}"
        )
    va, vb = values[0][:rows], values[1][:rows]
    finite = np.all(np.isfinite(va), axis=1) & np.all(np.isfinite(vb), axis=1)
    return TrajectoryDeviation(
        quantity=quantity,
        labels=(labels[0], labels[1]),
        joints=joints,
        t=ta[finite],
        difference=va[finite] - vb[finite],
        rows_a=len(a.t),
        rows_b=len(b.t),
        skipped_rows=int(rows - finite.sum()),
    )


def _values(trajectory, quantity: str, name: str) -> np.ndarray:
    """``trajectory.<quantity>`` as a float (K, n) array ((K, 1) for the 1-D constraint records)."""
    value = getattr(trajectory, quantity)
    if value is None:
        raise CrossValidationError(f"{name} has no {quantity} (it is recorded for constrained plants only)")
    value = np.asarray(value, dtype=float)
    return value.reshape(-1, 1) if value.ndim == 1 else value


def _median_step(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else math.inf


def _resampled_deviation(a, b, values, quantity: str, labels, joints, method: str) -> TrajectoryDeviation:
    """compare_trajectories on two time grids: the finer trajectory interpolated onto the coarser one's samples
    within the overlap."""
    times = [np.asarray(a.t, dtype=float), np.asarray(b.t, dtype=float)]
    coarse = 0 if _median_step(times[0]) >= _median_step(times[1]) else 1
    fine = 1 - coarse
    start, stop = max(times[0][0], times[1][0]), min(times[0][-1], times[1][-1])
    slack = TIME_TOLERANCE * max(1.0, abs(stop))
    inside = (times[coarse] >= start - slack) & (times[coarse] <= stop + slack)
    grid = times[coarse][inside]
    if len(grid) == 0:
        raise CrossValidationError(
            f"{labels[0]} and {labels[1]} do not overlap in time ({times[0][0]:g}..{times[0][-1]:g} s and "
            f"{times[1][0]:g}..{times[1][-1]:g} s)"
        )
    on_grid = [None, None]
    on_grid[coarse] = values[coarse][inside]
    on_grid[fine] = interpolate(times[fine], values[fine], grid, method)
    finite = np.all(np.isfinite(on_grid[0]), axis=1) & np.all(np.isfinite(on_grid[1]), axis=1)
    return TrajectoryDeviation(
        quantity=quantity,
        labels=(labels[0], labels[1]),
        joints=joints,
        t=grid[finite],
        difference=on_grid[0][finite] - on_grid[1][finite],
        rows_a=len(a.t),
        rows_b=len(b.t),
        skipped_rows=int(len(grid) - finite.sum()),
        interpolation=method,
        resampled="ab"[fine],
        interpolation_error=interpolation_error(times[fine], values[fine], _median_step(times[coarse]), method),
    )


def interpolate(t: np.ndarray, values: np.ndarray, at: np.ndarray, method: str) -> np.ndarray:
    """``values`` (K, n) sampled at ``t`` (K,) s, interpolated at ``at`` (M,) s with ``method`` (see
    :data:`RESAMPLE_METHODS`) through the rows where every joint is finite; (M, n), NaN outside their time span."""
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float).reshape(len(t), -1)
    at = np.asarray(at, dtype=float)
    finite = np.all(np.isfinite(values), axis=1)
    t, values = t[finite], values[finite]
    out = np.full((len(at), values.shape[1]), math.nan)
    if len(t) < 2:
        return out
    slack = TIME_TOLERANCE * max(1.0, abs(t[-1]))
    within = (at >= t[0] - slack) & (at <= t[-1] + slack)
    points = np.clip(at[within], t[0], t[-1])
    if method == "cubic" and len(t) >= 4:
        from scipy.interpolate import CubicSpline

        out[within] = CubicSpline(t, values, axis=0)(points)
    else:
        out[within] = np.column_stack([np.interp(points, t, column) for column in values.T])
    return out


def interpolation_error(t: np.ndarray, values: np.ndarray, step: float, method: str) -> float:
    """The error interpolation at time step ``step`` (s) makes on this signal, measured: ``values`` (K, n) at ``t``
    (K,) s kept every r-th row (r = step / the median step of t, rounded, at least 2), interpolated with ``method``
    back onto the rows in between, max |difference| over those rows and the joints (NaN with too few rows)."""
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float).reshape(len(t), -1)
    ratio = max(2, int(round(step / _median_step(t)))) if len(t) > 1 else 2
    kept = np.zeros(len(t), dtype=bool)
    kept[::ratio] = True
    between = ~kept & (t <= t[kept][-1])
    if not between.any():
        return math.nan
    back = interpolate(t[kept], values[kept], t[between], method)
    difference = np.abs(back - values[between])
    difference = difference[np.all(np.isfinite(difference), axis=1)]
    return float(difference.max()) if difference.size else math.nan
