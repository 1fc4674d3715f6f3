"""Helpers of the batched-loop suite (imported by name, as tests/run does): the comparison of a batched run
with ``harness.simulate``'s, and controllers without a vectorised form (they must run case by case with the same
results)."""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.pd import PD

#: Trajectory arrays compared bit for bit (NaN where simulate leaves NaN).
ARRAYS = ("t", "q", "qd", "q_ref", "tau_cmd", "tau")


def without_batch_record(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` with ``loop.batch`` (the one key simulate() does not write) left out, and the simulator's own
    numbering of constraint objects: Drake's ConstraintId counts every constraint made in the process, so two
    simulate() runs of one case record different ids too (3, then 60 after a batch of 57 engines)."""
    engine = dict(settings["engine"])
    constraints = engine.get("constraints")
    if isinstance(constraints, dict) and isinstance(constraints.get("constraints"), list):
        listed = [{k: v for k, v in c.items() if k != "id"} for c in constraints["constraints"]]
        engine["constraints"] = {**constraints, "constraints": listed}
    return {**settings, "engine": engine, "loop": {k: v for k, v in settings["loop"].items() if k != "batch"}}


def assert_same_run(single, batched) -> None:
    """``batched`` (simulate_batch) is ``single`` (simulate) bit for bit: every array, status, time, message and
    every setting but the batch record."""
    what = f"{single.settings['controller']}"
    for name in ARRAYS:
        a, b = getattr(single, name), getattr(batched, name)
        assert a.shape == b.shape, f"{what}: {name} {a.shape} != {b.shape}"
        assert np.array_equal(a, b, equal_nan=True), f"{what}: {name} differs by {np.nanmax(np.abs(a - b)):.3g}"
    for name in ("constraint_violation", "constraint_velocity"):
        a, b = getattr(single, name), getattr(batched, name)
        assert (a is None) == (b is None) and (a is None or np.array_equal(a, b, equal_nan=True)), f"{what}: {name}"
    assert (single.status, single.status_time, single.message) == (
        batched.status,
        batched.status_time,
        batched.message,
    ), what
    assert without_batch_record(single.settings) == without_batch_record(batched.settings), what


class NaNAfter(PD):
    """A PD that returns NaN torques from t >= ``at`` s; its own compute, so no vectorised form (a per-case run)."""

    name = "test_nan_after"

    def __init__(self, kp, kd, at: float = 0.1) -> None:
        super().__init__(kp, kd)
        self.at = float(at)

    def compute(self, measurement):
        tau = super().compute(measurement)
        return tau * np.nan if measurement.t >= self.at else tau

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "name": self.name, "at": self.at}


class Plain:
    """A controller that implements only the Controller protocol (no batch form): tau = -kp (q - q_ref)."""

    name = "test_plain"

    def __init__(self, kp: float) -> None:
        self.kp = kp

    def reset(self, plant, control_dt: float) -> None:
        self._n = plant.n

    def compute(self, measurement):
        return -self.kp * (np.asarray(measurement.q) - measurement.q_ref)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "kp": self.kp}
