"""Whole-run benchmarks (``simxval bench``'s ``whole`` figures): what a user waits for against what the engines cost.

For the paper experiment and for a sweep of ``SWEEP_CASES`` MuJoCo model-free cases (pendulum3, a grid of
gamma_fraction values, 2 s each):

- ``whole_s``: wall time of ``run_experiment`` with the serial executor (one worker, in this process), the report
  included, plus the imports it needed that this process had not yet done (``phases["imports"]``). As any
  one-worker run with a report, it draws each scenario's figures in the early worker (``harness.report.early``)
  once that scenario's cases are stored, on the core the cases leave idle;
- ``raw_s``: wall time of the raw engines doing the same physics: each case's plant built on its engine (the
  case's dt and engine settings) and stepped as many physics steps as the case takes, at zero torque through the
  engine's native loop (``Engine.raw_loop``), then closed, one case after the other in one loop;
- ``whole_ratio`` = whole_s / raw_s (targets: <= 3 for the paper, aim 2; <= 2 for the sweep);
- ``phases``: seconds of the runner's own phases (``harness.run.timing``: imports, model check, cases, store,
  audit, compare, report), each without the phases inside it (the cases without their store), and ``other``: the
  rest of whole_s (planning, gain warnings, claiming the folder, the summary). With the early worker the cases'
  files are written in its process (``EarlyFigures.store``): ``store`` is then cases.parquet and whatever the
  worker left.

The paper runs first, so its ``imports`` are those of a fresh ``simxval run`` once the CLI has started; the sweep
after it finds them done (its figure is then the run alone).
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


def whole_run(name: str, load: Callable[[], Any], say: Callable[[str], None]) -> dict[str, Any]:
    """The whole-run figures of one experiment: ``load()`` gives it (its imports are timed as imports), ``name``
    names it in the progress lines ``say`` prints."""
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
    say(f"{name}: the raw engines, the same physics steps...")
    raw, steps = raw_seconds(experiment)
    say(f"{name}: whole run {whole:.2f} s, raw engines {raw:.2f} s ({steps} steps): whole_ratio {whole / raw:.2f}")
    return {
        "cases": summary.cases,
        "statuses": summary.statuses,
        "physics_steps": steps,
        "whole_s": whole,
        "raw_s": raw,
        "whole_ratio": whole / raw,
        "phases": shown,
    }


def _paper():
    from harness.spec.experiment import load

    return load("paper")


def whole_figures(say: Callable[[str], None] = lambda line: None, sweep_cases: int = SWEEP_CASES) -> dict[str, Any]:
    """``{"paper": {...}, "sweep": {...}}``, each as :func:`whole_run` gives it (the paper first); ``say`` gets a
    progress line per phase."""
    return {
        "paper": whole_run("paper", _paper, say),
        "sweep": {
            "engine": "mujoco",
            "plant": BENCH_PLANT,
            "seconds_per_case": SWEEP_SECONDS,
            **whole_run(f"sweep of {sweep_cases}", lambda: sweep_experiment(sweep_cases), say),
        },
    }
