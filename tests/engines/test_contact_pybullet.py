"""Contact with the environment on PyBullet (issue 21, slice 2): a ball dropped on the ground, a 2-link arm pressing
its sphere tip on a box, and the stick/slip friction ramp, all with mu = 0.5, at dt = 1 ms unless said.

Every force is the engine-free implied constraint torque tau_c = M(q) (q'+ - q') / dt + b(q, q') - tau (Pinocchio,
exact for PyBullet's semi-implicit Euler step): the ball's normal force is tau_c itself, the arm's contact force
J_c^-T tau_c with J_c the (x, z) rows of the Jacobian of the material point at the bottom of the tip sphere. Each
PyBullet trap has a probe test that switches its neutralisation off and sees the measured difference come back.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pybullet
import pytest

import plants
from harness.engines import EngineSettings, make_engine
from harness.engines import pybullet_contact as contact
from plants.environment import Box, Environment

pytestmark = pytest.mark.engines

DT = 1e-3  # s
FINE_DT = DT / 4
MU = 0.5
RADIUS = 0.05  # m, both spheres
GRAVITY = 9.81  # m/s^2
BALL_MASS, BALL_Z0, DROP_TIME = 1.0, 0.5, 1.5  # kg, m, s
L1 = L2 = 0.5  # m
ARM_Q0 = (-1.0, 1.3)  # rad
#: base height (m) that puts the tip sphere on the box top z = 0 at ARM_Q0
ARM_BASE = L1 * math.cos(ARM_Q0[0]) + L2 * math.cos(ARM_Q0[0] + ARM_Q0[1]) + RADIUS
PRESS = 10.0  # N, ramped in over 0.2 s and held to 1 s
PRESS_TIME, RAMP_TIME = 1.0, 2.0  # s; the lateral ratio goes 0 -> 1 over RAMP_TIME (0.5 / s)
SLIP_SPEED = 1e-2  # m/s of the tip's contact point along x
#: how far above the pair's mu the ratio reads when the tip reaches SLIP_SPEED on this ramp (0.005-0.02 measured)
DETECTION_LAG = 0.02

_INERTIA = '<inertia ixx="{0}" iyy="{0}" izz="{0}" ixy="0" ixz="0" iyz="0"/>'
BALL_URDF = f"""<?xml version="1.0"?>
<robot name="ball_drop_test">
  <link name="base"><inertial><mass value="1"/>{_INERTIA.format(1e-3)}</inertial></link>
  <joint name="z" type="prismatic"><origin xyz="0 0 0"/><parent link="base"/><child link="ball"/><axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="1000" velocity="1000"/></joint>
  <link name="ball"><inertial><mass value="{BALL_MASS}"/>{_INERTIA.format(1e-3)}</inertial>
    <collision><geometry><sphere radius="{RADIUS}"/></geometry></collision></link>
</robot>
"""
ARM_URDF = f"""<?xml version="1.0"?>
<robot name="arm2_press_test">
  <link name="base"><inertial><mass value="1"/>{_INERTIA.format(1e-3)}</inertial></link>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 {ARM_BASE!r}"/><parent link="base"/><child link="link1"/><axis xyz="0 1 0"/>
    <limit lower="-6" upper="6" effort="1000" velocity="1000"/>
  </joint>
  <link name="link1"><inertial><origin xyz="0 0 -0.25"/><mass value="1.0"/>
    <inertia ixx="0.0212" iyy="0.0208333" izz="0.0005" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint2" type="revolute">
    <origin xyz="0 0 -{L1}"/><parent link="link1"/><child link="link2"/><axis xyz="0 1 0"/>
    <limit lower="-6" upper="6" effort="1000" velocity="1000"/>
  </joint>
  <link name="link2"><inertial><origin xyz="0 0 -0.3"/><mass value="0.8"/>
    <inertia ixx="0.0150" iyy="0.0148" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -{L2}"/><geometry><sphere radius="{RADIUS}"/></geometry></collision></link>
</robot>
"""
GROUND = Environment(ground=True, friction=MU)
BOX = Environment(boxes=(Box("table", position=(0.0, 0.0, -0.05), size=(2.0, 2.0, 0.1)),), friction=MU)


@functools.cache
def _plant(folder: str, name: str, text: str, environment: Environment):
    path = f"{folder}/{name}.urdf"
    with open(path, "w") as f:
        f.write(text)
    return plants.Plant.from_urdf(path, name=name, collision="primitives", environment=environment)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """(ball plant over the ground, arm plant over the box), both with mu = MU."""
    folder = str(tmp_path_factory.mktemp("contact"))
    return _plant(folder, "ball_drop_test", BALL_URDF, GROUND), _plant(folder, "arm2_press_test", ARM_URDF, BOX)


def _run(plant, q0, torque, steps, dt=DT, preset="rigid", after_build=None):
    """q, q', tau (steps + 1, n) from rest at q0 under ``torque(k, q)`` (N m), and the settings record."""
    engine = make_engine("pybullet", plant, EngineSettings(dt=dt, contact_preset=preset))
    try:
        if after_build is not None:
            after_build(engine)
        q, qd = np.array(q0, dtype=float), np.zeros(len(q0))
        engine.set_state(q, qd)
        qs, qds, taus = [q], [qd], []
        for k in range(steps):
            tau = torque(k, q)
            engine.step(tau)
            q, qd = engine.get_state()
            qs.append(q), qds.append(qd), taus.append(tau)
        taus.append(np.zeros(len(q0)))
        return np.array(qs), np.array(qds), np.array(taus), engine.settings_record()
    finally:
        engine.close()


def _implied(plant, q, qd, tau, dt):
    """tau_c (K - 1, n): the constraint torque of every step (the module docstring)."""
    ref = plant.reference()
    rows = [
        ref.mass_matrix(q[k]) @ (qd[k + 1] - qd[k]) / dt + ref.bias(q[k], qd[k]) - tau[k] for k in range(len(q) - 1)
    ]
    return np.array(rows)


# -- 1. ball drop


@functools.cache
def ball(plant, dt=DT, preset="rigid") -> dict:
    steps = round(DROP_TIME / dt)
    q, qd, tau, record = _run(plant, [BALL_Z0], lambda k, q: np.zeros(1), steps, dt, preset)
    z, v = [BALL_Z0], [0.0]  # free fall by semi-implicit Euler
    for _ in range(steps):
        v.append(v[-1] - dt * GRAVITY)
        z.append(z[-1] + dt * v[-1])
    z = np.array(z)
    crossing = int(np.argmax(z <= RADIUS))
    onset = int(np.argmax(np.abs(q[:, 0] - z) > 1e-12))
    k = len(q) - 2
    force = _implied(plant, q[k:], qd[k:], tau[k:], dt)[0, 0]
    return {
        "pre_contact": float(np.max(np.abs(q[:onset, 0] - z[:onset]))),
        "crossing": crossing,
        "onset": onset,
        "peak_penetration": float(RADIUS - q[:, 0].min()),
        "resting_penetration": float(RADIUS - q[-1, 0]),
        "resting_force": float(force),
        "rebound": float(max(qd[onset:, 0].max(), 0.0) / -v[crossing]),
        "record": record,
    }


def test_ball_falls_freely_until_the_ground(scene):
    m = ball(scene[0])
    assert m["crossing"] > 250  # about 0.3 s
    assert m["pre_contact"] <= 1e-12


def test_ball_contact_starts_within_one_step_of_the_free_crossing(scene):
    m = ball(scene[0])
    assert abs(m["onset"] - m["crossing"]) <= 1  # measured: 0 (speculative contact on a static body)


def test_resting_ball_weighs_m_g(scene):
    m = ball(scene[0])
    assert abs(m["resting_force"] - BALL_MASS * GRAVITY) <= 1e-4 * BALL_MASS * GRAVITY


@pytest.mark.parametrize("dt", [DT, FINE_DT])
def test_rigid_ball_does_not_sink(scene, dt):
    m = ball(scene[0], dt)
    assert m["peak_penetration"] <= 1e-12 and abs(m["resting_penetration"]) <= 1e-12  # measured: 0
    assert m["rebound"] <= 1e-12


def test_rigid_ball_contact_is_recorded(scene):
    record = ball(scene[0])["record"]
    found = record["contact"]
    assert found["contact_preset"] == "rigid"
    assert found["environment"] == GROUND.describe()
    assert found["friction"]["pair"] == MU and found["friction"]["robot_lateralFriction"] == contact.ROBOT_FRICTION
    assert found["parameters"] == {"contactSlop": 0.0}
    assert found["solver"]["erp"] == 0.8
    assert [b["shape"] for b in found["bodies"]] == ["GEOM_PLANE"]
    text = " ".join(record["neutralised_defaults"])
    assert "contactSlop 0.0" in text and "no self-collision" in text and f"pair mu {MU}" in text


def test_default_preset_keeps_pybullet_s_contact_slop(scene):
    m = ball(scene[0], preset="default")
    assert m["resting_penetration"] == pytest.approx(1e-5, rel=1e-6)  # PyBullet's contactSlop
    assert m["record"]["contact"]["parameters"] == "PyBullet defaults (contactSlop 1e-5 m, contactERP 0.2)"
    assert m["record"]["contact"]["solver"] == "PyBullet defaults"
    assert abs(m["resting_force"] - BALL_MASS * GRAVITY) <= 1e-4 * BALL_MASS * GRAVITY


def test_audit_sees_the_tree_model_in_contact(scene):
    plant = scene[0]
    q, qd, tau = np.array([RADIUS - 0.01]), np.array([-1.0]), np.zeros(1)  # 1 cm into the ground, moving in
    engine = make_engine("pybullet", plant, EngineSettings(dt=DT))
    try:
        assert engine.forward_dynamics(q, qd, tau) == pytest.approx([-GRAVITY], rel=1e-9)
        engine.set_state(q, qd)  # the ground still acts after the audit
        engine.step(tau)
        assert engine.get_state()[1][0] >= 0
    finally:
        engine.close()


# -- 2. arm press and 3. stick/slip


def _contact_jacobian(plant, q) -> np.ndarray:
    """(2, 2) rows x, z of the Jacobian of the material point of link2 at the bottom of the tip sphere, m/rad."""
    ref = plant.reference()
    rotation = ref.frame_placement("link2", q)[:3, :3]
    point = np.array([0.0, 0.0, -L2]) + rotation.T @ np.array([0.0, 0.0, -RADIUS])
    return ref.point_jacobian("link2", q, point)[[0, 2]]


def _arm_torque(plant, dt):
    press_steps = round(PRESS_TIME / dt)
    ramp_steps = round(RAMP_TIME / dt)

    def torque(k, q):
        normal = PRESS * min(1.0, k * dt / 0.2)
        ratio = 0.0 if k < press_steps else (k - press_steps) / ramp_steps
        return plant.reference().gravity(q) - _contact_jacobian(plant, q).T @ np.array([ratio * normal, normal])

    return torque, press_steps, ramp_steps


@functools.cache
def arm(plant, dt=DT, robot_friction=None, same_call=False) -> dict:
    """The pressing force at PRESS_TIME (N, (x, z)), the tip's penetration then (m) and the lateral ratio at which
    the tip starts to slip. ``robot_friction`` / ``same_call``: probes (the trap comes back)."""
    torque, press_steps, ramp_steps = _arm_torque(plant, dt)

    def undo(engine):
        for link in range(-1, engine.n):
            if same_call:  # the trap: friction beside maxJointVelocity is dropped (the link keeps its value)
                pybullet.changeDynamics(
                    engine.body, link, maxJointVelocity=1e4, lateralFriction=MU / 4, physicsClientId=engine.client
                )
            if robot_friction is not None:  # the trap: both bodies at mu multiply to mu^2
                pybullet.changeDynamics(
                    engine.body, link, lateralFriction=robot_friction, physicsClientId=engine.client
                )

    hook = undo if same_call or robot_friction is not None else None
    q, qd, tau, record = _run(plant, ARM_Q0, torque, press_steps + ramp_steps, dt, after_build=hook)
    k = press_steps - 1
    tau_c = _implied(plant, q[k : k + 2], qd[k : k + 2], tau[k : k + 2], dt)[0]
    force = np.linalg.solve(_contact_jacobian(plant, q[k]).T, tau_c)
    centre = plant.reference().point_position("link2", q[k + 1], (0.0, 0.0, -L2))
    speeds = np.array([(_contact_jacobian(plant, q[i]) @ qd[i])[0] for i in range(press_steps, len(q))])
    slipping = np.nonzero(np.abs(speeds) > SLIP_SPEED)[0]
    ratio = (slipping[0] - 1) / ramp_steps if len(slipping) else None  # the ratio of the step that produced it
    return {"force": force, "penetration": float(RADIUS - centre[2]), "slip_ratio": ratio, "record": record}


def test_pressing_arm_force_is_the_statics(scene):
    m = arm(scene[1])
    assert np.abs(m["force"] - [0.0, PRESS]).max() <= 1e-3  # measured: 5e-16, 1e-14
    assert abs(m["penetration"]) <= 1e-12


def test_slip_starts_at_mu(scene):
    ratio = arm(scene[1])["slip_ratio"]
    assert ratio is not None and 0.98 <= ratio / MU <= 1.06  # measured 0.515 (1.03 mu)


def test_arm_against_a_box_is_recorded(scene):
    found = arm(scene[1])["record"]["contact"]
    assert found["bodies"] == [
        {
            "name": "table",
            "shape": "GEOM_BOX",
            "position": [0.0, 0.0, -0.05],
            "halfExtents": [1.0, 1.0, 0.05],
            "lateralFriction": MU,
        }
    ]
    assert found["self_collision"] is False


# -- probes: each neutralisation switched off brings back what it removes


def test_probe_friction_beside_max_joint_velocity_is_dropped(scene):
    m = arm(scene[1], same_call=True)
    # the links keep lateralFriction 1, so nothing changes; set alone, MU / 4 would make the pair slip at MU / 4
    assert m["slip_ratio"] / MU == pytest.approx(arm(scene[1])["slip_ratio"] / MU, abs=1e-9)
    lone = arm(scene[1], robot_friction=MU / 4)["slip_ratio"]
    assert 0 <= lone - MU * MU / 4 <= DETECTION_LAG  # measured 0.0815 against 0.0625


def test_probe_friction_is_the_product_of_both_bodies(scene):
    ratio = arm(scene[1], robot_friction=MU)["slip_ratio"]  # both bodies at mu, as a naive setup would do
    assert 0 <= ratio - MU * MU <= DETECTION_LAG  # measured 0.268: mu^2, not mu


def test_probe_friction_beside_max_joint_velocity_reads_back_unchanged(scene):
    engine = make_engine("pybullet", scene[1], EngineSettings(dt=DT))
    try:
        link, c = engine.n - 1, engine.client
        pybullet.changeDynamics(engine.body, link, maxJointVelocity=1e4, lateralFriction=0.3, physicsClientId=c)
        assert pybullet.getDynamicsInfo(engine.body, link, physicsClientId=c)[1] == contact.ROBOT_FRICTION
        pybullet.changeDynamics(engine.body, link, lateralFriction=0.3, physicsClientId=c)
        assert pybullet.getDynamicsInfo(engine.body, link, physicsClientId=c)[1] == pytest.approx(0.3)
    finally:
        engine.close()


def test_probe_default_contact_slop_leaves_the_ball_sunk(scene):
    rigid, default = ball(scene[0]), ball(scene[0], preset="default")
    assert rigid["resting_penetration"] <= 1e-12 < 1e-6 < default["resting_penetration"]


def test_contact_free_plant_gets_no_contact_record(tmp_path):
    path = tmp_path / "free.urdf"
    path.write_text(BALL_URDF)
    plant = plants.Plant.from_urdf(str(path), name="ball_free_test")
    q, _, _, record = _run(plant, [BALL_Z0], lambda k, q: np.zeros(1), 400)
    assert q[-1, 0] < 0  # falls through where the ground would be
    assert "contact" not in record
    assert not any("contact" in line or "friction" in line for line in record["neutralised_defaults"])


@pytest.mark.parametrize("name", ["ball_drop", "arm2_press"])
def test_builtin_contact_plants_rest_with_the_statics(name):
    plant = plants.get(name)
    assert plant.environment.friction == MU
    if name == "ball_drop":
        assert plant.q0 == (BALL_Z0,)
        m = ball(plant)
        assert abs(m["resting_force"] - BALL_MASS * GRAVITY) <= 1e-4 * BALL_MASS * GRAVITY
        assert abs(m["onset"] - m["crossing"]) <= 1 and m["pre_contact"] <= 1e-12
    else:
        assert plant.q0 == ARM_Q0
        m = arm(plant)
        assert np.abs(m["force"] - [0.0, PRESS]).max() <= 1e-3
        assert 0.98 <= m["slip_ratio"] / MU <= 1.06
