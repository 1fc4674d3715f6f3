"""What every conformance check shares (:mod:`harness.checks.conformance`, :mod:`harness.checks.conformance_contact`):
the tolerances, the plant lookup, the visible skip, and a run on an engine and on the discrete reference."""

from __future__ import annotations

import unittest
from dataclasses import dataclass

import numpy as np

from harness.engines import EngineSettings, make_engine
from harness.verdict.contact_common import ENGINE_PRECISION, STATICS_RTOL


@dataclass(frozen=True)
class ConformanceTolerances:
    """Relative errors for the audit; rad for trajectories; m (pin) and rad (coupling) for constraints; rad or m
    before contact and at rest, relative for the forces at rest (joint limits and contact)."""

    mass_rel: float = 1e-9
    bias_rel: float = 1e-9
    qdd_rel: float = 1e-8
    free_swing: float = 1e-8
    #: check_torque_response and check_settings (driven / re-configured runs against the discrete reference)
    driven: float = 1e-8
    #: check_constraints, fourbar pin: max ||phi|| over the run (m), the project's bound for constraint
    #: violation. Measured (0.5 s, dt = 1 ms): PyBullet 2.9e-8, DART 3.0e-8, MuJoCo 9.8e-8 (soft pin, solref
    #: 2 dt); reference 6.7e-6, its own O(dt) drift (exact KKT, semi-implicit Euler, no drift correction).
    #: An ignored pin: 1.5e-2 m (tests/engines/test_conformance_kit_fails.py)
    pin_violation: float = 1e-5
    #: check_constraints, coupling q3 = 2 q1 + 0.1: max |phi| (rad), the same bound. Measured: reference
    #: 2.9e-16, PyBullet 1.0e-9, MuJoCo 1.1e-6; DART's CouplerConstraint 2.5e-3 (inexact, docs/engines.md:
    #: its conformance class passes a wider bound with the reason). An ignored coupling: 0.27 rad
    coupling_violation: float = 1e-5
    #: check_joint_limits and check_contact: the largest deviation before contact from the same motion without the
    #: limit (the same engine, limits removed) or the environment (Pinocchio's semi-implicit Euler), rad or m.
    #: Measured: 0 on the four engines (pendulum1_limit, ball_drop)
    pre_contact: float = ENGINE_PRECISION
    #: check_joint_limits: the largest penetration past the limit at rest (rad, dt = 1 ms). Measured: MuJoCo
    #: 3.2e-9 (soft limit, solref 2 dt), Drake 4.0e-9 (SAP), DART 8e-15, PyBullet 0. An ignored limit: > 1 rad
    limit_penetration: float = 1e-6
    #: check_joint_limits and check_contact: the implied limit torque and the resting normal force at rest against
    #: statics, relative. Measured: <= 1e-12 on the four engines; a limit that clamps q and keeps q': 1.0 (no torque)
    statics_rtol: float = STATICS_RTOL
    #: check_contact: |signed distance of the sphere to the surface| at rest (m). Measured (ball_drop, 3 s, dt = 1 ms):
    #: MuJoCo 6.1e-10, PyBullet 0, DART 1.1e-7, Drake 2.0e-5 (point contact, m g / k). Contact acting 1 cm early
    #: (a margin): 1e-2
    resting_height: float = 1e-3


DEFAULT_TOLERANCES = ConformanceTolerances()


def plant_of(plant):
    import plants

    return plants.get(plant) if isinstance(plant, str) else plant


def skip_check(reason: str) -> None:
    raise unittest.SkipTest(reason)


def engine_run(
    engine: str, plant, q0, qd0, torques, hold: int = 1, settings: EngineSettings | None = None
) -> np.ndarray:
    """q (calls, n) after each ``step(torques[k], hold)`` from (q0, q'0) on a fresh engine."""
    sim = make_engine(engine, plant, settings)
    try:
        sim.set_state(np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float))
        out = []
        for tau in torques:
            sim.step(tau, hold)
            out.append(sim.get_state()[0])
        return np.array(out)
    finally:
        sim.close()


def reference_run(plant, q0, qd0, torques, hold: int, dt: float, gravity=None) -> np.ndarray:
    """The same as :func:`engine_run` by Pinocchio + semi-implicit Euler (damping held over each physics step)."""
    from plants.reference import ReferenceDynamics

    ref = (
        plant.reference()
        if gravity is None
        else ReferenceDynamics(plant.prepared.reference_path, plant.joints, plant.damping, gravity=gravity)
    )
    q, qd = np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float)
    out = []
    for tau in torques:
        for _ in range(hold):
            q, qd = ref.step_euler(q, qd, tau, dt)
        out.append(q)
    return np.array(out)
