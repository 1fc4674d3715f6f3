"""Figures drawn while the cases run (issue 22, harness.report.early): the report reuses them, byte for byte what it
would draw itself; a worker that cannot serve loses nothing; the default rule starts it only where a core is idle
and the run is long enough; an interrupted run leaves no worker behind.

Real runs on MuJoCo and PyBullet: pendulum2 (computed torque, model-free) and the constrained fourbar (its
constraint-violation column exists for that scenario only), 0.1 s each, 8 cases.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

import harness.report.early as early_module
from harness.report import jobs as report_jobs
from harness.report import render as report
from harness.results.store import RunFolder
from harness.run import experiment as run_module
from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

TWO_SCENARIOS = """
[experiment]
name = "early_figures"
engines = ["mujoco", "pybullet"]
seeds = [0]
audit = false

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, -0.1]
duration = 0.1

[[scenario]]
name = "closed_chain"
plant = "fourbar"
target = [0.8, -1.3, 1.6]
duration = 0.1

[[controller]]
label = "computed_torque"
type = "computed_torque"
scenarios = ["step"]
params = { kp = 25.0, kd = 10.0 }

[[controller]]
label = "model_free"
type = "model_free"
scenarios = ["step"]
params = { kp = 25.0, kd = 10.0, gamma_fraction = 0.5 }

[[controller]]
label = "constrained_model_free"
type = "constrained_model_free"
scenarios = ["closed_chain"]
params = { kp = 25.0, kd = 10.0, gamma_fraction = 0.5 }
grid = { rho = [0.0, 50.0] }
"""
DRAWN = [
    "step_response_step.png",
    "deviation_step.png",
    "step_response_closed_chain.png",
    "deviation_closed_chain.png",
    "constraints_closed_chain.png",
    "interactive.html",
]


def _digests(folder: Path) -> dict[str, str]:
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in DRAWN}


def _redrawn(folder: Path, into: Path) -> dict[str, str]:
    """The digests of ``folder``'s figures and interactive view as a report drawn from scratch writes them."""
    shutil.copytree(folder, into)
    for name in DRAWN:
        (into / name).unlink()
    report.write_report(into, workers=0)
    return _digests(into)


class _Counting:
    """Counts what this process draws (the early worker is another process)."""

    def __init__(self, monkeypatch) -> None:
        self.figures: list[tuple[str, str]] = []
        self.views = 0
        draw, write_interactive = report_jobs.draw, report.write_interactive

        def counted_draw(job, out, runs):
            self.figures.append((job.kind, job.scenario.name))
            return draw(job, out, runs)

        def counted_view(*args, **kwargs):
            self.views += 1
            return write_interactive(*args, **kwargs)

        monkeypatch.setattr(report_jobs, "draw", counted_draw)
        monkeypatch.setattr(report, "write_interactive", counted_view)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory) -> Path:
    """The experiment run without early figures (every case stored by this process)."""
    out = tmp_path_factory.mktemp("early") / "reference"
    run_experiment(parse(TWO_SCENARIOS, source="test"), out, executor="serial", progress=False, early_figures=False)
    return out


@pytest.fixture(scope="module")
def reference(reference_run) -> dict[str, str]:
    """The figures' digests of the experiment run without early figures."""
    return _digests(reference_run)


def _stored(folder: Path) -> dict[str, object]:
    """What a run stored: cases.parquet's bytes, each trajectory's bytes, and each case.json without its wall times."""
    out: dict[str, object] = {"cases.parquet": (folder / "cases.parquet").read_bytes()}
    for case in sorted((folder / "cases").iterdir()):
        out[f"{case.name}/trajectory"] = (case / "trajectory.parquet").read_bytes()
        record = json.loads((case / "case.json").read_text())
        timeless = {k: v for k, v in record.items() if k not in ("wall_time_s", "batch_wall_time_s")}
        out[f"{case.name}/case.json"] = json.dumps(timeless, sort_keys=True)  # text: a NaN metric equals itself
    return out


class _SavedHere:
    """Counts the cases this process writes (RunFolder.save_case with a trajectory); the early worker's are its own."""

    def __init__(self, monkeypatch) -> None:
        self.cases: list[str] = []
        save_case = RunFolder.save_case

        def counted(folder, record, frame=None):
            if frame is not None:
                self.cases.append(record["case_id"])
            return save_case(folder, record, frame)

        monkeypatch.setattr(RunFolder, "save_case", counted)


def test_the_report_reuses_what_the_worker_drew_byte_for_byte(tmp_path, monkeypatch, reference):
    counting = _Counting(monkeypatch)
    out = tmp_path / "run"
    summary = run_experiment(
        parse(TWO_SCENARIOS, source="test"), out, executor="serial", progress=False, early_figures=True
    )
    assert summary.statuses == {"ok": 8}
    assert counting.figures == [] and counting.views == 0  # every figure and the view came from the worker
    assert _digests(out) == reference
    assert _redrawn(out, tmp_path / "again") == reference


def test_a_worker_that_cannot_serve_leaves_every_figure_to_the_report(tmp_path, monkeypatch, reference):
    monkeypatch.setattr(early_module.EarlyFigures, "COMMAND", (early_module.sys.executable, "-c", "pass"))
    counting = _Counting(monkeypatch)
    out = tmp_path / "run"
    run_experiment(parse(TWO_SCENARIOS, source="test"), out, executor="serial", progress=False, early_figures=True)
    assert sorted(counting.figures) == sorted(
        [("step", "step"), ("deviation", "step")] + [(k, "closed_chain") for k in ("step", "deviation", "constraints")]
    )
    assert counting.views == 1
    assert _digests(out) == reference


class _Recorder(early_module.EarlyFigures):
    made: list["_Recorder"] = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        _Recorder.made.append(self)


@pytest.fixture
def recorder(monkeypatch):
    _Recorder.made = []
    monkeypatch.setattr(early_module, "EarlyFigures", _Recorder)
    return _Recorder.made


@pytest.mark.parametrize(
    "executor, workers, min_work, report_asked, started",
    [
        ("serial", None, 0.0, True, True),  # one worker: the other core is idle
        ("serial", None, 0.0, False, False),  # no report, nothing to draw early
        ("serial", None, 1e9, True, False),  # too short to pay for the worker's interpreter
        ("process", 2, 0.0, True, False),  # every core runs cases (this machine has 2)
    ],
)
def test_the_default_rule(tmp_path, monkeypatch, recorder, executor, workers, min_work, report_asked, started):
    if executor == "process" and run_module.default_workers() > 2:
        pytest.skip("the rule with every core busy needs as many workers as cores")
    monkeypatch.setattr(early_module, "EARLY_MIN_WORK_S", min_work)
    run_experiment(
        parse(TWO_SCENARIOS, source="test"),
        tmp_path / "run",
        executor=executor,
        workers=workers,
        progress=False,
        report=report_asked,
    )
    assert len(recorder) == int(started)
    for made in recorder:
        assert made.process.poll() is not None  # ended with the run


def test_an_interrupted_run_leaves_no_worker(tmp_path, monkeypatch, recorder):
    run_batch = run_module.run_batch
    ran = []

    def interrupted(batch):
        if ran:
            raise KeyboardInterrupt
        ran.append(batch)
        return run_batch(batch)

    monkeypatch.setattr(run_module, "run_batch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(
            parse(TWO_SCENARIOS, source="test"), tmp_path / "run", executor="serial", progress=False, early_figures=True
        )
    assert len(recorder) == 1 and recorder[0].process.poll() is not None
    assert not recorder[0]._reader.is_alive() and not recorder[0]._writer.is_alive()
    # the first batch's cases, handed to the worker to store, are kept whole (cases.parquet and their files)
    folder = RunFolder(tmp_path / "run")
    kept = folder.read_cases()
    assert len(kept) == ran[0].size
    for task in ran[0].tasks:
        assert folder.finished_record(task.case) is not None


SWEEP = """
[experiment]
name = "early_sweep"
engines = ["mujoco"]
seeds = [0]
audit = false

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, -0.1]
duration = 0.1

[[controller]]
label = "model_free"
type = "model_free"
params = { kp = 25.0, kd = 10.0 }
grid = { gamma_fraction = [0.2, 0.35, 0.5, 0.65, 0.8] }
"""


def test_the_worker_draws_the_sweep_figure_once_the_verdicts_are_in(tmp_path, monkeypatch):
    reference = tmp_path / "reference"
    run_experiment(parse(SWEEP, source="test"), reference, executor="serial", progress=False, early_figures=False)
    counting = _Counting(monkeypatch)
    out = tmp_path / "run"
    run_experiment(parse(SWEEP, source="test"), out, executor="serial", progress=False, early_figures=True)
    assert counting.figures == [] and counting.views == 0
    drawn = ["step_response_step.png", "sweep_step.png", "interactive.html"]
    assert (out / "sweep_step.png").is_file()
    for name in drawn:
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    figures_listed = [_figure_lines(folder / "report.md") for folder in (out, reference)]
    assert figures_listed[0] == figures_listed[1] and len(figures_listed[0]) == 2 * 2  # step and sweep, with captions


def _figure_lines(report_md: Path) -> list[str]:
    """The figures report.md shows: each image line and the caption under it."""
    lines = report_md.read_text().splitlines()
    return [line for i, line in enumerate(lines) if line.startswith("![") or (i >= 2 and lines[i - 2].startswith("!["))]


def test_a_worker_killed_after_its_first_scenario_loses_nothing(tmp_path, monkeypatch, reference):
    """The worker draws the first scenario, is killed (after answering it: synchronised on its answer), and the
    report draws the second scenario and the interactive view itself: the same bytes."""
    stored = early_module.EarlyFigures.stored
    killed = []

    def stored_then_kill(self, case_ids, rows):
        stored(self, case_ids, rows)
        if self.sent and not killed:
            self.wait()  # the first scenario is drawn
            self.process.kill()
            self.process.wait()
            killed.append(self.sent[0])

    monkeypatch.setattr(early_module.EarlyFigures, "stored", stored_then_kill)
    counting = _Counting(monkeypatch)
    out = tmp_path / "run"
    run_experiment(parse(TWO_SCENARIOS, source="test"), out, executor="serial", progress=False, early_figures=True)
    assert len(killed) == 1
    drawn_by_the_report = {scenario for _, scenario in counting.figures}
    assert drawn_by_the_report == {"step", "closed_chain"} - set(killed)
    assert counting.views == 1
    assert _digests(out) == reference


def _run_with_the_worker(tmp_path: Path, monkeypatch) -> tuple[Path, list[str]]:
    """The experiment run serially with the early worker: its folder and the cases this process stored itself."""
    saved_here = _SavedHere(monkeypatch)
    out = tmp_path / "run"
    summary = run_experiment(
        parse(TWO_SCENARIOS, source="test"), out, executor="serial", progress=False, early_figures=True
    )
    assert summary.statuses == {"ok": 8}
    return out, saved_here.cases


def test_the_worker_stores_the_cases_as_this_process_would(tmp_path, monkeypatch, reference_run):
    """A serial run's early worker writes every case's trajectory and case.json (on the core the cases leave idle):
    the same bytes, and the same records but their wall times, as the run storing them itself."""
    out, saved_here = _run_with_the_worker(tmp_path, monkeypatch)
    assert saved_here == []
    assert _stored(out) == _stored(reference_run)


def test_a_case_the_worker_cannot_store_is_stored_here(tmp_path, monkeypatch, reference_run):
    """The worker is handed a folder it cannot write for the first case (a file where the folder goes): it answers
    with the error, and the run stores that case itself; nothing differs."""
    blocked = tmp_path / "a_file"
    blocked.write_text("not a folder")
    hand = early_module.EarlyFigures._hand
    refused = []

    def hand_one_wrong(self, key, *request):
        if key[0] == "store" and not refused:
            refused.append(key[1])
            request = (str(blocked / "run"), *request[1:])
        return hand(self, key, *request)

    monkeypatch.setattr(early_module.EarlyFigures, "_hand", hand_one_wrong)
    out, saved_here = _run_with_the_worker(tmp_path, monkeypatch)
    assert saved_here == refused and len(refused) == 1
    assert _stored(out) == _stored(reference_run)


def test_a_worker_killed_while_storing_loses_no_case(tmp_path, monkeypatch, reference_run):
    """The worker is killed right after it is handed the first case to store: that case (stored or not, whatever the
    worker managed) and every later one are stored by the run itself, to the same bytes."""
    store = early_module.EarlyFigures.store
    handed = []

    def store_then_kill(self, out_dir, record, table):
        took = store(self, out_dir, record, table)
        if took and not handed:
            handed.append(record["case_id"])
            self.process.kill()
            self.process.wait()
        return took

    monkeypatch.setattr(early_module.EarlyFigures, "store", store_then_kill)
    out, saved_here = _run_with_the_worker(tmp_path, monkeypatch)
    every = sorted(case.name for case in (reference_run / "cases").iterdir())
    assert len(handed) == 1 and sorted(set(saved_here) | set(handed)) == every  # the later ones stored here
    assert _stored(out) == _stored(reference_run)
