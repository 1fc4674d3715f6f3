"""Figures drawn while the cases run (issue 22, harness.report.early): the report reuses them, byte for byte what it
would draw itself; a worker that cannot serve loses nothing; the default rule starts it only where a core is idle
and the run is long enough; an interrupted run leaves no worker behind.

Real runs on MuJoCo and PyBullet: pendulum2 (computed torque, model-free) and the constrained fourbar (its
constraint-violation column exists for that scenario only), 0.1 s each, 8 cases.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

import harness.report.early as early_module
from harness.report import jobs as report_jobs
from harness.report import render as report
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
def reference(tmp_path_factory) -> dict[str, str]:
    """The figures' digests of the experiment run without early figures."""
    out = tmp_path_factory.mktemp("early") / "reference"
    run_experiment(parse(TWO_SCENARIOS, source="test"), out, executor="serial", progress=False, early_figures=False)
    return _digests(out)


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
