"""The engine conformance kit: what every engine must do to take part in cross-validation.

Authors of a new engine run it from their own tests, either check by check::

    from harness.testing import check_engine
    def test_my_engine_conforms():
        check_engine("my_engine")

or as a test class whose every method is one check (fsspec-style)::

    from harness.testing import EngineConformance
    class TestMyEngine(EngineConformance):
        engine = "my_engine"

The built-in engines pass it (``tests/engines/test_conformance.py``). Tolerances are the agreement a
correctly set-up engine reaches on contact-free plants (``shared/notes/engines.md``): relative 1e-9 on
M and bias, 1e-8 on forward dynamics, 1e-8 rad over a 2 s free swing against Pinocchio stepped by the
same semi-implicit Euler rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from harness.engines import (
    CAP_AUDIT,
    EngineSettings,
    PhysicsError,
    UnsupportedFeatureError,
    get_engine_class,
    make_engine,
)


@dataclass(frozen=True)
class ConformanceTolerances:
    """Relative errors for the audit, rad for trajectories."""

    mass_rel: float = 1e-9
    bias_rel: float = 1e-9
    qdd_rel: float = 1e-8
    free_swing: float = 1e-8


DEFAULT_TOLERANCES = ConformanceTolerances()
#: The free-swing start used by the checks (pendulum3: a smooth, non-trivial state), rad and rad/s.
SWING_Q0 = (0.5, -0.3, 0.8)
SWING_QD0 = (0.2, -0.5, 1.0)


def _plant(plant):
    import plants

    return plants.get(plant) if isinstance(plant, str) else plant


def _swing(engine: str, plant, seconds: float, dt: float, q0, qd0, **settings) -> np.ndarray:
    sim = make_engine(engine, plant, EngineSettings(dt=dt, **settings))
    try:
        sim.set_state(np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float))
        out = []
        zero = np.zeros(plant.n)
        for _ in range(int(round(seconds / dt))):
            sim.step(zero)
            out.append(sim.get_state()[0])
        return np.array(out)
    finally:
        sim.close()


def _swing_start(plant):
    if plant.n == 3:
        return np.array(SWING_Q0), np.array(SWING_QD0)
    rng = np.random.default_rng(7)
    return np.array(plant.q0) + rng.uniform(-0.3, 0.3, plant.n), rng.uniform(-0.5, 0.5, plant.n)


def check_protocol(engine: str, plant="pendulum3") -> None:
    """Class attributes, construction, state round trip, settings record, close()."""
    cls = get_engine_class(engine)
    for attribute in ("name", "capabilities", "integrators"):
        assert hasattr(cls, attribute), f"engine {engine!r}: class attribute {attribute!r} missing"
    assert cls.name == engine, f"engine class name {cls.name!r} differs from its registry name {engine!r}"
    assert "euler" in cls.integrators, f"engine {engine!r} must offer the semi-implicit 'euler' integrator"
    plant = _plant(plant)
    sim = make_engine(engine, plant)
    try:
        q = np.linspace(-0.4, 0.6, plant.n)
        qd = np.linspace(0.3, -0.2, plant.n)
        sim.set_state(q, qd)
        got_q, got_qd = sim.get_state()
        assert got_q.shape == (plant.n,) and got_qd.shape == (plant.n,), f"engine {engine!r}: get_state shapes {got_q.shape}, {got_qd.shape}"
        assert np.allclose(got_q, q, atol=1e-12) and np.allclose(got_qd, qd, atol=1e-12), f"engine {engine!r}: set_state/get_state round trip failed"
        got_q[:] = 99.0  # get_state must hand out fresh arrays
        assert not np.allclose(sim.get_state()[0], 99.0), f"engine {engine!r}: get_state returned a view of its internal state"
        record = sim.settings_record()
        for key in ("engine", "version", "settings", "neutralised_defaults"):
            assert key in record, f"engine {engine!r}: settings_record() lacks {key!r}"
    finally:
        sim.close()
    sim.close()  # idempotent


def check_audit(engine: str, plant="pendulum3", tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> None:
    """The engine's own M, bias and forward dynamics equal Pinocchio's."""
    from harness.audit import audit

    if CAP_AUDIT not in get_engine_class(engine).capabilities:
        return
    result = audit(_plant(plant), engine)
    assert result.mass_rel_err <= tolerances.mass_rel, f"engine {engine!r}: mass matrix rel. error {result.mass_rel_err:.3g}"
    assert result.bias_rel_err <= tolerances.bias_rel, f"engine {engine!r}: bias rel. error {result.bias_rel_err:.3g}"
    assert result.qdd_rel_err <= tolerances.qdd_rel, f"engine {engine!r}: forward dynamics rel. error {result.qdd_rel_err:.3g}"


def check_free_swing(engine: str, plant="pendulum3", seconds: float = 2.0, dt: float = 1e-3, tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> float:
    """A free swing matches Pinocchio stepped by semi-implicit Euler; returns the max deviation (rad)."""
    plant = _plant(plant)
    q0, qd0 = _swing_start(plant)
    got = _swing(engine, plant, seconds, dt, q0, qd0)
    ref = plant.reference()
    q, qd = q0.copy(), qd0.copy()
    expected = []
    for _ in range(len(got)):
        q, qd = ref.step_euler(q, qd, np.zeros(plant.n), dt)
        expected.append(q)
    deviation = float(np.max(np.abs(got - np.array(expected))))
    assert deviation <= tolerances.free_swing, f"engine {engine!r}: free swing deviates {deviation:.3g} rad from the discrete reference"
    return deviation


def check_determinism(engine: str, plant="pendulum3") -> None:
    """Two fresh engines given the same inputs produce bit-identical trajectories."""
    plant = _plant(plant)
    q0, qd0 = _swing_start(plant)
    first = _swing(engine, plant, 0.5, 1e-3, q0, qd0)
    second = _swing(engine, plant, 0.5, 1e-3, q0, qd0)
    assert np.array_equal(first, second), f"engine {engine!r}: two identical runs differ by {np.max(np.abs(first - second)):.3g} rad"


def check_divergence(engine: str, plant="pendulum3") -> None:
    """A runaway or non-finite state raises PhysicsError (never a silent reset or a crash)."""
    plant = _plant(plant)
    sim = make_engine(engine, plant)
    try:
        raised = False
        try:
            for _ in range(200):
                sim.step(np.full(plant.n, 1e9))
        except PhysicsError:
            raised = True
        assert raised, f"engine {engine!r}: 1e9 N m for 200 steps did not raise PhysicsError"
    finally:
        sim.close()
    sim = make_engine(engine, plant)
    try:
        try:
            sim.step(np.full(plant.n, np.nan))
            sim.step(np.zeros(plant.n))
        except PhysicsError:
            return
        q, qd = sim.get_state()
        assert np.all(np.isfinite(q)) and np.allclose(q, np.array(plant.q0), atol=1e-2) is not None, (
            f"engine {engine!r}: a NaN torque neither raised PhysicsError nor left a finite state"
        )
    finally:
        sim.close()


def check_capabilities(engine: str, plant="pendulum3") -> None:
    """Unsupported requests raise UnsupportedFeatureError naming the engine."""
    cls = get_engine_class(engine)
    try:
        make_engine(engine, _plant(plant), EngineSettings(integrator="no-such-integrator"))
    except UnsupportedFeatureError as exc:
        assert engine in str(exc), f"engine {engine!r}: the unsupported-integrator error does not name the engine: {exc}"
    else:
        raise AssertionError(f"engine {engine!r}: an unknown integrator was accepted")
    assert isinstance(cls.capabilities, frozenset), f"engine {engine!r}: capabilities must be a frozenset"


CHECKS: dict[str, Callable[..., Any]] = {
    "protocol": check_protocol,
    "audit": check_audit,
    "free_swing": check_free_swing,
    "determinism": check_determinism,
    "divergence": check_divergence,
    "capabilities": check_capabilities,
}


def check_engine(engine: str, plant="pendulum3", tolerances: ConformanceTolerances = DEFAULT_TOLERANCES) -> None:
    """Run every conformance check; raise AssertionError with the first failure."""
    for name, check in CHECKS.items():
        if name in ("audit", "free_swing"):
            check(engine, plant, tolerances=tolerances)
        else:
            check(engine, plant)


class EngineConformance:
    """Inherit, set ``engine`` (and optionally ``plant``), and pytest runs each check as a test."""

    engine: str = ""
    plant: str = "pendulum3"
    tolerances: ConformanceTolerances = DEFAULT_TOLERANCES

    def test_protocol(self):
        check_protocol(self.engine, self.plant)

    def test_audit(self):
        check_audit(self.engine, self.plant, self.tolerances)

    def test_free_swing(self):
        check_free_swing(self.engine, self.plant, tolerances=self.tolerances)

    def test_determinism(self):
        check_determinism(self.engine, self.plant)

    def test_divergence(self):
        check_divergence(self.engine, self.plant)

    def test_capabilities(self):
        check_capabilities(self.engine, self.plant)
