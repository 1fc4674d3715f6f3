"""Drake passes the public conformance kit (arm4, the other plants of the audit and the free swings are in the
engine-parametrised tests, Drake included). Measured (drake 1.51.1), pendulum3: audit 9.3e-16 (M), 8.2e-16
(bias), 1.4e-15 (q''); free swing 6.8e-15 rad; torque response 1.1e-15 rad; pin 4.8e-8 m, coupling 2.9e-9 rad, inside
the kit's default tolerances, so none is widened."""

import pytest

from harness.checks.conformance import EngineConformance

pytest.importorskip("pydrake")

pytestmark = pytest.mark.engines


class TestDrake(EngineConformance):
    engine = "drake"
