"""The joint-limit verdict (harness.verdict.contact): its quantities on synthetic trajectories of pendulum1_limit
whose answer is known (free semi-implicit Euler, and the same with a rigid, inelastic limit), the kinds' pass and
fail, the pairing of a scenario with its finer step, and the built-in `contact` experiment end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

import harness
import plants
from harness.spec.experiment import experiment_names, load
from harness.verdict.contact import (
    ENGINE_PRECISION,
    KIND_BAND,
    KIND_CONVERGENT,
    KIND_EXACT,
    CaseContact,
    LimitRun,
    case_contact,
    convergent_rows,
    finer_scenarios,
    group_rows,
    implied_limit_torque,
    penetration,
)

DT = 1e-3
#: N m: the constant torque that drives pendulum1_limit into its 0.5 rad limit (impact near 3.4 rad/s).
PUSH = 5.0


@pytest.fixture(scope="module")
def plant():
    return plants.get("pendulum1_limit")


@pytest.fixture(scope="module")
def reference(plant):
    return plant.reference()


def euler_run(reference, upper: float, ticks: int = 1000, dt: float = DT, engine: str = "synthetic") -> LimitRun:
    """PUSH on pendulum1_limit from rest at 0 by semi-implicit Euler; a step that would pass ``upper`` ends on it
    at rest (a rigid, inelastic limit: what DART does). ``upper = inf``: the free run."""
    q, qd = np.zeros((ticks, 1)), np.zeros((ticks, 1))
    tau = np.full((ticks, 1), PUSH)
    tau[-1] = np.nan
    for k in range(ticks - 1):
        q_next, qd_next = reference.step_euler(q[k], qd[k], tau[k], dt)
        if q_next[0] > upper:
            q_next, qd_next = np.array([upper]), np.array([0.0])
        q[k + 1], qd[k + 1] = q_next, qd_next
    return LimitRun(engine, np.arange(ticks) * dt, q, qd, tau, dt)


def test_penetration_is_the_distance_past_either_limit():
    limits = np.array([[-1.0, 0.5], [-np.inf, np.inf]])
    q = np.array([[0.6, 100.0], [-1.25, -100.0], [0.0, 0.0]])
    assert penetration(q, limits).tolist() == [[pytest.approx(0.1), 0.0], [0.25, 0.0], [0.0, 0.0]]


def test_the_implied_torque_of_a_free_run_is_rounding(reference):
    free = euler_run(reference, math.inf, ticks=400)
    tau_c = implied_limit_torque(reference, free.q, free.qd, free.tau, DT)
    assert tau_c.shape == (399, 1)
    assert np.abs(tau_c).max() < 1e-9


def test_a_rigid_limit_is_judged_exact(plant, reference):
    upper = float(plant.position_limits[0, 1])
    run = euler_run(reference, upper)
    found = case_contact(run, plant, reference)
    free = euler_run(reference, math.inf)
    crossing = int(np.flatnonzero(free.q[:, 0] > upper)[0])
    assert found.free_crossing == crossing
    assert found.onset == crossing  # the limit changed the step into it
    assert found.peak == 0.0 and found.rebound == 0.0 and found.release is None
    assert found.resting_offset == 0.0
    statics = reference.gravity(np.array([upper]))[0] - PUSH
    assert found.resting_torque == pytest.approx(statics, rel=1e-9)
    assert found.statics_torque == pytest.approx(statics, rel=1e-12)
    assert np.abs(found.limit_torque[: crossing - 1]).max() < 1e-9  # free before it


def test_a_run_that_never_reaches_the_limit_fails_its_onset(plant, reference):
    run = euler_run(reference, math.inf, ticks=100)  # 0.1 s: still far from 0.5 rad
    found = case_contact(run, plant, reference)
    assert found.onset is None
    from harness.verdict.contact import case_rows

    (row,) = case_rows(found)
    assert row["quantity"] == "onset_tick" and row["passed"] is False


def test_the_verdict_refuses_ticks_that_are_not_one_physics_step(plant, reference):
    run = euler_run(reference, math.inf, ticks=50)
    run.dt = DT / 2  # as if each tick were two physics steps
    with pytest.raises(ValueError, match="one physics step per logged tick"):
        case_contact(run, plant, reference)


def _contact(engine: str, peak: float, offset: float | None) -> CaseContact:
    empty = np.zeros(0)
    return CaseContact(engine, 0, empty, empty, empty, 10, 10, None, peak, resting_offset=offset)


def test_convergent_quantities_must_shrink_at_least_linearly():
    linear = convergent_rows(_contact("a", 4e-4, 1e-8), _contact("a", 1e-4, 1e-8 / 16), ratio=4.0)
    assert [(r["quantity"], r["kind"], r["passed"]) for r in linear] == [
        ("peak_penetration", KIND_CONVERGENT, True),
        ("resting_offset", KIND_CONVERGENT, True),
    ]
    stuck = convergent_rows(_contact("a", 2e-2, None), _contact("a", 1.9e-2, None), ratio=4.0)
    assert [r["passed"] for r in stuck] == [False]  # MuJoCo's default limit: the same at every dt
    precise = convergent_rows(_contact("a", ENGINE_PRECISION / 2, 0.0), _contact("a", ENGINE_PRECISION, 0.0), 4.0)
    assert all(r["passed"] for r in precise)  # already at engine precision
    alone = convergent_rows(_contact("a", 1e-3, None), None, ratio=4.0)
    assert alone[0]["passed"] is None


def test_group_rows_judge_the_deviation_before_and_the_band_during_contact(plant, reference):
    upper = float(plant.position_limits[0, 1])
    rigid = euler_run(reference, upper, engine="rigid")
    soft = euler_run(reference, upper, engine="soft")
    onset = case_contact(rigid, plant, reference).onset
    soft.q[onset:, 0] += 1e-4 * np.exp(-np.arange(len(soft.t) - onset) * DT * 20)  # a soft limit, a bounce
    soft.qd[onset, 0] = -0.3
    found = {run.engine: case_contact(run, plant, reference) for run in (rigid, soft)}
    rows = {(r["quantity"], r["engine"]): r for r in group_rows(found, {"rigid": rigid, "soft": soft})}
    pre = rows[("pre_contact_deviation", "rigid")]
    assert pre["kind"] == KIND_EXACT and pre["passed"] is True and pre["value"] == 0.0
    during = rows[("contact_deviation", "soft")]
    assert during["kind"] == KIND_BAND and during["passed"] is None and during["value"] == pytest.approx(1e-4)
    rebound = rows[("rebound", "soft")]
    assert rebound["kind"] == KIND_BAND and rebound["moved_by"] == "contact_preset" and rebound["value"] > 0.05
    assert rebound["band_low"] == 0.0 and rebound["band_high"] == rebound["value"]
    assert ("deviation_after_release", "soft") not in rows  # both end on the limit


def test_a_scenario_pairs_with_its_finer_step():
    base = {"plant": "pendulum1_limit", "target": [1.0], "duration": 1.0}
    scenarios = [
        {**base, "name": "coarse", "dt": 1e-3},
        {**base, "name": "fine", "dt": 2.5e-4, "description": "finer"},
        {**base, "name": "other", "dt": 2.5e-4, "target": [0.9]},
    ]
    assert finer_scenarios(scenarios) == {"coarse": ("fine", pytest.approx(4.0))}


def test_the_contact_experiment_is_built_in():
    assert "contact" in experiment_names()
    names = {s["name"] for s in load("contact").scenarios}
    assert {"limit_strike", "limit_strike_fine", "model_free_limit"} <= names


def test_contact_run_writes_its_verdicts(tmp_path):
    """`contact` on two engines of different limit and contact models (DART rigid, MuJoCo soft): every exact and
    convergent quantity of the limits, the ball drop, the press and the slip ramp passes, and the report gets the
    section and the figures."""
    import pandas as pd

    engines = [e for e in ("dart", "mujoco") if e in harness.engine_names(builtin_only=True)]
    if len(engines) < 2:
        pytest.skip("needs dartpy and mujoco")
    experiment = load("contact")
    summary = harness.run_experiment(experiment, tmp_path, engines=engines, executor="serial", progress=False)
    assert summary.statuses == {"ok": len(engines) * len(experiment.scenarios)}
    table = pd.read_parquet(tmp_path / "contact.parquet")
    judged = table[table["kind"] != KIND_BAND]
    assert judged["passed"].all(), judged[~judged["passed"].astype(bool)].to_string()
    quantities = set(table["quantity"])
    assert {"onset_tick", "resting_limit_torque", "peak_penetration", "resting_offset", "rebound"} <= quantities
    assert {"pre_contact_deviation", "contact_deviation", "deviation_after_release"} <= quantities
    assert {"resting_normal_force", "resting_tangential_force", "resting_penetration", "free_motion_deviation"} <= (
        quantities
    )
    assert {"slip_onset_over_mu", "creep"} <= quantities
    assert (tmp_path / "contact_limit_strike.png").is_file() and (tmp_path / "contact_ball_drop.png").is_file()
    assert "## Contact and joint limits" in (tmp_path / "report.md").read_text()


def test_a_contact_free_run_writes_no_contact_table(tmp_path):
    from harness.verdict.contact import write_contact_table

    summary = harness.run_experiment(load("quick"), tmp_path, engines=["mujoco"], executor="serial", progress=False)
    assert summary.cases == 2
    assert write_contact_table(tmp_path) == []
    assert not (tmp_path / "contact.parquet").exists()
    assert "Contact and joint limits" not in (tmp_path / "report.md").read_text()
