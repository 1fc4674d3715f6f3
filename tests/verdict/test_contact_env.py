"""The verdict of contact with the environment (harness.verdict.contact_env): the geometry (signed distance to the
ground and to boxes), then its quantities on synthetic trajectories whose answer is known (ball_drop falling by
semi-implicit Euler onto a rigid, inelastic ground; arm2_press held still by contact_press, and pushed until it
slides), the kinds' pass and fail, and the contact_press controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

import controllers
import plants
from controllers.base import Measurement
from controllers.testing import check_controller
from harness.verdict.contact_common import ENGINE_PRECISION, KIND_BAND, KIND_CONVERGENT, KIND_EXACT, LimitRun
from harness.verdict.contact_env import (
    PENETRATION_FLOOR,
    SLIP_SPEED,
    box_distance,
    convergent_rows,
    environment_rows,
    joint_unit,
    sphere_contact,
    surface_distance,
)
from plants.environment import Box, Environment

DT = 1e-3
GRAVITY = 9.81


@pytest.fixture(scope="module")
def ball():
    return plants.get("ball_drop")


@pytest.fixture(scope="module")
def arm():
    return plants.get("arm2_press")


def test_box_distance_is_signed_with_the_nearest_face_normal():
    points = np.array([[0.0, 0.0, 1.5], [0.0, 0.0, 0.9], [2.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    distance, normal = box_distance(points, position=(0.0, 0.0, 0.0), size=(2.0, 2.0, 2.0))
    assert distance.tolist() == pytest.approx([0.5, -0.1, math.sqrt(2), -1.0])
    assert normal[0].tolist() == [0.0, 0.0, 1.0] and normal[1].tolist() == [0.0, 0.0, 1.0]
    assert normal[2].tolist() == pytest.approx([math.sqrt(0.5), math.sqrt(0.5), 0.0])


def test_surface_distance_takes_the_nearest_of_ground_and_boxes():
    scene = Environment(ground=True, boxes=(Box("step", position=(1.0, 0.0, 0.1), size=(0.5, 0.5, 0.2)),))
    distance, normal = surface_distance(np.array([[0.0, 0.0, 0.3], [1.0, 0.0, 0.3]]), scene)
    assert distance.tolist() == pytest.approx([0.3, 0.1])
    assert normal.tolist() == [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    assert np.isinf(surface_distance(np.zeros((1, 3)), Environment())[0]).all()


def ball_run(reference, ticks: int, dt: float = DT, engine: str = "rigid", soft: float = 0.0) -> LimitRun:
    """ball_drop from rest at 0.5 m by semi-implicit Euler, zero torque; the step after the one that reaches the
    ground (radius 0.05 m) stops it where it is (a rigid, inelastic contact acting one step late, as the engines
    do), ``soft`` m deeper for a soft law."""
    q, qd = np.zeros((ticks, 1)), np.zeros((ticks, 1))
    q[0] = 0.5
    tau = np.zeros((ticks, 1))
    tau[-1] = np.nan
    resting = None
    for k in range(ticks - 1):
        if resting is not None:
            q[k + 1] = resting
            continue
        if q[k, 0] < 0.05:
            resting = q[k] - soft
            q[k + 1] = resting
            continue
        q[k + 1], qd[k + 1] = reference.step_euler(q[k], qd[k], tau[k], dt)
    return LimitRun(engine, np.arange(ticks) * dt, q, qd, tau, dt)


def test_a_rigid_ball_drop_is_judged_exact(ball):
    reference = ball.reference()
    run = ball_run(reference, 600)
    found = sphere_contact(run, ball, reference)
    assert found.starts_clear and not found.sideways
    crossing = int(np.flatnonzero(run.q[:, 0] < 0.05)[0])
    assert found.free_crossing == crossing and found.onset == crossing + 1  # acts on the step after the crossing
    assert found.free_overshoot == pytest.approx(0.05 - run.q[crossing, 0]) and found.peak == found.free_overshoot
    assert found.free_deviation <= ENGINE_PRECISION
    assert found.rebound == 0.0 and found.release is None
    assert found.resting_normal.tolist() == [0.0, 0.0, 1.0]
    assert found.resting_force[2] == pytest.approx(GRAVITY, rel=1e-12)  # m g, from the implied tau_c
    assert found.resting_statics[2] == pytest.approx(GRAVITY, rel=1e-12)
    assert found.resting_penetration == pytest.approx(found.free_overshoot)
    rows = {r["quantity"]: r for r in environment_rows({"rigid": found}, {"rigid": run}, {}, None, 0.5, "m")}
    for quantity in ("onset_tick", "free_motion_deviation", "resting_normal_force"):
        assert rows[quantity]["kind"] == KIND_EXACT and rows[quantity]["passed"] is True, quantity
    assert rows["resting_penetration"]["kind"] == KIND_BAND and rows["resting_penetration"]["passed"] is None
    assert "resting_tangential_force" not in rows and "slip_onset_over_mu" not in rows  # one joint, no push
    assert "peak_penetration" not in rows  # no finer-step sibling given


def test_a_ball_that_never_lands_fails_its_onset(ball):
    run = ball_run(ball.reference(), 100)  # 0.1 s: still 0.45 m up
    rows = environment_rows({"e": sphere_contact(run, ball)}, {"e": run}, {}, None, 0.5, "m")
    onset = [r for r in rows if r["quantity"] == "onset_tick"]
    assert len(onset) == 1 and onset[0]["passed"] is False
    assert not [r for r in rows if r["quantity"] == "resting_normal_force"]


def test_the_peak_penetration_beyond_the_free_overshoot_must_shrink(ball):
    """The free step that reaches the ground ends 1.8e-3 m inside it at 1 ms and 0.7e-3 m at 0.25 ms (the phase of
    the crossing): only what the contact law adds beyond it is held to a linear shrink."""
    reference = ball.reference()
    coarse, fine = (
        sphere_contact(ball_run(reference, 600), ball),
        sphere_contact(ball_run(reference, 2400, DT / 4), ball),
    )
    assert coarse.free_overshoot / fine.free_overshoot < 4 / 1.1  # the free overshoot alone would fail
    (row,) = convergent_rows(coarse, fine, 4.0)
    assert row["kind"] == KIND_CONVERGENT and row["passed"] is True and "at the floor" in row["note"]
    soft = [ball_run(reference, 600, soft=1e-4), ball_run(reference, 2400, DT / 4, soft=2.5e-5)]
    soft_coarse, soft_fine = (sphere_contact(run, ball) for run in soft)
    (linear,) = convergent_rows(soft_coarse, soft_fine, 4.0)
    assert linear["passed"] is True and "shrinks 4x" in linear["note"]
    stuck = sphere_contact(ball_run(reference, 2400, DT / 4, soft=1e-4), ball)
    (row,) = convergent_rows(soft_coarse, stuck, 4.0)
    assert row["passed"] is False  # the law lets the same depth through at every dt
    assert PENETRATION_FLOOR < 1e-4


def press_run(plant, controller, ticks: int, slip_at: float | None = None, engine: str = "rigid") -> LimitRun:
    """arm2_press held at q0 by the surface under contact_press's command (the surface exerts exactly f); with
    ``slip_at`` (a ratio |f_t| / f_n), from the first tick past it the tip slides along +x at 5 cm/s."""
    reference = plant.reference()
    controller.reset(plant, DT)
    n = plant.n
    q, qd, tau = np.tile(plant.q0, (ticks, 1)), np.zeros((ticks, n)), np.zeros((ticks, n))
    for k in range(ticks):
        t = k * DT
        tau[k] = controller.compute(Measurement(t, q[k], q[k], qd[k], qd[k], qd[k], qd[k], tau[k]))
        force = controller.surface_force(t)
        if slip_at is not None and k + 1 < ticks and force[0] > slip_at * force[2]:
            jacobian = reference.point_jacobian("link2", q[k], (0.0, 0.0, -0.55))[[0, 2]]
            qd[k + 1] = np.linalg.solve(jacobian, [0.05, 0.0])
            q[k + 1] = q[k] + DT * qd[k + 1]
        elif k + 1 < ticks:
            q[k + 1], qd[k + 1] = q[k], qd[k]
    tau[-1] = np.nan
    return LimitRun(engine, np.arange(ticks) * DT, q, qd, tau, DT)


def test_a_static_press_reads_the_commanded_force_back(arm):
    press = controllers.make_controller("contact_press", force=10.0, rise=0.2)
    run = press_run(arm, press, 500)
    found = sphere_contact(run, arm)
    assert not found.starts_clear and found.sideways and found.onset is None
    assert found.resting_force == pytest.approx([0.0, 0.0, 10.0], abs=1e-9)
    assert found.resting_statics == pytest.approx([0.0, 0.0, 10.0], abs=1e-9)
    assert found.slip_ratio is None and found.creep is None
    rows = {
        r["quantity"]: r for r in environment_rows({"e": found}, {"e": run}, {}, None, 0.5, joint_unit(arm.reference()))
    }
    assert rows["resting_normal_force"]["passed"] is True and rows["resting_tangential_force"]["passed"] is True
    assert rows["resting_tangential_force"]["tolerance"] == pytest.approx(1e-3)  # 1e-4 of 10 N
    assert "onset_tick" not in rows and "rebound" not in rows  # it starts touching


def test_a_force_off_statics_fails(arm):
    """The arm accelerating slowly (1e-2 rad/s^2, far below slipping speed) over the rest: the implied force is off
    statics by M q'' mapped through J_p^-T, about 1e-2 N: more than 1e-3 N."""
    press = controllers.make_controller("contact_press", force=10.0, rise=0.2)
    run = press_run(arm, press, 500)
    run.qd[400:] += 1e-2 * DT * np.arange(100)[:, None]
    found = sphere_contact(run, arm)
    rows = {r["quantity"]: r for r in environment_rows({"e": found}, {"e": run}, {}, None, 0.5, "rad")}
    assert rows["resting_tangential_force"]["passed"] is False or rows["resting_normal_force"]["passed"] is False


def test_slip_onset_is_judged_against_mu(arm):
    ramp = controllers.make_controller("contact_press", force=10.0, rise=0.2, hold=1.0, ramp_rate=0.5)
    found = {}
    for engine, slip_at in (("sticks_to_mu", 0.505), ("dantzig", 0.38)):
        run = press_run(arm, ramp, 2300, slip_at=slip_at, engine=engine)
        found[engine] = (sphere_contact(run, arm), run)
    contacts = {e: c for e, (c, _) in found.items()}
    runs = {e: r for e, (_, r) in found.items()}
    rows = {(r["quantity"], r["engine"]): r for r in environment_rows(contacts, runs, {}, None, 0.5, "rad")}
    good, bad = rows[("slip_onset_over_mu", "sticks_to_mu")], rows[("slip_onset_over_mu", "dantzig")]
    assert good["value"] == pytest.approx(1.01, abs=2e-3) and good["passed"] is True
    assert bad["value"] == pytest.approx(0.76, abs=2e-3) and bad["passed"] is False
    creep = rows[("creep", "sticks_to_mu")]
    assert creep["kind"] == KIND_BAND and creep["value"] == 0.0  # held still while sticking
    assert ("resting_normal_force", "sticks_to_mu") not in rows  # it ends sliding, not at rest
    assert contacts["dantzig"].speed.max() > SLIP_SPEED


def test_contact_press_conforms_and_commands_statics(arm):
    press = controllers.make_controller("contact_press", force=10.0, rise=0.2, hold=0.5, ramp_rate=0.5)
    check_controller(press, arm)
    press.reset(arm, DT)
    assert press.surface_force(0.1).tolist() == [0.0, 0.0, 5.0]
    assert press.surface_force(1.0).tolist() == pytest.approx([2.5, 0.0, 10.0])
    assert controllers.make_controller(press.describe()).describe() == press.describe()
    with pytest.raises(controllers.ControllerError, match="collision sphere"):
        press.reset(plants.get("pendulum1_limit"), DT)
    with pytest.raises(controllers.ControllerError, match="force must be > 0"):
        controllers.make_controller("contact_press", force=0.0)
