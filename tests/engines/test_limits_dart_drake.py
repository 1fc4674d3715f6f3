"""Joint position limits on DART and Drake (issue 21, slice 1): a one-link pendulum (1 kg at 0.5 m, hanging at
q = 0) driven from rest by a constant 5 N m into its 0.5 rad upper limit, as the built-in ``pendulum1_limit``.

What each engine must show at dt = 1 ms over 1 s: before contact the trajectory equals the same plant with its
limits removed (<= 1e-12 rad); contact starts within one step of the free crossing; at rest the engine-free implied
constraint torque tau_c = M (qd+ - qd) / dt + b - tau equals g(q) - tau within 1e-4 relative; the resting offset is
<= 1e-6 rad; the peak penetration shrinks at least linearly from 1 ms to 0.25 ms. And each engine trap has a probe.

Measured (dartpy 6.20.0, drake 1.51.1):

============  =====  ====================  =======================  ==============  =================
engine        onset  peak pen. 1 / 0.25 ms  tau_c at rest (N m)      resting offset  rebound
============  =====  ====================  =======================  ==============  =================
DART          0      1.7e-12 / 4.4e-13     -2.648418 (= g - tau)    8e-15           0
Drake SAP     -1     4.0e-9 / 2.5e-10      -2.648418 (= g - tau)    4.0e-9          0
============  =====  ====================  =======================  ==============  =================

DART's penetration is at rounding level (0.5 rad has an ulp of 1.1e-16): it shrinks by 3.85 from 1 ms to 0.25 ms,
so the linear-shrink check allows a floor of :data:`ROUNDING_FLOOR`. Drake's shrinks as dt^2 (16x).
"""

from __future__ import annotations

import numpy as np
import pytest

import plants
from harness.engines import (
    EngineSettings,
    EngineSettingsError,
    UnsupportedFeatureError,
    get_engine_class,
    make_engine,
)
from harness.engines.base import CAP_JOINT_LIMITS

pytestmark = pytest.mark.engines

DT = 1e-3  # s
DURATION = 1.0  # s
TORQUE = 5.0  # N m, constant, into the upper limit
UPPER = 0.5  # rad
LOWER = -3.0  # rad
#: a penetration below this (rad) is rounding, not a constraint law: ~1e5 ulp of the 0.5 rad limit
ROUNDING_FLOOR = 1e-11
#: |q - q_free| above this (rad) is the limit acting
DEPARTURE = 1e-12

URDF = f"""<?xml version="1.0"?>
<robot name="limit_pendulum">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="base"/><child link="link1"/><axis xyz="0 1 0"/>
    <limit lower="{LOWER}" upper="{UPPER}" effort="1000" velocity="1000"/>
  </joint>
  <link name="link1"><inertial><origin xyz="0 0 -0.5"/><mass value="1.0"/>
    <inertia ixx="0.0835" iyy="0.08333333333333333" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>
"""


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("limits") / "limit_pendulum.urdf"
    path.write_text(URDF)
    return path


@pytest.fixture(scope="module")
def kept(urdf):
    plant = plants.Plant.from_urdf(urdf, name="limit_pendulum", limits="keep")
    assert plant.limits == "keep"
    np.testing.assert_array_equal(plant.position_limits, [[LOWER, UPPER]])
    return plant


@pytest.fixture(scope="module")
def removed(urdf):
    return plants.Plant.from_urdf(urdf, name="limit_pendulum")


def engine_or_skip(name: str, plant, settings: EngineSettings | None = None, **options):
    pytest.importorskip({"dart": "dartpy", "drake": "pydrake"}[name])
    return make_engine(name, plant, settings, **options)


def strike(engine, plant, dt: float = DT, torque=TORQUE, **settings) -> tuple[np.ndarray, np.ndarray, dict]:
    """(q, qd) of shape (N + 1,) from rest at q = 0 under the constant ``torque`` for DURATION, and the engine's
    settings record."""
    sim = engine_or_skip(engine, plant, EngineSettings(dt=dt, **settings))
    steps = int(round(DURATION / dt))
    q, qd = np.zeros(steps + 1), np.zeros(steps + 1)
    try:
        sim.set_state(np.zeros(1), np.zeros(1))
        for k in range(steps):
            sim.step(np.array([torque]))
            position, velocity = sim.get_state()
            q[k + 1], qd[k + 1] = position[0], velocity[0]
        return q, qd, sim.settings_record()
    finally:
        sim.close()


def peak_penetration(q: np.ndarray) -> float:
    """max(q - upper, lower - q, 0) over the run, rad."""
    return float(max(np.max(q - UPPER), np.max(LOWER - q), 0.0))


@pytest.mark.parametrize("engine", ["dart", "drake"])
def test_limit_strike_is_exact_where_physics_is(engine, kept, removed):
    q, qd, record = strike(engine, kept)
    q_free, _, _ = strike(engine, removed)
    crossing = int(np.argmax(q_free > UPPER))  # the first step the free run is past the limit
    assert crossing > 0
    onset = int(np.argmax(np.abs(q - q_free) > DEPARTURE))
    assert abs(onset - crossing) <= 1, f"{engine}: contact at step {onset}, free crossing at step {crossing}"
    before = np.max(np.abs(q[: crossing - 1] - q_free[: crossing - 1]))
    assert before <= DEPARTURE, f"{engine}: {before:.3g} rad from the free run before contact"

    # at rest: the implied constraint torque of the last step against statics
    reference, k = kept.reference(), len(q) - 2
    position, velocity = q[k : k + 1], qd[k : k + 1]
    implied = reference.mass_matrix(position) @ ((qd[k + 1 : k + 2] - velocity) / DT)
    implied = implied + reference.bias(position, velocity) - TORQUE
    statics = reference.gravity(position) - TORQUE
    np.testing.assert_allclose(implied, statics, rtol=1e-4)
    np.testing.assert_allclose(statics, [-2.648418], rtol=1e-6)  # 4.905 sin(0.5) - 5 N m
    assert abs(q[-1] - UPPER) <= 1e-6, f"{engine}: resting offset {q[-1] - UPPER:.3g} rad"
    reached = int(np.argmax(q >= UPPER - 1e-8))  # Drake eases on, halving the gap each step: 20 steps later
    assert reached - onset <= 25 and np.min(q[reached:]) >= UPPER - 1e-8, f"{engine}: rebounds off the limit"

    assert record["joint_limits"]["preset"] == "rigid"
    assert CAP_JOINT_LIMITS in get_engine_class(engine).capabilities


@pytest.mark.parametrize("engine", ["dart", "drake"])
def test_peak_penetration_shrinks_at_least_linearly_with_dt(engine, kept):
    coarse = peak_penetration(strike(engine, kept, DT)[0])
    fine = peak_penetration(strike(engine, kept, DT / 4)[0])
    assert coarse <= 1e-8, f"{engine}: peak penetration {coarse:.3g} rad at {DT} s"
    assert fine <= max(coarse / 4, ROUNDING_FLOOR), f"{engine}: {coarse:.3g} rad at 1 ms, {fine:.3g} at 0.25 ms"


@pytest.mark.parametrize("engine", ["dart", "drake"])
def test_limits_removed_leave_the_engine_as_it_was(engine, removed):
    """A plant without kept limits: no limit record, no kept-limit line, and contact_preset has no effect."""
    rigid, _, record = strike(engine, removed, contact_preset="rigid")
    default, _, _ = strike(engine, removed, contact_preset="default")
    np.testing.assert_array_equal(rigid, default)
    assert "joint_limits" not in record
    assert not [line for line in record["neutralised_defaults"] if "kept" in line or "enforced on" in line]
    assert rigid.max() > 3.0  # swings far past where the limit would be


@pytest.mark.parametrize("engine", ["dart", "drake"])
def test_every_limit_value_is_recorded(engine, kept):
    sim = engine_or_skip(engine, kept, EngineSettings(contact_preset="default"))
    try:
        record = sim.settings_record()
    finally:
        sim.close()
    limits = record["joint_limits"]
    assert limits["preset"] == "default"
    if engine == "dart":
        assert limits["joints"] == ["joint1"] and limits["position_limits"] == [[LOWER, UPPER]]
        assert limits["joint_constraint"] == {
            "erp": 0.01,
            "error_allowance": 0.0,
            "max_error_reduction_velocity": 10.0,
            "cfm": 1e-9,
        }
        assert any("JointConstraint (joint limits) ERP 0.01" in line for line in record["neutralised_defaults"])
    else:
        assert limits["position_limits"] == {"joint1": [LOWER, UPPER]}
        assert (limits["solver"], limits["stiffness"], limits["near_rigid_beta"]) == ("SAP", 1e12, 0.1)
        assert any("near-rigid limit constraints" in line for line in record["neutralised_defaults"])


def test_dart_presets_differ_in_erp_only_and_it_does_not_act(kept):
    """DART's limit is a velocity-level LCP constraint: ERP 0.01 (default) and 0.8 (rigid) give one trajectory."""
    rigid, _, rigid_record = strike("dart", kept, contact_preset="rigid")
    default, _, _ = strike("dart", kept, contact_preset="default")
    np.testing.assert_array_equal(rigid, default)
    assert rigid_record["joint_limits"]["joint_constraint"]["erp"] == 0.8


def test_dart_sleeping_probe(kept):
    """DART 6.20 sleeps resting bodies by default (a ball resting on the ground froze and reported 0 N). Probe:
    with deactivation on (DART's default, left on) and off, the pendulum resting at its limit for 1 s and then
    released by dropping the torque to 0 runs bit for bit alike: sleeping does not reach a fixed-base skeleton, so
    the engine leaves it on and records that. If a DART version starts to, this fails: neutralise it then."""
    pytest.importorskip("dartpy")
    runs = []
    for enabled in (True, False):
        sim = make_engine("dart", kept, EngineSettings(dt=DT))
        try:
            options = sim.world.getDeactivationOptions()
            assert options.mEnabled  # DART's default
            options.mEnabled = enabled
            sim.world.setDeactivationOptions(options)
            sim.set_state(np.zeros(1), np.zeros(1))
            trajectory = []
            for torque in (TORQUE, 0.0):  # strike and rest, then release
                for _ in range(1000):
                    sim.step(np.array([torque]))
                    trajectory.append(sim.get_state()[0][0])
            record = sim.settings_record()
        finally:
            sim.close()
        runs.append(np.array(trajectory))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert abs(runs[0][999] - UPPER) <= 1e-12 and runs[0][-1] < UPPER - 0.1  # it rested, then swung away
    assert record["joint_limits"]["deactivation_enabled"] is True
    assert any(line.startswith("deactivation (sleeping) left on") for line in record["neutralised_defaults"])


def test_drake_tamsi_probe(kept):
    """The trap the refusal guards against: the discrete plant with TAMSI lets the limit through by 0.70 rad at
    1 ms and does not settle; SAP, loaded alike, holds it within 1e-8 rad."""
    pytest.importorskip("pydrake")
    from harness.engines import drake_plant

    def run(approximation: str) -> np.ndarray:
        mbp, _, _ = drake_plant.load_plant(
            kept.prepared.engine_path,
            time_step=DT,
            gravity=(0.0, 0.0, -9.81),
            root=kept.prepared.root,
            position_limits={"joint1": (LOWER, UPPER)},
            approximation=approximation,
        )
        mbp.Finalize()
        context = mbp.CreateDefaultContext()
        mbp.get_applied_generalized_force_input_port().FixValue(context, np.array([TORQUE]))
        q = []
        for _ in range(int(round(DURATION / DT))):
            context.SetDiscreteState(mbp.EvalUniquePeriodicDiscreteUpdate(context))
            q.append(mbp.GetPositions(context)[0])
        return np.array(q)

    tamsi, sap = run("tamsi"), run("sap")
    assert peak_penetration(tamsi) > 0.6 and np.std(tamsi[-100:]) > 1e-2
    assert peak_penetration(sap) < 1e-8 and np.std(sap[-100:]) < 1e-8


def test_drake_refuses_what_would_not_hold_the_limits(kept):
    pytest.importorskip("pydrake")
    for settings, options, says in (
        (EngineSettings(), {"drake_discrete_approximation": "tamsi"}, "TAMSI"),
        (EngineSettings(integrator="rk3"), {}, "integrator 'rk3'"),
        (EngineSettings(integrator="implicit_euler"), {}, "integrator 'implicit_euler'"),
    ):
        with pytest.raises(UnsupportedFeatureError, match=says) as caught:
            make_engine("drake", kept, settings, **options)
        assert "\n" not in str(caught.value)
    with pytest.raises(EngineSettingsError, match="drake_discrete_approximation"):
        make_engine("drake", kept, drake_discrete_approximation="lagged")


def test_drake_tamsi_refuses_constraints():
    pytest.importorskip("pydrake")
    with pytest.raises(UnsupportedFeatureError, match="only with SAP"):
        make_engine("drake", plants.get("pendulum3_coupled"), drake_discrete_approximation="tamsi")
