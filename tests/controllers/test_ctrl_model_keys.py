"""ModelFree(gamma="best"), gamma_fraction=, gamma_shape= and u0="gravity" in Python resolve at reset with the rule
an experiment file uses (issue 23): the same numbers as ``harness.spec.expand.resolve_controller``."""

from __future__ import annotations

import numpy as np
import pytest

import controllers
import plants
from controllers import ControllerError, ModelFree
from harness.spec.expand import resolve_controller

GAINS = {"kp": 25.0, "kd": 10.0}


@pytest.mark.parametrize(
    "keys",
    [
        {"gamma": "best"},
        {"gamma_fraction": 0.5},
        {"gamma_fraction": 0.5, "gamma_shape": "inertia"},
        {"gamma": 2.0, "gamma_shape": [1.0, 0.5, 0.25], "u0": "gravity"},
    ],
)
def test_python_resolves_as_the_experiment_file(keys):
    plant = plants.get("pendulum3")
    controller = controllers.make_controller("model_free", **GAINS, **keys)
    assert controller.describe()["model_keys"].get("gamma") == keys.get("gamma")
    controller.reset(plant, 1e-3)
    params, knowledge = resolve_controller(plant, 1e-3, {**GAINS, **keys})
    np.testing.assert_array_equal(controller.gamma, params["gamma"])
    if "u0" in keys:
        np.testing.assert_array_equal(controller.u0, params["u0"])
    assert controller.model_knowledge == knowledge
    described = controller.describe()
    assert described["model_keys"] == keys and np.ndim(described["gamma"]) <= 1


def test_best_gain_at_a_target_and_a_physics_step():
    plant = plants.get("pendulum3")
    target = [0.5, 0.0, 0.0]
    controller = ModelFree(gamma="best", **GAINS, gamma_target=target, physics_dt=5e-4)
    controller.reset(plant, 1e-3)
    params, _ = resolve_controller(plant, 1e-3, {**GAINS, "gamma": "best"}, dt=5e-4, target=target)
    assert controller.gamma == params["gamma"]


def test_a_plain_gain_is_described_as_before():
    controller = ModelFree(10.0, 25.0, 10.0)
    assert "model_keys" not in controller.describe()
    assert controllers.make_controller(controller.describe()).describe() == controller.describe()


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ModelFree(kp=1.0, kd=1.0), r"'model_free' needs parameter\(s\) gamma"),
        (lambda: ModelFree(gamma="fast", kp=1.0, kd=1.0), 'or "best", got .fast.'),
        (lambda: ModelFree(gamma=1.0, gamma_fraction=0.5, kp=1.0, kd=1.0), None),
    ],
)
def test_bad_requests(make, match):
    if match is not None:
        with pytest.raises(ControllerError, match=match):
            make()
        return
    with pytest.raises(ValueError, match="give gamma or gamma_fraction, not both"):
        make().reset(plants.get("pendulum3"), 1e-3)
