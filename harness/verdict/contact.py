"""The joint-limit verdict of a stored run: per case, what the limit did (penetration, onset, the implied limit
torque, the rest on the limit, the rebound); per group of engines, how far apart they were before, during and after
contact; each quantity judged by its kind into ``contact.parquet``.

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
  (a sibling scenario declared alike but for ``dt``, see :func:`finer_scenarios`) must shrink at least linearly:
  value(dt) / value(dt / r) >= r / :data:`SHRINK_MARGIN` (measured: proportional to dt on MuJoCo and PyBullet,
  dt^2 on Drake SAP); a value already at engine precision at dt passes. The cross-engine deviation after the limit
  releases must decay: at the end <= :data:`RELEASE_DECAY` of the largest it reached after the release.
- ``band``: no equality test, the range across engines: the rebound (MuJoCo 0.13, PyBullet 0.10 and 0.41 at ERP
  0.8, DART and Drake SAP 0: it does not shrink with dt or stiffness; the engine setting that moves it is
  ``contact_preset``), the onset spread and the deviation during contact.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping

import numpy as np

from harness.results.layout import CASES_TABLE, CONTACT_TABLE
from harness.results.status import Status
from harness.results.store import RunFolder, StoreError

if TYPE_CHECKING:
    from plants import Plant

KIND_EXACT, KIND_CONVERGENT, KIND_BAND = "exact", "convergent", "band"
#: The engine column of a row about the whole group (the onset spread).
GROUP_ENGINE = "all"
#: rad: what the engines resolve alike; the pre-contact deviation tolerance, and the floor under which a convergent
#: value counts as converged already (DART's limit is rigid to 1.7e-12 rad, PyBullet rests at 2e-16 rad).
ENGINE_PRECISION = 1e-12
#: N m: an implied torque above this is the limit acting (a free step's is rounding, about 1e-11 N m).
ACTIVE_TORQUE = 1e-6
#: ticks: how far the contact onset may be from the free crossing.
ONSET_TOLERANCE = 1
#: relative: the resting limit torque against statics g(q) - tau.
STATICS_RTOL = 1e-4
#: A convergent value must shrink by at least (dt ratio) / SHRINK_MARGIN from dt to the finer step (at least linear).
SHRINK_MARGIN = 1.1
#: The final fraction of a run whose penetration is the resting offset.
RESTING_FRACTION = 0.1
#: s: the rebound is the fastest motion away from the limit within this time of the onset (before any release).
REBOUND_WINDOW = 0.2
#: The cross-engine deviation at the end of a run must be at most this fraction of the largest after the release.
RELEASE_DECAY = 1e-2
#: The setting that moves a band quantity (``EngineSettings.contact_preset``: "rigid" or "default").
BAND_SETTING = "contact_preset"
#: Scenario keys that may differ between a scenario and its finer-step sibling (:func:`finer_scenarios`).
STEP_KEYS = ("name", "description", "dt", "control_dt", "log_every")
#: The columns of contact.parquet, in order.
CONTACT_COLUMNS = (
    "scenario",
    "controller",
    "grid_point",
    "engine",
    "quantity",
    "kind",
    "value",
    "reference",
    "band_low",
    "band_high",
    "tolerance",
    "passed",
    "dt",
    "unit",
    "moved_by",
    "note",
)


def penetration(q: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """max(q - upper, lower - q, 0) of each joint, (K, n) rad (m for prismatic): q (K, n), limits (n, 2) as
    (lower, upper), +-inf for a joint without limits."""
    q = np.asarray(q, dtype=float)
    lower, upper = limits[:, 0], limits[:, 1]
    with np.errstate(invalid="ignore"):
        return np.maximum(np.maximum(q - upper, lower - q), 0.0)


def implied_limit_torque(reference, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """tau_c (K - 1, n) N m: the torque besides ``tau`` that made each step from tick k to k + 1 (q, qd, tau
    (K, n) per tick, ``dt`` the step in s); see the module's docstring. ``reference``: ``plant.reference()``."""
    q, qd, tau = (np.asarray(x, dtype=float) for x in (q, qd, tau))
    qdd = (qd[1:] - qd[:-1]) / dt
    return reference.inverse_dynamics_batch(q[:-1], qd[:-1], qdd) - tau[:-1]


@dataclass
class LimitRun:
    """One case's stored trajectory: t (K,) s, q, qd (K, n) rad and rad/s, tau (K, n) N m applied at each tick
    (NaN on the last), ``dt`` the physics step in s."""

    engine: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    dt: float

    @property
    def one_step_ticks(self) -> bool:
        """Whether each logged tick is one physics step (what the implied torque needs)."""
        spacing = np.diff(self.t)
        return len(spacing) > 0 and bool(np.allclose(spacing, self.dt, rtol=1e-9, atol=0.0))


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


def pairwise_deviation(runs: Mapping[str, LimitRun], start: int, stop: int | None) -> dict[tuple[str, str], float]:
    """max over ticks [start, stop) and joints of |q_a - q_b| (rad) of each engine pair; NaN for an empty window."""
    found = {}
    for a, b in itertools.combinations(sorted(runs), 2):
        ticks = min(len(runs[a].t), len(runs[b].t))
        end = ticks if stop is None else min(stop, ticks)
        window = np.abs(runs[a].q[start:end] - runs[b].q[start:end])
        found[(a, b)] = float(window.max()) if window.size else math.nan
    return found


def _worst_per_engine(pairs: Mapping[tuple[str, str], float], engines: Iterable[str]) -> dict[str, float]:
    """Each engine's largest value over the pairs it is in (NaN-free; NaN if none)."""
    return {e: max((v for p, v in pairs.items() if e in p and math.isfinite(v)), default=math.nan) for e in engines}


def _row(quantity: str, kind: str, engine: str, value: float | None, unit: str, **fields: Any) -> dict[str, Any]:
    """One contact.parquet row (the scenario's columns are added by the caller)."""
    row = {c: None for c in CONTACT_COLUMNS}
    row.update(engine=engine, quantity=quantity, kind=kind, value=_number(value), unit=unit, note="")
    row.update(
        {k: (_number(v) if k in ("reference", "band_low", "band_high", "tolerance") else v) for k, v in fields.items()}
    )
    return row


def _number(value: Any) -> float:
    return math.nan if value is None else float(value)


def case_rows(found: CaseContact) -> list[dict[str, Any]]:
    """The exact rows of one case: onset against the free crossing, and the resting limit torque against statics."""
    rows = []
    if found.onset is None:
        return [
            _row("onset_tick", KIND_EXACT, found.engine, None, "tick", passed=False, note="never reached the limit")
        ]
    if found.free_crossing is not None:
        passed = abs(found.onset - found.free_crossing) <= ONSET_TOLERANCE
        rows.append(
            _row(
                "onset_tick",
                KIND_EXACT,
                found.engine,
                found.onset,
                "tick",
                reference=found.free_crossing,
                tolerance=ONSET_TOLERANCE,
                passed=passed,
                note="against the free crossing",
            )
        )
    if found.resting_torque is not None:
        error = abs(found.resting_torque - found.statics_torque)
        passed = error <= STATICS_RTOL * max(abs(found.statics_torque), ENGINE_PRECISION)
        rows.append(
            _row(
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
            _row(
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


def group_rows(found: Mapping[str, CaseContact], runs: Mapping[str, LimitRun]) -> list[dict[str, Any]]:
    """The rows of one group (the engines of one case): rebound band, onset spread, and the cross-engine deviation
    before contact (exact), during contact (band) and after the last release (decay)."""
    struck = {e: c for e, c in found.items() if c.onset is not None}
    rows = _rebound_rows(struck)
    if len(struck) < 2:
        return rows
    onsets = [c.onset for c in struck.values()]
    rows.append(
        _row(
            "onset_spread",
            KIND_BAND,
            GROUP_ENGINE,
            max(onsets) - min(onsets),
            "tick",
            band_low=min(onsets),
            band_high=max(onsets),
            note="onset ticks across engines",
        )
    )
    first = min(onsets)
    pre = _worst_per_engine(pairwise_deviation(runs, 0, first), runs)
    for engine, value in pre.items():
        rows.append(
            _row(
                "pre_contact_deviation",
                KIND_EXACT,
                engine,
                value,
                "rad",
                tolerance=ENGINE_PRECISION,
                passed=bool(value <= ENGINE_PRECISION) if math.isfinite(value) else None,
                note=f"max |q_a - q_b| over ticks before {first}",
            )
        )
    releases = [c.release for c in struck.values()]
    last = None if any(r is None for r in releases) else max(releases)
    during = pairwise_deviation(runs, first, last)
    worst = _worst_per_engine(during, runs)
    finite = [v for v in during.values() if math.isfinite(v)]
    for engine, value in worst.items():
        rows.append(
            _row(
                "contact_deviation",
                KIND_BAND,
                engine,
                value,
                "rad",
                band_low=min(finite, default=None),
                band_high=max(finite, default=None),
                note="max |q_a - q_b| from the first onset to the last release",
            )
        )
    if last is not None:
        rows += _release_rows(runs, last)
    return rows


def _rebound_rows(struck: Mapping[str, CaseContact]) -> list[dict[str, Any]]:
    values = [c.rebound for c in struck.values() if c.rebound is not None]
    low, high = (min(values), max(values)) if values else (None, None)
    return [
        _row(
            "rebound",
            KIND_BAND,
            e,
            c.rebound,
            "1",
            band_low=low,
            band_high=high,
            moved_by=BAND_SETTING,
            note=f"speed away from the limit / speed at impact; moved by {BAND_SETTING}",
        )
        for e, c in struck.items()
        if c.rebound is not None
    ]


def _release_rows(runs: Mapping[str, LimitRun], release: int) -> list[dict[str, Any]]:
    """Per engine, its worst pair's deviation at the end against the largest the pair reached from ``release`` on
    (pinned on the limit the engines are close; the release times, a tick apart, set the deviation that must
    decay: measured 2e-5 rad at 1 ms, 7.5e-8 two seconds later)."""
    at_release = pairwise_deviation(runs, release, None)
    at_end = {pair: _last_deviation(runs, *pair) for pair in at_release}
    rows = []
    for engine in runs:
        pairs = [p for p in at_release if engine in p]
        if not pairs:
            continue
        pair = max(pairs, key=lambda p: at_end[p] / at_release[p] if at_release[p] > 0 else math.inf)
        value, reference = at_end[pair], at_release[pair]
        passed = value <= RELEASE_DECAY * reference or value <= ENGINE_PRECISION
        rows.append(
            _row(
                "deviation_after_release",
                KIND_CONVERGENT,
                engine,
                value,
                "rad",
                reference=reference,
                tolerance=RELEASE_DECAY,
                passed=passed,
                note=f"at the end against the largest after the release (tick {release}); worst pair {'-'.join(pair)}",
            )
        )
    return rows


def _last_deviation(runs: Mapping[str, LimitRun], a: str, b: str) -> float:
    ticks = min(len(runs[a].t), len(runs[b].t))
    return float(np.abs(runs[a].q[ticks - 1] - runs[b].q[ticks - 1]).max())


def finer_scenarios(scenarios: Iterable[Mapping[str, Any]]) -> dict[str, tuple[str, float]]:
    """scenario name -> (the name of its finer-step sibling, dt ratio > 1): the scenario declared alike but for
    STEP_KEYS with the largest dt below this one's. The contact experiment declares the fine step as a sibling
    because dt is not a grid key of a scenario."""
    declared = [dict(s) for s in scenarios]

    def rest(s: Mapping[str, Any]) -> str:
        return json.dumps({k: v for k, v in s.items() if k not in STEP_KEYS}, sort_keys=True, default=str)

    found = {}
    for s in declared:
        dt = float(s.get("dt", 1e-3))
        finer = [(float(o.get("dt", 1e-3)), o["name"]) for o in declared if rest(o) == rest(s)]
        finer = [(o_dt, name) for o_dt, name in finer if o_dt < dt * (1 - 1e-9)]
        if finer:
            o_dt, name = max(finer)
            found[s["name"]] = (name, dt / o_dt)
    return found


def limits_kept(plant: "Plant") -> bool:
    """Whether a plant keeps its joint position limits for the engines (``Plant.limits == "keep"``)."""
    return plant.limits == "keep"


def load_run(folder: RunFolder, row: Mapping[str, Any]) -> LimitRun:
    """The stored trajectory of the cases.parquet ``row`` as a :class:`LimitRun`; StoreError if unavailable."""
    frame = folder.load_trajectory(row["case_id"], columns=("t", "joint", "q", "qd", "tau"))
    t = frame["t"].to_numpy()
    n = int(np.count_nonzero(t == t[0])) if len(t) else 1
    shape = (-1, max(n, 1))
    return LimitRun(
        str(row["engine"]),
        t[::n],
        frame["q"].to_numpy().reshape(shape),
        frame["qd"].to_numpy().reshape(shape),
        frame["tau"].to_numpy().reshape(shape),
        float(row["dt"]),
    )


def stored_plant(folder: RunFolder, cases) -> "Plant | None":
    """The plant of a scenario's cases, rebuilt from its first stored record; None if it cannot be."""
    from harness.spec.cases import CaseSpec

    for case_id in cases["case_id"]:
        record = folder.load_record(case_id)
        if record is not None:
            try:
                return CaseSpec.from_dict(record["spec"]).scenario.build_plant()
            except ValueError:
                return None
    return None


@dataclass
class _Group:
    """The struck cases of one group (one case on each engine), keyed by engine."""

    label: dict[str, Any]
    runs: dict[str, LimitRun]
    found: dict[str, CaseContact]


#: The cases.parquet columns that tell the cases of a scenario apart, the engine left out (a group, across dt).
_CASE_KEY = ("controller", "grid_point", "torque_limits", "noise_std", "seed")


def _scenario_groups(folder: RunFolder, cases, plant: "Plant") -> tuple[dict[tuple, _Group], list[dict[str, Any]]]:
    """Each group of a limit scenario (by _CASE_KEY) with its runs and limit quantities; and the rows of the cases
    that could not be judged (not ok, unreadable, ticks that are not one physics step)."""
    reference = plant.reference()
    groups: dict[tuple, _Group] = {}
    problems = []
    for _, row in cases.iterrows():
        key = tuple(row[c] for c in _CASE_KEY)
        group = groups.setdefault(
            key, _Group({"controller": row["controller"], "grid_point": row["grid_point"]}, {}, {})
        )
        why = None if row["status"] == Status.OK else f"status {row['status']}"
        if why is None:
            try:
                run = load_run(folder, row)
                group.found[run.engine] = case_contact(run, plant, reference)
                group.runs[run.engine] = run
            except (StoreError, ValueError) as exc:
                why = str(exc)
        if why is not None:
            problems.append(
                {
                    **group.label,
                    **_row("judged", KIND_EXACT, str(row["engine"]), None, "", passed=False, note=why),
                    "dt": float(row["dt"]),
                }
            )
    return groups, problems


def contact_rows(folder: RunFolder) -> list[dict[str, Any]]:
    """The rows of contact.parquet for every scenario of the stored run whose plant keeps its limits ([] if none)."""
    cases = folder.read_table(CASES_TABLE)
    info = folder.experiment_info() or {}
    finer = finer_scenarios(info.get("scenarios") or [])
    by_scenario: dict[str, dict[tuple, _Group]] = {}
    rows: list[dict[str, Any]] = []
    for name, scenario_cases in cases.groupby("scenario", sort=False):
        plant = stored_plant(folder, scenario_cases)
        if plant is None or not limits_kept(plant):
            continue
        groups, problems = _scenario_groups(folder, scenario_cases, plant)
        by_scenario[str(name)] = groups
        rows += [{**row, "scenario": str(name)} for row in problems]
    for name, groups in by_scenario.items():
        dt = float(cases.loc[cases["scenario"] == name, "dt"].iloc[0])
        fine_name, ratio = finer.get(name, (None, 4.0))
        fine_groups = by_scenario.get(fine_name, {}) if fine_name else {}
        for key, group in groups.items():
            fine = fine_groups.get(key)
            found = []
            for engine, contact in group.found.items():
                found += case_rows(contact)
                if contact.onset is not None and fine_name is not None:
                    found += convergent_rows(contact, None if fine is None else fine.found.get(engine), ratio)
            found += group_rows(group.found, group.runs)
            rows += [{**row, **group.label, "scenario": name, "dt": dt} for row in found]
    return rows


def write_contact_table(out: str | Path) -> list[dict[str, Any]]:
    """Write contact.parquet (:data:`CONTACT_COLUMNS`, one row per scenario, engine and quantity) for the limit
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
