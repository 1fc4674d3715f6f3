"""Every engine default that would make the engines disagree stays neutralised.

One test per default. Where the default is only visible through the dynamics, the test also switches the
default back on in a scratch engine and checks that its probe then fails (``PROBE_MIN_EFFECT``): a probe
that cannot see the default would guard nothing. The per-engine sections read engine internals
(``engine.client``, ``engine.model``, ``engine.skeleton``...) on purpose: these are that engine's traps.
The last section holds the engine-independent contract, parametrised over every registered engine.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from harness.engines import (
    EngineSettings,
    PhysicsError,
    UnknownEngineError,
    UnsupportedFeatureError,
    get_engine_class,
    make_engine,
)
from plants.urdf import read_urdf

pytestmark = pytest.mark.engines

Q = np.array([0.5, -0.3, 0.8])  # rad: a non-equilibrium pose of pendulum3
QD = np.array([2.0, -3.0, 4.0])  # rad/s


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path, monkeypatch):
    # MuJoCo appends its warnings (NaN, divergence) to MUJOCO_LOG.TXT in the working directory
    monkeypatch.chdir(tmp_path)


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def one_step_qdd(engine, q, qd, tau) -> np.ndarray:
    """(q'+ - q') / dt of one engine step from (q, q') with tau: q'' for semi-implicit Euler."""
    engine.set_state(q, qd)
    engine.step(np.asarray(tau, dtype=float))
    return (engine.get_state()[1] - np.asarray(qd)) / engine.settings.dt


def one_step_err(engine, q, qd, tau) -> float:
    ref = engine.plant.reference()
    return rel(one_step_qdd(engine, q, qd, tau), ref.forward_dynamics(q, qd, tau))


def engine_urdf_inertials(plant):
    return read_urdf(plant.prepared.engine_path).links


# ------------------------------------------------------------------------------------------------------
# PyBullet


@pytest.fixture
def pybullet():
    return pytest.importorskip("pybullet")


def test_pybullet_link_damping_off(make, pybullet, tol):
    engine = make("pybullet", "pendulum3")
    assert one_step_err(engine, Q, QD, np.zeros(3)) <= tol.ONE_STEP_QDD_REL
    # getDynamicsInfo does not report link damping, so probe it: PyBullet's default 0.04 must show
    for link in range(-1, engine.n):
        pybullet.changeDynamics(
            engine.body, link, linearDamping=0.04, angularDamping=0.04, physicsClientId=engine.client
        )
    assert one_step_err(engine, Q, QD, np.zeros(3)) > tol.PROBE_MIN_EFFECT


def test_pybullet_velocity_motors_off(make, pybullet, tol):
    engine = make("pybullet", "pendulum3")
    rest = np.zeros(3)
    assert one_step_err(engine, Q, rest, np.zeros(3)) <= tol.ONE_STEP_QDD_REL
    # the default: a velocity motor with target 0 and PyBullet's default maximum force on every joint
    pybullet.setJointMotorControlArray(
        engine.body,
        engine.joint_index,
        pybullet.VELOCITY_CONTROL,
        targetVelocities=[0.0] * 3,
        physicsClientId=engine.client,
    )
    assert one_step_err(engine, Q, rest, np.zeros(3)) > tol.PROBE_MIN_EFFECT


def test_pybullet_inertia_from_file(make, pybullet, tol):
    plant = plants.get("pendulum3")
    engine = make("pybullet", plant)
    links = engine_urdf_inertials(plant)
    for index in range(pybullet.getNumJoints(engine.body, physicsClientId=engine.client)):
        name = pybullet.getJointInfo(engine.body, index, physicsClientId=engine.client)[12].decode()
        info = pybullet.getDynamicsInfo(engine.body, index, physicsClientId=engine.client)
        assert info[0] == pytest.approx(links[name].mass, rel=tol.READBACK_REL)
        moments = np.sort(np.linalg.eigvalsh(links[name].inertia))
        assert np.allclose(np.sort(info[2]), moments, rtol=tol.READBACK_REL, atol=0), name
    ref = plant.reference()
    assert rel(engine.mass_matrix(Q), ref.mass_matrix(Q)) <= tol.AUDIT_MASS_REL
    # the default (no URDF_USE_INERTIA_FROM_FILE) recomputes inertia from the (absent) collision shapes
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(plant.prepared.engine_path), useFixedBase=True, physicsClientId=client)
        default_m = np.array(pybullet.calculateMassMatrix(body, Q.tolist(), physicsClientId=client))
    finally:
        pybullet.disconnect(physicsClientId=client)
    assert rel(default_m, ref.mass_matrix(Q)) > tol.PROBE_MIN_EFFECT


def test_pybullet_gravity_set(make, pybullet):
    engine = make("pybullet", "pendulum1")
    params = pybullet.getPhysicsEngineParameters(physicsClientId=engine.client)
    assert (params["gravityAccelerationX"], params["gravityAccelerationY"], params["gravityAccelerationZ"]) == (
        0.0,
        0.0,
        -9.81,
    )
    moon = make("pybullet", "pendulum1", EngineSettings(gravity=(0.1, -0.2, -1.62)))
    params = pybullet.getPhysicsEngineParameters(physicsClientId=moon.client)
    assert (
        params["gravityAccelerationX"],
        params["gravityAccelerationY"],
        params["gravityAccelerationZ"],
    ) == pytest.approx((0.1, -0.2, -1.62), rel=1e-15)


def test_pybullet_time_step_set(make, pybullet):
    engine = make("pybullet", "pendulum1", EngineSettings(dt=5e-4))
    params = pybullet.getPhysicsEngineParameters(physicsClientId=engine.client)
    assert params["fixedTimeStep"] == 5e-4  # PyBullet default 1/240 s
    assert params["numSubSteps"] == 0


def test_pybullet_joint_speed_not_clamped(make, pybullet, tol):
    engine = make("pybullet", "pendulum3")
    qd = np.array([150.0, 0.0, 0.0])  # rad/s, above PyBullet's default clamp of 100 rad/s
    engine.set_state(Q, qd)
    engine.step(np.zeros(3))
    _, qd_next = engine.get_state()
    _, qd_ref = engine.plant.reference().step_euler(Q, qd, np.zeros(3), engine.settings.dt)
    assert abs(qd_next[0]) > 100.0
    assert rel(qd_next, qd_ref) <= tol.ONE_STEP_QDD_REL


# ------------------------------------------------------------------------------------------------------
# MuJoCo


@pytest.fixture
def mujoco():
    return pytest.importorskip("mujoco")


def test_mujoco_autoreset_disabled(make, mujoco):
    engine = make("mujoco", "pendulum3")
    assert engine.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    engine.set_state(Q, QD)
    engine.data.qvel[0] = np.nan  # a bad state from inside (a NaN torque is refused before MuJoCo sees it)
    with pytest.raises(PhysicsError, match="mujoco"):
        engine.step(np.zeros(3))
    q, qd = engine.get_state()
    # the diverged state is kept for inspection; an autoreset would have put back finite default values
    assert not np.all(np.isfinite(np.concatenate([q, qd])))
    # probe: with MuJoCo's default (autoreset on) the state silently goes back to a finite pose
    scratch = make("mujoco", "pendulum3")
    scratch.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    scratch.set_state(Q, QD)
    scratch.data.qvel[0] = np.nan
    with pytest.raises(PhysicsError):
        scratch.step(np.zeros(3))
    assert np.all(np.isfinite(np.concatenate(scratch.get_state())))


def test_mujoco_contact_disabled(make, mujoco):
    engine = make("mujoco", "arm4")
    assert engine.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


def test_mujoco_time_step_and_integrator(make, mujoco):
    engine = make("mujoco", "pendulum1", EngineSettings(dt=5e-4))
    assert engine.model.opt.timestep == 5e-4  # MuJoCo default 2 ms
    assert engine.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_mujoco_no_armature_damping_friction_stiffness(make, mujoco, tol):
    # arm4's URDF has damping 0.05 on shoulder_pitch: it must not reach MuJoCo (the harness applies it)
    engine = make("mujoco", "arm4")
    m = engine.model
    for field in ("dof_armature", "dof_damping", "dof_frictionloss", "jnt_stiffness"):
        assert np.all(getattr(m, field) == 0), field
    assert m.nu == 0  # no actuators: their ctrlrange would clamp torques to the URDF effort
    # probe: armature 0.01 (a common MuJoCo setting) shows in M(q)
    scratch = make("mujoco", "pendulum3")
    ref = scratch.plant.reference()
    assert rel(scratch.mass_matrix(Q), ref.mass_matrix(Q)) <= tol.AUDIT_MASS_REL
    scratch.model.dof_armature[:] = 0.01
    assert rel(scratch.mass_matrix(Q), ref.mass_matrix(Q)) > tol.PROBE_MIN_EFFECT


# ------------------------------------------------------------------------------------------------------
# DART


def test_dart_root_welded(make):
    engine = make("dart", "arm4")
    assert engine.skeleton.getRootJoint().getType() == "WeldJoint"  # DartLoader default: FreeJoint
    assert engine.skeleton.getNumDofs() == engine.n


def test_dart_limits_damping_friction_springs_off(make):
    engine = make("dart", "arm4")
    skel = engine.skeleton
    for name in engine.plant.joints:
        joint = skel.getJoint(name)
        assert not joint.areLimitsEnforced(), name
        assert joint.getDampingCoefficient(0) == 0.0, name  # the URDF's 0.05 is applied by the harness
        assert joint.getCoulombFriction(0) == 0.0, name
        assert joint.getSpringStiffness(0) == 0.0, name
        assert joint.getForceLowerLimit(0) == -np.inf and joint.getForceUpperLimit(0) == np.inf, name


@pytest.mark.parametrize("plant_name", ["pendulum3", "arm4"])
def test_dart_masses(make, plant_name, tol):
    """No link gets DART's 1 kg default: massless fixed frames are merged away, and the only extra mass is
    the 1 kg placeholder ``plants.urdf.prepare`` gives a massless root (welded, so it cannot act)."""
    plant = plants.get(plant_name)
    engine = make("dart", plant)
    skel = engine.skeleton
    original = read_urdf(plant.urdf).links
    root_placeholder = 1.0 if original[plant.prepared.root].mass == 0 else 0.0
    assert skel.getMass() == pytest.approx(
        sum(i.mass for i in original.values()) + root_placeholder, rel=tol.READBACK_REL
    )
    engine_links = engine_urdf_inertials(plant)
    bodies = {skel.getBodyNode(i).getName(): skel.getBodyNode(i) for i in range(skel.getNumBodyNodes())}
    assert set(bodies) == set(engine_links)
    for name, body in bodies.items():
        assert body.getMass() == pytest.approx(engine_links[name].mass, rel=tol.READBACK_REL), name
    for name, (host, _) in plant.prepared.frame_in_engine.items():
        if host != name:  # merged (e.g. pendulum 'tip', arm4 'sensor' and 'tool'): no body of its own
            assert skel.getBodyNode(name) is None, name


# ------------------------------------------------------------------------------------------------------
# Every engine


def test_torque_above_effort_not_clamped(make, engine_name, tol):
    # pendulum1's URDF effort is 50 N m: the harness applies limits itself, the engine must not
    engine = make(engine_name, "pendulum1")
    tau = np.array([200.0])
    q, qd = np.array([0.4]), np.array([0.3])
    qdd = one_step_qdd(engine, q, qd, tau)
    assert rel(qdd, engine.plant.reference().forward_dynamics(q, qd, tau)) <= tol.ONE_STEP_QDD_REL
    assert rel(qdd, engine.plant.reference().forward_dynamics(q, qd, [50.0])) > tol.PROBE_MIN_EFFECT


def test_position_limits_not_enforced(make, engine_name, tol):
    # pendulum1's URDF limits are +-3.14 rad; swing through them for 0.1 s
    engine = make(engine_name, "pendulum1")
    ref = engine.plant.reference()
    q, qd = np.array([3.0]), np.array([5.0])
    engine.set_state(q, qd)
    for _ in range(100):
        q, qd = ref.step_euler(q, qd, np.zeros(1), engine.settings.dt)
    engine.step(np.zeros(1), n_steps=100)
    q_engine, _ = engine.get_state()
    assert q_engine[0] > 3.4
    assert abs(q_engine[0] - q[0]) <= tol.FREE_SWING_PENDULUM3


def test_damping_applied_once_by_harness(make, engine_name, tol):
    # arm4: damping 0.05 N m s/rad on shoulder_pitch, applied as -damping * q' before every step
    engine = make(engine_name, "arm4")
    ref = engine.plant.reference()
    q, qd, tau = np.array(engine.plant.q0), np.array([0.0, 3.0, 0.0, 0.0]), np.zeros(4)
    qdd = one_step_qdd(engine, q, qd, tau)
    assert rel(qdd, ref.forward_dynamics(q, qd, tau)) <= tol.ONE_STEP_QDD_REL
    undamped = ref.forward_dynamics(q, qd, tau - ref.damping_torque(qd))
    twice = ref.forward_dynamics(q, qd, tau + ref.damping_torque(qd))
    assert min(rel(qdd, undamped), rel(qdd, twice)) > tol.PROBE_MIN_EFFECT


def test_starts_at_plant_default_state(make, engine_name):
    engine = make(engine_name, "arm4")
    q, qd = engine.get_state()
    assert np.array_equal(q, engine.plant.q0) and np.array_equal(qd, engine.plant.qd0)


def test_settings_record(make, engine_name):
    engine = make(engine_name, "pendulum1", EngineSettings(dt=5e-4))
    record = engine.settings_record()
    assert {"engine", "version", "settings", "neutralised_defaults"} <= set(record)
    assert record["engine"] == engine_name
    assert isinstance(record["version"], str) and record["version"]
    assert record["settings"]["dt"] == 5e-4
    assert isinstance(record["neutralised_defaults"], list) and record["neutralised_defaults"]
    assert all(isinstance(line, str) and line for line in record["neutralised_defaults"])


@pytest.mark.parametrize("integrator", ["euler", "rk4", "implicitfast", "no-such-integrator"])
def test_integrator_capability(make, engine_name, integrator):
    cls = get_engine_class(engine_name)
    if integrator in cls.integrators:
        assert make(engine_name, "pendulum1", EngineSettings(integrator=integrator)).settings.integrator == integrator
        return
    with pytest.raises(UnsupportedFeatureError, match=engine_name) as info:
        make(engine_name, "pendulum1", EngineSettings(integrator=integrator))
    assert integrator in str(info.value) and "\n" not in str(info.value)


def test_every_engine_offers_euler(engine_name):
    # the cross-engine comparisons rely on one shared integrator
    assert "euler" in get_engine_class(engine_name).integrators


def test_unknown_engine():
    with pytest.raises(UnknownEngineError) as info:
        make_engine("nope", plants.get("pendulum1"))
    message = str(info.value)
    assert "'nope'" in message and "\n" not in message
    for name in harness.engine_names():
        assert name in message


def test_bad_time_step():
    for dt in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="time step"):
            EngineSettings(dt=dt)


def test_divergence_raises(make, engine_name):
    engine = make(engine_name, "pendulum3")
    with pytest.raises(PhysicsError, match=engine_name):
        for _ in range(5):
            engine.step(np.full(3, 1e9))  # N m
    # not silently reset: the state still shows the runaway
    q, qd = engine.get_state()
    limit = engine.settings.max_abs_qd
    assert not (np.all(np.abs(q) <= engine.settings.max_abs_q) and np.all(np.abs(qd) <= limit))


def test_divergence_raises_within_n_steps(make, engine_name):
    engine = make(engine_name, "pendulum3")
    with pytest.raises(PhysicsError, match=engine_name):
        engine.step(np.full(3, 1e9), n_steps=5)


# Each of these was a bug once (DART dropped a NaN torque silently, no engine checked tau's length, MuJoCo
# and DART audit queries moved the simulation): EngineBase._torque and _state_kept now guard all engines.


@pytest.mark.parametrize("bad", [np.nan, np.inf], ids=["nan", "inf"])
def test_non_finite_torque_raises(make, engine_name, bad):
    engine = make(engine_name, "pendulum3")
    engine.set_state(Q, QD)
    with pytest.raises(PhysicsError):
        engine.step(np.array([bad, 0.0, 0.0]))


@pytest.mark.parametrize("length", [1, 2, 4])
def test_wrong_length_torque_raises_value_error(make, engine_name, length):
    # set_state raises ValueError for a wrong-length vector; step does the same
    engine = make(engine_name, "pendulum3")
    with pytest.raises(ValueError):
        engine.step(np.zeros(length))


def test_audit_queries_leave_state_alone(make, engine_name):
    engine = make(engine_name, "pendulum3")
    engine.set_state(Q, QD)
    engine.mass_matrix(np.zeros(3))
    engine.bias(np.zeros(3), np.ones(3))
    engine.forward_dynamics(np.zeros(3), np.ones(3), np.ones(3))
    q, qd = engine.get_state()
    assert np.array_equal(q, Q) and np.array_equal(qd, QD)
