"""Bad recorded logs and bad uses of them are one-line errors naming the file (or the log) and what would be valid:
Trajectory.from_csv on a missing file, a folder, an empty file, a CSV without the time column or with a word in a
number column; cross_validate(..., against=log) with the log of another plant; CrossValidation.plot() of a case
no engine could run (the figure says why instead of staying blank)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import harness
from harness.sim.recorded import RecordedLogError
from harness.verdict.deviation import CrossValidationError

JOINTS = ("joint1", "joint2", "joint3")


def _log_csv(folder: Path) -> Path:
    path = folder / "log.csv"
    t = np.arange(5) * 2e-3
    pd.DataFrame({"t": t, **{joint: 0.1 * t for joint in JOINTS}}).to_csv(path, index=False)
    return path


def _read_error(path) -> str:
    with pytest.raises(RecordedLogError) as info:
        harness.Trajectory.from_csv(path, joints=JOINTS)
    message = str(info.value)
    assert "\n" not in message, message
    return message


def test_the_good_log_reads(tmp_path):
    assert harness.Trajectory.from_csv(_log_csv(tmp_path), joints=JOINTS).q.shape == (5, 3)


def test_a_missing_file(tmp_path):
    assert _read_error(tmp_path / "nope.csv") == f"{tmp_path / 'nope.csv'}: log file not found"


def test_a_folder(tmp_path):
    assert _read_error(tmp_path) == f"{tmp_path}: a folder, not a log file; give a .csv file"


def test_an_empty_file(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    assert _read_error(tmp_path / "empty.csv") == (
        f"{tmp_path / 'empty.csv'}: empty file; a log has a header row, then one row per sample"
    )


def test_no_time_column(tmp_path):
    path = _log_csv(tmp_path)
    pd.read_csv(path).drop(columns=["t"]).to_csv(path, index=False)
    assert _read_error(path) == f"{path}: no column 't' (time, s); columns: joint1, joint2, joint3"


def test_a_word_in_a_number_column_is_named_by_column_and_row(tmp_path):
    path = _log_csv(tmp_path)
    frame = pd.read_csv(path).astype({"joint2": object})
    frame.loc[3, "joint2"] = "n/a?"
    frame.to_csv(path, index=False)
    # it was numpy's "could not convert string to float: 'n/a?'", without the file, column or row
    assert (
        _read_error(path) == f"{path}: column 'joint2' (joint 'joint2' q, rad) holds 'n/a?' in data row 4; give numbers"
    )


@pytest.mark.parametrize("joints", [("a", "b", "c"), ("joint1", "joint2")])
def test_a_log_of_another_plant_is_refused_before_any_engine_runs(tmp_path, joints):
    import controllers

    frame = pd.read_csv(_log_csv(tmp_path)).rename(columns={"joint1": "a", "joint2": "b", "joint3": "c"})
    log = harness.Trajectory.from_frame(frame.assign(joint1=frame["a"], joint2=frame["b"]), joints)
    with pytest.raises(CrossValidationError) as info:
        harness.cross_validate(
            "pendulum3", controllers.ComputedTorque(kp=1.0, kd=1.0), q_ref=[0.0] * 3, duration=0.01, against=log
        )
    assert str(info.value) == (
        f"against: the log's {len(joints)} joints {list(joints)} are not the 3 joints of plant 'pendulum3', "
        f"{list(JOINTS)}; read the log with joints={list(JOINTS)!r} (its columns in that order) or pass the plant it "
        "was recorded on"
    )


@pytest.mark.engines
def test_the_figure_of_a_case_no_engine_ran_says_why():
    import controllers

    # neither PyBullet nor DART offers rk4: both "unsupported", no trajectory at all
    result = harness.cross_validate(
        "pendulum3",
        controllers.ComputedTorque(kp=1.0, kd=1.0),
        q_ref=[0.0] * 3,
        duration=0.01,
        engines=["pybullet", "dart"],
        integrator="rk4",
    )
    assert result.trajectories == {} and set(result.statuses.values()) == {"unsupported"}
    texts = [text.get_text() for axis in result.plot().axes for text in axis.texts]
    assert len(texts) == 1 and texts[0].splitlines()[0] == "no engine ran the case (2 asked for):"
    assert [line.split(" (")[0] for line in texts[0].splitlines()[1:]] == ["pybullet: unsupported", "dart: unsupported"]
    assert all(result.messages[engine] in texts[0] for engine in result.engines)


def test_a_word_in_a_long_logs_time_column_is_named_by_its_data_row(tmp_path):
    trajectory = harness.Trajectory.from_csv(_log_csv(tmp_path), joints=JOINTS)
    path = tmp_path / "long.csv"
    frame = trajectory.to_frame().astype({"t": object})
    row = int(np.flatnonzero(frame["joint"] == "joint3")[2])  # a row of the last joint, read after the first's
    frame.loc[row, "t"] = "later"
    frame.to_csv(path, index=False)
    with pytest.raises(RecordedLogError) as info:
        harness.Trajectory.from_csv(path)
    assert str(info.value) == f"{path}: column 't' (time, s) holds 'later' in data row {row + 1}; give numbers"
