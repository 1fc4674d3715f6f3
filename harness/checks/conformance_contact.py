"""The conformance checks of contact (issue 21): joint position limits and contact with the environment, each run
only for an engine that declares the capability (``CAP_JOINT_LIMITS``, ``CAP_CONTACT``; otherwise a visible skip).

Both judge the engine from its trajectory alone, engine-free as the ``contact`` verdict (:mod:`harness.verdict.contact`,
:mod:`harness.verdict.contact_env`): the force a limit or the ground applied is the implied constraint torque
tau_c[k] = M(q_k) (q'_{k+1} - q'_k) / dt + b(q_k, q'_k) - tau_k from Pinocchio, exact for the semi-implicit Euler
step of one physics step per tick (dt = LIMIT_DT here), and statics is g(q) - tau. Three properties each:

- nothing changes before contact: up to ONSET_TOLERANCE tick before the free motion first crosses the limit or
  touches the surface, the run equals the free one (the same engine with the limits removed; Pinocchio's
  semi-implicit Euler for the ball) to ``tolerances.pre_contact``;
- it holds at rest: over the final RESTING_FRACTION of the run the penetration past the limit stays within
  ``tolerances.limit_penetration``, the sphere's signed distance to the surface within ``tolerances.resting_height``;
- the force at rest is statics: the implied limit torque, the normal contact force, within ``tolerances.statics_rtol``
  of g(q) - tau at every resting tick (a limit that holds q but not the dynamics, e.g. a clamp keeping q', fails).

Measured at dt = 1 ms (MuJoCo 4.0.1, PyBullet 3.2.7, DART 6.20, Drake 1.51, rigid preset): pendulum1_limit pushed
by 5 N m onto its 0.5 rad limit (free crossing at tick 270): deviation before contact 0 on all four; resting
penetration MuJoCo 3.2e-9 rad, Drake 4.0e-9, DART 8e-15, PyBullet 0; limit torque -2.648418 N m = statics to
<= 1e-12 relative. ball_drop from 0.5 m (free crossing at tick 303): free fall 0 m off semi-implicit Euler on all
four; resting distance to the ground MuJoCo 6.1e-10 m, PyBullet 0, DART 1.1e-7, Drake 2.0e-5; resting normal force
9.81 N = m g to 1.0e-6 relative (DART, still correcting), <= 3e-8 on the others. Each property fails on a broken
engine (``tests/engines/test_conformance_kit_fails.py``).
"""

from __future__ import annotations

import numpy as np

from harness.checks.conformance_base import DEFAULT_TOLERANCES, ConformanceTolerances, plant_of, skip_check
from harness.engines import CAP_CONTACT, CAP_JOINT_LIMITS, EngineSettings, get_engine_class, make_engine
from harness.verdict.contact import penetration
from harness.verdict.contact_common import (
    ENGINE_PRECISION,
    ONSET_TOLERANCE,
    RESTING_FRACTION,
    LimitRun,
    implied_limit_torque,
)
from harness.verdict.contact_env import has_environment, sphere_contact, surface_distance

#: s: the physics step of both checks (one step per tick: the implied torque is exact).
LIMIT_DT = 1e-3
#: check_joint_limits: the plant, the torque (N m per joint) held from q0 at rest that drives it onto a limit and
#: keeps it there (pendulum1_limit: 5 N m against 4.905 sin q of gravity, 3.4 rad/s at the 0.5 rad limit), and the
#: run's length (s): the rebounds (MuJoCo 0.13, PyBullet 0.41) have died out well before its last 10 %.
LIMIT_PLANT = "pendulum1_limit"
LIMIT_TORQUE = (5.0,)
LIMIT_SECONDS = 1.5
#: check_contact: the plant (a sphere over its environment, unforced) and the run's length (s): DART corrects the
#: free step's 1.8 mm overshoot at 1 mm/s, so it reaches the surface about 2 s after the 0.3 s fall.
CONTACT_PLANT = "ball_drop"
CONTACT_SECONDS = 3.0


def _recorded_run(engine: str, plant, tau: np.ndarray, seconds: float) -> LimitRun:
    """The run of a fresh engine from the plant's q0, q'0 holding ``tau`` (n,) N m, one physics step of LIMIT_DT
    per tick: q, q' (K + 1, n) from tick 0 on."""
    ticks = int(round(seconds / LIMIT_DT))
    sim = make_engine(engine, plant, EngineSettings(dt=LIMIT_DT))
    try:
        states = [sim.get_state()]
        for _ in range(ticks):
            sim.step(tau)
            states.append(sim.get_state())
    finally:
        sim.close()
    q, qd = (np.array(column) for column in zip(*states))
    return LimitRun(engine, np.arange(ticks + 1) * LIMIT_DT, q, qd, np.tile(tau, (ticks + 1, 1)), LIMIT_DT)


def _resting_start(ticks: int) -> int:
    """The first tick of the final RESTING_FRACTION of a run of ``ticks`` ticks."""
    return min(int(ticks * (1 - RESTING_FRACTION)), ticks - 2)


def _before_contact(engine: str, got: np.ndarray, free: np.ndarray, crossing: int | None, what: str) -> float:
    """max |got - free| over the ticks up to ONSET_TOLERANCE before ``crossing`` (the first tick the free motion
    ``free`` (K, n) crosses); AssertionError if it never does (the check would prove nothing)."""
    assert crossing is not None, (
        f"engine {engine!r}: the free motion never reaches {what}: the check would prove nothing"
    )
    window = slice(0, max(crossing - ONSET_TOLERANCE, 0))
    return float(np.abs(got[window] - free[window]).max(initial=0.0))


def _statics_error(found: np.ndarray, statics: np.ndarray) -> float:
    """max |found - statics| / |statics| over the resting ticks (arrays of the same shape)."""
    scale = np.maximum(np.abs(statics), ENGINE_PRECISION)
    return float(np.max(np.abs(found - statics) / scale, initial=0.0))


def check_joint_limits(
    engine: str, plant=LIMIT_PLANT, tau=LIMIT_TORQUE, tolerances: ConformanceTolerances = DEFAULT_TOLERANCES
) -> dict[str, float]:
    """A plant driven into its position limit by ``tau`` (n,) N m: nothing changes before contact (against the same
    plant with its limits removed, on the same engine), the limit holds at rest, and the implied limit torque at
    rest equals statics g(q) - tau. Returns the three measures (rad, rad, relative); skipped without
    CAP_JOINT_LIMITS."""
    if CAP_JOINT_LIMITS not in get_engine_class(engine).capabilities:
        skip_check(f"engine {engine!r} does not declare capability {CAP_JOINT_LIMITS!r}")
    plant = plant_of(plant)
    if plant.limits != "keep":
        raise ValueError(f"plant {plant.name!r} does not keep its joint position limits (limits={plant.limits!r})")
    tau = np.broadcast_to(np.asarray(tau, dtype=float), (plant.n,))
    run = _recorded_run(engine, plant, tau, LIMIT_SECONDS)
    free = _recorded_run(engine, plant.with_(limits="remove"), tau, LIMIT_SECONDS)
    limits = np.asarray(plant.position_limits, dtype=float)
    past = np.flatnonzero(penetration(free.q, limits).max(axis=1) > 0)
    before = _before_contact(engine, run.q, free.q, int(past[0]) if len(past) else None, "a limit")
    assert before <= tolerances.pre_contact, (
        f"engine {engine!r}: before contact the run is {before:.3g} rad off the same plant without limits (bound "
        f"{tolerances.pre_contact:g})"
    )
    rest = _resting_start(len(run.t))
    offset = float(penetration(run.q[rest:], limits).max())
    assert offset <= tolerances.limit_penetration, (
        f"engine {engine!r}: the limit does not hold: penetration at rest {offset:.3g} rad (bound "
        f"{tolerances.limit_penetration:g})"
    )
    reference = plant.reference()
    torque = implied_limit_torque(reference, run.q, run.qd, run.tau, run.dt)[rest:]
    zero = np.zeros_like(run.qd[rest:-1])
    statics = reference.inverse_dynamics_batch(run.q[rest:-1], zero, zero) - run.tau[rest:-1]
    error = _statics_error(torque, statics)
    assert error <= tolerances.statics_rtol, (
        f"engine {engine!r}: the implied limit torque at rest is {error:.3g} relative off statics g(q) - tau (bound "
        f"{tolerances.statics_rtol:g}; last {torque[-1].tolist()} against {statics[-1].tolist()} N m)"
    )
    return {"pre_contact_deviation": before, "resting_penetration": offset, "limit_torque_error": error}


def _surface_gap(reference, plant, q: np.ndarray) -> np.ndarray:
    """(K,) m: the smallest signed distance of the plant's collision spheres to its environment at q (K, n)
    (negative: penetrating)."""
    gaps = []
    for link, local, radius in plant.collision_spheres:
        centres = np.array([reference.point_position(link, qk, local) for qk in q])
        gaps.append(surface_distance(centres, plant.environment)[0] - radius)
    return np.min(gaps, axis=0)


def _free_motion(reference, run: LimitRun) -> np.ndarray:
    """q (K, n) of Pinocchio's semi-implicit Euler from the run's first state under its torques."""
    q, qd = run.q[0].copy(), run.qd[0].copy()
    out = [q]
    for tau in run.tau[:-1]:
        q, qd = reference.step_euler(q, qd, tau, run.dt)
        out.append(q)
    return np.array(out)


def check_contact(
    engine: str, plant=CONTACT_PLANT, tolerances: ConformanceTolerances = DEFAULT_TOLERANCES
) -> dict[str, float]:
    """A sphere falling onto its environment, unforced: the fall before contact matches semi-implicit Euler, and it
    comes to rest on the surface (signed distance within ``tolerances.resting_height``, normal force = statics, m g
    for the ball, within ``tolerances.statics_rtol``). Returns the three measures (m, m, relative); skipped without
    CAP_CONTACT."""
    if CAP_CONTACT not in get_engine_class(engine).capabilities:
        skip_check(f"engine {engine!r} does not declare capability {CAP_CONTACT!r}")
    plant = plant_of(plant)
    if not has_environment(plant) or not plant.collision_spheres:
        raise ValueError(f"plant {plant.name!r} has no environment or no collision sphere to touch it")
    run = _recorded_run(engine, plant, np.zeros(plant.n), CONTACT_SECONDS)
    reference = plant.reference()
    free = _free_motion(reference, run)
    touching = np.flatnonzero(_surface_gap(reference, plant, free) < 0)
    before = _before_contact(engine, run.q, free, int(touching[0]) if len(touching) else None, "the surface")
    assert before <= tolerances.pre_contact, (
        f"engine {engine!r}: the free fall before contact is {before:.3g} off semi-implicit Euler (bound "
        f"{tolerances.pre_contact:g})"
    )
    rest = _resting_start(len(run.t))
    gap = float(np.abs(_surface_gap(reference, plant, run.q[rest:])).max())
    assert gap <= tolerances.resting_height, (
        f"engine {engine!r}: not at rest on the surface: the sphere is up to {gap:.3g} m from it over the last "
        f"{RESTING_FRACTION:.0%} of the run (bound {tolerances.resting_height:g} m)"
    )
    found = sphere_contact(run, plant, reference)
    normal = found.normal[rest:-1]
    statics = np.sum(found.statics[rest:] * normal, axis=1)
    error = _statics_error(found.normal_force[rest:], statics)
    assert error <= tolerances.statics_rtol, (
        f"engine {engine!r}: the resting normal force is {error:.3g} relative off statics (bound "
        f"{tolerances.statics_rtol:g}; last {found.normal_force[-1]:.6g} N against {statics[-1]:.6g} N)"
    )
    return {"pre_contact_deviation": before, "resting_gap": gap, "normal_force_error": error}
