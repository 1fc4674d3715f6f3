"""The batched closed loop: B cases of one plant, engine, dt and control_dt in lock-step (:func:`simulate_batch`).

Every tick is ``harness.sim.loop.simulate``'s tick for all B cases at once - the same code, the lock-step loop of
:mod:`harness.sim.lockstep` applying the rules of :mod:`harness.sim.tick`: one engine instance per case, their states
gathered into (B, n) arrays, the sensor noise drawn per case from that case's own ``numpy.random.default_rng(seed)``
(``rng.normal(0, 1, (K, n))`` yields the values of K draws of n, so a case's noise never depends on its batch),
quantisation, the controller and its estimator evaluated once over the batch (``controllers.batch``), the torque
limits per case, the engines stepped under the engine template's rules (``BatchStepper``: MuJoCo's batch machinery,
or each engine's hooks) and logs preallocated as (B, ticks, n). A case that diverges stops alone, with the status,
time and message ``simulate`` gives it; the others go on. The results are
:class:`harness.sim.trajectory.Trajectory` objects identical to ``simulate``'s, plus ``settings["loop"]["batch"]``:
the batch size, the path the case's controller ran ("vectorised", or "per-case" for a controller class without a
``batch`` form, which keeps its scalar results) and how the engines were stepped.

Why: about 15 us of every ``simulate`` tick is Python, against 2.5 us for a MuJoCo step of pendulum3; here that cost
is paid once per tick for the whole batch.

Memory: logs hold 5 (ticks, n) float64 arrays per case (plus 2 (ticks,) for a constrained plant); a 5 s case of
pendulum3 at 1 ms is 0.6 MB, so 64 of them 38 MB. ``log_every = N`` keeps every N-th tick (and the last), bounding
the logs of long runs; it is recorded as ``settings["loop"]["log_every"]``.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from harness.engines import EngineSettings, PhysicsError, make_engine, settings_from
from harness.sim.inputs import (
    BatchCase,
    CaseInputs,
    LoopError,
    check_controller,
    control_substeps,
    loop_record,
    prepare_case,
    resolve_plant,
)
from harness.sim.lockstep import Lockstep, checked_model, run_settings
from harness.sim.tick import NOISE_CHUNK_TICKS, prime_controller
from harness.sim.trajectory import Trajectory

if TYPE_CHECKING:
    from plants import Plant

__all__ = ["NOISE_CHUNK_TICKS", "PUBLIC_STEP", "BatchCase", "simulate_batch"]

#: How engines without a batch stepper (not built on EngineBase) are stepped: their public step() one by one.
PUBLIC_STEP = "Engine.step per case"


def _case_inputs(case: BatchCase, plant: "Plant", duration: float | None, control_dt: float) -> CaseInputs:
    """The checks of ``simulate``, with its messages, for a case of the batch (its own duration, or the batch's)."""
    duration = case.duration if case.duration is not None else duration
    if duration is None:
        raise LoopError("duration: give simulate_batch(duration=...) or each BatchCase its own duration (s)")
    return prepare_case(case, plant, control_dt, duration)


def _check_cases(cases: Sequence[BatchCase], log_every: int) -> None:
    """LoopError unless ``cases`` is a non-empty list of BatchCase with distinct controllers, and ``log_every`` a
    whole number >= 1."""
    if isinstance(cases, BatchCase) or not isinstance(cases, Sequence) or not cases:
        raise LoopError(
            f"cases is {'empty' if isinstance(cases, Sequence) and not cases else f'a {type(cases).__name__}'}; "
            "simulate_batch needs at least one case: a list of harness.sim.batch.BatchCase(controller, q_ref)"
        )
    for i, case in enumerate(cases):
        if not isinstance(case, BatchCase):
            raise LoopError(
                f"cases[{i}] is a {type(case).__name__}, not a BatchCase; wrap each controller as "
                "harness.sim.batch.BatchCase(controller, q_ref, ...)"
            )
        check_controller(case.controller, f"cases[{i}].controller")
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or log_every < 1:
        raise LoopError(f"log_every = {log_every!r}; give a whole number of control ticks >= 1")
    if len({id(case.controller) for case in cases}) != len(cases):
        raise LoopError("the same controller instance appears in two cases of a batch; each case needs its own")


class _PublicStepper:
    """Engines that implement only the Engine protocol: each case's ``step`` and ``get_state``."""

    method = PUBLIC_STEP

    def __init__(self, engines: list) -> None:
        self.engines = engines

    def state(self, rows) -> tuple[np.ndarray, np.ndarray]:
        states = [self.engines[row].get_state() for row in rows]
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def step(self, rows, tau, n_steps):
        failures = {}
        for position, (row, torque) in enumerate(zip(rows, tau)):
            try:
                self.engines[row].step(torque, n_steps)
            except PhysicsError as exc:
                failures[position] = exc
        q, qd = self.state(rows)
        return q, qd, failures

    def close(self) -> None:
        pass


def simulate_batch(
    plant: "Plant | str",
    engine: str,
    cases: Sequence[BatchCase],
    *,
    duration: float | None = None,
    dt: float = 1e-3,
    control_dt: float | None = None,
    check_model: bool = True,
    settings: EngineSettings | None = None,
    log_every: int = 1,
    threads: int = 1,
    timings: dict[str, float] | None = None,
    **engine_settings: Any,
) -> list[Trajectory]:
    """Run B cases of ``plant`` on engine ``engine`` in lock-step; one :class:`harness.sim.loop.Trajectory` per case, in
    order, identical to ``harness.simulate`` with the same arguments (see the module docstring).

    Args:
        plant, engine, dt, control_dt, check_model, settings, engine_settings: as ``harness.simulate``, shared by
            every case (the model check runs once, on the first case's engine).
        cases: the :class:`BatchCase` of each case (its controller, reference, start, limits, noise, seed).
        duration: simulated time in s of every case without its own.
        log_every: keep every N-th control tick in the logs (1: every tick), and the last tick recorded; bounds
            the memory of long runs (recorded as ``settings["loop"]["log_every"]`` when > 1).
        threads: threads for an engine's own batch machinery (MuJoCo: ``mujoco.batch.Batch``; 1 = the caller's).
        timings: a dict to receive wall times in s: ``setup_s`` (building the B engines, the model check, the
            controllers' resets) and ``loop_s`` (the ticks), for benchmarks.

    Raises LoopError for inconsistent settings of any case, before anything runs; an error raised by a controller or
    an engine (not a divergence, which is a case's status) ends the whole batch.
    """
    from controllers.batch import batch_controllers

    plant = resolve_plant(plant)
    _check_cases(cases, log_every)
    control_dt = dt if control_dt is None else control_dt
    substeps = control_substeps(dt, control_dt)
    inputs = [_case_inputs(case, plant, duration, control_dt) for case in cases]
    every = int(log_every)
    physics = settings_from(settings, dt=dt, **engine_settings)
    constraints = plant.constraint_model() if plant.constraints else None

    started = time.perf_counter()
    sims: list = []
    stepper = None
    model_record: dict[str, Any] = {"checked": False}
    try:
        for _ in cases:
            sims.append(make_engine(engine, plant, physics))
        if check_model:
            model_record = checked_model(plant, engine, physics.gravity, sims[0])
        for sim, p in zip(sims, inputs):
            sim.set_state(p.q_start, p.qd_start)
        for case, p in zip(cases, inputs):
            prime_controller(case.controller, plant, p.q_start, control_dt)
        controller = batch_controllers([case.controller for case in cases])
        paths, estimator_paths = list(controller.paths), list(controller.estimator_paths)
        make_stepper = getattr(type(sims[0]), "batch_stepper", None)
        stepper = make_stepper(sims, threads) if callable(make_stepper) else _PublicStepper(sims)
        names = [case.controller.name for case in cases]
        loop = Lockstep(
            inputs,
            controller,
            stepper,
            names.__getitem__,
            control_dt=control_dt,
            substeps=substeps,
            every=every,
            constraints=constraints,
        )
        looping = time.perf_counter()
        loop.run()
        if timings is not None:
            timings.update(setup_s=looping - started, loop_s=time.perf_counter() - looping)
        records = [sim.settings_record() for sim in sims]
    finally:
        if stepper is not None:
            stepper.close()
        for sim in sims:
            sim.close()

    stepping = getattr(stepper, "method", PUBLIC_STEP)

    def settings_of(i: int) -> dict[str, Any]:
        record = loop_record(inputs[i], dt=dt, control_dt=control_dt, substeps=substeps)
        record["batch"] = {
            "size": len(cases),
            "path": paths[i],
            "estimator_path": estimator_paths[i],
            "stepping": stepping,
            "threads": threads,
        }
        if every > 1:
            record["log_every"] = every
        return run_settings(records[i], record, cases[i].controller, plant, dict(model_record))

    return loop.trajectories(plant, engine, settings_of)
