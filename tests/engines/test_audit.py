"""The model audit: every engine's own M(q), bias and q'' equal Pinocchio's on every registered plant."""

from __future__ import annotations

import pytest

import plants
from harness.checks.audit import audit
from harness.engines import UnsupportedFeatureError

pytestmark = pytest.mark.engines


def test_audit(engine_name, plant_name, tol):
    try:
        result = audit(plants.get(plant_name), engine_name, samples=20, seed=0)
    except UnsupportedFeatureError as exc:  # e.g. a plant constraint this engine cannot enforce
        pytest.skip(f"feature not supported: {exc}")
    assert result.plant == plant_name and result.engine == engine_name
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL, result
    assert result.bias_rel_err <= tol.AUDIT_BIAS_REL, result
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL, result


def test_audit_is_seeded(engine_name, tol):
    first = audit("pendulum2", engine_name, samples=3, seed=7)
    again = audit("pendulum2", engine_name, samples=3, seed=7)
    assert (first.mass_rel_err, first.bias_rel_err, first.qdd_rel_err) == (
        again.mass_rel_err,
        again.bias_rel_err,
        again.qdd_rel_err,
    )
    assert first.samples == 3 and first.seed == 7


def test_audit_needs_a_sample(engine_name):
    with pytest.raises(ValueError, match="at least 1 sample"):
        audit("pendulum1", engine_name, samples=0)


def test_audit_in_a_plant_joint_order_that_is_not_the_files(engine_name, tol):
    """The plant's joint order is everywhere's order: PyBullet's mass matrix and bias came back in its own joint
    order (pendulum3 listed as joint3, joint1, joint2 audited M 2.5 and bias 3.9 on PyBullet)."""
    base = plants.get("pendulum3")
    permuted = plants.Plant.from_urdf(base.urdf, name="pendulum3_permuted", joints=("joint3", "joint1", "joint2"))
    result = audit(permuted, engine_name, samples=5)
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL and result.bias_rel_err <= tol.AUDIT_BIAS_REL, result
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL, result
