"""`simxval converge EXPERIMENT` lists the cases an experiment names as its normal output (issue 23): exit 0, the
first 24 and a count by default, every one with --all, a JSON list with --format json; the API's CaseChoiceError
still says the same in one line."""

from __future__ import annotations

import json

import pytest

from harness.converge.targets import LISTED_CASES, CaseChoiceError, case_from_experiment

#: 40 cases: one scenario, one model-free controller on a grid of 5 gains x 2 torque-limit settings x 4 seeds.
SWEEP = """
[experiment]
name = "listing"
engines = ["mujoco"]
seeds = [0, 1, 2, 3]

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.1
dt = 1e-3
torque_limits = ["none", "plant"]
noise_std = 1e-4

[[controller]]
label = "model_free"
type = "model_free"
params = { kp = 25.0, kd = 10.0 }
grid = { gamma_fraction = [0.1, 0.2, 0.3, 0.4, 0.5] }
"""


@pytest.fixture
def sweep(tmp_path):
    path = tmp_path / "listing.toml"
    path.write_text(SWEEP)
    return path


def _cases(out: str) -> list[str]:
    return [line.strip() for line in out.splitlines() if line.startswith("  ") and "more (--all" not in line]


def test_the_first_24_and_a_count_by_default(cli, sweep):
    code, out, err = cli(["converge", str(sweep)])
    assert code == 0 and not err.strip(), err
    lines = out.strip().splitlines()
    assert lines[0].startswith(f"{sweep} names 40 cases; a convergence study takes one")
    assert len(_cases(out)) == LISTED_CASES
    assert lines[-1].strip() == "... and 16 more (--all lists all 40)"


def test_all_lists_every_case_once(cli, sweep):
    code, out, _ = cli(["converge", str(sweep), "--all"])
    cases = _cases(out)
    assert code == 0 and len(cases) == 40 == len(set(cases)) and "more (--all" not in out
    assert cases[0].startswith(f"{sweep}:step:model_free:0 (gamma_fraction=0.1, torque_limits=none")
    assert cases[-1].startswith(f"{sweep}:step:model_free:39 (gamma_fraction=0.5, torque_limits=plant")
    # each listed selector names exactly its case
    selector = cases[17].split(" (")[0]
    assert case_from_experiment(sweep, "step", "model_free", 17).label == selector


def test_json_lists_every_case(cli, sweep):
    code, out, _ = cli(["converge", str(sweep), "--format", "json"])
    listing = json.loads(out)
    assert code == 0 and listing["target"] == str(sweep) and len(listing["cases"]) == 40


def test_a_bad_index_is_still_an_error(cli, sweep):
    code, _, err = cli(["converge", f"{sweep}:step:model_free:40"])
    assert code == 2 and "no such case" in err


def test_the_api_error_keeps_its_one_line_message(sweep):
    with pytest.raises(CaseChoiceError) as info:
        case_from_experiment(sweep)
    message = str(info.value)
    assert "\n" not in message and message.endswith("; ... and 16 more") and len(info.value.choices) == 40
