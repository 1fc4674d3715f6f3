"""CrossValidation.plot() with a recorded log (issue 23): every engine's line and the log's markers, labelled
"recorded", in the joints' panels and in the deviation panel (each engine against the log, with its interpolation
error). The log is the shipped 500 Hz one (examples/data/recorded_pendulum3.csv, a noisy MuJoCo run)."""

from __future__ import annotations

import numpy as np
import pytest

import harness
from harness.crossval_view import MAX_LOG_MARKERS, RECORDED_LABEL

pytestmark = pytest.mark.engines

JOINTS = ("joint1", "joint2", "joint3")


def _cross_validate(script, against=None, duration=None):
    import controllers

    return harness.cross_validate(
        script.PLANT,
        controllers.ComputedTorque(kp=100.0, kd=20.0),
        q_ref=script.reference,
        duration=script.DURATION if duration is None else duration,
        control_dt=script.CONTROL_DT,
        against=against,
    )


@pytest.fixture(scope="module")
def against_log(script, log):
    """The log's case on every registered engine, each also compared with the log."""
    return _cross_validate(script, against=log)


def _labels(axis) -> list[str]:
    return [line.get_label() for line in axis.lines]


def test_the_figure_draws_every_engine_and_the_recorded_log(against_log, log):
    figure = against_log.plot()
    joint_axes, deviation_axis = figure.axes[:-1], figure.axes[-1]
    assert len(joint_axes) == len(JOINTS)
    for axis in joint_axes:
        labels = _labels(axis)
        assert set(against_log.engines) <= set(labels) and labels.count(RECORDED_LABEL) == 1
    deviation_labels = _labels(deviation_axis)
    for engine in against_log.engines:
        assert any(
            label.startswith(f"{engine} vs {RECORDED_LABEL} (linear interpolation error") for label in deviation_labels
        )
    assert against_log.recorded is log


def test_the_logs_markers_are_its_error_against_the_reference(against_log, log):
    """The markers are q_log - q_ref at the log's times (every few samples, at most MAX_LOG_MARKERS): the
    tracking error of the run plus the sensor noise, so within a few noise levels of the engines' error."""
    axis = against_log.plot(joints=["joint2"]).axes[0]
    marks = next(line for line in axis.lines if line.get_label() == RECORDED_LABEL)
    t, error = marks.get_xdata(), marks.get_ydata()
    assert marks.get_marker() == "." and marks.get_linestyle() == "None"
    assert 0.5 * MAX_LOG_MARKERS <= len(t) <= MAX_LOG_MARKERS
    run = against_log.trajectories["mujoco"]
    engine_error = np.interp(t, run.t, run.error[:, 1])
    noise = np.std(error - engine_error)
    assert 0.5e-4 < noise < 2e-4  # the log's position noise is 1e-4 rad (std)


def test_without_a_log_nothing_is_labelled_recorded(script):
    plain = _cross_validate(script, duration=0.05)
    figure = plain.plot()
    assert plain.recorded is None
    assert all(RECORDED_LABEL not in label for axis in figure.axes for label in _labels(axis))
