"""Results that reproduce anywhere: case ids that do not depend on the CPU, stored cases that are enough to rerun,
one case builder for run and converge, folders written by 0.1 adopted, and sweeps that grow without rerunning.

The id tests run the expansion in subprocesses under OPENBLAS_CORETYPE=Haswell, SkylakeX and unset: the BLAS kernel
changes the last bits of every value derived from the model (gamma_bound 14.629105916669984 against
14.62910591666999; pendulum3's normalised URDF differs between the Prescott and Haswell kernels), and none of that
may reach an id.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import plants
from harness.converge.study import case_from_dict, resolve_case
from harness.replay import ReplayError, replay
from harness.results.store import CASE_RECORD, RunFolder, StoreError
from harness.run.runner import run_experiment
from harness.spec.cases import CaseSpec, digest
from harness.spec.experiment import load, parse
from plants.builtin import example_robot_data_dir

BUILTIN = ("paper", "quick", "kinova")
#: (cases, digest of the sorted case ids) of the built-in experiments under id scheme 2, on every engine: a change
#: here is a change of every stored result's name (say so in the CHANGELOG, and bump ID_SCHEME if the meaning changed).
IDS = {"paper": (48, "7d555c852361df13"), "quick": (8, "e41fca2ad01647a5"), "kinova": (12, "79d4fefb0d8a4e7b")}

_IDS_SCRIPT = """
import json
from harness.spec.experiment import load
print(json.dumps({name: sorted(c.case_id for c in load(name).cases()) for name in %r}))
"""


def _ids_under(coretype: str | None) -> dict[str, list[str]]:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    if coretype is not None:
        env["OPENBLAS_CORETYPE"] = coretype
    done = subprocess.run(
        [sys.executable, "-c", _IDS_SCRIPT % (BUILTIN,)], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_case_ids_do_not_depend_on_the_blas_kernel():
    found = {kernel: _ids_under(kernel) for kernel in ("Haswell", "SkylakeX", None)}
    assert found["Haswell"] == found["SkylakeX"] == found[None]
    here = {name: sorted(c.case_id for c in load(name).cases()) for name in BUILTIN}
    assert here == found[None]
    assert {name: (len(set(ids)), digest(ids)) for name, ids in here.items()} == IDS


def test_derived_values_are_recorded_but_not_hashed():
    paper = load("paper")
    model_free = [c for c in paper.cases() if c.controller.label == "model_free"][0]
    assert model_free.controller.declared["gamma_fraction"] in (0.1, 0.25, 0.5, 0.75)
    assert "gamma_fraction" not in model_free.controller.params and model_free.controller.params["gamma"] > 0
    identity = model_free.identity_dict()
    assert identity["controller"]["params"] == model_free.controller.declared
    assert "gamma" not in identity["controller"]["params"]
    # the fourbar's start is projected onto its pin: the projection is stored, the declared start is hashed
    fourbar = [c for c in paper.cases() if c.scenario.name == "fourbar"][0]
    assert fourbar.scenario.declared_target and fourbar.scenario.declared_target != fourbar.scenario.target
    assert fourbar.identity_dict()["scenario"]["target"] == list(fourbar.scenario.declared_target)
    again = CaseSpec.from_dict(json.loads(json.dumps(fourbar.to_dict())))
    assert again == fourbar and again.case_id == fourbar.case_id


def test_a_changed_last_bit_of_a_derived_value_keeps_the_id():
    case = [c for c in load("paper").cases() if c.controller.label == "model_free"][0]
    data = case.to_dict()
    data["controller"]["params"]["gamma"] = float(np.nextafter(data["controller"]["params"]["gamma"], 0.0))
    nudged = CaseSpec.from_dict(data)
    assert nudged.controller.params != case.controller.params and nudged.case_id == case.case_id


def test_a_declared_change_changes_the_id():
    case = [c for c in load("paper").cases() if c.controller.label == "model_free"][0]
    data = case.to_dict()
    data["controller"]["declared"]["gamma_fraction"] = 0.3
    assert CaseSpec.from_dict(data).case_id != case.case_id


# ---- one case builder: converge resolves u0 as run does


def test_converge_and_run_resolve_u0_at_the_cases_own_q0():
    q0, target = [0.4, -0.2, 0.3], [0.5, 0.0, 0.0]
    params = {"kp": 25.0, "kd": 10.0, "gamma_fraction": 0.5, "u0": "gravity"}
    converge_case = case_from_dict(
        {"plant": "pendulum3", "q0": q0, "target": target, "controller": {"type": "model_free", "params": params}}
    )
    text = f"""
[experiment]
name = "u0"
engines = ["mujoco"]
[[scenario]]
name = "s"
plant = "pendulum3"
q0 = {q0}
target = {target}
duration = 1.0
[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma_fraction = 0.5, u0 = "gravity" }}
"""
    run_case = parse(text, source="u0.toml").cases()[0]
    gravity = plants.get("pendulum3").reference().gravity(np.array(q0)).tolist()
    assert run_case.controller.params["u0"] == gravity == converge_case.spec.controller.params["u0"]
    assert gravity[0] > 4.0  # g(q0) = (5.01, 1.47, 0.59), not g(plant.q0) = 0
    assert run_case.controller.params["gamma"] == converge_case.spec.controller.params["gamma"]


# ---- a stored case is enough to rerun it


def _robot_experiment(engines: list[str], grid: str = "[0.25, 0.5]") -> str:
    robots = example_robot_data_dir() / "example-robot-data" / "robots"
    urdf = robots / "kinova_description" / "robots" / "kinova.urdf"
    return textwrap.dedent(
        f"""
        [experiment]
        name = "robot"
        engines = {json.dumps(engines)}
        [[scenario]]
        name = "arm"
        urdf = "{urdf}"
        package_dirs = ["{example_robot_data_dir()}"]
        q0 = [0.1, 2.9, 1.3, -2.07, 1.4, 0.0]
        target = [0.2, 2.9, 1.3, -2.07, 1.4, 0.0]
        duration = 0.2
        [[controller]]
        label = "mf"
        type = "model_free"
        params = {{ kp = 25.0, kd = 10.0, gamma_shape = "inertia", u0 = "gravity" }}
        grid = {{ gamma_fraction = {grid} }}
        """
    )


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory):
    import harness

    folder = tmp_path_factory.mktemp("robot")
    experiment = parse(_robot_experiment(harness.engine_names(builtin_only=True)), source="robot.toml")
    summary = run_experiment(experiment, folder / "out", progress=False, report=False)
    return experiment, summary


def test_replay_of_every_stored_robot_case_is_bit_identical(robot_run):
    experiment, summary = robot_run
    assert summary.statuses == {"ok": summary.cases} and summary.cases == 2 * len(experiment.engines)
    stored = RunFolder(summary.out_dir).stored_case_ids()
    assert sorted(stored) == sorted(c.case_id for c in experiment.cases())
    for case_id in stored:
        record = json.loads((summary.out_dir / "cases" / case_id / CASE_RECORD).read_text())
        source = record["spec"]["scenario"]["plant_source"]
        assert source["package_dirs"] == [str(example_robot_data_dir().resolve())]
        assert record["spec"]["controller"]["declared"]["u0"] == "gravity"
        result = replay(summary.out_dir / "cases" / case_id)
        assert result.identical, result.describe()
        assert result.rows > 0 and result.max_abs_difference == 0.0


def test_converge_runs_on_a_stored_robot_case(robot_run):
    _, summary = robot_run
    case_id = RunFolder(summary.out_dir).stored_case_ids()[0]
    case = resolve_case(summary.out_dir / "cases" / case_id)
    assert case.plant.n == 6 and case.plant.package_dirs == (example_robot_data_dir().resolve(),)


def test_replay_notices_a_changed_trajectory_and_a_changed_plant(robot_run, tmp_path):
    import shutil

    _, summary = robot_run
    case_id = RunFolder(summary.out_dir).stored_case_ids()[0]
    copy = tmp_path / "out"
    shutil.copytree(summary.out_dir, copy)
    record_path = copy / "cases" / case_id / CASE_RECORD
    record = json.loads(record_path.read_text())
    record["spec"]["controller"]["params"]["kp"] = 26.0  # the run is no longer the stored one
    record_path.write_text(json.dumps(record))
    result = replay(copy / "cases" / case_id)
    assert not result.identical and result.max_abs_difference > 0
    record["spec"]["scenario"]["plant_digest"] = "0" * 16
    record_path.write_text(json.dumps(record))
    with pytest.raises(ReplayError, match="not the model this case ran"):
        replay(copy / "cases" / case_id)
    with pytest.raises(ReplayError, match="not a stored case"):
        replay(tmp_path)


def test_the_replay_command_exits_1_when_a_case_does_not_reproduce(robot_run, tmp_path, capsys):
    import shutil

    from harness.cli import main

    _, summary = robot_run
    case_id = RunFolder(summary.out_dir).stored_case_ids()[0]
    with pytest.raises(SystemExit) as done:
        main(["replay", str(summary.out_dir / "cases" / case_id)])
    assert done.value.code in (0, None) and "bit-identical" in capsys.readouterr().out
    copy = tmp_path / "out"
    shutil.copytree(summary.out_dir, copy)
    record_path = copy / "cases" / case_id / CASE_RECORD
    record = json.loads(record_path.read_text())
    record["spec"]["controller"]["params"]["kd"] = 11.0
    record_path.write_text(json.dumps(record))
    with pytest.raises(SystemExit) as done:
        main(["replay", str(copy / "cases" / case_id)])
    assert done.value.code == 1 and "NOT identical" in capsys.readouterr().out


# ---- growing a sweep, and folders of 0.1


def test_an_extended_sweep_runs_only_its_new_cases(tmp_path):
    out = tmp_path / "out"
    first = run_experiment(parse(_robot_experiment(["mujoco"]), source="r.toml"), out, progress=False, report=False)
    assert first.ran == 2
    with pytest.raises(StoreError, match="pass --resume"):
        run_experiment(parse(_robot_experiment(["mujoco"], "[0.25, 0.5, 0.75]"), source="r.toml"), out, progress=False)
    grown = parse(_robot_experiment(["mujoco"], "[0.25, 0.5, 0.75]"), source="r.toml")
    second = run_experiment(grown, out, resume=True, progress=False, report=False)
    assert (second.ran, second.skipped, second.retired) == (1, 2, [])
    shrunk = parse(_robot_experiment(["mujoco"], "[0.5, 0.75]"), source="r.toml")
    third = run_experiment(shrunk, out, resume=True, progress=False, report=False)
    assert (third.ran, third.skipped, len(third.retired)) == (0, 2, 1)
    import pandas as pd

    table = pd.read_parquet(out / "cases.parquet")
    assert sorted(table["case_id"]) == sorted(c.case_id for c in shrunk.cases())
    assert (out / "retired" / third.retired[0] / CASE_RECORD).is_file()
    assert sorted(RunFolder(out).stored_case_ids()) == sorted(table["case_id"])


def test_a_folder_written_by_0_1_is_adopted_without_rerunning(tmp_path):
    from harness.spec.experiment import legacy_plant_digest

    experiment = parse(_robot_experiment(["mujoco", "dart"]), source="r.toml")
    out = tmp_path / "out"
    run_experiment(experiment, out, progress=False, report=False)
    # turn the folder into what 0.1 wrote: cases under their scheme-1 ids, specs without the new keys
    folder = RunFolder(out)
    legacy = legacy_plant_digest(experiment.plants()["arm"])
    for case in experiment.cases():
        old_case, old_group = case.legacy_ids(legacy)
        record = folder.load_record(case.case_id)
        spec = case.to_dict()
        for key in ("declared", "plant_source"):
            spec["scenario"].pop(key, None)
        spec["controller"].pop("declared", None)
        (out / "cases" / case.case_id).rename(out / "cases" / old_case)
        folder.write_json(f"cases/{old_case}/{CASE_RECORD}", {**record, "case_id": old_case, "group_id": old_group})
    info = folder.experiment_info()
    info.pop("id_scheme")
    info["experiment_id"] = experiment.legacy_experiment_id()
    folder.write_experiment(info)
    again = run_experiment(experiment, out, resume=True, progress=False, report=False)
    assert (again.ran, again.skipped) == (0, len(experiment.cases()))
    assert sorted(folder.stored_case_ids()) == sorted(c.case_id for c in experiment.cases())


def test_a_run_into_a_folder_in_use_is_refused(tmp_path):
    out = tmp_path / "out"
    folder = RunFolder(out)
    folder.check_usable()
    with folder.lock():
        with pytest.raises(StoreError, match="in use"):
            run_experiment(parse(_robot_experiment(["mujoco"]), source="r.toml"), out, progress=False, report=False)
    assert not (out / "cases").exists()


def test_force_leaves_no_stale_table(tmp_path):
    import pandas as pd

    out = tmp_path / "out"
    run_experiment(parse(_robot_experiment(["mujoco", "dart"]), source="r.toml"), out, progress=False)
    assert len(pd.read_csv(out / "tables" / "verdicts.csv")) == 2
    narrowed = parse(_robot_experiment(["mujoco", "dart"], "[0.5]"), source="r.toml")
    run_experiment(narrowed, out, force=True, progress=False)
    assert len(pd.read_csv(out / "tables" / "verdicts.csv")) == len(pd.read_parquet(out / "verdicts.parquet")) == 1
    assert len(RunFolder(out).stored_case_ids()) == 2
