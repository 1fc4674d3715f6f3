"""The controller registry, parameter validation, describe() and the conformance kit over every controller."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import controllers
from controllers import (
    CONTROLLERS,
    PD,
    ComputedTorque,
    ModelFree,
    controller_names,
    make_controller,
    register_controller,
    unregister_controller,
)
from controllers.testing import check_controller

PARAMS = {
    "computed_torque": {"kp": 25.0, "kd": 10.0},
    "model_free": {"gamma": 5.0, "kp": 25.0, "kd": 10.0},
    "pd": {"kp": 5.0, "kd": 1.0},
}
ESTIMATORS = ["ideal", "finite_difference", "savgol", "levant", "kalman"]


#: The built-in controllers; constrained_model_free needs a constrained plant and is checked in
#: tests/constraints/test_constraint_model.py, the others here on pendulum3.
BUILTIN = ["computed_torque", "constrained_model_free", "model_free", "pd", "zero_torque"]


def test_names():
    assert set(BUILTIN) <= set(controller_names())
    assert set(PARAMS) == set(BUILTIN) - {"constrained_model_free", "zero_torque"}


def test_zero_torque_conforms_and_is_zero(pendulum3):
    controller = make_controller("zero_torque")
    check_controller(controller, pendulum3)
    controller.reset(pendulum3, 1e-3)
    assert np.array_equal(controller.compute(None), np.zeros(3))


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("name", sorted(PARAMS))
def test_conformance(name, estimator, pendulum3):
    check_controller(make_controller(name, estimator=estimator, **PARAMS[name]), pendulum3)


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_describe_round_trips(name):
    c = make_controller(name, estimator={"name": "savgol", "window": 11}, **PARAMS[name])
    d = c.describe()
    assert d["name"] == name and d["estimator"] == {"name": "savgol", "window": 11, "order": 3}
    again = make_controller(json.loads(json.dumps(d)))
    assert again.describe() == d


def test_per_joint_gains(pendulum3):
    c = ComputedTorque([25.0, 16.0, 9.0], [10.0, 8.0, 6.0])
    c.reset(pendulum3, 1e-3)
    assert c.describe()["kp"] == [25.0, 16.0, 9.0]
    with pytest.raises(
        ValueError, match=r"computed_torque: kp has shape \(2,\), expected a scalar or \(3,\) for plant 'pendulum3'"
    ):
        ComputedTorque([1.0, 2.0], 1.0).reset(pendulum3, 1e-3)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ComputedTorque(-1.0, 1.0), "kp must be finite and > 0"),
        (lambda: ComputedTorque(1.0, 0.0), "kd must be finite and > 0"),
        (lambda: PD(1.0, [[1.0]]), "kd must be a scalar or a 1-D per-joint array"),
        (lambda: ModelFree(np.nan, 1.0, 1.0), "gamma must be finite and > 0"),
        (lambda: ModelFree(1.0, "a", 1.0), "kp must be a number"),
        (lambda: ModelFree(1.0, 1.0, 1.0, u0=[[1.0]]), "u0 must be"),
        (
            lambda: make_controller("lqr"),
            "unknown controller 'lqr'; known controllers: computed_torque, constrained_model_free, contact_press, "
            "model_free, pd",
        ),
        (
            lambda: make_controller("pd", kp=1.0, kd=1.0, ki=1.0),
            r"'pd' has no parameter\(s\) ki; valid params: kp, kd, gravity_compensation, estimator",
        ),
        (lambda: make_controller("model_free", kp=1.0, kd=1.0), r"'model_free' needs parameter\(s\) gamma"),
        (lambda: make_controller("pd", kp=1.0, kd=1.0, estimator="magic"), "unknown estimator 'magic'"),
    ],
)
def test_validation_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_unknown_controller_is_also_a_key_error():
    with pytest.raises(KeyError):
        CONTROLLERS["nope"]


def test_compute_before_reset():
    with pytest.raises(ValueError, match="before reset"):
        ModelFree(1.0, 1.0, 1.0).compute(None)


def test_register_lazy_entry_point_and_refuse_duplicates():
    register_controller("pd_copy", "controllers.pd:PD")
    try:
        assert "pd_copy" in CONTROLLERS and CONTROLLERS["pd_copy"] is PD
        with pytest.raises(ValueError, match="already registered"):
            register_controller("pd_copy", PD)
        register_controller("pd_copy", ComputedTorque, overwrite=True)
        assert CONTROLLERS["pd_copy"] is ComputedTorque
    finally:
        unregister_controller("pd_copy")
    assert "pd_copy" not in controller_names()
    with pytest.raises(ValueError, match="module:attr"):
        register_controller("bad", "controllers.pd.PD")
    register_controller("broken", "controllers.nothing:Here")
    try:
        with pytest.raises(ValueError, match="needs a package that is not installed"):
            CONTROLLERS["broken"]
    finally:
        unregister_controller("broken")


def test_registry_is_read_only():
    with pytest.raises(TypeError):
        CONTROLLERS["x"] = PD  # type: ignore[index]


def test_import_is_light():
    # importing the package must not import scipy or pinocchio
    code = "import sys, controllers; print(sorted(m for m in ('scipy', 'pinocchio') if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=controllers.__path__[0] + "/.."
    )
    assert out.stdout.strip() == "[]"
