"""Noise-free cases that differ only in the seed run once (issue 23): the seed only seeds the sensor noise, so with
noise_std = 0 every seed's case is the same run. The first seed's case runs, keeps its id, and its cases.parquet row
lists the other seeds in ``duplicate_seeds``; ``[experiment] repeat_noise_free_seeds = true`` runs them all (and
shows the runs bit-identical). An experiment without such duplicates (the paper's) writes the table it always did.

The runs are 0.2 s of pendulum2 on MuJoCo and DART, serial, without a report: about a second each.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from harness.results.store import CASES_TABLE, RunFolder
from harness.run.experiment import run_experiment
from harness.spec.cases import split_noise_free_duplicates
from harness.spec.experiment import ExperimentError, load, parse

pytestmark = pytest.mark.engines

ENGINES = ["dart", "mujoco"]
SEEDS = [3, 1, 2]  # not sorted: the first declared seed is the one that runs
TEXT = f"""
[experiment]
name = "seeds"
engines = {json.dumps(ENGINES)}
seeds = {SEEDS}

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.2
noise_std = [0.0, 1e-4]

[[controller]]
label = "pd"
type = "computed_torque"
params = {{ kp = 25.0, kd = 10.0 }}
"""
REPEAT = TEXT.replace(f"seeds = {SEEDS}\n", f"seeds = {SEEDS}\nrepeat_noise_free_seeds = true\n")


def _experiment(text: str = TEXT):
    return parse(text, source="seeds.toml")


def _cases_table(out) -> pd.DataFrame:
    return RunFolder(out).read_table(CASES_TABLE)


@pytest.fixture(scope="module")
def once(tmp_path_factory):
    """The default: the noise-free case runs for seed 3 only."""
    out = tmp_path_factory.mktemp("once")
    summary = run_experiment(_experiment(), out, executor="serial", report=False, progress=False)
    return summary, _cases_table(out)


@pytest.fixture(scope="module")
def every_seed(tmp_path_factory):
    """repeat_noise_free_seeds = true: every seed's case runs."""
    out = tmp_path_factory.mktemp("every")
    summary = run_experiment(_experiment(REPEAT), out, executor="serial", report=False, progress=False)
    return summary, out


def test_the_first_seed_of_each_noise_free_case_is_kept_with_its_id():
    cases = _experiment().cases()
    assert len(cases) == 2 * len(SEEDS) * len(ENGINES)  # noise_std x seeds x engines
    kept, duplicates = split_noise_free_duplicates(cases)
    noise_free = [c for c in kept if c.scenario.noise_std == 0]
    assert [c.seed for c in noise_free] == [SEEDS[0]] * len(ENGINES)
    assert len([c for c in kept if c.scenario.noise_std > 0]) == len(SEEDS) * len(ENGINES)
    ids = [c.case_id for c in cases]
    positions = [ids.index(c.case_id) for c in kept]
    assert positions == sorted(positions)  # the kept cases are the experiment's own, ids and order unchanged
    assert set(duplicates) == {c.case_id for c in noise_free}
    for case_id, same in duplicates.items():
        assert [c.seed for c in same] == SEEDS[1:]
        head = next(c for c in kept if c.case_id == case_id)
        assert all(c.engine == head.engine and c.scenario == head.scenario for c in same)


def test_the_key_leaves_the_experiment_and_its_cases_alone():
    """Same experiment id and cases either way: a folder run with one setting resumes with the other."""
    assert _experiment().experiment_id() == _experiment(REPEAT).experiment_id()
    assert [c.case_id for c in _experiment().cases()] == [c.case_id for c in _experiment(REPEAT).cases()]


def test_cases_with_noise_are_never_duplicates():
    noisy = _experiment(TEXT.replace("noise_std = [0.0, 1e-4]", "noise_std = 1e-4")).cases()
    kept, duplicates = split_noise_free_duplicates(noisy)
    assert kept == noisy and duplicates == {}


def test_the_paper_has_no_noise_free_duplicate():
    """One seed: nothing to leave out, so its cases.parquet has no duplicate_seeds column (byte-identical)."""
    cases = load("paper").cases()
    assert split_noise_free_duplicates(cases) == (cases, {})


def test_by_default_the_duplicates_are_not_run_and_are_listed(once):
    summary, table = once
    assert summary.duplicates == (len(SEEDS) - 1) * len(ENGINES)
    assert summary.cases == summary.ran == len(table) == (1 + len(SEEDS)) * len(ENGINES)
    assert summary.groups == 1 + len(SEEDS)
    noise_free = table[table["noise_std"] == 0]
    assert set(noise_free["seed"]) == {SEEDS[0]}
    assert list(noise_free["duplicate_seeds"].map(json.loads)) == [SEEDS[1:]] * len(ENGINES)
    assert (table.loc[table["noise_std"] > 0, "duplicate_seeds"] == "[]").all()
    assert "noise-free duplicates" in summary._repr_html_()


def test_the_kept_cases_are_the_runs_of_every_seed(once, every_seed):
    """What makes leaving them out honest: with every seed run, the noise-free trajectories are bit-identical
    across seeds (the noisy ones are not), and the kept case's id and trajectory are the first seed's."""
    _, table = once
    summary, out = every_seed
    folder = RunFolder(out)
    every = _cases_table(out)
    assert summary.duplicates == 0 and "duplicate_seeds" not in every.columns
    assert len(every) == 2 * len(SEEDS) * len(ENGINES)
    for (noise, engine), rows in every.groupby(["noise_std", "engine"]):
        positions = [folder.load_positions(case_id)[1] for case_id in rows["case_id"]]
        same = [np.array_equal(positions[0], q) for q in positions[1:]]
        assert all(same) if noise == 0 else not any(same), (noise, engine)
    kept = table.loc[table["noise_std"] == 0, "case_id"]
    assert set(kept) <= set(every["case_id"])  # the ids of the cases that ran did not change


def test_resume_with_repeat_runs_only_the_duplicates(tmp_path):
    run_experiment(_experiment(), tmp_path, executor="serial", report=False, progress=False)
    summary = run_experiment(
        _experiment(REPEAT), tmp_path, resume=True, executor="serial", report=False, progress=False
    )
    assert summary.ran == (len(SEEDS) - 1) * len(ENGINES) and summary.skipped == (1 + len(SEEDS)) * len(ENGINES)
    assert len(_cases_table(tmp_path)) == 2 * len(SEEDS) * len(ENGINES)


def test_the_key_must_be_a_boolean():
    with pytest.raises(ExperimentError, match="repeat_noise_free_seeds"):
        _experiment(TEXT.replace(f"seeds = {SEEDS}\n", f'seeds = {SEEDS}\nrepeat_noise_free_seeds = "yes"\n'))


def test_the_report_says_how_many_duplicates_were_left_out(once):
    """The report's summary counts the seeds left out and names the key that runs them; with every seed run it
    says nothing of it."""
    from harness.report.render import _summary

    _, table = once
    text = _summary(table, None)
    assert f"{(len(SEEDS) - 1) * len(ENGINES)} noise-free cases were not run" in text
    assert "repeat_noise_free_seeds = true" in text
    assert "noise-free cases were not run" not in _summary(table.assign(duplicate_seeds="[]"), None)
