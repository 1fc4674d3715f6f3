"""Throughput benchmarks (``simxval bench``, ``make bench``). Targets live here, not in timed tests.

- ``raw_steps_per_s``: the engine alone through its native API in a tight Python loop: apply a torque,
  step, read (q, q') (``Engine.raw_loop``).
- ``harness_steps_per_s``: physics steps/s of ``harness.simulate`` on the same plant with control_dt = dt,
  so every physics step is also a full control tick (sensor, controller, actuator, logging): the slower of
  computed torque and model-free; ``ratio`` = harness / raw (the issue's target: >= 0.5).
- ``substeps_10``: the same with control_dt = 10 dt (a 100 Hz controller on 1 kHz physics), where the
  per-tick Python cost of the controller is shared by ten engine steps.
- the sweep throughput in cases/s with 1 and 2 workers on a 40-case sweep.
"""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any

import numpy as np

BENCH_PLANT = "pendulum3"


def raw_rate(engine: str, plant, steps: int = 20000) -> float:
    """Native-API steps/s of ``engine`` (best of 3)."""
    from harness.engines import make_engine

    sim = make_engine(engine, plant)
    try:
        best = 0.0
        for _ in range(3):
            elapsed = sim.raw_loop(steps)
            best = max(best, steps / elapsed)
        return best
    finally:
        sim.close()


def harness_rate(engine: str, plant, controller, seconds: float = 4.0, substeps: int = 1) -> float:
    """Physics steps/s of ``harness.simulate`` (best of 3, dt = 1 ms, control_dt = substeps * dt)."""
    from harness.loop import simulate

    best = 0.0
    target = np.array(plant.q0) + np.eye(plant.n)[0] * 0.5
    for _ in range(3):
        start = time.perf_counter()
        trajectory = simulate(plant, engine, controller, q_ref=target, duration=seconds, dt=1e-3, control_dt=substeps * 1e-3)
        elapsed = time.perf_counter() - start
        best = max(best, (len(trajectory.t) - 1) * substeps / elapsed)
    return best


def sweep_rate(workers: int, cases: int = 40, engine: str = "mujoco") -> float:
    """Cases/s of a sweep of ``cases`` model-free cases on pendulum3 (2 s each) with ``workers`` processes."""
    from harness.experiments import parse
    from harness.runner import run_experiment

    fractions = ", ".join(f"{0.1 + 0.8 * i / (cases - 1):.6f}" for i in range(cases))
    text = f"""
[experiment]
name = "bench_sweep"
engines = ["{engine}"]
[[scenario]]
name = "step"
plant = "{BENCH_PLANT}"
target = [0.5, 0.0, 0.0]
duration = 2.0
[[controller]]
label = "model_free"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [{fractions}] }}
"""
    experiment = parse(text, source="bench sweep")
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run_experiment(experiment, out, executor="process", workers=workers, progress=False, report=False)
        return cases / (time.perf_counter() - start)


def run_bench(engines: list[str] | None = None, sweep: bool = True) -> dict[str, Any]:
    """All benchmarks; JSON-friendly: ``{"engines": {name: {...}}, "sweep": {...}, "machine": {...}}``."""
    import controllers
    import plants
    from harness.engines import engine_names

    plant = plants.get(BENCH_PLANT)
    gamma = 0.5 * controllers.gamma_bound(plant, 1e-3)
    out: dict[str, Any] = {"plant": BENCH_PLANT, "dt": 1e-3, "engines": {}, "machine": {"cpus": os.cpu_count()}}
    gamma_10 = 0.5 * controllers.gamma_bound(plant, 1e-2)
    for engine in engines or engine_names(builtin_only=True):
        raw = raw_rate(engine, plant)
        ct = harness_rate(engine, plant, controllers.ComputedTorque(kp=25.0, kd=10.0))
        mf = harness_rate(engine, plant, controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0))
        ct10 = harness_rate(engine, plant, controllers.ComputedTorque(kp=25.0, kd=10.0), substeps=10)
        mf10 = harness_rate(engine, plant, controllers.ModelFree(gamma=gamma_10, kp=25.0, kd=10.0), substeps=10)
        out["engines"][engine] = {
            "raw_steps_per_s": raw,
            "harness_steps_per_s": min(ct, mf),
            "harness_computed_torque_steps_per_s": ct,
            "harness_model_free_steps_per_s": mf,
            "ratio": min(ct, mf) / raw,
            "ratio_computed_torque": ct / raw,
            "ratio_model_free": mf / raw,
            "substeps_10": {
                "harness_steps_per_s": min(ct10, mf10),
                "ratio": min(ct10, mf10) / raw,
                "ratio_computed_torque": ct10 / raw,
                "ratio_model_free": mf10 / raw,
            },
        }
    if sweep:
        sweep_rate(2, cases=4)  # warm-up: imports, URDF cache, page cache
        one = sweep_rate(1)
        two = sweep_rate(2)
        out["sweep"] = {"cases": 40, "cases_per_s_1_worker": one, "cases_per_s_2_workers": two, "speedup": two / one}
    return out
