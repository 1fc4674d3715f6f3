"""The contact and limit forces each engine reports from its own API (``EngineBase.contact_report``, logged per tick
by the closed loop as ``harness.engines.contact_log`` columns of trajectory.parquet), judged into ``contact.parquet``
beside the engine-free implied force of :mod:`harness.verdict.contact_common`, and the contact residuals of Le Lidec
et al. ("Contact Models in Robotics", arXiv 2304.06372) computed from them.

Against statics (``exact``): the resting normal force within STATICS_RTOL relative of statics (the ball: m g), the
resting force vector within :data:`FORCE_ATOL` N of statics J^-T (g - tau) (the pressing arm: (0, 10) N, point
contact), the resting limit torque within STATICS_RTOL relative of g(q) - tau. Against the implied force
(``exact``): the largest |f_reported - f_implied| over every step, at most :data:`AGREEMENT_RTOL` of the largest
implied force (measured on the four engines at the rigid preset, see :data:`AGREEMENT_RTOL`). An engine whose API
does not report a quantity gets the row with no value and the reason (:data:`NOT_REPORTED`).

The residuals (``band``: max over the steps with a reported contact, per engine, with the range across engines),
from the reported total force f (3,) N on the robot, its normal force f_n = f . n, tangential force
f_t = f - f_n n, penetration d (m, the engine's own), and the contact point's tangential velocity v_t (m/s, from
Pinocchio at the state after the step, the velocity the step's friction acts on):

- ``signorini_residual`` (N m): f_n |d|, the complementarity of the gap and the normal force (0 <= gap ⊥ f_n >= 0):
  zero for a rigid contact that pushes only at zero gap. Its max is the impact step (the free step overshoots by
  up to v dt and the contact pushes it out), the rest adds each engine's resting penetration.
- ``friction_cone_residual`` (N): max(0, |f_t| - mu f_n), the force outside Coulomb's cone (0 inside it).
- ``max_dissipation_residual`` (N): |f_t + mu f_n v_t / |v_t||, on the steps whose contact point slides faster
  than SLIP_SPEED: zero when the friction lies on the cone's edge against the slip (the maximum-dissipation
  principle); no row for a case that never slides.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from harness.engines.contact_log import LIMIT_FIELD
from harness.verdict.contact_common import (
    BAND_SETTING,
    ENGINE_PRECISION,
    KIND_BAND,
    KIND_EXACT,
    STATICS_RTOL,
    LimitRun,
    contact_row,
    implied_limit_torque,
)
from harness.verdict.contact_env import SLIP_SPEED

if TYPE_CHECKING:
    from harness.verdict.contact_env import SphereContact

#: N: the resting contact force vector against statics (the issue's 1e-3 N for point contact).
FORCE_ATOL = 1e-3
#: N: the same for hydroelastic contact (Drake's ``drake_contact_model = "hydroelastic"``; the issue's 1e-2 N): the
#: pressure field's total force acts on its central axis, not at the sphere's point nearest the surface where statics
#: J_p^-T (g - tau) puts it, so the vector differs (measured on arm_press_hydroelastic, 1e7 Pa, 1 ms:
#: (0.006956, 9.995665) N against (0, 10) N, 6.96e-3 N), and the normal force is judged at this absolute tolerance too.
HYDROELASTIC_FORCE_ATOL = 1e-2
#: The engine-reported force or limit torque against the implied one: the largest difference over every step, as
#: a fraction of the largest implied value. Measured at the rigid preset on every scenario of ``simxval run contact``
#: (1 ms and 0.25 ms): DART <= 1.8e-15, PyBullet <= 2.7e-14, MuJoCo <= 2.1e-11, Drake <= 3.3e-9 (SAP's reported
#: force against the velocity change it made, at the ball's impact).
AGREEMENT_RTOL = 1e-8
#: AGREEMENT_RTOL for hydroelastic contact: the reported force is the contact surface's total force on its central
#: axis (``harness.engines.drake_contact``), which carries the surface's moment but not its pitch (a moment along
#: the force). Measured on arm_press_hydroelastic (1 ms): 2.0e-7 of the largest implied 2.74 N m, on the rise's ticks
#: where the tip slips partly (ticks 34-40); 1e-12 N m elsewhere and at rest (the centroid without the moment: 1.1e-3).
HYDROELASTIC_AGREEMENT_RTOL = 1e-6
#: Why an engine's API gives no joint-limit force (measured; the row stays, with no value).
NOT_REPORTED = {
    "pybullet": "PyBullet reports no joint-limit force: the joint's reaction wrench (enableJointForceTorqueSensor) "
    "is the whole wrench it transmits (1.16 N m about the axis of pendulum1_limit swinging free)",
    "drake": "Drake reports no joint-limit force: SAP's limit constraints have no output port and the reaction "
    "forces port gives the whole joint wrench",
}
#: The contact residuals: (quantity, unit, definition) in the order of the rows.
RESIDUALS = (
    ("signorini_residual", "N m", "f_n |d|: normal force times the engine's penetration"),
    ("friction_cone_residual", "N", "max(0, |f_t| - mu f_n)"),
    ("max_dissipation_residual", "N", f"|f_t + mu f_n v_t/|v_t||, steps sliding faster than {SLIP_SPEED:g} m/s"),
)


def reported_force(reported: Mapping[str, np.ndarray]) -> np.ndarray:
    """The reported total contact force on the robot, (K, 3) N in world axes."""
    return np.stack([reported[f"contact_force_{axis}"] for axis in "xyz"], axis=1)


def reported_generalized_force(reported: Mapping[str, np.ndarray], run: LimitRun, reference, link: str) -> np.ndarray:
    """J_p(q_k)^T f_k (K - 1, n) in joint units: the generalized force of the reported total force f applied at the
    reported contact point p on ``link`` (Pinocchio's point Jacobian, ``reference`` = ``plant.reference()``); 0 on
    a step without contact. This is what the implied tau_c must equal if the report is the force the engine applied
    (compared in joint space: a force mapped back through J^-T would depend on where the point is taken)."""
    steps = len(run.t) - 1
    force = reported_force(reported)[:steps]
    point = np.stack([reported[f"contact_point_{axis}"] for axis in "xyz"], axis=1)[:steps]
    out = np.zeros((steps, run.q.shape[1]))
    for k in np.flatnonzero(reported["contact_count"][:steps] > 0):
        placement = reference.frame_placement(link, run.q[k])
        local = placement[:3, :3].T @ (point[k] - placement[:3, 3])
        out[k] = reference.point_jacobian(link, run.q[k], local).T @ force[k]
    return out


def signorini_residual(normal_force: np.ndarray, penetration: np.ndarray) -> np.ndarray:
    """f_n |d| (N m) per step: normal force (K,) N times the penetration or gap (K,) m."""
    return np.asarray(normal_force, dtype=float) * np.abs(np.asarray(penetration, dtype=float))


def friction_cone_residual(tangential: np.ndarray, normal_force: np.ndarray, mu: float) -> np.ndarray:
    """max(0, |f_t| - mu f_n) (N) per step: tangential force (K, 3) N, normal force (K,) N, friction coefficient."""
    return np.maximum(np.linalg.norm(tangential, axis=1) - mu * np.asarray(normal_force, dtype=float), 0.0)


def max_dissipation_residual(
    tangential: np.ndarray, normal_force: np.ndarray, slip_velocity: np.ndarray, mu: float
) -> np.ndarray:
    """|f_t + mu f_n v_t / |v_t|| (N) per step: tangential force (K, 3) N, normal force (K,) N, the contact point's
    tangential velocity (K, 3) m/s (nonzero: pick the sliding steps first)."""
    speed = np.linalg.norm(slip_velocity, axis=1)
    direction = slip_velocity / speed[:, None]
    return np.linalg.norm(tangential + mu * np.asarray(normal_force, dtype=float)[:, None] * direction, axis=1)


def _agreement_row(
    quantity: str, engine: str, difference: float, peak: float, unit: str, what: str, rtol: float = AGREEMENT_RTOL
) -> dict:
    """The exact row of the largest |reported - implied| over every step against ``rtol`` of ``peak``."""
    allowed = rtol * max(peak, ENGINE_PRECISION)
    return contact_row(
        quantity,
        KIND_EXACT,
        engine,
        difference,
        unit,
        reference=peak,
        tolerance=rtol,
        passed=bool(difference <= allowed) if math.isfinite(difference) else None,
        note=f"max over every step of |{what} reported - implied|, against {rtol:g} of the largest "
        f"implied ({peak:.6g} {unit})",
    )


def _not_logged(quantity: str, engine: str, unit: str, why: str) -> dict[str, Any]:
    return contact_row(quantity, KIND_EXACT, engine, None, unit, passed=None, note=why)


def _resting_rows(
    found: "SphereContact", force: np.ndarray, normal_force: np.ndarray, hydroelastic: bool = False
) -> list[dict[str, Any]]:
    """The reported resting normal force and force vector (means over the rest) against statics: STATICS_RTOL
    relative and FORCE_ATOL N, or HYDROELASTIC_FORCE_ATOL N for both where the contact was ``hydroelastic``."""
    if found.resting_force is None or found.resting_start is None:
        return []
    window = slice(found.resting_start, len(found.force))
    normal = float(np.nanmean(normal_force[window]))
    mean = np.nanmean(force[window], axis=0)
    statics_normal = float(found.resting_statics @ found.resting_normal)
    error = float(np.abs(mean - found.resting_statics).max())
    scale = max(abs(statics_normal), ENGINE_PRECISION)
    if hydroelastic:
        normal_rtol, force_atol = HYDROELASTIC_FORCE_ATOL / scale, HYDROELASTIC_FORCE_ATOL
        how = f"hydroelastic: within {HYDROELASTIC_FORCE_ATOL:g} N"
    else:
        normal_rtol, force_atol, how = STATICS_RTOL, FORCE_ATOL, "relative"
    return [
        contact_row(
            "engine_resting_normal_force",
            KIND_EXACT,
            found.engine,
            normal,
            "N",
            reference=statics_normal,
            tolerance=normal_rtol,
            passed=abs(normal - statics_normal) <= normal_rtol * scale,
            note=f"{how}; the engine's own normal force, mean over the rest, against statics J_p^-T (g - tau)",
        ),
        contact_row(
            "engine_resting_force_error",
            KIND_EXACT,
            found.engine,
            error,
            "N",
            reference=float(np.linalg.norm(found.resting_statics)),
            tolerance=force_atol,
            passed=error <= force_atol,
            note=f"largest component of the engine's mean resting force {np.round(mean, 6).tolist()} N minus statics "
            f"{np.round(found.resting_statics, 6).tolist()} N" + (" (hydroelastic)" if hydroelastic else ""),
        ),
    ]


def _residuals(found: "SphereContact", run: LimitRun, mu: float) -> dict[str, float | None]:
    """Each residual's max over the steps with a reported contact (None: no such step)."""
    steps = len(found.force)
    reported = run.reported
    force = reported_force(reported)[:steps]
    normal_force = reported["contact_normal_force"][:steps]
    normal = np.stack([reported[f"contact_normal_{axis}"] for axis in "xyz"], axis=1)[:steps]
    touching = reported["contact_count"][:steps] > 0
    if not touching.any():
        return dict.fromkeys(name for name, _, _ in RESIDUALS)
    f_n, normal = normal_force[touching], normal[touching]
    tangential = force[touching] - f_n[:, None] * normal
    found_values: dict[str, float | None] = {
        "signorini_residual": float(signorini_residual(f_n, reported["contact_penetration"][:steps][touching]).max()),
        "friction_cone_residual": float(friction_cone_residual(tangential, f_n, mu).max()),
        "max_dissipation_residual": None,
    }
    slip = found.tangential_velocity[1 : steps + 1][touching]
    sliding = np.linalg.norm(slip, axis=1) > SLIP_SPEED
    if sliding.any():
        value = max_dissipation_residual(tangential[sliding], f_n[sliding], slip[sliding], mu)
        found_values["max_dissipation_residual"] = float(value.max())
    return found_values


def environment_force_rows(
    found: Mapping[str, "SphereContact"], runs: Mapping[str, LimitRun], friction: float, reference, unit: str
) -> list[dict[str, Any]]:
    """The rows of one group of an environment scenario: per engine the reported force against statics and, as a
    generalized force (:func:`reported_generalized_force`), against the implied tau_c; across the engines, the
    residual bands (``friction`` the pair's mu; ``reference`` = ``plant.reference()``; ``unit`` the joints' force
    unit, "N m" or "N")."""
    rows: list[dict[str, Any]] = []
    residuals: dict[str, dict[str, float | None]] = {}
    for engine, contact in found.items():
        reported = runs[engine].reported
        if "contact_normal_force" not in reported:
            rows.append(_not_logged("engine_contact_force", engine, "N", "no engine-reported contact force logged"))
            continue
        steps = len(contact.force)
        force = reported_force(reported)[:steps]
        run = runs[engine]
        rows += _resting_rows(contact, force, reported["contact_normal_force"][:steps], run.hydroelastic)
        tau_c = implied_limit_torque(reference, run.q, run.qd, run.tau, run.dt)
        generalized = reported_generalized_force(reported, run, reference, contact.link)
        difference = float(np.nanmax(np.abs(generalized - tau_c), initial=0.0))
        peak = float(np.abs(tau_c).max(initial=0.0))
        rtol = HYDROELASTIC_AGREEMENT_RTOL if run.hydroelastic else AGREEMENT_RTOL
        rows.append(_agreement_row("engine_vs_implied_force", engine, difference, peak, unit, "J_p^T f", rtol))
        residuals[engine] = _residuals(contact, runs[engine], friction)
    for quantity, unit, definition in RESIDUALS:
        values = {e: r[quantity] for e, r in residuals.items() if r[quantity] is not None}
        low, high = (min(values.values()), max(values.values())) if values else (None, None)
        for engine, value in values.items():
            note = f"{definition}; max over the steps in contact (mu = {friction:g})"
            rows.append(
                contact_row(
                    quantity,
                    KIND_BAND,
                    engine,
                    value,
                    unit,
                    band_low=low,
                    band_high=high,
                    moved_by=BAND_SETTING,
                    note=note,
                )
            )
    return rows


def limit_force_rows(found: Mapping[str, Any], runs: Mapping[str, LimitRun]) -> list[dict[str, Any]]:
    """The rows of one group of a limit scenario (``found``: ``harness.verdict.contact.CaseContact`` by engine): per
    engine its reported limit torque on the struck joint against
    statics (a run ending on the limit) and against the implied torque, or the reason it is not reported."""
    rows = []
    silent = [e for e, c in found.items() if c.onset is not None and LIMIT_FIELD not in runs[e].reported]
    why = "; ".join(NOT_REPORTED.get(e, f"engine {e!r} reported no joint-limit force") for e in silent)
    for engine, contact in found.items():
        reported = runs[engine].reported.get(LIMIT_FIELD)
        if contact.onset is None:
            continue
        if reported is None:
            rows.append(_not_logged("engine_limit_torque", engine, "N m", why))
            continue
        torque = reported[: len(contact.limit_torque), contact.joint]
        if contact.resting_torque is not None:
            value, statics = float(torque[-1]), float(contact.statics_torque)
            rows.append(
                contact_row(
                    "engine_resting_limit_torque",
                    KIND_EXACT,
                    engine,
                    value,
                    "N m",
                    reference=statics,
                    tolerance=STATICS_RTOL,
                    passed=abs(value - statics) <= STATICS_RTOL * max(abs(statics), ENGINE_PRECISION),
                    note="relative; the engine's own limit torque on the last step against statics g(q) - tau",
                )
            )
        difference = float(np.nanmax(np.abs(torque - contact.limit_torque), initial=0.0))
        peak = float(np.abs(contact.limit_torque).max(initial=0.0))
        rows.append(_agreement_row("engine_vs_implied_limit_torque", engine, difference, peak, "N m", "tau_limit"))
    return rows
