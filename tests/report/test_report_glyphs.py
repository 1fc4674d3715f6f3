"""Figure text the fonts cannot draw (issue 19): a joint, scenario or controller named in a script DejaVu Sans
lacks made matplotlib print one "Glyph ... missing" warning per character and figure; a "$" pair in a name was
parsed as mathtext. The report now draws those characters as "?" (the tables and captions keep the names).

A one-joint URDF (pendulum1 with its joint renamed) on MuJoCo and PyBullet for 0.05 s: two cases, about 2 s.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

import plants
from harness.report import render as report
from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

JOINT = "coude_é_☃_関節"
EXPERIMENT = """
[experiment]
name = "glyphs"
engines = ["mujoco", "pybullet"]
seeds = [0]
audit = false

[[scenario]]
name = "step $x$ 試験"
urdf = "coude.urdf"
target = [0.3]
duration = 0.05

[[controller]]
label = "ct 制御"
type = "computed_torque"
params = { kp = 25.0, kd = 10.0 }
"""


def test_figure_text_keeps_what_the_font_draws_and_escapes_mathtext():
    assert report._drawable("coude_é_☃ $x$\nq") == "coude_é_☃ \\$x\\$\nq"
    assert report._drawable("関節") == "??"


def test_a_report_with_unicode_names_prints_no_glyph_warning(tmp_path):
    urdf = (Path(plants.__file__).parent / "models" / "pendulum1.urdf").read_text()
    assert 'name="joint1"' in urdf
    (tmp_path / "coude.urdf").write_text(urdf.replace('name="joint1"', f'name="{JOINT}"'))
    experiment = parse(EXPERIMENT, source="glyphs.toml", base_dir=tmp_path)
    out = tmp_path / "out"
    summary = run_experiment(experiment, out, executor="serial", progress=False, report=False)
    assert summary.statuses == {"ok": 2}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report.write_report(out)
    assert [str(w.message) for w in caught if "Glyph" in str(w.message)] == []
    assert len(list(out.glob("*.png"))) == 2
    text = (out / "report.md").read_text()
    assert "step $x$ 試験" in text and "ct 制御" in text  # the report's text keeps the names
