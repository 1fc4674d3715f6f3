"""The shipped recorded log (examples/data/recorded_pendulum3.csv) and the script that made it, for the tests that
compare runs against it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

import harness

DATA = Path(__file__).resolve().parents[2] / "examples" / "data"
#: the joints of the log's plant (pendulum3)
LOG_JOINTS = ("joint1", "joint2", "joint3")


@pytest.fixture(scope="session")
def script():
    """examples/data/make_recorded_log.py as a module (its LOG path, plant, controller and rates)."""
    spec = importlib.util.spec_from_file_location("simxval_make_recorded_log", DATA / "make_recorded_log.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def log(script):
    """The shipped 500 Hz log with its velocities and torques."""
    return harness.Trajectory.from_csv(script.LOG, joints=LOG_JOINTS, qd="{joint}_qd", tau="{joint}_tau")
