"""The free-swing "controller": zero torque at every tick (the plant moves under gravity and its damping alone)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import check_dt, not_reset
from controllers.base import Measurement

if TYPE_CHECKING:
    from plants import Plant


class ZeroTorque:
    """tau = 0 (n,) N m. No parameters. A free swing is the simplest cross-engine case: it tests the engines'
    dynamics with nothing of a controller in between."""

    name = "zero_torque"

    def __init__(self) -> None:
        self._zeros: np.ndarray | None = None

    def reset(self, plant: "Plant", control_dt: float) -> None:
        check_dt(control_dt, self.name)
        self._zeros = np.zeros(plant.n)

    def compute(self, measurement: Measurement) -> np.ndarray:
        if self._zeros is None:
            raise not_reset(self.name)
        return self._zeros.copy()

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}

    def __repr__(self) -> str:
        return "ZeroTorque()"
