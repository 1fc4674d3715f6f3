"""The vectorised forms of the controllers and estimators, engine-free (controllers.testing.check_batch): every
built-in one, in every parameter form, row for row bit-identical to its own scalar compute, also after cases drop
out; the grouping, the per-case fallback and the kit's own failure on a broken batch form."""

from __future__ import annotations

import numpy as np
import pytest
from batch_helpers import Plain

import controllers
import plants
from controllers.base import BatchController, BatchEstimator
from controllers.batch import PER_CASE, VECTORISED, batch_controllers, vectorises
from controllers.estimators import ESTIMATORS, make_estimator
from controllers.model_free import ModelFreeBatch
from controllers.testing import check_batch, check_batch_estimator

ESTIMATOR_FORMS = {
    "ideal": [{}],
    "finite_difference": [{}],
    "savgol": [{"window": 9}, {"window": 15, "order": 4}],
    "levant": [{"L": 200.0}, {"L": 900.0, "substeps": 4}, {"interpolate": False}],
    "kalman": [{"jerk_psd": 1e4}, {"jerk_psd": [1e3, 1e5, 1e7], "noise_std": 1e-3}],
}


def test_every_registered_estimator_has_a_form_here():
    assert set(ESTIMATOR_FORMS) == set(ESTIMATORS)


@pytest.mark.parametrize("name", sorted(ESTIMATOR_FORMS))
def test_estimator_batch_is_its_scalar_form(name):
    forms = ESTIMATOR_FORMS[name]
    paths = check_batch_estimator(lambda: [make_estimator(name, **forms[i % len(forms)]) for i in range(6)])
    assert paths == [VECTORISED] * 6


def _gain_forms(n: int):
    return [3.0, np.linspace(1.0, 3.0, n), np.diag(np.linspace(1.0, 3.0, n)) + 0.1]


def test_model_free_batch_in_every_gain_form():
    plant = plants.get("pendulum3")

    def make():
        out = []
        for i, gamma in enumerate(_gain_forms(plant.n) * 2):
            estimator = ["finite_difference", "ideal", {"name": "savgol", "window": 9}, "levant", "kalman"][i % 5]
            out.append(
                controllers.ModelFree(
                    gamma=gamma,
                    kp=25.0 + i,
                    kd=[10.0, 9.0, 8.0],
                    estimator=estimator,
                    u0=0.1 * i,
                    anti_windup=i % 2 == 1,
                )
            )
        return out

    assert check_batch(make, plant) == [VECTORISED] * 6


def test_constrained_model_free_batch():
    plant = plants.get("fourbar")

    def make():
        return [
            controllers.ConstrainedModelFree(gamma=gamma, rho=rho, kp=25.0, kd=10.0)
            for rho in (0.0, 20.0)
            for gamma in _gain_forms(plant.n)
        ]

    assert check_batch(make, plant) == [VECTORISED] * 6


@pytest.mark.parametrize("plant_name", ["pendulum3", "arm4"])  # arm4: joint damping in the inverse dynamics
def test_computed_torque_pd_and_zero_torque_batches(plant_name):
    plant = plants.get(plant_name)

    def make():
        return [
            controllers.ComputedTorque(kp=25.0, kd=10.0),
            controllers.ComputedTorque(kp=[20.0] * plant.n, kd=5.0, estimator="kalman"),
            controllers.PD(kp=10.0, kd=1.0),
            controllers.PD(kp=10.0, kd=1.0, gravity_compensation=True, estimator="finite_difference"),
            controllers.ZeroTorque(),
        ]

    assert check_batch(make, plant) == [VECTORISED] * 5


def test_a_controller_without_a_batch_form_runs_case_by_case():
    plant = plants.get("pendulum3")
    paths = check_batch(lambda: [Plain(kp=1.0), controllers.PD(kp=1.0, kd=1.0), Plain(kp=2.0)], plant)
    assert paths == [PER_CASE, VECTORISED, PER_CASE]


def test_a_subclass_overriding_compute_does_not_inherit_the_batch_form():
    class Shifted(controllers.PD):
        def compute(self, measurement):
            return super().compute(measurement) + 1.0

    assert vectorises(controllers.PD) and not vectorises(Shifted)
    paths = check_batch(lambda: [Shifted(kp=1.0, kd=1.0), controllers.PD(kp=1.0, kd=1.0)], plants.get("pendulum1"))
    assert paths == [PER_CASE, VECTORISED]


def test_batches_meet_the_protocols():
    plant = plants.get("pendulum3")
    built = [controllers.ModelFree(gamma=1.0, kp=1.0, kd=1.0), controllers.ModelFree(gamma=2.0, kp=1.0, kd=1.0)]
    for controller in built:
        controller.reset(plant, 1e-3)
    batch = controllers.ModelFree.batch(built)
    assert isinstance(batch, BatchController) and isinstance(batch.estimator, BatchEstimator)
    assert isinstance(batch_controllers([Plain(1.0)]), BatchController)


def test_batching_refuses_a_repeated_instance_and_unreset_ones():
    plant = plants.get("pendulum3")
    controller = controllers.PD(kp=1.0, kd=1.0)
    controller.reset(plant, 1e-3)
    with pytest.raises(controllers.ControllerError, match="appears twice"):
        batch_controllers([controller, controller])
    with pytest.raises(controllers.ControllerError, match="before reset"):
        controllers.ModelFree.batch([controllers.ModelFree(gamma=1.0, kp=1.0, kd=1.0)])


class _BrokenBatch(ModelFreeBatch):
    """A batch form that forgets the per-case gains (uses the first case's for all)."""

    def compute(self, measurement):
        self._gamma_dt = np.broadcast_to(self._gamma_dt[:1], self._gamma_dt.shape).copy()
        return super().compute(measurement)


class _Broken(controllers.ModelFree):
    @classmethod
    def batch(cls, instances):
        return _BrokenBatch(instances)


def test_the_kit_fails_on_a_broken_batch_form():
    with pytest.raises(AssertionError, match="batched .* != own"):
        check_batch(lambda: [_Broken(gamma=g, kp=25.0, kd=10.0) for g in (1.0, 5.0)], plants.get("pendulum3"))
