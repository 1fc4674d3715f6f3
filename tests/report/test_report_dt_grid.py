"""A scenario with a grid of physics steps (``dt = [...]``): the report tells its steps apart (the setting names
the step), so its verdict rows and figure panels do not look like duplicates; a scenario with one step does not
mention it."""

from __future__ import annotations

import pytest

from harness import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

TEXT = """
[experiment]
name = "dt_grid"
engines = ["dart", "mujoco"]

[[scenario]]
name = "steps"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.2
dt = [1e-3, 5e-4]
torque_limits = "none"

[[scenario]]
name = "one_step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.2
torque_limits = "none"

[[controller]]
label = "pd"
type = "computed_torque"
params = { kp = 25.0, kd = 10.0 }
"""


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("dt_grid")
    run_experiment(parse(TEXT, source="dt_grid.toml"), out, executor="serial", progress=False)
    return (out / "report.md").read_text()


def test_the_verdicts_of_a_dt_grid_name_their_step(report):
    verdicts = report.split("## Verdicts", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in verdicts.splitlines() if line.startswith("| steps ")]
    assert len(rows) == 2
    assert any("dt 0.001 s" in row for row in rows) and any("dt 0.0005 s" in row for row in rows)
    one = [line for line in verdicts.splitlines() if line.startswith("| one_step ")]
    assert len(one) == 1 and "dt " not in one[0]
