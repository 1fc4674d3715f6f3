"""Per-case metrics of a closed-loop run and cross-engine comparisons of runs that differ only in the engine."""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from harness.results.status import WITH_TRAJECTORY, Status

if TYPE_CHECKING:
    from harness.sim.loop import Trajectory

#: Settling band (fraction of the step) and rise-time limits of the step metrics (python-control's step_info defaults).
SETTLING_THRESHOLD = 0.02
RISE_LIMITS = (0.1, 0.9)

_NO_STEP = {"overshoot_pct": math.nan, "rise_time": math.nan, "settling_time": math.nan}


def step_metrics(t: np.ndarray, y: np.ndarray, y0: float, target: float) -> dict[str, float]:
    """Overshoot (%), rise and settling time (s) of one joint's response from y0 to target (rad): t (K,) s, y (K,)
    rad. NaN where the step is zero or the response never settles/rises."""
    step = target - y0
    if abs(step) < 1e-12 or len(t) < 3 or not np.all(np.isfinite(y)):
        return dict(_NO_STEP)
    normalised = (np.asarray(y) - y0) / step  # the response of a unit step
    if normalised.max() < RISE_LIMITS[0] or len(normalised) != len(t):  # never left the start: no rise, no settling
        return dict(_NO_STEP)
    return unit_step_info(normalised, np.asarray(t) - t[0])


def unit_step_info(y: np.ndarray, t: np.ndarray) -> dict[str, float]:
    """Overshoot (%), rise time (first sample at ``RISE_LIMITS[1]`` less first at ``RISE_LIMITS[0]``, s) and
    settling time (the sample after the last one outside ``SETTLING_THRESHOLD``, s) of a unit-step response y (K,)
    sampled at t (K,) s: python-control 0.10's ``step_info(y, T=t, yfinal=1.0)`` to the bit (its operations, less
    its multiplications and divisions by the final value 1.0, which are exact), without importing python-control
    (about 1.6 s). NaN rise and settling time for a response that never reaches the upper rise limit (where
    step_info raises)."""
    low, high = RISE_LIMITS
    lower = np.nonzero(y - low >= 0)[0]
    upper = np.nonzero(y - high >= 0)[0]
    if lower.size == 0 or upper.size == 0:
        return dict(_NO_STEP)
    outside = np.nonzero(np.abs(y - 1) >= SETTLING_THRESHOLD)[0]
    settled = 0 if outside.size == 0 else outside[-1] + 1
    overshoot = abs(y.max()) - 1.0
    return {
        "overshoot_pct": float(100.0 * overshoot if overshoot > 0 else 0.0),
        "rise_time": float(t[upper[0]] - t[lower[0]]),
        "settling_time": float(t[settled]) if settled < len(t) else math.nan,
    }


def integrated_absolute_error(t: np.ndarray, error: np.ndarray) -> np.ndarray:
    """IAE per joint, (n,) in rad s: the integral of |error| over the run by the rectangle rule on the uniform
    sample grid t, each sample standing for the interval that follows it (so the last sample, which starts no
    interval, does not count). t (K,) s, error (K, n) rad; zeros for fewer than two samples. The one definition
    in simxval."""
    error = np.abs(np.asarray(error, dtype=float))
    if len(t) < 2:
        return np.zeros(error.shape[1] if error.ndim == 2 else 1)
    return error[:-1].sum(axis=0) * float(t[1] - t[0])


#: Defaults of the tracking verdict (experiment keys ``tracking_error`` and ``tracking_time`` of a scenario).
TRACKING_ERROR = 1e-3  # rad
TRACKING_TIME_FRACTION = 0.8  # of the planned duration
TRACKED, NOT_TRACKING = "tracked", "not tracking"


@dataclass(frozen=True)
class Tracking:
    """What counts as tracking: max over joints of |q - q_ref| within ``error`` (rad) from ``time`` (s) to the end.

    ``time`` None means 80 % of the run's planned duration (so the last fifth of a run must stay in the band).
    """

    error: float = TRACKING_ERROR
    time: float | None = None

    def __post_init__(self) -> None:
        if not (
            isinstance(self.error, (int, float))
            and not isinstance(self.error, bool)
            and self.error > 0
            and math.isfinite(self.error)
        ):
            raise ValueError(f"tracking error = {self.error!r} rad must be a finite number > 0")
        if self.time is not None and not (
            isinstance(self.time, (int, float))
            and not isinstance(self.time, bool)
            and self.time >= 0
            and math.isfinite(self.time)
        ):
            raise ValueError(f"tracking time = {self.time!r} s must be a finite number >= 0")

    def deadline(self, planned_duration: float) -> float:
        """The time (s) from which the error must stay in the band, for a run planned to last ``planned_duration``."""
        return TRACKING_TIME_FRACTION * planned_duration if self.time is None else float(self.time)


def tracking_settling_time(t: np.ndarray, error: np.ndarray, band: float) -> float:
    """The time (s, from t[0]) after which max over joints of |error| stays <= ``band`` (rad) to the end of the
    record: 0 if it never leaves the band, NaN if the last sample is outside it (it has not settled). t (K,) s,
    error (K, n) rad; a row with NaN counts as outside."""
    worst = np.max(np.abs(np.asarray(error, dtype=float).reshape(len(t), -1)), axis=1)
    outside = np.flatnonzero(~(worst <= band))
    if not len(outside):
        return 0.0
    if outside[-1] == len(t) - 1:
        return math.nan
    return float(t[outside[-1] + 1] - t[0])


def tracking_metrics(trajectory: "Trajectory", tracking: Tracking | None = None) -> dict[str, float]:
    """The tracking verdict of one run, as numbers: ``tracking_settling_time`` (s, :func:`tracking_settling_time`
    with the band ``tracking.error``) and ``tracked`` (1.0 when the run is ok and settled by the deadline
    ``tracking.deadline(planned duration)``, else 0.0: a stable run that never got there is "not tracking"); also
    the band and deadline used, ``tracking_band`` (rad) and ``tracking_deadline`` (s)."""
    tracking = tracking or Tracking()
    t = np.asarray(trajectory.t, dtype=float)
    planned = (trajectory.settings or {}).get("loop", {}).get("duration")
    planned = float(planned) if planned is not None else (float(t[-1] - t[0]) if len(t) else 0.0)
    deadline = tracking.deadline(planned)
    settled = tracking_settling_time(t, trajectory.q - trajectory.q_ref, tracking.error) if len(t) else math.nan
    ran_to_the_end = len(t) > 0 and t[-1] - t[0] >= planned * (1 - 1e-9)
    tracked = trajectory.status == Status.OK and ran_to_the_end and settled <= deadline + 1e-12
    return {
        "tracking_settling_time": settled,
        "tracked": 1.0 if tracked else 0.0,
        "tracking_band": tracking.error,
        "tracking_deadline": deadline,
    }


def tracking_label(tracked: Any) -> str:
    """``"tracked"``, ``"not tracking"``, or ``""`` when there is no verdict (a case that did not run)."""
    if tracked is None or (isinstance(tracked, float) and math.isnan(tracked)):
        return ""
    return TRACKED if float(tracked) == 1.0 else NOT_TRACKING


def case_metrics(
    trajectory: "Trajectory", torque_limits: Sequence[float] | None = None, tracking: Tracking | None = None
) -> dict[str, float]:
    """The metrics of one run.

    - ``iae``: integrated absolute error, sum over joints of :func:`integrated_absolute_error` (rad s);
      ``iae_joint<i>`` per joint.
    - ``final_error``: max over joints of |q - q_ref| at the last tick (rad).
    - ``overshoot_pct``, ``rise_time``, ``settling_time``: of the joint with the largest step.
    - ``peak_torque`` (max |tau| over joints and time, N m) and ``rms_torque`` (RMS over time of ||tau||_2).
    - ``time_saturated``: time (s) during which any joint's command exceeded its limit.
    - ``max_constraint_violation`` (m or rad) and ``max_constraint_velocity`` for constrained plants.
    - ``duration_run``: simulated time actually run (s), shorter than planned if the run diverged.
    - ``tracking_settling_time``, ``tracked`` (1.0 / 0.0), ``tracking_band``, ``tracking_deadline``: the tracking
      verdict against ``tracking`` (default :class:`Tracking`: 1e-3 rad from 80 % of the run on), see
      :func:`tracking_metrics`. Every value is a float.
    """
    t, q, ref = trajectory.t, trajectory.q, trajectory.q_ref
    out: dict[str, float] = {}
    if len(t) < 2:
        return {"iae": math.nan, "final_error": math.nan, "duration_run": 0.0, **tracking_metrics(trajectory, tracking)}
    dt = float(t[1] - t[0])
    err = np.abs(q - ref)
    per_joint = integrated_absolute_error(t, err)
    out["iae"] = float(per_joint.sum())
    for i, value in enumerate(per_joint):
        out[f"iae_joint{i + 1}"] = float(value)
    out["final_error"] = float(err[-1].max())
    steps = np.abs(ref[-1] - q[0])
    j = int(np.argmax(steps))
    out.update(step_metrics(t, q[:, j], float(q[0, j]), float(ref[-1, j])))
    tau = trajectory.tau[:-1]
    finite = np.all(np.isfinite(tau), axis=1)
    tau = tau[finite]
    out["peak_torque"] = float(np.abs(tau).max()) if len(tau) else math.nan
    out["rms_torque"] = float(np.sqrt(np.mean(np.sum(tau**2, axis=1)))) if len(tau) else math.nan
    if torque_limits is not None:
        cmd = trajectory.tau_cmd[:-1][finite]
        saturated = np.any(np.abs(cmd) > np.asarray(torque_limits) * (1 + 1e-12), axis=1)
        out["time_saturated"] = float(saturated.sum() * dt)
    else:
        out["time_saturated"] = 0.0
    if trajectory.constraint_violation is not None:
        out["max_constraint_violation"] = float(np.nanmax(trajectory.constraint_violation))
        out["max_constraint_velocity"] = float(np.nanmax(trajectory.constraint_velocity))
    out["duration_run"] = float(t[-1] - t[0])
    out.update(tracking_metrics(trajectory, tracking))
    return out


@dataclass(frozen=True)
class Tolerances:
    """What decides a verdict (each a finite number >= 0).

    Attributes:
        q_max_dev: rad, largest allowed pairwise max |q_a - q_b| over a run (cases that diverge: compared up to
            the first divergence, scaled by max(1 rad, |q|), since round-off grows with the state).
        metric_rel_spread, metric_abs_floor: a metric agrees across engines when max - min <=
            max(metric_rel_spread * |mean|, metric_abs_floor): relative for sizeable values, absolute (in the
            metric's own unit) for values near zero, whose relative spread says nothing (a final error of
            1e-10 rad on one engine and 3e-10 rad on another agree).
        status_time_dev: s, cases that diverge on every engine agree only if their divergence times differ by
            at most this. Measured: engines whose trajectories agree to 1e-8 diverge on the same control tick
            (pendulum1 and pendulum3, model-free at 3 x gamma_bound: 9 and 13 ms on every engine); 10 ms is ten
            ticks at 1 ms.
    """

    q_max_dev: float = 1e-8
    metric_rel_spread: float = 1e-6
    metric_abs_floor: float = 1e-8
    status_time_dev: float = 0.01

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (
                isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0
            ):
                raise ValueError(f"tolerance {name} = {value!r} must be a finite number >= 0")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


#: Metrics that take part in the verdict (time-like metrics jump by a control period when a response
#: crosses a band within round-off, so they are reported but judged through q_max_dev instead).
VERDICT_METRICS = ("iae", "final_error", "peak_torque", "rms_torque", "max_constraint_violation")

#: Statuses whose trajectories are compared; "unsupported" engines are listed but not judged (the engine cannot
#: run the case: a capability gap, not a missing result); any other status (error, model_mismatch, missing,
#: unreadable) means the group cannot be judged on that engine.
COMPARABLE_STATUSES = WITH_TRAJECTORY
EXCLUDED_STATUSES = (Status.UNSUPPORTED,)

VERDICT_INDEPENDENT = "engine-independent"
VERDICT_DEPENDENT = "engine-dependent"
VERDICT_UNKNOWN = "unknown"

#: What the controller did, beside whether the engines agree on it (:func:`case_outcome`, :func:`group_outcome`).
OUTCOME_TRACKED = "tracked"
OUTCOME_NOT_TRACKING = "not_tracking"
OUTCOME_DIVERGED = "diverged"
OUTCOME_MIXED = "mixed"
OUTCOME_UNKNOWN = "unknown"
#: The outcomes a group can have when at least one engine has a result (and that an experiment may declare).
OUTCOMES = (OUTCOME_TRACKED, OUTCOME_NOT_TRACKING, OUTCOME_DIVERGED, OUTCOME_MIXED)


def case_outcome(status: str, tracked: Any) -> str | None:
    """One engine's outcome: ``"diverged"`` for a diverged run; for an ok run ``"tracked"`` or ``"not_tracking"``
    from its tracking verdict (``tracked`` 1.0 / 0.0 as :func:`tracking_metrics` gives it, or the labels of
    :func:`tracking_label`). None for a case without a result (error, unsupported, model_mismatch, unreadable,
    missing) or an ok run without a tracking verdict."""
    if status == Status.DIVERGED:
        return OUTCOME_DIVERGED
    if status != Status.OK:
        return None
    if isinstance(tracked, str):
        return {TRACKED: OUTCOME_TRACKED, NOT_TRACKING: OUTCOME_NOT_TRACKING}.get(tracked)
    label = tracking_label(tracked)
    return {TRACKED: OUTCOME_TRACKED, NOT_TRACKING: OUTCOME_NOT_TRACKING}.get(label)


def group_outcome(outcomes: Mapping[str, str | None]) -> str:
    """The outcome of a group (engine -> :func:`case_outcome`): the engines' common outcome, ``"mixed"`` when they
    differ, ``"unknown"`` when no engine has one. Engines without an outcome (None: a case that did not run, an
    unsupported engine) take no part, as in the agreement verdict, so one engine's error does not make a group
    "mixed"; the verdict already says that group is not fully judged."""
    known = {outcome for outcome in outcomes.values() if outcome}
    if not known:
        return OUTCOME_UNKNOWN
    return known.pop() if len(known) == 1 else OUTCOME_MIXED


@dataclass
class Comparison:
    """Cross-validation of one group of cases that differ only in the engine.

    ``engine_independent`` is True (every comparable engine agrees within the tolerances), False (evidence of a
    disagreement: a status, a divergence time, a trajectory or a metric) or None ("unknown": the group could not
    be judged, e.g. an engine's result is missing). ``reasons`` always says which rule decided, also for True.
    ``pairs``: rows with engine_a, engine_b, q_max_dev (rad), q_rms_dev (rad), q_max_rel_dev (deviation over
    max(1 rad, |q|)), samples compared; ``spreads``: metric -> relative spread. ``samples``: the fewest time samples
    any pair compared (0 without a pair). ``outcome``: what the controller did (:func:`group_outcome` of
    ``outcomes``, engine -> :func:`case_outcome`), independent of whether the engines agree.
    """

    group: str
    engines: list[str]
    statuses: dict[str, str]
    pairs: list[dict[str, Any]] = field(default_factory=list)
    spreads: dict[str, float] = field(default_factory=dict)
    engine_independent: bool | None = True
    reasons: list[str] = field(default_factory=list)
    worst_pair: str = ""
    worst_q_dev: float = 0.0
    samples: int = 0
    outcome: str = OUTCOME_UNKNOWN
    outcomes: dict[str, str | None] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        """``"engine-independent"``, ``"engine-dependent"`` or ``"unknown"``."""
        return {True: VERDICT_INDEPENDENT, False: VERDICT_DEPENDENT, None: VERDICT_UNKNOWN}[self.engine_independent]


def _pair_deviation(qa: np.ndarray, qb: np.ndarray) -> dict[str, Any]:
    """Deviation of two (K, n) position records over their common, finite rows."""
    rows = min(len(qa), len(qb))
    a, b = np.asarray(qa[:rows], dtype=float), np.asarray(qb[:rows], dtype=float)
    diff = np.abs(a - b)
    finite = np.all(np.isfinite(diff), axis=1) if diff.ndim == 2 and diff.size else np.zeros(0, dtype=bool)
    diff, scale = diff[finite], np.maximum(1.0, np.maximum(np.abs(a[finite]), np.abs(b[finite])))
    if not len(diff):
        return {"q_max_dev": math.nan, "q_rms_dev": math.nan, "q_max_rel_dev": math.nan, "samples": 0}
    return {
        "q_max_dev": float(diff.max()),
        "q_rms_dev": float(np.sqrt(np.mean(diff**2))),
        "q_max_rel_dev": float((diff / scale).max()),
        "samples": int(len(diff)),
    }


def compare_group(
    group: str,
    trajectories: Mapping[str, Any],
    metrics: Mapping[str, Mapping[str, float]],
    tolerances: Tolerances,
    *,
    tracked: Mapping[str, Any] | None = None,
) -> Comparison:
    """Judge the runs of one group (engine name -> trajectory-like ``.status``, ``.q`` (K, n) rad, optional
    ``.status_time`` s; and engine -> metrics) against ``tolerances``, and say what the controller did
    (``outcome``, from the statuses and ``tracked``: engine -> the tracking verdict, 1.0 / 0.0 or its label; by
    default each engine's ``metrics["tracked"]``). The reasons say how many time samples were compared.

    Rules, in order: fewer than two comparable engines -> unknown; comparable statuses differ -> dependent; all
    diverged -> divergence times within ``status_time_dev`` and trajectories up to the first divergence within
    ``q_max_dev`` (scaled by max(1 rad, |q|)); all ok -> every pair within ``q_max_dev`` and every verdict metric
    within its spread. An engine without a comparable result turns an agreement into unknown (a disagreement
    stays a disagreement: it is evidence). Trajectories of unequal length are compared over their common rows;
    rows with a NaN (the last tick's torque row, a diverged run's tail) are skipped.
    """
    engines = sorted(trajectories)
    statuses = {e: str(getattr(trajectories[e], "status", "missing")) for e in engines}
    comparison = Comparison(group=group, engines=engines, statuses=statuses)
    if tracked is None:
        tracked = {e: metrics.get(e, {}).get("tracked") for e in engines}
    comparison.outcomes = {e: case_outcome(statuses[e], tracked.get(e)) for e in engines}
    comparison.outcome = group_outcome(comparison.outcomes)
    _judge_group(comparison, trajectories, metrics, tolerances)
    return comparison


def _judge_group(
    comparison: Comparison,
    trajectories: Mapping[str, Any],
    metrics: Mapping[str, Mapping[str, float]],
    tolerances: Tolerances,
) -> None:
    """compare_group's rules: fills the pairs, the verdict and its reasons of ``comparison``."""
    engines, statuses = comparison.engines, comparison.statuses
    comparable = [e for e in engines if statuses[e] in COMPARABLE_STATUSES]
    excluded = [e for e in engines if statuses[e] in EXCLUDED_STATUSES]
    unavailable = [e for e in engines if e not in comparable and e not in excluded]
    reasons = comparison.reasons
    for a, b in itertools.combinations(comparable, 2):
        pair = {"engine_a": a, "engine_b": b, **_pair_deviation(trajectories[a].q, trajectories[b].q)}
        comparison.pairs.append(pair)
        if math.isfinite(pair["q_max_dev"]) and pair["q_max_dev"] >= comparison.worst_q_dev:
            comparison.worst_q_dev, comparison.worst_pair = pair["q_max_dev"], f"{a}-{b}"

    def missing_note() -> str:
        parts = [f"{e}={statuses[e]}" for e in unavailable] + [f"{e}=unsupported (not compared)" for e in excluded]
        return ", ".join(parts)

    if len(comparable) < 2:
        comparison.engine_independent = None
        reasons.append(f"fewer than two engines have a comparable result ({missing_note() or 'one engine ran'})")
        return
    verdict: bool = True
    kinds = {statuses[e] for e in comparable}
    tol = tolerances
    if len(kinds) > 1:
        verdict = False
        reasons.append("status differs: " + ", ".join(f"{e}={statuses[e]}" for e in comparable))
    elif kinds == {Status.DIVERGED}:
        times = {e: getattr(trajectories[e], "status_time", None) for e in comparable}
        known = {e: t for e, t in times.items() if t is not None and math.isfinite(t)}
        if known:
            late, early = max(known, key=known.get), min(known, key=known.get)
            spread = known[late] - known[early]
            if spread > tol.status_time_dev:
                verdict = False
                reasons.append(
                    f"diverged at different times: {early} {known[early]:.4g} s, {late} {known[late]:.4g} s "
                    f"(differ by {spread:.3g} s > status_time_dev {tol.status_time_dev:g} s)"
                )
            else:
                reasons.append(
                    f"every engine diverged, within {spread:.3g} s <= status_time_dev {tol.status_time_dev:g} s"
                )
        worst = max(
            comparison.pairs, key=lambda p: p["q_max_rel_dev"] if math.isfinite(p["q_max_rel_dev"]) else math.inf
        )
        rel = worst["q_max_rel_dev"]
        if not rel <= tol.q_max_dev:
            verdict = False
            reasons.append(
                f"before diverging, q deviation {worst['engine_a']}-{worst['engine_b']} = {rel:.3g} "
                f"(scaled by max(1 rad, |q|)) > q_max_dev {tol.q_max_dev:.3g}"
            )
        else:
            reasons.append(
                f"before diverging, worst q deviation {rel:.3g} (scaled by max(1 rad, |q|), "
                f"{worst['engine_a']}-{worst['engine_b']}) <= q_max_dev {tol.q_max_dev:.3g}"
            )
    else:
        verdict = _judge_ok_group(comparison, comparable, metrics, tol) and verdict
    counts = [int(p["samples"]) for p in comparison.pairs]
    comparison.samples = min(counts)
    fewest, most = min(counts), max(counts)  # unequal when a run stopped early (diverged)
    reasons.append(f"compared on {fewest} samples" if fewest == most else f"compared on {fewest} to {most} samples")
    if unavailable and verdict:
        comparison.engine_independent = None
        reasons.insert(0, f"could not compare {missing_note()}; the others agree")
        return
    if excluded or unavailable:
        reasons.append(f"not compared: {missing_note()}")
    comparison.engine_independent = verdict


def _judge_ok_group(
    comparison: Comparison, engines: list[str], metrics: Mapping[str, Mapping[str, float]], tol: Tolerances
) -> bool:
    """The all-ok rule: every pair's q deviation within q_max_dev and every verdict metric within its spread."""
    reasons, verdict = comparison.reasons, True
    for pair in comparison.pairs:
        if not pair["q_max_dev"] <= tol.q_max_dev:
            verdict = False
            reasons.append(
                f"q deviation {pair['engine_a']}-{pair['engine_b']} = {pair['q_max_dev']:.3g} rad > "
                f"q_max_dev {tol.q_max_dev:.3g} rad"
            )
    if verdict:
        reasons.append(
            f"all ok; worst q deviation {comparison.worst_q_dev:.3g} rad ({comparison.worst_pair}) <= "
            f"q_max_dev {tol.q_max_dev:.3g} rad"
        )
    names = sorted(set().union(*(metrics.get(e, {}).keys() for e in engines))) if metrics else []
    passed = []
    for name in names:
        values = np.array([metrics.get(e, {}).get(name, math.nan) for e in engines], dtype=float)
        if np.all(np.isnan(values)):
            continue
        if np.any(np.isnan(values)):
            spread, difference, allowed = math.inf, math.inf, 0.0
        else:
            mean = abs(float(values.mean()))
            difference = float(values.max() - values.min())
            spread = difference / max(mean, 1e-300)
            allowed = max(tol.metric_rel_spread * mean, tol.metric_abs_floor)
        comparison.spreads[name] = spread
        if name not in VERDICT_METRICS:
            continue
        if difference > allowed:
            verdict = False
            worst = engines[int(np.nanargmax(values))], engines[int(np.nanargmin(values))]
            reasons.append(
                f"{name} differs by {difference:.3g} ({spread:.3g} relative) > allowed {allowed:.3g} "
                f"({worst[0]} vs {worst[1]})"
            )
        else:
            floor = allowed == tol.metric_abs_floor and tol.metric_abs_floor > tol.metric_rel_spread * abs(
                float(values.mean())
            )
            passed.append(
                f"{name} {difference:.2g} <= "
                + (f"floor {allowed:.2g}" if floor else f"{tol.metric_rel_spread:g} x |mean|")
            )
    if passed:
        reasons.append("metrics agree: " + ", ".join(passed))
    return verdict


# ---------------------------------------------------------------------------------------------------------
# declared expectations (an experiment's controller key ``expect``)

#: Keys of an ``expect`` entry besides the controller's grid keys, which go in its ``when`` table.
EXPECT_ENTRY_KEYS = ("when", "outcome")


def check_expect(expect: Any, grid: Mapping[str, Sequence[Any]], scenarios: Sequence[str]) -> None:
    """Check a controller's ``expect``: one outcome for all its cases, or a list of ``{ when = { KEY = VALUE },
    outcome = "..." }`` (KEY a key of the controller's ``grid`` or ``scenario``, VALUE one of the values it takes;
    an entry without ``when`` matches every case). Raises ValueError (one line, without the file) otherwise."""
    valid = ", ".join(f'"{o}"' for o in OUTCOMES)
    if isinstance(expect, str):
        if expect not in OUTCOMES:
            raise ValueError(f"expect = {expect!r}; give one of {valid}, or a list of {{ when, outcome }} tables")
        return
    if not isinstance(expect, list) or not expect:
        raise ValueError(f"expect = {expect!r}; give one of {valid}, or a non-empty list of {{ when, outcome }} tables")
    for i, entry in enumerate(expect):
        where = f"expect[{i}]"
        if not isinstance(entry, dict):
            raise ValueError(f'{where} = {entry!r}; give a table {{ when = {{ KEY = VALUE }}, outcome = "..." }}')
        unknown = sorted(set(entry) - set(EXPECT_ENTRY_KEYS))
        if unknown:
            raise ValueError(f"unknown key {where}.{unknown[0]}; valid keys: {', '.join(EXPECT_ENTRY_KEYS)}")
        if entry.get("outcome") not in OUTCOMES:
            raise ValueError(f"{where}.outcome = {entry.get('outcome')!r}; give one of {valid}")
        when = entry.get("when", {})
        if not isinstance(when, dict):
            raise ValueError(f"{where}.when = {when!r}; give a table of grid keys and values, e.g. {{ rho = 0.0 }}")
        choices = {"scenario": sorted(scenarios), **{k: list(v) for k, v in grid.items()}}
        for key, value in when.items():
            if key not in choices:
                keys = ", ".join(sorted(choices))
                raise ValueError(f"{where}.when.{key}: not a grid key of this controller; valid keys: {keys}")
            if not any(_same(value, choice) for choice in choices[key]):
                listed = ", ".join(map(repr, choices[key]))
                raise ValueError(f"{where}.when.{key} = {value!r} is none of the values it takes ({listed})")


def _same(a: Any, b: Any) -> bool:
    """Equal as TOML values (1 and 1.0 are; True and 1 are not)."""
    return isinstance(a, bool) == isinstance(b, bool) and a == b


def expected_outcome(expect: Any, scenario: str, grid_point: Mapping[str, Any]) -> str:
    """The outcome a (checked) ``expect`` declares for a case of ``scenario`` at ``grid_point`` (grid key ->
    value): the first entry whose ``when`` all match, or ``""`` when none does (or nothing is declared)."""
    if not expect:
        return ""
    if isinstance(expect, str):
        return expect
    point = {"scenario": scenario, **dict(grid_point)}
    for entry in expect:
        when = entry.get("when", {})
        if all(key in point and _same(point[key], value) for key, value in when.items()):
            return str(entry["outcome"])
    return ""


def expectations(controllers: Sequence[Mapping[str, Any]] | None) -> dict[str, Any]:
    """Controller label -> its ``expect`` (only those that declare one), from an experiment's controller tables
    (``Experiment.controllers`` or the ``"controllers"`` of a stored experiment.json)."""
    return {
        str(c["label"]): c["expect"]
        for c in controllers or ()
        if isinstance(c, Mapping) and "label" in c and c.get("expect")
    }


def unexpected_outcomes(verdict_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per verdict row (``harness.verdict.compare.compare_results``) whose ``as_expected`` is False: the group
    (scenario/controller, its grid point and the settings that are not the defaults), its outcome and what was
    declared, e.g. ``"fig1/model_free gamma_fraction=0.1 (torque_limits plant): not_tracking, expected tracked"``."""
    import json

    lines = []
    for row in verdict_rows:
        flag = row.get("as_expected")
        try:
            if flag is None or bool(flag):
                continue
        except TypeError:  # pandas' NA (a table read back): nothing declared
            continue
        point = row.get("grid_point") or "{}"
        point = json.loads(point) if isinstance(point, str) else dict(point)
        name = f"{row['scenario']}/{row['controller']}" + "".join(f" {k}={v}" for k, v in sorted(point.items()))
        settings = []
        if row.get("torque_limits", "none") != "none":
            settings.append(f"torque_limits {row['torque_limits']}")
        if row.get("noise_std"):
            settings.append(f"noise_std {row['noise_std']:g} rad, seed {row.get('seed')}")
        where = f" ({', '.join(settings)})" if settings else ""
        lines.append(f"{name}{where}: {row['outcome']}, expected {row['expected']}")
    return lines
