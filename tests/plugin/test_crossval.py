"""harness.cross_validate and harness.compare_trajectories on the real engines.

Measured here (mujoco 4.0.1, pybullet 3.2.7, dartpy 6.20.0): computed torque (kp = 100, kd = 20) on
pendulum3, 1 s: worst pair mujoco-pybullet 1.1e-12 rad, dart-mujoco 2e-16 rad; with 0.05 N m s/rad of extra
damping on one engine only, that engine is 1e-3 .. 1e-2 rad away from the others after 1 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from damped_engine import register as register_damped
from damped_engine import unregister as unregister_damped

import controllers
import harness
import plants
from harness.crossval import CrossValidation, CrossValidationError
from harness.engines import CAP_PIN_POINT, get_engine_class, register_engine, unregister_engine
from harness.verdict.metrics import Tolerances

pytestmark = pytest.mark.engines

#: the project's bound for engines set up alike on a contact-free plant (measured 1.1e-12 rad, see above)
AGREE_RAD = 1e-8
#: what the extra damping must at least do to the damped engine after 1 s (measured >= 1e-3 rad)
DISAGREE_RAD = 1e-5
STEP = [0.5, 0.0, 0.0]


def computed_torque():
    return controllers.ComputedTorque(kp=100.0, kd=20.0)


@pytest.fixture(scope="module")
def agreeing() -> CrossValidation:
    return harness.cross_validate("pendulum3", computed_torque(), q_ref=STEP, duration=1.0)


@pytest.fixture
def damped():
    name = register_damped("mujoco")
    yield name
    unregister_damped("mujoco")


def test_engines_set_up_alike_are_engine_independent(agreeing):
    assert agreeing.engines == tuple(harness.engine_names())
    assert agreeing.engine_independent is True and agreeing.verdict == "engine-independent"
    assert 0 < agreeing.worst_q_dev <= AGREE_RAD
    assert agreeing.worst_pair in {(p["engine_a"], p["engine_b"]) for p in agreeing.pairs}
    assert any(reason.startswith("all ok; worst q deviation") for reason in agreeing.reasons), agreeing.reasons
    assert set(agreeing.statuses.values()) == {"ok"} and set(agreeing.trajectories) == set(agreeing.engines)
    assert set(agreeing.metrics) == set(agreeing.engines) and "iae" in agreeing.metrics["mujoco"]
    agreeing.assert_engine_independent()


def test_the_verdict_is_the_runners_compare_group(agreeing):
    from harness.verdict.metrics import case_metrics, compare_group

    metrics = {e: case_metrics(t) for e, t in agreeing.trajectories.items()}
    expected = compare_group(agreeing.comparison.group, agreeing.trajectories, metrics, Tolerances())
    assert agreeing.comparison.pairs == expected.pairs and agreeing.reasons == expected.reasons


def test_one_engine_made_to_disagree_fails_with_a_readable_message(damped):
    engines = ["dart", "mujoco", damped]
    result = harness.cross_validate("pendulum3", computed_torque(), q_ref=STEP, duration=1.0, engines=engines)
    assert result.engine_independent is False
    assert damped in result.worst_pair and result.worst_q_dev >= DISAGREE_RAD
    by_pair = {(p["engine_a"], p["engine_b"]): p["q_max_dev"] for p in result.pairs}
    assert by_pair[("dart", "mujoco")] <= AGREE_RAD  # the two untouched engines still agree
    with pytest.raises(AssertionError) as info:
        result.assert_engine_independent()
    message = str(info.value)
    assert message.splitlines()[0].startswith("controller 'computed_torque' on plant 'pendulum3': engine-dependent")
    assert f"q deviation dart-{damped} = " in message and "> q_max_dev 1e-08 rad" in message
    assert f"worst pair: dart vs {damped}" in message or f"worst pair: mujoco vs {damped}" in message
    assert "on joint 'joint" in message and "at t = " in message
    assert "statuses: dart=ok, mujoco=ok, mujoco_damped=ok" in message


def test_tolerances_decide(damped):
    loose = harness.cross_validate(
        "pendulum3",
        computed_torque(),
        q_ref=STEP,
        duration=1.0,
        engines=["mujoco", damped],
        tolerances={"q_max_dev": 1.0, "metric_rel_spread": 1.0},
    )
    assert loose.engine_independent is True, loose.reasons
    with pytest.raises(CrossValidationError, match="unknown tolerance 'q_max'; valid: "):
        harness.cross_validate("pendulum3", computed_torque(), q_ref=STEP, duration=1.0, tolerances={"q_max": 1.0})


def test_an_engine_without_a_capability_is_unsupported_and_the_verdict_unknown():
    parent = get_engine_class("mujoco")

    class NoPin(parent):
        name = "mujoco_nopin"
        capabilities = parent.capabilities - {CAP_PIN_POINT}

    register_engine(NoPin.name, NoPin, overwrite=True)
    try:
        fourbar = plants.get("fourbar")
        controller = controllers.make_controller("constrained_model_free", gamma=5.0, rho=50.0, kp=25.0, kd=10.0)
        result = harness.cross_validate(
            fourbar,
            controller,
            q_ref=fourbar.project(np.array(fourbar.q0) + [0.1, 0, 0]),
            duration=0.2,
            engines=["mujoco", NoPin.name],
        )
    finally:
        unregister_engine(NoPin.name)
    assert result.statuses == {"mujoco": "ok", "mujoco_nopin": "unsupported"}
    assert "lacks capability 'pin_point'" in result.messages["mujoco_nopin"]
    assert result.engine_independent is None and result.worst_pair is None
    with pytest.raises(AssertionError, match="unknown"):
        result.assert_engine_independent()


def test_every_engine_diverging_at_the_same_tick_is_compared_up_to_the_divergence():
    plant = plants.get("pendulum3")
    gamma = 3.0 * controllers.gamma_bound(plant, 1e-3)  # measured: diverges by 0.013 s on every engine
    with pytest.warns(controllers.GammaWarning, match="expect divergence"):
        result = harness.cross_validate(
            plant, controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0), q_ref=STEP, duration=0.5
        )
    assert set(result.statuses.values()) == {"diverged"}
    assert result.engine_independent is True, result.reasons
    assert any("every engine diverged" in reason for reason in result.reasons)
    assert all(len(t.t) < 501 for t in result.trajectories.values())


def test_compare_trajectories_handles_unequal_lengths_and_the_nan_torque_row(agreeing):
    long = agreeing.trajectories["mujoco"]
    short = harness.simulate("pendulum3", "dart", computed_torque(), q_ref=STEP, duration=0.5)
    assert len(long.t) == 1001 and len(short.t) == 501
    with pytest.raises(ValueError):  # what users tripped over: numpy refuses to broadcast
        np.max(np.abs(long.q - short.q))
    assert math.isnan(np.max(np.abs(long.tau - agreeing.trajectories["dart"].tau)))  # the last torque row is NaN
    q = harness.compare_trajectories(long, short)
    assert (q.rows_a, q.rows_b, q.rows_compared, q.skipped_rows) == (1001, 501, 501, 0)
    assert q.max_abs <= AGREE_RAD and q.difference.shape == (501, 3)
    assert "compared the first 501 of 1001 and 501 rows" in q.describe()
    tau = harness.compare_trajectories(long, agreeing.trajectories["dart"], "tau")
    assert tau.rows_compared == 1000 and tau.skipped_rows == 1 and math.isfinite(tau.max_abs)
    assert tau.worst_joint in long.joints and 0.0 <= tau.worst_time <= 1.0


def test_compare_trajectories_refuses_another_time_grid(agreeing):
    coarse = harness.simulate("pendulum3", "mujoco", computed_torque(), q_ref=STEP, duration=0.1, control_dt=2e-3)
    with pytest.raises(CrossValidationError, match="different time grids .*control periods 0.001 s and 0.002 s"):
        harness.compare_trajectories(agreeing.trajectories["mujoco"], coarse)
    with pytest.raises(CrossValidationError, match="quantity = 'qdd'; compare one of q, qd"):
        harness.compare_trajectories(coarse, coarse, "qdd")


def test_frames_and_plot(agreeing):
    engines = len(agreeing.engines)
    frame = agreeing.to_frame()
    assert len(frame) == engines * 1001 * 3 and set(frame["engine"]) == set(
        agreeing.engines
    )  # engines x ticks x joints
    assert {"t", "joint", "q", "tau", "error"} <= set(frame.columns)
    deviations = agreeing.deviation_frame()
    pairs = engines * (engines - 1) // 2
    assert len(deviations) == pairs * 1001 * 3
    assert list(deviations.columns) == ["engine_a", "engine_b", "t", "joint", "deviation"]
    assert deviations["deviation"].abs().max() == pytest.approx(agreeing.worst_q_dev)
    metrics = agreeing.metrics_frame()
    assert set(metrics["engine"]) == set(agreeing.engines) and "iae" in set(metrics["metric"])
    figure = agreeing.plot()
    assert len(figure.axes) == 3 + 1  # one panel per joint, one for the pairs
    assert figure.get_suptitle() == "pendulum3, controller computed_torque: engine-independent"


def test_through_the_process_executor_the_trajectories_are_identical(agreeing):
    result = harness.cross_validate(
        "pendulum3", computed_torque(), q_ref=STEP, duration=1.0, executor="process", workers=2
    )
    for engine, trajectory in agreeing.trajectories.items():
        np.testing.assert_array_equal(result.trajectories[engine].q, trajectory.q)
    assert result.reasons == agreeing.reasons


@pytest.mark.parametrize(
    "engines, message",
    [
        (["mujoco", "mujoko"], "unknown engine 'mujoko'; registered engines: "),
        (["mujoco", "mujoco"], "lists an engine twice"),
        ([], "engines is empty"),
    ],
)
def test_bad_engine_lists_are_one_line(engines, message):
    with pytest.raises(CrossValidationError, match=message) as info:
        harness.cross_validate("pendulum1", computed_torque(), q_ref=[0.1], duration=0.01, engines=engines)
    assert "\n" not in str(info.value)


def test_a_controller_that_raises_is_raised_naming_the_engine():
    class Broken(controllers.PD):
        name = "broken"

        def compute(self, measurement):
            raise ZeroDivisionError("the user's bug")

    with pytest.raises(ZeroDivisionError, match="the user's bug") as info:
        harness.cross_validate("pendulum1", Broken(kp=1.0, kd=1.0), q_ref=[0.1], duration=0.01, engines=["mujoco"])
    assert "(cross_validate: while running engine 'mujoco')" in info.value.__notes__
