"""RunFolder's ownership of --out: the lock (one holder at a time, a dead holder's lock taken over), the removal
of killed writers' temporaries and of derived files, writes that refuse symbolic links, reads that never open a
FIFO.

Before issue 19 there was no lock (two runs into one --out mixed their results), `--force` left stale tables,
a symlinked file or case folder was written through, and a FIFO named case.json hung the reader.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from harness.results.store import (
    CASES_FOLDER,
    DERIVED,
    LOCK_FILE,
    RunFolder,
    StoreError,
    pid_alive,
    read_json,
)


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert not pid_alive(child.pid)
    return child.pid


# ---- the lock


def test_a_second_holder_is_refused_with_the_pid_and_the_first_release_frees_it(tmp_path):
    folder = RunFolder(tmp_path)
    with folder.lock() as path:
        assert path == tmp_path / LOCK_FILE
        held = json.loads(path.read_text())
        assert held["pid"] == os.getpid() and held["command"]
        with pytest.raises(StoreError) as info:
            with RunFolder(tmp_path).lock():
                pytest.fail("a second holder got the lock")
        assert str(info.value).startswith(f"--out {tmp_path} is in use by simxval pid {os.getpid()} ")
        assert str(info.value).endswith("; wait for it or choose another --out")
        assert "\n" not in str(info.value)
        assert path.is_file()  # the refused holder did not remove the first one's lock
    assert not path.exists()
    with folder.lock():
        assert path.is_file()
    assert os.listdir(tmp_path) == []  # no temporary of the lock is left either


@pytest.mark.parametrize("raised", [RuntimeError, KeyboardInterrupt])
def test_the_lock_is_released_on_an_error_and_on_ctrl_c(tmp_path, raised):
    folder = RunFolder(tmp_path)
    with pytest.raises(raised):
        with folder.lock():
            raise raised("stop")
    assert not (tmp_path / LOCK_FILE).exists()
    with folder.lock():
        pass


def test_the_lock_of_a_dead_pid_is_taken_over(tmp_path):
    dead = _dead_pid()
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": dead, "host": os.uname().nodename, "command": "killed"}))
    with RunFolder(tmp_path).lock() as path:
        assert json.loads(path.read_text())["pid"] == os.getpid()
    assert os.listdir(tmp_path) == []


def test_a_lock_of_another_host_or_not_written_by_simxval_is_refused_with_the_way_out(tmp_path):
    lock = tmp_path / LOCK_FILE
    lock.write_text(json.dumps({"pid": _dead_pid(), "host": "elsewhere.invalid", "command": "simxval run x"}))
    with pytest.raises(StoreError, match=r"in use by simxval pid \d+ on elsewhere.invalid \(simxval run x\)"):
        with RunFolder(tmp_path).lock():
            pass
    lock.write_text("not json")
    with pytest.raises(StoreError, match=r"is not a lock simxval wrote; if no simxval is using the folder, remove it$"):
        with RunFolder(tmp_path).lock():
            pass
    assert lock.read_text() == "not json"


def test_a_lock_in_a_folder_that_is_not_there_is_one_line(tmp_path):
    with pytest.raises(StoreError, match=r"^--out .*missing: cannot write there \(No such file or directory\)"):
        with RunFolder(tmp_path / "missing").lock():
            pass


# ---- temporaries


def test_remove_temporaries_removes_those_of_dead_writers_only(tmp_path):
    dead = _dead_pid()
    case = tmp_path / CASES_FOLDER / "abc"
    case.mkdir(parents=True)
    stale = [case / f".trajectory.parquet.{dead}.tmp", tmp_path / f".cases.parquet.{dead}.tmp"]
    alive = case / f".case.json.{os.getpid()}.tmp"
    other = case / "trajectory.parquet"
    for path in [*stale, alive, other]:
        path.write_text("x")
    outside = tmp_path.parent / f"{tmp_path.name}-outside"
    outside.mkdir()
    (outside / f".x.{dead}.tmp").write_text("x")
    (tmp_path / "linked").symlink_to(outside)  # not followed
    assert sorted(RunFolder(tmp_path).remove_temporaries()) == sorted(stale)
    assert not any(p.exists() for p in stale)
    assert alive.exists() and other.exists() and (outside / f".x.{dead}.tmp").exists()


# ---- derived files


def _fill(root: Path) -> None:
    """A folder holding one file of every derived kind, a case, a convergence study and experiment.json."""
    (root / "cases" / "abc").mkdir(parents=True)
    (root / "cases" / "abc" / "case.json").write_text("{}")
    (root / "converge").mkdir()
    (root / "converge" / "converge.json").write_text("{}")
    (root / "tables").mkdir()
    (root / "experiment.json").write_text("{}")
    for pattern in DERIVED:
        (root / pattern.replace("*", "some_scenario")).write_text("x")


def test_clear_derived_keeps_the_cases_and_clear_results_keeps_only_the_experiment(tmp_path):
    _fill(tmp_path)
    assert (tmp_path / "tables" / "some_scenario.csv").exists() and (tmp_path / "deviation_some_scenario.png").exists()
    folder = RunFolder(tmp_path)
    folder.clear_derived()
    assert sorted(os.listdir(tmp_path)) == ["cases", "converge", "experiment.json"]
    _fill(tmp_path / "again")
    RunFolder(tmp_path / "again").clear_results()
    assert os.listdir(tmp_path / "again") == ["experiment.json"]


def test_clearing_removes_symbolic_links_and_never_what_they_point_to(tmp_path):
    outside = tmp_path / "outside"
    (outside / "cases").mkdir(parents=True)
    (outside / "cases" / "keep.json").write_text("keep")
    (outside / "metrics.csv").write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / "tables").symlink_to(outside)
    (out / "report.md").symlink_to(outside / "metrics.csv")
    (out / "cases").symlink_to(outside / "cases")
    RunFolder(out).clear_results()
    assert os.listdir(out) == []
    assert (outside / "metrics.csv").read_text() == "keep" and (outside / "cases" / "keep.json").read_text() == "keep"


# ---- no write through a symbolic link


def test_a_symlinked_case_folder_is_refused_on_save_and_nothing_is_written_there(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "trajectory.parquet").write_text("theirs")
    out = tmp_path / "out"
    (out / "cases").mkdir(parents=True)
    (out / "cases" / "abc").symlink_to(outside)
    record = {"case_id": "abc", "status": "ok"}
    for frame in (pd.DataFrame({"t": [0.0], "q": [0.1]}), None):
        with pytest.raises(StoreError) as info:
            RunFolder(out).save_case(record, frame)
        assert str(info.value) == (
            f"{out / 'cases' / 'abc'} is a symbolic link; simxval writes only real files inside --out"
        )
    assert os.listdir(outside) == ["trajectory.parquet"] and (outside / "trajectory.parquet").read_text() == "theirs"


def test_a_symlinked_file_or_folder_on_the_way_is_refused_for_every_write(tmp_path):
    outside = tmp_path / "outside.json"
    outside.write_text("theirs")
    out = tmp_path / "out"
    out.mkdir()
    (out / "experiment.json").symlink_to(outside)
    folder = RunFolder(out)
    with pytest.raises(StoreError, match=r"experiment.json is a symbolic link; simxval writes only real files"):
        folder.write_experiment({"name": "x"})
    (out / "tables").symlink_to(tmp_path)
    with pytest.raises(StoreError, match=r"out/tables is a symbolic link"):
        folder.write_table("tables/cases.parquet", pd.DataFrame({"a": [1]}))
    with pytest.raises(StoreError, match=r"out/tables is a symbolic link"):
        folder.refuse_links(["tables/*.csv"])
    assert outside.read_text() == "theirs" and sorted(os.listdir(tmp_path)) == ["out", "outside.json"]


# ---- reads open regular files only


def test_a_fifo_in_place_of_a_record_reads_as_missing_without_blocking(tmp_path):
    (tmp_path / "cases" / "abc").mkdir(parents=True)
    os.mkfifo(tmp_path / "cases" / "abc" / "case.json")
    os.mkfifo(tmp_path / "experiment.json")
    os.mkfifo(tmp_path / "cases.parquet")
    folder = RunFolder(tmp_path)
    assert read_json(tmp_path / "experiment.json") is None
    assert folder.load_record("abc") is None
    assert folder.experiment_info() is None
    with pytest.raises(StoreError, match=r"experiment.json: not a regular file"):
        folder.read_experiment()
    with pytest.raises(StoreError, match=r"no cases.parquet here"):
        folder.read_table("cases.parquet")


def test_an_experiment_record_that_is_not_an_object_is_one_line(tmp_path):
    (tmp_path / "experiment.json").write_text("[1, 2]")
    folder = RunFolder(tmp_path)
    assert folder.experiment_info() is None
    with pytest.raises(StoreError, match=r"experiment.json: not a JSON object \(an experiment record\)"):
        folder.read_experiment()
