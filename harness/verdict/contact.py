"""The contact verdict of a stored run, and ``contact.parquet``: for joint limits (here) and for contact with the
environment (:mod:`harness.verdict.contact_env`, for a plant whose ``environment`` is not empty). The joint limits:
per case, what the limit did (penetration, onset, the implied limit torque, the rest on the limit, the rebound); per
group of engines, how far apart they were before, during and after contact; each quantity judged by its kind.

Nothing here reads an engine's own contact API: the limit torque is the engine-free implied constraint torque

    tau_c[k] = M(q_k) (q'_{k+1} - q'_k) / dt + b(q_k, q'_k) + damping q'_k - tau_k        (N m, per joint)

from Pinocchio (``plant.reference().inverse_dynamics_batch``), which is exact for the semi-implicit Euler step every
engine takes when a tick is one physics step (control_dt == dt, log_every == 1): away from the limit it is zero to
rounding (about 1e-11 N m), on the limit it is the torque the limit applied during the step from tick k to k + 1.

The three kinds (issue 21):

- ``exact``: a fixed tolerance. The cross-engine deviation before the first contact (<= :data:`ENGINE_PRECISION`
  rad: the engines run the same free semi-implicit Euler there); the contact onset within :data:`ONSET_TOLERANCE`
  tick of the free crossing (measured on the four engines: MuJoCo acts the step after the crossing, DART on it,
  Drake SAP one step before it); the limit torque at rest within :data:`STATICS_RTOL` of statics g(q) - tau.
- ``convergent``: the peak penetration and the resting offset at dt against the same scenario at a finer step
  (the same case at the next finer step of the scenario's own ``dt`` grid, or a sibling scenario declared alike
  but for ``dt``, see :func:`finer_scenarios`) must shrink at least linearly:
  value(dt) / value(dt / r) >= r / :data:`SHRINK_MARGIN` (measured: proportional to dt on MuJoCo and PyBullet,
  dt^2 on Drake SAP); a value already at engine precision at dt passes. The cross-engine deviation after the limit
  releases must decay: at the end <= :data:`RELEASE_DECAY` of the largest it reached after the release.
- ``band``: no equality test, the range across engines: the rebound (MuJoCo 0.13, PyBullet 0.10 and 0.41 at ERP
  0.8, DART and Drake SAP 0: it does not shrink with dt or stiffness; the engine setting that moves it is
  ``contact_preset``), the onset spread and the deviation during contact. A scenario declared again at the other
  preset widens the rebound's band to the range across engines and presets and names what moves it
  (:mod:`harness.verdict.contact_presets`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from harness.results.layout import CASES_TABLE, CONTACT_TABLE
from harness.results.status import Status
from harness.results.store import RunFolder, StoreError
from harness.verdict.contact_common import (
    ACTIVE_TORQUE,
    BAND_SETTING,
    CONTACT_COLUMNS,
    ENGINE_PRECISION,
    GROUP_ENGINE,
    KIND_BAND,
    KIND_CONVERGENT,
    KIND_EXACT,
    ONSET_TOLERANCE,
    REBOUND_WINDOW,
    RELEASE_DECAY,
    RESTING_FRACTION,
    SHRINK_MARGIN,
    STATICS_RTOL,
    STEP_KEYS,
    LimitRun,
    contact_row,
    finer_scenarios,
    group_rows,
    implied_limit_torque,
    load_run,
    onset_row,
    pairwise_deviation,
    stored_plant,
)
from harness.verdict.contact_engine_forces import environment_force_rows, limit_force_rows
from harness.verdict.contact_env import SphereContact, environment_rows, has_environment, joint_unit, sphere_contact
from harness.verdict.contact_presets import preset_band_rows

if TYPE_CHECKING:
    from plants import Plant

#: The names other modules and tests import from here (several are defined in contact_common and contact_env).
__all__ = [
    "ACTIVE_TORQUE",
    "BAND_SETTING",
    "CONTACT_COLUMNS",
    "ENGINE_PRECISION",
    "GROUP_ENGINE",
    "KIND_BAND",
    "KIND_CONVERGENT",
    "KIND_EXACT",
    "ONSET_TOLERANCE",
    "REBOUND_WINDOW",
    "RELEASE_DECAY",
    "RESTING_FRACTION",
    "SHRINK_MARGIN",
    "STATICS_RTOL",
    "STEP_KEYS",
    "CaseContact",
    "LimitRun",
    "SphereContact",
    "case_contact",
    "case_rows",
    "contact_rows",
    "convergent_rows",
    "finer_scenarios",
    "group_rows",
    "implied_limit_torque",
    "limits_kept",
    "load_run",
    "pairwise_deviation",
    "penetration",
    "sphere_contact",
    "stored_plant",
    "write_contact_table",
]


def penetration(q: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """max(q - upper, lower - q, 0) of each joint, (K, n) rad (m for prismatic): q (K, n), limits (n, 2) as
    (lower, upper), +-inf for a joint without limits."""
    q = np.asarray(q, dtype=float)
    lower, upper = limits[:, 0], limits[:, 1]
    with np.errstate(invalid="ignore"):
        return np.maximum(np.maximum(q - upper, lower - q), 0.0)


@dataclass
class CaseContact:
    """What the limit did in one case, on its struck ``joint`` (the one whose limit acted most).

    Arrays per tick: ``penetration`` (K,) rad, ``limit_torque`` (K - 1,) N m (tau_c of that joint), ``in_contact``
    (K - 1,) (penetrating, or the limit acting on the step). Ticks (None where it did not happen): ``onset`` (the first
    tick penetrating or changed by the limit), ``free_crossing`` (the first tick the free motion would be past the
    limit), ``release`` (the tick after the last contact, if the run ends off the limit). Values: ``peak`` rad,
    ``resting_offset`` rad and ``resting_torque``, ``statics_torque`` N m (runs ending on the limit), ``rebound``
    (speed away from the limit / speed at impact)."""

    engine: str
    joint: int
    penetration: np.ndarray
    limit_torque: np.ndarray
    in_contact: np.ndarray
    onset: int | None
    free_crossing: int | None
    release: int | None
    peak: float
    resting_offset: float | None = None
    resting_torque: float | None = None
    statics_torque: float | None = None
    rebound: float | None = None


def case_contact(run: LimitRun, plant: "Plant", reference=None) -> CaseContact:
    """The limit quantities of one case (see :class:`CaseContact`); ``reference``: ``plant.reference()`` (made if
    None). ValueError if a tick is not one physics step (the implied torque would not be exact)."""
    if not run.one_step_ticks:
        raise ValueError("the contact verdict needs one physics step per logged tick (control_dt == dt, log_every = 1)")
    reference = plant.reference() if reference is None else reference
    limits = np.asarray(plant.position_limits, dtype=float)
    pen_all = penetration(run.q, limits)
    tau_c_all = implied_limit_torque(reference, run.q, run.qd, run.tau, run.dt)
    finite = np.isfinite(limits).any(axis=1)
    activity = np.where(finite, np.nanmax(np.abs(tau_c_all), axis=0, initial=0.0) + pen_all.max(axis=0), -1.0)
    joint = int(np.argmax(activity))
    pen, tau_c = pen_all[:, joint], tau_c_all[:, joint]
    in_contact = (pen[:-1] > 0) | (np.abs(tau_c) > ACTIVE_TORQUE)
    contact_ticks = np.flatnonzero(in_contact)
    found = CaseContact(run.engine, joint, pen, tau_c, in_contact, None, None, None, float(pen.max()))
    if len(contact_ticks) == 0:
        return found
    first_acting = np.flatnonzero(np.abs(tau_c) > ACTIVE_TORQUE)
    penetrating = np.flatnonzero(pen > 0)
    candidates = [int(first_acting[0]) + 1] if len(first_acting) else []
    found.onset = min(candidates + ([int(penetrating[0])] if len(penetrating) else []))
    found.free_crossing = _free_crossing(run, reference, limits[joint], joint, found.onset)
    last = int(contact_ticks[-1])
    found.release = last + 1 if last + 1 < len(tau_c) else None
    side = (
        1.0
        if abs(run.q[found.onset, joint] - limits[joint, 1]) <= abs(run.q[found.onset, joint] - limits[joint, 0])
        else -1.0
    )
    found.rebound = _rebound(run, joint, side, found.onset, found.release)
    if found.release is None:
        _resting(found, run, reference)
    return found


def _free_crossing(run: LimitRun, reference, limit: np.ndarray, joint: int, onset: int) -> int | None:
    """The first tick the free motion passes ``limit`` (lower, upper): the run is free up to the tick before the
    onset; from there on free semi-implicit Euler steps continue it with the logged torques (their change by the
    contact moves the free prediction by about dt^2 of it, far below one step's travel)."""
    last_free = max(onset - 1, 0)
    q, qd = run.q[last_free].copy(), run.qd[last_free].copy()
    for k in range(last_free, len(run.t) - 1):
        if q[joint] > limit[1] or q[joint] < limit[0]:
            return k
        q, qd = reference.step_euler(q, qd, run.tau[k], run.dt)
    return None


def _rebound(run: LimitRun, joint: int, side: float, onset: int, release: int | None) -> float | None:
    """Fastest speed away from the limit within REBOUND_WINDOW of the onset (and before the release), over the
    speed toward it on the last free tick; None without an approach speed."""
    impact = side * run.qd[max(onset - 1, 0), joint]
    if not impact > 0:
        return None
    end = onset + max(1, int(round(REBOUND_WINDOW / run.dt)))
    end = min(end, release if release is not None else len(run.t))
    away = -side * run.qd[onset:end, joint]
    return float(max(away.max(initial=0.0), 0.0) / impact)


def _resting(found: CaseContact, run: LimitRun, reference) -> None:
    """The rest on the limit at the end: the penetration over the final RESTING_FRACTION of the run, and the limit
    torque of the last step against statics g(q) - tau there."""
    ticks = len(run.t)
    start = min(int(ticks * (1 - RESTING_FRACTION)), ticks - 1)
    found.resting_offset = float(found.penetration[start:].max())
    last = ticks - 2
    found.resting_torque = float(found.limit_torque[last])
    found.statics_torque = float(reference.gravity(run.q[last])[found.joint] - run.tau[last, found.joint])


def case_rows(found: CaseContact) -> list[dict[str, Any]]:
    """The exact rows of one case: onset against the free crossing, and the resting limit torque against statics."""
    rows = []
    if found.onset is None:
        return [
            contact_row(
                "onset_tick", KIND_EXACT, found.engine, None, "tick", passed=False, note="never reached the limit"
            )
        ]
    if found.free_crossing is not None:
        rows.append(onset_row(found.engine, found.onset, found.free_crossing, "against the free crossing"))
    if found.resting_torque is not None:
        error = abs(found.resting_torque - found.statics_torque)
        passed = error <= STATICS_RTOL * max(abs(found.statics_torque), ENGINE_PRECISION)
        rows.append(
            contact_row(
                "resting_limit_torque",
                KIND_EXACT,
                found.engine,
                found.resting_torque,
                "N m",
                reference=found.statics_torque,
                tolerance=STATICS_RTOL,
                passed=passed,
                note="relative, against statics g(q) - tau",
            )
        )
    return rows


def convergent_rows(coarse: CaseContact, fine: CaseContact | None, ratio: float) -> list[dict[str, Any]]:
    """The peak penetration and the resting offset of ``coarse`` against ``fine`` (the same case at dt / ``ratio``):
    passed when value / reference >= ratio / SHRINK_MARGIN, or when the value is at engine precision already."""
    rows = []
    for quantity, attribute in (("peak_penetration", "peak"), ("resting_offset", "resting_offset")):
        value = getattr(coarse, attribute)
        if value is None:
            continue
        reference = None if fine is None else getattr(fine, attribute)
        required = ratio / SHRINK_MARGIN
        if value <= ENGINE_PRECISION:
            passed, note = True, f"at engine precision (<= {ENGINE_PRECISION:g} rad)"
        elif reference is None:
            passed, note = None, "no finer-step run to compare with"
        else:
            shrink = value / reference if reference > 0 else math.inf
            passed, note = (
                shrink >= required,
                f"shrinks {shrink:.3g}x from dt to dt/{ratio:g} (at least {required:.3g})",
            )
        rows.append(
            contact_row(
                quantity,
                KIND_CONVERGENT,
                coarse.engine,
                value,
                "rad",
                reference=reference,
                tolerance=required,
                passed=passed,
                note=note,
            )
        )
    return rows


def limits_kept(plant: "Plant") -> bool:
    """Whether a plant keeps its joint position limits for the engines (``Plant.limits == "keep"``)."""
    return plant.limits == "keep"


def _limit_rows(group: "_Group", fine: "_Group | None", ratio: float | None) -> list[dict[str, Any]]:
    """The rows of one group of a limit scenario: each case's exact rows, the convergent ones against the finer-step
    sibling (``ratio`` None without one) and the group's rows."""
    found = []
    for engine, contact in group.found.items():
        found += case_rows(contact)
        if contact.onset is not None and ratio is not None:
            found += convergent_rows(contact, None if fine is None else fine.found.get(engine), ratio)
    return found + limit_force_rows(group.found, group.runs) + group_rows(group.found, group.runs)


def _environment_rows(plant: "Plant") -> Callable[["_Group", "_Group | None", float | None], list[dict[str, Any]]]:
    """The rows of one group of a scenario whose plant touches its environment (harness.verdict.contact_env)."""
    reference = plant.reference()
    unit = joint_unit(reference)

    def rows(group: _Group, fine: _Group | None, ratio: float | None) -> list[dict[str, Any]]:
        fine_found = {} if fine is None else fine.found
        friction = plant.environment.friction
        found = environment_rows(group.found, group.runs, fine_found, ratio, friction, unit)
        force_unit = {"m": "N", "rad": "N m"}.get(unit, "N m or N")
        return found + environment_force_rows(group.found, group.runs, friction, reference, force_unit)

    return rows


@dataclass
class _Group:
    """The judged cases of one group (one case on each engine), keyed by engine."""

    label: dict[str, Any]
    runs: dict[str, LimitRun]
    found: dict[str, Any]


#: The cases.parquet columns that tell the cases of a scenario apart, the engine and dt left out (a group is one key
#: at one dt; a scenario's dt grid gives one group per dt).
_CASE_KEY = ("controller", "grid_point", "torque_limits", "noise_std", "seed")


def _scenario_groups(
    folder: RunFolder, cases, plant: "Plant", judge: Callable[..., Any]
) -> tuple[dict[tuple, _Group], list[dict[str, Any]]]:
    """Each group of a scenario (by _CASE_KEY) with its runs and what ``judge(run, plant, reference)`` found
    (:func:`case_contact` or :func:`sphere_contact`); and the rows of the cases that could not be judged (not ok,
    unreadable, ticks that are not one physics step)."""
    reference = plant.reference()
    groups: dict[tuple, _Group] = {}
    problems = []
    for _, row in cases.iterrows():
        key = (*(row[c] for c in _CASE_KEY), float(row["dt"]))
        group = groups.setdefault(
            key, _Group({"controller": row["controller"], "grid_point": row["grid_point"]}, {}, {})
        )
        why = None if row["status"] == Status.OK else f"status {row['status']}"
        if why is None:
            try:
                run = load_run(folder, row)
                group.found[run.engine] = judge(run, plant, reference)
                group.runs[run.engine] = run
            except (StoreError, ValueError) as exc:
                why = str(exc)
        if why is not None:
            problems.append(
                {
                    **group.label,
                    **contact_row("judged", KIND_EXACT, str(row["engine"]), None, "", passed=False, note=why),
                    "dt": float(row["dt"]),
                }
            )
    return groups, problems


def _verdicts(plant: "Plant") -> list[tuple[str, Callable[..., Any], Callable[..., list[dict[str, Any]]]]]:
    """(kind, judge, rows of a group) of each contact verdict that applies to ``plant``: its joint limits, if kept,
    and its environment, if not empty."""
    found = []
    if limits_kept(plant):
        found.append(("limits", case_contact, _limit_rows))
    if has_environment(plant):
        found.append(("environment", sphere_contact, _environment_rows(plant)))
    return found


def contact_rows(folder: RunFolder) -> list[dict[str, Any]]:
    """The rows of contact.parquet for every scenario of the stored run whose plant keeps its limits or touches its
    environment ([] if none)."""
    cases = folder.read_table(CASES_TABLE)
    info = folder.experiment_info() or {}
    finer = finer_scenarios(info.get("scenarios") or [])
    by_scenario: dict[tuple[str, str], tuple[dict[tuple, _Group], Callable[..., list]]] = {}
    rows: list[dict[str, Any]] = []
    for name, scenario_cases in cases.groupby("scenario", sort=False):
        plant = stored_plant(folder, scenario_cases)
        for kind, judge, group_rows_of in [] if plant is None else _verdicts(plant):
            groups, problems = _scenario_groups(folder, scenario_cases, plant, judge)
            by_scenario[(str(name), kind)] = (groups, group_rows_of)
            rows += [{**row, "scenario": str(name)} for row in problems]
    for (name, kind), (groups, group_rows_of) in by_scenario.items():
        fine_name, sibling_ratio = finer.get(name, (None, None))
        sibling_groups = by_scenario.get((fine_name, kind), ({}, None))[0] if fine_name else {}
        for key, group in groups.items():
            fine, ratio = _finer_group(key, groups, sibling_groups, sibling_ratio)
            found = group_rows_of(group, fine, ratio)
            rows += [{**row, **group.label, "scenario": name, "dt": key[-1]} for row in found]
    return rows + preset_band_rows(rows, info.get("scenarios") or [])


def _finer_group(
    key: tuple, groups: dict[tuple, _Group], sibling_groups: dict[tuple, _Group], sibling_ratio: float | None
) -> tuple[_Group | None, float | None]:
    """The group to judge the convergent quantities of ``groups[key]`` against, and the dt ratio (> 1): the same
    case at the next finer step of the scenario's own dt grid (the largest dt below), else at the finer-step
    sibling scenario's (:func:`finer_scenarios`); (None, None) without either."""
    *case, dt = key
    finer = [k for k in groups if list(k[:-1]) == case and k[-1] < dt * (1 - 1e-9)]
    if finer:
        best = max(finer, key=lambda k: k[-1])
        return groups[best], dt / best[-1]
    if sibling_ratio is None:
        return None, None
    sibling = next((g for k, g in sibling_groups.items() if list(k[:-1]) == case), None)
    return sibling, sibling_ratio


def write_contact_table(out: str | Path) -> list[dict[str, Any]]:
    """Write contact.parquet (:data:`CONTACT_COLUMNS`, one row per scenario, engine and quantity) for the contact
    scenarios of a stored run, and return its rows; writes nothing for a run without one."""
    import pandas as pd

    folder = RunFolder(out)
    rows = contact_rows(folder)
    if not rows:
        return rows
    frame = pd.DataFrame(rows, columns=list(CONTACT_COLUMNS))
    frame["passed"] = frame["passed"].astype("boolean")
    folder.write_table(CONTACT_TABLE, frame)
    return rows
