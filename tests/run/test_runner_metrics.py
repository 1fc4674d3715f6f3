"""Per-case metrics and cross-engine verdicts on synthetic signals whose answers are known in closed form.

Signals are sampled at DT = 1 ms like a real run (``t[k] = k DT``; the last row's torques are NaN, as
``harness.sim.loop.Trajectory`` records them). No simulator runs here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.sim.loop import Trajectory
from harness.verdict.metrics import Tolerances, case_metrics, compare_group, step_metrics

DT = 1e-3  # s, sample period of every synthetic signal

#: Tolerances of this file, each limited by the sampling (measured values in brackets, DT = 1 ms).
TOL = {
    # step_info reports the first sample past each crossing: the 10-90 % rise time and the settling time
    # are each off by less than one sample [first order, tau = 0.2 s: rise 0.439 vs 0.43944 s, settling
    # 0.783 vs 0.78240 s; second order: within 0.5 ms].
    "time": DT,
    # the sampled peak misses the true one by <= |y''| (DT/2)^2 / 2 = wn^2 OS (DT/2)^2 / 2 ~ 3e-6 of the
    # step for wn = 10 rad/s [measured 4.7e-5 %-points at zeta = 0.5, 3.5e-4 at zeta = 0.2].
    "overshoot_pct": 1e-3,
    # (IAE needs no entry: a rectangle-rule integral of a decreasing |e(t)| exceeds the exact one by
    # 0 ... (e(0) - e(T)) DT, which the tests assert as a bracket.)
    # sums of exactly representable samples (constants, a sine over whole periods): round-off only.
    "exact": 1e-12,
    # |2 sin(2 pi t)| > 1 on 2/3 of each period; each of the 4 crossings per period is off by < 1 sample.
    "time_saturated": 4 * DT,
}


def trajectory(t, q, q_ref, tau=None, tau_cmd=None, *, status="ok", engine="synthetic") -> Trajectory:
    """A Trajectory of (K,) t and (K, n) arrays; torques default to zeros with the last row NaN."""
    q = np.asarray(q, dtype=float).reshape(len(t), -1)
    n = q.shape[1]
    q_ref = np.broadcast_to(np.asarray(q_ref, dtype=float), q.shape).copy()
    tau = np.zeros_like(q) if tau is None else np.asarray(tau, dtype=float).reshape(q.shape).copy()
    tau[-1] = np.nan
    tau_cmd = tau.copy() if tau_cmd is None else np.asarray(tau_cmd, dtype=float).reshape(q.shape).copy()
    tau_cmd[-1] = np.nan
    return Trajectory(
        plant="synthetic",
        engine=engine,
        joints=tuple(f"joint{i + 1}" for i in range(n)),
        t=np.asarray(t, dtype=float),
        q=q,
        qd=np.zeros_like(q),
        q_ref=q_ref,
        tau_cmd=tau_cmd,
        tau=tau,
        status=status,
    )


def grid(duration: float) -> np.ndarray:
    return np.arange(int(round(duration / DT)) + 1) * DT


def second_order(t, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + math.acos(zeta))


@pytest.mark.parametrize("tau_s", [0.05, 0.2, 0.5])
def test_first_order_step(tau_s):
    t = grid(10 * tau_s)
    y0, target = 0.2, -0.3  # a negative step of 0.5 rad: the metrics normalise by (target - y0)
    y = y0 + (target - y0) * (1 - np.exp(-t / tau_s))
    m = case_metrics(trajectory(t, y, target))
    assert m["overshoot_pct"] == 0.0
    assert m["rise_time"] == pytest.approx(tau_s * math.log(9), abs=TOL["time"])
    assert m["settling_time"] == pytest.approx(tau_s * math.log(50), abs=TOL["time"])
    # IAE: the rectangle rule on a decreasing |e| = 0.5 exp(-t/tau) over-estimates by at most (e(0)-e(T)) DT
    e0, e_end = 0.5, 0.5 * math.exp(-t[-1] / tau_s)
    exact = 0.5 * tau_s * (1 - math.exp(-t[-1] / tau_s))
    assert 0.0 <= m["iae"] - exact <= (e0 - e_end) * DT
    assert m["iae_joint1"] == m["iae"]
    assert m["final_error"] == pytest.approx(e_end, rel=1e-12)
    assert m["duration_run"] == pytest.approx(t[-1], abs=1e-12)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot(zeta):
    wn = 10.0  # rad/s
    t = grid(3.0)
    y = 0.1 + 0.4 * second_order(t, zeta, wn)
    m = step_metrics(t, y, 0.1, 0.5)
    assert m["overshoot_pct"] == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=TOL["overshoot_pct"]
    )
    # 10-90 % rise time: find the crossings of the continuous response on a 1000x finer grid
    fine = np.arange(0, 1.0, DT / 1000)
    yf = second_order(fine, zeta, wn)
    rise = fine[np.argmax(yf >= 0.9)] - fine[np.argmax(yf >= 0.1)]
    assert m["rise_time"] == pytest.approx(rise, abs=TOL["time"])


def test_never_rising_response_has_nan_times():
    t = grid(1.0)
    m = step_metrics(t, np.full(len(t), 0.02), 0.0, 1.0)
    assert all(math.isnan(m[k]) for k in ("overshoot_pct", "rise_time", "settling_time"))
    assert all(math.isnan(v) for v in step_metrics(t, np.zeros(len(t)), 0.3, 0.3).values())  # zero step


def test_iae_final_error_and_step_joint_on_two_joints():
    t = grid(2.0)
    # joint 1: constant error 0.1 rad (no step); joint 2: a 0.4 rad step approached as exp(-t / 0.1 s)
    q1 = np.full(len(t), 0.6)
    q2 = 0.4 * (1 - np.exp(-t / 0.1))
    m = case_metrics(trajectory(t, np.column_stack([q1, q2]), [0.5, 0.4]))
    assert m["iae_joint1"] == pytest.approx(0.1 * 2.0, rel=TOL["exact"])  # K - 1 samples of 0.1 rad x DT
    exact2 = 0.4 * 0.1 * (1 - math.exp(-20.0))
    assert 0.0 <= m["iae_joint2"] - exact2 <= 0.4 * DT
    assert m["iae"] == pytest.approx(m["iae_joint1"] + m["iae_joint2"], rel=TOL["exact"])
    assert m["final_error"] == pytest.approx(0.1, rel=TOL["exact"])  # max over joints at the last tick
    # step metrics follow the joint with the largest step (joint 2: 0.4 rad; joint 1: -0.1 rad)
    assert m["rise_time"] == pytest.approx(0.1 * math.log(9), abs=TOL["time"])


def test_peak_and_rms_torque():
    t = grid(1.0)  # 1000 torque samples (the last row is NaN): exactly one period of the sine
    tau = np.column_stack([2.0 * np.sin(2 * np.pi * t), np.ones(len(t))])  # N m
    m = case_metrics(trajectory(t, np.zeros((len(t), 2)), 0.0, tau=tau))
    assert m["peak_torque"] == pytest.approx(2.0, rel=TOL["exact"])  # sin = 1 at the sample t = 0.25 s
    # RMS over time of ||tau||_2: sqrt(mean(4 sin^2 + 1)) = sqrt(3) on whole periods
    assert m["rms_torque"] == pytest.approx(math.sqrt(3.0), rel=TOL["exact"])


def test_time_saturated():
    t = grid(1.0)
    cmd = np.column_stack([2.0 * np.sin(2 * np.pi * t), np.full(len(t), 1.0)])
    traj = trajectory(t, np.zeros((len(t), 2)), 0.0, tau=np.clip(cmd, -1, 1), tau_cmd=cmd)
    # joint 1 exceeds 1 N m while |sin| > 1/2: 1 - (2/pi) asin(1/2) = 2/3 of the second; joint 2 sits on
    # its limit of 1 N m, which is not saturation
    m = case_metrics(traj, torque_limits=[1.0, 1.0])
    assert m["time_saturated"] == pytest.approx(2.0 / 3.0, abs=TOL["time_saturated"])
    assert case_metrics(traj, torque_limits=[10.0, 1.0])["time_saturated"] == 0.0
    assert case_metrics(traj)["time_saturated"] == 0.0  # no limits
    assert case_metrics(traj, torque_limits=[0.5, 0.5])["time_saturated"] == pytest.approx(1.0, abs=TOL["exact"])


def test_diverged_run_with_nan_rows():
    t = grid(0.5)
    q = 0.3 * (1 - np.exp(-t / 0.05))
    tau = np.ones(len(t))
    tau[200:] = np.nan  # torques of the ticks after a divergence
    m = case_metrics(trajectory(t, q, 0.3, tau=tau, status="diverged"))
    assert m["peak_torque"] == 1.0 and m["rms_torque"] == 1.0  # non-finite rows are left out
    assert m["duration_run"] == pytest.approx(0.5)


def test_too_short_trajectory():
    m = case_metrics(trajectory(np.zeros(1), np.zeros(1), 0.3))
    assert math.isnan(m["iae"]) and m["duration_run"] == 0.0


# ---- compare_group


ENGINES = ("dart", "mujoco", "pybullet")


def group(offsets: dict[str, float] | None = None, statuses: dict[str, str] | None = None):
    """Trajectories and metrics of three engines running the same first-order step, engine e shifted by
    offsets[e] rad from t = 0.5 s on."""
    t = grid(1.0)
    base = 0.3 * (1 - np.exp(-t / 0.1))
    trajectories, metrics = {}, {}
    for engine in ENGINES:
        q = base.copy()
        q[t >= 0.5] += (offsets or {}).get(engine, 0.0)
        trajectories[engine] = trajectory(t, q, 0.3, status=(statuses or {}).get(engine, "ok"), engine=engine)
        metrics[engine] = case_metrics(trajectories[engine])
    return trajectories, metrics


def test_identical_runs_are_engine_independent():
    comparison = compare_group("g", *group(), Tolerances())
    assert comparison.engine_independent is True and comparison.verdict == "engine-independent"
    # the rule that decided is stated for an agreement too
    assert (
        comparison.reasons[0].startswith("all ok; worst q deviation 0 rad")
        and "<= q_max_dev 1e-08 rad" in comparison.reasons[0]
    )
    assert comparison.reasons[1].startswith("metrics agree: ") and "iae 0 <= 1e-06 x |mean|" in comparison.reasons[1]
    assert [(p["engine_a"], p["engine_b"]) for p in comparison.pairs] == [
        ("dart", "mujoco"),
        ("dart", "pybullet"),
        ("mujoco", "pybullet"),
    ]
    assert all(p["q_max_dev"] == 0.0 and p["samples"] == 1001 for p in comparison.pairs)


def test_offset_engine_is_named_with_its_deviation():
    comparison = compare_group("g", *group({"pybullet": 1e-6}), Tolerances(q_max_dev=1e-8))
    assert not comparison.engine_independent
    q_reasons = [r for r in comparison.reasons if r.startswith("q deviation")]
    assert len(q_reasons) == 2, comparison.reasons  # dart-pybullet and mujoco-pybullet, not dart-mujoco
    assert any("dart-pybullet = 1e-06 rad > q_max_dev 1e-08 rad" in r for r in q_reasons), q_reasons
    assert any("mujoco-pybullet = 1e-06 rad" in r for r in q_reasons), q_reasons
    assert not any("dart-mujoco" in r for r in comparison.reasons)
    assert comparison.worst_q_dev == pytest.approx(1e-6, rel=1e-9)
    assert comparison.worst_pair in ("dart-pybullet", "mujoco-pybullet")


def test_deviation_within_tolerance_is_engine_independent():
    tolerances = Tolerances(q_max_dev=1e-5, metric_rel_spread=1e-3, metric_abs_floor=1e-5)
    comparison = compare_group("g", *group({"pybullet": 1e-6, "dart": -5e-7}), tolerances)
    assert comparison.engine_independent, comparison.reasons
    assert comparison.worst_pair == "dart-pybullet" and comparison.worst_q_dev == pytest.approx(1.5e-6, rel=1e-9)


def test_status_difference_is_not_engine_independent():
    comparison = compare_group("g", *group(statuses={"mujoco": "diverged"}), Tolerances())
    assert not comparison.engine_independent
    assert any(r.startswith("status differs") and "mujoco=diverged" in r and "dart=ok" in r for r in comparison.reasons)


def test_nobody_ran_the_case():
    comparison = compare_group("g", *group(statuses=dict.fromkeys(ENGINES, "unsupported")), Tolerances())
    assert comparison.engine_independent is None and comparison.verdict == "unknown"
    assert "fewer than two engines have a comparable result" in comparison.reasons[0]


@pytest.mark.parametrize("status", ["error", "model_mismatch", "unreadable", "missing"])
def test_a_missing_result_makes_an_agreement_unknown(status):
    """Before: a missing trajectory became q deviation = nan > tolerance, i.e. "engines disagree"."""
    trajectories, metrics = group(statuses={"pybullet": status})
    trajectories["pybullet"].q = np.zeros((0, 1))  # no data, as the comparison gets it
    comparison = compare_group("g", trajectories, metrics, Tolerances())
    assert comparison.engine_independent is None, comparison.reasons
    assert comparison.reasons[0] == f"could not compare pybullet={status}; the others agree"
    assert [(p["engine_a"], p["engine_b"]) for p in comparison.pairs] == [("dart", "mujoco")]


def test_a_missing_result_does_not_hide_a_disagreement():
    trajectories, metrics = group({"mujoco": 1e-6}, statuses={"pybullet": "error"})
    comparison = compare_group("g", trajectories, metrics, Tolerances())
    assert comparison.engine_independent is False
    assert any(r.startswith("q deviation dart-mujoco") for r in comparison.reasons)
    assert comparison.reasons[-1] == "not compared: pybullet=error"


def test_unsupported_engine_is_left_out_of_an_agreement():
    comparison = compare_group("g", *group(statuses={"pybullet": "unsupported"}), Tolerances())
    assert comparison.engine_independent is True
    assert comparison.reasons[-1] == "not compared: pybullet=unsupported (not compared)"


def diverged_group(times: dict[str, float], offset: float = 0.0):
    """Three engines whose runs blow up exponentially and stop at times[e] s; mujoco shifted by ``offset`` x q."""
    trajectories = {}
    for engine in ENGINES:
        t = grid(times[engine])
        q = 1e-3 * np.exp(t / 0.01)  # 22 rad at 0.1 s
        if engine == "mujoco":
            q = q * (1 + offset)
        trajectories[engine] = trajectory(t, q, 0.3, status="diverged", engine=engine)
        trajectories[engine].status_time = times[engine]
    return trajectories


def test_groups_that_diverge_alike_are_compared_and_agree():
    """Before: a group where every engine diverged was engine-independent without any comparison."""
    comparison = compare_group("g", diverged_group(dict.fromkeys(ENGINES, 0.1)), {}, Tolerances())
    assert comparison.engine_independent is True, comparison.reasons
    assert comparison.reasons[0] == "every engine diverged, within 0 s <= status_time_dev 0.01 s"
    assert comparison.reasons[1].startswith("before diverging, worst q deviation 0 (scaled by max(1 rad, |q|)")


def test_groups_that_diverge_at_different_times_are_engine_dependent():
    comparison = compare_group("g", diverged_group({"dart": 0.1, "mujoco": 0.1, "pybullet": 0.05}), {}, Tolerances())
    assert comparison.engine_independent is False
    assert comparison.reasons[0] == (
        "diverged at different times: pybullet 0.05 s, dart 0.1 s (differ by 0.05 s > status_time_dev 0.01 s)"
    )


def test_groups_that_diverge_along_different_paths_are_engine_dependent():
    # 1e-6 relative before the blow-up: the scaled deviation is 1e-6 x |q| / max(1, |q|) <= 1e-6 > 1e-8
    comparison = compare_group("g", diverged_group(dict.fromkeys(ENGINES, 0.1), offset=1e-6), {}, Tolerances())
    assert comparison.engine_independent is False
    assert any(r.startswith("before diverging, q deviation dart-mujoco = 1e-06") for r in comparison.reasons), (
        comparison.reasons
    )


@pytest.mark.parametrize("field", ["q_max_dev", "metric_rel_spread", "metric_abs_floor", "status_time_dev"])
@pytest.mark.parametrize("value", [math.nan, -1e-9, math.inf])
def test_tolerances_must_be_finite_and_not_negative(field, value):
    """Before: NaN tolerances gave verdicts such as "3e-14 rad > nan rad"."""
    with pytest.raises(ValueError, match=f"tolerance {field} = .* must be a finite number >= 0"):
        Tolerances(**{field: value})


def test_metric_near_zero_is_judged_absolutely():
    trajectories, metrics = group()
    for engine, value in zip(ENGINES, (1e-10, 3e-10, 2e-10)):
        metrics[engine]["final_error"] = value  # rad: a 100 % relative spread, 2e-10 rad absolute
    assert compare_group("g", trajectories, metrics, Tolerances(metric_abs_floor=1e-8)).engine_independent
    strict = compare_group("g", trajectories, metrics, Tolerances(metric_abs_floor=1e-12))
    assert not strict.engine_independent
    assert any(r.startswith("final_error differs by 2e-10") and "mujoco vs dart" in r for r in strict.reasons), (
        strict.reasons
    )


def test_sizeable_metric_is_judged_relatively():
    trajectories, metrics = group()
    metrics["mujoco"]["iae"] *= 1 + 1e-4
    assert not compare_group("g", trajectories, metrics, Tolerances(metric_rel_spread=1e-6)).engine_independent
    assert compare_group("g", trajectories, metrics, Tolerances(metric_rel_spread=1e-3)).engine_independent
