"""Write a custom controller, register it, and run it on every engine through an experiment file.

A PID with gravity compensation from the Pinocchio model: the controller sees only measurements and the
reference model, never an engine.

Run: python examples/custom_controller.py
"""

import tempfile
from pathlib import Path

import numpy as np

import controllers
import harness
from harness import parse, run_experiment


class GravityPID:
    """tau = g(q) - kp e - ki int(e) - kd e', with e' from backward differences of the measured q."""

    name = "gravity_pid"

    def __init__(self, kp: float, ki: float, kd: float):
        self.kp, self.ki, self.kd = kp, ki, kd

    def reset(self, plant, control_dt):
        self._model = plant.reference()
        self._dt = control_dt
        self._integral = np.zeros(plant.n)
        self._previous = None

    def compute(self, m):
        error = m.q - m.q_ref
        rate = np.zeros_like(error) if self._previous is None else (error - self._previous) / self._dt
        self._previous = error
        self._integral += error * self._dt
        return self._model.gravity(m.q) - self.kp * error - self.ki * self._integral - self.kd * rate

    def describe(self):
        return {"name": self.name, "kp": self.kp, "ki": self.ki, "kd": self.kd}


controllers.register_controller("gravity_pid", GravityPID, overwrite=True)

experiment = parse(
    """
[experiment]
name = "custom_controller"
[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.4, -0.2]
duration = 2.0
[[controller]]
label = "gravity_pid"
type = "gravity_pid"
params = { kp = 30.0, ki = 5.0, kd = 8.0 }
""",
    source="examples/custom_controller.py",
)

with tempfile.TemporaryDirectory() as out:
    summary = run_experiment(experiment, out, executor="serial", progress=False)
    print(
        f"{summary.cases} cases, statuses {summary.statuses}, {summary.independent}/{summary.groups} engine-independent"
    )
    print((Path(out) / "report.md").read_text().splitlines()[4])
    assert summary.statuses == {"ok": len(harness.engine_names())} and summary.independent == 1
