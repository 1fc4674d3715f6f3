"""A user's controller: PD with gravity compensation from the plant's Pinocchio model.

It follows the controller protocol (docs/howto-controller.md): ``reset``, ``compute``, ``describe``; it sees
measurements and the reference model, never an engine.
"""

from __future__ import annotations

import numpy as np


class GravityPD:
    """tau = g(q) - kp (q - q_ref) - kd (q' - q'_ref), q' from backward differences of the measured q.

    kp in N m/rad, kd in N m s/rad (scalars or one per joint).
    """

    name = "gravity_pd"

    def __init__(self, kp, kd):
        self.kp, self.kd = kp, kd

    def reset(self, plant, control_dt):
        self._model = plant.reference()
        self._dt = control_dt
        self._previous = None

    def compute(self, m):
        velocity = np.zeros_like(m.q) if self._previous is None else (m.q - self._previous) / self._dt
        self._previous = m.q.copy()
        gains = np.broadcast_to(np.asarray(self.kp, dtype=float), m.q.shape)
        damping = np.broadcast_to(np.asarray(self.kd, dtype=float), m.q.shape)
        return self._model.gravity(m.q) - gains * (m.q - m.q_ref) - damping * (velocity - m.qd_ref)

    def describe(self):
        return {"name": self.name, "kp": np.asarray(self.kp).tolist(), "kd": np.asarray(self.kd).tolist()}
