"""The outcome of each group beside its agreement verdict, what an experiment declares it expects (``expect``), the
samples a verdict compared, the log_every rules, and gamma warnings that name their case and use the target.

Measured (mujoco, pybullet, dart, drake; 1 ms): pendulum3_coupled from q0 = [0.6, 0.6, 0.3] with zero torque for
1 s, DART's coupler is 1.28e-3 rad away from the other three engines, both when every tick is compared (1001
samples) and every 10th (101); every 1000th (2 samples: the first and last) it was 5.4e-4 rad, inside a 1e-3 rad
tolerance, which is why so few samples are refused. On pendulum1 (0.3 rad step, 2 s) computed torque tracks and the
model-free controller at 3 x gamma_bound diverges on every engine within the same tick.
"""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

import controllers
import plants
from harness.run.runner import compare_results, gamma_warnings, run_experiment
from harness.spec.experiment import ExperimentError, parse
from harness.verdict.metrics import expectations, expected_outcome, unexpected_outcomes

pytestmark = pytest.mark.engines

COUPLED = """
[experiment]
name = "coupled"
engines = {engines}

[[scenario]]
name = "coupled"
plant = "pendulum3_coupled"
q0 = [0.6, 0.6, 0.3]
target = [0.6, 0.6, 0.3]
duration = 1.0
log_every = {every}
tolerances = {{ q_max_dev = 1e-3 }}

[[controller]]
label = "zero"
type = "zero_torque"
"""

OUTCOMES = """
[experiment]
name = "outcomes"
engines = {engines}

[[scenario]]
name = "s"
plant = "pendulum1"
target = [0.3]
duration = 2.0

[[controller]]
label = "ct"
type = "computed_torque"
params = {{ kp = 100.0, kd = 20.0 }}
{ct_expect}

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [0.5, 3.0] }}
{mf_expect}
"""
#: computed torque declared wrongly (it tracks), the diverging model-free gain declared rightly, 0.5 x left undeclared
CT_WRONG = 'expect = "not_tracking"'
MF_DIVERGES = 'expect = [{ when = { gamma_fraction = 3.0 }, outcome = "diverged" }]'


def outcomes_text(engines_toml: str, ct_expect: str = CT_WRONG, mf_expect: str = MF_DIVERGES) -> str:
    return OUTCOMES.format(engines=engines_toml, ct_expect=ct_expect, mf_expect=mf_expect)


# ---- log_every


@pytest.mark.parametrize(
    "every, fragment",
    [
        (
            1000,
            "log_every = 1000 (scenario 'coupled') keeps 2 of the run's 1001 samples; the verdict needs at least 100",
        ),
        (11, "log_every = 11 (scenario 'coupled') keeps 92 of the run's 1001 samples"),
        (1000000, "log_every = 1000000 (scenario 'coupled') is more than the run's 1000 control ticks"),
    ],
)
def test_a_log_every_that_leaves_too_few_samples_is_refused_at_parse_time(engines_toml, every, fragment):
    with pytest.raises(ExperimentError) as info:
        parse(COUPLED.format(engines=engines_toml, every=every), source="coupled.toml")
    message = str(info.value)
    assert message.startswith("coupled.toml: scenario[0].log_every") and fragment in message, message
    assert "\n" not in message


def test_a_short_run_must_keep_every_tick(engines_toml):
    text = COUPLED.format(engines=engines_toml, every=2).replace("duration = 1.0", "duration = 0.05")
    with pytest.raises(ExperimentError, match=r"keeps 26 of the run's 51 samples; the verdict needs at least all 51"):
        parse(text, source="coupled.toml")
    parse(text.replace("log_every = 2", "log_every = 1"), source="coupled.toml")


def test_the_cli_refuses_it_in_one_line(tmp_path, cli, engines_toml):
    path = tmp_path / "coupled.toml"
    path.write_text(COUPLED.format(engines=engines_toml, every=1000))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress"])
    assert code == 2 and err.startswith("simxval: error: ") and err.count("\n") == 1, err
    assert "the verdict needs at least 100" in err and not (tmp_path / "out").exists()


def test_log_every_10_gives_the_verdict_of_every_tick_and_says_how_many_samples(tmp_path, engines_toml):
    rows = {}
    for every in (1, 10):
        experiment = parse(COUPLED.format(engines=engines_toml, every=every), source="coupled.toml")
        run_experiment(experiment, tmp_path / str(every), executor="serial", progress=False, report=False)
        (rows[every],) = compare_results(tmp_path / str(every))
    for every, samples in ((1, 1001), (10, 101)):
        row = rows[every]
        assert row["verdict"] == "engine-dependent", row["reasons"]
        assert row["worst_pair"].startswith("dart-") and 1.2e-3 < row["worst_q_dev"] < 1.4e-3, row  # 1.28e-3 rad
        assert row["samples"] == samples and f"compared on {samples} samples" in row["reasons"], row
        pairs = pd.read_parquet(tmp_path / str(every) / "comparisons.parquet")
        assert (pairs["samples"] == samples).all()
        stored = pd.read_parquet(tmp_path / str(every) / "verdicts.parquet")
        assert stored["samples"].tolist() == [samples]
    assert math.isclose(rows[1]["worst_q_dev"], rows[10]["worst_q_dev"], rel_tol=1e-3)


# ---- outcome and declared expectations


@pytest.fixture(scope="module")
def outcome_run(tmp_path_factory):
    from harness.engines import engine_names

    out = tmp_path_factory.mktemp("outcomes") / "out"
    experiment = parse(outcomes_text(json.dumps(engine_names(builtin_only=True))), source="outcomes.toml")
    run_experiment(experiment, out, executor="serial", progress=False, report=False)
    return out, {(r["controller"], r["grid_point"]): r for r in compare_results(out)}


def test_each_group_has_its_outcome_beside_the_verdict(outcome_run):
    _, rows = outcome_run
    tracked, diverged = rows[("ct", "{}")], rows[("mf", '{"gamma_fraction": 3.0}')]
    assert tracked["verdict"] == "engine-independent" and tracked["outcome"] == "tracked", tracked["reasons"]
    # every engine diverged on the same tick: the engines agree, and the outcome says the controller failed
    assert diverged["verdict"] == "engine-independent" and diverged["outcome"] == "diverged", diverged["reasons"]
    assert set(diverged["statuses"].split(",")) == {f"{e}=diverged" for e in diverged["engines"].split(",")}


def test_verdicts_say_what_was_expected_and_whether_it_came_out_so(outcome_run):
    out, rows = outcome_run
    ct, mf3, mf05 = rows[("ct", "{}")], rows[("mf", '{"gamma_fraction": 3.0}')], rows[("mf", '{"gamma_fraction": 0.5}')]
    assert (ct["expected"], ct["as_expected"]) == ("not_tracking", False)
    assert (mf3["expected"], mf3["as_expected"]) == ("diverged", True)
    assert (mf05["expected"], mf05["as_expected"]) == ("", None)
    stored = pd.read_parquet(out / "verdicts.parquet").set_index("controller")
    assert str(stored["as_expected"].dtype) == "boolean" and stored["as_expected"].isna().sum() == 1
    assert unexpected_outcomes(list(rows.values())) == ["s/ct: tracked, expected not_tracking"]
    # the same from the table read back (numpy booleans and pandas' NA)
    assert unexpected_outcomes(stored.reset_index().to_dict("records")) == ["s/ct: tracked, expected not_tracking"]


def test_the_cli_prints_unexpected_outcomes_and_no_warning_for_a_declared_divergence(tmp_path, cli, engines_toml):
    path = tmp_path / "outcomes.toml"
    path.write_text(outcomes_text(engines_toml))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress", "--executor", "serial"])
    assert code == 0, err
    assert "unexpected outcome: s/ct: tracked, expected not_tracking" in err.splitlines(), err
    assert "warning" not in err, err  # gamma_fraction 3.0 is declared "diverged"


def test_a_declared_divergence_gets_no_gamma_warning_and_an_undeclared_one_names_its_grid_point(engines_toml):
    declared = parse(outcomes_text(engines_toml), source="outcomes.toml")
    assert gamma_warnings(declared.cases(), declared.plants(), declared.controllers) == []
    undeclared = parse(outcomes_text(engines_toml, mf_expect=""), source="outcomes.toml")
    lines = gamma_warnings(undeclared.cases(), undeclared.plants(), undeclared.controllers)
    assert len(lines) == 1 and lines[0].startswith("s/mf gamma_fraction=3.0: gamma = "), lines
    assert "exceeds the stability bound" in lines[0] and "linearised at the target" in lines[0], lines


def test_expect_is_not_part_of_the_case_ids(engines_toml):
    with_expect = parse(outcomes_text(engines_toml), source="a.toml")
    without = parse(outcomes_text(engines_toml, ct_expect="", mf_expect=""), source="b.toml")
    assert [c.case_id for c in with_expect.cases()] == [c.case_id for c in without.cases()]
    assert with_expect.experiment_id() == without.experiment_id()
    assert all("expect" not in json.dumps(c.to_dict()) for c in with_expect.cases())


@pytest.mark.parametrize(
    "mf_expect, fragment",
    [
        ('expect = "works"', 'expect = \'works\'; give one of "tracked", "not_tracking", "diverged", "mixed"'),
        ("expect = []", "give one of"),
        ('expect = [{ when = { gamma = 3.0 }, outcome = "diverged" }]', "expect[0].when.gamma: not a grid key"),
        (
            'expect = [{ when = { gamma_fraction = 0.3 }, outcome = "diverged" }]',
            "expect[0].when.gamma_fraction = 0.3 is none of the values it takes (0.5, 3.0)",
        ),
        ('expect = [{ when = { scenario = "t" }, outcome = "diverged" }]', "expect[0].when.scenario = 't' is none"),
        ('expect = [{ outcome = "fine" }]', "expect[0].outcome = 'fine'; give one of"),
        ("expect = [{ when = { gamma_fraction = 3.0 } }]", "expect[0].outcome = None; give one of"),
        ('expect = [{ outcome = "tracked", if = 1 }]', "unknown key expect[0].if; valid keys: when, outcome"),
        ('expect = ["tracked"]', "expect[0] = 'tracked'; give a table"),
        ("expect = 1", "controller[1].expect = 1 should be string/array"),
    ],
)
def test_a_wrong_expect_is_a_one_line_error_naming_the_file_and_controller(engines_toml, mf_expect, fragment):
    with pytest.raises(ExperimentError) as info:
        parse(outcomes_text(engines_toml, mf_expect=mf_expect), source="outcomes.toml")
    message = str(info.value)
    assert message.startswith("outcomes.toml: controller[1]") and fragment in message and "\n" not in message, message
    if "should be" not in message:
        assert message.startswith("outcomes.toml: controller[1] (mf): "), message


def test_the_first_matching_entry_decides():
    expect = [
        {"when": {"scenario": "a", "gamma_fraction": 0.1}, "outcome": "diverged"},
        {"when": {"gamma_fraction": 0.1}, "outcome": "not_tracking"},
        {"outcome": "tracked"},
    ]
    assert expected_outcome(expect, "a", {"gamma_fraction": 0.1}) == "diverged"
    assert expected_outcome(expect, "b", {"gamma_fraction": 0.1}) == "not_tracking"
    assert expected_outcome(expect, "b", {"gamma_fraction": 0.5}) == "tracked"
    assert expected_outcome(expect[:2], "b", {"gamma_fraction": 0.5}) == ""
    assert expected_outcome("diverged", "b", {}) == "diverged" and expected_outcome(None, "b", {}) == ""
    assert expectations([{"label": "x", "expect": "tracked"}, {"label": "y"}]) == {"x": "tracked"}


# ---- gamma warnings at the target


def test_the_gamma_warning_uses_the_target_not_q0(engines_toml):
    # pendulum3, kp 25, kd 10, finite differences: the loop linearised hanging (q = 0) is stable from gamma = 2.85,
    # linearised at [0.5, 0, 0] from 3.06; gamma = 2.95 lies between
    text = """
[experiment]
name = "edge"
engines = {engines}

[[scenario]]
name = "{name}"
plant = "pendulum3"
q0 = {q0}
target = {target}
duration = 1.0

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma = 2.95 }}
"""
    plant = plants.get("pendulum3")
    up, down = [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]
    for name, q0, target, warns in (("to_up", down, up, True), ("to_down", up, down, False)):
        experiment = parse(text.format(engines=engines_toml, name=name, q0=q0, target=target), source="edge.toml")
        lines = gamma_warnings(experiment.cases(), experiment.plants(), experiment.controllers)
        assert bool(lines) == warns, (name, lines)
    loop = controllers.closed_loop(plant, 1e-3, kp=25.0, kd=10.0, estimator="finite_difference", q=up, dt=1e-3)
    rho = loop.spectral_radius(2.95)
    assert (
        rho
        > 1
        > controllers.closed_loop(
            plant, 1e-3, kp=25.0, kd=10.0, estimator="finite_difference", q=down, dt=1e-3
        ).spectral_radius(2.95)
    )
    experiment = parse(text.format(engines=engines_toml, name="to_up", q0=down, target=up), source="edge.toml")
    (line,) = gamma_warnings(experiment.cases(), experiment.plants(), experiment.controllers)
    assert line.startswith("to_up/mf: gamma = 2.95 is below the stable range: the closed loop linearised at the target")
    assert f"spectral radius {rho:.6g} per tick" in line and f"grows by {math.log(rho) / 1e-3:.3g}/s" in line, line
