"""``Measurement.of`` and ``BatchMeasurement.of`` (the closed loop's fast construction) against the constructors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.base import BatchMeasurement, Measurement

FIELDS = ("t", "q", "q_ref", "qd_ref", "qdd_ref", "qd_true", "qdd_true", "tau_applied")


def _values(shape) -> list:
    rng = np.random.default_rng(3)
    return [0.25] + [rng.normal(size=shape) for _ in FIELDS[1:]]


@pytest.mark.parametrize("cls, shape", [(Measurement, (3,)), (BatchMeasurement, (4, 3))])
def test_of_builds_what_the_constructor_builds(cls, shape):
    values = _values(shape)
    built, made = cls(**dict(zip(FIELDS, values))), cls.of(*values)
    assert type(made) is cls
    assert dataclasses.fields(made) == dataclasses.fields(built)
    for name, value in zip(FIELDS, values):
        assert getattr(made, name) is value and getattr(built, name) is value
    assert repr(made) == repr(built)
    assert cls.of(**dict(zip(FIELDS, values))).q is values[1]  # by keyword too (the loop's call)
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.q = values[2]


def test_row_and_take_are_views_of_the_batch():
    values = _values((4, 3))
    batch = BatchMeasurement.of(*values)
    row = batch.row(2)
    assert type(row) is Measurement and row.t == 0.25
    for name, value in zip(FIELDS[1:], values[1:]):
        assert np.shares_memory(getattr(row, name), value) and np.array_equal(getattr(row, name), value[2])
    taken = batch.take(slice(1, 3))
    assert type(taken) is BatchMeasurement
    for name, value in zip(FIELDS[1:], values[1:]):
        assert np.shares_memory(getattr(taken, name), value) and np.array_equal(getattr(taken, name), value[1:3])
