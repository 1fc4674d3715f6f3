"""Runs stopped from outside, then resumed: Ctrl-C (SIGINT to the whole process group, as a terminal sends
it), SIGTERM to the `simxval` process alone (as `kill PID` sends it) and SIGKILL of that process alone,
with the process and the dask executors.

Each run is a real subprocess of the console script, stopped at a known point, never at a time: the sweep
ends with one gated case per engine (gate_plugin.py); each stops at t = 0.05 s and waits for a release that
never comes. With 2 workers the test signals once two gated cases are waiting. By then every case before the
gate is stored: cases are handed out in order, one per worker at a time, and each worker finished its
previous case before taking a gated one. So exactly NORMAL_CASES are stored, and the sweep cannot finish first.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import pandas as pd
import pytest
from stopping import alive, console_script, descendants, wait_until_gone

import harness
from harness.run.runner import run_experiment
from harness.spec.experiment import load

pytestmark = pytest.mark.engines

SWEEP = """
[experiment]
name = "signals"
engines = {engines}

[[scenario]]
name = "s"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.5

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [0.2, 0.5] }}

[[controller]]
label = "gate"
type = "test_gate"
params = {{ kp = 5.0, kd = 1.0, gate = 1.0 }}
"""
ENGINES = len(harness.engine_names(builtin_only=True))  # the sweep's engines (conftest.ENGINES_TOML)
NORMAL_CASES = 2 * ENGINES
SWEEP_CASES = NORMAL_CASES + ENGINES
WORKERS = 2
#: Failure guard (s) for a stopped run to exit; it exits in about a second.
EXIT_DEADLINE = 60

#: the one line after a stop: the true counts of the cases kept (the NORMAL_CASES before the gate) and not
KEPT = (
    f"{NORMAL_CASES} of {SWEEP_CASES} cases finished and are kept, {SWEEP_CASES - NORMAL_CASES} not "
    "(--resume runs them)"
)
INTERRUPTED = f"simxval: interrupted; {KEPT}"
TERMINATED = f"simxval: terminated (SIGTERM); {KEPT}"

#: how a run is stopped -> (the signal, sent to the process group or the process alone, expected exit code)
HOW = {
    "ctrl-c": (signal.SIGINT, "group", 130),
    "sigterm": (signal.SIGTERM, "process", 128 + signal.SIGTERM),
    "sigkill": (signal.SIGKILL, "process", -signal.SIGKILL),
}
RUNS = [(executor, how) for executor in ("process", "dask") for how in HOW]


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory, engines_toml) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "sweep.toml"
    path.write_text(SWEEP.format(engines=engines_toml))
    return path


@pytest.fixture(scope="module")
def reference_cases(sweep_file, tmp_path_factory, make_gate) -> pd.DataFrame:
    """cases.parquet of the sweep run uninterrupted, with the gate open."""
    gate = make_gate(tmp_path_factory.mktemp("reference_gate"))
    gate.release()
    out = tmp_path_factory.mktemp("reference")
    with gate.active():
        summary = run_experiment(
            load(sweep_file), out, executor="process", workers=WORKERS, progress=False, report=False
        )
    assert summary.statuses == {"ok": SWEEP_CASES}, summary.failures
    return pd.read_parquet(out / "cases.parquet")


class StoppedRun:
    """A run stopped at the gate: its folder, gate, finished process and the pids of every process below
    it when the signal was sent."""

    def __init__(self, executor, how, out, gate, done, processes):
        self.executor, self.how, self.out, self.gate = executor, how, out, gate
        self.done, self.processes = done, processes


def _as_from_a_terminal() -> None:
    """In the CLI's child before exec: SIGINT at its default, as a shell gives a command it runs in the
    foreground. A suite started in the background of a script (`make test & make test & make test`) ignores
    SIGINT, every process it starts inherits that, and Python then installs no KeyboardInterrupt handler: the
    CLI rightly ignores Ctrl-C there, and these runs would never stop."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="module", params=RUNS, ids=[f"{e}-{h}" for e, h in RUNS])
def stopped(request, sweep_file, tmp_path_factory, make_gate) -> StoppedRun:
    executor, how = request.param
    sig, target, _ = HOW[how]
    if executor == "dask":
        pytest.importorskip("distributed", reason="the dask executor needs `distributed`")
    folder = tmp_path_factory.mktemp(f"{executor}-{how}")
    gate = make_gate(folder / "gate")
    out = folder / "out"
    argv = [
        *console_script(),
        "run",
        str(sweep_file),
        "--out",
        str(out),
        "--workers",
        str(WORKERS),
        "--executor",
        executor,
        "--no-progress",
    ]
    with _cli_run(argv, gate) as proc:
        gate.wait_blocked(WORKERS, proc)
        processes = descendants(proc.pid)
        assert set(gate.blocked()) <= set(processes)
        if target == "group":
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        stdout, stderr = proc.communicate(timeout=EXIT_DEADLINE)
        done = subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr)
        return StoppedRun(executor, how, out, gate, done, processes)


@contextmanager
def _cli_run(argv: list[str], gate) -> Iterator[subprocess.Popen]:
    """The CLI started as a terminal starts a command (its own process group, SIGINT at its default) with the
    gate's environment; killed with its whole group on leaving if it has not ended (never leave a process behind,
    whatever failed in the block)."""
    proc = subprocess.Popen(
        argv,
        env=gate.env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_as_from_a_terminal,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)


def _stored_cases(out: Path) -> set[str]:
    """Every case.json is whole JSON of a finished case with its trajectory; returns their case ids."""
    ids = set()
    for path in out.glob("cases/*/case.json"):
        record = json.loads(path.read_text())
        assert record["case_id"] == path.parent.name and record["status"] == "ok", record.get("message")
        assert (path.parent / "trajectory.parquet").is_file()  # written before case.json
        ids.add(record["case_id"])
    return ids


def test_stopped_run_exits_with_one_line(stopped):
    _, _, code = HOW[stopped.how]
    done = stopped.done
    assert done.returncode == code, (done.returncode, done.stdout, done.stderr)
    if stopped.how != "sigkill":  # a killed process says nothing
        message = INTERRUPTED if stopped.how == "ctrl-c" else TERMINATED
        assert done.stderr.splitlines() == [message], done.stderr  # one line: no traceback, no Dask chatter


def test_stopped_run_leaves_no_process_behind(stopped):
    """Every worker (and each Dask worker's forked child) goes with the run; after SIGKILL of the main
    process alone, the workers die because their parent did (PR_SET_PDEATHSIG, Dask's parent pipe)."""
    assert len(stopped.processes) >= WORKERS
    wait_until_gone(stopped.processes, f"processes of the run stopped by {stopped.how}")


def test_stopped_run_keeps_the_finished_cases(stopped, reference_cases):
    stored = _stored_cases(stopped.out)
    finished = set(reference_cases["case_id"][reference_cases["controller"] == "mf"])
    assert stored == finished and len(stored) == NORMAL_CASES
    leftovers = [p for p in stopped.out.rglob("*") if p.is_file() and p.name.endswith(".tmp")]
    assert all(p.name.startswith(".") for p in leftovers), leftovers  # hidden temporaries, never case.json
    if stopped.how == "sigkill" and not (stopped.out / "cases.parquet").exists():
        return  # killed before it could write the table; resume rebuilds it
    kept = pd.read_parquet(stopped.out / "cases.parquet")
    expected = reference_cases[reference_cases["case_id"].isin(stored)].reset_index(drop=True)
    pd.testing.assert_frame_equal(kept, expected)


def test_stopped_run_resumes_to_the_uninterrupted_result(stopped, sweep_file, reference_cases, tmp_path):
    if stopped.executor == "dask" and stopped.how != "sigkill":
        pytest.skip("resume after a Dask run: once, after SIGKILL, is enough (each costs a cluster start)")
    out = tmp_path / "out"
    shutil.copytree(stopped.out, out)
    stopped.gate.release()
    argv = [
        *console_script(),
        "run",
        str(sweep_file),
        "--out",
        str(out),
        "--workers",
        str(WORKERS),
        "--executor",
        stopped.executor,
        "--no-progress",
        "--resume",
    ]
    done = subprocess.run(argv, env=stopped.gate.env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{SWEEP_CASES} cases ({SWEEP_CASES - NORMAL_CASES} run, {NORMAL_CASES} already done)" in done.stdout
    pd.testing.assert_frame_equal(pd.read_parquet(out / "cases.parquet"), reference_cases)
    assert not alive(list(stopped.gate.blocked()))


# ---- a serial run whose early worker stores the cases (harness.report.early)

#: one engine, two model-free cases long enough (estimated work >= EARLY_MIN_WORK_S) for the early worker to start
#: by the default rule, then the gate
EARLY_SWEEP = SWEEP.format(engines='["mujoco"]').replace("duration = 0.5", "duration = 45.0")


def test_ctrl_c_of_a_serial_run_keeps_what_its_early_worker_was_handed(tmp_path, make_gate):
    """Ctrl-C reaches the early worker too (the whole process group): it prints nothing, the run waits for the
    cases handed to it to store, keeps them whole and ends it; one line, exit 130."""
    from harness.report.early import EARLY_MIN_WORK_S
    from harness.run.batching import estimated_case_s
    from harness.run.tasks import CaseTask

    sweep = tmp_path / "sweep.toml"
    sweep.write_text(EARLY_SWEEP)
    gate = make_gate(tmp_path / "gate")
    with gate.active():
        experiment = load(sweep)
        plants = experiment.plants()
        work = sum(estimated_case_s(CaseTask(c, plants[c.scenario.name], "")) for c in experiment.cases())
    assert work >= EARLY_MIN_WORK_S  # the default rule starts the early worker for this run
    out = tmp_path / "out"
    argv = [*console_script(), "run", str(sweep), "--out", str(out), "--executor", "serial", "--no-progress"]
    with _cli_run(argv, gate) as proc:
        gate.wait_blocked(1, proc)  # the two model-free cases are done and handed over by now
        processes = descendants(proc.pid)
        assert any("harness.report.worker" in " ".join(_command(pid)) for pid in processes), processes
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=EXIT_DEADLINE)
    assert proc.returncode == 130, stderr
    assert stderr.splitlines() == [
        "simxval: interrupted; 2 of 3 cases finished and are kept, 1 not (--resume runs them)"
    ], stderr
    assert len(_stored_cases(out)) == 2 and len(pd.read_parquet(out / "cases.parquet")) == 2
    wait_until_gone(processes, "processes of the interrupted serial run")


def _command(pid: int) -> list[str]:
    """The command line of process ``pid`` ([] once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []
