"""Throughput benchmarks (``simxval bench``, ``make bench``). Targets live here, not in timed tests.

Per engine, on one plant (``--plant``, default pendulum3) at dt = 1 ms:

- ``raw_steps_per_s``: the engine alone through its native API in a tight Python loop: apply a torque,
  step, read (q, q') (``Engine.raw_loop``).
- ``harness_steps_per_s``: physics steps/s of ``harness.simulate`` on the same plant with control_dt = dt,
  so every physics step is also a full control tick (sensor, controller, actuator, logging): the slower of
  computed torque and model-free; ``ratio`` = harness / raw.
- ``substeps_10``: the same with control_dt = 10 dt (a 100 Hz controller on 1 kHz physics), where the
  per-tick Python cost of the controller is shared by ten engine steps.
- ``batched``: case-steps/s of ``harness.simulate_batch`` with BATCH cases in lock-step at control_dt = dt (BATCH:
  the engine's own ``--batch auto`` limit, 64 on MuJoCo and 16 on DART, Drake and PyBullet, whose calls slow down
  past it: ``harness.engines.table``; recorded as ``batched.batch``), for
  computed torque and model-free: ``case_steps_per_s`` counts the ticks (engines built: the same footing as the
  raw loop), ``case_steps_per_s_with_setup`` the whole call (building BATCH engines too). ``batched_ratio`` =
  case_steps_per_s / raw_steps_per_s, the slower controller (target: >= 0.5 on every engine, aim 0.8).
  Raw and batched runs alternate, best of 3 each, so load on a shared machine hits both alike.
- ``api_bound``: case-steps/s of a loop of only the engine's own calls a batched tick needs (set the torque, step,
  read (q, q')) over the same BATCH engines (``BatchStepper.api_loop``), alternated with the runs above;
  ``batched_to_api_bound`` = the slower controller's batched case-steps/s / api_bound (what the harness reaches of
  the most any batched loop could on that engine), ``api_bound_ratio`` = api_bound / raw (what B engines cost
  against one: caches).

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
from harness.engines.table import auto_batch_limit

#: What each figure of ``simxval bench`` means (printed under its table and in ``simxval bench --help``).
BENCH_LEGEND = (
    (
        "raw",
        "physics steps/s of the engine alone through its native API in a tight Python loop: set a torque, "
        "step, read (q, q')",
    ),
    (
        "harness CT / MF",
        "physics steps/s of harness.simulate, one case, control_dt = dt (every physics step is a "
        "full control tick: sensor, controller, limits, logs), computed torque / model-free",
    ),
    ("ratio", "harness / raw: 1 would be a harness that costs nothing over the engine"),
    (
        "ratio_10 (10:1)",
        "the same with control_dt = 10 dt (a 100 Hz controller on 1 kHz physics); it can exceed 1, "
        "since raw sets the torque and reads the state every step and the harness once a tick",
    ),
    (
        "batched CT / MF",
        "case-steps/s of harness.simulate_batch, BATCH cases in lock-step at control_dt = dt, over "
        "the ticks (engines built, as for raw)",
    ),
    ("batched_ratio", "batched / raw, the slower controller (target >= 0.5 on every engine, aim 0.8)"),
    (
        "api_bound",
        "case-steps/s of a loop of only the engine's own calls a batched tick needs (set torque, step, "
        "read state) over the same BATCH engines, case after case: the most a batched loop of them can reach (MuJoCo's "
        "mujoco.batch steps them in one call and can pass it)",
    ),
    ("batched/api", "batched (slower controller) / api_bound: the share of the engine's own bound the harness reaches"),
    (
        "whole_ratio",
        "wall time of a whole run (simxval run paper, one worker, report included, its figures drawn by the early "
        "worker on the idle core as each scenario ends; and a 200-case sweep) / wall time of the raw engines building "
        "and stepping the same cases' physics steps",
    ),
)


def legend_text(width: int = 0) -> str:
    """:data:`BENCH_LEGEND` as "name: meaning" lines (``width``: the name column's width, 0 for none)."""
    return "\n".join(f"{name + ':':<{width}} {meaning}" for name, meaning in BENCH_LEGEND)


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


def api_bound_rate(engine: str, plant, batch: int = BENCH_BATCH, ticks: int | None = None) -> tuple[float, str]:
    """Case-steps/s of ``ticks`` lock-step ticks of only ``engine``'s own calls over ``batch`` fresh engines
    (``BatchStepper.api_loop``: set torque, step, read state per case), and what it called."""
    from harness.engines import make_engine

    plant = _plant(plant)
    ticks = ticks or max(100, 64000 // batch)
    engines = [make_engine(engine, plant) for _ in range(batch)]
    stepper = None
    try:
        stepper = type(engines[0]).batch_stepper(engines, 1)
        return batch * ticks / stepper.api_loop(ticks), stepper.api_calls
    finally:
        if stepper is not None:
            stepper.close()
        for sim in engines:
            sim.close()


def _best(runs: list[dict[str, float]]) -> dict[str, float]:
    return {key: max(run[key] for run in runs) for key in runs[0]}


#: Progress units of one engine's figures (``engine_figures``' ``tick`` calls)
ENGINE_UNITS = 2 + 4 * REPEATS + 4


def engine_figures(
    engine: str,
    plant,
    batch: int = BENCH_BATCH,
    seconds: float = BENCH_SECONDS,
    tick: Callable[[str], None] = lambda what: None,
) -> dict[str, Any]:
    """Every per-engine figure of the module docstring; ``tick(what)`` after each of its ENGINE_UNITS runs."""
    import warnings

    import controllers

    plant = _plant(plant)
    gamma = 0.5 * controllers.gamma_bound(plant, 1e-3)
    gamma_10 = 0.5 * controllers.gamma_bound(plant, 1e-2)

    def computed_torque(i: int = 0):
        return controllers.ComputedTorque(kp=25.0, kd=10.0)

    def model_free(i: int = 0):
        return controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0)

    def done(what: str, value):
        tick(f"{engine}: {what}")
        return value

    raws, batched_ct, batched_mf, bounds = [], [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", controllers.GammaWarning)
        done("warm-up", batched_run(engine, plant, model_free, batch=2, seconds=0.05))  # imports, model check, caches
        calls = done("api warm-up", api_bound_rate(engine, plant, batch, ticks=10))[1]
        for _ in range(REPEATS):  # alternating, so that a load change on the machine hits every figure alike
            raws.append(done("raw", raw_rate(engine, plant, repeats=1)))
            bounds.append(done("api_bound", api_bound_rate(engine, plant, batch)[0]))
            batched_ct.append(done("batched CT", batched_run(engine, plant, computed_torque, batch, seconds)))
            batched_mf.append(done("batched MF", batched_run(engine, plant, model_free, batch, seconds)))
        raw, api = max(raws), max(bounds)
        ct, mf = _best(batched_ct), _best(batched_mf)
        h_ct = done("harness CT", harness_rate(engine, plant, computed_torque(), seconds))
        h_mf = done("harness MF", harness_rate(engine, plant, model_free(), seconds))
        h_ct10 = done("harness CT 10:1", harness_rate(engine, plant, computed_torque(), seconds, substeps=10))
        h_mf10 = done(
            "harness MF 10:1",
            harness_rate(engine, plant, controllers.ModelFree(gamma=gamma_10, kp=25.0, kd=10.0), seconds, substeps=10),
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
        "api_bound": {"batch": batch, "case_steps_per_s": api, "calls": calls},
        "api_bound_steps_per_s": api,
        "api_bound_ratio": api / raw,
        "batched_to_api_bound": slower / api,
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


class _Steps:
    """Counts ``run_bench``'s progress units: ``progress(done, total, what)`` after each, ``say(line)`` per
    benchmark."""

    def __init__(self, total: int, say: Callable[[str], None], progress: Callable[[int, int, str], None]) -> None:
        self.total, self.done, self.say, self.progress = total, 0, say, progress

    def start(self, what: str) -> None:
        self.say(what)
        self.progress(self.done, self.total, what)

    def tick(self, what: str, units: int = 1) -> None:
        self.done += units
        self.progress(self.done, self.total, what)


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
    progress: Callable[[int, int, str], None] = lambda done, total, what: None,
) -> dict[str, Any]:
    """All benchmarks; JSON-friendly: ``{"whole": {...}, "engines": {name: {...}}, "sweep": {...}, "machine":
    {...}, ...}``. ``whole``: the whole-run figures (first, so that they pay the imports a run pays);
    ``whole_only``: those alone. ``say`` gets one progress line per benchmark and per phase of a whole run;
    ``progress(done, total, what)`` the units done of the whole bench (for a progress bar)."""
    from harness.engines import engine_names

    chosen = [] if whole_only else (engines or engine_names(builtin_only=True))
    extras = [] if whole_only else ["mujoco"] * ("mujoco" in chosen) + ["memory"] * memory + ["sweep"] * sweep
    steps = _Steps(2 * (whole or whole_only) + ENGINE_UNITS * len(chosen) + len(extras), say, progress)
    out: dict[str, Any] = {"plant": plant, "machine": {"cpus": os.cpu_count(), "load_average": list(os.getloadavg())}}
    if whole or whole_only:
        steps.start("whole-run figures")
        out["whole"] = whole_figures(lambda line: (say(line), progress(steps.done, steps.total, line)))
        steps.tick("whole-run figures", 2)
    if not whole_only:
        out.update(dt=1e-3, batch=batch, seconds=seconds, engines={})
        for engine in chosen:
            steps.start(f"engine figures: {engine}")
            own = auto_batch_limit(engine, batch)  # what --batch auto runs on that engine
            out["engines"][engine] = engine_figures(engine, plant, own, seconds, tick=steps.tick)
        if "mujoco" in chosen:
            steps.start("mujoco.batch figures")
            out["mujoco_batch"] = mujoco_batch_figures(plant, batch)
            steps.tick("mujoco.batch figures")
        if memory:
            steps.start("memory figures")
            out["memory"] = memory_figures(plant, "mujoco" if "mujoco" in chosen else chosen[0])
            steps.tick("memory figures")
        if sweep:
            steps.start("sweep figures")
            out["sweep"] = _sweep_figures("mujoco" if "mujoco" in chosen else chosen[0], plant, sweep_cases)
            steps.tick("sweep figures")
    out["machine"]["load_average_after"] = list(os.getloadavg())
    return out


class BenchBar:
    """A rich progress bar for ``run_bench`` on stderr: ``update(done, total, what)`` is its ``progress``,
    ``line(text)`` its ``say`` (printed above the bar); use as a context manager."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(
            TextColumn("[bold]bench"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.description}"),
            console=Console(stderr=True),
            transient=True,
        )
        self._task = self._bar.add_task("", total=None)

    def __enter__(self) -> "BenchBar":
        self._bar.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._bar.stop()

    def update(self, done: int, total: int, what: str) -> None:
        self._bar.update(self._task, completed=done, total=total, description=what)

    def line(self, text: str) -> None:
        self._bar.console.print(f"bench: {text}", highlight=False, markup=False)
