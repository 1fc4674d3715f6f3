"""The gain warnings compute each linearised loop once (``harness.run.preflight._Loops``): the same lines as a
loop built afresh for every case, for scalar sweeps (one loop shared by every gain) and per-joint or matrix gains."""

from __future__ import annotations

import pytest

import controllers
from harness.run import preflight
from harness.spec.experiment import parse

GAINS = """
[experiment]
name = "warned"
engines = ["mujoco"]

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 1.0

[[scenario]]
name = "coarse"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 1.0
control_dt = 2e-3

[[controller]]
label = "fraction"
type = "model_free"
params = { kp = 25.0, kd = 10.0 }
grid = { gamma_fraction = [0.02, 0.05, 0.1, 0.5, 0.9, 1.2, 2.0] }

[[controller]]
label = "per_joint"
type = "model_free"
params = { kp = 25.0, kd = 10.0 }
grid = { gamma = [[90.0, 12.0], [900.0, 120.0], [2.0, 1.0]] }

[[controller]]
label = "matrix"
type = "model_free"
params = { kp = 25.0, kd = 10.0, gamma = [[90.0, 10.0], [10.0, 12.0]] }
"""


@pytest.fixture(scope="module")
def experiment():
    return parse(GAINS, source="test")


class _EveryTime(preflight._Loops):
    """The loops computed afresh on every call (what the warnings did before they were shared)."""

    def _once(self, key, compute):
        return compute()


def test_shared_loops_give_the_lines_of_loops_built_for_each_case(experiment, monkeypatch):
    cases, plants = experiment.cases(), experiment.plants()
    shared = preflight.gamma_warnings(cases, plants)
    monkeypatch.setattr(preflight, "_Loops", _EveryTime)
    assert preflight.gamma_warnings(cases, plants) == shared
    assert len(shared) >= 4  # drifting, exceeding and per-joint lines are all compared (not just an empty list)
    assert any("below the stable range" in line for line in shared)
    assert any("exceeds the stability bound" in line for line in shared)
    assert any(line.startswith("step/per_joint") for line in shared)


def test_a_scalar_sweep_builds_one_loop_per_scenario(experiment, monkeypatch):
    built = []
    original = controllers.closed_loop

    def counting(plant, control_dt, **arguments):
        built.append((control_dt, repr(arguments.get("shape"))))
        return original(plant, control_dt, **arguments)

    monkeypatch.setattr(controllers, "closed_loop", counting)
    fractions = [case for case in experiment.cases() if case.controller.label == "fraction"]
    preflight.gamma_warnings(fractions, experiment.plants())
    assert sorted(set(built)) == sorted(built)  # never twice for the same arguments
    assert len(built) == 2  # 14 cases, two scenarios (their control_dt differ): two loops


def test_the_key_tells_apart_what_the_loop_depends_on():
    frozen = preflight._frozen
    assert frozen([90.0, 12.0]) != frozen([90.0, 12.5])
    assert frozen([[1.0, 0.0], [0.0, 1.0]]) != frozen([1.0, 0.0, 0.0, 1.0])  # the shape counts
    assert frozen({"name": "kalman", "r": 1e-6}) != frozen({"name": "kalman", "r": 1e-5})
    assert frozen("finite_difference") != frozen("kalman") and frozen(1) != frozen(True)
