"""Notebook-friendly objects (issue 23): short reprs, HTML summary tables, Trajectory.plot, and
cross_validate(..., against=log) on the shipped 500 Hz log (examples/data/recorded_pendulum3.csv)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import harness
from harness.run.experiment import RunSummary
from harness.sim.trajectory import REPR_LIMIT
from harness.verdict.deviation import CrossValidationError

JOINTS = ("joint1", "joint2", "joint3")
#: As in tests/sim/test_recorded.py: the log's noise is 1e-4 rad (std).
LOG_TOLERANCE = 1e-3
ENGINES = ("reference", "mujoco")


@pytest.fixture(scope="module")
def result(script, log):
    """The log's case (1 kHz) on two engines, each also compared with the 500 Hz log."""
    import controllers

    return harness.cross_validate(
        script.PLANT,
        controllers.ComputedTorque(kp=100.0, kd=20.0),
        q_ref=script.reference,
        duration=script.DURATION,
        control_dt=script.CONTROL_DT,
        engines=ENGINES,
        against=log,
    )


def test_against_the_log_each_engine_is_within_the_tolerance(result, log):
    assert set(result.against) == set(ENGINES)
    for engine, deviation in result.against.items():
        assert deviation.labels == (engine, "log") and deviation.interpolation == "linear"
        assert deviation.rows_compared == len(log.t) and deviation.skipped_rows == 0
        assert deviation.max_abs < LOG_TOLERANCE, deviation.describe()
        assert 0 < deviation.interpolation_error < LOG_TOLERANCE / 100, deviation.describe()
    assert result.engine_independent is True
    text = result.summary()
    assert "against the log" in text and "interpolation error" in text
    for engine in ENGINES:
        assert f"{engine} vs log" in text


def test_without_a_log_nothing_is_compared_with_one(script):
    import controllers

    plain = harness.cross_validate(
        script.PLANT,
        controllers.ComputedTorque(kp=100.0, kd=20.0),
        q_ref=[0.2, 0.0, 0.0],
        duration=0.05,
        engines=ENGINES,
    )
    assert plain.against == {} and "against the log" not in plain.summary()


def test_a_log_of_other_joints_is_refused_before_running(log):
    import controllers

    with pytest.raises(CrossValidationError, match=r"the log's 3 joints \['a', 'b', 'c'\] are not the 3 joints of"):
        harness.cross_validate(
            "pendulum3",
            controllers.ComputedTorque(kp=1.0, kd=1.0),
            q_ref=[0.0] * 3,
            duration=0.01,
            engines=ENGINES,
            against=dataclasses.replace(log, joints=("a", "b", "c")),
        )
    with pytest.raises(CrossValidationError, match="give a harness.Trajectory"):
        harness.cross_validate(
            "pendulum3",
            controllers.ComputedTorque(kp=1.0, kd=1.0),
            q_ref=[0.0] * 3,
            duration=0.01,
            engines=ENGINES,
            against=np.zeros(3),
        )


def test_reprs_are_short_and_html_names_the_engines(result, log):
    run = result.trajectories["mujoco"]
    for thing in (result, run, log):
        assert len(repr(thing)) < REPR_LIMIT, repr(thing)
    assert repr(result).startswith("CrossValidation(plant='pendulum3'")
    assert "engine='mujoco', status='ok'" in repr(run) and "samples=2001" in repr(run)
    page = result._repr_html_()
    assert page.startswith("<div>") and "<table>" in page
    for engine in ENGINES:
        assert f"<td>{engine}</td>" in page
    assert "engine-independent" in page and "max |q - q_log| (rad)" in page
    assert "<td>mujoco</td>" in run._repr_html_() and "<td>log</td>" in log._repr_html_()


def test_html_is_escaped(log):
    odd = dataclasses.replace(log, engine="<b>&", message="a < b")
    page = odd._repr_html_()
    assert "<td>&lt;b&gt;&amp;</td>" in page and "a &lt; b" in page


def test_run_summary_repr_and_html(tmp_path):
    summary = RunSummary(
        out_dir=tmp_path / "out",
        cases=200,
        ran=190,
        skipped=10,
        statuses={"ok": 180, "diverged": 10},
        groups=50,
        independent=48,
        report=None,
        wall_time_s=107.0,
        failures=["x" * 500] * 30,
        warnings=["w" * 400] * 5,
        dependent=1,
        unknown=1,
        unexpected=["g <1>"],
    )
    assert len(repr(summary)) < REPR_LIMIT and "cases=200" in repr(summary)
    page = summary._repr_html_()
    assert "ok=180, diverged=10" in page and "g &lt;1&gt;" in page and len(page) < 3000


def test_trajectory_plot_has_one_axis_per_joint(result, log):
    from matplotlib.figure import Figure

    run = result.trajectories["reference"]
    figure = run.plot()
    assert isinstance(figure, Figure) and len(figure.axes) == len(JOINTS)
    assert [axis.get_ylabel() for axis in figure.axes] == ["q (rad)"] * 3
    assert figure.axes[-1].get_xlabel() == "time (s)"
    assert len(figure.axes[0].lines) == 2  # q and q_ref
    assert len(log.plot(joints=["joint2"]).axes[0].lines) == 1  # a log has no q_ref
    mine = Figure()
    axis = mine.add_subplot()
    assert run.plot(joints=["joint1", "joint3"], ax=axis) is mine and len(axis.lines) == 4
    with pytest.raises(ValueError, match="unknown"):
        run.plot(joints=["nope"])
