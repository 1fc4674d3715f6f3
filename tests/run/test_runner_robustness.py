"""Issue 19, robustness of a run: one engine's failure to build stays its own, a timeout of any size, batches
sized so an interrupt loses little and the message after it counts truthfully, a crashing serial run and a run
stuck in C code end in one line, and the one-line errors of the experiment file and the Python API.

Every subprocess here is the real console script; each stop waits for an event (a marker file written by the
case, a process ending), never for a time."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
from stopping import EVENT_DEADLINE, alive, console_script, descendants, wait_until_gone

import controllers
import harness
import plants
from harness.engines import EngineBase, EngineError
from harness.results.store import FINAL_STATUSES
from harness.run.executors import ExecutorError, make_executor
from harness.run.runner import (
    BATCH_WORK_BUDGET_S,
    CaseTask,
    estimated_case_s,
    make_batches,
    model_checks,
    run_experiment,
)
from harness.sim.batch import BatchCase
from harness.sim.loop import LoopError
from harness.spec.experiment import ExperimentError, load, parse

PENDULUM1_URDF = (Path(plants.__file__).parent / "models" / "pendulum1.urdf").read_text()
#: Failure guard (s) for a stopped run to exit; a run stuck in C code is killed STOP_GRACE_S (10 s) after the signal.
EXIT_DEADLINE = 120

#: Controllers for CLI subprocesses (``--import``): one aborts the process, one announces itself in $GATE and
#: then blocks inside C code (a second lock of a default pthread mutex), where no Python signal handler runs.
PLUGIN = """
import ctypes
import os
from pathlib import Path

import controllers
from controllers.pd import PD


class AbortPD(PD):
    def compute(self, measurement):
        if measurement.t >= 0.05:
            os.abort()
        return super().compute(measurement)


class StuckPD(PD):
    def compute(self, measurement):
        if measurement.t >= 0.05:
            marker = Path(os.environ["GATE"]) / f"blocked.{os.getpid()}"
            marker.with_suffix(".tmp").write_text(str(os.getpid()))
            os.replace(marker.with_suffix(".tmp"), marker)
            libc = ctypes.CDLL(None)
            mutex = ctypes.create_string_buffer(64)
            libc.pthread_mutex_init(mutex, None)
            libc.pthread_mutex_lock(mutex)
            libc.pthread_mutex_lock(mutex)
        return super().compute(measurement)


controllers.register_controller("test_abort", AbortPD, overwrite=True)
controllers.register_controller("test_stuck", StuckPD, overwrite=True)
"""

SWEEP = """
[experiment]
name = "robust"
engines = {engines}

[[scenario]]
name = "s"
{plant}
target = [0.3]
duration = {duration}

[[controller]]
label = "pd"
type = "pd"
params = {{ kp = 25.0, kd = 10.0 }}
{more}
"""


def _sweep(tmp_path: Path, engines: list[str], more: str = "", duration: float = 0.2, plant: str = "") -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(
        SWEEP.format(engines=json.dumps(engines), plant=plant or 'plant = "pendulum1"', duration=duration, more=more)
    )
    return path


def _bad_controller(kind: str) -> str:
    return f'[[controller]]\nlabel = "bad"\ntype = "{kind}"\nparams = {{ kp = 25.0, kd = 10.0 }}\n'


def _kept_on_disk(out: Path) -> int:
    """case.json files with a final status (what --resume keeps)."""
    return sum(json.loads(p.read_text()).get("status") in FINAL_STATUSES for p in out.glob("cases/*/case.json"))


# ---- 1. one engine's failure to build stays its own


@pytest.mark.engines
def test_an_engine_that_raises_while_building_marks_only_its_own_cases(tmp_path):
    if "drake" not in harness.engine_names():
        pytest.skip("needs the drake engine (pip install drake)")
    # Drake names the weld of the root link "world_welds_to_base": a URDF joint of that name makes Drake's parser
    # raise a RuntimeError, which aborted the whole run with a traceback
    (tmp_path / "weld.urdf").write_text(PENDULUM1_URDF.replace('name="joint1"', 'name="world_welds_to_base"'))
    experiment = load(_sweep(tmp_path, ["drake", "mujoco", "dart"], plant='urdf = "weld.urdf"'))
    checks = model_checks(experiment.cases(), experiment.plants())  # no longer raises
    assert {engine for _, engine in checks} == {"mujoco", "dart"}
    summary = run_experiment(experiment, tmp_path / "out", executor="serial", progress=False, report=False)
    assert summary.statuses == {"ok": 2, "error": 1}
    (failure,) = summary.failures
    assert "\n" not in failure and "engine 'drake' could not build" in failure and "world_welds_to_base" in failure
    import pandas as pd

    (verdict,) = pd.read_parquet(tmp_path / "out" / "verdicts.parquet").to_dict("records")
    assert verdict["statuses"] == "drake=error,mujoco=ok,dart=ok" or set(verdict["statuses"].split(",")) == {
        "drake=error",
        "mujoco=ok",
        "dart=ok",
    }
    assert verdict["worst_pair"] in ("dart-mujoco", "mujoco-dart")  # the others were compared


def test_a_build_error_of_any_kind_is_an_engine_error_naming_the_engine():
    class Broken(EngineBase):
        name = "broken"
        integrators = ("euler",)

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            raise RuntimeError("no such joint\n  (details)")

        def _write_state(self, q, qd): ...
        def _read_state(self): ...
        def _apply_torque(self, tau): ...
        def _physics_step(self): ...

        @classmethod
        def version(cls):
            return "0"

        def close(self): ...

    with pytest.raises(EngineError) as info:
        Broken(plants.get("pendulum1"))
    assert str(info.value) == "engine 'broken' could not build plant 'pendulum1': RuntimeError: no such joint (details)"


# ---- 2. a timeout of any size


@pytest.mark.engines
@pytest.mark.parametrize("executor", ["serial", "process"])
def test_a_day_long_case_timeout_works_for_a_batch(tmp_path, executor):
    grid = "grid = { gamma_fraction = [0.2, 0.3, 0.4, 0.5] }\n"
    more = f'[[controller]]\nlabel = "mf"\ntype = "model_free"\nparams = {{ kp = 25.0, kd = 10.0 }}\n{grid}'
    experiment = load(_sweep(tmp_path, ["mujoco"], more=more))
    summary = run_experiment(
        experiment, tmp_path / "out", executor=executor, workers=1, case_timeout=86400, progress=False, report=False
    )
    assert summary.statuses == {"ok": 5}, summary.failures  # 4 model-free cases in one batch: a 4-day timeout
    record = json.loads(next((tmp_path / "out" / "cases").glob("*/case.json")).read_text())
    assert record["status"] == "ok"


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, True, "10"])
def test_a_non_positive_or_nan_timeout_is_refused(bad):
    with pytest.raises(ExecutorError, match="give a number of seconds > 0"):
        make_executor("process", case_timeout=bad)


@pytest.mark.parametrize("bad", ["0", "-5", "nan"])
def test_the_cli_refuses_a_bad_timeout_in_one_line(cli, tmp_path, bad):
    code, _, err = cli(["run", _sweep(tmp_path, ["mujoco"]), "--out", tmp_path / "out", f"--case-timeout={bad}"])
    assert code == 2 and err.count("\n") == 1 and err.startswith("simxval: error: --case-timeout ")


# ---- 3. batches hold a few seconds of work; the message after an interrupt counts truthfully


def test_auto_batches_of_long_cases_hold_at_most_the_work_budget(tmp_path):
    more = (
        '[[controller]]\nlabel = "mf"\ntype = "model_free"\nparams = { kp = 25.0, kd = 10.0 }\n'
        f"grid = {{ gamma_fraction = [{', '.join(f'{0.1 + 0.01 * i:.2f}' for i in range(64))}] }}\n"
    )
    experiment = load(_sweep(tmp_path, ["mujoco"], more=more, duration=5.0))
    plants_by_scenario = experiment.plants()
    tasks = [CaseTask(case, plants_by_scenario[case.scenario.name], "/nowhere") for case in experiment.cases()]
    batches = make_batches(tasks, "auto", workers=1)
    work = [sum(estimated_case_s(task) for task in batch.tasks) for batch in batches]
    assert max(work) <= BATCH_WORK_BUDGET_S
    # 65 cases of 5 s (64 model-free, 1 PD; 5000 steps of pendulum1, 18 us estimated each): at most 22 a batch,
    # where the worker count alone allowed 64 in one batch, which an interrupt would have lost whole
    assert sorted(b.size for b in batches) == [21, 22, 22]


def _as_from_a_terminal() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # see test_runner_signals._as_from_a_terminal


def _start(argv: list, gate: Path, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "GATE": str(gate)}
    return subprocess.Popen(
        [*console_script(), *map(str, argv)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_as_from_a_terminal,
        **kwargs,
    )


def _wait_marker(gate: Path, proc: subprocess.Popen) -> int:
    """Wait (an event: the case's marker file) until a stuck case has announced itself; its pid."""
    import time

    end = time.monotonic() + EVENT_DEADLINE
    while not list(gate.glob("blocked.*")):
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"the run ended (code {proc.returncode}) before the stuck case:\n{out}\n{err}")
        assert time.monotonic() < end, "the stuck case never started"
        time.sleep(0.02)
    return int(next(gate.glob("blocked.*")).read_text())


def _wait_kept(out: Path, count: int, proc: subprocess.Popen) -> None:
    """Wait (an event: case.json files with a final status) until ``count`` cases are stored."""
    import time

    end = time.monotonic() + EVENT_DEADLINE
    while _kept_on_disk(out) < count:
        assert proc.poll() is None, "the run ended before its honest case was stored"
        assert time.monotonic() < end, "the honest case was never stored"
        time.sleep(0.02)


@pytest.fixture
def plugin(tmp_path) -> Path:
    path = tmp_path / "robust_plugin.py"
    path.write_text(textwrap.dedent(PLUGIN))
    return path


def _finish(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=EXIT_DEADLINE)
    finally:
        if proc.poll() is None:  # never leave a process behind, whatever failed above
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)


@pytest.mark.engines
def test_ctrl_c_says_how_many_cases_are_kept(tmp_path, plugin):
    gate = tmp_path / "gate"
    gate.mkdir()
    sweep = _sweep(tmp_path, ["mujoco", "dart"], more=_bad_controller("test_stuck"))
    out = tmp_path / "out"
    argv = ["run", sweep, "--import", plugin, "--out", out, "--workers", "1", "--no-progress", "--no-report"]
    proc = _start(argv, gate)
    _wait_marker(gate, proc)  # with one worker every case before the stuck one is stored by now
    os.killpg(proc.pid, signal.SIGINT)
    _, err = _finish(proc)
    assert proc.returncode == 130, err
    kept = _kept_on_disk(out)
    assert kept == 2
    assert err.splitlines() == [
        f"simxval: interrupted; {kept} of 4 cases finished and are kept, 2 not (--resume runs them)"
    ]


# ---- 4. a serial run that aborts; 9. SIGTERM while stuck in C code


@pytest.mark.engines
def test_a_serial_run_whose_controller_aborts_ends_in_one_line(tmp_path, plugin):
    sweep = _sweep(tmp_path, ["mujoco"], more=_bad_controller("test_abort"))
    argv = ["run", sweep, "--import", plugin, "--out", tmp_path / "out", "--executor", "serial", "--no-progress"]
    proc = _start(argv, tmp_path)
    _, err = _finish(proc)
    assert proc.returncode == -signal.SIGABRT
    (line,) = err.splitlines()
    assert line.startswith("simxval: error: the run was killed by signal 6 (SIGABRT)"), line
    assert line.endswith("; 1 of 2 cases finished and are kept, 1 not (--resume runs them)"), line
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.engines
@pytest.mark.parametrize("executor", ["serial", "process"])
def test_sigterm_ends_a_run_stuck_in_c_code(tmp_path, plugin, executor):
    """Serial: the case blocks the main thread inside C code, where SIGTERM's Python handler never runs; the
    watchdog kills the run 10 s later and says so. Process: the case blocks a worker; the main process stops it
    at once, as before."""
    gate = tmp_path / "gate"
    gate.mkdir()
    sweep = _sweep(tmp_path, ["mujoco"], more=_bad_controller("test_stuck"))
    out = tmp_path / "out"
    argv = ["run", sweep, "--import", plugin, "--out", out, "--executor", executor, "--no-progress", "--no-report"]
    proc = _start(argv, gate)
    stuck = _wait_marker(gate, proc)
    processes = descendants(proc.pid)
    assert stuck == proc.pid if executor == "serial" else stuck in processes
    _wait_kept(out, 1, proc)  # the other worker's honest case may still be running (the serial one ran first)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = _finish(proc)
    (line,) = err.splitlines()
    if executor == "serial":
        assert proc.returncode == -signal.SIGKILL
        assert line == (
            "simxval: terminated (SIGTERM); killed the run, which did not stop within 10 s (stuck in an engine's "
            "code?); 1 of 2 cases finished and are kept, 1 not (--resume runs them)"
        )
    else:
        assert proc.returncode == 128 + signal.SIGTERM
        assert line == "simxval: terminated (SIGTERM); 1 of 2 cases finished and are kept, 1 not (--resume runs them)"
    wait_until_gone([proc.pid, *processes], "the stopped run")
    assert not alive([stuck])


# ---- 5. an interrupt outside a run


def test_an_interrupt_in_an_imported_module_of_list_says_only_interrupted(cli, tmp_path):
    module = tmp_path / "interrupts.py"
    module.write_text("raise KeyboardInterrupt\n")
    code, _, err = cli(["list", "--import", module])
    assert code == 130 and err == "simxval: interrupted\n"


# ---- 7. time steps belong to the scenario; 8. one-line errors

ONE = """
[experiment]
name = "one"
engines = ["mujoco"]

[[scenario]]
name = "s"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.2
{extra}

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma = {gamma} }}
"""


@pytest.mark.parametrize("key", ["dt", "control_dt"])
def test_a_time_step_in_engine_settings_is_refused_at_parse_time(key):
    text = ONE.format(extra=f"dt = 1e-3\nengine_settings = {{ {key} = 5e-4 }}", gamma="3.0")
    with pytest.raises(ExperimentError) as info:
        parse(text, source="exp.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"exp.toml: scenario[0].engine_settings.{key} = 0.0005")
    assert f"set {key} = 0.0005 in the scenario itself" in message


def test_a_gamma_of_the_wrong_length_names_the_file_and_the_controller():
    with pytest.raises(ExperimentError) as info:
        parse(ONE.format(extra="", gamma="[1.0, 2.0, 3.0]"), source="exp.toml").cases()
    message = str(info.value)
    assert message.startswith("exp.toml: scenario 's': controller 'mf': gamma = [1.0, 2.0, 3.0] has shape (3,)")
    assert "plant 'pendulum2' has 2 joints" in message and "\n" not in message


@pytest.mark.parametrize("dt", ["1e-320", "1e-08"])
def test_a_time_step_below_the_minimum_is_refused_at_parse_time_and_in_simulate(dt):
    with pytest.raises(ExperimentError, match=rf"exp.toml: scenario\[0\].dt = {dt} s is below the smallest time step"):
        parse(ONE.format(extra=f"dt = {dt}", gamma="3.0"), source="exp.toml")
    with pytest.raises(LoopError, match="the physics time step must be a finite number of seconds >= 1e-07"):
        harness.simulate("pendulum1", "mujoco", controllers.PD(kp=1.0, kd=1.0), q_ref=[0.0], duration=0.1, dt=float(dt))


def test_no_controller_or_a_bare_controller_for_a_batch_is_a_one_line_error():
    plant = plants.get("pendulum2")
    with pytest.raises(LoopError, match=r"^controller = None \(NoneType\); give a controller with reset\(\)"):
        harness.cross_validate(plant, None, q_ref=[0.3, 0.0], duration=0.1, engines=["mujoco"])
    model_free = controllers.ModelFree(gamma=3.0, kp=25.0, kd=10.0)
    with pytest.raises(LoopError, match=r"^cases\[0\] is a ModelFree, not a BatchCase"):
        harness.simulate_batch(plant, "mujoco", [model_free], duration=0.1)
    with pytest.raises(LoopError, match=r"^cases is a BatchCase; simulate_batch needs at least one case"):
        harness.simulate_batch(plant, "mujoco", BatchCase(model_free, [0.3, 0.0]), duration=0.1)
    with pytest.raises(LoopError, match=r"^cases\[0\].controller = None"):
        harness.simulate_batch(plant, "mujoco", [BatchCase(None, np.zeros(2))], duration=0.1)
