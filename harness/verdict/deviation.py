"""Two trajectories compared: :func:`compare_trajectories` gives the :class:`TrajectoryDeviation` of one quantity
over the ticks both have. Comparing by hand trips over two things, which it handles:

- the last row of ``tau`` and ``tau_cmd`` is NaN (no torque is applied after the last state), so
  ``max |tau_a - tau_b|`` is NaN: rows where either value is not finite are skipped (and counted);
- a run that diverged stops early (2999 rows against 3000): only the rows both have are compared (and the
  lengths are kept), so numpy never has to broadcast unequal shapes.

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
    """

    quantity: str
    labels: tuple[str, str]
    joints: tuple[str, ...]
    t: np.ndarray
    difference: np.ndarray
    rows_a: int
    rows_b: int
    skipped_rows: int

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
        if self.rows_a != self.rows_b:
            notes.append(f"compared the first {min(self.rows_a, self.rows_b)} of {self.rows_a} and {self.rows_b} rows")
        if self.skipped_rows:
            notes.append(f"{self.skipped_rows} row(s) with NaN skipped")
        return text + (f" ({'; '.join(notes)})" if notes else "")


def compare_trajectories(
    a: "Trajectory", b: "Trajectory", quantity: str = "q", *, labels: tuple[str, str] | None = None
) -> TrajectoryDeviation:
    """The deviation ``a.<quantity> - b.<quantity>`` over the ticks both trajectories have.

    Only the first ``min(len(a.t), len(b.t))`` rows are compared (a diverged run stops early), and of those
    only the rows where both values are finite (the last row of ``tau``/``tau_cmd`` is NaN by design). Raises
    :class:`CrossValidationError` when the two cannot be compared: different joints, or different time grids
    (another control period).

    Args:
        a: a :class:`harness.Trajectory` (or anything with ``t``, ``joints`` and the quantity).
        b: the trajectory to subtract, sampled on the same time grid.
        quantity: one of :data:`QUANTITIES`.
        labels: names for the two in messages (default: their engines).
    """
    if quantity not in QUANTITIES:
        raise CrossValidationError(f"quantity = {quantity!r}; compare one of {', '.join(QUANTITIES)}")
    labels = labels or (str(getattr(a, "engine", "a")), str(getattr(b, "engine", "b")))
    if tuple(a.joints) != tuple(b.joints):
        raise CrossValidationError(
            f"{labels[0]} and {labels[1]} have different joints: {list(a.joints)} and {list(b.joints)}"
        )
    values = []
    for name, trajectory in zip(labels, (a, b)):
        value = getattr(trajectory, quantity)
        if value is None:
            raise CrossValidationError(f"{name} has no {quantity} (it is recorded for constrained plants only)")
        value = np.asarray(value, dtype=float)
        values.append(value.reshape(-1, 1) if value.ndim == 1 else value)
    joints = tuple(a.joints) if values[0].shape[1] == len(a.joints) else ("value",)
    rows = min(len(a.t), len(b.t))
    ta, tb = np.asarray(a.t[:rows], dtype=float), np.asarray(b.t[:rows], dtype=float)
    if not np.allclose(ta, tb, rtol=1e-12, atol=1e-12):
        step_a = a.t[1] - a.t[0] if len(a.t) > 1 else math.nan
        step_b = b.t[1] - b.t[0] if len(b.t) > 1 else math.nan
        raise CrossValidationError(
            f"{labels[0]} and {labels[1]} are sampled on different time grids "
            f"(control periods {step_a:g} s and {step_b:g} s); compare runs of one control_dt"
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
