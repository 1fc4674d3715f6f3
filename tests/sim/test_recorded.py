"""Trajectories from anywhere (issue 23): a recorded log read from a CSV or a DataFrame, and compare_trajectories
across two time grids with a stated interpolation whose error is measured.

The shipped log ``examples/data/recorded_pendulum3.csv`` is a 500 Hz MuJoCo run with sensor noise, made by
``examples/data/make_recorded_log.py``; here the same case runs on the reference engine at 1 kHz and is compared
against it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import harness
from harness.sim.recorded import RecordedLogError
from harness.verdict.deviation import CrossValidationError, interpolate

JOINTS = ("joint1", "joint2", "joint3")
#: The verdict's position tolerance against the log (rad): the log's noise is 1e-4 rad (std), so its largest
#: sample of 3000 is about 4e-4 rad.
LOG_TOLERANCE = 1e-3


@pytest.fixture(scope="module")
def simulated(script):
    """The log's case at 1 kHz on the reference engine (Pinocchio, semi-implicit Euler): 2001 ticks."""
    return script.simulated_run("reference")


def _every_other(trajectory):
    """The same run at half the rate (rows 0, 2, 4, ...), as a log would hold it."""
    frame = pd.DataFrame({"t": trajectory.t[::2], **{j: trajectory.q[::2, i] for i, j in enumerate(trajectory.joints)}})
    return harness.Trajectory.from_frame(frame, joints=trajectory.joints, engine="half")


# --- reading logs -------------------------------------------------------------------------------------------


def test_the_shipped_log_reads_as_a_500_hz_trajectory(script):
    log = harness.Trajectory.from_csv(script.LOG, joints=JOINTS, qd="{joint}_qd", tau="{joint}_tau")
    assert log.engine == "log" and log.joints == JOINTS
    assert log.q.shape == log.qd.shape == log.tau.shape == (1000, 3)
    np.testing.assert_allclose(np.diff(log.t), 0.002, atol=1e-9)
    assert np.isnan(log.q_ref).all() and np.isnan(log.tau_cmd).all()
    assert log.settings["log"] == {"source": str(script.LOG), "form": "wide"}


def test_a_missing_column_is_named_in_one_line(script):
    with pytest.raises(RecordedLogError, match=r"no column 'joint1_vel' \(joint 'joint1' qd, rad/s\)") as info:
        harness.Trajectory.from_csv(script.LOG, joints=JOINTS, qd="{joint}_vel")
    assert "\n" not in str(info.value) and "recorded_pendulum3.csv" in str(info.value)
    with pytest.raises(RecordedLogError, match=r"no column 'time' \(time, s\)"):
        harness.Trajectory.from_csv(script.LOG, joints=JOINTS, time="time")
    with pytest.raises(RecordedLogError, match="name the joints"):
        harness.Trajectory.from_csv(script.LOG)


def test_columns_by_list_and_a_time_that_goes_back():
    frame = pd.DataFrame({"time": [0.0, 0.1, 0.2], "a": [1.0, 2.0, 3.0], "b": [4.0, 5.0, 6.0]})
    log = harness.Trajectory.from_frame(frame, joints=["j1", "j2"], time="time", q=["a", "b"], plant="arm")
    assert log.plant == "arm" and log.q.tolist() == [[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]]
    with pytest.raises(RecordedLogError, match="strictly increasing"):
        harness.Trajectory.from_frame(frame.iloc[::-1], joints=["j1", "j2"], time="time", q=["a", "b"])


def test_the_long_form_round_trips_to_frame(simulated):
    back = harness.Trajectory.from_frame(simulated.to_frame())
    assert back.joints == simulated.joints
    for name in ("t", "q", "qd", "q_ref", "tau_cmd", "tau"):
        np.testing.assert_array_equal(getattr(back, name), getattr(simulated, name), err_msg=name)
    assert back.settings["log"]["form"] == "long"


# --- two time grids -----------------------------------------------------------------------------------------


def test_two_grids_are_refused_unless_resampling_is_asked_for(simulated):
    half = _every_other(simulated)
    with pytest.raises(CrossValidationError, match="different time grids.*resample='linear' or 'cubic'"):
        harness.compare_trajectories(simulated, half)
    with pytest.raises(CrossValidationError, match="resample = 'spline'"):
        harness.compare_trajectories(simulated, half, resample="spline")


def test_one_grid_with_resample_is_the_plain_comparison(simulated, script):
    other = script.simulated_run("reference")
    plain = harness.compare_trajectories(simulated, other)
    asked = harness.compare_trajectories(simulated, other, resample="cubic")
    assert asked.interpolation is None and asked.interpolation_error == 0.0
    np.testing.assert_array_equal(asked.difference, plain.difference)
    np.testing.assert_array_equal(asked.t, plain.t)


def test_the_interpolation_error_at_500_hz_is_measured(simulated):
    """The 1 kHz run resampled at 500 Hz and interpolated back onto its own ticks: the error linear interpolation
    makes on this signal is what the deviation states, and it obeys the bound h^2/8 max|q''| of linear
    interpolation (h = 2 ms); cubic interpolation makes far less."""
    half = _every_other(simulated)
    deviation = harness.compare_trajectories(simulated, half, resample="linear")
    # the coarse samples are ticks of the fine run: the compared values are the same numbers
    assert deviation.rows_compared == 1001 and deviation.max_abs == 0.0
    assert deviation.interpolation == "linear" and deviation.resampled == "a"
    between = np.arange(1, len(simulated.t) - 1, 2)
    back = interpolate(half.t, half.q, simulated.t[between], "linear")
    measured = float(np.abs(back - simulated.q[between]).max())
    assert deviation.interpolation_error == pytest.approx(measured, rel=1e-12)
    qdd = np.diff(simulated.qd, axis=0) / 1e-3
    bound = 0.002**2 / 8 * np.abs(qdd).max()
    assert 0 < measured <= bound, (measured, bound)
    cubic = harness.compare_trajectories(simulated, half, resample="cubic")
    assert cubic.interpolation_error < measured / 10, (cubic.interpolation_error, measured)
    assert "reference interpolated (linear) onto half's 1001 samples" in deviation.describe()


def test_offset_log_times_are_interpolated_within_the_stated_error(simulated):
    """Log samples between the simulation's ticks (0.5 ms late): the deviation from the true values is the
    interpolation error, and it stays below the stated one."""
    offset = simulated.t[1:-1:2] + 0.0005
    truth = interpolate(simulated.t, simulated.q, offset, "cubic")
    log = harness.Trajectory.from_frame(
        pd.DataFrame({"t": offset, **{j: truth[:, i] for i, j in enumerate(JOINTS)}}), joints=JOINTS
    )
    deviation = harness.compare_trajectories(log, simulated, resample="linear")
    assert deviation.resampled == "b" and deviation.rows_compared == len(offset)
    assert 0 < deviation.max_abs <= deviation.interpolation_error


def test_a_1_khz_run_against_the_recorded_500_hz_log(simulated, script):
    """What issue 23 asks to show: the reference engine at 1 kHz against MuJoCo's noisy 500 Hz log. The verdict
    holds at LOG_TOLERANCE, and both the deviation (sensor noise, 1e-4 rad std) and the interpolation error it
    adds (measured on the simulated signal at the log's step) are below it."""
    log = harness.Trajectory.from_csv(script.LOG, joints=JOINTS, qd="{joint}_qd", tau="{joint}_tau")
    deviation = harness.compare_trajectories(simulated, log, resample="linear")
    assert deviation.interpolation == "linear" and deviation.resampled == "a"
    assert deviation.rows_compared == 1000 and deviation.skipped_rows == 0
    assert deviation.max_abs < LOG_TOLERANCE, deviation.describe()
    assert deviation.interpolation_error < LOG_TOLERANCE / 100, deviation.describe()
    assert 3 * script.NOISE_Q > deviation.rms > 0.5 * script.NOISE_Q, deviation.describe()
    torque = harness.compare_trajectories(simulated, log, "tau", resample="linear")
    assert torque.skipped_rows == 0 and torque.max_abs < 10 * script.NOISE_TAU, torque.describe()
