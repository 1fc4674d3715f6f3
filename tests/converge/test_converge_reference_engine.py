"""The reference engine (Pinocchio + semi-implicit Euler or DOP853) passes the engine checks every
simulator passes, and its "euler" mode is exactly ``ReferenceDynamics.step_euler``.

No simulator runs here (Pinocchio and scipy only), so there is no ``engines`` marker.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from harness.checks.audit import audit
from harness.engines import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    Engine,
    EngineError,
    PhysicsError,
    UnsupportedFeatureError,
    get_engine_class,
)

# --- tolerances (measured with pin 4.1.0, scipy 1.17.1) -------------------------------------------------
#: audit vs Pinocchio: the same model, so M, bias and q'' are bit-identical (measured 0.0 on pendulum3,
#: arm4 and fourbar); 1e-14 only leaves room for last-bit changes of the damping round trip in the audit.
AUDIT_REL = 1e-14
#: DOP853 (rtol = atol = 1e-12) on 1 ms steps vs the same span cut in four calls: measured 8.9e-16 rad.
SPLIT_STEP = 1e-12
#: Energy drift of a 2 s undamped free swing of pendulum3 with DOP853: measured 8.3e-14 J (semi-implicit
#: Euler at 1 ms: 1.6e-3 J).
ENERGY_DRIFT = 1e-10
#: max ||phi|| over 1 s of DOP853 free motion of the fourbar, no stabilisation: measured 1.4e-14 m.
PHI_DOP853 = 1e-10

Q0 = np.array([0.3, -0.2, 0.4])  # rad, pendulum3
QD0 = np.array([0.5, -1.0, 2.0])  # rad/s


def run(engine, q0, qd0, steps, tau=None):
    engine.set_state(q0, qd0)
    tau = np.zeros(engine.n) if tau is None else tau
    out = [engine.get_state()[0]]
    for _ in range(steps):
        engine.step(tau)
        out.append(engine.get_state()[0])
    return np.array(out)


@pytest.fixture
def make():
    built = []

    def _make(plant, **options):
        engine = harness.make_engine("reference", plants.get(plant) if isinstance(plant, str) else plant, **options)
        built.append(engine)
        return engine

    yield _make
    for engine in built:
        engine.close()


def test_protocol_and_capabilities(make):
    engine = make("pendulum3")
    assert isinstance(engine, Engine)
    cls = get_engine_class("reference")
    assert cls.name == "reference"
    assert {CAP_AUDIT, CAP_INTEGRATORS, CAP_PIN_POINT, CAP_COUPLE_JOINTS} <= cls.capabilities
    assert cls.integrators == ("euler", "dop853")
    assert engine.settings.integrator == "euler"  # the EngineSettings default: the discrete rule
    q, qd = engine.get_state()
    assert np.array_equal(q, engine.plant.q0) and np.array_equal(qd, engine.plant.qd0)


def test_not_listed_as_a_simulator():
    # harness.engine_names() is "every simulator"; the reference is reachable by name
    assert "reference" not in harness.engine_names()
    assert "reference" in harness.engines.engine_names(include_reference=True)


@pytest.mark.parametrize("plant_name", ["pendulum3", "arm4"])
def test_euler_is_step_euler_bit_for_bit(make, plant_name):
    plant = plants.get(plant_name)
    engine = make(plant, dt=1e-3)
    rng = np.random.default_rng(3)
    q, qd = np.array(plant.q0) + 0.2, rng.uniform(-1, 1, plant.n)
    engine.set_state(q, qd)
    ref = plant.reference()
    for _ in range(300):
        tau = rng.uniform(-2, 2, plant.n)
        q, qd = ref.step_euler(q, qd, tau, 1e-3)
        engine.step(tau)
    q_e, qd_e = engine.get_state()
    assert np.array_equal(q_e, q) and np.array_equal(qd_e, qd)


def test_euler_constrained_is_constraint_step_euler(make):
    plant = plants.get("fourbar")
    engine = make(plant, dt=1e-3)
    model = plant.constraint_model()
    q, qd = np.array(plant.q0), np.zeros(plant.n)
    tau = np.array([0.3, -0.1, 0.05])
    engine.set_state(q, qd)
    for _ in range(100):
        q, qd = model.step_euler(q, qd, tau, 1e-3)
    engine.step(tau, n_steps=100)
    assert np.array_equal(engine.get_state()[0], q) and np.array_equal(engine.get_state()[1], qd)


@pytest.mark.parametrize("plant_name", ["pendulum3", "arm4", "fourbar"])
def test_audit_is_pinocchio(plant_name):
    result = audit(plants.get(plant_name), "reference", samples=10, seed=0)
    assert max(result.mass_rel_err, result.bias_rel_err, result.qdd_rel_err) <= AUDIT_REL, result


@pytest.mark.parametrize("integrator", ["euler", "dop853"])
def test_deterministic(make, integrator):
    first_engine = make("pendulum3", integrator=integrator)
    first = run(first_engine, Q0, QD0, 200)
    reused = run(first_engine, Q0, QD0, 200)
    fresh = run(make("pendulum3", integrator=integrator), Q0, QD0, 200)
    assert np.array_equal(first, reused) and np.array_equal(first, fresh)


@pytest.mark.parametrize("integrator", ["euler", "dop853"])
def test_divergence_raises(make, integrator):
    engine = make("pendulum1", integrator=integrator)
    with pytest.raises(PhysicsError, match="reference"):
        engine.step(np.array([1e9]))  # N m: q' passes max_abs_qd within one step
    with pytest.raises(PhysicsError, match="non-finite"):
        make("pendulum1", integrator=integrator).step(np.array([np.nan]))


def test_divergence_ends_a_run_as_diverged():
    class Huge:
        name = "huge"

        def reset(self, plant, control_dt):
            pass

        def compute(self, m):
            return np.array([1e9])

        def describe(self):
            return {"name": self.name}

    traj = harness.simulate("pendulum1", "reference", Huge(), q_ref=[0.0], duration=0.01, integrator="dop853")
    assert traj.status == "diverged" and "reference" in traj.message


def test_unsupported_integrator(make):
    with pytest.raises(UnsupportedFeatureError, match="reference") as info:
        make("pendulum1", integrator="rk4")
    assert "rk4" in str(info.value) and "dop853" in str(info.value)


def test_bad_tolerance(make):
    with pytest.raises(EngineError, match="rtol"):
        make("pendulum1", integrator="dop853", reference_rtol=0.0)


def test_settings_record(make):
    record = make(
        "pendulum1", integrator="dop853", dt=5e-4, reference_rtol=1e-11, reference_atol=1e-13
    ).settings_record()
    assert record["engine"] == "reference" and "pin" in record["version"] and "scipy" in record["version"]
    assert record["settings"]["integrator"] == "dop853" and record["settings"]["dt"] == 5e-4
    assert record["native"]["rtol"] == 1e-11 and record["native"]["atol"] == 1e-13
    assert record["native"]["damping"].startswith("continuous")
    assert record["neutralised_defaults"] and all(
        isinstance(line, str) and line for line in record["neutralised_defaults"]
    )
    assert make("pendulum1").settings_record()["native"]["integrator"] == "euler"


def test_dop853_does_not_depend_on_the_step_split(make):
    whole = make("pendulum3", integrator="dop853", dt=1e-3)
    split = make("pendulum3", integrator="dop853", dt=2.5e-4)
    a = run(whole, Q0, QD0, 250)
    split.set_state(Q0, QD0)
    b = [split.get_state()[0]]
    for _ in range(250):
        for _ in range(4):
            split.step(np.zeros(3))  # four separate solve_ivp calls
        b.append(split.get_state()[0])
    assert np.max(np.abs(a - np.array(b))) <= SPLIT_STEP


def test_dop853_conserves_energy(make):
    # the continuous truth of an undamped free swing conserves energy; semi-implicit Euler does not exactly
    plant = plants.get("pendulum3")
    ref = plant.reference()
    engine = make(plant, integrator="dop853", dt=1e-2)
    engine.set_state(Q0, QD0)
    e0 = sum(ref.energy(Q0, QD0))
    engine.step(np.zeros(3), n_steps=200)
    assert abs(sum(ref.energy(*engine.get_state())) - e0) <= ENERGY_DRIFT


def test_dop853_keeps_the_constraint_without_stabilisation(make):
    plant = plants.get("fourbar")
    engine = make(plant, integrator="dop853", dt=1e-2)
    model = plant.constraint_model()
    qd0 = model.projector_beta(np.array(plant.q0)) @ np.array([1.0, 0.0, 0.0])
    engine.set_state(np.array(plant.q0), qd0)
    path, worst = [], 0.0
    for _ in range(100):
        engine.step(np.zeros(3))
        q = engine.get_state()[0]
        path.append(q)
        worst = max(worst, model.violation(q))
    assert np.ptp(np.array(path), axis=0).max() > 0.1  # rad: it moved
    assert worst <= PHI_DOP853


def test_baumgarte_pulls_euler_drift_back(make):
    # unstabilised semi-implicit Euler drifts off the constraint; Baumgarte (omega in 1/s) bounds the drift
    plant = plants.get("fourbar")
    model = plant.constraint_model()
    qd0 = model.projector_beta(np.array(plant.q0)) @ np.array([3.0, 0.0, 0.0])
    drift = {}
    for omega in (0.0, 50.0):
        engine = make(plant, dt=1e-3, reference_baumgarte=omega)
        engine.set_state(np.array(plant.q0), qd0)
        engine.step(np.zeros(3), n_steps=1000)
        drift[omega] = model.violation(engine.get_state()[0])
    assert drift[50.0] < drift[0.0] / 10
