"""write_report and `simxval report` on folders they cannot report: no cases at all, or a finished run one of whose
trajectory.parquet files was deleted. Each is a one-line error naming the folder or the case and how to mend it;
the CLI exits 2 (no results here: a user mistake) or 1 (a damaged run), and the other cases' files stay.

The run is 0.2 s of pendulum1 on MuJoCo, serial, without a report."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.report.render import write_report
from harness.results.store import StoreError
from harness.run.experiment import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

TEXT = """
[experiment]
name = "hostile_report"
engines = ["mujoco"]
seeds = [0]
audit = false

[[scenario]]
name = "step"
plant = "pendulum1"
target = [0.3]
duration = 0.2

[[controller]]
label = "pd"
type = "computed_torque"
params = { kp = 25.0, kd = 10.0 }
"""


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished")
    run_experiment(
        parse(TEXT, source="experiment 'hostile_report'"), out, executor="serial", report=False, progress=False
    )
    return out


def test_write_report_on_a_folder_without_cases(tmp_path):
    with pytest.raises(StoreError) as info:
        write_report(tmp_path, workers=0)
    assert str(info.value) == f"{tmp_path}: no cases.parquet here; give a folder written by `simxval run`"


def test_simxval_report_on_a_folder_without_cases_exits_2(tmp_path, cli):
    assert cli(["report", tmp_path]) == (
        2,
        "",
        f"simxval: error: {tmp_path}: no cases.parquet here; give a folder written by `simxval run`\n",
    )


def test_a_deleted_trajectory_names_the_file_and_the_rerun(finished, tmp_path, cli):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(finished, out)
    (trajectory,) = out.glob("cases/*/trajectory.parquet")
    case_id = trajectory.parent.name
    trajectory.unlink()
    rerun = f"`simxval run hostile_report --out {out} --resume` reruns it"
    with pytest.raises(StoreError) as info:
        write_report(out, workers=0)
    # it was "case ID: no trajectory stored", without the file or the way back
    assert str(info.value) == f"case {case_id}: no trajectory stored (trajectory.parquet missing); {rerun}"
    assert cli(["report", out]) == (
        1,
        "",
        f"simxval: error: case step/pd/mujoco ({case_id}): its trajectory.parquet is missing; {rerun}\n",
    )
    assert (trajectory.parent / "case.json").is_file()
