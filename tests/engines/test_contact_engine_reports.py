"""The contact and limit forces each engine reports from its own API (``EngineBase.contact_report``, issue 21):
against statics on every engine (the resting ball's normal force m g, the pressing arm's force (0, 0, 10) N on the
robot, the limit torque g(q) - tau where the engine reports it), logged per tick into ``Trajectory.extras``
(batched or not), and absent for a contact-free plant."""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from controllers.contact_press import ContactPress
from controllers.zero_torque import ZeroTorque
from harness.engines import EngineSettings, make_engine
from harness.engines.contact_log import CONTACT_FIELDS, LIMIT_FIELD

pytestmark = pytest.mark.engines

ENGINES = ("dart", "drake", "mujoco", "pybullet")
DT = 1e-3  # s
G = 9.81  # m/s^2
BALL_MASS, RADIUS = 1.0, 0.05  # kg, m
PRESS_FORCE = 10.0  # N, the normal force the arm commands
LIMIT_PUSH = 5.0  # N m, held into pendulum1_limit's 0.5 rad limit
#: the engines whose API gives the joint-limit force (PyBullet's and Drake's do not: see their contact_report)
REPORTS_LIMITS = ("dart", "mujoco")
STATICS_RTOL = 1e-4  # relative, the issue's
FORCE_ATOL = 1e-3  # N, the for point contact


def _engine(name, plant):
    return make_engine(name, plant, EngineSettings(dt=DT, contact_preset="rigid"))


def _held(name, plant, q, tau, steps):
    """The reports after each of ``steps`` steps holding ``tau`` from rest at ``q``."""
    engine = _engine(name, plant)
    try:
        engine.set_state(np.asarray(q, dtype=float), np.zeros(plant.n))
        reports = []
        for _ in range(steps):
            engine.step(np.asarray(tau, dtype=float))
            reports.append(engine.contact_report())
        return reports
    finally:
        engine.close()


@pytest.mark.parametrize("name", ENGINES)
def test_resting_ball_reports_m_g(name):
    """The ball set on the ground (centre at its radius) under zero torque: the engine's normal force is m g, the
    tangential force 0, one contact, normal +z, the contact point under the centre."""
    ball = plants.get("ball_drop")
    reports = _held(name, ball, [RADIUS], [0.0], 400)
    last = reports[-50:]
    normal = np.mean([r["contact_normal_force"] for r in last])
    assert set(reports[-1]) == set(CONTACT_FIELDS)
    assert abs(normal - BALL_MASS * G) <= STATICS_RTOL * BALL_MASS * G, normal
    assert max(r["contact_tangential_force"] for r in last) <= 1e-9
    assert all(r["contact_count"] == 1 for r in last)
    np.testing.assert_allclose([last[-1][f"contact_normal_{a}"] for a in "xyz"], [0, 0, 1], atol=1e-12)
    assert abs(last[-1]["contact_point_z"]) <= 1e-4  # on the ground plane, within the penetration


@pytest.mark.parametrize("name", ENGINES)
def test_pressing_arm_reports_statics(name):
    """arm2_press pressing its tip on the table with 10 N (contact_press, risen over 0.2 s): the engine's total
    force on the robot, averaged over the last 0.1 s, is (0, 0, 10) N within 1e-3 N (statics J^-T (g - tau))."""
    arm = plants.get("arm2_press")
    run = harness.simulate(arm, name, ContactPress(force=PRESS_FORCE, rise=0.2), q_ref=arm.q0, duration=0.5, dt=DT)
    force = np.stack([run.extras[f"contact_force_{a}"] for a in "xyz"], axis=1)[-101:-1].mean(axis=0)
    np.testing.assert_allclose(force, [0.0, 0.0, PRESS_FORCE], rtol=0, atol=FORCE_ATOL)
    assert np.isnan(run.extras["contact_normal_force"][-1])  # the last tick takes no step: nothing reported


@pytest.mark.parametrize("name", ENGINES)
def test_limit_torque_where_reported(name):
    """pendulum1_limit held into its upper limit with 5 N m: MuJoCo and DART report the limit torque g(q) - tau
    (-2.648418 N m) within 1e-4 relative; PyBullet and Drake report nothing (contact_report is None)."""
    pendulum = plants.get("pendulum1_limit")
    upper = float(pendulum.position_limits[0][1])
    reports = _held(name, pendulum, [upper], [LIMIT_PUSH], 300)
    if name not in REPORTS_LIMITS:
        assert reports[-1] is None
        return
    statics = float(pendulum.reference().gravity(np.array([upper]))[0]) - LIMIT_PUSH
    torque = reports[-1][LIMIT_FIELD]
    assert torque.shape == (1,)
    assert abs(torque[0] - statics) <= STATICS_RTOL * abs(statics), (torque, statics)
    assert statics == pytest.approx(-2.648418, abs=1e-6)


@pytest.mark.parametrize("name", ENGINES)
def test_contact_free_plant_logs_nothing(name):
    """A contact-free plant: contact_report is None and the trajectory has no extras (its stored columns, and so
    its bytes, are as before)."""
    pendulum = plants.get("pendulum1")
    engine = _engine(name, pendulum)
    try:
        engine.step(np.zeros(pendulum.n))
        assert engine.contact_report() is None
    finally:
        engine.close()
    run = harness.simulate(pendulum, name, ZeroTorque(), q_ref=pendulum.q0, duration=0.01, dt=DT)
    assert run.extras == {}
    assert not [c for c in run.to_frame().columns if c.startswith("contact_") or c == LIMIT_FIELD]


@pytest.mark.parametrize("name", ENGINES)
def test_batched_cases_log_their_own_contacts(name):
    """Two ball drops from different heights in one batch log the same contact columns as each run alone
    (MuJoCo's batch falls back to each engine's hooks for a plant whose contacts are logged)."""
    ball = plants.get("ball_drop")
    starts = ([0.3], [0.5])
    cases = [harness.BatchCase(ZeroTorque(), ball.q0, q0=q) for q in starts]
    batched = harness.simulate_batch(ball, name, cases, duration=0.4, dt=DT)
    for q, run in zip(starts, batched):
        alone = harness.simulate(ball, name, ZeroTorque(), q_ref=ball.q0, q0=q, duration=0.4, dt=DT)
        assert set(run.extras) == set(CONTACT_FIELDS)
        for field in CONTACT_FIELDS:
            np.testing.assert_array_equal(run.extras[field], alone.extras[field], err_msg=field)
        assert np.nanmax(run.extras["contact_normal_force"]) > BALL_MASS * G  # it struck the ground


def test_drake_contact_port_read_after_a_step_is_one_step_early():
    """Drake's trap: the ContactResults port is live, so read after a step it already holds the next step's contact
    (from the new state). contact_report takes its record before each step; read after it, the port shows the
    ball's impact one step early."""
    from harness.engines import drake_contact

    ball = plants.get("ball_drop")
    engine = _engine("drake", ball)
    try:
        engine.set_state(np.array([0.2]), np.zeros(1))
        reported, live = [], []
        for _ in range(300):
            engine.step(np.zeros(1))
            reported.append(engine.contact_report()["contact_count"])
            live.append(drake_contact.contact_report(engine.mbp, engine.context)["contact_count"])
    finally:
        engine.close()
    first_reported, first_live = (int(np.flatnonzero(np.array(x) > 0)[0]) for x in (reported, live))
    assert first_live == first_reported - 1


def test_reduce_contacts_totals_and_weights():
    """No contact: count 0, forces 0, point NaN. One contact (the float path) and the same contact split into two
    halves at two points (the array path): the same totals; the point is weighted by the normal force."""
    from harness.engines.contact_log import ReportedContact, reduce_contacts

    empty = reduce_contacts([])
    assert empty["contact_count"] == 0 and empty["contact_normal_force"] == 0 and np.isnan(empty["contact_point_x"])
    normal, force = np.array([0.0, 0.0, 1.0]), np.array([3.0, 0.0, 8.0])
    one = reduce_contacts([ReportedContact(np.array([0.5, 0.0, 0.0]), normal, force, 1e-4)])
    halves = [
        ReportedContact(np.array([0.4, 0.0, 0.0]), normal, force / 2, 1e-4),
        ReportedContact(np.array([0.6, 0.0, 0.0]), normal, force / 2, 2e-4),
    ]
    two = reduce_contacts(halves)
    assert (one["contact_count"], two["contact_count"]) == (1.0, 2.0)
    for record in (one, two):
        assert record["contact_normal_force"] == pytest.approx(8.0, abs=1e-15)
        assert record["contact_tangential_force"] == pytest.approx(3.0, abs=1e-15)
        assert record["contact_point_x"] == pytest.approx(0.5, abs=1e-15)
        assert record["contact_normal_z"] == 1.0
    assert two["contact_penetration"] == 2e-4  # the deepest
