"""How the runner groups cases into batches (harness.run.runner.make_batches), and a batched sweep's results against
the same sweep run one case at a time."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from harness.engines.table import auto_batch_limit
from harness.run.runner import AUTO_MIN_BATCH, MAX_BATCH, CaseTask, make_batches, run_experiment
from harness.spec.experiment import parse

SWEEP = """
[experiment]
name = "batches"
engines = ["mujoco", "dart"]

[[scenario]]
name = "free"
plant = "pendulum2"
target = [0.3, 0.0]
duration = {duration}

[[scenario]]
name = "pinned"
plant = "fourbar"
target = [0.6, 0.0, 0.0]
duration = {duration}

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [{fractions}] }}
scenarios = ["free"]

[[controller]]
label = "ct"
type = "computed_torque"
params = {{ kp = 25.0, kd = 10.0 }}
scenarios = ["free"]

[[controller]]
label = "cmf"
type = "constrained_model_free"
params = {{ kp = 25.0, kd = 10.0, rho = 50.0 }}
grid = {{ gamma_fraction = [0.3, 0.5, 0.7, 0.9] }}
scenarios = ["pinned"]
"""


def _experiment(points: int = 6, duration: float = 0.2):
    fractions = ", ".join(f"{0.2 + 0.6 * i / max(1, points - 1):.4f}" for i in range(points))
    return parse(SWEEP.format(duration=duration, fractions=fractions), source="batches.toml")


def _tasks(experiment) -> list[CaseTask]:
    plants = experiment.plants()
    return [CaseTask(case, plants[case.scenario.name], "/nowhere") for case in experiment.cases()]


def _labels(batch) -> list[tuple[str, str]]:
    return [(task.case.engine, task.case.controller.label) for task in batch.tasks]


def test_auto_batches_the_vectorised_cases_of_one_plant_and_engine():
    tasks = _tasks(_experiment())
    batches = make_batches(tasks, "auto", workers=1)
    assert sorted(b.size for b in batches) == [4, 4, 7, 7]  # constrained plants batch too (AUTO_MIN_BATCH's note)
    for batch in batches:
        assert len({engine for engine, _ in _labels(batch)}) == 1
        assert len({task.case.scenario.name for task in batch.tasks}) == 1
        # model-free and computed torque of one engine together; the constrained cases of one engine together
        assert {label for _, label in _labels(batch)} == ({"cmf"} if batch.size == 4 else {"mf", "ct"})
    # every case exactly once, and the batches start in the file's order
    assert sorted(t.case.case_id for b in batches for t in b.tasks) == sorted(t.case.case_id for t in tasks)
    firsts = [tasks.index(b.tasks[0]) for b in batches]
    assert firsts == sorted(firsts)


def test_auto_leaves_small_groups_alone_and_splits_large_ones_over_the_workers():
    assert AUTO_MIN_BATCH == 2  # a batch of 2 already pays (harness.run.batching.AUTO_MIN_BATCH)
    one_each = [task for task in _tasks(_experiment()) if task.case.controller.label == "ct"]  # 1 per engine
    assert [b.size for b in make_batches(one_each, "auto", workers=1)] == [1, 1]
    pairs: list[CaseTask] = []
    for task in _tasks(_experiment()):
        if task.case.controller.label == "cmf" and sum(t.case.engine == task.case.engine for t in pairs) < 2:
            pairs.append(task)  # the first 2 constrained cases of each engine
    assert [b.size for b in make_batches(pairs, "auto", workers=1)] == [2, 2]
    tasks = _tasks(_experiment(points=MAX_BATCH + 30))
    one = make_batches(tasks, "auto", workers=1)
    sizes = {
        engine: sorted(b.size for b in one if b.size > 1 and b.tasks[0].case.engine == engine)
        for engine in ("mujoco", "dart")
    }
    assert sizes["mujoco"] == [4, 47, 48]  # 95: two near-equal parts of at most MAX_BATCH = 64
    assert sizes["dart"] == [4, 15, 16, 16, 16, 16, 16]  # 95 in parts of at most DART's own 16 (its calls slow past it)
    two = make_batches(tasks, "auto", workers=2)
    assert max(b.size for b in two) <= MAX_BATCH


def test_explicit_sizes():
    tasks = _tasks(_experiment())
    assert all(b.size == 1 for b in make_batches(tasks, 1))
    three = make_batches(tasks, 3)  # every compatible case, constrained ones and all, at most 3 a batch
    assert max(b.size for b in three) == 3 and sum(b.size for b in three) == len(tasks)
    for batch in three:
        assert len({(t.case.engine, t.case.scenario.name) for t in batch.tasks}) == 1


@pytest.mark.engines
def test_a_batched_sweep_stores_what_the_one_case_at_a_time_sweep_stores(tmp_path):
    """cases.parquet is a function of the specs and seeds: identical whatever the batching; each case.json says
    which loop ran it."""
    experiment = _experiment(points=5, duration=0.3)
    tables = {}
    for batch in ("auto", 1):
        out = tmp_path / str(batch)
        run_experiment(experiment, out, executor="serial", progress=False, report=False, batch=batch)
        tables[batch] = pd.read_parquet(out / "cases.parquet").sort_values("case_id").reset_index(drop=True)
        for case_id, controller in zip(tables[batch]["case_id"], tables[batch]["controller"]):
            loop = json.loads((out / "cases" / case_id / "case.json").read_text())["settings"]["loop"]["batch"]
            size = (4 if controller == "cmf" else 6) if batch == "auto" else 1
            assert (loop["size"], loop["path"]) == ((size, "vectorised") if size > 1 else (1, "per-case")), loop
    pd.testing.assert_frame_equal(tables["auto"], tables[1])
    for case_id in tables[1]["case_id"]:
        a, b = (
            pd.read_parquet(tmp_path / str(batch) / "cases" / case_id / "trajectory.parquet") for batch in ("auto", 1)
        )
        pd.testing.assert_frame_equal(a, b)


def test_the_engines_own_batch_limits():
    assert auto_batch_limit("mujoco", MAX_BATCH) == MAX_BATCH
    assert [auto_batch_limit(e, MAX_BATCH) for e in ("dart", "drake", "pybullet")] == [16, 16, 16]
    assert auto_batch_limit("dart", 8) == 8  # never above the caller's
    assert auto_batch_limit("someone_elses_engine", MAX_BATCH) == MAX_BATCH
