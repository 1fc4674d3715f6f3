"""The batched constrained model-free controller (issue 22): rho = 0 and rho > 0 cases of one plant form one
vectorised group, and each row is still bit for bit its own instance's compute (rho = 0: ModelFree's update)."""

from __future__ import annotations

import numpy as np
import pytest

import controllers
import plants
from controllers.batch import VECTORISED, batch_controllers
from controllers.constrained_model_free import ConstrainedModelFreeBatch
from controllers.testing import check_batch

GAINS = (3.0, np.array([1.0, 2.0, 3.0]), np.diag([1.0, 2.0, 3.0]) + 0.1)  # scalar, per joint, matrix


def _fresh(rhos):
    return [controllers.ConstrainedModelFree(gamma=3.0, rho=rho, kp=25.0, kd=10.0) for rho in rhos]


def test_rho_zero_and_rho_cases_share_one_group():
    instances = _fresh([0.0, 50.0, 0.0, 20.0])
    for instance in instances:
        instance.reset(plants.get("fourbar"), 1e-3)
    batch = batch_controllers(instances)
    assert isinstance(batch.inner, ConstrainedModelFreeBatch)  # not two groups run one after the other
    assert batch.paths == [VECTORISED] * 4


@pytest.mark.parametrize("gamma", GAINS, ids=["scalar", "per_joint", "matrix"])
@pytest.mark.parametrize(
    "rhos",
    [(0.0, 50.0), (50.0, 0.0, 50.0, 0.0), (0.0, 20.0, 0.0, 20.0), (0.0, 0.0), (50.0, 20.0)],
    ids=["mixed", "rho_first", "zero_first", "all_zero", "all_rho"],  # keep() halfway leaves all-rho / all-zero
)
@pytest.mark.parametrize("anti_windup", [False, True])
def test_each_row_is_its_own_compute(gamma, rhos, anti_windup):
    plant = plants.get("fourbar")

    def make():
        return [
            controllers.ConstrainedModelFree(gamma, rho, 25.0, 10.0, u0=0.1 * i, anti_windup=anti_windup)
            for i, rho in enumerate(rhos)
        ]

    assert check_batch(make, plant) == [VECTORISED] * len(rhos)


def test_eq66_with_rho_zero_is_not_model_free_to_the_bit():
    """Why the batch chooses per row: u - dt (gamma e + 0 Phi u) and ModelFree's u - (gamma dt) e differ in the
    last bits, so a rho = 0 row computed with eq. 66 would not be its scalar compute."""
    rng = np.random.default_rng(0)
    u, e, gamma, dt = rng.normal(size=1000), rng.normal(size=1000), 3.0, 1e-3
    assert not np.array_equal(u - dt * (gamma * e + 0.0 * u), u - (gamma * dt) * e)


def _rows_as(rho_rows_of):
    """A ``_split_rows`` that files the rows ``rho_rows_of(rho)`` picks as rho rows, whatever their rho."""

    def split(self):
        has_rho = rho_rows_of(self._rho[:, 0])
        self._rho_rows, self._has_rho = np.flatnonzero(has_rho), has_rho[:, None]
        self._all_rho = bool(has_rho.all())
        self._phi_u = np.zeros(self._u.shape)

    return split


@pytest.mark.parametrize(
    "broken",
    [lambda rho: np.zeros(rho.shape, dtype=bool), lambda rho: np.ones(rho.shape, dtype=bool)],
    ids=["rho_rows_given_model_free", "rho_zero_rows_given_eq66"],
)
def test_a_row_given_the_other_formula_fails_the_contract(monkeypatch, broken):
    monkeypatch.setattr(ConstrainedModelFreeBatch, "_split_rows", _rows_as(broken))
    with pytest.raises(AssertionError, match="batched"):
        check_batch(lambda: _fresh([0.0, 50.0]), plants.get("fourbar"))
