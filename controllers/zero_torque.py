"""The free-swing "controller": zero torque at every tick (the plant moves under gravity and its damping alone)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers._common import check_dt, not_reset
from controllers.base import BatchMeasurement, Measurement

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

    @classmethod
    def batch(cls, instances: list["ZeroTorque"]) -> "ZeroTorqueBatch":
        """One :class:`controllers.base.BatchController` for B reset instances."""
        for instance in instances:
            if instance._zeros is None:
                raise not_reset(instance.name)
        return ZeroTorqueBatch(len(instances), len(instances[0]._zeros))

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}

    def __repr__(self) -> str:
        return "ZeroTorque()"


class ZeroTorqueBatch:
    """B zero-torque controllers: zeros (B, n)."""

    name = ZeroTorque.name

    def __init__(self, size: int, n: int) -> None:
        self.size, self._n = size, n

    def compute(self, measurement: BatchMeasurement) -> np.ndarray:
        return np.zeros((self.size, self._n))

    def keep(self, rows) -> None:
        self.size = len(rows)
