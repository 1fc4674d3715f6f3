"""The runner end to end: `simxval run quick`, report regeneration from stored results, --resume, and
runs killed with SIGKILL or interrupted with SIGINT (Ctrl-C) and then resumed.

The interrupted runs are real subprocesses of the console script on a 21-case sweep (pendulum2, 3 s at
dt = 0.1 ms: about 0.3 s per case), killed once at least 5 cases are stored.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import harness.loop
import harness.runner
from harness.experiments import load
from harness.runner import run_experiment

pytestmark = pytest.mark.engines

#: Figures and files `simxval run quick` writes (one scenario named "step").
QUICK_FILES = ("report.md", "report.html", "cases.parquet", "verdicts.parquet", "comparisons.parquet", "experiment.json")

SWEEP = """
[experiment]
name = "sweep"
engines = {engines}

[[scenario]]
name = "s"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 3.0
dt = 1e-4
control_dt = 1e-3

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7] }}
"""
SWEEP_CASES = 7 * 3
KILL_AFTER = 5  # stored cases before the signal


def _main(argv) -> int:
    from harness.cli import main

    try:
        main([str(a) for a in argv])
    except SystemExit as exc:
        return 0 if exc.code is None else exc.code
    return 0


def _digests(folder: Path, pattern: str) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob(pattern))}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("quick") / "q"
    code = _main(["run", "quick", "--out", out, "--no-progress"])
    assert code == 0
    return out


def test_quick_run_writes_the_report(quick_run):
    for name in QUICK_FILES:
        assert (quick_run / name).is_file(), name
    figures = sorted(p.name for p in quick_run.glob("*.png"))
    assert figures == ["deviation_step.png", "step_response_step.png"]
    cases = pd.read_parquet(quick_run / "cases.parquet")
    experiment = load("quick")
    assert sorted(cases["case_id"]) == sorted(c.case_id for c in experiment.cases())
    assert set(cases["status"]) == {"ok"}
    for case_id in cases["case_id"]:
        assert json.loads((quick_run / "cases" / case_id / "case.json").read_text())["status"] == "ok"
        assert (quick_run / "cases" / case_id / "trajectory.parquet").is_file()
    verdicts = pd.read_parquet(quick_run / "verdicts.parquet")
    assert len(verdicts) == 2 and verdicts["engine_independent"].all(), verdicts["reasons"].tolist()
    report = (quick_run / "report.md").read_text()
    assert "2 of 2 case groups engine-independent" in report and "![Step responses: step](step_response_step.png)" in report


@pytest.fixture
def no_simulation(monkeypatch):
    """Any attempt to run a case fails the test."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the report must not rerun anything")

    monkeypatch.setattr(harness.loop, "simulate", forbidden)
    monkeypatch.setattr(harness.runner, "run_case", forbidden)
    monkeypatch.setattr(harness.runner, "run_experiment", forbidden)


def test_report_regenerates_from_stored_results(quick_run, tmp_path, cli, no_simulation):
    folder = tmp_path / "copy"
    shutil.copytree(quick_run, folder)
    before_md = (folder / "report.md").read_text()
    before_png = _digests(folder, "*.png")
    before_tables = _digests(folder, "tables/*.csv")
    for path in [folder / "report.md", folder / "report.html", *folder.glob("*.png"), *folder.glob("tables/*.csv")]:
        path.unlink()
    code, out, err = cli(["report", folder])
    assert code == 0, err
    assert (folder / "report.md").read_text() == before_md
    assert _digests(folder, "*.png") == before_png  # Agg PNGs carry no time stamp
    assert _digests(folder, "tables/*.csv") == before_tables
    assert (folder / "report.html").is_file()


def test_report_html_is_reproducible(quick_run, tmp_path, cli, no_simulation):
    folder = tmp_path / "copy"
    shutil.copytree(quick_run, folder)
    before = (folder / "report.html").read_text()
    assert cli(["report", folder])[0] == 0
    assert (folder / "report.html").read_text() == before


def test_resume_of_a_finished_run_runs_nothing(quick_run, tmp_path, cli):
    folder = tmp_path / "copy"
    shutil.copytree(quick_run, folder)
    before = pd.read_parquet(folder / "cases.parquet")
    stamps = {p: p.stat().st_mtime_ns for p in folder.glob("cases/*/*")}
    code, out, err = cli(["run", "quick", "--out", folder, "--resume", "--no-progress"])
    assert code == 0, err
    assert "6 cases (0 run, 6 already done)" in out
    pd.testing.assert_frame_equal(pd.read_parquet(folder / "cases.parquet"), before)
    assert {p: p.stat().st_mtime_ns for p in folder.glob("cases/*/*")} == stamps  # nothing rewritten


# ---- interrupted runs


def _console_script() -> list[str]:
    script = Path(sys.executable).with_name("simxval")
    return [str(script)] if script.exists() else [sys.executable, "-m", "harness.cli"]


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory, engines_toml) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "sweep.toml"
    path.write_text(SWEEP.format(engines=engines_toml))
    assert len(load(path).cases()) == SWEEP_CASES
    return path


@pytest.fixture(scope="module")
def reference_cases(sweep_file, tmp_path_factory) -> pd.DataFrame:
    """cases.parquet of an uninterrupted run of the sweep."""
    out = tmp_path_factory.mktemp("reference")
    summary = run_experiment(load(sweep_file), out, executor="process", workers=2, progress=False, report=False)
    assert summary.statuses == {"ok": SWEEP_CASES}
    return pd.read_parquet(out / "cases.parquet")


def _interrupt(sweep_file: Path, out: Path, sig: int) -> subprocess.CompletedProcess:
    """Run the sweep in its own session, send ``sig`` to the whole process group (as Ctrl-C does) once
    KILL_AFTER cases are stored; returns the finished process (stdout, stderr as text)."""
    argv = [*_console_script(), "run", str(sweep_file), "--out", str(out), "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while len(list(out.glob("cases/*/case.json"))) < KILL_AFTER:
            assert proc.poll() is None, f"the run ended before it was interrupted: {proc.communicate()}"
            assert time.monotonic() < deadline, "the sweep stored no cases in 90 s"
            time.sleep(0.02)
        stored = len(list(out.glob("cases/*/case.json")))
        assert stored < SWEEP_CASES, "the sweep finished before it could be interrupted; make the cases longer"
        os.killpg(proc.pid, sig)
        stdout, stderr = proc.communicate(timeout=90)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # the workers go with the parent
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            pytest.fail("worker processes outlived the interrupted run")
        return subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr)
    finally:
        try:  # never leave a process behind, whatever failed above
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if proc.poll() is None:
            proc.wait(timeout=30)


def _check_stored_cases(out: Path) -> set[str]:
    """Every case.json is whole JSON with a status; returns their case ids (temporary files never count)."""
    ids = set()
    for path in out.glob("cases/*/case.json"):
        record = json.loads(path.read_text())
        assert record["case_id"] == path.parent.name and record["status"] == "ok", record.get("message")
        assert (path.parent / "trajectory.parquet").is_file()  # written before case.json
        ids.add(record["case_id"])
    return ids


@pytest.fixture(scope="module")
def killed_run(sweep_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("killed") / "out"
    done = _interrupt(sweep_file, out, signal.SIGKILL)
    return out, done


def test_killed_run_leaves_only_whole_files(killed_run):
    out, done = killed_run
    assert done.returncode == -signal.SIGKILL
    stored = _check_stored_cases(out)
    assert KILL_AFTER <= len(stored) < SWEEP_CASES
    leftovers = [p for p in out.rglob("*") if p.is_file() and p.name.endswith(".tmp")]
    assert all(p.name.startswith(".") for p in leftovers), leftovers  # hidden temporaries, never case.json


def test_killed_run_resumes_to_the_uninterrupted_result(killed_run, sweep_file, reference_cases):
    out, _ = killed_run
    stored = _check_stored_cases(out)
    argv = [*_console_script(), "run", str(sweep_file), "--out", str(out), "--workers", "2", "--no-progress", "--resume"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert f"{SWEEP_CASES} cases ({SWEEP_CASES - len(stored)} run, {len(stored)} already done)" in done.stdout
    assert _check_stored_cases(out) == set(reference_cases["case_id"])
    pd.testing.assert_frame_equal(pd.read_parquet(out / "cases.parquet"), reference_cases)


@pytest.fixture(scope="module")
def interrupted_run(sweep_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("interrupted") / "out"
    done = _interrupt(sweep_file, out, signal.SIGINT)
    return out, done


def test_interrupted_run_keeps_finished_cases(interrupted_run, sweep_file, reference_cases):
    out, _ = interrupted_run
    stored = _check_stored_cases(out)
    assert KILL_AFTER <= len(stored) < SWEEP_CASES
    # The cases table written on the way out holds cases as the full run has them. It may miss a few
    # stored ones: the pool's shutdown lets cases already handed to workers finish after Ctrl-C.
    kept = pd.read_parquet(out / "cases.parquet")
    assert set(kept["case_id"]) <= stored and len(kept) >= KILL_AFTER
    expected = reference_cases[reference_cases["case_id"].isin(set(kept["case_id"]))].reset_index(drop=True)
    pd.testing.assert_frame_equal(kept, expected)
    summary = run_experiment(load(sweep_file), out, executor="process", workers=2, resume=True, progress=False, report=False)
    assert summary.skipped == len(stored) and summary.ran == SWEEP_CASES - len(stored)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "cases.parquet"), reference_cases)


def test_interrupted_run_exits_130_with_a_message(interrupted_run):
    _, done = interrupted_run
    assert done.returncode == 130, (done.returncode, done.stdout, done.stderr)
    assert "simxval: interrupted; finished cases are kept (use --resume)" in done.stderr
    assert "Traceback" not in done.stderr
