"""The checked inputs of a closed-loop run: time steps, tick count, reference, start, torque limits and sensor.

``harness.simulate`` and ``harness.simulate_batch`` check a case's arguments here, with the same messages, before
anything runs; :class:`CaseInputs` is what the tick (:mod:`harness.sim.tick`) then reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence, Union

import numpy as np

from harness.engines import MIN_DT

if TYPE_CHECKING:
    from controllers.base import Controller
    from plants import Plant

#: A reference is a constant (n,) target, or a function of t (s) returning q_ref or (q_ref, qd_ref, qdd_ref).
ReferenceLike = Union[Sequence[float], np.ndarray, Callable[[float], Any]]
#: The reference at t (s): q_ref, qd_ref, qdd_ref, each (n,) in rad, rad/s, rad/s^2.
ReferenceFunction = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
#: Slack of the tick count: a duration that is a whole number of control periods up to rounding keeps its last tick.
TICK_SLACK = 1e-9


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


def control_ticks(duration: float, control_dt: float) -> int:
    """The control ticks of a run of ``duration`` s at ``control_dt`` s: whole periods, rounded down (the run then
    records ticks + 1 samples, the last being the state after the last tick). No checks: see :func:`run_ticks`."""
    return int(math.floor(duration / control_dt + TICK_SLACK))


def run_ticks(duration: float, control_dt: float) -> int:
    """:func:`control_ticks`, or LoopError for a duration that is not a positive number of seconds or is shorter
    than one control period."""
    if not (duration > 0 and math.isfinite(duration)):
        raise LoopError(f"duration = {duration!r} s; it must be a positive number of seconds")
    ticks = control_ticks(duration, control_dt)
    if ticks < 1:
        raise LoopError(
            f"duration = {duration!r} s is shorter than one control period ({control_dt:g} s): nothing to simulate"
        )
    return ticks


def check_controller(controller: Any, what: str = "controller") -> None:
    """LoopError (one line) unless ``controller`` is a controller: an object with ``reset`` and ``compute``."""
    if not all(callable(getattr(controller, name, None)) for name in ("reset", "compute")):
        raise LoopError(
            f"{what} = {controller!r} ({type(controller).__name__}); give a controller with reset() and compute(), "
            "such as controllers.PD(kp=25.0, kd=10.0) or controllers.make_controller(name, ...)"
        )


def resolve_plant(plant: "Plant | str") -> "Plant":
    """A Plant, or the registered plant of that name."""
    if isinstance(plant, str):
        import plants as plants_pkg

        return plants_pkg.get(plant)
    return plant


def reference_function(q_ref: ReferenceLike, n: int) -> ReferenceFunction:
    """``q_ref`` as a function of t (s) returning (q_ref, qd_ref, qdd_ref), each (n,); LoopError for a constant of
    the wrong shape or with NaN, and (when called) for a function returning the wrong shapes."""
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


def torque_limit_vector(torque_limits: Sequence[float] | float | str | None, plant: "Plant") -> np.ndarray | None:
    """The symmetric torque limits (n,) in N m: None (unlimited), ``"plant"`` (the plant's) or one or n numbers > 0."""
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


def state_vector(values: Any, n: int, what: str) -> np.ndarray:
    """A start position or velocity as a finite float (n,) array, or LoopError naming ``what``."""
    from plants.validate import joint_vector

    return joint_vector(values, n, what, error=LoopError)


def noise_vector(noise_std: float | Sequence[float], n: int) -> np.ndarray:
    """The sensor noise std (n,) in rad from one or n numbers >= 0."""
    noise = np.asarray(noise_std, dtype=float)
    if noise.ndim == 0:
        noise = np.full(n, float(noise))
    if noise.shape != (n,):
        raise LoopError(f"noise_std has {noise.size} values; the plant has {n} joints (or give one number)")
    if np.any(noise < 0) or not np.all(np.isfinite(noise)):
        raise LoopError(f"noise_std = {noise_std!r} rad; it must be >= 0")
    return noise


@dataclass
class CaseInputs:
    """One case's checked inputs (shapes (n,), units of ``harness.simulate``'s arguments)."""

    ticks: int
    reference: ReferenceFunction
    #: the (n,) target of a constant reference; None for a function of t
    constant_target: np.ndarray | None
    limits: np.ndarray | None
    q_start: np.ndarray
    qd_start: np.ndarray
    noise: np.ndarray
    use_noise: bool
    #: the sensor resolution in rad as given (0 = none)
    quantization: float
    seed: int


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


def prepare_case(case: BatchCase, plant: "Plant", control_dt: float, duration: float) -> CaseInputs:
    """The checks of a case's arguments (``harness.simulate``'s, same meaning) for a run of ``duration`` s, in this
    order; LoopError at the first that fails."""
    n = plant.n
    ticks = run_ticks(duration, control_dt)
    reference = reference_function(case.q_ref, n)
    limits = torque_limit_vector(case.torque_limits, plant)
    q_start = state_vector(plant.q0 if case.q0 is None else case.q0, n, "q0")
    qd_start = state_vector(plant.qd0 if case.qd0 is None else case.qd0, n, "qd0")
    noise = noise_vector(case.noise_std, n)
    quantization = case.quantization
    if not (quantization >= 0 and math.isfinite(quantization)):
        raise LoopError(f"quantization = {quantization!r} rad; it must be >= 0")
    return CaseInputs(
        ticks=ticks,
        reference=reference,
        constant_target=None if callable(case.q_ref) else reference(0.0)[0],
        limits=limits,
        q_start=q_start,
        qd_start=qd_start,
        noise=noise,
        use_noise=bool(np.any(noise > 0)),
        quantization=quantization,
        seed=case.seed,
    )


def loop_record(inputs: CaseInputs, *, dt: float, control_dt: float, substeps: int) -> dict[str, Any]:
    """``settings["loop"]`` of a case: its time steps and checked inputs (JSON-friendly)."""
    return {
        "dt": dt,
        "control_dt": control_dt,
        "substeps": substeps,
        "duration": inputs.ticks * control_dt,
        "torque_limits": None if inputs.limits is None else inputs.limits.tolist(),
        "noise_std": inputs.noise.tolist(),
        "quantization": inputs.quantization,
        "seed": inputs.seed,
        "q0": inputs.q_start.tolist(),
        "qd0": inputs.qd_start.tolist(),
    }
