"""The batched closed loop: B cases of one plant, engine, dt and control_dt in lock-step (:func:`simulate_batch`).

Every tick is ``harness.sim.loop.simulate``'s tick for all B cases at once: one engine instance per case, their states
gathered into (B, n) arrays, the sensor noise drawn per case from that case's own ``numpy.random.default_rng(seed)``
(``rng.normal(0, 1, (K, n))`` yields the values of K draws of n, so a case's noise never depends on its batch),
quantisation, the controller and its estimator evaluated once over the batch (``controllers.batch``), the torque
limits per case, the engines stepped under the engine template's rules (``BatchStepper``: MuJoCo's batch machinery,
or each engine's hooks) and logs preallocated as (B, ticks, n). A case that diverges stops alone, with the status,
time and message ``simulate`` gives it; the others go on. The results are :class:`harness.sim.loop.Trajectory` objects
identical to ``simulate``'s, plus ``settings["loop"]["batch"]``: the batch size, the path the case's controller ran
("vectorised", or "per-case" for a controller class without a ``batch`` form, which keeps its scalar results) and
how the engines were stepped.

Why: about 15 us of every ``simulate`` tick is Python, against 2.5 us for a MuJoCo step of pendulum3; here that cost
is paid once per tick for the whole batch.

Memory: logs hold 5 (ticks, n) float64 arrays per case (plus 2 (ticks,) for a constrained plant); a 5 s case of
pendulum3 at 1 ms is 0.6 MB, so 64 of them 38 MB. ``log_every = N`` keeps every N-th tick (and the last), bounding
the logs of long runs; it is recorded as ``settings["loop"]["log_every"]``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from controllers.base import BatchMeasurement
from harness.engines import EngineSettings, PhysicsError, make_engine, settings_from
from harness.sim.loop import (
    STATUS_DIVERGED,
    STATUS_OK,
    LoopError,
    ReferenceLike,
    Trajectory,
    _limits,
    _reference_function,
    _state_vector,
    check_controller,
    control_substeps,
)

if TYPE_CHECKING:
    from controllers.base import Controller
    from plants import Plant

#: Noise is drawn for this many ticks at a time per case (the same values as one draw per tick).
NOISE_CHUNK_TICKS = 1024
#: How engines without a batch stepper (not built on EngineBase) are stepped: their public step() one by one.
PUBLIC_STEP = "Engine.step per case"


@dataclass(frozen=True)
class BatchCase:
    """One case of a batch: its controller and its own arguments of ``harness.simulate`` (same meaning, units and
    defaults). ``duration`` (s) overrides the batch's; each case needs its own controller instance."""

    controller: "Controller"
    q_ref: ReferenceLike
    q0: Sequence[float] | None = None
    qd0: Sequence[float] | None = None
    torque_limits: Sequence[float] | float | str | None = None
    noise_std: float | Sequence[float] = 0.0
    quantization: float = 0.0
    seed: int = 0
    duration: float | None = None


@dataclass
class _Prepared:
    """A case's checked inputs."""

    ticks: int
    reference: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
    constant_target: np.ndarray | None
    limits: np.ndarray | None
    q_start: np.ndarray
    qd_start: np.ndarray
    noise: np.ndarray
    use_noise: bool
    quantization: float


def _prepare(case: BatchCase, plant: "Plant", duration: float | None, control_dt: float) -> _Prepared:
    """The checks of ``simulate``, with its messages."""
    n = plant.n
    duration = case.duration if case.duration is not None else duration
    if duration is None:
        raise LoopError("duration: give simulate_batch(duration=...) or each BatchCase its own duration (s)")
    if not (duration > 0 and math.isfinite(duration)):
        raise LoopError(f"duration = {duration!r} s; it must be a positive number of seconds")
    ticks = int(math.floor(duration / control_dt + 1e-9))
    if ticks < 1:
        raise LoopError(
            f"duration = {duration!r} s is shorter than one control period ({control_dt:g} s): nothing to simulate"
        )
    reference = _reference_function(case.q_ref, n)
    constant = None if callable(case.q_ref) else reference(0.0)[0]
    noise = np.asarray(case.noise_std, dtype=float)
    if noise.ndim == 0:
        noise = np.full(n, float(noise))
    if noise.shape != (n,):
        raise LoopError(f"noise_std has {noise.size} values; the plant has {n} joints (or give one number)")
    if np.any(noise < 0) or not np.all(np.isfinite(noise)):
        raise LoopError(f"noise_std = {case.noise_std!r} rad; it must be >= 0")
    quantization = case.quantization
    if not (quantization >= 0 and math.isfinite(quantization)):
        raise LoopError(f"quantization = {quantization!r} rad; it must be >= 0")
    return _Prepared(
        ticks=ticks,
        reference=reference,
        constant_target=constant,
        limits=_limits(case.torque_limits, plant),
        q_start=_state_vector(plant.q0 if case.q0 is None else case.q0, n, "q0"),
        qd_start=_state_vector(plant.qd0 if case.qd0 is None else case.qd0, n, "qd0"),
        noise=noise,
        use_noise=bool(np.any(noise > 0)),
        quantization=quantization,
    )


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


class _Rows:
    """The per-case arrays of the cases still running, kept in step as cases stop (``keep``)."""

    def __init__(self, **arrays: Any) -> None:
        self.__dict__.update(arrays)
        self._names = list(arrays)

    def keep(self, positions: np.ndarray) -> None:
        for name in self._names:
            value = getattr(self, name)
            if value is not None:
                setattr(
                    self, name, value[positions] if isinstance(value, np.ndarray) else [value[i] for i in positions]
                )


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
    import plants as plants_pkg
    from controllers.batch import batch_controllers
    from harness.results.provenance import provenance

    if isinstance(plant, str):
        plant = plants_pkg.get(plant)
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
    n = plant.n
    size = len(cases)
    control_dt = dt if control_dt is None else control_dt
    substeps = control_substeps(dt, control_dt)
    prepared = [_prepare(case, plant, duration, control_dt) for case in cases]
    ticks = np.array([p.ticks for p in prepared])
    max_ticks = int(ticks.max())
    every = int(log_every)
    slots = -(-max_ticks // every) + 1  # slot of tick k: ceil(k / every); the last tick recorded gets its own
    physics = settings_from(settings, dt=dt, **engine_settings)
    constraints = plant.constraint_model() if plant.constraints else None

    t_all = np.arange(max_ticks + 1) * control_dt  # simulate's t, k * control_dt
    q_log, qd_log, ref_log, cmd_log, tau_log = (np.full((size, slots, n), np.nan) for _ in range(5))
    phi_log = np.full((size, slots), np.nan) if constraints is not None else None
    phid_log = np.full((size, slots), np.nan) if constraints is not None else None
    status = [STATUS_OK] * size
    status_time: list[float | None] = [None] * size
    message = [""] * size
    recorded = np.zeros(size, dtype=int)

    started = time.perf_counter()
    sims: list = []
    stepper = None
    model_record: dict[str, Any] = {"checked": False}
    try:
        for _ in cases:
            sims.append(make_engine(engine, plant, physics))
        if check_model:
            from harness.checks.model_check import ModelMismatchError
            from harness.checks.model_check import check_model as run_model_check

            verdict = run_model_check(plant, engine, physics.gravity, sim=sims[0])
            if verdict.ok is False:
                raise ModelMismatchError(verdict.message)
            model_record = {"checked": True, **verdict.to_dict()}
        for sim, p in zip(sims, prepared):
            sim.set_state(p.q_start, p.qd_start)
        for case, p in zip(cases, prepared):
            # as simulate: the estimator's history before the first sample is the run's own start
            start = tuple(p.q_start.tolist())
            case.controller.reset(plant if start == tuple(plant.q0) else plant.with_(q0=start), control_dt)
        controller = batch_controllers([case.controller for case in cases])
        paths, estimator_paths = list(controller.paths), list(controller.estimator_paths)
        make_stepper = getattr(type(sims[0]), "batch_stepper", None)
        stepper = make_stepper(sims, threads) if callable(make_stepper) else _PublicStepper(sims)

        constant = all(p.constant_target is not None for p in prepared)
        zeros = np.zeros((size, n))
        limited = any(p.limits is not None for p in prepared)
        limits = np.array([np.full(n, np.inf) if p.limits is None else p.limits for p in prepared])
        noisy = np.array([p.use_noise for p in prepared])
        quantization = np.array([[p.quantization] for p in prepared])
        quantizing = bool(np.any(quantization > 0))
        rngs = [np.random.default_rng(case.seed) if p.use_noise else None for case, p in zip(cases, prepared)]
        rows = _Rows(
            index=np.arange(size),
            ticks=ticks,
            limits=limits,
            lower=-limits,
            noise=np.array([p.noise for p in prepared]),
            noisy=noisy,
            quantization=quantization,
            quantized=quantization[:, 0] > 0,
            rngs=rngs,
            draws=np.zeros((size, NOISE_CHUNK_TICKS, n)) if noisy.any() else None,
            target=np.array([p.constant_target for p in prepared]) if constant else None,
            references=[p.reference for p in prepared],
            names=[case.controller.name for case in cases],
            qd_prev=np.array([p.qd_start for p in prepared]),
            tau_prev=zeros.copy(),
        )
        q, qd = stepper.state(rows.index)
        end_ticks = set(ticks.tolist())
        looping = time.perf_counter()

        def stop(positions, what: str, when, text) -> None:
            """End the cases at ``positions`` of the running ones (recorded through tick k)."""
            for position in positions:
                case = int(rows.index[position])
                recorded[case] = k + 1
                if what != STATUS_OK:
                    status[case], status_time[case], message[case] = what, float(when), text(position)
            kept = np.setdiff1d(np.arange(len(rows.index)), positions)
            rows.keep(kept)
            controller.keep(kept)
            return kept

        for k in range(max_ticks + 1):
            everyone = len(rows.index) == size
            at = slice(None) if everyone else rows.index
            slot = -(-k // every)
            q_log[at, slot], qd_log[at, slot] = q, qd
            if every > 1 and k % every:  # a provisional slot: clear what an earlier tick left in it
                cmd_log[at, slot] = np.nan
                tau_log[at, slot] = np.nan
            if constraints is not None:
                for position, case in enumerate(rows.index):
                    phi_log[case, slot] = constraints.violation(q[position])
                    phid_log[case, slot] = constraints.velocity_violation(q[position], qd[position])
            time_k = t_all[k]
            if rows.target is not None:
                q_target = rows.target
                qd_target = qdd_target = zeros if everyone else zeros[: len(rows.index)]
            else:
                values = [reference(time_k) for reference in rows.references]
                q_target, qd_target, qdd_target = (np.array([v[i] for v in values]) for i in range(3))
            ref_log[at, slot] = q_target
            ending = np.flatnonzero(rows.ticks == k) if k in end_ticks else ()
            if len(ending):
                kept = stop(ending, STATUS_OK, None, None)
                q, qd, q_target, qd_target, qdd_target = (x[kept] for x in (q, qd, q_target, qd_target, qdd_target))
                if not len(rows.index):
                    break
                at = rows.index
            q_measured = q
            if rows.draws is not None:
                column = k % NOISE_CHUNK_TICKS
                if column == 0:  # the next chunk of each noisy case's own stream
                    for position in np.flatnonzero(rows.noisy):
                        rows.draws[position] = rows.rngs[position].normal(0.0, 1.0, (NOISE_CHUNK_TICKS, n))
                if rows.noisy.all():
                    q_measured = q + rows.draws[:, column] * rows.noise
                elif rows.noisy.any():
                    some = rows.noisy
                    q_measured = q.copy()
                    q_measured[some] = q[some] + rows.draws[some, column] * rows.noise[some]
            if quantizing and rows.quantized.any():
                some, step = rows.quantized, rows.quantization
                if some.all():
                    q_measured = np.round(q_measured / step) * step
                else:
                    q_measured = q_measured.copy()
                    q_measured[some] = np.round(q_measured[some] / step[some]) * step[some]
            running = len(rows.index)
            measurement = BatchMeasurement(
                t=time_k,
                q=q_measured,
                q_ref=q_target,
                qd_ref=qd_target,
                qdd_ref=qdd_target,
                qd_true=qd,
                qdd_true=(qd - rows.qd_prev) / control_dt if k else np.zeros((running, n)),
                tau_applied=rows.tau_prev,
            )
            tau_cmd = np.asarray(controller.compute(measurement), dtype=float)
            if tau_cmd.shape != (running, n):
                raise LoopError(
                    f"batched controller {rows.names[0]!r} returned shape {tau_cmd.shape}; expected ({running}, {n})"
                )
            cmd_log[at, slot] = tau_cmd
            if not math.isfinite(tau_cmd.sum()):  # any NaN or inf makes the sum non-finite (or an overflow)
                bad = np.flatnonzero(~np.all(np.isfinite(tau_cmd), axis=1))
                if len(bad):
                    kept = stop(
                        bad,
                        STATUS_DIVERGED,
                        time_k,
                        lambda position, time_k=time_k: (
                            f"controller {rows.names[position]!r} returned a non-finite torque at t = {time_k:.6g} s"
                        ),
                    )
                    q, qd, tau_cmd = q[kept], qd[kept], tau_cmd[kept]
                    if not len(rows.index):
                        break
                    at = rows.index
            tau = np.minimum(np.maximum(tau_cmd, rows.lower), rows.limits) if limited else tau_cmd
            tau_log[at, slot] = tau
            q_next, qd_next, failures = stepper.step(rows.index, tau, substeps)
            if failures:
                kept = stop(
                    sorted(failures),
                    STATUS_DIVERGED,
                    t_all[k + 1],
                    lambda position, failures=failures: str(failures[position]),
                )
                q_next, qd_next, qd, tau = q_next[kept], qd_next[kept], qd[kept], tau[kept]
                if not len(rows.index):
                    break
            rows.qd_prev, rows.tau_prev = qd, tau
            q, qd = q_next, qd_next
        if timings is not None:
            timings.update(setup_s=looping - started, loop_s=time.perf_counter() - looping)
        records = [sim.settings_record() for sim in sims]
    finally:
        if stepper is not None:
            stepper.close()
        for sim in sims:
            sim.close()

    method = getattr(stepper, "method", PUBLIC_STEP)
    out = []
    for case_index, (case, p) in enumerate(zip(cases, prepared)):
        count = int(recorded[case_index])
        kept_ticks = np.arange(0, count, every)
        if (count - 1) % every:
            kept_ticks = np.append(kept_ticks, count - 1)
        used = len(kept_ticks)
        loop_record = {
            "dt": dt,
            "control_dt": control_dt,
            "substeps": substeps,
            "duration": p.ticks * control_dt,
            "torque_limits": None if p.limits is None else p.limits.tolist(),
            "noise_std": p.noise.tolist(),
            "quantization": p.quantization,
            "seed": case.seed,
            "q0": p.q_start.tolist(),
            "qd0": p.qd_start.tolist(),
            "batch": {
                "size": size,
                "path": paths[case_index],
                "estimator_path": estimator_paths[case_index],
                "stepping": method,
                "threads": threads,
            },
        }
        if every > 1:
            loop_record["log_every"] = every
        out.append(
            Trajectory(
                plant=plant.name,
                engine=engine,
                joints=plant.joints,
                t=t_all[kept_ticks],
                q=q_log[case_index, :used],
                qd=qd_log[case_index, :used],
                q_ref=ref_log[case_index, :used],
                tau_cmd=cmd_log[case_index, :used],
                tau=tau_log[case_index, :used],
                status=status[case_index],
                status_time=status_time[case_index],
                message=message[case_index],
                constraint_violation=None if phi_log is None else phi_log[case_index, :used],
                constraint_velocity=None if phid_log is None else phid_log[case_index, :used],
                settings={
                    "engine": records[case_index],
                    "loop": loop_record,
                    "controller": case.controller.describe(),
                    "plant": plant.describe(),
                    "model_check": dict(model_record),
                },
                provenance=provenance(),
            )
        )
    return out
