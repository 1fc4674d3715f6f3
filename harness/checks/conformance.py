"""The engine conformance kit: what every engine must do to take part in cross-validation.

Authors of a new engine run it from their own tests, either check by check::

    from harness.checks.conformance import check_engine
    def test_my_engine_conforms():
        check_engine("my_engine")

or as a test class whose every method is one check (fsspec-style)::

    from harness.checks.conformance import EngineConformance
    class TestMyEngine(EngineConformance):
        engine = "my_engine"

A check that does not apply to the engine (the audit without the ``audit`` capability, a constraint, joint
limits or contact it does not declare) raises ``unittest.SkipTest`` with the reason, which pytest and unittest
report as a skip: a check never passes silently. Every check is shown to fail on a deliberately broken engine
(``tests/engines/test_conformance_kit_fails.py``), and the built-in engines pass it
(``tests/engines/test_conformance.py``).

Tolerances (:class:`ConformanceTolerances`) are the agreement a correctly set-up engine reaches on
contact-free plants (docs/engines.md): relative 1e-9 on M and bias, 1e-8 on forward dynamics, 1e-8 rad over
a 2 s free swing and a 0.5 s driven run against Pinocchio stepped by the same semi-implicit Euler rule; the
constraint bounds are measured on the built-in engines (next to each field). The checks of joint limits and
contact (:mod:`harness.checks.conformance_contact`) run only for an engine declaring ``joint_limits`` or
``contact``.
"""

from __future__ import annotations

import unittest
from typing import Any, Callable

import numpy as np

from harness.checks.conformance_base import (
    DEFAULT_TOLERANCES,
    ConformanceTolerances,
    engine_run,
    plant_of,
    reference_run,
    skip_check,
)
from harness.checks.conformance_contact import check_contact, check_joint_limits
from harness.engines import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_PIN_POINT,
    EngineSettings,
    EngineSettingsError,
    PhysicsError,
    UnsupportedFeatureError,
    get_engine_class,
    make_engine,
)

#: The names other modules import from here (the tolerances live in conformance_base, the contact checks in
#: conformance_contact).
__all__ = [
    "CHECKS",
    "DEFAULT_TOLERANCES",
    "ConformanceTolerances",
    "EngineConformance",
    "check_audit",
    "check_capabilities",
    "check_constraints",
    "check_contact",
    "check_determinism",
    "check_divergence",
    "check_engine",
    "check_free_swing",
    "check_joint_limits",
    "check_protocol",
    "check_settings",
    "check_torque_response",
    "run_check",
]

#: The free-swing start used by the checks (pendulum3: a smooth, non-trivial state), rad and rad/s.
SWING_Q0 = (0.5, -0.3, 0.8)
SWING_QD0 = (0.2, -0.5, 1.0)
#: check_torque_response: a damped plant (arm4: 0.05 N m s/rad on shoulder_pitch) driven for this long (s)
#: by torques held over this many physics steps per step() call; arm4 is chaotic past ~1 s (docs/engines.md)
DRIVEN_PLANT = "arm4"
DRIVEN_SECONDS = 0.5
DRIVEN_HOLD_STEPS = 5
#: check_settings: a time step and a gravity unlike the defaults (s, m/s^2)
OTHER_DT = 5e-4
OTHER_GRAVITY = (0.8, -0.5, -4.0)
#: check_constraints: the pinned plant and a coupling q3 = 2 q1 + 0.1 on pendulum3, run for these many seconds
PIN_PLANT = "fourbar"
CONSTRAINT_SECONDS = 0.5


def _swing_start(plant):
    if plant.n == 3:
        return np.array(SWING_Q0), np.array(SWING_QD0)
    rng = np.random.default_rng(7)
    return np.array(plant.q0) + rng.uniform(-0.3, 0.3, plant.n), rng.uniform(-0.5, 0.5, plant.n)


def _driving_torques(plant, calls: int, dt_call: float) -> np.ndarray:
    """(calls, n) N m: a different sine per joint, large enough to move every joint by ~0.1 rad."""
    t = np.arange(calls)[:, None] * dt_call
    joint = np.arange(plant.n)[None, :]
    return 0.8 * np.sin(2 * np.pi * (1.0 + 0.7 * joint) * t + joint)


def check_protocol(engine: str, plant="pendulum3") -> None:
    """Class attributes, construction, state round trip, fresh arrays, settings record (with every declared
    option), close()."""
    cls = get_engine_class(engine)
    for attribute in ("name", "capabilities", "integrators", "options"):
        assert hasattr(cls, attribute), f"engine {engine!r}: class attribute {attribute!r} missing"
    assert cls.name == engine, f"engine class name {cls.name!r} differs from its registry name {engine!r}"
    assert "euler" in cls.integrators, f"engine {engine!r} must offer the semi-implicit 'euler' integrator"
    plant = plant_of(plant)
    sim = make_engine(engine, plant)
    try:
        q, qd = sim.get_state()
        assert np.array_equal(q, plant.q0) and np.array_equal(qd, plant.qd0), (
            f"engine {engine!r} does not start at the plant's q0, qd0"
        )
        q = np.linspace(-0.4, 0.6, plant.n)
        qd = np.linspace(0.3, -0.2, plant.n)
        sim.set_state(q, qd)
        got_q, got_qd = sim.get_state()
        assert got_q.shape == (plant.n,) and got_qd.shape == (plant.n,), (
            f"engine {engine!r}: get_state shapes {got_q.shape}, {got_qd.shape}"
        )
        assert np.allclose(got_q, q, atol=1e-12) and np.allclose(got_qd, qd, atol=1e-12), (
            f"engine {engine!r}: set_state/get_state round trip failed"
        )
        got_q[:], got_qd[:] = 99.0, 99.0  # get_state must hand out fresh arrays
        again_q, again_qd = sim.get_state()
        assert not (np.allclose(again_q, 99.0) or np.allclose(again_qd, 99.0)), (
            f"engine {engine!r}: get_state returned a view of its internal state"
        )
        sim.step(np.zeros(plant.n))
        stepped = sim.get_state()
        stepped[0][:] = 99.0
        assert not np.allclose(sim.get_state()[0], 99.0), (
            f"engine {engine!r}: get_state after step returned a view of its internal state"
        )
        record = sim.settings_record()
        for key in ("engine", "version", "settings", "neutralised_defaults"):
            assert key in record, f"engine {engine!r}: settings_record() lacks {key!r}"
        recorded = record["settings"].get("options", {})
        missing = sorted(set(cls.options) - set(recorded))
        assert not missing, f"engine {engine!r}: settings_record() does not record option(s) {', '.join(missing)}"
    finally:
        sim.close()
    sim.close()  # idempotent


def check_audit(engine: str, plant="pendulum3", tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> None:
    """The engine's own M, bias and forward dynamics equal Pinocchio's (skipped without the audit capability)."""
    from harness.checks.audit import audit

    if CAP_AUDIT not in get_engine_class(engine).capabilities:
        skip_check(f"engine {engine!r} does not declare capability {CAP_AUDIT!r}: its own model cannot be audited")
    result = audit(plant_of(plant), engine)
    assert result.mass_rel_err <= tolerances.mass_rel, (
        f"engine {engine!r}: mass matrix rel. error {result.mass_rel_err:.3g}"
    )
    assert result.bias_rel_err <= tolerances.bias_rel, f"engine {engine!r}: bias rel. error {result.bias_rel_err:.3g}"
    assert result.qdd_rel_err <= tolerances.qdd_rel, (
        f"engine {engine!r}: forward dynamics rel. error {result.qdd_rel_err:.3g}"
    )


def check_free_swing(
    engine: str,
    plant="pendulum3",
    seconds: float = 2.0,
    dt: float = 1e-3,
    tolerances: ConformanceTolerances = DEFAULT_TOLERANCES,
) -> float:
    """A free swing matches Pinocchio stepped by semi-implicit Euler; returns the max deviation (rad)."""
    plant = plant_of(plant)
    q0, qd0 = _swing_start(plant)
    torques = np.zeros((int(round(seconds / dt)), plant.n))
    got = engine_run(engine, plant, q0, qd0, torques, settings=EngineSettings(dt=dt))
    expected = reference_run(plant, q0, qd0, torques, 1, dt)
    assert np.ptp(expected, axis=0).min() > 0.1, "the free swing does not move every joint: it would prove nothing"
    deviation = float(np.max(np.abs(got - expected)))
    assert deviation <= tolerances.free_swing, (
        f"engine {engine!r}: free swing deviates {deviation:.3g} rad from the discrete reference"
    )
    return deviation


def check_torque_response(
    engine: str, plant=DRIVEN_PLANT, tolerances: ConformanceTolerances = DEFAULT_TOLERANCES
) -> float:
    """Torques held over several physics steps per call (a zero-order hold), on a plant with joint damping,
    match the discrete reference; returns the max deviation (rad)."""
    plant = plant_of(plant)
    dt = 1e-3
    calls = int(round(DRIVEN_SECONDS / (DRIVEN_HOLD_STEPS * dt)))
    torques = _driving_torques(plant, calls, DRIVEN_HOLD_STEPS * dt)
    q0, qd0 = np.array(plant.q0), np.zeros(plant.n)
    got = engine_run(engine, plant, q0, qd0, torques, hold=DRIVEN_HOLD_STEPS, settings=EngineSettings(dt=dt))
    expected = reference_run(plant, q0, qd0, torques, DRIVEN_HOLD_STEPS, dt)
    unforced = reference_run(plant, q0, qd0, np.zeros_like(torques), DRIVEN_HOLD_STEPS, dt)
    assert np.max(np.abs(expected - unforced)) > 0.05, "the driving torques barely act: the check would prove nothing"
    deviation = float(np.max(np.abs(got - expected)))
    assert deviation <= tolerances.driven, (
        f"engine {engine!r}: torques held over {DRIVEN_HOLD_STEPS} steps give a run {deviation:.3g} rad off the "
        f"discrete reference"
    )
    return deviation


def check_settings(engine: str, plant="pendulum3", tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> None:
    """The time step and gravity given act (a swing at dt = 0.5 ms under another gravity matches the discrete
    reference with those), and an unknown setting is refused with the valid ones listed."""
    plant = plant_of(plant)
    q0, qd0 = _swing_start(plant)
    torques = np.zeros((int(round(0.5 / OTHER_DT)), plant.n))
    settings = EngineSettings(dt=OTHER_DT, gravity=OTHER_GRAVITY)
    got = engine_run(engine, plant, q0, qd0, torques, settings=settings)
    expected = reference_run(plant, q0, qd0, torques, 1, OTHER_DT, gravity=OTHER_GRAVITY)
    deviation = float(np.max(np.abs(got - expected)))
    assert deviation <= tolerances.driven, (
        f"engine {engine!r}: with dt = {OTHER_DT} s and gravity {OTHER_GRAVITY} the swing is {deviation:.3g} rad off "
        f"the reference"
    )
    try:
        make_engine(engine, plant, integrater="rk4").close()
    except EngineSettingsError as exc:
        message = str(exc)
        assert engine in message and "integrater" in message and "integrator" in message and "\n" not in message, (
            f"engine {engine!r}: the unknown-setting error should name the engine, the key and the valid keys: "
            f"{message}"
        )
    else:
        raise AssertionError(f"engine {engine!r}: the unknown setting 'integrater' was accepted")


def check_determinism(engine: str, plant="pendulum3") -> None:
    """With every integrator the engine declares, two fresh engines and one engine re-run after set_state give
    bit-identical trajectories (a warm start or cache that set_state does not reset shows in the re-run)."""
    plant = plant_of(plant)
    q0, qd0 = _swing_start(plant)
    for integrator in get_engine_class(engine).integrators:
        # other integrators at 10 ms: an adaptive one (the reference's DOP853) then takes several internal steps
        # per call and carries its step size from call to call (at 1 ms one internal step covers a call)
        settings = EngineSettings(integrator=integrator, dt=1e-3 if integrator == "euler" else 1e-2)
        torques = np.zeros((300 if integrator == "euler" else 60, plant.n))
        first = engine_run(engine, plant, q0, qd0, torques, settings=settings)
        second = engine_run(engine, plant, q0, qd0, torques, settings=settings)
        assert np.array_equal(first, second), (
            f"engine {engine!r} ({integrator}): two identical runs differ by {np.max(np.abs(first - second)):.3g} rad"
        )
        sim = make_engine(engine, plant, settings)
        try:
            runs = []
            for _ in range(2):
                sim.set_state(q0, qd0)
                run = []
                for tau in torques:
                    sim.step(tau)
                    run.append(sim.get_state()[0])
                runs.append(np.array(run))
        finally:
            sim.close()
        assert np.array_equal(runs[0], runs[1]), (
            f"engine {engine!r} ({integrator}): re-running on the same instance after set_state changed the run by "
            f"{np.max(np.abs(runs[0] - runs[1])):.3g} rad"
        )


def check_divergence(engine: str, plant="pendulum3") -> None:
    """A runaway raises PhysicsError and the state shows it (never a silent reset); a non-finite torque raises
    PhysicsError."""
    plant = plant_of(plant)
    sim = make_engine(engine, plant)
    try:
        try:
            for _ in range(200):
                sim.step(np.full(plant.n, 1e9))
        except PhysicsError:
            pass
        else:
            raise AssertionError(f"engine {engine!r}: 1e9 N m for 200 steps did not raise PhysicsError")
        q, qd = sim.get_state()
        s = sim.settings
        finite = np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
        within = finite and np.max(np.abs(q)) <= s.max_abs_q and np.max(np.abs(qd)) <= s.max_abs_qd
        assert not within, (
            f"engine {engine!r}: after the PhysicsError the state is back within bounds (q = {q}): a silent reset"
        )
    finally:
        sim.close()
    sim = make_engine(engine, plant)
    try:
        for bad in (np.nan, np.inf):
            try:
                sim.step(np.full(plant.n, bad))
            except PhysicsError:
                continue
            raise AssertionError(f"engine {engine!r}: a torque of {bad} did not raise PhysicsError")
    finally:
        sim.close()


class _NoSuchConstraint:
    """A constraint type no engine knows."""

    def check(self, plant) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {"type": "NoSuchConstraint"}


def check_capabilities(engine: str, plant="pendulum3") -> None:
    """Every declared integrator builds; an unknown integrator and a constraint the engine has no capability
    for raise UnsupportedFeatureError naming the engine."""
    cls = get_engine_class(engine)
    plant = plant_of(plant)
    for integrator in cls.integrators:
        make_engine(engine, plant, EngineSettings(integrator=integrator)).close()
    try:
        make_engine(engine, plant, EngineSettings(integrator="no-such-integrator")).close()
    except UnsupportedFeatureError as exc:
        assert engine in str(exc), (
            f"engine {engine!r}: the unsupported-integrator error does not name the engine: {exc}"
        )
    else:
        raise AssertionError(f"engine {engine!r}: an unknown integrator was accepted")
    constrained = plant.with_(name=f"{plant.name}_unknown_constraint", constraints=(_NoSuchConstraint(),))
    try:
        make_engine(engine, constrained).close()
    except UnsupportedFeatureError as exc:
        assert engine in str(exc) and "NoSuchConstraint" in str(exc), (
            f"engine {engine!r}: the error does not name engine and constraint: {exc}"
        )
    else:
        raise AssertionError(f"engine {engine!r}: a constraint of an unknown type was accepted (and so ignored)")


def _coupled_plant():
    import plants
    from plants.constraints import CoupleJoints

    return plants.get("pendulum3").with_(
        name="conformance_coupled", constraints=(CoupleJoints("joint1", "joint3", ratio=2.0, offset=0.1),)
    )


def _constraint_run(engine: str, plant, q_start, tau) -> tuple[float, float]:
    """(max ||phi|| sampled every 10 physics steps, max |q - q_start|) of a run holding ``tau`` for
    CONSTRAINT_SECONDS from the feasible state ``q_start`` at rest, set after construction."""
    model = plant.constraint_model()
    sim = make_engine(engine, plant)
    try:
        sim.set_state(q_start, np.zeros(plant.n))
        worst, moved = 0.0, 0.0
        for _ in range(int(round(CONSTRAINT_SECONDS / (10 * sim.settings.dt)))):
            sim.step(tau, 10)
            q = sim.get_state()[0]
            worst, moved = max(worst, model.violation(q)), max(moved, float(np.max(np.abs(q - q_start))))
    finally:
        sim.close()
    return worst, moved


def check_constraints(engine: str, tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> dict[str, float]:
    """The constraints the engine declares hold while the plant moves: the fourbar's pin (CAP_PIN_POINT, from a
    second feasible pose set after construction, so the anchor must stay world-fixed) and a coupling
    q3 = 2 q1 + 0.1 on pendulum3 (CAP_COUPLE_JOINTS: ratio and offset conventions). Returns the measured
    violations; skipped for an engine that declares neither."""
    import plants

    capabilities = get_engine_class(engine).capabilities
    if not {CAP_PIN_POINT, CAP_COUPLE_JOINTS} & capabilities:
        skip_check(f"engine {engine!r} declares neither {CAP_PIN_POINT!r} nor {CAP_COUPLE_JOINTS!r}")
    measured = {}
    if CAP_PIN_POINT in capabilities:
        fourbar = plants.get(PIN_PLANT)
        start = fourbar.project(np.array(fourbar.q0) + [-0.3, 0.0, 0.0])
        worst, moved = _constraint_run(engine, fourbar, start, fourbar.reference().gravity(start) + [0.4, 0.0, 0.0])
        assert moved > 0.05, (
            f"engine {engine!r}: the pinned fourbar moved only {moved:.3g} rad: the check would prove nothing"
        )
        assert worst <= tolerances.pin_violation, (
            f"engine {engine!r}: the pin is {worst:.3g} m off (bound {tolerances.pin_violation:g} m)"
        )
        measured["pin_violation"] = worst
    if CAP_COUPLE_JOINTS in capabilities:
        coupled = _coupled_plant()
        start = coupled.project([0.2, 0.1, 0.0])
        worst, moved = _constraint_run(engine, coupled, start, np.array([0.5, -0.3, 0.2]))
        assert moved > 0.05, (
            f"engine {engine!r}: the coupled pendulum moved only {moved:.3g} rad: the check would prove nothing"
        )
        assert worst <= tolerances.coupling_violation, (
            f"engine {engine!r}: the coupling q3 = 2 q1 + 0.1 is {worst:.3g} rad off (bound "
            f"{tolerances.coupling_violation:g} rad)"
        )
        measured["coupling_violation"] = worst
    return measured


CHECKS: dict[str, Callable[..., Any]] = {
    "protocol": check_protocol,
    "audit": check_audit,
    "free_swing": check_free_swing,
    "torque_response": check_torque_response,
    "settings": check_settings,
    "determinism": check_determinism,
    "divergence": check_divergence,
    "capabilities": check_capabilities,
    "constraints": check_constraints,
    "joint_limits": check_joint_limits,
    "contact": check_contact,
}
_WITH_TOLERANCES = {"audit", "free_swing", "torque_response", "settings", "constraints"}
#: the checks that bring their own plants
_OWN_PLANT = {"constraints", "torque_response", "joint_limits", "contact"}


def run_check(name: str, engine: str, plant="pendulum3", tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> Any:
    """Run conformance check ``name`` (a key of CHECKS) on ``engine`` with the kit's plant for it."""
    check = CHECKS[name]
    if name in _OWN_PLANT:
        return check(engine, tolerances=tolerances)
    if name in _WITH_TOLERANCES:
        return check(engine, plant, tolerances=tolerances)
    return check(engine, plant)


def check_engine(
    engine: str, plant="pendulum3", tolerances: ConformanceTolerances = DEFAULT_TOLERANCES
) -> dict[str, str]:
    """Run every conformance check; raise AssertionError with the first failure. Returns check -> "passed"
    or "skipped: <reason>" (a check that does not apply never counts as passed)."""
    outcome = {}
    for name in CHECKS:
        try:
            run_check(name, engine, plant, tolerances)
        except unittest.SkipTest as exc:
            outcome[name] = f"skipped: {exc}"
        else:
            outcome[name] = "passed"
    return outcome


class EngineConformance:
    """Inherit, set ``engine`` (and optionally ``plant``, ``tolerances``), and pytest runs each check as a test."""

    engine: str = ""
    plant: str = "pendulum3"
    tolerances: ConformanceTolerances = DEFAULT_TOLERANCES

    def test_protocol(self):
        check_protocol(self.engine, self.plant)

    def test_audit(self):
        check_audit(self.engine, self.plant, self.tolerances)

    def test_free_swing(self):
        check_free_swing(self.engine, self.plant, tolerances=self.tolerances)

    def test_torque_response(self):
        check_torque_response(self.engine, tolerances=self.tolerances)

    def test_settings(self):
        check_settings(self.engine, self.plant, tolerances=self.tolerances)

    def test_determinism(self):
        check_determinism(self.engine, self.plant)

    def test_divergence(self):
        check_divergence(self.engine, self.plant)

    def test_capabilities(self):
        check_capabilities(self.engine, self.plant)

    def test_constraints(self):
        check_constraints(self.engine, tolerances=self.tolerances)

    def test_joint_limits(self):
        check_joint_limits(self.engine, tolerances=self.tolerances)

    def test_contact(self):
        check_contact(self.engine, tolerances=self.tolerances)
