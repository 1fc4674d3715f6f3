"""The dask executor when the cluster fails: workers killed mid-sweep, a cluster left without workers, a
scheduler that dies, a scheduler that is not there. Each run ends in bounded time with the cases that the
failure cost marked as errors, the finished ones kept, and one line of output per problem.

The sweep is two ordinary cases, two gated cases (gate_plugin.py: they stop at t = 0.05 s and wait forever)
and two more ordinary cases, on one engine and two single-threaded workers. The executor hands the cluster
one case per worker thread at a time, in order, so once both gated cases wait (their marker files appear)
the first two cases are stored and the last two not yet started: the test acts at that known point.

The local cluster's workers restart after a kill and the sweep goes on; the external cluster (a `dask
scheduler` and two `dask worker --no-nanny` subprocesses) gets no workers back.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest
from stopping import EVENT_DEADLINE, console_script, descendants, wait_until_gone

from harness.run.executors import DASK_CONNECT_TIMEOUT_S, DASK_NO_WORKERS_GRACE_ENV

pytestmark = pytest.mark.engines

distributed = pytest.importorskip("distributed", reason="the dask executor needs `distributed`")

SWEEP = """
[experiment]
name = "dask_failures"
engines = ["mujoco"]

[[scenario]]
name = "s"
plant = "pendulum1"
target = [0.3]
duration = 0.2

[[controller]]
label = "before"
type = "pd"
params = { kp = 5.0, kd = 1.0 }
grid = { kp = [4.0, 5.0] }

[[controller]]
label = "gate"
type = "test_gate"
params = { kp = 5.0, kd = 1.0 }
grid = { gate = [1.0, 2.0] }

[[controller]]
label = "after"
type = "pd"
params = { kp = 5.0, kd = 1.0 }
grid = { kp = [6.0, 7.0] }
"""
WORKERS = 2
#: Failure guard (s): a run whose workers were killed must have ended this long after the kill.
LOST_WORKERS_DEADLINE = 60
LOST = "lost the connection to the Dask scheduler"
#: Seconds without workers before the run gives up, in the test that waits for it (the default, 30 s, leaves a
#: nanny time to restart a worker; the external cluster has none, so nothing is gained by waiting longer)
GRACE_S = 2.0


@pytest.fixture
def sweep_file(tmp_path) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    return path


def _start(sweep_file: Path, out: Path, gate, *extra: str, grace: float | None = None) -> subprocess.Popen:
    argv = [
        *console_script(),
        "run",
        str(sweep_file),
        "--out",
        str(out),
        "--executor",
        "dask",
        "--workers",
        str(WORKERS),
        "--no-progress",
        *extra,
    ]
    env = gate.env()
    if grace is not None:
        env[DASK_NO_WORKERS_GRACE_ENV] = str(grace)
    return subprocess.Popen(
        argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


def _finish(proc: subprocess.Popen, deadline: float) -> subprocess.CompletedProcess:
    try:
        stdout, stderr = proc.communicate(timeout=deadline)
    finally:
        if proc.poll() is None:  # never leave a process behind, whatever failed above
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _cases(out: Path) -> pd.DataFrame:
    cases = pd.read_parquet(out / "cases.parquet")
    for row in cases.itertuples():  # the table and the stored records agree
        record = json.loads((out / "cases" / row.case_id / "case.json").read_text())
        assert (record["status"], record["message"]) == (row.status, row.message)
    return cases


def _status(cases: pd.DataFrame, controller: str) -> list[tuple[str, str]]:
    rows = cases[cases["controller"] == controller]
    assert len(rows) == 2, rows
    return sorted(zip(rows["status"], rows["message"].fillna("")))


def test_killed_local_workers_cost_only_their_cases(sweep_file, tmp_path, gate):
    """Both workers of the local cluster are SIGKILLed while they run the gated cases: those two are
    errors, the cases before are kept, and the cases after run on the restarted workers."""
    proc = _start(sweep_file, tmp_path / "out", gate)
    blocked = gate.wait_blocked(WORKERS, proc)
    import psutil

    # a gated case runs in a forked child of its Dask worker (or, without that, in the worker itself)
    workers = {pid if psutil.Process(pid).ppid() == proc.pid else psutil.Process(pid).ppid() for pid in blocked}
    assert len(workers) == WORKERS and workers <= set(descendants(proc.pid))
    for pid in workers:
        os.kill(pid, signal.SIGKILL)
    done = _finish(proc, LOST_WORKERS_DEADLINE)
    assert done.returncode == 1, done.stderr  # error cases
    cases = _cases(tmp_path / "out")
    died = ("error", "the Dask worker running the case died (KilledWorker)")
    assert _status(cases, "gate") == [died, died]
    assert _status(cases, "before") == _status(cases, "after") == [("ok", ""), ("ok", "")]
    assert done.stderr.count("failed: s/gate/mujoco: the Dask worker running the case died") == 2
    assert "Traceback" not in done.stderr and "distributed" not in done.stderr, done.stderr
    wait_until_gone(blocked, "the gated cases' processes")


@pytest.fixture
def external_cluster(tmp_path, gate):
    """A `dask scheduler` and two single-threaded `dask worker --no-nanny` processes that know the gate;
    yields (scheduler process, worker processes, address)."""
    scheduler_file = tmp_path / "scheduler.json"
    dask = [str(Path(console_script()[0]).with_name("dask"))]
    env = gate.env()
    started = [
        subprocess.Popen(
            [
                *dask,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    ]
    try:
        end = time.monotonic() + EVENT_DEADLINE
        while not scheduler_file.exists():
            assert started[0].poll() is None and time.monotonic() < end, "the dask scheduler did not start"
            time.sleep(0.05)
        for _ in range(WORKERS):
            started.append(
                subprocess.Popen(
                    [
                        *dask,
                        "worker",
                        "--scheduler-file",
                        str(scheduler_file),
                        "--nthreads",
                        "1",
                        "--no-nanny",
                        "--no-dashboard",
                        "--preload",
                        "harness.run.executors",
                    ],
                    env=env,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
        with distributed.Client(scheduler_file=str(scheduler_file), timeout=EVENT_DEADLINE) as client:
            client.wait_for_workers(WORKERS, timeout=EVENT_DEADLINE)
            address = client.scheduler.address
        yield started[0], started[1:], address
    finally:
        processes = [p.pid for p in started] + [d for p in started for d in descendants(p.pid)]
        for p in started:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)
        wait_until_gone(processes, "the external cluster")


def test_dead_scheduler_ends_the_run(sweep_file, tmp_path, gate, external_cluster):
    scheduler, _, address = external_cluster
    proc = _start(sweep_file, tmp_path / "out", gate, "--address", address)
    gate.wait_blocked(WORKERS, proc)
    scheduler.kill()
    done = _finish(proc, LOST_WORKERS_DEADLINE)
    assert done.returncode == 1, done.stderr
    cases = _cases(tmp_path / "out")
    assert _status(cases, "before") == [("ok", ""), ("ok", "")]
    assert {status for status, _ in _status(cases, "gate") + _status(cases, "after")} == {"error"}
    assert all(message.startswith(LOST) for _, message in _status(cases, "gate") + _status(cases, "after"))
    assert "Traceback" not in done.stderr and "distributed" not in done.stderr, done.stderr


def test_a_cluster_without_workers_ends_the_run(sweep_file, tmp_path, gate, external_cluster):
    """Without a nanny nothing restarts the killed workers: the cases left are errors once the cluster has
    had no workers for the grace period (30 s by default; GRACE_S here, through the environment)."""
    _, workers, address = external_cluster
    proc = _start(sweep_file, tmp_path / "out", gate, "--address", address, grace=GRACE_S)
    gate.wait_blocked(WORKERS, proc)
    for worker in workers:
        worker.kill()
    done = _finish(proc, LOST_WORKERS_DEADLINE + GRACE_S)
    assert done.returncode == 1, done.stderr
    cases = _cases(tmp_path / "out")
    assert _status(cases, "before") == [("ok", ""), ("ok", "")]
    no_workers = ("error", f"the Dask cluster had no workers for {GRACE_S:g} s")
    assert _status(cases, "gate") == _status(cases, "after") == [no_workers, no_workers]
    assert "Traceback" not in done.stderr and "distributed" not in done.stderr, done.stderr


def test_unreachable_scheduler_is_one_line(tmp_path, cli, write_experiment):
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    path = write_experiment(SWEEP[: SWEEP.index('[[controller]]\nlabel = "gate"')])
    code, out, err = cli(
        [
            "run",
            path,
            "--out",
            tmp_path / "out",
            "--executor",
            "dask",
            "--address",
            f"tcp://127.0.0.1:{port}",
            "--no-progress",
        ]
    )
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(
        f"simxval: error: cannot reach a Dask scheduler at --address 'tcp://127.0.0.1:{port}' "
        f"within {DASK_CONNECT_TIMEOUT_S:g} s"
    )
    assert "leave --address out for a local cluster" in lines[0]


def test_the_no_workers_grace_comes_from_the_environment(monkeypatch):
    from harness.run.executors import DASK_NO_WORKERS_GRACE_S, ExecutorError, no_workers_grace

    monkeypatch.delenv(DASK_NO_WORKERS_GRACE_ENV, raising=False)
    assert no_workers_grace() == DASK_NO_WORKERS_GRACE_S == 30.0
    monkeypatch.setenv(DASK_NO_WORKERS_GRACE_ENV, "4.5")
    assert no_workers_grace() == 4.5
    for bad in ("0", "-1", "nan", "soon"):
        monkeypatch.setenv(DASK_NO_WORKERS_GRACE_ENV, bad)
        with pytest.raises(ExecutorError, match=f"{DASK_NO_WORKERS_GRACE_ENV} = '{bad}'; give a number of seconds > 0"):
            no_workers_grace()
