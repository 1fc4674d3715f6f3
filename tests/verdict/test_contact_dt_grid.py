"""dt as a scenario grid key (issue 21): a list of time steps expands to the cases of each step, each case exactly as
the same scenario declared with that one dt (so scalar-dt experiments keep their ids), bad grids are refused in
one line, and the contact verdict pairs a case with its finer step inside the scenario, as it pairs a finer-step
sibling scenario."""

from __future__ import annotations

import pytest

import harness
from harness.spec.experiment import ExperimentError, parse

HEADER = """
[experiment]
name = "dt_grid"
engines = ["mujoco"]
seeds = [0]
audit = false

[[controller]]
label = "computed_torque"
type = "computed_torque"
params = { kp = 25.0, kd = 10.0 }
expect = "not_tracking"
"""


def _limit_strike(dt: str, name: str = "limit_strike", extra: str = "") -> str:
    return f"""
[[scenario]]
name = "{name}"
plant = "pendulum1_limit"
target = [1.0]
duration = 1.0
dt = {dt}
torque_limits = "none"
{extra}
"""


def _cases(text: str):
    return parse(HEADER + text).cases()


def test_a_dt_grid_gives_the_cases_of_each_step_with_the_scalar_ids():
    grid = _cases(_limit_strike("[1e-3, 2.5e-4]"))
    assert [c.scenario.dt for c in grid] == [1e-3, 2.5e-4]
    assert [c.scenario.control_dt for c in grid] == [1e-3, 2.5e-4]
    for case, dt in zip(grid, ("1e-3", "2.5e-4")):
        (alone,) = _cases(_limit_strike(dt))
        assert (case.case_id, case.group_id) == (alone.case_id, alone.group_id)
        assert case.to_dict() == alone.to_dict()
    assert len({c.case_id for c in grid}) == 2


@pytest.mark.parametrize(
    "dt, extra, words",
    [
        ("[]", "", "dt is an empty list"),
        ("[1e-3, 1e-3]", "", "lists each step once"),
        ('[1e-3, "fine"]', "", "give numbers of seconds"),
        ("[1e-3, 1e-9]", "", "below the smallest time step"),
        ("[1e-3, 2.5e-4]", "control_dt = 1e-3", "give no control_dt"),
    ],
)
def test_a_bad_dt_grid_is_refused_in_one_line(dt, extra, words):
    with pytest.raises(ExperimentError, match=words) as raised:
        _cases(_limit_strike(dt, extra=extra))
    assert "\n" not in str(raised.value)


@pytest.fixture(scope="module")
def judged(tmp_path_factory):
    """The limit strike on MuJoCo as a dt grid and as a scenario with a finer-step sibling: contact.parquet's rows."""
    import pandas as pd

    text = HEADER + _limit_strike("[1e-3, 2.5e-4]") + _limit_strike("1e-3", "strike") + _limit_strike("2.5e-4", "fine")
    out = tmp_path_factory.mktemp("dt_grid")
    harness.run_experiment(parse(text), out, executor="serial", progress=False, report=False)
    return pd.read_parquet(out / "contact.parquet")


def _row(table, scenario, quantity, dt):
    found = table[(table["scenario"] == scenario) & (table["quantity"] == quantity) & (table["dt"] == dt)]
    assert len(found) == 1, found
    return found.iloc[0]


def test_the_verdict_pairs_a_dt_grid_inside_the_scenario(judged):
    """The 1 ms case's peak penetration and resting offset are judged against the 0.25 ms case of the same scenario,
    with the same values as the sibling pairing (measured: 3.15e-4 -> 7.53e-5 rad, 4.18x); the finest step has no
    convergent row."""
    for quantity in ("peak_penetration", "resting_offset"):
        grid, sibling = _row(judged, "limit_strike", quantity, 1e-3), _row(judged, "strike", quantity, 1e-3)
        assert grid["passed"] and grid["tolerance"] == pytest.approx(4 / 1.1)
        assert (grid["value"], grid["reference"]) == (sibling["value"], sibling["reference"])
    peak = _row(judged, "limit_strike", "peak_penetration", 1e-3)
    assert peak["value"] == pytest.approx(3.15e-4, rel=0.01) and peak["reference"] == pytest.approx(7.53e-5, rel=0.01)
    finest = judged[(judged["scenario"] == "limit_strike") & (judged["dt"] == 2.5e-4)]
    assert "peak_penetration" not in set(finest["quantity"]) and "onset_tick" in set(finest["quantity"])
