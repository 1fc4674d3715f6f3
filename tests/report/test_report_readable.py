"""A report people read (issues 22 and 23): the sweep figure (each metric against each swept parameter, outcomes
and verdicts marked), what simxval changed in each plant, joint names and rounded numbers in the metrics table,
figures redrawn only when their inputs change, and a worker process that draws the same bytes and loses nothing.

Two real runs, each once: a 6-value gamma_fraction sweep of pendulum2 on MuJoCo (0.2 s, 6 cases) and the built-in
kinova experiment (the 6-joint arm with meshes and fixed links) on MuJoCo and PyBullet (8 cases, 5 s each).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.report import jobs as report_jobs
from harness.report import render as report
from harness.report.sweep import MIN_SWEEP_VALUES, SWEEP_METRICS, figure_sweep, swept_parameters
from harness.report.tables import rounded_metrics
from harness.results.store import StoreError
from harness.run.runner import run_experiment
from harness.spec.experiment import load, parse

pytestmark = pytest.mark.engines

FRACTIONS = [0.1, 0.25, 0.4, 0.55, 0.7, 0.85]
SWEEP = f"""
[experiment]
name = "readable_sweep"
engines = ["mujoco"]
seeds = [0]
audit = false

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, -0.1]
duration = 0.2

[[controller]]
label = "model_free"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = {json.dumps(FRACTIONS)} }}
"""
KINOVA_JOINTS = [f"j2s6s200_joint_{i}" for i in range(1, 7)]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("readable") / "sweep"
    summary = run_experiment(parse(SWEEP, source="test"), out, executor="serial", progress=False)
    assert summary.cases == len(FRACTIONS)
    return out


@pytest.fixture(scope="module")
def kinova(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("readable") / "kinova"
    run_experiment(load("kinova"), out, engines=["mujoco", "pybullet"], executor="serial", progress=False)
    return out


def _scenario(out: Path, name: str = "step"):
    cases, runs = report._load(out)
    tolerances = json.loads((out / "experiment.json").read_text())["scenario_tolerances"]
    return cases, runs, report._scenario(cases, name, tolerances)


def _fractions(cases) -> np.ndarray:
    return np.array([json.loads(point)["gamma_fraction"] for point in cases["grid_point"]])


# ---------------------------------------------------------------------------------------------------------
# the sweep figure


def test_the_sweep_figure_draws_each_metric_against_the_swept_parameter(sweep, tmp_path):
    assert (sweep / "sweep_step.png").is_file()
    assert "![Metrics against the swept parameters: step](sweep_step.png)" in (sweep / "report.md").read_text()
    cases, _, scenario = _scenario(sweep)
    made = figure_sweep(tmp_path, scenario, pd.read_parquet(sweep / "verdicts.parquet"))  # drawn elsewhere
    axes = made.figure.axes
    metrics = [label for key, label in SWEEP_METRICS.items() if key in cases and cases[key].notna().any()]
    assert [ax.get_ylabel() for ax in axes] == metrics  # one row per metric, one column (one swept parameter)
    assert axes[-1].get_xlabel() == "gamma_fraction"
    median_line = axes[0].get_lines()[0]  # IAE: one line per engine and controller, through every value
    assert list(median_line.get_xdata()) == FRACTIONS
    np.testing.assert_allclose(median_line.get_ydata(), cases.assign(f=_fractions(cases)).sort_values("f")["iae"])
    assert "gamma_fraction; a parameter with at least 5 values" in made.caption


def test_a_case_that_is_not_ok_is_a_cross_at_the_bottom_when_its_metric_is_missing(sweep, tmp_path):
    cases, _, _ = _scenario(sweep)
    broken = cases.copy()
    row = broken.index[_fractions(broken) == max(FRACTIONS)][0]
    broken.loc[row, ["status", "iae"]] = ["diverged", np.nan]
    scenario = report._scenario(broken, "step", {})
    made = figure_sweep(tmp_path, scenario)
    crosses = [line for line in made.figure.axes[0].get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1 and list(crosses[0].get_xdata()) == [FRACTIONS[-1]]
    assert list(crosses[0].get_ydata()) == [0.04]  # axes fraction: the bottom of the panel


def test_an_engine_dependent_group_is_a_triangle_at_the_top_of_its_value(sweep, tmp_path):
    cases, _, scenario = _scenario(sweep)
    verdicts = pd.read_parquet(sweep / "verdicts.parquet")
    group = cases.loc[_fractions(cases) == FRACTIONS[2], "group_id"].iloc[0]
    verdicts.loc[verdicts["group_id"] == group, "verdict"] = "engine-dependent"
    made = figure_sweep(tmp_path, scenario, verdicts)
    marks = [line for line in made.figure.axes[0].get_lines() if line.get_marker() == "v"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [FRACTIONS[2]] and "(1 cases)" in made.caption
    assert not [
        line for line in figure_sweep(tmp_path, scenario, None).figure.axes[0].get_lines() if line.get_marker() == "v"
    ]


def test_long_legend_labels_are_wrapped_inside_the_canvas(kinova, sweep, tmp_path):
    for folder in (kinova, sweep):
        cases, runs, scenario = _scenario(folder)
        made_figures = [report.figure_step_responses(tmp_path, scenario, runs), figure_sweep(tmp_path, scenario)]
        for made in filter(None, made_figures):  # the kinova sweeps nothing
            (legend,) = made.figure.legends
            made.figure.canvas.draw()
            box, canvas = legend.get_window_extent(), made.figure.bbox
            assert box.x0 >= canvas.x0 and box.x1 <= canvas.x1 and box.y0 >= canvas.y0, (folder.name, made.title)
            lowest_axes = min(ax.get_window_extent().y0 for ax in made.figure.axes)
            assert box.y1 < lowest_axes, "the legend overlaps the panels"


def test_fewer_values_than_the_rule_are_not_a_sweep():
    values = [{"gamma_fraction": 0.1 * (k + 1)} for k in range(MIN_SWEEP_VALUES - 1)]
    few = pd.DataFrame({"grid_point": [json.dumps(v) for v in values], "noise_std": 0.0, "quantization": 0.0})
    assert swept_parameters(few) == {}
    values.append({"gamma_fraction": 0.9})
    more = pd.DataFrame({"grid_point": [json.dumps(v) for v in values], "noise_std": 0.0, "quantization": 0.0})
    assert list(swept_parameters(more)) == ["gamma_fraction"]


# ---------------------------------------------------------------------------------------------------------
# the 6-joint arm: joint names, every joint, what simxval changed


def test_the_kinova_report_names_its_joints_and_lists_what_simxval_changed(kinova, tmp_path):
    md = (kinova / "report.md").read_text()
    changes = md.split("## What simxval changed in kinova", 1)[1].split("\n## ", 1)[0]
    assert "fixed links merged into their parents for the engines: j2s6s200_end_effector" in changes
    assert "revolute position limits removed" in changes
    assert "28 visual/collision meshes dropped" in changes
    assert "| friction | none in the URDF" in changes and "| damping | none in the URDF |" in changes
    table = pd.read_csv(kinova / "tables" / "plant_changes_kinova.csv")
    assert list(table.columns) == ["what", "detail"] and (table["what"] == "normalisation").sum() == 3
    metrics = pd.read_csv(kinova / "tables" / "metrics.csv")
    assert [f"iae {joint} (rad s)" for joint in KINOVA_JOINTS] == [
        m for m in dict.fromkeys(metrics["metric"]) if m.startswith("iae j")
    ]
    assert "iae_joint" not in md
    _, runs, scenario = _scenario(kinova)
    step = report.figure_step_responses(tmp_path, scenario, runs)
    assert [ax.get_ylabel() for ax in step.figure.axes] == [f"{joint}: q - q_ref (rad)" for joint in KINOVA_JOINTS]
    # the two engines agree to 1e-15 rad: one line per controller variant in each panel, plus the zero line
    assert {len(ax.get_lines()) for ax in step.figure.axes} == {len(scenario.variants) + 1}


def test_metrics_are_rounded_per_metric_in_the_report_and_kept_whole_in_the_csv(kinova):
    cases, _, _ = _scenario(kinova)
    metrics = report.tables(kinova, cases)["metrics"]
    shown = rounded_metrics(metrics)
    iae = shown[shown["metric"] == "iae (rad s)"]["mujoco"].iloc[0]
    final = shown[shown["metric"] == "final_error (rad)"]["mujoco"].iloc[0]
    whole = metrics[metrics["metric"] == "iae (rad s)"]["mujoco"].iloc[0]
    assert iae == f"{whole:.4g}" and len(repr(whole)) > len(iae)
    csv = pd.read_csv(kinova / "tables" / "metrics.csv")
    assert float(csv[csv["metric"] == "iae (rad s)"]["mujoco"].iloc[0]) == whole  # the CSV keeps every digit
    assert len(final.split("e")[0].replace(".", "").replace("-", "").lstrip("0")) <= 3
    md = (kinova / "report.md").read_text()
    assert f"| {iae} |" in md and repr(whole) not in md


# ---------------------------------------------------------------------------------------------------------
# redrawn only when changed, and the worker


def _pngs(folder: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(folder.glob("*.png"))}


def test_an_unchanged_folder_redraws_nothing_and_a_changed_input_redraws_its_figure(sweep, tmp_path, monkeypatch):
    copy = tmp_path / "copy"
    shutil.copytree(sweep, copy)
    before, interactive = _pngs(copy), (copy / "interactive.html").read_bytes()
    drawn: list[str] = []
    real_draw = report_jobs.draw
    monkeypatch.setattr(report_jobs, "draw", lambda job, *a: drawn.append(job.kind) or real_draw(job, *a))
    report.write_report(copy, workers=0)
    assert drawn == [] and _pngs(copy) == before and (copy / "interactive.html").read_bytes() == interactive
    cases = pd.read_parquet(copy / "cases.parquet")
    cases.loc[0, "iae"] *= 2  # a metric changed: the sweep figure draws it, the step figure does not
    cases.to_parquet(copy / "cases.parquet", index=False)
    report.write_report(copy, workers=0)
    assert drawn == ["sweep"]
    after = _pngs(copy)
    assert after["step_response_step.png"] == before["step_response_step.png"]
    assert after["sweep_step.png"] != before["sweep_step.png"]
    (copy / "interactive.html").unlink()
    report.write_report(copy, workers=0)  # the interactive view is written again, no figure is redrawn
    assert drawn == ["sweep"] and (copy / "interactive.html").read_bytes() == interactive


def test_a_worker_draws_the_same_bytes_and_a_dead_worker_loses_no_figure(sweep, tmp_path, monkeypatch):
    copies = {}
    for name in ("here", "worker", "dead"):
        copies[name] = tmp_path / name
        shutil.copytree(sweep, copies[name])
        for png in copies[name].glob("*.png"):
            png.unlink()
    report.write_report(copies["here"], workers=0)
    report.write_report(copies["worker"], workers=1)
    assert _pngs(copies["worker"]) == _pngs(copies["here"]) and len(_pngs(copies["here"])) == 2

    def dead_worker(out, jobs):
        process = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
        return process, tmp_path / "nothing", tmp_path / "nothing" / "figures.pickle", len(jobs)

    monkeypatch.setattr(report_jobs, "start_worker", dead_worker)
    report.write_report(copies["dead"], workers=1)
    assert _pngs(copies["dead"]) == _pngs(copies["here"])


def test_a_worker_that_meets_an_altered_trajectory_raises_it_naming_the_case(sweep, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(sweep, copy)
    for png in copy.glob("*.png"):
        png.unlink()
    (copy / "interactive.html").unlink()
    case_id = pd.read_parquet(copy / "cases.parquet")["case_id"].iloc[0]
    trajectory = copy / "cases" / case_id / "trajectory.parquet"
    trajectory.write_bytes(trajectory.read_bytes()[:-10])
    with pytest.raises(StoreError, match=f"case {case_id}"):
        report.write_report(copy, workers=1)
