"""Drake's own traps and modes: every hidden default stays neutralised (and switching it back on changes what
its probe reads), the audit comes from Drake's own computations, the continuous mode integrates with the
order and accuracy it claims, and a missing pydrake costs only the Drake engine.

The probes load a plant's ORIGINAL URDF with ``drake_engine.load_plant`` (the engine URDF has damping, limits
and meshes taken out by ``plants.urdf`` already, so it would hide what Drake does with them) and compare one
discrete step, q'' = (q'+ - q') / dt (exact for semi-implicit Euler), with Pinocchio's forward dynamics of the
tree model; ``restore=`` puts one Drake default back. Effects were measured with drake 1.51.1.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import harness
import plants
from harness.engines import EngineError, EngineSettings, PhysicsError, UnsupportedFeatureError

pytest.importorskip("pydrake")
from harness.engines import drake_engine  # noqa: E402  (after the skip: the module imports pydrake)

pytestmark = pytest.mark.engines

DT = 1e-3  # s


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def finalized(path, plant, *, time_step=DT, gravity=(0.0, 0.0, -9.81), restore=()):
    mbp, neutralised, _ = drake_engine.load_plant(
        path, time_step=time_step, gravity=gravity, root=plant.prepared.root, restore=restore
    )
    mbp.Finalize()
    return mbp, neutralised


class Stepper:
    """A finalized discrete MultibodyPlant driven in the plant's joint order (q, q' of its joints only)."""

    def __init__(self, mbp, joints):
        self.mbp, self.context = mbp, mbp.CreateDefaultContext()
        mbp.get_applied_generalized_force_input_port().FixValue(self.context, np.zeros(mbp.num_velocities()))
        self.q_index = [mbp.GetJointByName(j).position_start() for j in joints]
        self.v_index = [mbp.GetJointByName(j).velocity_start() for j in joints]

    def set(self, q, qd) -> None:
        x = self.mbp.GetPositionsAndVelocities(self.context)
        x[self.q_index], x[self.mbp.num_positions() + np.array(self.v_index)] = q, qd
        self.mbp.SetPositionsAndVelocities(self.context, x)

    def step(self, n: int = 1):
        for _ in range(n):
            self.context.SetDiscreteState(self.mbp.EvalUniquePeriodicDiscreteUpdate(self.context))
        return self.mbp.GetPositions(self.context)[self.q_index], self.mbp.GetVelocities(self.context)[self.v_index]

    def one_step_qdd(self, q, qd) -> np.ndarray:
        self.set(q, qd)
        return (self.step()[1] - np.asarray(qd)) / DT


# ------------------------------------------------------------------------------------------------------
# hidden defaults, each with a probe that sees it come back


def test_urdf_damping_zeroed(tol):
    plant = plants.get("arm4")  # its URDF: damping 0.05 N m s/rad on shoulder_pitch
    q, qd = np.array(plant.q0), np.array([0.0, 3.0, 0.0, 0.0])
    ref = plant.reference()
    tree = ref.forward_dynamics(q, qd, -ref.damping_torque(qd))  # undamped: the harness adds damping itself
    mbp, neutralised = finalized(plant.urdf, plant)
    assert rel(Stepper(mbp, plant.joints).one_step_qdd(q, qd), tree) <= tol.ONE_STEP_QDD_REL
    assert any("damping 0" in line for line in neutralised)
    damped, _ = finalized(plant.urdf, plant, restore={drake_engine.DEFAULT_DAMPING})
    # measured 5e-15 neutralised, 6.4e-2 with Drake's URDF damping, which the harness's would then double
    assert rel(Stepper(damped, plant.joints).one_step_qdd(q, qd), tree) > tol.PROBE_MIN_EFFECT


def test_urdf_position_limits_not_enforced(tol):
    plant = plants.get("pendulum1")  # its URDF: limits +-3.14 rad
    ref = plant.reference()
    q, qd = np.array([3.0]), np.array([5.0])
    for _ in range(100):  # 0.1 s, through the limit
        q, qd = ref.step_euler(q, qd, np.zeros(1), DT)
    mbp, _ = finalized(plant.urdf, plant)
    free = Stepper(mbp, plant.joints)
    free.set([3.0], [5.0])
    assert q[0] > 3.4 and abs(free.step(100)[0][0] - q[0]) <= tol.FREE_SWING_PENDULUM3
    limited, _ = finalized(plant.urdf, plant, restore={drake_engine.DEFAULT_LIMITS})
    stopped = Stepper(limited, plant.joints)
    stopped.set([3.0], [5.0])
    # measured: the free swing matches Pinocchio exactly (3.497 rad); the discrete plant stops it at 3.138 rad
    assert q[0] - stopped.step(100)[0][0] > 0.1


def test_root_welded():
    plant = plants.get("pendulum3")
    # the engine URDF: Drake refuses to float pendulum3's massless root, which the engine URDF gives 1 kg
    mbp, neutralised = finalized(plant.prepared.engine_path, plant)
    assert mbp.num_positions() == plant.n and not mbp.GetFloatingBaseBodies()
    assert any("welded" in line for line in neutralised)
    floating, _ = finalized(plant.prepared.engine_path, plant, restore={drake_engine.DEFAULT_FLOATING_ROOT})
    assert floating.num_positions() == plant.n + 7  # quaternion and position of a free base
    base = floating.GetBodyByName(plant.prepared.root)
    context = floating.CreateDefaultContext()
    floating.get_applied_generalized_force_input_port().FixValue(context, np.zeros(floating.num_velocities()))
    for _ in range(100):
        context.SetDiscreteState(floating.EvalUniquePeriodicDiscreteUpdate(context))
    # measured: the whole pendulum free-falls 0.0495 m in 0.1 s
    assert floating.EvalBodyPoseInWorld(context, base).translation()[2] < -0.04


_MIMIC = '<mimic joint="joint1" multiplier="1" offset="0"/>'


def test_mimic_coupler_removed(tmp_path, tol):
    plant = plants.get("pendulum2")
    text = plant.urdf.read_text()
    head, sep, tail = text.partition('<joint name="joint2"')
    close = tail.index("</joint>")
    path = tmp_path / "pendulum2_mimic.urdf"
    path.write_text(head + sep + tail[:close] + _MIMIC + tail[close:])
    q, qd = np.array([0.4, -0.6]), np.array([1.0, -2.0])
    tree = plant.reference().forward_dynamics(q, qd, np.zeros(2))
    mbp, neutralised = finalized(path, plant)
    assert mbp.num_constraints() == 0 and any("<mimic>" in line for line in neutralised)
    assert rel(Stepper(mbp, plant.joints).one_step_qdd(q, qd), tree) <= tol.ONE_STEP_QDD_REL
    coupled, _ = finalized(path, plant, restore={drake_engine.DEFAULT_MIMIC})
    assert coupled.num_constraints() == 1
    # measured 1.2e-15 neutralised, 8.5e3 with the coupler (q2 = q1), which acts from a state that violates it
    assert rel(Stepper(coupled, plant.joints).one_step_qdd(q, qd), tree) > tol.PROBE_MIN_EFFECT


def test_no_scene_graph_so_stl_meshes_load_and_nothing_collides(tmp_path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    plant = plants.get("pendulum1")
    triangle = np.array([0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0], "<f4").tobytes()  # normal, three vertices
    (tmp_path / "tri.stl").write_bytes(bytes(80) + (1).to_bytes(4, "little") + triangle + bytes(2))  # binary STL
    text = plant.urdf.read_text()
    collision = '<collision><geometry><mesh filename="tri.stl"/></geometry></collision>'
    head, sep, tail = text.partition('<link name="link1">')
    path = tmp_path / "pendulum1_mesh.urdf"
    path.write_text(head + sep + collision + tail)
    mbp, neutralised = finalized(path, plant)
    assert not mbp.geometry_source_is_registered() and mbp.num_collision_geometries() == 0
    assert any("no SceneGraph" in line for line in neutralised)
    builder = DiagramBuilder()
    with_scene_graph, _ = AddMultibodyPlantSceneGraph(builder, DT)
    with pytest.raises(RuntimeError, match=r"\.stl"):
        Parser(with_scene_graph).AddModels(str(path))


def _forced_update(mbp, stepper) -> tuple[np.ndarray, np.ndarray]:
    """(state before, CalcForcedDiscreteVariableUpdate's output prefilled with that state) from a moving state."""
    stepper.set([0.5, -0.3, 0.8], [0.2, -0.5, 1.0])
    before = stepper.context.get_discrete_state_vector().CopyToVector()
    forced = mbp.AllocateDiscreteVariables()
    forced.get_mutable_vector().SetFromVector(before)
    mbp.CalcForcedDiscreteVariableUpdate(stepper.context, forced)
    return before, forced.get_vector().CopyToVector()


def test_output_ports_live_so_the_step_is_a_periodic_update():
    plant = plants.get("pendulum3")
    mbp, neutralised = finalized(plant.prepared.engine_path, plant)
    assert not mbp.has_sampled_output_ports() and any("not sampled" in line for line in neutralised)
    live = Stepper(mbp, plant.joints)
    before, forced = _forced_update(mbp, live)
    periodic = mbp.EvalUniquePeriodicDiscreteUpdate(live.context).get_vector().CopyToVector()
    assert np.max(np.abs(periodic - before)) > 1e-3 and np.array_equal(forced, periodic)
    # Drake's default: sampled output ports make the step an unrestricted update; the periodic update then
    # refuses, and the forced one silently leaves the state as it was
    sampled, _ = finalized(plant.prepared.engine_path, plant, restore={drake_engine.DEFAULT_SAMPLED_PORTS})
    assert sampled.has_sampled_output_ports()
    stepper = Stepper(sampled, plant.joints)
    before, forced = _forced_update(sampled, stepper)
    assert np.array_equal(forced, before)
    with pytest.raises(RuntimeError, match="no periodic discrete update events"):
        stepper.step()


def test_gravity_from_the_settings(make, tol):
    gravity = (0.8, -0.5, -4.0)
    engine = make("drake", "pendulum3", EngineSettings(gravity=gravity))
    assert engine.settings_record()["native"]["gravity"] == list(gravity)
    from plants.reference import ReferenceDynamics

    plant = engine.plant
    ref = ReferenceDynamics(plant.prepared.reference_path, plant.joints, plant.damping, gravity=gravity)
    q, qd = np.array([0.5, -0.3, 0.8]), np.array([2.0, -3.0, 4.0])

    def one_step_err():
        engine.set_state(q, qd)
        engine.step(np.zeros(3))
        return rel((engine.get_state()[1] - qd) / DT, ref.forward_dynamics(q, qd, np.zeros(3)))

    assert one_step_err() <= tol.ONE_STEP_QDD_REL
    engine.mbp.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -9.81])  # Drake's default
    assert one_step_err() > tol.PROBE_MIN_EFFECT  # measured 0.78 (4.0e-15 with the settings' gravity)


def test_neutralised_defaults_recorded(make):
    lines = make("drake", "arm4").settings_record()["neutralised_defaults"]
    for what in (
        "damping 0",
        "position limits",
        "welded",
        "<mimic>",
        "no SceneGraph",
        "gravity",
        "kSap",
        "not sampled",
        "time step",
    ):
        assert any(what in line for line in lines), (what, lines)
    native = make("drake", "arm4").settings_record()["native"]
    assert native["mode"] == "discrete" and native["time_step"] == DT and native["use_sampled_output_ports"] is False


# ------------------------------------------------------------------------------------------------------
# the audit is Drake's own


def test_audit_uses_drake_not_pinocchio(make, monkeypatch):
    from plants.reference import ReferenceDynamics

    engine = make("drake", "panda")
    q = np.array(engine.plant.q0) + 0.1
    expected = engine.plant.reference().mass_matrix(q), engine.plant.reference().bias(q, np.ones(7))

    def refuse(*_args, **_kwargs):
        raise AssertionError("the Drake engine asked Pinocchio")

    for method in ("mass_matrix", "bias", "forward_dynamics", "step_euler", "__init__"):
        monkeypatch.setattr(ReferenceDynamics, method, refuse)
    fresh = harness.make_engine("drake", engine.plant, EngineSettings(integrator="rk3"))  # its twin is itself
    try:
        for sim in (engine, fresh):
            assert rel(sim.mass_matrix(q), expected[0]) <= 1e-9
            assert rel(sim.bias(q, np.ones(7)), expected[1]) <= 1e-9
            assert np.all(np.isfinite(sim.forward_dynamics(q, np.ones(7), np.ones(7))))
    finally:
        fresh.close()


@pytest.mark.parametrize("plant_name", ["panda", "arm4"])
def test_audit_twin_is_the_stepping_model(make, plant_name):
    """forward_dynamics comes from a continuous twin of the discrete plant: one discrete step must agree with it."""
    engine = make("drake", plant_name)
    rng = np.random.default_rng(3)
    q = np.array(engine.plant.q0) + rng.uniform(-0.5, 0.5, engine.n)
    qd, tau = rng.uniform(-1, 1, engine.n), rng.uniform(-2, 2, engine.n)
    engine.set_state(q, qd)
    engine.step(tau)  # the base adds the damping torque -damping * q' (arm4) before the step
    stepped = (engine.get_state()[1] - qd) / DT
    twin = engine.forward_dynamics(q, qd, tau - engine.plant.damping * qd)  # undamped tree model
    # measured 1.4e-16 (panda), 1.4e-15 (arm4): round-off of (q'+ - q') / dt
    assert rel(stepped, twin) <= 1e-11


# ------------------------------------------------------------------------------------------------------
# the continuous plant under Drake's Simulator


SWING = (np.array([0.5, -0.3, 0.8]), np.array([0.2, -0.5, 1.0]))
SWING_SECONDS = 0.5


@pytest.fixture(scope="module")
def continuous_truth():
    """pendulum3's free swing by the continuous reference (Pinocchio + DOP853, rtol = atol = 1e-12) at 1 ms ticks."""
    return _swing("reference", DT, integrator="dop853")


def _swing(engine_name, dt, **options) -> np.ndarray:
    sim = harness.make_engine(engine_name, plants.get("pendulum3"), dt=dt, **options)
    try:
        sim.set_state(*SWING)
        per_tick = int(round(DT / dt))
        out = []
        for _ in range(int(round(SWING_SECONDS / DT))):
            sim.step(np.zeros(3), per_tick)
            out.append(sim.get_state()[0])
        return np.array(out)
    finally:
        sim.close()


def test_rk3_is_third_order(continuous_truth):
    coarse = np.max(np.abs(_swing("drake", DT, integrator="rk3") - continuous_truth))
    fine = np.max(np.abs(_swing("drake", DT / 2, integrator="rk3") - continuous_truth))
    # measured 1.74e-7 and 2.18e-8 rad (ratio 7.98): at Drake's default accuracy 1e-4 the step dt binds
    assert 1e-8 < fine < coarse <= 1e-6
    assert 7.0 <= coarse / fine <= 9.0


def test_rk3_accuracy_acts(continuous_truth):
    loose = np.max(np.abs(_swing("drake", DT, integrator="rk3") - continuous_truth))
    tight = np.max(np.abs(_swing("drake", DT, integrator="rk3", drake_accuracy=1e-8) - continuous_truth))
    # measured 1.7e-7 (default 1e-4: steps of dt) and 9.0e-10 rad (1e-8: error control shortens the steps)
    assert tight < 0.05 * loose and tight <= 1e-8


def test_implicit_euler_fixed_steps_are_first_order(continuous_truth):
    def error(dt, **options):
        return np.max(np.abs(_swing("drake", dt, integrator="implicit_euler", **options) - continuous_truth))

    coarse, fine = error(DT, drake_error_control=False), error(DT / 2, drake_error_control=False)
    controlled = error(DT)
    # measured 9.4e-3 and 4.7e-3 rad (ratio 1.99): implicit Euler damps the swing (semi-implicit Euler: 6.4e-3);
    # error control on (accuracy 1e-4) shortens the steps where it must: 7.1e-3 rad
    assert 1.8 <= coarse / fine <= 2.2
    assert controlled < 0.9 * coarse


def test_continuous_mode_settings_recorded(make):
    engine = make("drake", "pendulum3", EngineSettings(integrator="rk3", dt=5e-4), drake_accuracy=1e-6)
    record = engine.settings_record()
    native = record["native"]
    assert native["mode"] == "continuous" and native["time_step"] == 0.0
    assert native["simulator"] == {
        "integration_scheme": "runge_kutta3",
        "max_step_size": 5e-4,
        "accuracy": 1e-6,
        "use_error_control": True,
    }
    assert record["settings"]["options"]["drake_accuracy"] == 1e-6


@pytest.mark.parametrize("integrator", ["rk3", "implicit_euler"])
def test_continuous_runaway_raises_at_the_smallest_step(integrator):
    engine = harness.make_engine("drake", plants.get("pendulum3"), EngineSettings(integrator=integrator))
    try:
        with pytest.raises(PhysicsError, match="smaller than minimum allowed"):
            engine.step(np.full(3, 1e9))  # N m
        # measured 5169 (rk3) and 123 (implicit Euler) steps; without the smallest step, rk3 crawled for 228 s
        assert engine.simulator.get_integrator().get_num_steps_taken() < 20000
    finally:
        engine.close()


@pytest.mark.parametrize("integrator", ["rk3", "implicit_euler"])
def test_continuous_mode_refuses_constraints(integrator):
    with pytest.raises(UnsupportedFeatureError, match="engine 'drake' enforces constraints only on its discrete SAP"):
        harness.make_engine("drake", plants.get("fourbar"), EngineSettings(integrator=integrator))


def test_bad_options_are_refused():
    for key, value in (("drake_accuracy", 0.0), ("drake_accuracy", 2.0), ("drake_error_control", "yes")):
        with pytest.raises(EngineError, match=f"engine 'drake': {key}"):
            harness.make_engine("drake", plants.get("pendulum1"), **{key: value})


# ------------------------------------------------------------------------------------------------------
# a missing pydrake


def test_missing_pydrake_names_the_package_and_spares_the_other_engines():
    code = textwrap.dedent("""
        import sys
        sys.modules["pydrake"] = None  # as if drake were not installed: importing pydrake raises ImportError
        import harness, plants
        assert "drake" in harness.engine_names()
        try:
            harness.make_engine("drake", plants.get("pendulum1"))
        except harness.engines.EngineError as exc:
            print(exc)
        with harness.make_engine("mujoco", plants.get("pendulum1")) as other:
            other.step([0.0])
        print("mujoco stepped")
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    message, stepped = done.stdout.strip().splitlines()
    assert message.startswith("engine 'drake' needs a package that is not installed")
    assert message.endswith("; pip install drake")
    assert stepped == "mujoco stepped"
