"""The report of a sweep (harness/report/render.py): facets, colours, captions from the data, seeds, every joint,
legends inside the figure, the verdict table's rules, per-joint and matrix gains, the optional tracking column,
and the offline interactive view.

One small sweep is run once (serial, real engines): pendulum2 for 0.2 s on four engines (the three simulators
and the Pinocchio reference, so six pairs), noise 0 and 1e-4 rad, seeds 0 and 1, a model-free controller with
per-joint gamma, one with a matrix gamma and a user's controller whose label is HTML: 48 cases.
"""

from __future__ import annotations

import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import controllers
from controllers.pd import PD
from harness.report import render as report
from harness.report.style import series_marker
from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

ENGINES = ["dart", "mujoco", "pybullet", "reference"]
USER_LABEL = "mine <img src=x onerror=alert(1)>"
SWEEP = f"""
[experiment]
name = "report_sweep"
engines = {json.dumps(ENGINES)}
seeds = [0, 1]
repeat_noise_free_seeds = true

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, -0.1]
duration = 0.2
noise_std = [0.0, 1e-4]

[[controller]]
label = "per_joint"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma = [6.0, 4.0] }}

[[controller]]
label = "matrix"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma = [[6.0, 1.0], [1.0, 4.0]] }}

[[controller]]
label = "{USER_LABEL}"
type = "report_user_pd"
params = {{ kp = 40.0, kd = 6.0 }}
"""


class UserPD(PD):
    name = "report_user_pd"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    controllers.register_controller(UserPD.name, UserPD, overwrite=True)
    try:
        out = tmp_path_factory.mktemp("report") / "sweep"
        summary = run_experiment(parse(SWEEP, source="test"), out, executor="serial", progress=False)
    finally:
        controllers.unregister_controller(UserPD.name)
    assert summary.cases == 3 * 2 * 2 * len(ENGINES) and summary.statuses == {"ok": summary.cases}
    return out


@pytest.fixture(scope="module")
def loaded(sweep):
    cases, runs = report._load(sweep)
    experiment = json.loads((sweep / "experiment.json").read_text())
    return cases, runs, report._scenario(cases, "step", experiment["scenario_tolerances"])


def _inside(fig, artist) -> bool:
    fig.canvas.draw()
    box, canvas = artist.get_window_extent(), fig.bbox
    return box.x0 >= canvas.x0 - 1 and box.y0 >= canvas.y0 - 1 and box.x1 <= canvas.x1 + 1 and box.y1 <= canvas.y1 + 1


def test_per_joint_and_matrix_gains_format_in_labels_and_tables(sweep):
    md = (sweep / "report.md").read_text()
    assert "per_joint γ=[6, 4]" in md and "matrix γ=[[6, 1], [1, 4]]" in md
    assert report.format_value([[6.0, 1.0], [1.0, 4.0]]) == "[[6, 1], [1, 4]]" and report.format_value(1e-4) == "0.0001"


def test_captions_name_the_controllers_of_the_data(sweep, loaded):
    cases, runs, scenario = loaded
    made = report.figure_step_responses(sweep, scenario, runs)
    assert "computed" not in made.caption and "model-free" not in made.caption  # the old fixed caption
    # cases.parquet is sorted by controller label: the order of styles and colours
    assert f"line style = controller (solid matrix, dashed {USER_LABEL}, dotted per_joint)" in made.caption
    assert "the seeds (0, 1) of a variant share its colour" in made.caption
    assert "dart, mujoco, pybullet, reference" in made.caption
    md = (sweep / "report.md").read_text()
    assert "solid matrix, dashed mine &lt;img src=x onerror=alert(1)&gt;, dotted per_joint" in md


def test_facets_every_joint_and_every_pair(sweep, loaded):
    cases, runs, scenario = loaded
    assert scenario.settings == ["no torque limits", "no torque limits, noise 0.0001 rad"]
    step = report.figure_step_responses(sweep, scenario, runs)
    assert len(step.figure.axes) == 2 * 2  # rows = both joints, columns = the two settings
    assert [ax.get_ylabel() for ax in step.figure.axes[::2]] == ["joint1: q - q_ref (rad)", "joint2: q - q_ref (rad)"]
    deviation = report.figure_deviation(sweep, scenario, runs)
    assert len(deviation.figure.axes) == 6 * 2  # four engines: six pairs (rows) x two settings
    titles = [ax.get_title() for ax in deviation.figure.axes]
    assert any(t.endswith("dart vs mujoco: worst 0 rad") or "dart vs mujoco: worst" in t for t in titles)
    assert sum("pybullet vs reference" in t for t in titles) == 2


def test_colours_per_variant_are_colour_blind_safe_and_legends_are_inside(sweep, loaded):
    cases, runs, scenario = loaded
    assert scenario.variants == ["matrix γ=[[6, 1], [1, 4]]", USER_LABEL, "per_joint γ=[6, 4]"]
    assert [scenario.colours[v] for v in scenario.variants] == list(report.OKABE_ITO[:3])
    # more series than colours: a qualitative palette repeated, each repeat told apart by its marker
    styles = [(colour, series_marker(i)) for i, colour in enumerate(report._palette(12))]
    assert len(set(styles)) == 12 and set(report._palette(12)) <= set(report.OKABE_ITO)
    for made in (report.figure_step_responses(sweep, scenario, runs), report.figure_deviation(sweep, scenario, runs)):
        (legend,) = made.figure.legends
        assert [t.get_text() for t in legend.get_texts()] == [f"{v} (seeds 0, 1)" for v in scenario.variants]
        assert _inside(made.figure, legend), made.title


def test_the_constraint_legend_of_the_fourbar_is_inside(tmp_path):
    experiment = parse(
        """
[experiment]
name = "fourbar_legend"
engines = ["dart", "mujoco", "pybullet"]
[[scenario]]
name = "fourbar"
plant = "fourbar"
target = [0.8, -1.3, 1.6]
duration = 0.1
tolerances = { q_max_dev = 1e-3, metric_rel_spread = 1e-2, metric_abs_floor = 1e-3 }
[[controller]]
label = "cmf"
type = "constrained_model_free"
params = { kp = 25.0, kd = 10.0, gamma_fraction = 0.5 }
grid = { rho = [0.0, 50.0] }
""",
        source="test",
    )
    run_experiment(experiment, tmp_path, executor="serial", progress=False, report=False)
    cases, runs = report._load(tmp_path)
    scenario = report._scenario(cases, "fourbar", {"fourbar": {"q_max_dev": 1e-3}})
    for made in (report.figure_deviation(tmp_path, scenario, runs), report.figure_constraints(tmp_path, scenario)):
        (legend,) = made.figure.legends
        assert _inside(made.figure, legend), made.title
    assert "computed" not in report.figure_step_responses(tmp_path, scenario, runs).caption


def test_the_verdict_table_has_the_seed_the_setting_and_the_rule_that_decided(sweep):
    verdicts = pd.read_csv(sweep / "tables" / "verdicts.csv")
    first = ["scenario", "variant", "setting", "seed", "verdict", "outcome", "expected", "decided by"]
    assert list(verdicts.columns[:8]) == first
    assert set(verdicts["outcome"]) <= {"tracked", "not_tracking", "diverged", "mixed", "unknown"}
    assert not verdicts.duplicated(["variant", "setting", "seed"]).any()  # the seed tells apart rows that looked equal
    assert set(verdicts["seed"]) == {0, 1}
    assert verdicts["decided by"].str.contains("q_max_dev").all()
    assert verdicts["decided by"].str.contains("metrics agree: .* <= (?:floor|1e-06 x \\|mean\\|)").any()
    html = (sweep / "report.html").read_text()
    assert "decided by" in html and "&lt;= q_max_dev 1e-08 rad" in html


def test_the_interactive_view_is_offline_escaped_and_reproducible(sweep, tmp_path):
    path = sweep / report.INTERACTIVE_FILE
    text = path.read_text()

    class Tags(HTMLParser):
        tags: list = []

        def handle_starttag(self, tag, attrs):
            self.tags.append((tag, dict(attrs)))

    parser = Tags()
    parser.feed(text)
    assert all("src" not in attrs and "href" not in attrs for tag, attrs in parser.tags if tag in ("script", "link"))
    assert {tag for tag, _ in parser.tags} <= {
        "html",
        "head",
        "meta",
        "title",
        "style",
        "script",
        "body",
        "h1",
        "h2",
        "p",
        "a",
        "div",
    }, "a user-named tag got through"
    assert [a["id"] for t, a in parser.tags if t == "div"] == ["figure-0", "figure-1"]  # trajectories, deviations
    assert "plotly.js v" in text[:20000]  # the library itself, inlined
    assert "<img" not in text and "onerror=alert(1)\\u003e" not in text
    assert "\\u0026lt;img src=x onerror=alert(1)\\u0026gt;" in text  # the label, as text for Plotly to show
    assert "<a href='interactive.html'>" in (sweep / "report.html").read_text()
    copy = tmp_path / "copy"
    shutil.copytree(sweep, copy)
    (copy / report.INTERACTIVE_FILE).unlink()
    report.write_report(copy)
    assert (copy / report.INTERACTIVE_FILE).read_text() == text


def test_the_interactive_deviation_keeps_each_peak(loaded):
    t = np.arange(3001) * 1e-3
    values = np.full(3001, 1e-15)
    values[1234] = 3e-9  # a single-tick spike
    starts, peaks = report._binned_max(t, values)
    assert peaks.max() == 3e-9 and len(peaks) <= report.INTERACTIVE_POINTS + 1


def test_the_tracking_column_is_shown_when_present_and_its_absence_is_fine(sweep):
    cases = pd.read_parquet(sweep / "cases.parquet").drop(columns=["tracking"], errors="ignore")
    assert "tracking" not in set(report.tables(sweep, report.labelled(cases))["metrics"]["metric"])
    cases["tracking"] = np.where(cases["engine"] == "mujoco", "tracked", "not tracking")
    metrics = report.tables(sweep, report.labelled(cases))["metrics"]
    rows = metrics[metrics["metric"] == "tracking"]
    assert len(rows) == 12 and set(rows["mujoco"]) == {"tracked"} and set(rows["dart"]) == {"not tracking"}


def test_a_seven_joint_arm_shows_every_joint_even_on_a_tie():
    joints = tuple(f"j{i}" for i in range(7))
    error = np.zeros((5, 7))  # every joint ties at 0: the old rule (worst six) dropped one
    run = report._Run(np.arange(5.0), error, error, joints, "ok", "mujoco")
    shown, caption = report._joints_shown([run])
    assert shown == list(range(7)) and caption == "rows = joints"


def test_more_joints_than_panels_show_the_worst_by_name_ties_to_the_earlier_joint():
    count = report.MAX_JOINT_PANELS + 2
    joints = tuple(f"j{i}" for i in range(count))
    error = np.ones((5, count))
    error[:, 3] = 0.0  # the one joint left out ...
    error[:, 5] = 2.0
    run = report._Run(np.arange(5.0), error, error, joints, "ok", "mujoco")
    shown, caption = report._joints_shown([run])
    # ... and of the tied rest the last one (ties go to the earlier joint)
    assert shown == [i for i in range(count) if i not in (3, count - 1)]
    assert f"{report.MAX_JOINT_PANELS} of {count} joints" in caption and "j5" in caption and "j3," not in caption


def test_the_run_shows_the_comparing_and_reporting_phases(tmp_path, capsys):
    experiment = parse(
        """
[experiment]
name = "phases"
engines = ["mujoco", "dart"]
[[scenario]]
name = "s"
plant = "pendulum1"
target = [0.1]
duration = 0.05
[[controller]]
label = "pd"
type = "pd"
params = { kp = 10.0, kd = 1.0 }
""",
        source="test",
    )
    run_experiment(experiment, tmp_path, executor="serial", progress=True)
    out = capsys.readouterr().out
    assert "comparing 1 case groups: done in" in out and "writing the report: done in" in out
    assert out.index("comparing") < out.index("writing the report")


def test_simxval_report_regenerates_a_sweep_with_per_joint_and_matrix_gains(sweep, tmp_path, cli):
    """Before: `simxval report` raised TypeError formatting gamma = [6, 4] with '.3g'."""
    folder = tmp_path / "copy"
    shutil.copytree(sweep, folder)
    for name in ("report.md", "report.html", report.INTERACTIVE_FILE):
        (folder / name).unlink()
    code, out, err = cli(["report", folder])
    assert code == 0, err
    assert (folder / "report.md").read_text() == (sweep / "report.md").read_text()
