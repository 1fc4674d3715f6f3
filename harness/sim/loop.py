"""The closed loop of one case: ``simulate`` runs a controller on a plant in one engine and records every tick.

One control tick, every ``control_dt`` seconds (the rules: :mod:`harness.sim.tick`; the loop that applies them to
one case here and to a batch in ``harness.simulate_batch``: :mod:`harness.sim.lockstep`):

1. sensor: read (q, q') from the engine; add the harness's seeded Gaussian noise to q and quantise it
   (the harness draws the noise, so every engine sees the same sequence for the same seed);
2. controller: ``controller.compute(Measurement)`` returns the commanded torque;
3. actuator: clip to the torque limits (the harness's, identical on every engine; engines' clamps are off);
4. engine: hold that torque for ``control_dt / dt`` physics steps (plus the plant's joint damping).

Here the controller is the caller's own instance (its ``compute`` on (n,) arrays) and the engine is stepped through
its own ``step``; the inputs are checked by :mod:`harness.sim.inputs`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from controllers.base import Measurement
from harness.engines import EngineSettings, PhysicsError, make_engine, settings_from
from harness.sim.inputs import (
    BatchCase,
    LoopError,
    ReferenceLike,
    check_controller,
    control_substeps,
    control_ticks,
    loop_record,
    prepare_case,
    resolve_plant,
)
from harness.sim.lockstep import Lockstep, checked_model, run_settings
from harness.sim.tick import prime_controller
from harness.sim.trajectory import STATUS_DIVERGED, STATUS_OK, Trajectory

if TYPE_CHECKING:
    from controllers.base import Controller
    from plants import Plant

__all__ = [
    "STATUS_DIVERGED",
    "STATUS_OK",
    "LoopError",
    "ReferenceLike",
    "Trajectory",
    "check_controller",
    "control_substeps",
    "control_ticks",
    "simulate",
]


def _row_measurement(
    t: float,
    q: np.ndarray,
    q_ref: np.ndarray,
    qd_ref: np.ndarray,
    qdd_ref: np.ndarray,
    qd_true: np.ndarray,
    qdd_true: np.ndarray,
    tau_applied: np.ndarray,
) -> Measurement:
    """The one case's Measurement from the (1, n) fields of the lock-step loop (``BatchMeasurement.row(0)``)."""
    return Measurement.of(t, q[0], q_ref[0], qd_ref[0], qdd_ref[0], qd_true[0], qdd_true[0], tau_applied[0])


class _OwnController:
    """``simulate``'s controller in the lock-step loop (B = 1): its own ``compute`` of the one case's Measurement."""

    def __init__(self, controller: "Controller", n: int) -> None:
        self.controller, self.n = controller, n

    def compute(self, measurement: Measurement) -> np.ndarray:
        tau_cmd = np.asarray(self.controller.compute(measurement), dtype=float)
        if tau_cmd.shape != (self.n,):
            raise LoopError(f"controller {self.controller.name!r} returned shape {tau_cmd.shape}; expected ({self.n},)")
        return tau_cmd[np.newaxis]

    def keep(self, positions: np.ndarray) -> None:
        """Nothing to drop: the one case stopping ends the run."""


class _OwnEngine:
    """``simulate``'s engine in the lock-step loop (B = 1): its own ``get_state`` and ``step``."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim

    def state(self, cases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, qd = self.sim.get_state()
        return np.asarray(q)[np.newaxis], np.asarray(qd)[np.newaxis]

    def step(self, cases: np.ndarray, tau: np.ndarray, n_steps: int):
        try:
            self.sim.step(tau[0], n_steps)
        except PhysicsError as exc:
            return None, None, {0: exc}
        q, qd = self.state(cases)
        return q, qd, {}


def simulate(
    plant: "Plant | str",
    engine: str,
    controller: "Controller",
    *,
    q_ref: ReferenceLike,
    duration: float,
    dt: float = 1e-3,
    control_dt: float | None = None,
    q0: Sequence[float] | None = None,
    qd0: Sequence[float] | None = None,
    torque_limits: Sequence[float] | float | str | None = None,
    noise_std: float | Sequence[float] = 0.0,
    quantization: float = 0.0,
    seed: int = 0,
    check_model: bool = True,
    settings: EngineSettings | None = None,
    **engine_settings: Any,
) -> Trajectory:
    """Run ``controller`` on ``plant`` in engine ``engine`` for ``duration`` s and record every tick.

    Args:
        plant: a Plant or a registered plant name.
        engine: a registered engine name (``harness.engine_names()``).
        controller: any ``controllers.Controller``; it is reset here, so one instance can be reused.
        q_ref: the reference (see ``ReferenceLike``), rad.
        duration: simulated time in s (rounded down to whole control periods).
        dt: physics time step in s; control_dt: control period in s (default dt), a multiple of dt.
        q0, qd0: initial state (default the plant's), rad and rad/s.
        torque_limits: None (unlimited), ``"plant"`` (the plant's limits) or (n,) N m; applied by the
            harness as a symmetric clip, unknown to the controller.
        noise_std: std of the Gaussian position noise in rad (scalar or (n,)), drawn from
            ``numpy.random.default_rng(seed)``; quantization: sensor resolution in rad (0 = none).
        check_model: before running, check that the engine holds the plant's reference model (a few audit
            queries against Pinocchio, once per process and plant/engine pair; ``harness.checks.model_check``) and raise
            ``ModelMismatchError`` if not. False skips it (the runner checks once in the parent).
        settings / engine_settings: physics settings (``EngineSettings`` fields such as ``integrator``,
            or engine-specific options); ``dt`` given here wins.

    Raises LoopError for inconsistent settings (a duration shorter than one control period, shapes, limits).
    """
    plant = resolve_plant(plant)
    check_controller(controller)
    control_dt = dt if control_dt is None else control_dt
    substeps = control_substeps(dt, control_dt)
    case = BatchCase(
        controller,
        q_ref,
        q0=q0,
        qd0=qd0,
        torque_limits=torque_limits,
        noise_std=noise_std,
        quantization=quantization,
        seed=seed,
    )
    inputs = prepare_case(case, plant, control_dt, duration)
    physics = settings_from(settings, dt=dt, **engine_settings)
    constraints = plant.constraint_model() if plant.constraints else None

    sim = make_engine(engine, plant, physics)
    model_record: dict[str, Any] = {"checked": False}
    try:
        if check_model:
            model_record = checked_model(plant, engine, physics.gravity, sim)
        sim.set_state(inputs.q_start, inputs.qd_start)
        prime_controller(controller, plant, inputs.q_start, control_dt)
        loop = Lockstep(
            [inputs],
            _OwnController(controller, plant.n),
            _OwnEngine(sim),
            lambda case: controller.name,
            control_dt=control_dt,
            substeps=substeps,
            constraints=constraints,
            measurement=_row_measurement,
        )
        loop.run()
        record = sim.settings_record()
    finally:
        sim.close()

    loop_settings = loop_record(inputs, dt=dt, control_dt=control_dt, substeps=substeps)
    return loop.trajectories(
        plant, engine, lambda case: run_settings(record, loop_settings, controller, plant, model_record)
    )[0]
