"""Verdicts you can trust: no verdict without a model check, unknown when a result is missing, a resume that heals,
an output folder that holds one experiment, and a report that runs no injected script.

Each test here failed on the code before issue #11 (see the docstrings for what happened then).
"""

from __future__ import annotations

import json
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import harness
import plants
from harness.checks.model_check import ModelMismatchError
from harness.engines import get_engine_class, register_engine, unregister_engine
from harness.results.store import StoreError
from harness.run.runner import compare_results, run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

MODELS = Path(plants.__file__).parent / "models"

SMALL = """
[experiment]
name = "{name}"
engines = {engines}
seeds = [0, 1]
repeat_noise_free_seeds = true  # two cases per engine: these tests count, damage and resume them

[[scenario]]
name = "{scenario}"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.3

[[controller]]
label = "{label}"
type = "computed_torque"
params = {{ kp = 25.0, kd = 10.0 }}
"""


def small(engines, name="trust", scenario="step", label="ct"):
    return parse(
        SMALL.format(engines=json.dumps(engines), name=name, scenario=scenario, label=label), source="trust.toml"
    )


# ---- no verdict without a model check


def _heavier_pendulum(plant):
    """pendulum2 with its second link 20 % heavier, under the plant's own name."""
    text = Path(plant.urdf).read_text()
    head, tail = text.split('<link name="link2">', 1)
    start = tail.index('<mass value="') + len('<mass value="')
    end = tail.index('"', start)
    path = Path(tempfile.mkdtemp()) / f"heavier-{plant.name}.urdf"
    path.write_text(head + '<link name="link2">' + tail[:start] + repr(float(tail[start:end]) * 1.2) + tail[end:])
    return plants.Plant.from_urdf(path, name=plant.name)


class HeavierLink(get_engine_class("mujoco")):
    """The real MuJoCo engine, loading pendulum2 with its second link 20 % heavier than the plant it is handed:
    an engine that silently loaded a different model (as PyBullet did with long one-line URDFs)."""

    name = "test_heavier_link"

    def __init__(self, plant, settings=None):
        super().__init__(_heavier_pendulum(plant), settings)
        self.plant = plant


@pytest.fixture
def heavier_engine():
    register_engine(HeavierLink.name, HeavierLink, overwrite=True)
    yield HeavierLink.name
    unregister_engine(HeavierLink.name)


def test_an_engine_with_another_model_is_not_compared(tmp_path, heavier_engine):
    """Before: nothing but `simxval audit` noticed a wrong model; the run compared it and blamed the engine."""
    experiment = small(["dart", "mujoco", heavier_engine])
    summary = run_experiment(experiment, tmp_path, executor="serial", progress=False)
    assert summary.statuses == {"ok": 4, "model_mismatch": 2}
    cases = pd.read_parquet(tmp_path / "cases.parquet")
    mismatched = cases[cases["status"] == "model_mismatch"]
    assert set(mismatched["engine"]) == {heavier_engine}
    message = mismatched["message"].iloc[0]
    assert (
        f"engine {heavier_engine!r} does not hold the reference model of 'pendulum2'" in message and "mass" in message
    )
    record = json.loads((tmp_path / "cases" / mismatched["case_id"].iloc[0] / "case.json").read_text())
    assert record["model_check"]["ok"] is False and record["model_check"]["mass_rel_err"] > 1e-3
    verdicts = pd.read_parquet(tmp_path / "verdicts.parquet")
    assert (verdicts["verdict"] == "unknown").all() and summary.unknown == 2
    assert (
        verdicts["reasons"].str.startswith(f"could not compare {heavier_engine}=model_mismatch; the others agree").all()
    )
    checks = json.loads((tmp_path / "model_check.json").read_text())
    assert {(c["engine"], c["ok"]) for c in checks} == {("dart", True), ("mujoco", True), (heavier_engine, False)}
    report = (tmp_path / "report.md").read_text()
    assert f"Not compared because the engine does not hold the reference model: pendulum2 on {heavier_engine}" in report


def test_simulate_refuses_a_wrong_model_unless_told_not_to_check(heavier_engine):
    plant = plants.get("pendulum2")
    controller = harness_controller()
    with pytest.raises(ModelMismatchError, match="does not hold the reference model"):
        harness.simulate(plant, heavier_engine, controller, q_ref=[0.3, 0.0], duration=0.05)
    trajectory = harness.simulate(plant, heavier_engine, controller, q_ref=[0.3, 0.0], duration=0.05, check_model=False)
    assert trajectory.ok and trajectory.settings["model_check"] == {"checked": False}
    checked = harness.simulate(plant, "dart", controller, q_ref=[0.3, 0.0], duration=0.05)
    assert checked.settings["model_check"]["ok"] is True and checked.settings["model_check"]["mass_rel_err"] < 1e-12


def harness_controller():
    import controllers

    return controllers.ComputedTorque(kp=25.0, kd=10.0)


# ---- a verdict for every group, from evidence


def test_a_missing_or_damaged_trajectory_gives_unknown_not_disagreement(tmp_path):
    """Before: a missing trajectory file became "engines disagree" (q deviation = nan > tolerance)."""
    run_experiment(small(["dart", "mujoco"]), tmp_path, executor="serial", progress=False, report=False)
    cases = pd.read_parquet(tmp_path / "cases.parquet")
    first, second = cases[cases["engine"] == "dart"]["case_id"].tolist()
    (tmp_path / "cases" / first / "trajectory.parquet").unlink()
    path = tmp_path / "cases" / second / "trajectory.parquet"
    path.write_bytes(path.read_bytes()[:200])  # truncated
    verdicts = pd.DataFrame(compare_results(tmp_path))
    assert verdicts["engine_independent"].isna().all()
    assert sorted(
        verdicts["reasons"].str.startswith("fewer than two engines have a comparable result (dart=unreadable").tolist()
    ) == [True, True]


# ---- resume that heals


def _heal_setup(tmp_path):
    experiment = small(["dart", "mujoco"])
    run_experiment(experiment, tmp_path, executor="serial", progress=False, report=False)
    reference = pd.read_parquet(tmp_path / "cases.parquet")
    ids = reference["case_id"].tolist()
    return experiment, reference, ids


def test_resume_reruns_every_case_that_is_not_finished_and_whole(tmp_path):
    """Before: --resume kept every case whose case.json existed, so a transient failure stayed an error."""
    experiment, reference, ids = _heal_setup(tmp_path)
    folder = tmp_path / "cases"
    record = json.loads((folder / ids[0] / "case.json").read_text())  # an error that was transient
    (folder / ids[0] / "case.json").write_text(json.dumps({**record, "status": "error", "message": "disk full"}))
    traj = folder / ids[1] / "trajectory.parquet"  # a truncated trajectory
    traj.write_bytes(traj.read_bytes()[:-100])
    (folder / ids[2] / "trajectory.parquet").unlink()  # a lost trajectory
    (folder / ids[3] / "case.json").write_text("{ not json")  # a torn record
    summary = run_experiment(experiment, tmp_path, executor="serial", resume=True, progress=False, report=False)
    assert (summary.ran, summary.skipped) == (4, 0)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "cases.parquet"), reference)
    again = run_experiment(experiment, tmp_path, executor="serial", resume=True, progress=False, report=False)
    assert (again.ran, again.skipped) == (0, 4)


def test_resume_reruns_a_case_whose_record_is_of_another_spec(tmp_path):
    experiment, _, ids = _heal_setup(tmp_path)
    path = tmp_path / "cases" / ids[0] / "case.json"
    record = json.loads(path.read_text())
    record["spec"]["seed"] = 99
    path.write_text(json.dumps(record))
    summary = run_experiment(experiment, tmp_path, executor="serial", resume=True, progress=False, report=False)
    assert (summary.ran, summary.skipped) == (1, 3)


# ---- one experiment per output folder


def test_another_experiment_is_refused_unless_forced(tmp_path):
    """Before: a second, different experiment run into a used --out mixed silently with the first."""
    run_experiment(small(["dart", "mujoco"]), tmp_path, executor="serial", progress=False, report=False)
    other = small(["dart", "mujoco"], name="other")
    with pytest.raises(StoreError, match="holds experiment 'trust' .* not 'other' .*--force"):
        run_experiment(other, tmp_path, executor="serial", progress=False, report=False)
    summary = run_experiment(other, tmp_path, executor="serial", force=True, progress=False, report=False)
    assert summary.ran == 4
    cases = pd.read_parquet(tmp_path / "cases.parquet")
    assert set(cases["experiment"]) == {"other"}
    assert len(list((tmp_path / "cases").iterdir())) == 4  # the first experiment's cases are gone
    info = json.loads((tmp_path / "experiment.json").read_text())
    assert info["name"] == "other" and info["experiment_id"] == other.experiment_id()


def test_the_same_experiment_on_fewer_engines_is_the_same_experiment(tmp_path):
    experiment = small(["dart", "mujoco"])
    run_experiment(experiment, tmp_path, engines=["mujoco"], executor="serial", progress=False, report=False)
    summary = run_experiment(experiment, tmp_path, executor="serial", resume=True, progress=False, report=False)
    assert (summary.ran, summary.skipped) == (2, 2)


@pytest.mark.parametrize("out", ["a_file", "a_file/below"])
def test_an_output_that_is_not_a_writable_folder_is_one_line(tmp_path, out):
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(StoreError, match=r"^--out .*(is a file|cannot write there)") as info:
        run_experiment(small(["mujoco"]), tmp_path / out, executor="serial", progress=False)
    assert "\n" not in str(info.value)


# ---- escaping and paths

PAYLOADS = ("<script>alert('x')</script>", "<img src=x onerror=alert(1)>")


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_report_html_keeps_no_injected_tag(tmp_path):
    """Before: scenario names and controller labels went into report.html unescaped (a stored XSS)."""
    experiment = small(
        ["dart", "mujoco"], name="x<script>alert(2)</script>", scenario=PAYLOADS[0] + "/../../up", label=PAYLOADS[1]
    )
    run_experiment(experiment, tmp_path / "out", executor="serial", progress=False)
    html = (tmp_path / "out" / "report.html").read_text()
    parser = _Tags()
    parser.feed(html)
    assert not [tag for tag, _ in parser.tags if tag == "script"]
    images = [attrs for tag, attrs in parser.tags if tag == "img"]
    assert images and all(set(attrs) == {"src", "alt"} for attrs in images), images
    for attrs in images:
        assert (tmp_path / "out" / attrs["src"]).is_file() and "/" not in attrs["src"]
    assert "&lt;script&gt;" in html  # the names are shown, as text
    # every file written stays inside --out, whatever the names
    outside = [p for p in tmp_path.rglob("*") if tmp_path / "out" not in p.parents and p != tmp_path / "out"]
    assert outside == []
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert "<script>" not in markdown and "<img" not in markdown.replace("![", "")


def test_default_output_folder_of_an_unsafe_experiment_name_stays_in_reports():
    experiment = small(["mujoco"], name="../../x")
    assert "/" not in experiment.folder_name and not experiment.folder_name.startswith(".")


# ---- silent acceptance


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (
            "duration = 0.3",
            "duration = 0.0005",
        ),
        ('plant = "pendulum2"', 'plant = "pendulum3"\nurdf = "x.urdf"'),
        ("seeds = [0, 1]", "seeds = [100000000000000000000]"),
        ("seeds = [0, 1]", "seeds = [-1]"),
        ("target = [0.3, 0.0]", "target = [0.3, 0.0]\nq0 = [[0], [0]]"),
        ('name = "{scenario}"', 'name = "{scenario}"\ntolerances = {{ q_max_dev = nan }}'),
        ('name = "{scenario}"', 'name = "{scenario}"\ntolerances = {{ q_max_dev = -1e-3 }}'),
    ],
    ids=[
        "duration below one period",
        "plant and urdf",
        "huge seed",
        "negative seed",
        "nested q0",
        "nan tolerance",
        "negative tolerance",
    ],
)
def test_impossible_values_are_one_line_errors(edit, fragment):
    from harness.spec.experiment import ExperimentError

    text = SMALL.replace(edit, fragment).format(engines='["mujoco"]', name="x", scenario="s", label="ct")
    assert text != SMALL.format(engines='["mujoco"]', name="x", scenario="s", label="ct")
    with pytest.raises(ExperimentError) as info:
        parse(text, source="x.toml").cases()
    assert "\n" not in str(info.value) and str(info.value).startswith("x.toml: ")


def test_simulate_refuses_a_duration_shorter_than_one_control_period():
    """Before: 0 ticks, reported "ok" and engine-independent."""
    from harness.sim.loop import LoopError

    with pytest.raises(LoopError, match="shorter than one control period"):
        harness.simulate(plants.get("pendulum1"), "mujoco", harness_controller(), q_ref=[0.1], duration=5e-4)
    assert np.isfinite(
        harness.simulate(plants.get("pendulum1"), "mujoco", harness_controller(), q_ref=[0.1], duration=1e-3).q
    ).all()


def test_a_full_disk_is_one_line_and_leaves_no_temporary(tmp_path, monkeypatch):
    """Before: a full disk ended in a traceback and left .tmp files in the case folders."""
    import errno

    experiment = small(["dart", "mujoco"])
    original, original_bytes = pd.DataFrame.to_parquet, Path.write_bytes

    def disk_full(self, path, *args, **kwargs):
        original_bytes(Path(path), b"PAR1 half a file")  # what a write cut short leaves
        raise OSError(errno.ENOSPC, "No space left on device")

    def disk_full_bytes(self, data):  # the trajectories, written from their arrays' parquet bytes
        disk_full(None, self)

    monkeypatch.setattr(pd.DataFrame, "to_parquet", disk_full)
    monkeypatch.setattr(Path, "write_bytes", disk_full_bytes)
    with pytest.raises(StoreError, match=r"^cannot write .*cases.parquet: No space left on device$"):
        run_experiment(experiment, tmp_path, executor="serial", progress=False)
    monkeypatch.setattr(pd.DataFrame, "to_parquet", original)
    monkeypatch.setattr(Path, "write_bytes", original_bytes)
    leftovers = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []
    records = [json.loads(p.read_text()) for p in tmp_path.glob("cases/*/case.json")]
    assert records == []  # the records could not be written either: nothing half-done claims to be a case
    summary = run_experiment(experiment, tmp_path, executor="serial", resume=True, progress=False, report=False)
    assert summary.statuses == {"ok": 4} and summary.ran == 4


def test_the_model_check_uses_the_engine_gravity():
    """The check compared an engine under zero gravity with Pinocchio under the default one: every zero-gravity run
    was refused as a model mismatch."""
    trajectory = harness.simulate(
        plants.get("pendulum2"),
        "mujoco",
        harness_controller(),
        q_ref=[0.3, 0.0],
        duration=0.01,
        gravity=(0.0, 0.0, 0.0),
    )
    assert trajectory.settings["model_check"]["ok"] is True
    assert trajectory.settings["model_check"]["bias_rel_err"] < 1e-12
