"""Fault isolation: diverging, raising, unsupported and crashing cases never stop a sweep; each is stored
with its status and message, and the CLI's exit code tells a broken case from a finding.

The raising / crashing controller is ``FaultyPD`` (conftest.py), registered for one test; the process
executor forks, so its workers see it.
"""

from __future__ import annotations

import faulthandler
import json
import os
import signal
import time

import pandas as pd
import pytest

from harness.engines import engine_names, get_engine_class
from harness.run.executors import ProcessExecutor
from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

FAULTS = """
[experiment]
name = "faults"
engines = {engines}

[[scenario]]
name = "s"
plant = "pendulum1"
target = [0.3]
duration = {duration}

[[controller]]
label = "faulty"
type = "test_faulty"
params = {{ kp = 5.0, kd = 1.0, mode = "{mode}" }}
grid = {{ fail = {fail} }}

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [0.5, 3.0] }}
"""

CRASH_MESSAGE = "worker process crashed"


def _experiment(engines_toml, mode="raise", fail="[0.0, 1.0]", duration=0.3):
    return parse(FAULTS.format(engines=engines_toml, mode=mode, fail=fail, duration=duration), source="faults.toml")


def _status(cases: pd.DataFrame, controller: str, point: dict) -> set[str]:
    rows = cases[(cases["controller"] == controller) & (cases["grid_point"] == json.dumps(point))]
    assert len(rows) == len(engine_names(builtin_only=True)), rows  # one per engine of engines_toml
    return set(rows["status"])


# batch: "auto" runs the faulty (not vectorised) cases alone and the two model-free ones of an engine in one batch
# (AUTO_MIN_BATCH = 2), which the faulty cases never touch; 4 puts the four cases of an engine in one batch, which
# the raise or crash of the faulty case ends: its cases are then rerun one by one, so only the culprit keeps its
# error
BATCHES = ["auto", 4]


@pytest.mark.parametrize("batch", BATCHES)
def test_raising_and_diverging_cases_are_isolated(tmp_path, engines_toml, faulty_controller, batch):
    experiment = _experiment(engines_toml)
    summary = run_experiment(
        experiment, tmp_path, executor="process", workers=2, progress=False, report=False, batch=batch
    )
    engines = len(experiment.engines)
    assert summary.statuses == {"ok": 2 * engines, "diverged": engines, "error": engines}
    cases = pd.read_parquet(tmp_path / "cases.parquet")
    assert len(cases) == 4 * engines and set(cases["case_id"]) == {c.case_id for c in experiment.cases()}
    assert _status(cases, "faulty", {"fail": 0.0}) == {"ok"}
    assert _status(cases, "faulty", {"fail": 1.0}) == {"error"}
    assert _status(cases, "mf", {"gamma_fraction": 0.5}) == {"ok"}
    assert _status(cases, "mf", {"gamma_fraction": 3.0}) == {"diverged"}
    errors = cases[cases["status"] == "error"]
    assert set(errors["message"]) == {"RuntimeError: test_faulty raises for fail=1"}
    for case_id in errors["case_id"]:
        record = json.loads((tmp_path / "cases" / case_id / "case.json").read_text())
        assert "Traceback" in record["traceback"] and "test_faulty raises" in record["traceback"]
    diverged = cases[cases["status"] == "diverged"]
    assert diverged["message"].str.contains("runaway state").all()
    assert (diverged["status_time"] > 0).all() and (diverged["duration_run"] < 0.3).all()
    verdicts = pd.read_parquet(tmp_path / "verdicts.parquet")
    nobody = verdicts[verdicts["reasons"].str.contains("fewer than two engines have a comparable result")]
    assert len(nobody) == 1 and (nobody["verdict"] == "unknown").all() and nobody["engine_independent"].isna().all()
    assert "dart=error" in nobody["reasons"].iloc[0]
    # every engine diverged: compared all the same (before: "engine-independent" without any comparison)
    diverged_group = verdicts[verdicts["statuses"].str.count("=diverged") == engines]
    assert len(diverged_group) == 1 and diverged_group["engine_independent"].all()
    assert diverged_group["reasons"].iloc[0].startswith("every engine diverged, within 0 s")
    assert len(summary.failures) == engines and all("test_faulty raises" in f for f in summary.failures)
    _check_reruns(tmp_path, cases, batch, "its batch: RuntimeError: test_faulty raises for fail=1")


def _check_reruns(out, cases, batch, why: str) -> None:
    """With batch = 4 every case that ran was rerun alone after its batch failed, and says so; with auto none (the
    faulty cases ran alone, the model-free pair of each engine in its own batch)."""
    for case_id, status, controller in zip(cases["case_id"], cases["status"], cases["controller"]):
        record = json.loads((out / "cases" / case_id / "case.json").read_text())
        if status == "error":
            continue
        loop = record["settings"]["loop"]["batch"]
        if batch == 4:
            assert loop["size"] == 1 and loop["path"] == "per-case", loop
            assert loop["rerun_after"].startswith(why), loop
        else:
            alone = controller == "faulty"
            assert (loop["size"], loop["path"]) == ((1, "per-case") if alone else (2, "vectorised")), loop
            assert "rerun_after" not in loop, loop


def test_cli_exit_code_is_0_when_cases_only_diverge(tmp_path, cli, engines_toml, faulty_controller):
    path = tmp_path / "diverge.toml"
    path.write_text(FAULTS.format(engines=engines_toml, mode="raise", fail="[0.0]", duration=0.3))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress"])
    assert code == 0, err
    engines = len(engine_names(builtin_only=True))  # those of engines_toml
    assert f"diverged {engines}" in out and f"ok {2 * engines}" in out
    assert "warning" in err and "exceeds the stability bound" in err  # gamma_fraction 3.0


def test_cli_exit_code_is_1_when_a_case_errors(tmp_path, cli, engines_toml, faulty_controller):
    path = tmp_path / "errors.toml"
    path.write_text(FAULTS.format(engines=engines_toml, mode="raise", fail="[1.0]", duration=0.3))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress"])
    assert "failed: s/faulty/" in err and f"error {len(engine_names(builtin_only=True))}" in out
    assert code == 1


UNSUPPORTED = """
[experiment]
name = "integrators"
engines = {engines}

[[scenario]]
name = "rk4"
plant = "pendulum1"
target = [0.3]
duration = 0.2
engine_settings = {{ integrator = "rk4" }}

[[controller]]
label = "ct"
type = "computed_torque"
params = {{ kp = 25.0, kd = 10.0 }}
"""


def test_unsupported_feature_is_its_own_status(tmp_path, cli, engines_toml):
    engines = json.loads(engines_toml)
    offers = {e: "rk4" in get_engine_class(e).integrators for e in engines}
    if all(offers.values()) or not any(offers.values()):
        pytest.skip(f"needs engines with and without the rk4 integrator: {offers}")
    path = tmp_path / "rk4.toml"
    path.write_text(UNSUPPORTED.format(engines=engines_toml))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress", "--executor", "serial"])
    assert code == 0, err  # an unsupported case is a finding about the engine, not a broken run
    cases = pd.read_parquet(tmp_path / "out" / "cases.parquet").set_index("engine")
    for engine, has_it in offers.items():
        assert cases.loc[engine, "status"] == ("ok" if has_it else "unsupported"), cases.loc[engine, "message"]
        if not has_it:
            assert "rk4" in cases.loc[engine, "message"]
    verdict = pd.read_parquet(tmp_path / "out" / "verdicts.parquet").iloc[0]
    # engines without the integrator are left out; what remains is one engine, so nothing to judge
    assert verdict["verdict"] == "unknown" and "fewer than two engines have a comparable result" in verdict["reasons"]
    assert "unsupported (not compared)" in verdict["reasons"]


@pytest.mark.parametrize("mode", ["exit", "segv"])
@pytest.mark.parametrize("batch", BATCHES)
def test_crashing_worker_is_recorded_and_the_sweep_completes(tmp_path, engines_toml, faulty_controller, mode, batch):
    experiment = _experiment(engines_toml, mode=mode, duration=0.5)
    summary = run_experiment(
        experiment, tmp_path, executor="process", workers=2, progress=False, report=False, batch=batch
    )
    engines = len(experiment.engines)
    assert summary.statuses == {"ok": 2 * engines, "diverged": engines, "error": engines}
    cases = pd.read_parquet(tmp_path / "cases.parquet")
    crashed = cases[cases["status"] == "error"]
    assert set(crashed["grid_point"]) == {json.dumps({"fail": 1.0})}
    assert crashed["message"].str.contains(CRASH_MESSAGE).all(), crashed["message"].tolist()
    for case_id in cases["case_id"]:  # every case stored once, whole
        record = json.loads((tmp_path / "cases" / case_id / "case.json").read_text())
        assert record["status"] == cases.set_index("case_id").loc[case_id, "status"]
        if record["status"] != "error":
            assert (tmp_path / "cases" / case_id / "trajectory.parquet").is_file()
    _check_reruns(tmp_path, cases, batch, f"its batch: {CRASH_MESSAGE}")


def _square_or_crash(x: int) -> int:
    if x == 3:
        faulthandler.disable()  # pytest's handler, inherited by the fork, would dump every stack
        os.kill(os.getpid(), signal.SIGSEGV)
    time.sleep(0.3)
    return x * x


def test_process_executor_reruns_the_cases_in_flight_at_a_crash():
    crashed = []

    def on_crash(task, message):
        crashed.append((task, message))
        return "crashed"

    # 2 workers, 4 tasks handed out at a time: the ones running or queued beside 3 when it kills its
    # worker get BrokenProcessPool and must be rerun, not recorded as crashed
    results = dict(ProcessExecutor(2).run(_square_or_crash, list(range(8)), on_crash))
    assert results == {0: 0, 1: 1, 2: 4, 3: "crashed", 4: 16, 5: 25, 6: 36, 7: 49}
    assert [task for task, _ in crashed] == [3] and CRASH_MESSAGE in crashed[0][1]
