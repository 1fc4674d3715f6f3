"""What a closed-loop run returns: :class:`Trajectory`, sampled at every control tick, and its status values."""

from __future__ import annotations

from dataclasses import dataclass, field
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
