"""Throughput benchmarks (``simxval bench``, ``make bench``). Targets live here, not in timed tests.

Per engine, on one plant (``--plant``, default pendulum3) at dt = 1 ms:

- ``raw_steps_per_s``: the engine alone through its native API in a tight Python loop: apply a torque,
  step, read (q, q') (``Engine.raw_loop``).
- ``harness_steps_per_s``: physics steps/s of ``harness.simulate`` on the same plant with control_dt = dt,
  so every physics step is also a full control tick (sensor, controller, actuator, logging): the slower of
  computed torque and model-free; ``ratio`` = harness / raw.
- ``substeps_10``: the same with control_dt = 10 dt (a 100 Hz controller on 1 kHz physics), where the
  per-tick Python cost of the controller is shared by ten engine steps.
- ``batched``: case-steps/s of ``harness.simulate_batch`` with BATCH cases in lock-step at control_dt = dt, for
  computed torque and model-free: ``case_steps_per_s`` counts the ticks (engines built: the same footing as the
  raw loop), ``case_steps_per_s_with_setup`` the whole call (building BATCH engines too). ``batched_ratio`` =
  case_steps_per_s / raw_steps_per_s, the slower controller (target: >= 0.5 on every engine, aim 0.8).
  Raw and batched runs alternate, best of 3 each, so load on a shared machine hits both alike.

Also: ``mujoco_batch`` (MuJoCo stepped through ``mujoco.batch.Batch`` on 1 and 2 threads against a loop over
each engine's own hooks: what MuJoCo's batch machinery gives), ``memory`` (the Python heap of one batch of 64
five-second cases, and with ``log_every = 10``), and ``sweep`` (cases/s of a sweep through ``run_experiment``
with 1 and 2 workers, one case at a time as before and in batches).

And ``whole`` (first, in the same process): the whole-run figures of :mod:`harness.bench_whole`, ``whole_ratio`` =
a whole ``run_experiment`` of the paper experiment and of a 200-case sweep against the raw engines doing the same
physics, with the runner's phases.
"""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any, Callable

import numpy as np

from harness.bench_whole import BENCH_PLANT, step_target, sweep_experiment, whole_figures

#: cases per batch in the batched-loop benchmarks
BENCH_BATCH = 64
#: simulated seconds of each benchmark run
BENCH_SECONDS = 4.0
#: best of this many repetitions
REPEATS = 3


def _plant(plant):
    import plants

    return plants.get(plant) if isinstance(plant, str) else plant


def raw_rate(engine: str, plant, steps: int = 20000, repeats: int = REPEATS) -> float:
    """Native-API steps/s of ``engine`` (best of ``repeats``)."""
    from harness.engines import make_engine

    sim = make_engine(engine, _plant(plant))
    try:
        return max(steps / sim.raw_loop(steps) for _ in range(repeats))
    finally:
        sim.close()


def harness_rate(engine: str, plant, controller, seconds: float = BENCH_SECONDS, substeps: int = 1) -> float:
    """Physics steps/s of ``harness.simulate`` (best of 3, dt = 1 ms, control_dt = substeps * dt)."""
    from harness.sim.loop import simulate

    plant = _plant(plant)
    best = 0.0
    for _ in range(REPEATS):
        start = time.perf_counter()
        trajectory = simulate(
            plant, engine, controller, q_ref=step_target(plant), duration=seconds, dt=1e-3, control_dt=substeps * 1e-3
        )
        elapsed = time.perf_counter() - start
        best = max(best, (len(trajectory.t) - 1) * substeps / elapsed)
    return best


def batched_run(
    engine: str,
    plant,
    make_controller: Callable[[int], Any],
    batch: int = BENCH_BATCH,
    seconds: float = BENCH_SECONDS,
    threads: int = 1,
    **kwargs: Any,
) -> dict[str, float]:
    """One ``simulate_batch`` of ``batch`` cases (controller ``make_controller(i)`` for case i), dt = control_dt =
    1 ms: ``case_steps_per_s`` over the ticks and ``case_steps_per_s_with_setup`` over the whole call."""
    from harness.sim.batch import BatchCase, simulate_batch

    plant = _plant(plant)
    target = step_target(plant)
    cases = [BatchCase(make_controller(i), target) for i in range(batch)]
    timings: dict[str, float] = {}
    start = time.perf_counter()
    trajectories = simulate_batch(
        plant, engine, cases, duration=seconds, dt=1e-3, threads=threads, timings=timings, **kwargs
    )
    whole = time.perf_counter() - start
    steps = sum(len(t.t) - 1 for t in trajectories)
    return {"case_steps_per_s": steps / timings["loop_s"], "case_steps_per_s_with_setup": steps / whole}


def _best(runs: list[dict[str, float]]) -> dict[str, float]:
    return {key: max(run[key] for run in runs) for key in runs[0]}


def engine_figures(engine: str, plant, batch: int = BENCH_BATCH, seconds: float = BENCH_SECONDS) -> dict[str, Any]:
    """Every per-engine figure of the module docstring."""
    import warnings

    import controllers

    plant = _plant(plant)
    gamma = 0.5 * controllers.gamma_bound(plant, 1e-3)
    gamma_10 = 0.5 * controllers.gamma_bound(plant, 1e-2)

    def computed_torque(i: int = 0):
        return controllers.ComputedTorque(kp=25.0, kd=10.0)

    def model_free(i: int = 0):
        return controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0)

    raws, batched_ct, batched_mf = [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", controllers.GammaWarning)
        batched_run(engine, plant, model_free, batch=2, seconds=0.05)  # warm-up: imports, model check, caches
        for _ in range(REPEATS):  # alternating, so that a load change on the machine hits raw and batched alike
            raws.append(raw_rate(engine, plant, repeats=1))
            batched_ct.append(batched_run(engine, plant, computed_torque, batch, seconds))
            batched_mf.append(batched_run(engine, plant, model_free, batch, seconds))
        raw = max(raws)
        ct, mf = _best(batched_ct), _best(batched_mf)
        h_ct = harness_rate(engine, plant, computed_torque(), seconds)
        h_mf = harness_rate(engine, plant, model_free(), seconds)
        h_ct10 = harness_rate(engine, plant, computed_torque(), seconds, substeps=10)
        h_mf10 = harness_rate(
            engine, plant, controllers.ModelFree(gamma=gamma_10, kp=25.0, kd=10.0), seconds, substeps=10
        )
    slower = min(ct["case_steps_per_s"], mf["case_steps_per_s"])
    return {
        "raw_steps_per_s": raw,
        "harness_steps_per_s": min(h_ct, h_mf),
        "harness_computed_torque_steps_per_s": h_ct,
        "harness_model_free_steps_per_s": h_mf,
        "ratio": min(h_ct, h_mf) / raw,
        "ratio_computed_torque": h_ct / raw,
        "ratio_model_free": h_mf / raw,
        "substeps_10": {
            "harness_steps_per_s": min(h_ct10, h_mf10),
            "ratio": min(h_ct10, h_mf10) / raw,
            "ratio_computed_torque": h_ct10 / raw,
            "ratio_model_free": h_mf10 / raw,
        },
        "batched": {
            "batch": batch,
            "computed_torque": {**ct, "batched_ratio": ct["case_steps_per_s"] / raw},
            "model_free": {**mf, "batched_ratio": mf["case_steps_per_s"] / raw},
            "case_steps_per_s": slower,
        },
        "batched_ratio": slower / raw,
        "batched_ratio_computed_torque": ct["case_steps_per_s"] / raw,
        "batched_ratio_model_free": mf["case_steps_per_s"] / raw,
        "batched_ratio_with_setup": min(ct["case_steps_per_s_with_setup"], mf["case_steps_per_s_with_setup"]) / raw,
    }


def mujoco_batch_figures(plant, batch: int = BENCH_BATCH, ticks: int = 2000) -> dict[str, float]:
    """Case-steps/s of stepping ``batch`` MuJoCo engines (zero torque, no controller) through the engine
    template's hook loop and through ``mujoco.batch.Batch`` with 1 and 2 threads (best of 3 each)."""
    from harness.engines import BatchStepper, make_engine

    plant = _plant(plant)
    engines = [make_engine("mujoco", plant) for _ in range(batch)]
    try:
        rows = np.arange(batch)
        tau = np.zeros((batch, plant.n))
        steppers = {
            "hooks_steps_per_s": lambda: BatchStepper(engines),
            "batch_1_thread_steps_per_s": lambda: type(engines[0]).batch_stepper(engines, 1),
            "batch_2_threads_steps_per_s": lambda: type(engines[0]).batch_stepper(engines, 2),
        }
        out = {name: 0.0 for name in steppers}
        for _ in range(REPEATS):
            for name, make in steppers.items():
                stepper = make()
                start = time.perf_counter()
                for _ in range(ticks):
                    stepper.step(rows, tau, 1)
                out[name] = max(out[name], batch * ticks / (time.perf_counter() - start))
                stepper.close()
    finally:
        for engine in engines:
            engine.close()
    out["batch"] = batch
    return out


def memory_figures(plant, engine: str = "mujoco", batch: int = 64, seconds: float = 5.0) -> dict[str, float]:
    """Peak Python heap (tracemalloc, MB) of one ``simulate_batch`` of ``batch`` model-free cases of ``seconds``
    each at 1 ms, with every tick logged and with ``log_every = 10``; and the logs' own size per case."""
    import tracemalloc
    import warnings

    import controllers

    plant = _plant(plant)
    gamma = 0.5 * controllers.gamma_bound(plant, 1e-3)
    out: dict[str, float] = {"batch": batch, "seconds": seconds}
    for every in (1, 10):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", controllers.GammaWarning)
            tracemalloc.start()
            trajectories = batched_run(
                engine,
                plant,
                lambda i: controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0),
                batch,
                seconds,
                log_every=every,
            )
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        del trajectories
        out[f"peak_mb_log_every_{every}"] = peak / 1e6
        ticks = int(seconds / 1e-3) // every + 2
        out[f"logs_mb_per_case_log_every_{every}"] = 5 * ticks * plant.n * 8 / 1e6
    return out


def sweep_rate(
    workers: int, cases: int = 40, engine: str = "mujoco", batch: int | str = 1, plant: str = BENCH_PLANT
) -> float:
    """Cases/s of a sweep of ``cases`` model-free cases (2 s each) with ``workers`` processes and ``batch`` cases per
    batch (1: one case at a time, as before batching; "auto": the runner's choice)."""
    from harness.run.experiment import run_experiment

    experiment = sweep_experiment(cases, engine, plant)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run_experiment(experiment, out, executor="process", workers=workers, progress=False, report=False, batch=batch)
        return cases / (time.perf_counter() - start)


def _sweep_figures(sweep_engine: str, plant: str, sweep_cases: int) -> dict[str, Any]:
    """The ``sweep`` figures: cases/s with 1 and 2 workers, one case at a time and batched."""
    sweep_rate(2, cases=4, engine=sweep_engine, plant=plant)  # warm-up: imports, URDF cache, page cache
    one = sweep_rate(1, sweep_cases, sweep_engine, 1, plant)
    two = sweep_rate(2, sweep_cases, sweep_engine, 1, plant)
    one_b = sweep_rate(1, sweep_cases, sweep_engine, "auto", plant)
    two_b = sweep_rate(2, sweep_cases, sweep_engine, "auto", plant)
    return {
        "cases": sweep_cases,
        "engine": sweep_engine,
        "cases_per_s_1_worker": one,
        "cases_per_s_2_workers": two,
        "speedup": two / one,
        "batched": {
            "cases_per_s_1_worker": one_b,
            "cases_per_s_2_workers": two_b,
            "speedup": two_b / one_b,
            "gain_1_worker": one_b / one,
            "gain_2_workers": two_b / two,
        },
    }


def run_bench(
    engines: list[str] | None = None,
    sweep: bool = True,
    plant: str = BENCH_PLANT,
    batch: int = BENCH_BATCH,
    seconds: float = BENCH_SECONDS,
    memory: bool = True,
    sweep_cases: int = 40,
    whole: bool = True,
    whole_only: bool = False,
    say: Callable[[str], None] = lambda line: None,
) -> dict[str, Any]:
    """All benchmarks; JSON-friendly: ``{"whole": {...}, "engines": {name: {...}}, "sweep": {...}, "machine":
    {...}, ...}``. ``whole``: the whole-run figures (first, so that they pay the imports a run pays);
    ``whole_only``: those alone. ``say`` gets one progress line per benchmark and per phase of a whole run."""
    from harness.engines import engine_names

    out: dict[str, Any] = {"plant": plant, "machine": {"cpus": os.cpu_count(), "load_average": list(os.getloadavg())}}
    if whole or whole_only:
        out["whole"] = whole_figures(say)
    if not whole_only:
        chosen = engines or engine_names(builtin_only=True)
        out.update(dt=1e-3, batch=batch, seconds=seconds, engines={})
        for engine in chosen:
            say(f"engine figures: {engine}")
            out["engines"][engine] = engine_figures(engine, plant, batch, seconds)
        if "mujoco" in chosen:
            say("mujoco.batch figures")
            out["mujoco_batch"] = mujoco_batch_figures(plant, batch)
        if memory:
            say("memory figures")
            out["memory"] = memory_figures(plant, "mujoco" if "mujoco" in chosen else chosen[0])
        if sweep:
            say("sweep figures")
            out["sweep"] = _sweep_figures("mujoco" if "mujoco" in chosen else chosen[0], plant, sweep_cases)
    out["machine"]["load_average_after"] = list(os.getloadavg())
    return out
