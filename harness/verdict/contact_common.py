"""What the contact verdicts of joint limits (:mod:`harness.verdict.contact`) and of contact with the environment
(:mod:`harness.verdict.contact_env`) share: the three kinds and their tolerances, the columns and rows of
``contact.parquet``, a stored trajectory (:class:`LimitRun`), the engine-free implied constraint torque, the
cross-engine deviation rows of a group, and the pairing of a scenario with its finer-step sibling.

The implied constraint torque

    tau_c[k] = M(q_k) (q'_{k+1} - q'_k) / dt + b(q_k, q'_k) + damping q'_k - tau_k        (N m or N, per joint)

from Pinocchio (``plant.reference().inverse_dynamics_batch``) is exact for the semi-implicit Euler step every engine
takes when a tick is one physics step (control_dt == dt, log_every == 1): away from any contact it is zero to
rounding (about 1e-11 N m), in contact it is the generalized force the limit or the environment applied during the
step from tick k to k + 1.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Protocol

import numpy as np

from harness.engines.contact_log import CONTACT_FIELDS, LIMIT_FIELD
from harness.results.layout import TRAJECTORY
from harness.results.store import RunFolder, is_regular_file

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


def implied_limit_torque(reference, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """tau_c (K - 1, n) N m: the torque besides ``tau`` that made each step from tick k to k + 1 (q, qd, tau
    (K, n) per tick, ``dt`` the step in s); see the module's docstring. ``reference``: ``plant.reference()``."""
    q, qd, tau = (np.asarray(x, dtype=float) for x in (q, qd, tau))
    qdd = (qd[1:] - qd[:-1]) / dt
    return reference.inverse_dynamics_batch(q[:-1], qd[:-1], qdd) - tau[:-1]


@dataclass
class LimitRun:
    """One case's stored trajectory: t (K,) s, q, qd (K, n) rad and rad/s, tau (K, n) N m applied at each tick
    (NaN on the last), ``dt`` the physics step in s; ``reported``: the engine's own contact and limit forces logged
    per tick (``harness.engines.contact_log``: (K,) per contact field, (K, n) ``limit_torque``; NaN on the last
    tick), {} where the engine reported none; ``contact_model``: the engine's recorded contact model (its
    settings record's ``contact.contact_model``, e.g. Drake's "kPoint" or "kHydroelasticWithFallback"), "" if none
    is recorded."""

    engine: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    dt: float
    reported: dict[str, np.ndarray] = field(default_factory=dict)
    contact_model: str = ""

    @property
    def hydroelastic(self) -> bool:
        """Whether the engine's contact was hydroelastic (Drake's option ``drake_contact_model``)."""
        return self.contact_model.startswith("kHydroelastic")

    @property
    def one_step_ticks(self) -> bool:
        """Whether each logged tick is one physics step (what the implied torque needs)."""
        spacing = np.diff(self.t)
        return len(spacing) > 0 and bool(np.allclose(spacing, self.dt, rtol=1e-9, atol=0.0))


def pairwise_deviation(runs: Mapping[str, LimitRun], start: int, stop: int | None) -> dict[tuple[str, str], float]:
    """max over ticks [start, stop) and joints of |q_a - q_b| (rad) of each engine pair; NaN for an empty window."""
    found = {}
    for a, b in itertools.combinations(sorted(runs), 2):
        ticks = min(len(runs[a].t), len(runs[b].t))
        end = ticks if stop is None else min(stop, ticks)
        window = np.abs(runs[a].q[start:end] - runs[b].q[start:end])
        found[(a, b)] = float(window.max()) if window.size else math.nan
    return found


def worst_per_engine(pairs: Mapping[tuple[str, str], float], engines: Iterable[str]) -> dict[str, float]:
    """Each engine's largest value over the pairs it is in (NaN-free; NaN if none)."""
    return {e: max((v for p, v in pairs.items() if e in p and math.isfinite(v)), default=math.nan) for e in engines}


def contact_row(quantity: str, kind: str, engine: str, value: float | None, unit: str, **fields: Any) -> dict[str, Any]:
    """One contact.parquet row (the scenario's columns are added by the caller)."""
    row = {c: None for c in CONTACT_COLUMNS}
    row.update(engine=engine, quantity=quantity, kind=kind, value=_number(value), unit=unit, note="")
    row.update(
        {k: (_number(v) if k in ("reference", "band_low", "band_high", "tolerance") else v) for k, v in fields.items()}
    )
    return row


def onset_row(engine: str, onset: int, free_crossing: int, note: str) -> dict[str, Any]:
    """The exact ``onset_tick`` row: the tick contact starts against the free crossing, within ONSET_TOLERANCE."""
    return contact_row(
        "onset_tick",
        KIND_EXACT,
        engine,
        onset,
        "tick",
        reference=free_crossing,
        tolerance=ONSET_TOLERANCE,
        passed=abs(onset - free_crossing) <= ONSET_TOLERANCE,
        note=note,
    )


def _number(value: Any) -> float:
    return math.nan if value is None else float(value)


class Struck(Protocol):
    """What :func:`group_rows` reads of one case's contact (``harness.verdict.contact.CaseContact`` and
    ``harness.verdict.contact_env.SphereContact``): the first and the release tick (None: never, or not before the
    end) and the rebound (None: no impact)."""

    engine: str
    onset: int | None
    release: int | None
    rebound: float | None


def group_rows(found: Mapping[str, Struck], runs: Mapping[str, LimitRun], unit: str = "rad") -> list[dict[str, Any]]:
    """The rows of one group (the engines of one case): rebound band, onset spread, and the cross-engine deviation
    (in ``unit``: the plant's joint unit) before contact (exact), during contact (band) and after the last release
    (decay)."""
    struck = {e: c for e, c in found.items() if c.onset is not None}
    rows = _rebound_rows(struck)
    if len(struck) < 2:
        return rows
    onsets = [c.onset for c in struck.values()]
    rows.append(
        contact_row(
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
    pre = worst_per_engine(pairwise_deviation(runs, 0, first), runs)
    for engine, value in pre.items():
        rows.append(
            contact_row(
                "pre_contact_deviation",
                KIND_EXACT,
                engine,
                value,
                unit,
                tolerance=ENGINE_PRECISION,
                passed=bool(value <= ENGINE_PRECISION) if math.isfinite(value) else None,
                note=f"max |q_a - q_b| over ticks before {first}",
            )
        )
    releases = [c.release for c in struck.values()]
    last = None if any(r is None for r in releases) else max(releases)
    during = pairwise_deviation(runs, first, last)
    worst = worst_per_engine(during, runs)
    finite = [v for v in during.values() if math.isfinite(v)]
    for engine, value in worst.items():
        rows.append(
            contact_row(
                "contact_deviation",
                KIND_BAND,
                engine,
                value,
                unit,
                band_low=min(finite, default=None),
                band_high=max(finite, default=None),
                note="max |q_a - q_b| from the first onset to the last release",
            )
        )
    if last is not None:
        rows += _release_rows(runs, last, unit)
    return rows


def _rebound_rows(struck: Mapping[str, Struck]) -> list[dict[str, Any]]:
    values = [c.rebound for c in struck.values() if c.rebound is not None]
    low, high = (min(values), max(values)) if values else (None, None)
    return [
        contact_row(
            "rebound",
            KIND_BAND,
            e,
            c.rebound,
            "1",
            band_low=low,
            band_high=high,
            moved_by=BAND_SETTING,
            note=f"speed away from the limit or surface / speed at impact; moved by {BAND_SETTING}",
        )
        for e, c in struck.items()
        if c.rebound is not None
    ]


def _release_rows(runs: Mapping[str, LimitRun], release: int, unit: str) -> list[dict[str, Any]]:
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
            contact_row(
                "deviation_after_release",
                KIND_CONVERGENT,
                engine,
                value,
                unit,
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
    STEP_KEYS with the largest dt below this one's. A scenario whose dt is a grid (a list) pairs its cases within
    itself (``harness.verdict.contact``) and takes no part here."""
    declared = [dict(s) for s in scenarios if not isinstance(s.get("dt"), list)]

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


def load_run(folder: RunFolder, row: Mapping[str, Any]) -> LimitRun:
    """The stored trajectory of the cases.parquet ``row`` as a :class:`LimitRun`; StoreError if unavailable."""
    logged = _reported_columns(folder, str(row["case_id"]))
    frame = folder.load_trajectory(row["case_id"], columns=("t", "joint", "q", "qd", "tau", *logged))
    t = frame["t"].to_numpy()
    n = max(int(np.count_nonzero(t == t[0])) if len(t) else 1, 1)
    shape = (-1, n)
    return LimitRun(
        str(row["engine"]),
        t[::n],
        frame["q"].to_numpy().reshape(shape),
        frame["qd"].to_numpy().reshape(shape),
        frame["tau"].to_numpy().reshape(shape),
        float(row["dt"]),
        {c: frame[c].to_numpy().reshape(shape) if c == LIMIT_FIELD else frame[c].to_numpy()[::n] for c in logged},
        _recorded_contact_model(folder.load_record(str(row["case_id"]))),
    )


def _recorded_contact_model(record: Mapping[str, Any] | None) -> str:
    """The contact model a case's engine recorded (``settings.engine.contact.contact_model``), "" if none."""
    engine = ((record or {}).get("settings") or {}).get("engine") or {}
    model = (engine.get("contact") or {}).get("contact_model") if isinstance(engine, Mapping) else None
    return model if isinstance(model, str) else ""


def _reported_columns(folder: RunFolder, case_id: str) -> tuple[str, ...]:
    """The engine-reported columns (:data:`CONTACT_FIELDS`, :data:`LIMIT_FIELD`) stored in a case's trajectory."""
    import pyarrow.parquet

    path = folder.case_dir(case_id) / TRAJECTORY
    if not is_regular_file(path):  # missing or a link: load_trajectory says why
        return ()
    try:
        names = set(pyarrow.parquet.read_schema(path).names)
    except (OSError, ValueError):  # unreadable: load_trajectory says why
        return ()
    return tuple(c for c in (*CONTACT_FIELDS, LIMIT_FIELD) if c in names)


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
