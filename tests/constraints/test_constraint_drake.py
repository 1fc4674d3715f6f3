"""Drake's constraints: what sets their stiffness, and what a second exact coupler says about DART's.

Drake's SAP solver models ball and coupler constraints as near-rigid with a regularisation fixed inside Drake
(beta = 0.1, relaxation time = the time step): the time step is the one setting that acts on them, and the
plant-wide ``set_sap_near_rigid_threshold`` and the discrete contact approximation do not (they concern
contact). Near-rigid is not rigid: under a steady load the pin keeps an offset of ~1.5e-8 m on the fourbar
(DART decays to 4e-14 m, PyBullet to 5e-10 m), which puts Drake 4.3e-8 rad from both in the paper's fourbar
runs (they are 2.3e-9 rad apart), shrinking like dt^2. The violations of the issue's 5 s runs (fourbar,
pendulum3_coupled at 1 ms and 0.5 ms) are checked by the engine-parametrised tests in test_constraint_engines.py,
Drake included; measured there: fourbar 2.2e-8 m (1 ms) and 5.6e-9 m (0.5 ms), pendulum3_coupled 4.7e-9 and
1.2e-9 rad.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from plants.constraints import PinPoint

pytest.importorskip("pydrake")
from harness.engines import drake_engine  # noqa: E402  (after the skip: the module imports pydrake)

pytestmark = pytest.mark.engines

SECONDS = 0.5
COUPLED_START = (0.2, 0.1, 0.0)  # rad, projected onto q2 = q1
COUPLED_TORQUE = (0.5, -0.3, 0.2)  # N m, held


def _run(engine: str, plant, q0, qd0, tau, dt: float = 1e-3) -> np.ndarray:
    """q (calls, n) every 10 physics steps over SECONDS, holding tau from (q0, q'0)."""
    sim = harness.make_engine(engine, plant, dt=dt)
    try:
        sim.set_state(np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float))
        out = []
        for _ in range(int(round(SECONDS / (10 * dt)))):
            sim.step(np.asarray(tau, dtype=float), 10)
            out.append(sim.get_state()[0])
        return np.array(out)
    finally:
        sim.close()


def _violating_start():
    """The fourbar at its q0 moving with q' = (0.5, 0, 0): off the constraint's velocity level, so the run shows
    how fast the solver pulls it back."""
    fourbar = plants.get("fourbar")
    return fourbar, np.array(fourbar.q0), np.array([0.5, 0.0, 0.0]), np.zeros(3)


def _with_plant_setting(monkeypatch, apply) -> None:
    """Make every Drake engine built from now on call ``apply(mbp)`` on its plant before Finalize."""
    original = drake_engine.load_plant

    def load_plant(*args, **kwargs):
        mbp, neutralised, messages = original(*args, **kwargs)
        apply(mbp)
        return mbp, neutralised, messages

    monkeypatch.setattr(drake_engine, "load_plant", load_plant)


@pytest.fixture(scope="module")
def violating_run():
    fourbar, q0, qd0, tau = _violating_start()
    return _run("drake", fourbar, q0, qd0, tau)


def test_time_step_sets_the_constraint_stiffness(violating_run):
    fourbar, q0, qd0, tau = _violating_start()
    model = fourbar.constraint_model()
    coarse = max(model.violation(q) for q in violating_run)
    fine = max(model.violation(q) for q in _run("drake", fourbar, q0, qd0, tau, dt=5e-4))
    # measured 2.31e-5 m (1 ms) and 5.80e-6 m (0.5 ms): the relaxation time is dt, so the initial velocity
    # error of 0.5 rad/s is removed within about one step and the gap it leaves shrinks like dt^2
    assert 3.5 <= coarse / fine <= 4.5, (coarse, fine)


@pytest.mark.parametrize("threshold", [0.0, 0.01, 1.0])
def test_plant_near_rigid_threshold_does_not_act_on_constraints(monkeypatch, violating_run, threshold):
    """Why the engine offers no near-rigid option: the plant's threshold (Drake default 1.0) is for contact; the
    constraints' own beta is fixed. Should a Drake release make it act, this fails: then offer it."""
    _with_plant_setting(monkeypatch, lambda mbp: mbp.set_sap_near_rigid_threshold(threshold))
    fourbar, q0, qd0, tau = _violating_start()
    assert np.array_equal(_run("drake", fourbar, q0, qd0, tau), violating_run)


def test_contact_approximation_does_not_act_on_constraints(monkeypatch, violating_run):
    from pydrake.multibody.plant import DiscreteContactApproximation

    lagged = DiscreteContactApproximation.kLagged
    _with_plant_setting(monkeypatch, lambda mbp: mbp.set_discrete_contact_approximation(lagged))
    fourbar, q0, qd0, tau = _violating_start()
    assert np.array_equal(_run("drake", fourbar, q0, qd0, tau), violating_run)  # Drake's default kLagged


def test_sap_settings_recorded():
    sim = harness.make_engine("drake", plants.get("pendulum3_coupled"), dt=5e-4)
    try:
        record = sim.settings_record()
    finally:
        sim.close()
    solver = record["constraints"]["solver"]
    assert solver["solver"] == "SAP" and solver["discrete_contact_approximation"] == "kSap"
    assert solver["near_rigid_beta"] == drake_engine.SAP_CONSTRAINT_BETA and solver["relaxation_time"] == 5e-4
    [coupler] = record["constraints"]["constraints"]
    assert coupler["type"] == "CoupleJoints" and "AddCouplerConstraint" in coupler["drake"]


@pytest.fixture(scope="module")
def coupled_runs():
    """pendulum3_coupled (q2 = q1) holding COUPLED_TORQUE for 0.5 s at 1 ms on every engine and on the exact
    constrained reference (KKT + semi-implicit Euler, ConstraintModel.step_euler)."""
    plant = plants.get("pendulum3_coupled")
    model = plant.constraint_model()
    q0 = model.project(COUPLED_START)
    runs = {engine: _run(engine, plant, q0, np.zeros(3), COUPLED_TORQUE) for engine in harness.engine_names()}
    q, qd, exact = q0, np.zeros(3), []
    for k in range(int(round(SECONDS / 1e-3))):
        q, qd = model.step_euler(q, qd, np.asarray(COUPLED_TORQUE), 1e-3)
        if (k + 1) % 10 == 0:
            exact.append(q)
    runs["exact"] = np.array(exact)
    return model, q0, runs


def test_drake_coupler_is_exact_to_a_few_nanoradians(coupled_runs):
    model, q0, runs = coupled_runs
    assert np.max(np.abs(runs["drake"] - q0)) > 0.4  # the coupled mode moved (measured 0.494 rad)
    # measured max |q2 - q1| 1.07e-9 rad (PyBullet 9.2e-10, MuJoCo 1.5e-6, DART 4.6e-4)
    assert max(model.violation(q) for q in runs["drake"]) <= 1e-8
    # measured 8.0e-10 rad from the exact KKT run and 1.3e-9 rad from PyBullet
    assert np.max(np.abs(runs["drake"] - runs["exact"])) <= 1e-8


def test_dart_coupler_judged_against_two_exact_engines(coupled_runs):
    """DART's coupling xfail (test_constraint_engines.py) is DART's error, not a loose bound: Drake and PyBullet,
    two independent couplers exact to ~1e-9 rad, agree with each other and with the exact KKT run to 1.3e-9 rad,
    and DART sits 3.2e-4 rad from all three."""
    _, _, runs = coupled_runs
    if not {"dart", "pybullet"} <= set(runs):
        pytest.skip("needs DART and PyBullet")
    exact = ("drake", "pybullet", "exact")
    exact_spread = max(np.max(np.abs(runs[a] - runs[b])) for i, a in enumerate(exact) for b in exact[i + 1 :])
    dart_gap = min(np.max(np.abs(runs["dart"] - runs[e])) for e in ("drake", "pybullet", "exact"))
    assert exact_spread <= 1e-8, exact_spread  # measured 1.3e-9 rad
    assert dart_gap >= 1e4 * exact_spread, (dart_gap, exact_spread)  # measured 3.17e-4 rad


def test_pin_on_a_plant_whose_root_is_drakes_world_body():
    """ur5's root link is named 'world', Drake's own world body: the pin's anchor rides on a welded anchor body
    (a ball constraint to the world body itself crashes Drake 1.51.1's discrete update)."""
    ur5 = plants.get("ur5")
    q0 = np.array(ur5.q0)
    anchor = ur5.reference().point_position("wrist_3_link", q0)
    pinned = ur5.with_(name="ur5_pinned_wrist", constraints=(PinPoint("wrist_3_link", (0.0, 0.0, 0.0), tuple(anchor)),))
    model = pinned.constraint_model()
    sim = harness.make_engine("drake", pinned)
    try:
        assert any(drake_engine._ANCHOR_BODY in line for line in sim.neutralised)
        sim.step(np.zeros(ur5.n), 200)  # 0.2 s under gravity, held only by the pin
        q = sim.get_state()[0]
    finally:
        sim.close()
    assert np.max(np.abs(q - q0)) > 0.1  # the arm swung about the pin (measured 0.37 rad)
    assert model.violation(q) <= 1e-5, model.violation(q)  # measured 1.0e-6 m
