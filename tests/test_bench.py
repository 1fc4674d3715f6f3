"""simxval bench's whole-run figures (issue 22) and what they rest on: the runner's phase timing, the step metrics
without python-control, the gain warnings computed once. No timing assertions here: speed targets belong to
``make bench``."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from harness.bench_whole import sweep_experiment, whole_run
from harness.cli_tables import print_bench
from harness.run import timing
from harness.verdict.metrics import RISE_LIMITS, SETTLING_THRESHOLD, step_metrics, unit_step_info


def test_a_nested_phase_counts_for_itself_only():
    with timing.recording() as phases:
        with timing.timed("cases"):
            with timing.timed("store"):
                pass
            with timing.timed("store"):
                pass
    assert set(phases) == {"cases", "store"} and all(seconds >= 0.0 for seconds in phases.values())
    with timing.timed("cases"):  # outside a recording: nothing kept, nothing left open
        pass
    assert timing._open == [] and timing._recordings == []


def _responses(rng, count):
    for k in range(count):
        size = int(rng.integers(3, 300))
        t = np.sort(rng.uniform(0.0, 5.0, size))
        t -= t[0]
        kind = k % 4
        if kind == 0:  # damped oscillation around the target
            y = 1 - np.exp(-t * rng.uniform(0.1, 10)) * np.cos(t * rng.uniform(0, 20))
        elif kind == 1:  # noise, often never settling
            y = rng.uniform(-0.5, 1.5, size)
        elif kind == 2:  # values exactly on the thresholds
            y = np.round(rng.uniform(0, 1.2, size), 1)
        else:  # a creep that may never reach the upper rise limit
            y = np.clip(np.cumsum(rng.uniform(0, 0.05, size)), 0, 1.02)
        yield t, y


def test_unit_step_info_is_python_controls_step_info_to_the_bit():
    control = pytest.importorskip("control")
    rng = np.random.default_rng(22)
    compared = 0
    for t, y in _responses(rng, 4000):
        try:
            info = control.step_info(
                y, T=t, yfinal=1.0, SettlingTimeThreshold=SETTLING_THRESHOLD, RiseTimeLimits=RISE_LIMITS
            )
            expected = [info["Overshoot"], info["RiseTime"], info["SettlingTime"]]
        except (IndexError, ValueError):
            expected = [math.nan] * 3
        got = unit_step_info(y, t)
        got = [got["overshoot_pct"], got["rise_time"], got["settling_time"]]
        assert all((math.isnan(a) and math.isnan(b)) or a == b for a, b in zip(expected, got)), (t, y, expected, got)
        compared += 1
    assert compared == 4000


def test_step_metrics_without_a_rise_are_nan():
    t = np.linspace(0.0, 1.0, 11)
    assert all(math.isnan(v) for v in step_metrics(t, np.full(11, 0.05), 0.0, 1.0).values())  # never left
    assert all(math.isnan(v) for v in step_metrics(t, np.linspace(0.0, 0.5, 11), 0.0, 1.0).values())  # half way


def test_a_run_imports_no_python_control(tmp_path):
    script = (
        "import sys\n"
        "from harness.bench_whole import sweep_experiment\n"
        "from harness.run.experiment import run_experiment\n"
        f"run_experiment(sweep_experiment(4, seconds=0.2), {str(tmp_path / 'out')!r}, executor='serial', "
        "progress=False)\n"
        "assert 'control' not in sys.modules, 'python-control imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


@pytest.mark.engines
def test_whole_run_figures_of_a_small_sweep():
    lines: list[str] = []
    figures = whole_run("small sweep", lambda: sweep_experiment(4, seconds=0.2), lines.append)
    assert figures["cases"] == 4 and figures["statuses"] == {"ok": 4}
    assert figures["physics_steps"] == 4 * 200
    assert list(figures["phases"]) == [*timing.PHASES, "other"]
    assert all(seconds >= 0.0 for name, seconds in figures["phases"].items() if name != "other")
    assert figures["phases"]["cases"] > 0 and figures["phases"]["store"] > 0 and figures["phases"]["report"] > 0
    assert figures["phases"]["other"] > -1e-6  # the phases are inside the whole run, none counted twice
    assert figures["whole_ratio"] == figures["whole_s"] / figures["raw_s"]
    assert any("whole_ratio" in line for line in lines) and any(line.startswith("small sweep: store") for line in lines)


@pytest.mark.engines
def test_given_gain_warnings_are_not_computed_again(tmp_path, monkeypatch):
    import harness.run.experiment as experiment_module

    def refuse(*args, **kwargs):
        raise AssertionError("gamma_warnings computed again")

    monkeypatch.setattr(experiment_module, "gamma_warnings", refuse)
    summary = experiment_module.run_experiment(
        sweep_experiment(2, seconds=0.1),
        tmp_path / "out",
        executor="serial",
        progress=False,
        report=False,
        warnings=["step/model_free: given"],
    )
    assert summary.warnings == ["step/model_free: given"]


def test_whole_only_and_no_whole_refused(cli):
    code, out, err = cli(["bench", "--whole-only", "--no-whole"])
    assert code != 0 and "--whole-only" in err and "Traceback" not in out + err


def test_print_bench_of_the_whole_figures_alone(capsys):
    phases = dict.fromkeys([*timing.PHASES, "other"], 0.5)
    whole = {"cases": 48, "physics_steps": 240000, "whole_s": 12.0, "raw_s": 2.5, "whole_ratio": 4.8, "phases": phases}
    print_bench({"plant": "pendulum3", "whole": {"paper": whole, "sweep": {**whole, "cases": 200}}})
    out = capsys.readouterr().out
    assert "whole_ratio 4.80" in out and "200 cases" in out and "report 0.50" in out
