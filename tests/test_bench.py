"""simxval bench's whole-run figures (issue 22) and what they rest on: the runner's phase timing, the step metrics
without python-control, the gain warnings computed once. No timing assertions here: speed targets belong to
``make bench``."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from harness.bench_whole import sweep_experiment, whole_figures, whole_run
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
def test_whole_figures_are_the_best_of_fresh_processes():
    lines: list[str] = []
    figures = whole_figures(lines.append, sweep_cases=4, repeats=2, paper=False)
    assert list(figures) == ["sweep"]
    sweep = figures["sweep"]
    assert sweep["cases"] == 4 and sweep["statuses"] == {"ok": 4} and sweep["repeats"] == 2
    assert len(sweep["whole_s_runs"]) == 2 and len(sweep["raw_s_runs"]) == 2
    assert sweep["whole_s"] == min(sweep["whole_s_runs"]) and sweep["raw_s"] == min(sweep["raw_s_runs"])
    assert sweep["whole_ratio"] == sweep["whole_s"] / sweep["raw_s"]
    assert list(sweep["phases"]) == [*timing.PHASES, "other"] and sweep["phases"]["cases"] > 0
    # each fresh process's progress lines reach ``say``
    assert sum(line.startswith("sweep of 4: cases") for line in lines) == 2
    assert sum(line.startswith("whole runs, ") for line in lines) == 2


def test_a_failed_whole_run_process_is_one_line(monkeypatch):
    import harness.bench_whole as bench_whole

    monkeypatch.setattr(sys, "executable", "/bin/false")
    with pytest.raises(RuntimeError, match="^the whole-run benchmark's process failed: exit status 1$"):
        bench_whole._fresh_runs(4, paper=False)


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


@pytest.mark.engines
def test_api_loop_steps_each_engine_through_its_own_calls(engine_name):
    import plants
    from harness.engines import make_engine

    plant = plants.get("pendulum3")
    start = np.array(plant.q0) + 0.3
    engines = [make_engine(engine_name, plant) for _ in range(2)]
    try:
        for engine in engines:
            engine.set_state(start, np.zeros(plant.n))
        stepper = type(engines[0]).batch_stepper(engines, 1)
        assert stepper.api_loop(5) > 0.0 and isinstance(stepper.api_calls, str) and stepper.api_calls
        (q0, qd0), (q1, _) = (engine._read_state() for engine in engines)  # the simulators', not a stepper's copy
        assert np.array_equal(q0, q1) and not np.array_equal(q0, start) and np.any(qd0)  # 5 steps, alike
    finally:
        for engine in engines:
            engine.close()


def _stub_rates(monkeypatch, bench):
    monkeypatch.setattr(bench, "raw_rate", lambda *a, **k: 100.0)
    monkeypatch.setattr(bench, "api_bound_rate", lambda *a, **k: (80.0, "the calls"))
    monkeypatch.setattr(bench, "harness_rate", lambda *a, **k: 50.0)
    monkeypatch.setattr(
        bench, "batched_run", lambda *a, **k: {"case_steps_per_s": 60.0, "case_steps_per_s_with_setup": 40.0}
    )


def test_engine_figures_report_the_api_bound_and_count_their_progress(monkeypatch):
    import harness.bench as bench

    _stub_rates(monkeypatch, bench)
    ticks: list[str] = []
    row = bench.engine_figures("mujoco", "pendulum3", batch=4, seconds=0.1, tick=ticks.append)
    assert len(ticks) == bench.ENGINE_UNITS and all(line.startswith("mujoco: ") for line in ticks)
    assert row["api_bound"] == {"batch": 4, "case_steps_per_s": 80.0, "calls": "the calls"}
    assert row["api_bound_ratio"] == 0.8 and row["batched_to_api_bound"] == 60.0 / 80.0
    assert row["batched_ratio"] == 0.6


def test_run_bench_progress_reaches_its_total(monkeypatch):
    import harness.bench as bench

    _stub_rates(monkeypatch, bench)
    monkeypatch.setattr(bench, "whole_figures", lambda say: (say("paper: cases"), {})[1])
    monkeypatch.setattr(bench, "mujoco_batch_figures", lambda *a, **k: {})
    monkeypatch.setattr(bench, "memory_figures", lambda *a, **k: {})
    monkeypatch.setattr(bench, "_sweep_figures", lambda *a, **k: {})
    updates, lines = [], []
    bench.run_bench(["mujoco", "dart"], say=lines.append, progress=lambda *update: updates.append(update))
    done = [u[0] for u in updates]
    assert done == sorted(done) and updates[-1][0] == updates[-1][1] == 2 + 2 * bench.ENGINE_UNITS + 3
    assert {u[1] for u in updates} == {updates[-1][1]} and "paper: cases" in lines
    assert "engine figures: dart" in lines and any(u[2] == "dart: harness MF 10:1" for u in updates)


def test_print_bench_shows_the_api_bound_and_the_legend(capsys):
    import harness.bench as bench

    row = {
        "raw_steps_per_s": 1000.0,
        "harness_computed_torque_steps_per_s": 500.0,
        "harness_model_free_steps_per_s": 400.0,
        "ratio_computed_torque": 0.5,
        "ratio_model_free": 0.4,
        "substeps_10": {"ratio_computed_torque": 0.9, "ratio_model_free": 0.8},
        "batched": {"computed_torque": {"case_steps_per_s": 700.0}, "model_free": {"case_steps_per_s": 600.0}},
        "batched_ratio_computed_torque": 0.7,
        "batched_ratio_model_free": 0.6,
        "api_bound": {"batch": 64, "case_steps_per_s": 750.0, "calls": "c"},
        "api_bound_steps_per_s": 750.0,
        "batched_to_api_bound": 0.8,
    }
    print_bench({"plant": "pendulum3", "batch": 64, "engines": {"drake": row}})
    out = capsys.readouterr().out
    assert "api_bound" in out and "750" in out and "0.80" in out
    for name, meaning in bench.BENCH_LEGEND:
        assert f"{name}:" in out and meaning.split()[0] in out


def test_bench_help_explains_every_column(cli):
    from harness.bench import BENCH_LEGEND

    code, out, _ = cli(["bench", "--help"])
    flat = " ".join(out.replace("│", " ").split())
    assert code == 0 and "--no-progress" in flat
    for name, meaning in BENCH_LEGEND:
        assert f"{name}: {' '.join(meaning.split()[:6])}" in flat, name


def test_bench_bar_prints_its_lines_on_stderr(capsys):
    from harness.bench import BenchBar

    with BenchBar() as bar:
        bar.update(1, 3, "raw")
        bar.line("engine figures: mujoco")
    captured = capsys.readouterr()
    assert "bench: engine figures: mujoco" in captured.err and "engine figures" not in captured.out
