"""The contact figures (harness.report.contact) are stamped like the report's others (harness.report.jobs): a report
on an unchanged folder reuses the contact figure (same file, same stamp, not drawn), a changed trajectory or a
changed drawing code draws it again, and the reused figure keeps its title and caption in the report.

The run is 0.6 s of limit_strike (pendulum1_limit driven into its limit) on MuJoCo, serial, with its report."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from PIL import Image

import harness.report.contact as contact
from harness.report.figures import STAMP_KEY
from harness.report.render import write_report
from harness.run.experiment import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

TEXT = """
[experiment]
name = "contact_stamp"
engines = ["mujoco"]
seeds = [0]
audit = false

[[scenario]]
name = "limit_strike"
plant = "pendulum1_limit"
target = [1.0]
duration = 0.6
dt = 1e-3
torque_limits = "none"

[[controller]]
label = "computed_torque"
type = "computed_torque"
params = { kp = 25.0, kd = 10.0 }
"""

FIGURE = "contact_limit_strike.png"


@pytest.fixture(scope="module")
def reported(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("contact_stamp")
    run_experiment(parse(TEXT, source="experiment 'contact_stamp'"), out, executor="serial", progress=False)
    assert (out / FIGURE).is_file()
    return out


@pytest.fixture
def folder(reported, tmp_path) -> Path:
    """A copy of the reported run, for a test to change."""
    return Path(shutil.copytree(reported, tmp_path / "run", copy_function=shutil.copy2))


@pytest.fixture
def drawn(monkeypatch) -> list[str]:
    """The scenarios whose contact figure write_report draws (figure_contact counted, still drawing)."""
    scenarios: list[str] = []
    draw = contact.figure_contact

    def counted(out, folder, cases, scenario, stamp=""):
        scenarios.append(scenario)
        return draw(out, folder, cases, scenario, stamp)

    monkeypatch.setattr(contact, "figure_contact", counted)
    return scenarios


def _stamp(path: Path) -> str:
    with Image.open(path) as image:
        return image.text[STAMP_KEY]


def test_the_contact_figure_holds_a_stamp_title_and_caption(reported):
    with Image.open(reported / FIGURE) as image:
        text = dict(image.text)
    assert len(text[STAMP_KEY]) == 64
    assert text["Title"] == "Joint limit: limit_strike"
    assert text["Description"].startswith("limit_strike: top, the penetration")


def test_an_unchanged_folder_does_not_redraw_the_contact_figure(folder, drawn):
    figure = folder / FIGURE
    before = (figure.stat().st_mtime_ns, figure.read_bytes(), _stamp(figure))
    write_report(folder, workers=0)
    assert drawn == []
    assert (figure.stat().st_mtime_ns, figure.read_bytes(), _stamp(figure)) == before
    report = (folder / "report.md").read_text()
    assert f"]({FIGURE})" in report and "Joint limit: limit_strike" in report  # reused with its title


def test_a_changed_trajectory_redraws_the_contact_figure(folder, drawn):
    """A trajectory rewritten (its q moved by 1e-9 rad, its case.json's sha256 updated): drawn again, new stamp."""
    stamp = _stamp(folder / FIGURE)
    case_dir = next((folder / "cases").iterdir())
    trajectory = case_dir / "trajectory.parquet"
    frame = pd.read_parquet(trajectory)
    frame["q"] = frame["q"] + 1e-9
    frame.to_parquet(trajectory, index=False)
    record = json.loads((case_dir / "case.json").read_text())
    record["files"]["trajectory.parquet"]["sha256"] = hashlib.sha256(trajectory.read_bytes()).hexdigest()
    (case_dir / "case.json").write_text(json.dumps(record))
    write_report(folder, workers=0)
    assert drawn == ["limit_strike"]
    assert _stamp(folder / FIGURE) != stamp


def test_changed_drawing_code_redraws_the_contact_figure(folder, drawn, monkeypatch):
    stamp = _stamp(folder / FIGURE)
    monkeypatch.setattr(contact, "contact_code_version", lambda: "another version of the code")
    write_report(folder, workers=0)
    assert drawn == ["limit_strike"]
    assert _stamp(folder / FIGURE) != stamp
