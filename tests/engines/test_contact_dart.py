"""Contact with the environment on DART (issue 21, slice 2): a ball dropped on the ground, a two-link arm pressing
its sphere tip on a box, the stick/slip ramp, and a probe per DART trap (harness.engines.dart_contact).

Measured (dartpy 6.20.0, preset "rigid" = the PGS solver alone, sleeping off, friction 0.5 on both shapes):

- ball drop (1 kg, r = 0.05 m, from 0.5 m, 1.5 s): free fall to 0 m before contact; contact one step after the
  free crossing; implied normal force at rest 9.81 N (= m g, 1e-12 relative); peak penetration 1.81e-3 m at 1 ms,
  6.95e-4 m at 0.25 ms (x 2.6: the detection overshoot of one step, phase-dependent); at 1.5 s the 1 ms ball is
  still rising out of its penetration at DART's 1 mm/s correction cap;
- arm press (10 N, 1 s): J^-T tau_c = (0, 10) N to 1e-9 N;
- stick/slip (0.5 mu/s ramp): slip onset 1.031 mu at mu = 0.5; DART's default Dantzig solver slips at 0.77 mu.
"""

from __future__ import annotations

import numpy as np
import pytest

import plants
from harness.engines import EngineSettings, get_engine_class, make_engine
from harness.engines.base import CAP_CONTACT
from plants.environment import Box, Environment

pytest.importorskip("dartpy")
pytestmark = pytest.mark.engines

DT = 1e-3  # s
G = 9.81  # m/s^2
RADIUS = 0.05  # m
DROP_HEIGHT = 0.5  # m, initial centre height
MU = 0.5
PRESS = 10.0  # N, normal force commanded on the box
Q0_ARM = (-1.0, 1.3)  # rad, the tip touches the box top z = 0 here
SLIP_SPEED = 1e-2  # m/s, tangential tip speed that counts as slipping

BALL_URDF = f"""<?xml version="1.0"?>
<robot name="ball">
  <link name="base"/>
  <joint name="z" type="prismatic">
    <origin xyz="0.3 0 0"/><parent link="base"/><child link="ball"/><axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="1000" velocity="1000"/>
  </joint>
  <link name="ball"><inertial><mass value="1.0"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial><collision><geometry><sphere radius="{RADIUS}"/></geometry></collision></link>
</robot>
"""

#: the probe's arm: base height 0.5 cos(-1) + 0.5 cos(0.3) + 0.05 so that the tip touches z = 0 at Q0_ARM
ARM_URDF = """<?xml version="1.0"?>
<robot name="arm2">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0.7978193974968729"/><parent link="base"/><child link="link1"/><axis xyz="0 1 0"/>
    <limit lower="-6" upper="6" effort="1000" velocity="1000"/>
  </joint>
  <link name="link1"><inertial><origin xyz="0 0 -0.25"/><mass value="1.0"/>
    <inertia ixx="0.0212" iyy="0.0208333" izz="0.0005" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint2" type="revolute">
    <origin xyz="0 0 -0.5"/><parent link="link1"/><child link="link2"/><axis xyz="0 1 0"/>
    <limit lower="-6" upper="6" effort="1000" velocity="1000"/>
  </joint>
  <link name="link2"><inertial><origin xyz="0 0 -0.3"/><mass value="0.8"/>
    <inertia ixx="0.0150" iyy="0.0148" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.5"/><geometry><sphere radius="0.05"/></geometry></collision></link>
</robot>
"""
TIP = (0.0, 0.0, -0.5)  # m, sphere centre in link2


@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    path = tmp_path_factory.mktemp("contact") / "ball.urdf"
    path.write_text(BALL_URDF)
    return plants.Plant.from_urdf(
        path, name="ball", q0=[DROP_HEIGHT], collision="primitives", environment=Environment(ground=True)
    )


def arm_plant(tmp_path_factory, friction: float = MU):
    path = tmp_path_factory.mktemp("contact") / "arm2.urdf"
    path.write_text(ARM_URDF)
    tip_x = -0.5 * np.sin(Q0_ARM[0]) - 0.5 * np.sin(sum(Q0_ARM))  # a rotation q about y takes -z to -sin q x
    box = Box("table", position=(tip_x, 0.0, -0.05), size=(0.4, 0.4, 0.1))
    environment = Environment(ground=False, boxes=(box,), friction=friction)
    return plants.Plant.from_urdf(path, name="arm2", q0=list(Q0_ARM), collision="primitives", environment=environment)


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    return arm_plant(tmp_path_factory)


def drop(plant, dt: float = DT, duration: float = 1.5, tamper=None):
    """(q, qd) of shape (N + 1,) of the ball from rest at DROP_HEIGHT under zero torque, the engine's settings record
    and the normal force the collision result reports on the last step (N)."""
    sim = make_engine("dart", plant, EngineSettings(dt=dt))
    try:
        if tamper is not None:
            tamper(sim)
        steps = int(round(duration / dt))
        q, qd = np.zeros(steps + 1), np.zeros(steps + 1)
        sim.set_state(np.array([DROP_HEIGHT]), np.zeros(1))
        q[0] = DROP_HEIGHT
        for k in range(steps):
            sim.step(np.zeros(1))
            position, velocity = sim.get_state()
            q[k + 1], qd[k + 1] = position[0], velocity[0]
        reported = sum(abs(float(np.asarray(c.force)[2])) for c in sim.world.getLastCollisionResult().getContacts())
        return q, qd, sim.settings_record(), reported
    finally:
        sim.close()


def free_fall(dt: float, steps: int) -> np.ndarray:
    """Centre heights (steps + 1,) m of semi-implicit Euler free fall from rest at DROP_HEIGHT."""
    z, v = np.zeros(steps + 1), 0.0
    z[0] = DROP_HEIGHT
    for k in range(steps):
        v -= dt * G
        z[k + 1] = z[k] + dt * v
    return z


def test_dart_declares_contact():
    assert CAP_CONTACT in get_engine_class("dart").capabilities


def test_ball_drop_is_exact_where_physics_is(ball):
    q, qd, record, reported = drop(ball)
    free = free_fall(DT, len(q) - 1)
    crossing = int(np.argmax(free <= RADIUS))
    onset = int(np.argmax(np.abs(q - free) > 1e-12))
    assert abs(onset - crossing) <= 1, f"contact at step {onset}, free crossing at step {crossing}"
    assert np.max(np.abs(q[:onset] - free[:onset])) <= 1e-12
    tau_c = 1.0 * (qd[-1] - qd[-2]) / DT + 1.0 * G  # M (qd+ - qd)/dt + b - tau, M = 1 kg, b = m g, tau = 0
    assert abs(tau_c - G) <= 1e-4 * G, f"implied normal force {tau_c} N"
    assert abs(reported - G) <= 1e-4 * G, f"DART reports {reported} N"
    contact = record["contact"]
    assert contact["lcp_solver"] == "PgsBoxedLcpSolver" and contact["secondary_lcp_solver"] is None
    assert contact["deactivation_enabled"] is False and contact["friction"]["pair"] == MU
    assert contact["robot_shapes"] == ["ball: SphereShape"]


def test_ball_drop_peak_penetration_against_dt(ball):
    coarse = RADIUS - np.min(drop(ball, DT, 0.5)[0])
    fine = RADIUS - np.min(drop(ball, DT / 4, 0.5)[0])
    # one step of detection overshoot: 1.81e-3 m and 6.95e-4 m (the notes' 1.8e-3 / 7.0e-4)
    np.testing.assert_allclose([coarse, fine], [1.80936e-3, 6.94699e-4], rtol=1e-3)


def test_penetration_is_corrected_at_the_capped_speed(ball):
    """DART's trap that cannot be switched off from Python: the penetration left by the impact is pushed out at
    PENETRATION_CORRECTION_SPEED (recorded), so the resting ball still rises at 1 mm/s a second after impact."""
    q, qd, record, _ = drop(ball)
    assert record["contact"]["penetration_correction_speed"] == 1e-3
    np.testing.assert_allclose(qd[-100:], 1e-3, rtol=1e-3)  # 1e-3 - 9.8e-8 m/s
    assert 0 < RADIUS - q[-1] < 1e-3


def test_sleeping_comes_back_when_deactivation_is_on(ball):
    """Trap: DART 6.20 puts a resting body to sleep: it freezes and the collision result reports 0 N."""

    def sleep_on(sim):
        options = sim.world.getDeactivationOptions()
        options.mEnabled = True
        sim.world.setDeactivationOptions(options)

    q, qd, _, reported = drop(ball, duration=4.0, tamper=sleep_on)
    assert reported == 0.0 and qd[-1] == 0.0, f"reported {reported} N, qd {qd[-1]}"
    assert abs(drop(ball, duration=4.0)[3] - G) <= 1e-4 * G


def tip_jacobians(reference, q) -> tuple[np.ndarray, np.ndarray]:
    """(x, z) rows (2, 2) of the sphere centre's Jacobian and of the material point at the bottom of the sphere."""
    centre = reference.point_jacobian("link2", q, TIP)
    rotation = reference.frame_placement("link2", q)[:3, :3]
    bottom = np.asarray(TIP) + rotation.T @ np.array([0.0, 0.0, -RADIUS])
    return centre[[0, 2]], reference.point_jacobian("link2", q, bottom)[[0, 2]]


def press(plant, preset: str = "rigid", hold: float = 1.0, ramp_rate: float = 0.0, tamper=None):
    """Press with tau = g(q) - J^T (r PRESS, PRESS) (J: the x row of the material point at the bottom of the
    sphere, the z row of its centre), r = 0 for ``hold`` s then ramped at ``ramp_rate`` /s up to
    1.2 mu. Returns (the contact force J^-T tau_c (2,) N on the last step of the hold, the ratio r at which the
    tip first slips or None)."""
    reference, mu = plant.reference(), plant.environment.friction
    sim = make_engine("dart", plant, EngineSettings(dt=DT, contact_preset=preset))
    try:
        if tamper is not None:
            tamper(sim)
        sim.set_state(np.array(Q0_ARM), np.zeros(2))
        steps = int(round((hold + (1.2 * mu / ramp_rate if ramp_rate else 0.0)) / DT))
        force = None
        for k in range(steps):
            ratio = max(0.0, (k * DT - hold) * ramp_rate)
            q, qd = sim.get_state()
            centre, bottom = tip_jacobians(reference, q)
            at_contact = np.vstack([bottom[0], centre[1]])  # the lateral force acts at the contact point
            tau = reference.gravity(q) - at_contact.T @ np.array([ratio * PRESS, PRESS])
            sim.step(tau)
            q1, qd1 = sim.get_state()
            if k == int(round(hold / DT)) - 1:
                tau_c = reference.mass_matrix(q) @ ((qd1 - qd) / DT) + reference.bias(q, qd) - tau
                force = np.linalg.solve(centre.T, tau_c)
            if ratio > 0 and abs((tip_jacobians(reference, q1)[1] @ qd1)[0]) > SLIP_SPEED:
                return force, ratio
        return force, None
    finally:
        sim.close()


def test_arm_press_force_equals_statics(arm):
    force, _ = press(arm)
    np.testing.assert_allclose(force, [0.0, PRESS], atol=1e-3)


def test_slip_onset_is_the_friction_limit(arm):
    _, ratio = press(arm, hold=0.5, ramp_rate=0.5)
    assert ratio is not None and 0.98 <= ratio / MU <= 1.06, f"slip at r = {ratio} ({ratio / MU:.3f} mu)"


def test_dantzig_under_enforces_friction(arm):
    """Trap: DART's default boxed-LCP solver (Dantzig, preset "default") lets the arm slip at 0.77 mu."""
    _, ratio = press(arm, preset="default", hold=0.5, ramp_rate=0.5)
    assert ratio is not None and ratio / MU < 0.9, f"slip at {ratio / MU:.3f} mu"


def test_friction_combines_as_the_min(arm):
    """Trap: DART gives a pair the MIN of both shapes' coefficients (and the loader gives every robot shape 1.0), so
    both shapes get mu; with the robot's shapes put back to another value the pair follows the smaller one."""

    def robot_at(value):
        def tamper(sim):
            for i in range(sim.skeleton.getNumBodyNodes()):
                for node in sim.skeleton.getBodyNode(i).getShapeNodes():
                    node.getDynamicsAspect().setFrictionCoeff(value)

        return tamper

    _, lower = press(arm, hold=0.5, ramp_rate=0.5, tamper=robot_at(0.3))
    assert 0.98 <= lower / 0.3 <= 1.07, f"robot 0.3, box {MU}: slip at r = {lower} (min 0.3, product 0.15)"
    _, higher = press(arm, hold=0.5, ramp_rate=0.5, tamper=robot_at(1.0))
    assert 0.98 <= higher / MU <= 1.06, f"robot 1.0 (loader default), box {MU}: slip at r = {higher}"


def test_empty_environment_changes_nothing(tmp_path):
    path = tmp_path / "ball.urdf"
    path.write_text(BALL_URDF)
    bare = plants.Plant.from_urdf(path, name="ball", q0=[DROP_HEIGHT])
    shaped = plants.Plant.from_urdf(path, name="ball", q0=[DROP_HEIGHT], collision="primitives")
    runs = [drop(plant, duration=0.5) for plant in (bare, shaped)]
    for q, _, record, _ in runs:
        assert "contact" not in record
        np.testing.assert_array_equal(q, free_fall(DT, len(q) - 1))
    assert runs[0][2]["neutralised_defaults"] == runs[1][2]["neutralised_defaults"]
