"""Every built-in engine, and the Pinocchio reference engine, passes the public conformance kit."""

import pytest

from harness.checks.conformance import ConformanceTolerances, EngineConformance, check_engine

pytestmark = pytest.mark.engines


class TestMujoco(EngineConformance):
    engine = "mujoco"


class TestPybullet(EngineConformance):
    engine = "pybullet"


class TestDart(EngineConformance):
    engine = "dart"
    #: DART 6.20's CouplerConstraint builds its LCP from joint_b's velocity change alone (the reaction on joint_a
    #: is applied but not modelled), so it leaves a velocity error every step and has no ERP to correct it:
    #: measured 2.5e-3 rad in the kit's 0.5 s coupling run (1.2e-3 rad after 5 s in tests/constraints), against
    #: <= 1.1e-6 on the other engines. An ignored coupling is 0.27 rad off in the same run.
    tolerances = ConformanceTolerances(coupling_violation=5e-3)


class TestReference(EngineConformance):
    engine = "reference"


class TestMujocoOnArm4(EngineConformance):
    """A second plant: skew axes, a continuous joint, harness-applied damping, a merged fixed link."""

    engine = "mujoco"
    plant = "arm4"


def test_check_engine_reports_every_check():
    outcome = check_engine("reference")
    contact = {"joint_limits", "contact"}  # the reference engine declares neither capability: visible skips
    assert len(outcome) == 11 and all(outcome[name] == "passed" for name in outcome if name not in contact), outcome
    for name in contact:
        assert outcome[name] == f"skipped: engine 'reference' does not declare capability {name!r}", outcome


def test_check_engine_runs_the_contact_checks_on_an_engine_declaring_them():
    outcome = check_engine("mujoco")
    assert outcome == {name: "passed" for name in outcome} and len(outcome) == 11, outcome
