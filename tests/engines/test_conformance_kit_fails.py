"""The conformance kit can fail: every check fails on an engine broken the way that check is meant to catch.

Each broken engine is a small subclass of the reference engine (Pinocchio, no simulator) or of MuJoCo with
ONE defect. The whole matrix (every check on every broken engine) is computed once; the tests read it.
The healthy reference engine passes every check on the same kit, but for joint limits and contact, which it does
not declare (visible skips); healthy MuJoCo passes those. The checks of joint limits and contact each judge three
properties: a broken engine for each property fails with that property's message.
"""

from __future__ import annotations

import unittest
from dataclasses import replace

import numpy as np
import pytest

from harness.checks.conformance import CHECKS, check_audit, check_divergence, check_engine, run_check
from harness.engines import (
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    EngineSettings,
    register_engine,
    unregister_engine,
)
from harness.engines.reference_engine import ReferenceEngine

_ENTROPY = np.random.default_rng()  # unseeded on purpose: the nondeterministic engine draws from it


class LeaksStateViews(ReferenceEngine):
    """get_state hands out the engine's own arrays: a caller editing them moves the simulation."""

    name = "broken_leaks_state"

    def _read_state(self):
        return self._q, self._qd


class WrongMassMatrix(ReferenceEngine):
    """Its mass matrix carries an armature of 0.01 kg m^2 (MuJoCo's common setting) that its dynamics lack."""

    name = "broken_mass_matrix"

    def mass_matrix(self, q):
        return super().mass_matrix(q) + 0.01 * np.eye(self.n)


class ExplicitEuler(ReferenceEngine):
    """Steps q with the OLD velocity (explicit Euler), not the semi-implicit rule every engine shares."""

    name = "broken_integration_rule"

    def _physics_step(self):
        dt = self.settings.dt
        qdd = self._qdd(self._q, self._qd, self._tau)
        self._q = self._q + dt * self._qd
        self._qd = self._qd + dt * qdd


class IgnoresTorque(ReferenceEngine):
    """Drops the commanded torque (as a default velocity motor or an actuator clamp would)."""

    name = "broken_ignores_torque"

    def _apply_torque(self, tau):
        self._tau = np.zeros(self.n)


class IgnoresGravitySetting(ReferenceEngine):
    """Builds its model with the default gravity whatever the settings say, and records the settings given."""

    name = "broken_ignores_gravity"

    def __init__(self, plant, settings=None):
        asked = settings or EngineSettings()
        super().__init__(plant, replace(asked, gravity=EngineSettings().gravity))
        self.settings = asked


class Nondeterministic(ReferenceEngine):
    """Adds 1e-12 rad/s of unseeded noise to q' every step (as uninitialised scratch memory would)."""

    name = "broken_nondeterministic"

    def _physics_step(self):
        super()._physics_step()
        self._qd = self._qd + 1e-12 * _ENTROPY.standard_normal(self.n)


class StaleWarmStart(ReferenceEngine):
    """set_state keeps DOP853's step size from the previous run (a warm start not reset): a re-run on the same
    instance differs, two fresh engines do not. The kit before this change compared fresh engines only."""

    name = "broken_stale_warm_start"

    def _write_state(self, q, qd):
        first_step = self._first_step
        super()._write_state(q, qd)
        self._first_step = first_step


class SilentReset(ReferenceEngine):
    """Puts a runaway state silently back to q0, q'0 (what MuJoCo does unless mjDSBL_AUTORESET is set)."""

    name = "broken_silent_reset"

    def _physics_step(self):
        super()._physics_step()
        if np.max(np.abs(self._q)) > 100.0 or np.max(np.abs(self._qd)) > 100.0:
            self._q, self._qd = np.array(self.plant.q0, dtype=float), np.array(self.plant.qd0, dtype=float)


class FallsBackToEuler(ReferenceEngine):
    """Runs semi-implicit Euler for any integrator it does not have, instead of refusing it."""

    name = "broken_falls_back_to_euler"

    def __init__(self, plant, settings=None):
        settings = settings or EngineSettings()
        if settings.integrator not in self.integrators:
            settings = replace(settings, integrator="euler")
        super().__init__(plant, settings)


class IgnoresConstraints(ReferenceEngine):
    """Accepts PinPoint and CoupleJoints (and records them) but simulates the unconstrained tree."""

    name = "broken_ignores_constraints"

    def _constraint_model(self):
        return None


class WithoutAudit(ReferenceEngine):
    """A correct engine that does not declare the audit capability."""

    name = "broken_without_audit"
    capabilities = frozenset({CAP_INTEGRATORS, CAP_PIN_POINT, CAP_COUPLE_JOINTS})


def _mujoco_resetting_after_report():
    from harness.engines.mujoco_engine import MujocoEngine

    class ResetsAfterReporting(MujocoEngine):
        """MuJoCo with its autoreset left on: it raises PhysicsError (the warning is read) but the state is
        already back at the default pose. The kit before this change passed it (it only asked for the error)."""

        name = "broken_reset_after_report"

        def __init__(self, plant, settings=None):
            import mujoco

            super().__init__(plant, settings)
            self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)

    return ResetsAfterReporting


def _mujoco_contact_engines() -> list[type]:
    """MuJoCo subclasses that keep declaring joint_limits and contact, each with ONE contact defect (their targets:
    CONTACT_TARGETS)."""
    import mujoco

    from harness.engines.mujoco_engine import MujocoEngine

    class IgnoresLimits(MujocoEngine):
        """Builds the plant's limits and then switches them off (jnt_limited 0): the pendulum swings through."""

        name = "broken_ignores_limits"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            self.model.jnt_limited[:] = 0

    class LimitMargin(MujocoEngine):
        """A joint-limit margin of 0.05 rad (MuJoCo's jnt_margin): the limit acts before the joint reaches it."""

        name = "broken_limit_margin"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            self.model.jnt_margin[:] = 0.05

    class ClampsLimit(MujocoEngine):
        """No limit in the dynamics: q is clamped to the upper limit after each step and q' is left as it was (a
        kinematic clamp). The limit holds to 0 rad, but nothing pushes back: the implied limit torque is zero."""

        name = "broken_clamps_limit"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            self.model.jnt_limited[:] = 0
            self._upper = np.asarray(plant.position_limits, dtype=float)[:, 1]

        def _hold_torque(self, tau, n_steps):
            for _ in range(n_steps):
                super()._hold_torque(tau, 1)
                self.data.qpos[:] = np.minimum(self.data.qpos, self._upper)

    class IgnoresEnvironment(MujocoEngine):
        """Builds the environment and then disables contact (mjDSBL_CONTACT): the ball falls through the ground."""

        name = "broken_ignores_environment"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)

    class ContactMargin(MujocoEngine):
        """A contact margin of 1 cm on every geom (MuJoCo's geom_margin): contact acts, and rests, 1 cm early."""

        name = "broken_contact_margin"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            self.model.geom_margin[:] = 0.01

    class ClampsGround(MujocoEngine):
        """No contact in the dynamics: the ball's height is clamped at its radius after each step, its velocity
        left as it was. It rests on the ground to 0 m, but the ground pushes with no force."""

        name = "broken_clamps_ground"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
            self._floor = max(radius for _, _, radius in plant.collision_spheres) if plant.collision_spheres else None

        def _hold_torque(self, tau, n_steps):
            for _ in range(n_steps):
                super()._hold_torque(tau, 1)
                if self._floor is not None:  # ball_drop: q is the height of the sphere's centre
                    self.data.qpos[:] = np.maximum(self.data.qpos, self._floor)

    return [IgnoresLimits, LimitMargin, ClampsLimit, IgnoresEnvironment, ContactMargin, ClampsGround]


#: contact-broken engine -> (the check it must fail, what the failure message says: the property that broke)
CONTACT_TARGETS = {
    "broken_ignores_limits": ("joint_limits", "the limit does not hold"),
    "broken_limit_margin": ("joint_limits", "before contact the run is"),
    "broken_clamps_limit": ("joint_limits", "the implied limit torque at rest"),
    "broken_ignores_environment": ("contact", "not at rest on the surface"),
    "broken_contact_margin": ("contact", "the free fall before contact"),
    "broken_clamps_ground": ("contact", "the resting normal force"),
}
#: engines that must pass every check they apply to
HEALTHY = ("reference", "mujoco")


#: broken engine -> the check it must fail
TARGETS = {
    LeaksStateViews: "protocol",
    WrongMassMatrix: "audit",
    ExplicitEuler: "free_swing",
    IgnoresTorque: "torque_response",
    IgnoresGravitySetting: "settings",
    Nondeterministic: "determinism",
    StaleWarmStart: "determinism",
    SilentReset: "divergence",
    FallsBackToEuler: "capabilities",
    IgnoresConstraints: "constraints",
}


def _outcome(name: str, engine: str) -> tuple[str, str]:
    """("pass" | "fail" | "skip", the failure or skip message)."""
    try:
        run_check(name, engine)
    except AssertionError as exc:
        return "fail", str(exc)
    except unittest.SkipTest as exc:
        return "skip", str(exc)
    return "pass", ""


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    """{engine name: {check: ("pass" | "fail" | "skip", message)}} for every broken engine and the healthy ones."""
    import os

    classes = list(TARGETS)
    healthy = ["reference"]
    try:
        classes.append(_mujoco_resetting_after_report())
        classes += _mujoco_contact_engines()
        healthy.append("mujoco")
    except ImportError:  # pragma: no cover - MuJoCo missing
        pass
    here = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("kit"))  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    for cls in classes:
        register_engine(cls.name, cls)
    try:
        engines = [*healthy, *(c.name for c in classes)]
        return {engine: {check: _outcome(check, engine) for check in CHECKS} for engine in engines}
    finally:
        for cls in classes:
            unregister_engine(cls.name)
        os.chdir(here)


@pytest.fixture(scope="module")
def matrix(kit):
    """{engine name: {check: "pass" | "fail" | "skip"}}."""
    return {engine: {check: result for check, (result, _) in row.items()} for engine, row in kit.items()}


def test_the_healthy_reference_passes_every_check(matrix):
    """... but for joint limits and contact, which it does not declare: visible skips."""
    assert matrix["reference"] == {
        check: "skip" if check in ("joint_limits", "contact") else "pass" for check in CHECKS
    }


@pytest.mark.engines
def test_healthy_mujoco_passes_every_check(matrix):
    assert matrix["mujoco"] == {check: "pass" for check in CHECKS}


@pytest.mark.engines
@pytest.mark.parametrize("broken", list(CONTACT_TARGETS))
def test_contact_broken_engine_fails_its_property(kit, broken):
    check, says = CONTACT_TARGETS[broken]
    result, message = kit[broken][check]
    assert result == "fail" and says in message, (result, message)


def test_the_contact_checks_skip_an_engine_without_the_capability(kit):
    for check, capability in (("joint_limits", "joint_limits"), ("contact", "contact")):
        result, message = kit["reference"][check]
        assert result == "skip" and f"does not declare capability {capability!r}" in message, (result, message)


@pytest.mark.parametrize("broken", list(TARGETS), ids=lambda cls: cls.name)
def test_broken_engine_fails_its_check(matrix, broken):
    assert matrix[broken.name][TARGETS[broken]] == "fail", matrix[broken.name]


def test_every_check_fails_on_some_broken_engine(matrix):
    failing = {
        check
        for engine, row in matrix.items()
        if engine not in HEALTHY
        for check, result in row.items()
        if result == "fail"
    }
    assert failing == set(CHECKS), f"checks no broken engine fails: {set(CHECKS) - failing}"


@pytest.mark.engines
def test_a_reported_but_reset_divergence_fails(matrix):
    # the old check_divergence accepted any PhysicsError; now the state must still show the runaway
    assert matrix["broken_reset_after_report"]["divergence"] == "fail"


def test_each_broken_engine_fails_the_whole_kit(matrix):
    for engine, row in matrix.items():
        if engine not in HEALTHY:
            assert "fail" in row.values(), (engine, row)


def test_a_check_that_does_not_apply_is_a_visible_skip():
    """The old check_audit returned silently (a pass) for an engine without the audit capability."""
    register_engine(WithoutAudit.name, WithoutAudit)
    try:
        with pytest.raises(unittest.SkipTest, match="does not declare capability 'audit'"):
            check_audit(WithoutAudit.name)
        assert check_engine(WithoutAudit.name)["audit"].startswith("skipped: ")
    finally:
        unregister_engine(WithoutAudit.name)


def test_check_divergence_passes_the_real_engines_it_guards(engine_name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    check_divergence(engine_name)
