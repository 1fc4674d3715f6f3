"""CrossValidation's outcome beside its agreement verdict, on the real engines: engines that all diverge alike
agree (engine-independent) while the controller failed, and ``assert_tracks`` says so.

Measured (mujoco, pybullet, dart, drake): the model-free controller at 3 x gamma_bound on pendulum3 (0.5 rad step)
diverges on every engine at t = 0.013 s, the runs agreeing to 3.3e-9 (scaled by max(1 rad, |q|)) over the 13
samples before; computed torque (kp = 100, kd = 20) is within 1e-6 rad of the target from 1.6 s on; zero torque
stays hanging, 0.5 rad away.
"""

from __future__ import annotations

import warnings
from types import SimpleNamespace

import numpy as np
import pytest

import controllers
import harness
import plants
from harness.verdict.metrics import Tolerances, case_outcome, compare_group, group_outcome

pytestmark = pytest.mark.engines

STEP = [0.5, 0.0, 0.0]


@pytest.fixture(scope="module")
def diverging():
    plant = plants.get("pendulum3")
    gamma = 3.0 * controllers.gamma_bound(plant, control_dt=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", controllers.GammaWarning)  # expected: 3 x the bound
        return harness.cross_validate(
            plant, controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0), q_ref=STEP, duration=0.5
        )


def test_engines_that_all_diverge_agree_but_the_outcome_says_diverged(diverging):
    assert set(diverging.statuses.values()) == {"diverged"} and diverging.engines == tuple(harness.engine_names())
    assert diverging.engine_independent is True
    diverging.assert_engine_independent()
    assert diverging.outcome == "diverged"
    with pytest.raises(AssertionError) as info:
        diverging.assert_tracks()
    first = str(info.value).splitlines()[0]
    assert first.startswith("the controller does not track: outcome diverged (") and "mujoco=diverged" in first, first


def test_the_summary_and_repr_show_the_outcome_and_the_samples(diverging):
    assert diverging.samples == min(p["samples"] for p in diverging.pairs)
    assert 5 <= diverging.samples <= 20  # diverged at 13 ms of 1 ms ticks
    assert f"compared on {diverging.samples} samples" in diverging.reasons
    lines = diverging.summary().splitlines()
    assert lines[0].startswith("controller 'model_free' on plant 'pendulum3': engine-independent"), lines
    assert f"  - compared on {diverging.samples} samples" in lines, lines
    each = ", ".join(f"{e}=diverged" for e in diverging.engines)
    assert f"outcome: diverged ({each})" in lines, lines
    text = repr(diverging)
    assert len(text) < 300 and "outcome='diverged'" in text and "verdict='engine-independent'" in text, text


def test_a_tracking_controller_passes_assert_tracks():
    result = harness.cross_validate(
        "pendulum3", controllers.ComputedTorque(kp=100.0, kd=20.0), q_ref=STEP, duration=2.0
    )
    assert result.outcome == "tracked" and result.engine_independent is True, result.summary()
    assert result.samples == 2001
    result.assert_tracks()
    result.assert_engine_independent()


def test_a_stable_controller_that_never_gets_there_is_not_tracking():
    result = harness.cross_validate("pendulum3", controllers.make_controller("zero_torque"), q_ref=STEP, duration=0.5)
    assert result.outcome == "not_tracking" and set(result.statuses.values()) == {"ok"}, result.summary()
    with pytest.raises(AssertionError, match="^the controller does not track: outcome not_tracking"):
        result.assert_tracks()


# ---- the outcome rules, on stand-in records


def _run(status: str) -> SimpleNamespace:
    return SimpleNamespace(status=status, q=np.zeros((10, 1)), status_time=0.5 if status == "diverged" else None)


@pytest.mark.parametrize(
    "statuses, tracked, outcome",
    [
        ({"a": "ok", "b": "ok"}, {"a": 1.0, "b": 1.0}, "tracked"),
        ({"a": "ok", "b": "ok"}, {"a": 0.0, "b": 0.0}, "not_tracking"),
        ({"a": "ok", "b": "ok"}, {"a": 1.0, "b": 0.0}, "mixed"),
        ({"a": "ok", "b": "diverged"}, {"a": 1.0, "b": 0.0}, "mixed"),
        ({"a": "diverged", "b": "diverged"}, {"a": 0.0, "b": 0.0}, "diverged"),
        # an engine without a result takes no part; none with one: unknown
        ({"a": "ok", "b": "error"}, {"a": "tracked", "b": ""}, "tracked"),
        ({"a": "unsupported", "b": "error"}, {"a": None, "b": None}, "unknown"),
    ],
)
def test_the_group_outcome(statuses, tracked, outcome):
    runs = {e: _run(s) for e, s in statuses.items()}
    comparison = compare_group("g", runs, {}, Tolerances(), tracked=tracked)
    assert comparison.outcome == outcome, comparison.outcomes
    assert group_outcome({e: case_outcome(statuses[e], tracked[e]) for e in statuses}) == outcome
