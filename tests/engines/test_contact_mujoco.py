"""Contact with the environment on MuJoCo (issue 21, slice 2): a ball dropped on the ground, a 2-link arm pressing
its sphere tip on a box, and the stick/slip friction ramp, all measured engine-free.

The contact force is the implied generalized constraint torque tau_c = M(q_k) (qd_{k+1} - qd_k) / dt + b(q_k, qd_k)
- tau_k (Pinocchio; exact for the semi-implicit Euler step), mapped to the contact point by J^-T for the arm (J the
x and z rows of the Jacobian of the sphere's lowest point). Each MuJoCo trap has a probe test that switches its
neutralisation off and sees the measured difference return.
"""

from __future__ import annotations

from pathlib import Path

import contact_runs  # tests/engines
import mujoco
import numpy as np
import pytest
from contact_runs import PRESS_FORCE, G, free_fall

import plants
from harness.engines import EngineSettings, make_engine, mujoco_contact
from harness.verdict.contact import implied_limit_torque

pytestmark = pytest.mark.engines

DT = 1e-3  # s
FINE_DT = DT / 4
RADIUS = 0.05  # m
MU = 0.5

BALL_MASS = 1.0  # kg
#: the built-in ball_drop with a sphere on its base, under the ball's path: only self-collision stops the ball on it
BASE_SPHERE_Z = 0.25  # m


def _ball_on_base(folder):
    """ball_drop's URDF with a sphere of RADIUS on its base link at height BASE_SPHERE_Z under the ball, on the same
    ground."""
    ball = plants.get("ball_drop")
    text = Path(ball.urdf).read_text()
    x, y, _ = ball.reference().point_position("ball", np.zeros(1)).tolist()  # the sphere's path: z = q
    base_sphere = (
        f'<collision><origin xyz="{x!r} {y!r} {BASE_SPHERE_Z}"/>'
        f'<geometry><sphere radius="{RADIUS}"/></geometry></collision>'
    )
    head, sep, tail = text.partition("</inertial>")  # the base link's inertial comes first
    path = folder / "ball_on_base.urdf"
    path.write_text(head + sep + base_sphere + tail)
    return plants.Plant.from_urdf(
        path, name="ball_on_base", q0=ball.q0, collision="primitives", environment=ball.environment
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The built-in contact plants, ball_drop without its environment, and :func:`_ball_on_base`."""
    ball = plants.get("ball_drop")
    return {
        "ball": ball,
        "ball_free": plants.Plant.from_urdf(ball.urdf, name="ball_free", q0=ball.q0),
        "ball_shapes_only": plants.Plant.from_urdf(ball.urdf, name="ball_shapes", q0=ball.q0, collision="primitives"),
        "ball_on_base": _ball_on_base(tmp_path_factory.mktemp("contact_mujoco")),
        "arm": plants.get("arm2_press"),
    }


def _engine(plant, dt=DT, preset="rigid"):
    return make_engine("mujoco", plant, EngineSettings(dt=dt, contact_preset=preset))


def drop(plant, dt=DT, preset="rigid", edit=None):
    return contact_runs.drop(_engine(plant, dt, preset), plant, dt, edit=edit)


def press(plant, dt=DT, ramp=False, edit=None, ratio_max=1.0):
    """The contact force at the end of the press and the slip ratio (contact_runs.press without the penetration)."""
    force, _, slip = contact_runs.press(_engine(plant, dt), plant, dt, ramp=ramp, ratio_max=ratio_max, edit=edit)
    return force, slip


# -- 1. ball drop
def test_ball_drop_free_fall_onset_and_resting_force(scene):
    """Free fall to <= 1e-12 m before contact, contact within 1 step of the free crossing, resting force m g."""
    q, qd = drop(scene["ball"])
    steps = len(q) - 1
    zf, _ = free_fall(float(scene["ball"].q0[0]), DT, steps)
    crossing = int(np.flatnonzero(zf <= RADIUS)[0])  # first tick at or below contact
    onset = int(np.flatnonzero(np.abs(q - zf) > 1e-12)[0])
    assert np.max(np.abs(q[:onset] - zf[:onset])) <= 1e-12
    assert abs(onset - crossing) <= 1, (onset, crossing)
    reference = scene["ball"].reference()
    tail = slice(steps - 100, steps + 1)
    tau_c = implied_limit_torque(reference, q[tail, None], qd[tail, None], np.zeros((101, 1)), DT)
    resting = float(np.mean(tau_c))
    assert abs(resting - BALL_MASS * G) <= 1e-4 * BALL_MASS * G, resting
    assert abs(qd[-1]) < 1e-6


@pytest.mark.parametrize("preset, coarse_peak, fine_peak", [("rigid", 1.8e-3, 7.0e-4), ("default", 2.0e-2, 2.1e-2)])
def test_ball_drop_peak_penetration(scene, preset, coarse_peak, fine_peak):
    """Peak penetration at 1 ms and 0.25 ms as measured (within 10 %): rigid shrinks with dt, default does not."""
    peaks = [RADIUS - drop(scene["ball"], dt, preset)[0].min() for dt in (DT, FINE_DT)]
    assert peaks == pytest.approx([coarse_peak, fine_peak], rel=0.1)


# -- 2. arm press
def test_arm_press_contact_force_equals_statics(scene):
    force, _ = press(scene["arm"])
    assert np.max(np.abs(force - (0.0, PRESS_FORCE))) <= 1e-3, force


# -- 3. stick / slip
def test_arm_slip_onset_at_mu(scene):
    _, slip = press(scene["arm"], ramp=True)
    assert slip is not None and 0.98 <= slip / MU <= 1.06, slip


# -- records and contact-free plants
def test_settings_record_contact(scene):
    engine = _engine(scene["arm"])
    try:
        contact = engine.settings_record()["contact"]
        assert contact["environment"] == scene["arm"].environment.describe()
        roles = {g["role"]: g for g in contact["geoms"]}
        for geom in roles.values():
            assert geom["friction"] == [MU, 0.0, 0.0] and geom["condim"] == 3
            assert geom["solref"] == pytest.approx(list(mujoco_contact.rigid_solref(DT)))
            assert geom["solimp"] == list(mujoco_contact.RIGID_SOLIMP)
        assert (roles["robot"]["contype"], roles["robot"]["conaffinity"]) == mujoco_contact.ROBOT_FILTER
        assert (roles["environment"]["contype"], roles["environment"]["conaffinity"]) == (
            mujoco_contact.ENVIRONMENT_FILTER
        )
        assert not engine.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        assert any("no self-collision" in line for line in engine.neutralised)
    finally:
        engine.close()


def test_audit_ignores_contact(scene):
    """forward_dynamics is the tree model's even in contact (the tip touches the box at q0)."""
    plant = scene["arm"]
    engine = _engine(plant)
    try:
        q, tau = np.array(plant.q0, dtype=float), np.array([3.0, -2.0])
        expected = plant.reference().forward_dynamics(q, np.zeros(2), tau)
        assert np.allclose(engine.forward_dynamics(q, np.zeros(2), tau), expected, rtol=1e-9, atol=1e-9)
    finally:
        engine.close()


def test_empty_environment_changes_nothing(scene):
    """ball_drop without an environment, keeping its collision sphere or not, steps as the contact-free plant."""
    free = scene["ball_free"]
    kept = scene["ball_shapes_only"]
    assert kept.environment.empty
    runs = [drop(plant) for plant in (free, kept)]
    assert all(np.array_equal(a, b) for a, b in zip(*runs))
    q, _ = runs[0]
    assert np.array_equal(q, free_fall(float(free.q0[0]), DT, len(q) - 1)[0])
    record = _engine(free).settings_record()
    assert "contact" not in record
    assert any("mjDSBL_CONTACT set" in line for line in record["neutralised_defaults"])


# -- probes: each trap comes back with its neutralisation off
def test_probe_self_collision(scene, monkeypatch):
    """MuJoCo's default contype = conaffinity = 1 stops the ball on the base's own sphere."""
    q, _ = drop(scene["ball_on_base"])
    assert q[-1] == pytest.approx(RADIUS, abs=1e-6)
    monkeypatch.setattr(mujoco_contact, "ROBOT_FILTER", (1, 1))
    q, _ = drop(scene["ball_on_base"])
    assert q[-1] == pytest.approx(BASE_SPHERE_Z + 2 * RADIUS, abs=1e-3)


def test_probe_friction_combination(scene):
    """MuJoCo takes the max of both geoms' friction: the box left at MuJoCo's default 1 doubles the slip ratio."""

    def default_box_friction(engine):
        m = engine.model
        (table,) = scene["arm"].environment.boxes
        box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{mujoco_contact.GEOM_PREFIX}box_{table.name}")
        m.geom_friction[box] = mujoco_contact.MUJOCO_DEFAULTS["friction"]

    _, slip = press(scene["arm"], ramp=True, edit=default_box_friction, ratio_max=1.5)
    assert slip is not None and 1.9 <= slip / MU <= 2.1, slip


def test_probe_solref_clamp(scene):
    """A time constant below 2 dt is silently clamped to 2 dt (the rigid preset asks for 2 dt exactly); with
    mjDSBL_REFSAFE the tighter value acts (solref (dt, 1) throws the ball up to 1.25 m by 1.5 s)."""

    def solref(tau, refsafe_off=False):
        def edit(engine):
            engine.model.geom_solref[:] = (tau, 1.0)
            if refsafe_off:
                engine.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_REFSAFE)

        return edit

    rigid, _ = drop(scene["ball"])
    clamped, _ = drop(scene["ball"], edit=solref(DT))
    unclamped, _ = drop(scene["ball"], edit=solref(DT, refsafe_off=True))
    assert np.array_equal(rigid, clamped)
    assert not np.array_equal(rigid, unclamped)


def test_probe_inertia_from_geom():
    """A link without <inertial> gets its collision sphere's mass (1000 kg/m^3) unless inertiafromgeom is false."""
    urdf = f"""<robot name="probe"><link name="base"><inertial><mass value="1"/>
      <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="fixed" type="fixed"><parent link="base"/><child link="bare"/></joint>
      <link name="bare"><collision><geometry><sphere radius="{RADIUS}"/></geometry></collision></link></robot>"""
    head, sep, tail = urdf.partition(">")
    masses = []
    for compiler in (mujoco_contact.COMPILER, mujoco_contact.CONTACT_COMPILER):
        model = mujoco.MjSpec.from_string(head + sep + compiler + tail).compile()
        masses.append(float(model.body("bare").mass[0]))
    assert masses[0] == pytest.approx(1000 * 4 / 3 * np.pi * RADIUS**3)
    assert masses[1] == 0.0
