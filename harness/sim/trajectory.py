"""What a closed-loop run returns: :class:`Trajectory`, sampled at every control tick, and its status values."""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from harness.results.status import Status

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from harness.results.long_table import LongTable

STATUS_OK = Status.OK
STATUS_DIVERGED = Status.DIVERGED
#: The longest ``repr`` of a notebook object (characters); longer text is cut with "...".
REPR_LIMIT = 300


def shorten(text: str, limit: int = REPR_LIMIT) -> str:
    """``text`` cut to at most ``limit`` characters, ending in "..." when cut."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def html_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]], notes: Sequence[str] = ()) -> str:
    """A small HTML summary table for a notebook's ``_repr_html_``: a bold title, the table, then one line per
    note; every cell is escaped (floats shown with 3 significant digits)."""

    def cell(value: Any) -> str:
        return html.escape(f"{value:.3g}" if isinstance(value, float) else str(value))

    head = "".join(f"<th>{cell(name)}</th>" for name in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    lines = "".join(f"<br>{cell(note)}" for note in notes)
    return f"<div><b>{cell(title)}</b><table><tr>{head}</tr>{body}</table>{lines}</div>"


@dataclass
class Trajectory:
    """The result of one closed-loop run, sampled at every control tick.

    Arrays have one row per tick k (time ``t[k] = k * control_dt``; the last row is the state after the
    last step, where the torque columns are NaN). Shapes: t (K,), q, qd, q_ref, tau_cmd, tau (K, n) in rad,
    rad/s, N m; ``tau`` is the applied torque after the harness's limits. ``constraint_violation`` (K,)
    is ||phi(q)|| (m or rad) and ``constraint_velocity`` (K,) ||J(q) q'|| for constrained plants, else None.

    ``status`` is ``"ok"`` or ``"diverged"`` (with ``status_time`` in s and ``message``); a diverged run
    keeps every row recorded before the divergence.
    """

    plant: str
    engine: str
    joints: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    status: str = STATUS_OK
    status_time: float | None = None
    message: str = ""
    constraint_violation: np.ndarray | None = None
    constraint_velocity: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def error(self) -> np.ndarray:
        """Tracking error q - q_ref, (K, n) in rad."""
        return self.q - self.q_ref

    @classmethod
    def from_frame(cls, frame: "pd.DataFrame", joints=None, *, time: str = "t", **columns: Any) -> "Trajectory":
        """A recorded log (a pandas DataFrame) as a Trajectory, for :func:`harness.compare_trajectories`.

        Wide form: a time column (s) and one column per joint, named by a template such as ``q="{joint}"``
        (default: the joint's name) or ``qd="{joint}_vel"``, or by a list of columns. Long form (has a ``joint``
        column, as :meth:`to_frame` writes): columns time, joint, q and any of qd, q_ref, tau_cmd, tau. Units:
        t in s, q and q_ref in rad, qd in rad/s, tau and tau_cmd in N m; what the log lacks is NaN. See
        :func:`harness.sim.recorded.trajectory_fields` for ``columns`` (q, qd, tau, q_ref, tau_cmd, plant,
        engine, source); RecordedLogError (one line, naming the missing column) when it cannot be read.

        >>> import pandas as pd
        >>> log = Trajectory.from_frame(pd.DataFrame({"t": [0.0, 0.002], "j1": [0.1, 0.2]}), joints=["j1"])
        >>> log.q.shape, log.engine
        ((2, 1), 'log')
        """
        from harness.sim.recorded import trajectory_fields

        return cls(**trajectory_fields(frame, joints, time=time, **columns))

    @classmethod
    def from_csv(cls, path, joints=None, *, time: str = "t", **columns: Any) -> "Trajectory":
        """A recorded log in a CSV file (header row, one row per sample, ``,`` separated) as a Trajectory: the
        forms, units and arguments of :meth:`from_frame`."""
        from harness.sim.recorded import read_csv

        columns.setdefault("source", str(path))
        return cls.from_frame(read_csv(Path(path)), joints, time=time, **columns)

    def to_frame(self) -> "pd.DataFrame":
        """Long format: one row per (tick, joint) with columns plant, engine, t, joint, q, qd, q_ref,
        error, tau_cmd, tau (and constraint_violation / constraint_velocity when constrained, then the extras)."""
        return self.to_table().to_frame()

    def to_table(self) -> "LongTable":
        """The long format of :meth:`to_frame` as its columns' arrays (``harness.results.long_table``), which the
        store writes to parquet without a pandas frame (the same bytes)."""
        from harness.results.long_table import LongTable

        k, n = self.q.shape
        data: dict[str, Any] = {
            "plant": self.plant,
            "engine": self.engine,
            "t": np.repeat(self.t, n),
            "joint": tuple(self.joints),
            "q": self.q.ravel(),
            "qd": self.qd.ravel(),
            "q_ref": self.q_ref.ravel(),
            "error": self.error.ravel(),
            "tau_cmd": self.tau_cmd.ravel(),
            "tau": self.tau.ravel(),
        }
        if self.constraint_violation is not None:
            data["constraint_violation"] = np.repeat(self.constraint_violation, n)
            data["constraint_velocity"] = np.repeat(self.constraint_velocity, n)
        for name, values in self.extras.items():
            values = np.asarray(values)
            data[name] = np.repeat(values, n) if values.ndim == 1 else values.ravel()
        return LongTable(k * n, data)

    # -- notebooks
    def __repr__(self) -> str:
        span = f"{self.t[0]:.6g}..{self.t[-1]:.6g} s" if len(self.t) else "empty"
        return shorten(
            f"Trajectory(plant={self.plant!r}, engine={self.engine!r}, status={str(self.status)!r}, "
            f"samples={len(self.t)}, t={span}, joints={len(self.joints)}: {', '.join(self.joints)})"
        )

    @property
    def max_tracking_error(self) -> float:
        """max over time and joints of |q - q_ref| (rad), over the finite values; NaN when there are none (a
        recorded log without q_ref)."""
        error = np.abs(self.error)
        finite = error[np.isfinite(error)]
        return float(finite.max()) if finite.size else math.nan

    def _repr_html_(self) -> str:
        span = f"{self.t[-1] - self.t[0]:.6g}" if len(self.t) else "0"
        row = (self.engine, self.status, len(self.t), span, self.max_tracking_error)
        notes = [f"joints: {', '.join(self.joints)}"] + ([self.message] if self.message else [])
        return html_table(
            f"Trajectory of {self.plant}",
            ("engine", "status", "samples", "duration (s)", "max |q - q_ref| (rad)"),
            [row],
            notes,
        )

    def plot(self, joints: Sequence[str] | None = None, ax: "Axes | Sequence[Axes] | None" = None) -> "Figure":
        """A matplotlib Figure of q and q_ref (rad) over time (s), one axis per joint.

        ``joints`` chooses the joints (default every joint). ``ax`` draws into existing axes instead: one Axes
        per chosen joint, or a single Axes holding them all. Uses no pyplot state (safe with any backend;
        notebooks show the returned figure).
        """
        from harness.report.style import OKABE_ITO

        shown = list(self.joints if joints is None else joints)
        unknown = [j for j in shown if j not in self.joints]
        if unknown or not shown:
            raise ValueError(f"joints = {list(shown)}: unknown {unknown}; the trajectory's joints: {list(self.joints)}")
        axes, figure = _axes_for(shown, ax)
        for i, joint in enumerate(shown):
            j, axis = self.joints.index(joint), axes[i]
            colour = OKABE_ITO[i % len(OKABE_ITO)]
            suffix = f" {joint}" if len(set(map(id, axes))) < len(axes) else ""
            axis.plot(self.t, self.q[:, j], color=colour, linewidth=1.4, label=f"q{suffix}")
            if np.isfinite(self.q_ref[:, j]).any():
                axis.plot(self.t, self.q_ref[:, j], color=colour, linewidth=1.0, linestyle="--", label=f"q_ref{suffix}")
            axis.set_title(f"joint {joint!r}" if not suffix else "", fontsize=9)
            axis.set_xlabel("time (s)")
            axis.set_ylabel("q (rad)")
            axis.grid(True, alpha=0.3)
            axis.legend(fontsize=8, loc="best")
        if ax is None:
            figure.suptitle(f"{self.plant} on {self.engine} ({self.status})", fontsize=10)
        return figure


def _axes_for(joints: Sequence[str], ax: Any) -> tuple[list[Any], "Figure"]:
    """One axis per joint: new ones in a new Figure (no pyplot), or the given ones (one, or one per joint)."""
    if ax is None:
        from matplotlib.figure import Figure

        figure = Figure(figsize=(6.4, 1.9 * len(joints) + 0.6), layout="constrained")
        axes = list(figure.subplots(len(joints), 1, sharex=True, squeeze=False)[:, 0])
        return axes, figure
    given = list(np.ravel(ax)) if isinstance(ax, (Sequence, np.ndarray)) else [ax]
    if len(given) == 1:
        given = given * len(joints)
    if len(given) != len(joints):
        raise ValueError(f"ax: {len(given)} axes for {len(joints)} joints; give one Axes or one per joint")
    return given, given[0].figure
