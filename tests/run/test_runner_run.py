"""The runner end to end: `simxval run quick`, report regeneration from stored results and --resume.

Runs stopped from outside (Ctrl-C, SIGTERM, SIGKILL) and then resumed are in test_runner_signals.py.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

import harness.run.experiment
import harness.run.tasks
import harness.sim.loop
from harness.spec.experiment import load

pytestmark = pytest.mark.engines

#: Figures and files `simxval run quick` writes (one scenario named "step").
QUICK_FILES = (
    "report.md",
    "report.html",
    "cases.parquet",
    "verdicts.parquet",
    "comparisons.parquet",
    "experiment.json",
)


def _main(argv) -> int:
    from harness.cli import main

    try:
        main([str(a) for a in argv])
    except SystemExit as exc:
        return 0 if exc.code is None else exc.code
    return 0


def _digests(folder: Path, pattern: str) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.glob(pattern))
    }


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
    assert (
        "2 of 2 case groups engine-independent" in report
        and "![Step responses: step](step_response_step.png)" in report
    )


@pytest.fixture
def no_simulation(monkeypatch):
    """Any attempt to run a case fails the test."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the report must not rerun anything")

    monkeypatch.setattr(harness.sim.loop, "simulate", forbidden)
    monkeypatch.setattr(harness.run.tasks, "run_case", forbidden)
    monkeypatch.setattr(harness.run.experiment, "run_experiment", forbidden)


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
    cases = len(load("quick").cases())
    assert f"{cases} cases (0 run, {cases} already done)" in out
    pd.testing.assert_frame_equal(pd.read_parquet(folder / "cases.parquet"), before)
    assert {p: p.stat().st_mtime_ns for p in folder.glob("cases/*/*")} == stamps  # nothing rewritten
