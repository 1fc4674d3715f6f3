"""Press a plant's collision sphere on the surface under it, then push it along (the static press and the
stick/slip ramp of issue 21): tau = g(q) - J_p(q)^T f(t), with the Pinocchio reference model only."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import ControllerError, check_dt, check_measurement, not_reset
from controllers.base import Measurement

if TYPE_CHECKING:
    from plants import Plant


class ContactPress:
    """tau = g(q) - J_p(q)^T f(t), (n,) N m: at rest on a horizontal surface, the surface pushes back with f.

    p is the lowest point of the plant's collision sphere ``sphere`` (index into ``plant.collision_spheres``), J_p
    its (3, n) Jacobian (world axes) at the measured q, and f (3,) N in world axes the force the surface is to exert
    on the sphere: f = (r(t) f_n(t), 0, f_n(t)), the normal force f_n(t) = ``force`` min(1, t / ``rise``) and the
    tangential ratio r(t) = min(``ramp_rate`` max(t - ``hold``, 0), ``ratio_max``). With ``ramp_rate`` = 0 it is a
    static press (the statics answer is f itself: J_p^-T (g - tau) = f); with a ramp, the sphere sticks while
    r < mu and slides once r passes mu. Position only: it reads the measured q and t.

    Parameters:
        force: the normal force in N, > 0.
        rise: s over which the normal force rises from 0 (> 0).
        hold: s before the tangential ramp starts (>= 0).
        ramp_rate: the tangential ratio's rate in 1/s (>= 0; 0: no ramp).
        ratio_max: the ratio's largest value (>= 0).
        sphere: which of ``plant.collision_spheres`` presses (default the first).
    """

    name = "contact_press"

    def __init__(self, force=10.0, rise=0.2, hold=1.0, ramp_rate=0.0, ratio_max=1.0, sphere=0) -> None:
        values = {"force": force, "rise": rise, "hold": hold, "ramp_rate": ramp_rate, "ratio_max": ratio_max}
        for what, value in values.items():
            positive = what in ("force", "rise")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ControllerError(f"{self.name}: {what} must be a finite number, got {value!r}")
            if value < 0 or (positive and value == 0):
                raise ControllerError(f"{self.name}: {what} must be {'> 0' if positive else '>= 0'}, got {value!r}")
        if isinstance(sphere, bool) or not isinstance(sphere, int) or sphere < 0:
            raise ControllerError(f"{self.name}: sphere must be an index >= 0, got {sphere!r}")
        self.force, self.rise, self.hold = float(force), float(rise), float(hold)
        self.ramp_rate, self.ratio_max, self.sphere = float(ramp_rate), float(ratio_max), sphere
        self._ref = None

    def reset(self, plant: "Plant", control_dt: float) -> None:
        check_dt(control_dt, self.name)
        spheres = tuple(getattr(plant, "collision_spheres", ()))
        if self.sphere >= len(spheres):
            raise ControllerError(
                f"{self.name}: plant {plant.name!r} has {len(spheres)} collision sphere(s), no sphere {self.sphere}; "
                "give a plant with collision = primitives and a sphere shape"
            )
        self._link, local, self._radius = spheres[self.sphere]
        self._local = np.asarray(local, dtype=float)
        self._n = plant.n
        self._ref = plant.reference()

    def surface_force(self, t: float) -> np.ndarray:
        """f(t) (3,) N, world axes: the force the surface is to exert on the sphere at time t (s)."""
        normal = self.force * min(1.0, t / self.rise)
        ratio = min(self.ramp_rate * max(t - self.hold, 0.0), self.ratio_max)
        return np.array([ratio * normal, 0.0, normal])

    def compute(self, measurement: Measurement) -> np.ndarray:
        if self._ref is None:
            raise not_reset(self.name)
        check_measurement(measurement, self._n, self.name)
        q = np.asarray(measurement.q, dtype=float)
        rotation = self._ref.frame_placement(self._link, q)[:3, :3]
        lowest = self._local - self._radius * rotation.T @ np.array([0.0, 0.0, 1.0])
        jacobian = self._ref.point_jacobian(self._link, q, lowest)
        return self._ref.gravity(q) - jacobian.T @ self.surface_force(float(measurement.t))

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "force": self.force,
            "rise": self.rise,
            "hold": self.hold,
            "ramp_rate": self.ramp_rate,
            "ratio_max": self.ratio_max,
            "sphere": self.sphere,
        }

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.describe().items() if k != "name")
        return f"ContactPress({params})"
