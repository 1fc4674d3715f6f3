"""`simxval report` is derived from the stored data and owns its folder (issue 19): it checks every stored
trajectory against the sha256 in its case.json and refuses, naming the case, before writing anything; it
recompares from the trajectories; it writes nothing through a symbolic link; it never hangs on a FIFO or prints a
traceback; it works under the folder's lock and removes what an earlier report wrote that this one does not.

Before: a deleted or edited trajectory left the report saying engine-independent with that engine dropped from
the figures; a symlinked tables/metrics.csv was overwritten; a FIFO named case.json hung the command; an
experiment.json holding [1, 2] or an unwritable report path ended in a traceback.

One real run (pendulum1, MuJoCo and PyBullet, 0.1 s, serial: two cases, about 3 s) is copied for each test. A
read-only folder cannot be made as root (root ignores permission bits), so the write error is tested with a folder
where report.md must go: the same one-line path for every OSError of a write.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from harness.cli import main
from harness.results.store import LOCK_FILE, RunFolder, pid_alive
from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

TINY = """
[experiment]
name = "tiny"
engines = ["mujoco", "pybullet"]
seeds = [0]
audit = false

[[scenario]]
name = "step"
plant = "pendulum1"
target = [0.3]
duration = 0.1

[[controller]]
label = "ct"
type = "computed_torque"
params = { kp = 25.0, kd = 10.0 }
"""
REPORTED = ["report.md", "report.html", "interactive.html", "verdicts.parquet", "comparisons.parquet"]


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("derived") / "run"
    summary = run_experiment(parse(TINY, source="tiny.toml"), out, executor="serial", progress=False)
    assert summary.statuses == {"ok": 2} and summary.independent == 1
    return out


@pytest.fixture
def out(stored, tmp_path) -> Path:
    copy = tmp_path / "out"
    shutil.copytree(stored, copy, symlinks=True)
    return copy


def _report(out: Path, capsys) -> tuple[int, str]:
    """(exit code, stderr) of `simxval report OUT` run in this process."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["report", str(out)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return info.value.code, err


def _snapshot(out: Path) -> dict[str, bytes]:
    paths = [out / name for name in REPORTED] + sorted((out / "tables").glob("*.csv")) + sorted(out.glob("*.png"))
    return {str(p.relative_to(out)): p.read_bytes() for p in paths}


def _one_case(out: Path) -> tuple[str, str]:
    cases = pd.read_parquet(out / "cases.parquet")
    row = cases[cases["engine"] == "pybullet"].iloc[0]
    return row["case_id"], f"step/ct/pybullet ({row['case_id']})"


def test_a_report_recompares_and_removes_what_an_earlier_report_wrote(out, capsys):
    verdicts = pd.read_parquet(out / "verdicts.parquet")
    verdicts["verdict"] = "engine-dependent"  # a verdict the stored trajectories do not support
    verdicts.to_parquet(out / "verdicts.parquet", index=False)
    (out / "tables" / "gone.csv").write_text("stale")
    (out / "deviation_gone.png").write_bytes(b"stale")
    code, err = _report(out, capsys)
    assert (code, err) == (0, "")
    assert set(pd.read_parquet(out / "verdicts.parquet")["verdict"]) == {"engine-independent"}
    assert not (out / "tables" / "gone.csv").exists() and not (out / "deviation_gone.png").exists()
    assert not (out / LOCK_FILE).exists()


def test_after_a_full_report_clear_derived_leaves_the_experiment_and_the_cases(out):
    assert (out / "report.md").is_file() and list(out.glob("*.png")) and list((out / "tables").glob("*.csv"))
    RunFolder(out).clear_derived()
    assert sorted(os.listdir(out)) == ["cases", "experiment.json"]


@pytest.mark.parametrize("damage", ["deleted", "sha256 edited"])
def test_a_missing_or_altered_trajectory_is_refused_naming_the_case_and_nothing_is_written(out, capsys, damage):
    case_id, label = _one_case(out)
    if damage == "deleted":
        (out / "cases" / case_id / "trajectory.parquet").unlink()
        problem = "its trajectory.parquet is missing"
    else:
        record = json.loads((out / "cases" / case_id / "case.json").read_text())
        record["files"]["trajectory.parquet"]["sha256"] = "0" * 64
        (out / "cases" / case_id / "case.json").write_text(json.dumps(record))
        problem = "its trajectory.parquet does not match the sha256 in its case.json"
    before = _snapshot(out)
    code, err = _report(out, capsys)
    assert code == 1
    assert err == (f"simxval: error: case {label}: {problem}; `simxval run tiny.toml --out {out} --resume` reruns it\n")
    assert _snapshot(out) == before
    assert not (out / LOCK_FILE).exists()


def test_a_symlinked_table_is_refused_and_the_file_it_points_to_is_unchanged(out, capsys, tmp_path):
    outside = tmp_path / "elsewhere.csv"
    outside.write_text("not simxval's")
    (out / "tables" / "metrics.csv").unlink()
    (out / "tables" / "metrics.csv").symlink_to(outside)
    pngs = {p.name: p.read_bytes() for p in out.glob("*.png")}
    code, err = _report(out, capsys)
    assert code != 0
    assert err == (
        f"simxval: error: {out / 'tables' / 'metrics.csv'} is a symbolic link; simxval writes only real files "
        "inside --out\n"
    )
    assert outside.read_text() == "not simxval's"
    assert {p.name: p.read_bytes() for p in out.glob("*.png")} == pngs  # refused before anything was written


def test_a_fifo_as_experiment_json_or_case_json_is_one_line_and_never_blocks(out):
    """Through the installed command, as a user meets it (a blocking open would hang here, not fail)."""
    case_id, label = _one_case(out)
    record = out / "cases" / case_id / "case.json"
    record.unlink()
    os.mkfifo(record)
    command = [str(Path(sys.executable).with_name("simxval")), "report", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"simxval: error: case {label}: its case.json is missing or damaged; ")
    assert done.stderr.count("\n") == 1
    (out / "experiment.json").unlink()
    os.mkfifo(out / "experiment.json")
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr == (
        f"simxval: error: {out / 'experiment.json'}: not a regular file; give a folder written by `simxval run`, "
        "or rerun it there\n"
    )


def test_an_experiment_record_that_is_not_an_object_is_one_line(out, capsys):
    (out / "experiment.json").write_text("[1, 2]")
    code, err = _report(out, capsys)
    assert code == 2
    assert err == (
        f"simxval: error: {out / 'experiment.json'}: not a JSON object (an experiment record); give a folder "
        "written by `simxval run`, or rerun it there\n"
    )


def test_a_report_that_cannot_be_written_is_one_line(out, capsys):
    (out / "report.md").unlink()
    (out / "report.md").mkdir()
    code, err = _report(out, capsys)
    assert code == 2
    assert err == f"simxval: error: cannot write {out / 'report.md'}: Is a directory\n"
    assert not list(out.glob(".*.tmp"))


def test_a_folder_in_use_is_refused_and_a_dead_reports_lock_and_temporaries_are_cleaned(out, capsys):
    with RunFolder(out).lock():
        code, err = _report(out, capsys)
    assert code == 2
    assert err.startswith(f"simxval: error: --out {out} is in use by simxval pid {os.getpid()} ")
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert not pid_alive(child.pid)
    (out / LOCK_FILE).write_text(json.dumps({"pid": child.pid, "host": os.uname().nodename, "command": "killed"}))
    leftover = out / "tables" / f".metrics.csv.{child.pid}.tmp"
    leftover.write_text("half")
    code, err = _report(out, capsys)
    assert (code, err) == (0, "")
    assert not leftover.exists() and not (out / LOCK_FILE).exists()
