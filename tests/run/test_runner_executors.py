"""The serial, process and dask executors give bit-identical results: every case is a pure function of its
spec and seed (the harness draws the sensor noise from the seed), wherever it runs and whatever batch it runs in.
The reference is the serial executor one case at a time; every executor then runs the same sweep in batches of
two (the two seeds of an engine in lock-step).

The sweep has sensor noise (1e-4 rad, seeds 0 and 1) so that a seed mix-up between workers would show.
The dask executor starts a local cluster of 2 worker processes (about 3 s).
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

SWEEP = """
[experiment]
name = "executors"
engines = {engines}
seeds = [0, 1]

[[scenario]]
name = "s"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.5
noise_std = 1e-4

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma_fraction = 0.5, estimator = "finite_difference" }}
"""

EXECUTORS = ("serial", "process", "dask")
#: the serial executor, one case at a time (``--batch 1``)
REFERENCE = "serial-unbatched"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, engines_toml):
    pytest.importorskip("distributed", reason="the dask executor needs `distributed`")
    experiment = parse(SWEEP.format(engines=engines_toml), source="executors.toml")
    out = {}
    for name, batch in ((REFERENCE, 1), *((executor, 2) for executor in EXECUTORS)):
        folder = tmp_path_factory.mktemp(name)
        summary = run_experiment(
            experiment, folder, executor=name.split("-")[0], workers=2, progress=False, report=False, batch=batch
        )
        assert summary.statuses == {"ok": 2 * len(experiment.engines)}, (name, summary.failures)
        for record in (folder / "cases").glob("*/case.json"):
            assert json.loads(record.read_text())["settings"]["loop"]["batch"]["size"] == batch, (name, record)
        out[name] = folder
    return out


@pytest.mark.parametrize("executor", EXECUTORS)
def test_cases_table_is_identical(runs, executor):
    for table in ("cases.parquet", "verdicts.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(runs[executor] / table), pd.read_parquet(runs[REFERENCE] / table))


@pytest.mark.parametrize("executor", EXECUTORS)
def test_trajectories_are_bit_identical(runs, executor, engines_toml):
    case_ids = pd.read_parquet(runs[REFERENCE] / "cases.parquet")["case_id"]
    assert len(case_ids) == 2 * len(json.loads(engines_toml))
    for case_id in case_ids:
        a = pd.read_parquet(runs[REFERENCE] / "cases" / case_id / "trajectory.parquet")
        b = pd.read_parquet(runs[executor] / "cases" / case_id / "trajectory.parquet")
        for column in ("t", "q", "qd", "tau_cmd", "tau"):
            assert np.array_equal(a[column].to_numpy(), b[column].to_numpy(), equal_nan=True), (case_id, column)


def test_seeds_differ(runs):
    """The two seeds give different noise, so the identity above is not vacuous."""
    cases = pd.read_parquet(runs[REFERENCE] / "cases.parquet")
    for engine, rows in cases.groupby("engine"):
        q = [
            pd.read_parquet(runs[REFERENCE] / "cases" / c / "trajectory.parquet")["q"].to_numpy()
            for c in rows["case_id"]
        ]
        assert len(q) == 2 and not np.array_equal(q[0], q[1]), engine
