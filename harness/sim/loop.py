"""The closed loop: sensor, controller, actuator and engine, identical on every engine but the engine.

One control tick, every ``control_dt`` seconds:

1. sensor: read (q, q') from the engine; add the harness's seeded Gaussian noise to q and quantise it
   (the harness draws the noise, so every engine sees the same sequence for the same seed);
2. controller: ``controller.compute(Measurement)`` returns the commanded torque;
3. actuator: clip to the torque limits (the harness's, identical on every engine; engines' clamps are off);
4. engine: hold that torque for ``control_dt / dt`` physics steps (plus the plant's joint damping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence, Union

import numpy as np

from controllers.base import Measurement
from harness.engines import MIN_DT, EngineSettings, PhysicsError, make_engine, settings_from

if TYPE_CHECKING:
    import pandas as pd

    from controllers.base import Controller
    from plants import Plant

#: A reference is a constant (n,) target, or a function of t (s) returning q_ref or (q_ref, qd_ref, qdd_ref).
ReferenceLike = Union[Sequence[float], np.ndarray, Callable[[float], Any]]

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"


_sum = np.add.reduce


class LoopError(ValueError):
    """Inconsistent closed-loop settings (time steps, shapes, limits)."""


def control_substeps(dt: float, control_dt: float) -> int:
    """How many physics steps of ``dt`` make one control period; raises LoopError unless it divides, or for a time
    step that is not finite or below ``harness.engines.MIN_DT`` s."""
    if not (dt >= MIN_DT and math.isfinite(dt)):
        raise LoopError(f"dt = {dt!r} s; the physics time step must be a finite number of seconds >= {MIN_DT:g}")
    if not (control_dt >= MIN_DT and math.isfinite(control_dt)):
        raise LoopError(
            f"control_dt = {control_dt!r} s; the control period must be a finite number of seconds >= {MIN_DT:g}"
        )
    ratio = control_dt / dt
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-9 * max(ratio, 1.0):
        raise LoopError(f"control_dt = {control_dt} s is not a whole multiple of dt = {dt} s (ratio {ratio:.6g})")
    return steps


def check_controller(controller: Any, what: str = "controller") -> None:
    """LoopError (one line) unless ``controller`` is a controller: an object with ``reset`` and ``compute``."""
    if not all(callable(getattr(controller, name, None)) for name in ("reset", "compute")):
        raise LoopError(
            f"{what} = {controller!r} ({type(controller).__name__}); give a controller with reset() and compute(), "
            "such as controllers.PD(kp=25.0, kd=10.0) or controllers.make_controller(name, ...)"
        )


@dataclass
class Trajectory:
    """The result of one closed-loop run, sampled at every control tick.

    Arrays have one row per tick k (time ``t[k] = k * control_dt``; the last row is the state after the
    last step, where the torque columns are NaN). Shapes: t (K,), q, qd, q_ref, tau_cmd, tau (K, n) in rad,
    rad/s, N m; ``tau`` is the applied torque after the harness's limits. ``constraint_violation`` (K,)
    is ||phi(q)|| (m or rad) and ``constraint_velocity`` (K,) ||J(q) q'|| for constrained plants, else None.

    ``status`` is ``"ok"`` or ``"diverged"`` (with ``status_time`` in s and ``message``); a diverged run
    keeps every row recorded before the divergence.
    """

    plant: str
    engine: str
    joints: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    status: str = STATUS_OK
    status_time: float | None = None
    message: str = ""
    constraint_violation: np.ndarray | None = None
    constraint_velocity: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def error(self) -> np.ndarray:
        """Tracking error q - q_ref, (K, n) in rad."""
        return self.q - self.q_ref

    def to_frame(self) -> "pd.DataFrame":
        """Long format: one row per (tick, joint) with columns plant, engine, t, joint, q, qd, q_ref,
        error, tau_cmd, tau (and constraint_violation / constraint_velocity when constrained)."""
        import pandas as pd

        k, n = self.q.shape
        data = {
            "plant": self.plant,
            "engine": self.engine,
            "t": np.repeat(self.t, n),
            "joint": np.tile(np.array(self.joints, dtype=object), k),
            "q": self.q.ravel(),
            "qd": self.qd.ravel(),
            "q_ref": self.q_ref.ravel(),
            "error": self.error.ravel(),
            "tau_cmd": self.tau_cmd.ravel(),
            "tau": self.tau.ravel(),
        }
        if self.constraint_violation is not None:
            data["constraint_violation"] = np.repeat(self.constraint_violation, n)
            data["constraint_velocity"] = np.repeat(self.constraint_velocity, n)
        for name, values in self.extras.items():
            data[name] = np.repeat(values, n) if values.ndim == 1 else values.ravel()
        return pd.DataFrame(data)


def _reference_function(q_ref: ReferenceLike, n: int) -> Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    zeros = np.zeros(n)
    if callable(q_ref):

        def reference(t: float):
            value = q_ref(t)
            if isinstance(value, tuple):
                q, qd, qdd = (np.asarray(v, dtype=float) for v in value)
            else:
                q, qd, qdd = np.asarray(value, dtype=float), zeros, zeros
            for what, part in (("q_ref", q), ("qd_ref", qd), ("qdd_ref", qdd)):
                if part.shape != (n,):
                    raise LoopError(f"q_ref(t) returned {what} of shape {part.shape}; expected ({n},)")
            return q, qd, qdd

        return reference
    target = np.asarray(q_ref, dtype=float)
    if target.shape != (n,):
        raise LoopError(f"q_ref has shape {target.shape}; the plant has {n} joints")
    if not np.all(np.isfinite(target)):
        raise LoopError(f"q_ref = {target.tolist()} contains NaN or infinite values")
    return lambda t: (target, zeros, zeros)


def _limits(torque_limits, plant: "Plant") -> np.ndarray | None:
    if torque_limits is None:
        return None
    if isinstance(torque_limits, str):
        if torque_limits != "plant":
            raise LoopError(f"torque_limits = {torque_limits!r}; use None, 'plant' or {plant.n} positive numbers")
        if plant.torque_limits is None:
            raise LoopError(f"torque_limits = 'plant' but plant {plant.name!r} has no torque limits")
        return np.array(plant.torque_limits)
    limits = np.asarray(torque_limits, dtype=float)
    if limits.ndim == 0:
        limits = np.full(plant.n, float(limits))
    if limits.shape != (plant.n,):
        raise LoopError(f"torque_limits has {limits.size} values; the plant has {plant.n} joints (or give one number)")
    if np.any(~(limits > 0)):
        raise LoopError(f"torque_limits = {limits.tolist()} N m; each limit must be > 0")
    return limits


def _state_vector(values, n: int, what: str) -> np.ndarray:
    from plants.validate import joint_vector

    return joint_vector(values, n, what, error=LoopError)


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
    import plants as plants_pkg

    if isinstance(plant, str):
        plant = plants_pkg.get(plant)
    check_controller(controller)
    n = plant.n
    control_dt = dt if control_dt is None else control_dt
    substeps = control_substeps(dt, control_dt)
    if not (duration > 0 and math.isfinite(duration)):
        raise LoopError(f"duration = {duration!r} s; it must be a positive number of seconds")
    ticks = int(math.floor(duration / control_dt + 1e-9))
    if ticks < 1:
        raise LoopError(
            f"duration = {duration!r} s is shorter than one control period ({control_dt:g} s): nothing to simulate"
        )
    reference = _reference_function(q_ref, n)
    limits = _limits(torque_limits, plant)
    lower = None if limits is None else -limits
    q_start = _state_vector(plant.q0 if q0 is None else q0, n, "q0")
    qd_start = _state_vector(plant.qd0 if qd0 is None else qd0, n, "qd0")
    noise = np.asarray(noise_std, dtype=float)
    if noise.ndim == 0:
        noise = np.full(n, float(noise))
    if noise.shape != (n,):
        raise LoopError(f"noise_std has {noise.size} values; the plant has {n} joints (or give one number)")
    if np.any(noise < 0) or not np.all(np.isfinite(noise)):
        raise LoopError(f"noise_std = {noise_std!r} rad; it must be >= 0")
    if not (quantization >= 0 and math.isfinite(quantization)):
        raise LoopError(f"quantization = {quantization!r} rad; it must be >= 0")
    use_noise = bool(np.any(noise > 0))
    rng = np.random.default_rng(seed)

    physics = settings_from(settings, dt=dt, **engine_settings)
    constraints = plant.constraint_model() if plant.constraints else None

    t = np.arange(ticks + 1) * control_dt
    q_log = np.full((ticks + 1, n), np.nan)
    qd_log = np.full((ticks + 1, n), np.nan)
    ref_log = np.full((ticks + 1, n), np.nan)
    cmd_log = np.full((ticks + 1, n), np.nan)
    tau_log = np.full((ticks + 1, n), np.nan)
    phi_log = np.full(ticks + 1, np.nan) if constraints is not None else None
    phid_log = np.full(ticks + 1, np.nan) if constraints is not None else None

    sim = make_engine(engine, plant, physics)
    status, status_time, message = STATUS_OK, None, ""
    recorded = 0
    model_record: dict[str, Any] = {"checked": False}
    try:
        if check_model:
            from harness.checks.model_check import ModelMismatchError
            from harness.checks.model_check import check_model as run_model_check

            verdict = run_model_check(plant, engine, physics.gravity, sim=sim)
            if verdict.ok is False:
                raise ModelMismatchError(verdict.message)
            model_record = {"checked": True, **verdict.to_dict()}
        sim.set_state(q_start, qd_start)
        # a controller's reset hands plant.q0 to its estimator as the history before the first sample: give it the
        # run's own start (a finite-difference estimator primed elsewhere reads the gap as a huge velocity)
        start = tuple(q_start.tolist())
        controller.reset(plant if start == tuple(plant.q0) else plant.with_(q0=start), control_dt)
        qd_prev = qd_start.copy()
        tau_prev = np.zeros(n)
        for k in range(ticks + 1):
            q, qd = sim.get_state()
            q_log[k], qd_log[k] = q, qd
            if constraints is not None:
                phi_log[k] = constraints.violation(q)
                phid_log[k] = constraints.velocity_violation(q, qd)
            recorded = k + 1
            time_k = t[k]
            q_target, qd_target, qdd_target = reference(time_k)
            ref_log[k] = q_target
            if k == ticks:
                break
            q_measured = q + rng.normal(0.0, 1.0, n) * noise if use_noise else q
            if quantization > 0:
                q_measured = np.round(q_measured / quantization) * quantization
            measurement = Measurement(
                t=time_k,
                q=q_measured,
                q_ref=q_target,
                qd_ref=qd_target,
                qdd_ref=qdd_target,
                qd_true=qd,
                qdd_true=(qd - qd_prev) / control_dt if k else np.zeros(n),
                tau_applied=tau_prev,
            )
            tau_cmd = np.asarray(controller.compute(measurement), dtype=float)
            if tau_cmd.shape != (n,):
                raise LoopError(f"controller {controller.name!r} returned shape {tau_cmd.shape}; expected ({n},)")
            cmd_log[k] = tau_cmd
            if not math.isfinite(_sum(tau_cmd)):  # any NaN or inf makes the sum non-finite
                status, status_time = STATUS_DIVERGED, float(time_k)
                message = f"controller {controller.name!r} returned a non-finite torque at t = {time_k:.6g} s"
                break
            tau = np.minimum(np.maximum(tau_cmd, lower), limits) if limits is not None else tau_cmd
            tau_log[k] = tau
            try:
                sim.step(tau, substeps)
            except PhysicsError as exc:
                status, status_time, message = STATUS_DIVERGED, float(t[k + 1]), str(exc)
                break
            qd_prev, tau_prev = qd, tau
        record = sim.settings_record()
    finally:
        sim.close()

    from harness.results.provenance import provenance

    keep = slice(0, recorded)
    return Trajectory(
        plant=plant.name,
        engine=engine,
        joints=plant.joints,
        t=t[keep],
        q=q_log[keep],
        qd=qd_log[keep],
        q_ref=ref_log[keep],
        tau_cmd=cmd_log[keep],
        tau=tau_log[keep],
        status=status,
        status_time=status_time,
        message=message,
        constraint_violation=None if phi_log is None else phi_log[keep],
        constraint_velocity=None if phid_log is None else phid_log[keep],
        settings={
            "engine": record,
            "loop": {
                "dt": dt,
                "control_dt": control_dt,
                "substeps": substeps,
                "duration": ticks * control_dt,
                "torque_limits": None if limits is None else limits.tolist(),
                "noise_std": noise.tolist(),
                "quantization": quantization,
                "seed": seed,
                "q0": q_start.tolist(),
                "qd0": qd_start.tolist(),
            },
            "controller": controller.describe(),
            "plant": plant.describe(),
            "model_check": model_record,
        },
        provenance=provenance(),
    )
