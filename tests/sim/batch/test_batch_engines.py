"""Batched and per-case runs are the same runs, bit for bit, on every engine: every built-in controller and
estimator in one batch, with noise, quantisation, torque limits and cases that diverge at different times (a
gamma beyond the stability bound diverges in the engine; a controller that returns NaN stops on its own tick).

The whole trajectory is compared with ``np.array_equal``: the batched arithmetic is elementwise, the matrix gains,
savgol and Kalman products are stacked matmuls (the same BLAS call per case), computed torque's RNEA is Pinocchio's
own per column, and the engines step each case's own simulator (MuJoCo: ``mujoco.batch``, documented bit-identical
to a loop over MjData, and checked here).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from batch_helpers import NaNAfter, Plain, assert_same_run

import controllers
import harness
import plants
from harness.sim.batch import BatchCase, simulate_batch

pytestmark = pytest.mark.engines

ESTIMATORS = ["ideal", "finite_difference", {"name": "savgol", "window": 9}, {"name": "levant", "L": 400.0}, "kalman"]


def _pendulum_cases(plant):
    """(controller, simulate kwargs) of every built-in controller form, with and without noise, limits, start."""
    bound = controllers.gamma_bound(plant, 1e-3)
    n = plant.n
    target = np.array(plant.q0) + 0.5 * np.eye(n)[0]
    out = []
    for i, estimator in enumerate(ESTIMATORS):  # each estimator in model-free, and in two other controllers
        noise = {"noise_std": 1e-5 * (i % 2), "seed": i, "quantization": 1e-6 * (i % 3 == 2)}
        out.append((controllers.ModelFree(gamma=0.5 * bound, kp=25.0, kd=10.0, estimator=estimator), noise))
        other = [
            (
                controllers.ModelFree(
                    gamma=np.linspace(0.2, 0.4, n) * bound,
                    kp=25.0,
                    kd=[10.0, 9.0, 8.0][:n],
                    estimator=estimator,
                    u0=0.1,
                ),
                {"torque_limits": "plant"},
            ),
            (
                controllers.ModelFree(
                    gamma=0.3 * bound * (np.eye(n) + 0.05), kp=25.0, kd=10.0, estimator=estimator, anti_windup=True
                ),
                {"torque_limits": "plant", **noise},
            ),
            (controllers.ComputedTorque(kp=25.0, kd=10.0, estimator=estimator), noise),
            (
                controllers.PD(kp=20.0, kd=2.0, gravity_compensation=i % 2 == 0, estimator=estimator),
                {"qd0": np.full(n, 0.2)},
            ),
        ]
        out += [other[i % 4], other[(i + 1) % 4]]
    out += [
        (controllers.ZeroTorque(), {}),
        # beyond the bound: diverges in the engine, the larger gain first
        (controllers.ModelFree(gamma=3.0 * bound, kp=25.0, kd=10.0, estimator="ideal"), {}),
        (controllers.ModelFree(gamma=6.0 * bound, kp=25.0, kd=10.0), {"noise_std": 1e-5, "seed": 9}),
        # no vectorised form: per case, stopping on its own non-finite torque
        (NaNAfter(kp=20.0, kd=2.0, at=0.1), {}),
        (Plain(kp=10.0), {"noise_std": 1e-5, "seed": 4}),
    ]
    return target, out


def _both(plant, engine, target, make_cases, duration):
    """simulate() of each case, and simulate_batch() of all of them (fresh controllers from ``make_cases()``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", controllers.GammaWarning)
        single = [
            harness.simulate(plant, engine, controller, q_ref=target, duration=duration, **kwargs)
            for controller, kwargs in make_cases()
        ]
        batch = [BatchCase(controller, target, **kwargs) for controller, kwargs in make_cases()]
        batched = simulate_batch(plant, engine, batch, duration=duration)
    return single, batched


def test_every_controller_and_estimator_batched_is_simulate(engine_name):
    plant = plants.get("pendulum3")
    target, cases = _pendulum_cases(plant)
    single, batched = _both(plant, engine_name, target, lambda: _pendulum_cases(plant)[1], duration=0.15)
    for a, b in zip(single, batched):
        assert_same_run(a, b)
    statuses = [(t.status, t.status_time) for t in single]
    diverged = {time for status, time in statuses if status == "diverged"}
    assert len(diverged) >= 3, statuses  # three cases stopped at three different times, the rest ran on
    assert sum(status == "ok" for status, _ in statuses) >= len(cases) - 3
    assert single[-2].message.startswith("controller 'test_nan_after' returned a non-finite torque at t = 0.1")
    paths = [t.settings["loop"]["batch"]["path"] for t in batched]
    assert paths == ["vectorised"] * (len(cases) - 2) + ["per-case"] * 2
    assert {t.settings["loop"]["batch"]["size"] for t in batched} == {len(cases)}


@pytest.mark.simxval(requires=["pin_point"])
def test_constrained_model_free_batched_is_simulate(engine_name):
    plant = plants.get("fourbar")
    bound = controllers.gamma_bound(plant, 1e-3)
    target = plant.constraint_model().project([0.8, -1.3, 1.6])

    def cases():
        return [
            (
                controllers.ConstrainedModelFree(gamma=0.5 * bound, rho=rho, kp=25.0, kd=10.0, estimator=estimator),
                kwargs,
            )
            for rho in (0.0, 50.0)
            for estimator, kwargs in (("finite_difference", {}), ("kalman", {"noise_std": 1e-5, "seed": 2}))
        ] + [(controllers.ComputedTorque(kp=25.0, kd=10.0), {"torque_limits": "plant"})]

    single, batched = _both(plant, engine_name, target, cases, duration=0.1)
    for a, b in zip(single, batched):
        assert_same_run(a, b)
    assert all(t.constraint_violation is not None for t in batched)


def test_damped_plant_batched_is_simulate(engine_name):
    """arm4 has joint damping: the steppers recompute -damping q' before every physics step, as step() does."""
    plant = plants.get("arm4")
    bound = controllers.gamma_bound(plant, 1e-3)
    target = np.array(plant.q0) + 0.3

    def cases():
        return [
            (controllers.ComputedTorque(kp=25.0, kd=10.0), {}),
            (controllers.ModelFree(gamma=0.5 * bound, kp=25.0, kd=10.0), {"torque_limits": "plant"}),
            (controllers.PD(kp=50.0, kd=5.0, gravity_compensation=True), {"qd0": np.full(plant.n, 0.5)}),
        ]

    single, batched = _both(plant, engine_name, target, cases, duration=0.1)
    for a, b in zip(single, batched):
        assert_same_run(a, b)
