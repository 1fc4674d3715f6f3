"""The verdict of contact with the environment (issue 21, slice 2): what a plant's collision sphere did against the
ground plane and the boxes of ``plant.environment``, per case and per group of engines, judged by kind into
``contact.parquet`` (:mod:`harness.verdict.contact` writes the table).

Engine-free, as the joint-limit verdict: the sphere's pose and Jacobians come from Pinocchio frame placements
(``plant.reference()``), the force from the implied constraint torque tau_c of :mod:`harness.verdict.contact_common`:
the contact force at the sphere's contact point p (its point nearest the touched surface) is f = J_p(q)^-T tau_c
(least squares, (3,) N in world axes; for the 1-dof ball it is tau_c along the normal), the statics force the
same of g(q) - tau. Penetration = radius - signed distance of the sphere's centre to the nearest plane or box.

The quantities and their kinds (measured on MuJoCo 4.0.1, PyBullet 3.2.7, DART 6.20, Drake 1.51 at the rigid preset):

- ``exact``: the contact onset (the first tick the contact force changed) within ONSET_TOLERANCE tick of the free
  crossing (the ball: one tick after it on every engine); the free motion before contact against Pinocchio's
  semi-implicit Euler (<= ENGINE_PRECISION; measured <= 1e-16 m); the resting normal force within STATICS_RTOL of
  statics (the ball: 9.8100 N = m g on every engine), and the tangential force within STATICS_RTOL of the normal
  force (the pressing arm: (0, 10.0000) N = J^-T (g - tau), i.e. 1e-3 N); the slip onset: the commanded ratio
  |f_t| / f_n at the first tick the contact point slides faster than SLIP_SPEED, over mu, within SLIP_WINDOW
  (measured 1.01-1.04 with every engine's combination rule inverted; DART's Dantzig solver slips at 0.77).
- ``convergent``: the peak penetration, at dt against dt / 4. The step that reaches the surface is free and ends up
  to one step's travel (v dt) inside it, wherever the crossing falls in the step (1.8e-3 m at 1 ms, 0.70e-3 m at
  0.25 ms: not a linear shrink); what the contact law lets through beyond that free overshoot must shrink at least
  linearly or be at PENETRATION_FLOOR already.
- ``band``: the resting penetration (each engine's own law: MuJoCo's soft constraint, solref (2 dt, 1) and solimp
  0.9999 give 6e-8 m at 1 ms; PyBullet rests at its contact slop, 1e-5 m; DART corrects to 1.5e-8 m at 1 mm/s;
  Drake's point contact sits at m g / k, k = 5e5 N/m: 1.96e-5 m), the rebound (MuJoCo 0.15, PyBullet 0.05, DART and
  Drake SAP 0), the creep while sticking at CREEP_RATIO (MuJoCo 2.7e-6 m, Drake 9.5e-7, DART 2e-8, PyBullet 0),
  and the cross-engine deviation during contact. The setting that moves them is ``contact_preset``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from harness.verdict.contact_common import (
    ACTIVE_TORQUE,
    BAND_SETTING,
    ENGINE_PRECISION,
    KIND_BAND,
    KIND_CONVERGENT,
    KIND_EXACT,
    REBOUND_WINDOW,
    RESTING_FRACTION,
    SHRINK_MARGIN,
    STATICS_RTOL,
    LimitRun,
    contact_row,
    group_rows,
    implied_limit_torque,
    onset_row,
)

if TYPE_CHECKING:
    from plants import Plant

#: m/s: the contact point slips when its tangential speed exceeds this (the issue's 1 cm/s).
SLIP_SPEED = 1e-2
#: The window of slip onset ratio / mu (a 0.5/s ramp detected at 1 cm/s reads 0.005-0.02 above mu).
SLIP_WINDOW = (0.98, 1.06)
#: The commanded ratio |f_t| / f_n at which the creep while sticking is read.
CREEP_RATIO = 0.25
#: m: a sphere starts clear of the environment when it is at least this far from it (arm2_press starts touching).
CLEAR_GAP = 1e-9
#: m: a penetration beyond the free overshoot at or below this has converged already.
PENETRATION_FLOOR = 1e-9
#: A commanded ratio |f_t| / f_n above this is a tangential push (the press's is rounding, about 1e-16).
RAMP_FLOOR = 1e-9


def box_distance(points: np.ndarray, position, size) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (K,) m of points (K, 3) to an axis-aligned box (centre ``position`` (3,), full extents
    ``size`` (3,)), negative inside, and the outward unit normal (K, 3) of the nearest face."""
    local = np.asarray(points, dtype=float) - np.asarray(position, dtype=float)
    excess = np.abs(local) - np.asarray(size, dtype=float) / 2
    outside = np.maximum(excess, 0.0)
    outside_norm = np.linalg.norm(outside, axis=1)
    distance = outside_norm + np.minimum(excess.max(axis=1), 0.0)
    sign = np.where(local < 0, -1.0, 1.0)
    face = np.zeros_like(local)
    face[np.arange(len(local)), np.argmax(excess, axis=1)] = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where((outside_norm > 0)[:, None], outside / outside_norm[:, None], face) * sign
    return distance, normal


def surface_distance(points: np.ndarray, environment) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (K,) m of points (K, 3) to the nearest surface of ``environment`` (the ground z = 0, its
    boxes) and that surface's outward unit normal (K, 3); +inf and zeros for an empty environment."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    best = np.full(len(points), math.inf)
    normal = np.zeros_like(points)
    candidates = [(points[:, 2], np.tile([0.0, 0.0, 1.0], (len(points), 1)))] if environment.ground else []
    candidates += [box_distance(points, box.position, box.size) for box in environment.boxes]
    for distance, direction in candidates:
        closer = distance < best
        best = np.where(closer, distance, best)
        normal[closer] = direction[closer]
    return best, normal


def joint_unit(reference) -> str:
    """The unit of the plant's joint positions: "m" if every joint is prismatic, "rad" if none is."""
    kinds = {j.shortname().startswith("JointModelP") for j in list(reference.model.joints)[1:]}
    return "m" if kinds == {True} else "rad" if kinds == {False} else "rad or m"


@dataclass
class SphereContact:
    """What one collision sphere (``link``) did against the environment in one case.

    ``starts_clear``: the sphere is clear of the environment at tick 0 (an impact follows); ``sideways``: the joints
    can move the contact point along the surface (a tangential force can be resisted and measured). Per tick:
    ``centre`` (K, 3) m, ``penetration`` (K,) m (>= 0), ``normal`` (K, 3) of the nearest surface, ``speed`` (K,) m/s
    the contact point's tangential speed; per step: ``force`` and ``statics`` (K - 1, 3) N the contact force
    J_p^-T tau_c and statics J_p^-T (g - tau), ``normal_force`` (K - 1,) N. Ticks (None where it did not happen):
    ``onset`` (the first tick the contact force changed, for a sphere starting clear), ``free_crossing`` (the first
    tick the free motion penetrates), ``release``. Values (None where they do not apply): ``peak`` and
    ``free_overshoot`` m (the free motion's depth at its crossing), ``free_deviation`` (joint unit, the largest
    |q - q_free| before the onset), ``resting_penetration`` m, ``resting_force``, ``resting_statics`` (3,) N and
    ``resting_normal`` (3,) (a run ending at rest in contact), ``rebound`` (normal speed away / speed at impact),
    ``slip_ratio`` (commanded |f_t| / f_n at the slip), ``creep`` m (tangential travel from the ramp's start to
    CREEP_RATIO while sticking)."""

    engine: str
    link: str
    starts_clear: bool
    sideways: bool
    centre: np.ndarray
    penetration: np.ndarray
    normal: np.ndarray
    speed: np.ndarray
    force: np.ndarray
    statics: np.ndarray
    normal_force: np.ndarray
    onset: int | None = None
    free_crossing: int | None = None
    release: int | None = None
    peak: float = 0.0
    free_overshoot: float | None = None
    free_deviation: float | None = None
    resting_penetration: float | None = None
    resting_force: np.ndarray | None = None
    resting_statics: np.ndarray | None = None
    resting_normal: np.ndarray | None = None
    rebound: float | None = None
    slip_ratio: float | None = None
    creep: float | None = None
    #: (K, 3) m/s: the contact point's velocity along the surface, per tick
    tangential_velocity: np.ndarray | None = None
    #: the first tick of the final rest (see ``resting_force``), or None
    resting_start: int | None = None


def has_environment(plant: "Plant") -> bool:
    """Whether a plant has something to touch (``plant.environment`` not empty)."""
    environment = getattr(plant, "environment", None)
    return environment is not None and not environment.empty


def _sphere_depth(reference, sphere, q: np.ndarray, environment) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre (K, 3) m, depth radius - distance (K,) m (negative when clear) and normal (K, 3) of one sphere
    (link, centre (3,) in the link frame, radius m) at positions q (K, n)."""
    link, local, radius = sphere
    centre = np.array([reference.point_position(link, qk, local) for qk in np.atleast_2d(q)])
    distance, normal = surface_distance(centre, environment)
    return centre, radius - distance, normal


def sphere_contact(run: LimitRun, plant: "Plant", reference=None, *, spheres=None, environment=None) -> SphereContact:
    """The contact quantities of one case (:class:`SphereContact`) for the sphere of ``spheres`` (default
    ``plant.collision_spheres``) that penetrates most, against ``environment`` (default ``plant.environment``).
    ValueError if a tick is not one physics step or the plant has no sphere."""
    if not run.one_step_ticks:
        raise ValueError("the contact verdict needs one physics step per logged tick (control_dt == dt, log_every = 1)")
    reference = plant.reference() if reference is None else reference
    spheres = tuple(plant.collision_spheres if spheres is None else spheres)
    environment = plant.environment if environment is None else environment
    if not spheres:
        raise ValueError(f"plant {plant.name!r} has no collision sphere to judge")
    depths = [_sphere_depth(reference, s, run.q, environment) for s in spheres]
    chosen = int(np.argmax([d[1].max() for d in depths]))
    (link, local, radius), (centre, depth, normal) = spheres[chosen], depths[chosen]
    jacobians = _contact_jacobians(reference, link, local, radius, run.q, normal)
    velocity = np.einsum("kij,kj->ki", jacobians, run.qd)
    tangential = velocity - np.sum(velocity * normal, axis=1)[:, None] * normal
    tau_c = implied_limit_torque(reference, run.q, run.qd, run.tau, run.dt)
    gravity = reference.inverse_dynamics_batch(run.q[:-1], np.zeros_like(run.qd[:-1]), np.zeros_like(run.qd[:-1]))
    inverse = np.linalg.pinv(np.transpose(jacobians[:-1], (0, 2, 1)))
    force = np.einsum("kij,kj->ki", inverse, tau_c)
    statics = np.einsum("kij,kj->ki", inverse, gravity - run.tau[:-1])
    found = SphereContact(
        run.engine,
        link,
        bool(depth[0] < -CLEAR_GAP),
        _pushes_sideways(jacobians[-1], normal[-1]),
        centre,
        np.maximum(depth, 0.0),
        normal,
        np.linalg.norm(tangential, axis=1),
        force,
        statics,
        np.sum(force * normal[:-1], axis=1),
        peak=float(max(depth.max(), 0.0)),
        tangential_velocity=tangential,
    )
    acting = np.abs(tau_c).max(axis=1, initial=0.0) > ACTIVE_TORQUE
    in_contact = (depth[:-1] > 0) | acting
    contact_ticks = np.flatnonzero(in_contact)
    if len(contact_ticks) and contact_ticks[-1] + 1 < len(tau_c):
        found.release = int(contact_ticks[-1]) + 1
    if found.starts_clear:
        _impact(found, run, reference, spheres[chosen], environment, acting, velocity)
    _resting(found, in_contact)
    _slip(found)
    return found


def _pushes_sideways(jacobian: np.ndarray, normal: np.ndarray) -> bool:
    """Whether the joints can move the contact point along the surface (a (3, n) ``jacobian``, ``normal`` (3,))."""
    along_surface = jacobian - np.outer(normal, normal) @ jacobian
    return bool(np.abs(along_surface).max(initial=0.0) > CLEAR_GAP)


def _contact_jacobians(reference, link: str, local, radius: float, q: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(K, 3, n) Jacobians of the sphere's contact point p = centre - radius normal, world axes, m per joint unit."""
    found = []
    for qk, nk in zip(q, normal):
        rotation = reference.frame_placement(link, qk)[:3, :3]
        found.append(reference.point_jacobian(link, qk, np.asarray(local, dtype=float) - radius * rotation.T @ nk))
    return np.array(found)


def _impact(found: SphereContact, run: LimitRun, reference, sphere, environment, acting, velocity) -> None:
    """Onset, free crossing and overshoot, free-motion deviation and rebound of a sphere that starts clear."""
    first = np.flatnonzero(acting)
    if len(first) == 0:
        return
    found.onset = int(first[0]) + 1
    q, qd = run.q[0].copy(), run.qd[0].copy()
    deviation = 0.0
    for k in range(len(run.t)):
        if k < found.onset:
            deviation = max(deviation, float(np.abs(run.q[k] - q).max()))
        depth = _sphere_depth(reference, sphere, q[None, :], environment)[1][0]
        if depth > 0 and found.free_crossing is None:
            found.free_crossing, found.free_overshoot = k, float(depth)
        if k >= found.onset and found.free_crossing is not None or k == len(run.t) - 1:
            break
        q, qd = reference.step_euler(q, qd, run.tau[k], run.dt)
    found.free_deviation = deviation
    normal_speed = np.sum(velocity * found.normal, axis=1)
    impact = -normal_speed[found.onset - 1]
    if impact > 0:
        end = found.onset + max(1, int(round(REBOUND_WINDOW / run.dt)))
        end = min(end, found.release if found.release is not None else len(run.t))
        found.rebound = float(max(normal_speed[found.onset : end].max(initial=0.0), 0.0) / impact)


def _resting(found: SphereContact, in_contact: np.ndarray) -> None:
    """The rest at the end, if the final RESTING_FRACTION of the run is in contact and still (the contact point
    slower than SLIP_SPEED): the largest penetration there and the mean contact and statics force."""
    ticks = len(found.penetration)
    start = min(int(ticks * (1 - RESTING_FRACTION)), ticks - 2)
    if found.release is not None or not in_contact[start:].all() or found.speed[start:].max() > SLIP_SPEED:
        return
    found.resting_start = start
    found.resting_penetration = float(found.penetration[start:].max())
    found.resting_force = found.force[start:].mean(axis=0)
    found.resting_statics = found.statics[start:].mean(axis=0)
    found.resting_normal = found.normal[-1]


def _slip(found: SphereContact) -> None:
    """Slip onset and creep of a run whose command pushes along the surface (a commanded ratio |f_t| / f_n above
    RAMP_FLOOR): the ratio on the step before the contact point first slides faster than SLIP_SPEED, and the
    centre's tangential travel from the first pushing tick to the first at CREEP_RATIO, if it still sticks there."""
    normal = found.normal[:-1]
    along = np.sum(found.statics * normal, axis=1)
    across = np.linalg.norm(found.statics - along[:, None] * normal, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(along > 0, across / along, 0.0)
    pushing = np.flatnonzero(ratio > RAMP_FLOOR)
    if len(pushing) == 0:
        return
    start = int(pushing[0])
    sliding = np.flatnonzero(found.speed[start + 1 :] > SLIP_SPEED)
    slip = start + 1 + int(sliding[0]) if len(sliding) else None
    found.slip_ratio = math.nan if slip is None else float(ratio[slip - 1])
    reached = np.flatnonzero(ratio[start:] >= CREEP_RATIO)
    if len(reached) and (slip is None or start + reached[0] < slip):
        travel = found.centre[start + int(reached[0])] - found.centre[start]
        travel = travel - np.dot(travel, found.normal[start]) * found.normal[start]
        found.creep = float(np.linalg.norm(travel))


def case_rows(found: SphereContact, unit: str) -> list[dict[str, Any]]:
    """The exact rows of one case: onset and free motion (a sphere starting clear), the resting force against
    statics, the slip onset against mu (the touched pair's ``friction``, added by :func:`environment_rows`)."""
    rows = []
    if found.starts_clear and found.onset is None:
        rows.append(contact_row("onset_tick", KIND_EXACT, found.engine, None, "tick", passed=False, note="no contact"))
    if found.onset is not None and found.free_crossing is not None:
        note = "the first tick the contact force changed, against the free crossing"
        rows.append(onset_row(found.engine, found.onset, found.free_crossing, note))
    if found.free_deviation is not None:
        value = found.free_deviation
        note = "max |q - q_free| before the onset, q_free Pinocchio's semi-implicit Euler"
        rows.append(
            contact_row(
                "free_motion_deviation",
                KIND_EXACT,
                found.engine,
                value,
                unit,
                tolerance=ENGINE_PRECISION,
                passed=value <= ENGINE_PRECISION,
                note=note,
            )
        )
    return rows + _force_rows(found)


def _force_rows(found: SphereContact) -> list[dict[str, Any]]:
    """The resting normal force against statics (relative STATICS_RTOL) and, where the plant can push sideways (more
    than one joint), the resting tangential force (absolute, STATICS_RTOL of the statics normal force)."""
    if found.resting_force is None:
        return []
    n = found.resting_normal
    normal, statics_normal = float(found.resting_force @ n), float(found.resting_statics @ n)
    scale = max(abs(statics_normal), ENGINE_PRECISION)
    rows = [
        contact_row(
            "resting_normal_force",
            KIND_EXACT,
            found.engine,
            normal,
            "N",
            reference=statics_normal,
            tolerance=STATICS_RTOL,
            passed=abs(normal - statics_normal) <= STATICS_RTOL * scale,
            note="relative; J_p^-T tau_c against statics J_p^-T (g - tau), mean over the rest",
        )
    ]
    if found.sideways:
        tangential = found.resting_force - normal * n
        statics_tangential = found.resting_statics - statics_normal * n
        error = float(np.abs(tangential - statics_tangential).max())
        rows.append(
            contact_row(
                "resting_tangential_force",
                KIND_EXACT,
                found.engine,
                float(np.linalg.norm(tangential)),
                "N",
                reference=float(np.linalg.norm(statics_tangential)),
                tolerance=STATICS_RTOL * scale,
                passed=error <= STATICS_RTOL * scale,
                note=f"N, absolute ({STATICS_RTOL:g} of the normal force); largest component error {error:.3g} N",
            )
        )
    return rows


def slip_rows(found: SphereContact, friction: float) -> list[dict[str, Any]]:
    """The slip onset ratio / ``friction`` (mu) against SLIP_WINDOW (shown as the band), for a pushing run."""
    if found.slip_ratio is None:
        return []
    value = found.slip_ratio / friction if friction > 0 else math.nan
    low, high = SLIP_WINDOW
    note = f"commanded |f_t| / f_n when the contact point first slides faster than {SLIP_SPEED:g} m/s, over mu = "
    note += f"{friction:g}; must lie in {low:g} .. {high:g}" + ("" if math.isfinite(value) else "; it never slipped")
    passed = bool(low <= value <= high) if math.isfinite(value) else False
    return [
        contact_row(
            "slip_onset_over_mu",
            KIND_EXACT,
            found.engine,
            value,
            "1",
            reference=1.0,
            band_low=low,
            band_high=high,
            passed=passed,
            note=note,
        )
    ]


def convergent_rows(coarse: SphereContact, fine: SphereContact | None, ratio: float) -> list[dict[str, Any]]:
    """The peak penetration of ``coarse`` against ``fine`` (the same case at dt / ``ratio``): what it exceeds the
    free overshoot by must shrink by at least ratio / SHRINK_MARGIN, or be at PENETRATION_FLOOR already."""
    if coarse.onset is None or coarse.free_overshoot is None:
        return []
    excess = coarse.peak - coarse.free_overshoot
    required = ratio / SHRINK_MARGIN
    fine_excess = None if fine is None or fine.free_overshoot is None else fine.peak - fine.free_overshoot
    base = f"beyond the free step's overshoot {coarse.free_overshoot:.3g} m: {excess:.3g} m"
    if excess <= PENETRATION_FLOOR:
        passed, note = True, f"{base}, at the floor ({PENETRATION_FLOOR:g} m)"
    elif fine_excess is None:
        passed, note = None, f"{base}; no finer-step run to compare with"
    else:
        shrink = excess / fine_excess if fine_excess > 0 else math.inf
        passed = shrink >= required
        note = f"{base}, {fine_excess:.3g} m at dt/{ratio:g}: shrinks {shrink:.3g}x (at least {required:.3g})"
    return [
        contact_row(
            "peak_penetration",
            KIND_CONVERGENT,
            coarse.engine,
            coarse.peak,
            "m",
            reference=None if fine is None else fine.peak,
            tolerance=required,
            passed=passed,
            note=note,
        )
    ]


def _band_rows(found: Mapping[str, SphereContact], quantity: str, attribute: str, note: str) -> list[dict[str, Any]]:
    """One band row per engine of ``attribute`` (m), with the range across the engines that have it."""
    values = {e: getattr(c, attribute) for e, c in found.items() if getattr(c, attribute) is not None}
    if not values:
        return []
    low, high = min(values.values()), max(values.values())
    return [
        contact_row(quantity, KIND_BAND, e, v, "m", band_low=low, band_high=high, moved_by=BAND_SETTING, note=note)
        for e, v in values.items()
    ]


def environment_rows(
    found: Mapping[str, SphereContact],
    runs: Mapping[str, LimitRun],
    fine: Mapping[str, SphereContact],
    ratio: float | None,
    friction: float,
    unit: str,
) -> list[dict[str, Any]]:
    """Every row of one group (one case on each engine): per engine its exact rows, the slip onset and, with a
    finer-step sibling (``fine`` by engine, dt ratio ``ratio``; None without one), the convergent peak penetration;
    across engines the bands (resting penetration, creep) and :func:`group_rows` (rebound, onset spread, the
    cross-engine deviation in ``unit`` before, during and after contact) of the spheres that start clear."""
    rows = []
    for engine, contact in found.items():
        rows += case_rows(contact, unit) + slip_rows(contact, friction)
        if ratio is not None:
            rows += convergent_rows(contact, fine.get(engine), ratio)
    rows += _band_rows(found, "resting_penetration", "resting_penetration", "each engine's own contact law at rest")
    rows += _band_rows(
        found, "creep", "creep", f"tangential travel while sticking, up to |f_t| / f_n = {CREEP_RATIO:g}"
    )
    clear = {e: c for e, c in found.items() if c.starts_clear}
    return rows + group_rows(clear, {e: runs[e] for e in clear}, unit)
