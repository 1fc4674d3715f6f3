"""Whole-run benchmarks (``simxval bench``'s ``whole`` figures): what a user waits for against what the engines cost.

For the paper experiment and for a sweep of ``SWEEP_CASES`` MuJoCo model-free cases (pendulum3, a grid of
gamma_fraction values, 2 s each):

- ``whole_s``: wall time of ``run_experiment`` with the serial executor (one worker), the report included, plus the
  imports it needs once the CLI has started (``phases["imports"]``), in a fresh process; the best of
  ``WHOLE_REPEATS`` such processes (every one in ``whole_s_runs``). As any
  one-worker run with a report, it draws each scenario's figures in the early worker (``harness.report.early``)
  once that scenario's cases are stored, on the core the cases leave idle;
- ``raw_s``: wall time of the raw engines doing the same physics: each case's plant built on its engine (the
  case's dt and engine settings) and stepped as many physics steps as the case takes, at zero torque through the
  engine's native loop (``Engine.raw_loop``), then closed, one case after the other in one loop; measured in this
  process after each fresh whole run, the best of them (every one in ``raw_s_runs``);
- ``whole_ratio`` = whole_s / raw_s (targets: <= 3 for the paper, aim 2; <= 2 for the sweep);
- ``phases``: seconds of the runner's own phases (``harness.run.timing``: imports, model check, cases, store,
  audit, compare, report), each without the phases inside it (the cases without their store), and ``other``: the
  rest of whole_s (planning, gain warnings, claiming the folder, the summary). With the early worker the cases'
  files are written in its process (``EarlyFigures.store``): ``store`` is then cases.parquet and whatever the
  worker left.

In each fresh process the paper runs first, so its ``imports`` are those of a fresh ``simxval run`` once the CLI has
started; the sweep after it finds them done (its figure is then the run alone). :func:`whole_run` measures one
experiment once, in this process.
"""

from __future__ import annotations

import tempfile
import time
from typing import Any, Callable

import numpy as np

#: the plant of the benchmarks (``simxval bench --plant`` changes it for the per-engine figures)
BENCH_PLANT = "pendulum3"
#: cases of the whole-run sweep
SWEEP_CASES = 200
#: simulated seconds of each sweep case
SWEEP_SECONDS = 2.0
#: Fresh processes the whole runs are measured in, each followed by the raw engines; the best of each is reported,
#: as the per-engine figures report their best of ``harness.bench.REPEATS``: on a shared machine a slower repeat
#: measures the other tenants (measured here: the same paper run, report off, 6.6-9.3 s within a quarter of an hour).
WHOLE_REPEATS = 3


def step_target(plant) -> np.ndarray:
    """A 0.5 rad step of the first joint from the plant's q0 (rad, (n,))."""
    return np.array(plant.q0) + np.eye(plant.n)[0] * 0.5


def sweep_experiment(cases: int, engine: str = "mujoco", plant: str = BENCH_PLANT, seconds: float = SWEEP_SECONDS):
    """An Experiment of ``cases`` model-free cases of ``seconds`` s each on ``engine``: a step of ``plant``'s first
    joint, gamma_fraction evenly from 0.1 to 0.9."""
    import plants as plants_pkg
    from harness.spec.experiment import parse

    target = ", ".join(f"{v:.6g}" for v in step_target(plants_pkg.get(plant)))
    fractions = ", ".join(f"{0.1 + 0.8 * i / (cases - 1):.6f}" for i in range(cases))
    text = f"""
[experiment]
name = "bench_sweep"
engines = ["{engine}"]
[[scenario]]
name = "step"
plant = "{plant}"
target = [{target}]
duration = {seconds!r}
[[controller]]
label = "model_free"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [{fractions}] }}
"""
    return parse(text, source="bench sweep")


def raw_seconds(experiment) -> tuple[float, int]:
    """Wall seconds of the raw engines doing ``experiment``'s physics (see the module docstring) and the physics
    steps taken."""
    from harness.engines import make_engine, settings_from
    from harness.sim.inputs import control_substeps, control_ticks

    cases = experiment.cases()
    plants_by_scenario = experiment.plants()
    steps_total = 0
    start = time.perf_counter()
    for case in cases:
        s = case.scenario
        steps = control_ticks(s.duration, s.control_dt) * control_substeps(s.dt, s.control_dt)
        sim = make_engine(case.engine, plants_by_scenario[s.name], settings_from(dt=s.dt, **dict(s.engine_settings)))
        try:
            sim.raw_loop(steps)
        finally:
            sim.close()
        steps_total += steps
    return time.perf_counter() - start, steps_total


def timed_run(name: str, load: Callable[[], Any], say: Callable[[str], None]) -> dict[str, Any]:
    """One whole run in this process: ``load()`` gives the experiment (its imports are timed as imports), ``name``
    names it in the progress lines ``say`` prints. Its cases, statuses, ``whole_s`` and ``phases``."""
    import warnings

    from harness.run.timing import PHASES, recording, timed

    say(f"{name}: whole run (serial executor, one worker, report included)...")
    with recording() as phases:
        start = time.perf_counter()
        with timed("imports"):
            import controllers
            from harness.run.experiment import run_experiment

            experiment = load()
        with tempfile.TemporaryDirectory() as out, warnings.catch_warnings():
            warnings.simplefilter("ignore", controllers.GammaWarning)
            summary = run_experiment(experiment, out, executor="serial", workers=1, progress=False, report=True)
            whole = time.perf_counter() - start  # a run ends here: removing the bench's folder is not part of it
    shown = {phase: phases.get(phase, 0.0) for phase in PHASES}
    shown["other"] = whole - sum(phases.values())
    for phase, seconds in shown.items():
        say(f"{name}: {phase} {seconds:.2f} s")
    return {"cases": summary.cases, "statuses": summary.statuses, "whole_s": whole, "phases": shown}


def whole_run(name: str, load: Callable[[], Any], say: Callable[[str], None]) -> dict[str, Any]:
    """The whole-run figures of one experiment measured once, in this process (:func:`timed_run`, then the raw
    engines): as :func:`whole_figures` gives them, without the repeats."""
    figures = timed_run(name, load, say)
    say(f"{name}: the raw engines, the same physics steps...")
    raw, steps = raw_seconds(load())
    whole = figures["whole_s"]
    say(f"{name}: whole run {whole:.2f} s, raw engines {raw:.2f} s ({steps} steps): whole_ratio {whole / raw:.2f}")
    return {**figures, "physics_steps": steps, "raw_s": raw, "whole_ratio": whole / raw}


def _fresh_runs(sweep_cases: int, paper: bool) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """:func:`timed_run` of the paper (if ``paper``) and then of the sweep, in a fresh ``python -m
    harness.bench_whole``: {"paper": ..., "sweep": ...} and the progress lines it printed."""
    import json
    import subprocess
    import sys

    command = [sys.executable, "-m", "harness.bench_whole", str(sweep_cases), "paper" if paper else "no-paper"]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        raise RuntimeError(f"the whole-run benchmark's process failed: {last}")
    answer = json.loads(done.stdout.strip().splitlines()[-1])
    return answer["figures"], answer["lines"]


def whole_figures(
    say: Callable[[str], None] = lambda line: None,
    sweep_cases: int = SWEEP_CASES,
    repeats: int = WHOLE_REPEATS,
    paper: bool = True,
) -> dict[str, Any]:
    """``{"paper": {...}, "sweep": {...}}`` (the paper only if ``paper``): ``repeats`` times, the whole runs in a fresh
    process (:func:`timed_run`; the paper first, so its imports are a fresh run's) and then the raw engines of each
    (:func:`raw_seconds`). Each figure is the best of its repeats, ``whole_ratio`` the best whole run over the best
    raw loop, ``phases`` those of the best run, and ``whole_s_runs`` and ``raw_s_runs`` hold every repeat. ``say``
    gets a progress line per phase."""
    experiments = {"paper": _paper()} if paper else {}
    experiments["sweep"] = sweep_experiment(sweep_cases)
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in experiments}
    raws: dict[str, list[float]] = {name: [] for name in experiments}
    steps: dict[str, int] = {}
    for repeat in range(1, repeats + 1):
        say(f"whole runs, {repeat} of {repeats}, in a fresh process...")
        figures, lines = _fresh_runs(sweep_cases, paper)
        for line in lines:
            say(line)
        for name, experiment in experiments.items():
            runs[name].append(figures[name])
            say(f"{name}: the raw engines, the same physics steps...")
            raw, steps[name] = raw_seconds(experiment)
            raws[name].append(raw)
    out: dict[str, Any] = {}
    for name in experiments:
        best = min(runs[name], key=lambda figures: figures["whole_s"])
        whole, raw = best["whole_s"], min(raws[name])
        shown = name if name == "paper" else f"sweep of {sweep_cases}"
        best_of = f"best of {repeats}"
        say(f"{shown}: whole run {whole:.2f} s, raw engines {raw:.2f} s ({best_of}): whole_ratio {whole / raw:.2f}")
        out[name] = {
            **best,
            "physics_steps": steps[name],
            "raw_s": raw,
            "whole_ratio": whole / raw,
            "repeats": repeats,
            "whole_s_runs": [figures["whole_s"] for figures in runs[name]],
            "raw_s_runs": raws[name],
        }
    out["sweep"] = {"engine": "mujoco", "plant": BENCH_PLANT, "seconds_per_case": SWEEP_SECONDS, **out["sweep"]}
    return out


def _paper():
    from harness.spec.experiment import load

    return load("paper")


def _main(argv: list[str]) -> None:
    """``python -m harness.bench_whole SWEEP_CASES paper|no-paper``: :func:`timed_run` of the paper (or not) and of
    the sweep, as one JSON line on stdout ({"figures": ..., "lines": ...}); then the process ends without its
    interpreter's teardown, as ``simxval run`` does."""
    import json
    import os
    import sys

    cases, paper = int(argv[0]), argv[1] == "paper"
    lines: list[str] = []
    figures = {"paper": timed_run("paper", _paper, lines.append)} if paper else {}
    figures["sweep"] = timed_run(f"sweep of {cases}", lambda: sweep_experiment(cases), lines.append)
    sys.stdout.write(json.dumps({"figures": figures, "lines": lines}) + "\n")
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    import sys

    _main(sys.argv[1:])
