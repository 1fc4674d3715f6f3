"""The per-case timeout: a case that hangs becomes an error case ("timed out after N s") on every executor,
and the rest of the sweep goes on.

The hanging case is the gate (gate_plugin.py) never released: it stops at t = 0.05 s and waits forever, so
it always times out, whatever the machine's load; the other cases take milliseconds, far below the
timeout. The process executor kills the worker running the hung case, the dask executor the forked child
running it; the serial executor interrupts it with SIGALRM.
"""

from __future__ import annotations

import json
import math
import os

import pandas as pd
import pytest
from stopping import alive, wait_until_gone

from harness.run.executors import (
    DEFAULT_CASE_TIMEOUT_S,
    ExecutorError,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
    timeout_message,
)
from harness.run.runner import run_experiment
from harness.spec.experiment import parse

pytestmark = pytest.mark.engines

#: Seconds: the hung case's timeout. The honest cases (0.1 s simulated) took at most 0.21 s in a process
#: worker and 0.47 s in a Dask worker's forked child on this 2-core machine under a load of 5; with three
#: copies of this suite running at once a 3 s timeout caught one of them.
TIMEOUT_S = 10.0

HANGS = """
[experiment]
name = "hangs"
engines = ["mujoco"]

[[scenario]]
name = "s"
plant = "pendulum1"
target = [0.3]
duration = 0.1

[[controller]]
label = "pd"
type = "pd"
params = { kp = 5.0, kd = 1.0 }
grid = { kp = [4.0, 5.0, 6.0] }

[[controller]]
label = "hangs"
type = "test_gate"
params = { kp = 5.0, kd = 1.0, gate = 1.0 }
"""


@pytest.mark.parametrize("executor", ["serial", "process", "dask"])
def test_a_hanging_case_times_out_and_the_sweep_goes_on(executor, tmp_path, gate):
    if executor == "dask":
        pytest.importorskip("distributed", reason="the dask executor needs `distributed`")
    experiment = parse(HANGS, source="hangs.toml")
    summary = run_experiment(
        experiment, tmp_path / "out", executor=executor, workers=2, case_timeout=TIMEOUT_S, progress=False, report=False
    )
    assert summary.statuses == {"ok": 3, "error": 1}, summary.failures
    cases = pd.read_parquet(tmp_path / "out" / "cases.parquet").set_index("controller")
    assert cases.loc["hangs", "status"] == "error"
    assert cases.loc["hangs", "message"] == timeout_message(TIMEOUT_S) == "timed out after 10 s (case timeout)"
    assert (cases.loc["pd", "status"] == "ok").all()
    record = json.loads((tmp_path / "out" / "cases" / cases.loc["hangs", "case_id"] / "case.json").read_text())
    assert record["status"] == "error" and record["message"] == timeout_message(TIMEOUT_S)
    hung = list(gate.blocked())
    assert len(hung) == 1, hung  # the gate was reached (the case hung rather than failed) ...
    if executor != "serial":  # ... and the process that ran it is gone (in serial it is this one)
        wait_until_gone(hung, "the process of the timed-out case")
    else:
        assert hung == [os.getpid()]


def _sleep_then_square(x: float) -> float:
    import time

    if x < 0:
        time.sleep(3600)
    return x * x


def test_process_executor_replaces_the_worker_it_kills():
    """Two hung tasks on two workers: both time out, both workers are replaced, the rest still run."""
    timed_out = []

    def on_crash(task, message):
        timed_out.append(message)
        return "timed out"

    results = dict(ProcessExecutor(2, case_timeout=5.0).run(_sleep_then_square, [-1.0, -2.0, 3.0, 4.0, 5.0], on_crash))
    assert results == {-1.0: "timed out", -2.0: "timed out", 3.0: 9.0, 4.0: 16.0, 5.0: 25.0}
    assert timed_out == [timeout_message(5.0)] * 2


def test_serial_executor_restores_the_alarm_handler():
    import signal

    before = signal.getsignal(signal.SIGALRM)
    executor = SerialExecutor(case_timeout=2.0)
    results = dict(executor.run(_sleep_then_square, [2.0, -1.0, 3.0], lambda task, message: message))
    assert results == {2.0: 4.0, -1.0: timeout_message(2.0), 3.0: 9.0}
    assert signal.getsignal(signal.SIGALRM) is before
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_default_and_bad_timeouts():
    assert make_executor("process").case_timeout == DEFAULT_CASE_TIMEOUT_S == 1800.0
    assert make_executor("serial", case_timeout=math.inf).case_timeout == math.inf
    for bad in (0, -1.0, math.nan, "10", True):
        with pytest.raises(ExecutorError, match="case timeout"):
            make_executor("process", case_timeout=bad)


def test_cli_case_timeout(tmp_path, cli, gate):
    path = tmp_path / "hangs.toml"
    path.write_text(HANGS)
    code, out, err = cli(
        ["run", path, "--out", tmp_path / "out", "--no-progress", "--case-timeout", "10", "--workers", "2"]
    )
    assert code == 1, err  # an error case
    assert "error 1, ok 3" in out
    assert "failed: s/hangs/mujoco: timed out after 10 s (case timeout)" in err
    code, out, err = cli(["run", path, "--out", tmp_path / "out2", "--case-timeout", "0"])
    assert code == 2 and err.strip() == "simxval: error: --case-timeout 0; give a number of seconds > 0 (inf for none)"
    assert not alive(list(gate.blocked()))
