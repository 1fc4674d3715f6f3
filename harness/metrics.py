"""Per-case metrics of a closed-loop run and cross-engine comparisons of runs that differ only in the engine."""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

if TYPE_CHECKING:
    from harness.loop import Trajectory

#: Settling band (fraction of the step) and rise-time limits used with python-control's step_info.
SETTLING_THRESHOLD = 0.02
RISE_LIMITS = (0.1, 0.9)


def step_metrics(t: np.ndarray, y: np.ndarray, y0: float, target: float) -> dict[str, float]:
    """Overshoot (%), rise and settling time (s) of one joint's response from y0 to target (rad), from
    ``control.step_info`` with the step target as the final value. NaN where the step is zero or the
    response never settles/rises."""
    import control

    step = target - y0
    if abs(step) < 1e-12 or len(t) < 3 or not np.all(np.isfinite(y)):
        return {"overshoot_pct": math.nan, "rise_time": math.nan, "settling_time": math.nan}
    normalised = (np.asarray(y) - y0) / step  # the response of a unit step
    if normalised.max() < RISE_LIMITS[0]:  # never left the start: no rise, no settling
        return {"overshoot_pct": math.nan, "rise_time": math.nan, "settling_time": math.nan}
    try:
        info = control.step_info(normalised, T=np.asarray(t) - t[0], yfinal=1.0, SettlingTimeThreshold=SETTLING_THRESHOLD, RiseTimeLimits=RISE_LIMITS)
    except (IndexError, ValueError):  # step_info needs a response that crosses its rise limits
        return {"overshoot_pct": math.nan, "rise_time": math.nan, "settling_time": math.nan}
    return {
        "overshoot_pct": float(info["Overshoot"]),
        "rise_time": float(info["RiseTime"]),
        "settling_time": float(info["SettlingTime"]),
    }


def case_metrics(trajectory: "Trajectory", torque_limits: Sequence[float] | None = None) -> dict[str, float]:
    """The metrics of one run.

    - ``iae``: integrated absolute error, sum over joints of the integral of |q - q_ref| (rad s),
      rectangle rule on the control grid; ``iae_joint<i>`` per joint.
    - ``final_error``: max over joints of |q - q_ref| at the last tick (rad).
    - ``overshoot_pct``, ``rise_time``, ``settling_time``: of the joint with the largest step.
    - ``peak_torque`` (max |tau| over joints and time, N m) and ``rms_torque`` (RMS over time of ||tau||_2).
    - ``time_saturated``: time (s) during which any joint's command exceeded its limit.
    - ``max_constraint_violation`` (m or rad) and ``max_constraint_velocity`` for constrained plants.
    - ``duration_run``: simulated time actually run (s), shorter than planned if the run diverged.
    """
    t, q, ref = trajectory.t, trajectory.q, trajectory.q_ref
    out: dict[str, float] = {}
    if len(t) < 2:
        return {"iae": math.nan, "final_error": math.nan, "duration_run": 0.0}
    dt = float(t[1] - t[0])
    err = np.abs(q - ref)
    per_joint = err[:-1].sum(axis=0) * dt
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
    return out


@dataclass(frozen=True)
class Tolerances:
    """What decides a verdict. ``q_max_dev`` (rad): largest allowed pairwise max |q_a - q_b|. A metric
    agrees across engines when max - min <= max(metric_rel_spread * |mean|, metric_abs_floor): relative
    for sizeable values, absolute (in the metric's own unit) for values near zero, whose relative spread
    says nothing (a final error of 1e-10 rad on one engine and 3e-10 rad on another agree)."""

    q_max_dev: float = 1e-8
    metric_rel_spread: float = 1e-6
    metric_abs_floor: float = 1e-8

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


#: Metrics that take part in the verdict (time-like metrics jump by a control period when a response
#: crosses a band within round-off, so they are reported but judged through q_max_dev instead).
VERDICT_METRICS = ("iae", "final_error", "peak_torque", "rms_torque", "max_constraint_violation")


@dataclass
class Comparison:
    """Cross-validation of one group of cases that differ only in the engine.

    ``pairs``: rows with engine_a, engine_b, q_max_dev (rad), q_rms_dev (rad), samples compared;
    ``spreads``: metric -> relative spread; ``engine_independent`` and the ``reasons`` when it is not.
    """

    group: str
    engines: list[str]
    statuses: dict[str, str]
    pairs: list[dict[str, Any]] = field(default_factory=list)
    spreads: dict[str, float] = field(default_factory=dict)
    engine_independent: bool = True
    reasons: list[str] = field(default_factory=list)
    worst_pair: str = ""
    worst_q_dev: float = 0.0


def compare_group(group: str, trajectories: Mapping[str, "Trajectory"], metrics: Mapping[str, Mapping[str, float]], tolerances: Tolerances) -> Comparison:
    """Compare the runs of one group (engine name -> trajectory and metrics) against ``tolerances``."""
    engines = sorted(trajectories)
    statuses = {e: trajectories[e].status for e in engines}
    comparison = Comparison(group=group, engines=engines, statuses=statuses)
    if len(set(statuses.values())) > 1:
        comparison.engine_independent = False
        comparison.reasons.append("status differs: " + ", ".join(f"{e}={s}" for e, s in statuses.items()))
    elif set(statuses.values()) <= {"error", "unsupported"}:
        comparison.engine_independent = False
        comparison.reasons.append(f"no engine ran the case (all {next(iter(statuses.values()), 'missing')})")
    for a, b in itertools.combinations(engines, 2):
        qa, qb = trajectories[a].q, trajectories[b].q
        rows = min(len(qa), len(qb))
        diff = np.abs(qa[:rows] - qb[:rows])
        finite = np.all(np.isfinite(diff), axis=1)
        diff = diff[finite]
        max_dev = float(diff.max()) if len(diff) else math.nan
        rms_dev = float(np.sqrt(np.mean(diff**2))) if len(diff) else math.nan
        comparison.pairs.append({"engine_a": a, "engine_b": b, "q_max_dev": max_dev, "q_rms_dev": rms_dev, "samples": int(len(diff))})
        if not math.isnan(max_dev) and max_dev > comparison.worst_q_dev:
            comparison.worst_q_dev, comparison.worst_pair = max_dev, f"{a}-{b}"
        if all(s == "ok" for s in statuses.values()) and not (max_dev <= tolerances.q_max_dev):
            comparison.engine_independent = False
            comparison.reasons.append(f"q deviation {a}-{b} = {max_dev:.3g} rad > {tolerances.q_max_dev:.3g} rad")
    names = sorted(set().union(*(m.keys() for m in metrics.values()))) if metrics else []
    for name in names:
        values = np.array([metrics[e].get(name, math.nan) for e in engines], dtype=float)
        if np.all(np.isnan(values)):
            continue
        if np.any(np.isnan(values)):
            spread, difference, allowed = math.inf, math.inf, 0.0
        else:
            mean = abs(float(values.mean()))
            difference = float(values.max() - values.min())
            spread = difference / max(mean, 1e-300)
            allowed = max(tolerances.metric_rel_spread * mean, tolerances.metric_abs_floor)
        comparison.spreads[name] = spread
        if name in VERDICT_METRICS and all(s == "ok" for s in statuses.values()) and difference > allowed:
            comparison.engine_independent = False
            worst = engines[int(np.nanargmax(values))], engines[int(np.nanargmin(values))]
            comparison.reasons.append(
                f"{name} differs by {difference:.3g} ({spread:.3g} relative) > allowed {allowed:.3g} ({worst[0]} vs {worst[1]})"
            )
    return comparison
