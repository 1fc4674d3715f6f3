"""What a closed-loop run returns: :class:`Trajectory`, sampled at every control tick, and its status values."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.results.status import Status

if TYPE_CHECKING:
    import pandas as pd

STATUS_OK = Status.OK
STATUS_DIVERGED = Status.DIVERGED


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
        import pandas as pd

        columns.setdefault("source", str(path))
        return cls.from_frame(pd.read_csv(Path(path)), joints, time=time, **columns)

    def to_frame(self) -> "pd.DataFrame":
        """Long format: one row per (tick, joint) with columns plant, engine, t, joint, q, qd, q_ref,
        error, tau_cmd, tau (and constraint_violation / constraint_velocity when constrained)."""
        import pandas as pd

        k, n = self.q.shape
        data = {
            "plant": self.plant,
            "engine": self.engine,
            "t": np.repeat(self.t, n),
            "joint": np.tile(np.array(self.joints, dtype=object), k),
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
            data[name] = np.repeat(values, n) if values.ndim == 1 else values.ravel()
        return pd.DataFrame(data)
