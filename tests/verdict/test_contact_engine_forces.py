"""The verdict of the engine-reported contact and limit forces (harness.verdict.contact_engine_forces): the residual
definitions of Le Lidec et al. on hand-made arrays (each shown nonzero where it must be), and the rows of a real
run on MuJoCo, passing as logged and failing once the logged force is made wrong."""

from __future__ import annotations

import math

import numpy as np
import pytest

import harness
import plants
from controllers.computed_torque import ComputedTorque
from controllers.zero_torque import ZeroTorque
from harness.verdict.contact import case_contact
from harness.verdict.contact_common import LimitRun
from harness.verdict.contact_engine_forces import (
    AGREEMENT_RTOL,
    NOT_REPORTED,
    environment_force_rows,
    friction_cone_residual,
    limit_force_rows,
    max_dissipation_residual,
    signorini_residual,
)
from harness.verdict.contact_env import sphere_contact

MU = 0.5
DT = 1e-3  # s


def test_signorini_residual_is_force_times_gap():
    """f_n |d|: zero for a force at zero gap or no force at a gap; 2 N x 1e-3 m = 2e-3 N m for a force at a
    distance (a speculative contact) or inside (a penetration)."""
    normal_force = np.array([10.0, 0.0, 2.0, 2.0])
    gap = np.array([0.0, 0.05, -1e-3, 1e-3])
    np.testing.assert_allclose(signorini_residual(normal_force, gap), [0.0, 0.0, 2e-3, 2e-3], rtol=0, atol=1e-18)


def test_friction_cone_residual_is_the_force_outside_the_cone():
    """max(0, |f_t| - mu f_n): 0 inside and on the cone, 1 N for |f_t| = 6 N against mu f_n = 5 N."""
    tangential = np.array([[3.0, 0.0, 0.0], [3.0, 4.0, 0.0], [0.0, 6.0, 0.0]])
    normal_force = np.full(3, 10.0)
    np.testing.assert_allclose(friction_cone_residual(tangential, normal_force, MU), [0.0, 0.0, 1.0], atol=1e-15)


def test_max_dissipation_residual_wants_friction_on_the_edge_against_the_slip():
    """|f_t + mu f_n v_t/|v_t||: 0 for friction mu f_n opposing the slip; 2 mu f_n = 10 N for friction along it; 5 N
    for a sticking-sized force (0) while sliding; sqrt(2) 5 N for friction at right angles."""
    slip = np.array([[0.2, 0.0, 0.0]] * 4)
    tangential = np.array([[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    found = max_dissipation_residual(tangential, np.full(4, 10.0), slip, MU)
    np.testing.assert_allclose(found, [0.0, 10.0, 5.0, 5.0 * math.sqrt(2.0)], atol=1e-14)


@pytest.fixture(scope="module")
def resting_ball():
    """ball_drop set on the ground and left there 0.6 s on MuJoCo: (plant, LimitRun with the logged report)."""
    ball = plants.get("ball_drop")
    run = harness.simulate(ball, "mujoco", ZeroTorque(), q_ref=ball.q0, q0=[0.05], duration=0.6, dt=DT)
    return ball, LimitRun("mujoco", run.t, run.q, run.qd, run.tau, DT, dict(run.extras))


def _rows(ball, run):
    reference = ball.reference()
    found = sphere_contact(run, ball, reference)
    rows = environment_force_rows({"mujoco": found}, {"mujoco": run}, ball.environment.friction, reference, "N")
    return {row["quantity"]: row for row in rows}


def test_environment_rows_pass_as_logged(resting_ball):
    """The logged report: resting normal force m g, force vector error below 1e-3 N, and the generalized force
    J_p^T f within AGREEMENT_RTOL of the implied tau_c; residual bands present."""
    rows = _rows(*resting_ball)
    assert rows["engine_resting_normal_force"]["passed"]
    assert rows["engine_resting_normal_force"]["value"] == pytest.approx(9.81, rel=1e-6)
    assert rows["engine_resting_force_error"]["passed"]
    assert rows["engine_vs_implied_force"]["passed"]
    agreement = rows["engine_vs_implied_force"]
    assert agreement["tolerance"] == AGREEMENT_RTOL
    assert agreement["value"] <= AGREEMENT_RTOL * agreement["reference"]
    assert rows["signorini_residual"]["kind"] == "band"
    assert rows["friction_cone_residual"]["value"] == 0.0
    assert "max_dissipation_residual" not in rows  # it never slides


def test_environment_rows_fail_on_a_wrong_force(resting_ball):
    """The same run with the logged force 0.1 % too large (normal and z): every exact row fails."""
    ball, run = resting_ball
    wrong = dict(run.reported)
    for name in ("contact_normal_force", "contact_force_z"):
        wrong[name] = run.reported[name] * 1.001
    rows = _rows(ball, LimitRun(run.engine, run.t, run.q, run.qd, run.tau, run.dt, wrong))
    assert not rows["engine_resting_normal_force"]["passed"]  # 1e-3 relative off, the tolerance 1e-4
    assert not rows["engine_resting_force_error"]["passed"]  # 9.8e-3 N off
    assert not rows["engine_vs_implied_force"]["passed"]


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_limit_rows_judge_the_report_or_say_why_not(engine):
    """pendulum1_limit driven into its limit (computed torque toward 1 rad, 0.6 s): MuJoCo's logged limit torque
    passes against statics and the implied torque and fails once it is 0.1 % off; PyBullet gets the row with no
    value and the reason."""
    pendulum = plants.get("pendulum1_limit")
    controller = ComputedTorque(kp=25.0, kd=10.0)
    traj = harness.simulate(pendulum, engine, controller, q_ref=[1.0], duration=0.6, dt=DT)
    run = LimitRun(engine, traj.t, traj.q, traj.qd, traj.tau, DT, dict(traj.extras))
    found = case_contact(run, pendulum)
    rows = {row["quantity"]: row for row in limit_force_rows({engine: found}, {engine: run})}
    if engine == "pybullet":
        assert rows["engine_limit_torque"]["passed"] is None
        assert math.isnan(rows["engine_limit_torque"]["value"])
        assert NOT_REPORTED["pybullet"] in rows["engine_limit_torque"]["note"]
        return
    assert rows["engine_resting_limit_torque"]["passed"]
    assert rows["engine_vs_implied_limit_torque"]["passed"]
    wrong = LimitRun(engine, run.t, run.q, run.qd, run.tau, DT, {"limit_torque": run.reported["limit_torque"] * 1.001})
    rows = {row["quantity"]: row for row in limit_force_rows({engine: found}, {engine: wrong})}
    assert not rows["engine_resting_limit_torque"]["passed"]
    assert not rows["engine_vs_implied_limit_torque"]["passed"]
