"""A controller that stops a sweep at a known point, for tests that interrupt, kill or time out a run.

``GatedPD`` (registered as ``"test_gate"``) is a PD controller. With ``gate`` non-zero, at the first tick
with t >= 0.05 s it writes the marker file ``$SIMXVAL_TEST_GATE/blocked.<pid>`` (its text is the pid of the
process running the case) and then waits until ``$SIMXVAL_TEST_GATE/release`` exists, which is forever if
the test never creates it. A test therefore waits for the marker (an event), then acts: the sweep cannot
finish before it.

The gate folder comes from the environment, not from the case's parameters, so a case's id (and its result
once released) does not depend on where a test keeps its files.

The CLI runs as a subprocess and Dask workers are spawned, so neither inherits a registration made in the
test process. Both find this controller through the project's own plugin mechanism instead: the
``gate_plugin`` fixture (conftest.py) writes a ``simxval.controllers`` entry point
``test_gate = gate_plugin:GatedPD`` into a temporary folder and puts it and this folder on PYTHONPATH.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from controllers.pd import PD

#: Environment variable naming the folder of the marker and release files.
GATE_ENV = "SIMXVAL_TEST_GATE"
#: Simulated time (s) at which a gated case stops.
GATE_TIME = 0.05


class GatedPD(PD):
    """PD that, when ``gate`` is non-zero, announces itself and blocks at t >= 0.05 s until released."""

    name = "test_gate"

    def __init__(self, kp, kd, gate: float = 0.0, estimator: Any = "ideal") -> None:
        super().__init__(kp, kd, estimator=estimator)
        self.gate = float(gate)
        self._announced = False

    def compute(self, measurement):
        if self.gate and not self._announced and measurement.t >= GATE_TIME:
            self._announced = True
            folder = Path(os.environ[GATE_ENV])
            marker = folder / f"blocked.{os.getpid()}"
            tmp = folder / f".blocked.{os.getpid()}.tmp"
            tmp.write_text(str(os.getpid()))
            os.replace(tmp, marker)  # whole or absent: a reader never sees an empty pid
            while not (folder / "release").exists():
                time.sleep(0.02)
        return super().compute(measurement)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "name": self.name, "gate": self.gate}
