"""Holonomic constraints on the engines: violation, its dt scaling, cross-engine agreement, the role of rho,
and clear errors for what an engine cannot do. Numbers measured are in conftest.TOL."""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from harness.engines import CAP_COUPLE_JOINTS, CAP_PIN_POINT, UnsupportedFeatureError, get_engine_class
from plants.constraints import CoupleJoints

pytestmark = pytest.mark.engines

ENGINES = harness.engine_names(builtin_only=True)
COUPLED_TARGET = (0.5, 0.5, 0.0)

# DART 6.20's CouplerConstraint builds its LCP from joint_b's velocity change alone (the reaction impulse
# on joint_a is applied but not modelled), so each step leaves a velocity error of ~3e-3 rad/s: measured
# max |q2 - q1| 1.17e-3 rad at dt = 1 ms and 5.9e-4 rad at 0.5 ms over this 5 s run. It has no ERP or
# CFM that would help (it already removes the whole position error per step). Not widened: xfail.
_DART_COUPLER = pytest.mark.xfail(
    strict=True,
    reason="DART CouplerConstraint is inexact: 5 s step 1.17e-3 rad (1 ms), 5.9e-4 rad (0.5 ms); "
    "ratio-2 coupling 2.2e-3 rad; bound 1e-5 rad",
)

_COUPLED_ENGINES = [pytest.param(e, marks=_DART_COUPLER) if e == "dart" else e for e in ENGINES]


def _run(plant, engine, ctrl, q_ref, dt=1e-3, duration=5.0, **kw):
    traj = harness.simulate(plant, engine, ctrl, q_ref=q_ref, duration=duration, dt=dt, **kw)
    assert traj.ok, traj.message
    return traj


def _run_batch(plant, engine, runs, q_ref, dt=1e-3, duration=5.0):
    """Several runs of one plant in one ``harness.simulate_batch`` (each run's trajectory is the one
    ``harness.simulate`` gives, bit for bit: tests/sim/batch): ``runs`` is a list of (controller, simulate kwargs)."""
    from harness.sim.batch import BatchCase

    cases = [BatchCase(controller, q_ref, **kwargs) for controller, kwargs in runs]
    trajectories = harness.simulate_batch(plant, engine, cases, duration=duration, dt=dt)
    for traj in trajectories:
        assert traj.ok, traj.message
    return trajectories


def _needs(engine: str, capability: str) -> None:
    if capability not in get_engine_class(engine).capabilities:
        pytest.skip(f"engine {engine!r} does not declare {capability!r}")


@pytest.fixture(scope="module")
def fourbar_runs(fourbar, fourbar_target, cmf):
    """5 s fourbar step on every engine with ConstrainedModelFree (rho = 50), dt = 1 ms: shared by the
    violation and the agreement tests."""
    return {
        engine: _run(fourbar, engine, cmf(), fourbar_target)
        for engine in ENGINES
        if CAP_PIN_POINT in get_engine_class(engine).capabilities
    }


@pytest.mark.parametrize("engine", ENGINES)
def test_fourbar_violation_and_dt(engine, fourbar, fourbar_target, fourbar_runs, cmf, ctol):
    _needs(engine, CAP_PIN_POINT)
    fine = _run(fourbar, engine, cmf(), fourbar_target, dt=5e-4)
    coarse_violation = np.max(fourbar_runs[engine].constraint_violation)
    fine_violation = np.max(fine.constraint_violation)
    assert coarse_violation <= ctol["violation_fourbar"], coarse_violation
    assert fine_violation <= ctol["dt_shrink_factor"] * coarse_violation, (coarse_violation, fine_violation)
    assert np.max(np.abs(fourbar_runs[engine].q[-1] - fourbar_target)) < 1e-4


@pytest.mark.parametrize("engine", _COUPLED_ENGINES)
def test_coupled_violation_and_dt(engine, cmf, ctol):
    _needs(engine, CAP_COUPLE_JOINTS)
    plant = plants.get("pendulum3_coupled")
    coarse = np.max(_run(plant, engine, cmf(), COUPLED_TARGET).constraint_violation)
    fine = np.max(_run(plant, engine, cmf(), COUPLED_TARGET, dt=5e-4).constraint_violation)
    assert fine <= ctol["dt_shrink_factor"] * coarse, (coarse, fine)
    assert coarse <= ctol["violation_coupled"], coarse


def test_fourbar_cross_engine_and_reference(fourbar, fourbar_target, fourbar_runs, cmf, reference_run, ctol):
    if len(fourbar_runs) < 2:
        pytest.skip("fewer than two engines can pin a point")
    exact = reference_run(fourbar, cmf(), fourbar_target, 5.0, 1e-3)
    names = sorted(fourbar_runs)
    pairwise = {
        (a, b): float(np.max(np.abs(fourbar_runs[a].q - fourbar_runs[b].q)))
        for i, a in enumerate(names)
        for b in names[i + 1 :]
    }
    vs_reference = {e: float(np.max(np.abs(fourbar_runs[e].q - exact))) for e in names}
    assert max(pairwise.values()) <= ctol["cross_engine"], pairwise
    assert max(vs_reference.values()) <= ctol["vs_reference"], vs_reference


@pytest.mark.parametrize("engine", ENGINES)
def test_rho_removes_constraint_space_torque(engine, fourbar, fourbar_target, cmf, constraint_torque, ctol):
    """Eq. 58: without rho the torque the constraint absorbs (P_Phi u) keeps the transient's residue and,
    with noise, drifts; rho > 0 decays it and bounds it, at no cost in tracking."""
    _needs(engine, CAP_PIN_POINT)
    rhos = (0.0, 50.0)
    # one batch: per rho, finite differences; the ideal estimator without and with noise 1e-5 rad
    runs = [(cmf(rho), {}) for rho in rhos]
    runs += [(cmf(rho, "ideal"), noise) for rho in rhos for noise in ({}, {"noise_std": 1e-5, "seed": 1})]
    trajectories = _run_batch(fourbar, engine, runs, fourbar_target)
    norms, iae = {}, {}
    for rho, traj in zip(rhos, trajectories[:2]):
        norms[rho] = np.linalg.norm(constraint_torque(fourbar, traj), axis=1)
        iae[rho] = float(np.abs(traj.error[:-1]).sum() * 1e-3)
    assert norms[0.0][-1] >= ctol["rho0_final_over_peak_min"] * norms[0.0].max(), (norms[0.0][-1], norms[0.0].max())
    assert norms[50.0][-1] <= ctol["rho_final_over_peak_max"] * norms[50.0].max(), (norms[50.0][-1], norms[50.0].max())
    assert max(iae.values()) <= ctol["iae_ratio"] * min(iae.values()), iae

    # noise 1e-5 rad with the ideal estimator: the noise integrates through kp into u; compare with the
    # noise-free run of the same controller to isolate the noise-induced constraint-space torque
    drift = {}
    for i, rho in enumerate(rhos):
        clean, noisy = (constraint_torque(fourbar, traj) for traj in trajectories[2 + 2 * i : 4 + 2 * i])
        drift[rho] = float(np.linalg.norm(noisy[-1] - clean[-1]))
    assert drift[0.0] >= ctol["noise_rho_ratio_min"] * drift[50.0], drift
    assert drift[50.0] <= ctol["noise_rho_bound"], drift


@pytest.mark.parametrize("engine", ENGINES)
def test_set_state_keeps_anchor_world_fixed(engine, fourbar, ctol):
    """A second feasible state set after construction must not move the pinned anchor."""
    _needs(engine, CAP_PIN_POINT)
    model = fourbar.constraint_model()
    other = model.project(np.array(fourbar.q0) + [-0.4, 0.0, 0.0])
    sim = harness.make_engine(engine, fourbar)
    try:
        sim.set_state(other, np.zeros(3))
        sim.step(fourbar.reference().gravity(other), 200)
        q, _ = sim.get_state()
    finally:
        sim.close()
    assert model.violation(q) <= ctol["violation_fourbar"], model.violation(q)


@pytest.mark.parametrize("engine", _COUPLED_ENGINES)
def test_couple_joints_convention(engine, ctol):
    """q_b = ratio q_a + offset with ratio != 1 and an offset: the engine holds the same phi as Pinocchio."""
    _needs(engine, CAP_COUPLE_JOINTS)
    plant = plants.get("pendulum3").with_(
        name="coupled_2x", constraints=(CoupleJoints("joint1", "joint3", ratio=2.0, offset=0.1),)
    )
    model = plant.constraint_model()
    q0 = model.project([0.2, 0.1, 0.0])
    sim = harness.make_engine(engine, plant)
    try:
        sim.set_state(q0, np.zeros(3))
        sim.step(np.array([0.5, -0.3, 0.2]), 500)
        q, _ = sim.get_state()
    finally:
        sim.close()
    moved = np.max(np.abs(q - q0))
    assert moved > 0.05  # the coupled mode really moved (measured 0.17 rad)
    # measured |phi|: MuJoCo 5.3e-7, PyBullet 7.3e-10, DART 2.2e-3 (its coupler, see _DART_COUPLER)
    assert model.violation(q) <= ctol["violation_coupled"], model.violation(q)


@pytest.mark.parametrize("engine", ENGINES)
def test_constraint_settings_recorded(engine):
    plant = plants.get("fourbar")
    sim = harness.make_engine(engine, plant)
    try:
        record = sim.settings_record()
    finally:
        sim.close()
    assert "constraints" in record, record.keys()
    assert any("constraint" in line for line in record["neutralised_defaults"])


def test_unsupported_constraint_is_refused(engine_name):
    class Weld:  # a constraint type no engine knows
        def check(self, plant):
            pass

        def describe(self):
            return {"type": "Weld"}

    plant = plants.get("pendulum3").with_(name="welded", constraints=(Weld(),))
    with pytest.raises(UnsupportedFeatureError, match=f"engine '{engine_name}' cannot enforce constraint"):
        harness.make_engine(engine_name, plant)


def test_dart_refuses_a_prismatic_mimic(monkeypatch):
    """DART couples only revolute joint_b (its MIMIC torque is re-applied as a moment pair)."""
    import dartpy

    from harness.engines.dart_engine import DartEngine

    monkeypatch.setattr(dartpy.dynamics, "RevoluteJoint", type("NotThisJoint", (), {}))
    with pytest.raises(UnsupportedFeatureError, match="engine 'dart' cannot couple 'joint2'"):
        DartEngine(plants.get("pendulum3_coupled"))


#: The motion part of a constrained step's acceleration (M-orthogonal projection onto Ker J) against eq. 32:
#: measured 4e-14 (DART), 2e-13 (MuJoCo), 1.8e-11 (PyBullet) relative over 20 feasible states.
CONSTRAINED_AUDIT_REL = 1e-9


@pytest.mark.engines
@pytest.mark.parametrize("plant_name", ["fourbar", "pendulum3_coupled"])
def test_constrained_audit_motion_part(engine_name, plant_name):
    result = harness.audit(plant_name, engine_name)
    assert result.constrained_qdd_rel_err <= CONSTRAINED_AUDIT_REL, result
    assert result.constraint_formulation_rel_err is not None  # reported, formulation-dependent
