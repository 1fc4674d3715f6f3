"""Contact with the environment on Drake (issue 21, slice 2): a ball dropped on the ground, a 2-link arm pressing
its sphere tip on a box, and the stick/slip friction ramp, all measured engine-free.

The contact force is the implied generalized constraint torque tau_c = M(q_k) (qd_{k+1} - qd_k) / dt + b(q_k, qd_k)
- tau_k (Pinocchio; exact for the semi-implicit Euler step), mapped to the contact point by J^-T for the arm (J the
x and z rows of the Jacobian of the sphere's lowest point, the contact point: the sphere centre's Jacobian would
leave out the -R omega_y the tip's rotation adds to the contact point's x velocity). Each Drake trap has a probe test
that switches its neutralisation off and sees the measured difference return.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pydrake")

import contact_runs  # noqa: E402  (tests/engines)
from contact_runs import PRESS_DURATION, PRESS_FORCE, G, free_fall, tip_kinematics  # noqa: E402
from pydrake.geometry import SceneGraphConfig  # noqa: E402
from pydrake.multibody.plant import ContactModel  # noqa: E402

import plants  # noqa: E402
from harness.engines import EngineSettings, UnsupportedFeatureError, drake_contact, make_engine  # noqa: E402
from harness.verdict.contact import implied_limit_torque  # noqa: E402

pytestmark = pytest.mark.engines

DT = 1e-3  # s
FINE_DT = DT / 4
RADIUS = 0.05  # m
MU = 0.5

BALL_MASS = 1.0  # kg


@pytest.fixture(scope="module")
def scene():
    """The built-in contact plants, and ball_drop without its environment (with and without its sphere)."""
    ball = plants.get("ball_drop")
    return {
        "ball": ball,
        "ball_free": plants.Plant.from_urdf(ball.urdf, name="ball_free", q0=ball.q0),
        "ball_shapes_only": plants.Plant.from_urdf(ball.urdf, name="ball_shapes", q0=ball.q0, collision="primitives"),
        "arm": plants.get("arm2_press"),
    }


def _engine(plant, dt=DT, preset="rigid", **settings):
    return make_engine("drake", plant, EngineSettings(dt=dt, contact_preset=preset, **settings))


def drop(plant, dt=DT, preset="rigid"):
    return contact_runs.drop(_engine(plant, dt, preset), plant, dt)


def press(plant, dt=DT, ramp=False, ratio_max=1.0):
    return contact_runs.press(_engine(plant, dt), plant, dt, ramp=ramp, ratio_max=ratio_max)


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
    assert abs(qd[-1]) < 1e-4


def test_ball_drop_peak_penetration_and_rebound(scene):
    """Peak penetration 1.82e-3 / 7.08e-4 m at 1 / 0.25 ms (within 5 %); the rebound, a band, is under 1 %."""
    for dt, peak in ((DT, 1.82e-3), (FINE_DT, 7.08e-4)):
        q, qd = drop(scene["ball"], dt)
        assert RADIUS - q.min() == pytest.approx(peak, rel=0.05)
        impact = -qd[int(np.argmin(q)) - 50 : int(np.argmin(q))].min()  # the fastest fall, just before the peak
        assert qd[int(np.argmin(q)) :].max() < 0.01 * impact


def test_presets_are_the_same(scene):
    """ "rigid" and "default" both set Drake's default point stiffness: the same trajectory bit for bit."""
    rigid, default = drop(scene["ball"], preset="rigid"), drop(scene["ball"], preset="default")
    assert all(np.array_equal(a, b) for a, b in zip(rigid, default))


# -- 2. arm press
def test_arm_press_contact_force_equals_statics(scene):
    force, penetration, _ = press(scene["arm"])
    assert np.max(np.abs(force - (0.0, PRESS_FORCE))) <= 1e-3, force
    assert penetration == pytest.approx(7.97e-5, rel=0.05)


# -- 3. stick / slip
def test_arm_slip_onset_at_mu(scene):
    *_, slip = press(scene["arm"], ramp=True)
    assert slip is not None and 0.98 <= slip / MU <= 1.06, slip


# -- records, refusals and contact-free plants
def test_settings_record_contact(scene):
    engine = _engine(scene["ball"])
    try:
        record = engine.settings_record()
        contact = record["contact"]
        assert contact["environment"] == scene["ball"].environment.describe()
        assert contact["contact_model"] == "kPoint" and contact["discrete_contact_approximation"] == "kSap"
        assert contact["drake_default_contact_model"] == "kHydroelasticWithFallback"
        roles = {g["role"]: g for g in contact["geometries"]}
        assert set(roles) == {"robot", "environment"}
        for geometry in roles.values():
            assert geometry["friction"] == [MU, MU]
            assert geometry["point_stiffness"] == drake_contact.POINT_STIFFNESS
        assert roles["robot"]["body"] == "ball" and roles["environment"]["shape"] == "HalfSpace"
        assert contact["pair_friction"] == MU
        assert contact["drake_warnings"] == [drake_contact.HALFSPACE_WARNING] and contact["drake_messages"] == []
        assert any("no self-collision" in line for line in record["neutralised_defaults"])
        assert not any("no SceneGraph" in line for line in record["neutralised_defaults"])
    finally:
        engine.close()


@pytest.mark.parametrize(
    "settings, words",
    [({"integrator": "rk3"}, "integrator 'rk3'"), ({"options": {"drake_discrete_approximation": "tamsi"}}, "'tamsi'")],
)
def test_contact_refused_off_discrete_sap(scene, settings, words):
    with pytest.raises(UnsupportedFeatureError, match=words):
        _engine(scene["ball"], **settings)


def test_audit_ignores_contact(scene):
    """forward_dynamics is the tree model's even in contact (the tip touches the box at q0)."""
    plant = scene["arm"]
    engine = _engine(plant)
    try:
        q, tau = np.array(plant.q0, dtype=float), np.array([3.0, -2.0])
        expected = plant.reference().forward_dynamics(q, np.zeros(2), tau)
        assert np.allclose(engine.forward_dynamics(q, np.zeros(2), tau), expected, rtol=1e-9, atol=1e-9)
        assert np.allclose(engine.mass_matrix(q), plant.reference().mass_matrix(q), rtol=1e-9, atol=1e-12)
    finally:
        engine.close()


def test_empty_environment_changes_nothing(scene):
    """ball_drop without an environment, keeping its collision sphere or not, steps as the contact-free plant: free
    fall through the ground, no SceneGraph."""
    free, kept = scene["ball_free"], scene["ball_shapes_only"]
    assert kept.environment.empty
    runs = [drop(plant) for plant in (free, kept)]
    assert all(np.array_equal(a, b) for a, b in zip(*runs))
    q, _ = runs[0]
    assert np.array_equal(q, free_fall(float(free.q0[0]), DT, len(q) - 1)[0])
    engine = _engine(kept)
    try:
        record = engine.settings_record()
        assert "contact" not in record and engine._scene is None
        assert any("no SceneGraph" in line for line in record["neutralised_defaults"])
    finally:
        engine.close()


# -- probes: each trap comes back with its neutralisation off
def test_probe_parser_friction(scene, monkeypatch):
    """The URDF parser gives the tip CoulombFriction(1, 1): left there, the pair's 2 mu 1 / (mu + 1) = 0.667 makes the
    tip slip at about 1.33 x the slip ratio with the friction replaced."""
    *_, slip = press(scene["arm"], ramp=True)
    monkeypatch.setattr(drake_contact, "REPLACE_PARSER_FRICTION", False)
    engine = _engine(scene["arm"])
    robot = [g for g in engine.settings_record()["contact"]["geometries"] if g["role"] == "robot"]
    engine.close()
    assert robot[0]["friction"] == list(drake_contact.PARSER_FRICTION)
    *_, slip_parser = press(scene["arm"], ramp=True, ratio_max=1.5)
    expected = drake_contact.pair_friction(MU, drake_contact.PARSER_FRICTION[0]) / MU
    assert slip_parser / slip == pytest.approx(expected, rel=0.03), (slip, slip_parser)


def test_probe_hydroelastic_default(scene, monkeypatch):
    """Drake's default contact model is hydroelastic with fallback: shapes with hydroelastic properties (here every
    shape, through the SceneGraph's default compliance) then touch hydroelastically, and the pressing tip sinks
    1.86e-3 m instead of 7.97e-5 m; the point contact set explicitly gives the same press bit for bit."""
    point_force, point_penetration, _ = press(scene["arm"])
    compliant = SceneGraphConfig()
    compliant.default_proximity_properties.compliance_type = "compliant"
    monkeypatch.setattr(drake_contact, "SCENE_GRAPH_CONFIG", compliant)
    force, penetration, _ = press(scene["arm"])
    assert np.array_equal(force, point_force) and penetration == point_penetration
    monkeypatch.setattr(drake_contact, "CONTACT_MODEL", ContactModel.kHydroelasticWithFallback)
    engine = _engine(scene["arm"])
    assert engine.settings_record()["contact"]["contact_model"] == "kHydroelasticWithFallback"
    engine.close()
    _, penetration, _ = press(scene["arm"])
    assert penetration > 10 * point_penetration, penetration


# -- hydroelastic contact (option drake_contact_model)
HYDROELASTIC = {"drake_contact_model": "hydroelastic"}


def test_hydroelastic_option_is_recorded(scene):
    """drake_contact_model = "hydroelastic": the plant's model, the robot shapes compliant at the stated modulus and
    resolution hint, the environment rigid, all in the record and the neutralised lines; point contact records
    none of it."""
    options = {**HYDROELASTIC, "drake_hydroelastic_modulus": 2e7, "drake_hydroelastic_resolution_hint": 0.02}
    engine = _engine(scene["arm"], options=options)
    try:
        record = engine.settings_record()
        contact = record["contact"]
        assert contact["contact_model"] == "kHydroelasticWithFallback"
        hydro = contact["hydroelastic"]
        assert hydro["hydroelastic_modulus"] == 2e7 and hydro["resolution_hint"] == 0.02
        assert "compliant" in hydro["robot"] and "rigid" in hydro["environment"]
        assert "relaxation_time" in hydro["dissipation"]
        assert record["settings"]["options"]["drake_contact_model"] == "hydroelastic"
        assert any("hydroelastic contact" in line and "2e+07 Pa" in line for line in record["neutralised_defaults"])
    finally:
        engine.close()
    engine = _engine(scene["arm"])
    try:
        record = engine.settings_record()
        assert record["contact"]["contact_model"] == "kPoint" and "hydroelastic" not in record["contact"]
        assert not any("hydroelastic contact" in line for line in record["neutralised_defaults"])
    finally:
        engine.close()


@pytest.mark.parametrize(
    "options, words",
    [
        ({"drake_contact_model": "soft"}, "drake_contact_model = 'soft' must be one of 'point', 'hydroelastic'"),
        ({"drake_contact_model": ["point"]}, "drake_contact_model"),
        ({"drake_hydroelastic_modulus": 0.0}, "drake_hydroelastic_modulus = 0.0 must be a number in"),
        ({"drake_hydroelastic_resolution_hint": -0.01}, "drake_hydroelastic_resolution_hint"),
        # an infinite modulus is no compliant shape, an infinite hint no mesh edge: refused, not run
        (
            {"drake_hydroelastic_modulus": float("inf")},
            r"engine 'drake': drake_hydroelastic_modulus = inf must be a number in \(0, inf\) \(Pa: ",
        ),
        (
            {"drake_hydroelastic_resolution_hint": float("inf")},
            r"engine 'drake': drake_hydroelastic_resolution_hint = inf must be a number in \(0, inf\) \(m: ",
        ),
    ],
)
def test_hydroelastic_bad_values_are_refused(scene, options, words):
    from harness.engines import EngineSettingsError

    with pytest.raises(EngineSettingsError, match=words) as raised:
        _engine(scene["arm"], options=options)
    assert "\n" not in str(raised.value)


def _pressed_report(plant, options):
    """The engine's own contact report and the implied force J^-T tau_c (2,) N at the end of the press."""
    reference = plant.reference()
    engine = _engine(plant, options=options)
    try:
        q, qd = np.array(plant.q0, dtype=float), np.zeros(2)
        engine.set_state(q, qd)
        for _ in range(round(PRESS_DURATION / DT)):
            _, jac = tip_kinematics(plant, q)
            tau = reference.gravity(q) - jac.T @ np.array([0.0, PRESS_FORCE])
            engine.step(tau)
            report = engine.contact_report()
            q_next, qd_next = engine.get_state()
            tau_c = implied_limit_torque(reference, np.array([q, q_next]), np.array([qd, qd_next]), [tau, tau], DT)
            q, qd = q_next, qd_next
        return report, np.linalg.solve(jac.T, tau_c[0])
    finally:
        engine.close()


def test_hydroelastic_press_force_within_1e_2_of_statics(scene):
    """The press (10 N at once) with hydroelastic contact: ContactResults' contact surface reports (0.00699, 9.99556) N
    against statics (0, 10) N, within 1e-2 N and not within point contact's 1e-3 N; the tip sinks 0.89 mm (point contact
    7.97e-5 m); the implied force stays within 1e-3 N."""
    report, implied = _pressed_report(scene["arm"], HYDROELASTIC)
    force = np.array([report["contact_force_x"], report["contact_force_z"]])
    error = np.max(np.abs(force - (0.0, PRESS_FORCE)))
    assert 1e-3 < error <= 1e-2, force
    assert force == pytest.approx([0.006988, 9.995561], abs=1e-5)
    assert np.max(np.abs(implied - (0.0, PRESS_FORCE))) <= 1e-3, implied
    assert report["contact_count"] == 1.0 and report["contact_penetration"] == pytest.approx(8.86e-4, rel=0.02)
    point_report, _ = _pressed_report(scene["arm"], {})
    assert point_report["contact_penetration"] == pytest.approx(7.97e-5, rel=0.05)
