"""Every built-in engine, and the Pinocchio reference engine, passes the public conformance kit."""

import pytest

from harness.testing import EngineConformance

pytestmark = pytest.mark.engines


class TestMujoco(EngineConformance):
    engine = "mujoco"


class TestPybullet(EngineConformance):
    engine = "pybullet"


class TestDart(EngineConformance):
    engine = "dart"


class TestReference(EngineConformance):
    engine = "reference"


class TestMujocoOnArm4(EngineConformance):
    """A second plant: skew axes, a continuous joint, harness-applied damping, a merged fixed link."""

    engine = "mujoco"
    plant = "arm4"
