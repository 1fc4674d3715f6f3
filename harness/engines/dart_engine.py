"""DART backend (``dartpy``, camelCase API). The only module that imports ``dartpy``.

Traps handled here (each measured, see docs/engines.md):
- ``DartLoader.parseSkeleton`` gives a FLOATING root unless told FIXED, and returns ``None`` (instead of
  raising) for a bad file, a relative path or a missing mesh package: turned into EngineError.
- A link without ``<inertial>`` gets 1 kg: the engine URDF always writes one (``plants.urdf``).
- ``setPositions`` with a wrong-size vector only logs: sizes are checked here first.
- URDF limits are not enforced (a plant with ``limits == "keep"``: its position limits are, see
  :meth:`DartEngine._enforce_position_limits`); damping, Coulomb friction and springs are zeroed explicitly;
  actuators are FORCE type and torques go through ``setForces`` (``setCommands`` would clamp to effort).
- Forces are cleared by ``world.step()``: they are set before every step. Self-collision is off.
- Contact with a plant's environment (sleeping off, friction combined as the min, the PGS solver under "rigid"):
  :mod:`harness.engines.dart_contact`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, ClassVar

import dartpy as dart
import numpy as np

from harness.engines.base import (
    CAP_AUDIT,
    CAP_CONTACT,
    CAP_COUPLE_JOINTS,
    CAP_JOINT_LIMITS,
    CAP_PIN_POINT,
    BatchStepper,
    EngineBase,
    EngineError,
    EngineOption,
    EngineSettings,
    UnsupportedFeatureError,
    number,
)
from harness.engines.dart_contact import build_contact, contact_report
from harness.engines.stepper import LeftOutRows

#: DART's joint-limit constraint (``dart.constraint.JointConstraint``, process-wide statics of the class) per
#: ``EngineSettings.contact_preset``: error reduction per step (fraction), error allowance (rad), error reduction
#: velocity cap (rad/s), constraint force mixing. "default" is DART 6.20's own values. The limit is an LCP
#: constraint on the velocity that keeps q at the limit, so the ERP barely acts: on the one-link pendulum driven
#: into a 0.5 rad limit ERP 0.01 and 0.8 both stop it within 2e-12 rad of the limit on the step it is reached
#: (peak penetration 1.7e-12 rad at 1 ms), with no rebound, resting offset <= 1e-14 rad.
LIMIT_CONSTRAINT = {
    "rigid": {"erp": 0.8, "error_allowance": 0.0, "max_error_reduction_velocity": 10.0, "cfm": 1e-9},
    "default": {"erp": 0.01, "error_allowance": 0.0, "max_error_reduction_velocity": 10.0, "cfm": 1e-9},
}


def _load_skeleton(path: Path, package_dirs=()) -> "dart.dynamics.Skeleton":
    loader = dart.utils.DartLoader()
    options = dart.utils.DartLoaderOptions()
    options.mDefaultRootJointType = dart.utils.DartLoaderRootJointType.FIXED
    loader.setOptions(options)
    for directory in package_dirs:
        for package in Path(directory).iterdir() if Path(directory).is_dir() else ():
            loader.addPackageDirectory(package.name, str(package))
    skeleton = loader.parseSkeleton(str(Path(path).resolve()))
    if skeleton is None:
        raise EngineError(f"DART could not load {path} (DartLoader returned None)")
    return skeleton


class DartEngine(EngineBase):
    """A plant in DART (``dartpy``), stepped with ``World.step``."""

    name: ClassVar[str] = "dart"
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {CAP_AUDIT, CAP_PIN_POINT, CAP_COUPLE_JOINTS, CAP_JOINT_LIMITS, CAP_CONTACT}
    )
    integrators: ClassVar[tuple[str, ...]] = ("euler",)
    # The pin is a BallJointConstraint, a DynamicJointConstraint: its ERP is a process-wide static of that class
    # (default 0.01, which left the pin 0.24 rad off after 3 s, docs/engines.md), NOT of JointConstraint (joint
    # limits), whose statics have no effect on it. Every constrained DART engine sets the same value.
    options = {
        "dart_erp": EngineOption(
            0.8,
            number(0.0, 1.0, low_open=True),
            "DynamicJointConstraint (the pin) error reduction per step, fraction (DART default 0.01); constrained "
            "plants only",
        ),
        "dart_max_error_reduction_velocity": EngineOption(
            10.0,
            number(0.0, low_open=True),
            "the pin's error reduction velocity cap, m/s (DART default 10); constrained plants only",
        ),
        "dart_cfm": EngineOption(
            1e-9,
            number(1e-9),
            "the pin's constraint force mixing (DART default and minimum 1e-9); constrained plants only",
        ),
    }

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)
        self.skeleton = _load_skeleton(plant.prepared.engine_path)
        skel = self.skeleton
        if skel.getNumDofs() != self.n:
            raise EngineError(f"DART model of {plant.name!r} has {skel.getNumDofs()} dofs; expected {self.n}")
        self.world = dart.simulation.World()
        self.world.setTimeStep(self.settings.dt)
        self.world.setGravity(np.asarray(self.settings.gravity, dtype=float))
        self.world.addSkeleton(skel)
        skel.setSelfCollisionCheck(False)
        index = []
        for name in plant.joints:
            joint = skel.getJoint(name)
            if joint is None or joint.getNumDofs() != 1:
                raise EngineError(f"DART model of {plant.name!r} has no one-dof joint {name!r}")
            joint.setActuatorType(dart.dynamics.ActuatorType.FORCE)
            joint.setLimitEnforcement(False)
            joint.setDampingCoefficient(0, 0.0)
            joint.setCoulombFriction(0, 0.0)
            joint.setSpringStiffness(0, 0.0)
            joint.setForceLowerLimit(0, -np.inf)
            joint.setForceUpperLimit(0, np.inf)
            index.append(joint.getIndexInSkeleton(0))
        self._index = np.array(index)
        self._identity = bool(np.all(self._index == np.arange(self.n)))
        self._set_forces = skel.setForces
        self._physics_step = self.world.step  # the hook below, bound without a Python frame
        kept_limits = getattr(plant, "limits", "remove") == "keep"
        self.neutralised += [
            f"time step {self.settings.dt} s (DART default 0.001 s)",
            "root joint FIXED (DartLoader default FLOATING)",
            "joint position limits not enforced, damping 0, Coulomb friction 0, spring stiffness 0"
            if not kept_limits
            else "damping 0, Coulomb friction 0, spring stiffness 0",
            "FORCE actuators driven by setForces (setCommands would clamp to effort); force limits infinite",
            "self-collision check off",
            "forces re-set before every world.step() (step clears them)",
        ]
        self._contact_record: dict[str, Any] | None = None
        environment = getattr(plant, "environment", None)
        if environment is not None and not environment.empty:  # before the limits: it turns sleeping off
            self._contact_record, lines = build_contact(
                self.world, skel, plant, environment, self.settings.contact_preset
            )
            self.neutralised += lines
        self._limit_record: dict[str, Any] | None = None
        if kept_limits:
            self._enforce_position_limits()
        self._reports = (self._contact_record is not None, kept_limits)  # contact_report: (environment, limits)
        self._body = {skel.getBodyNode(i).getName(): skel.getBodyNode(i) for i in range(skel.getNumBodyNodes())}
        self._pending_constraints: list = []
        self._constraint_record: list[dict[str, Any]] = []
        self._mimic: list[tuple] = []  # (plant index, child body, parent body, axis in child body frame)
        if plant.constraints:
            # the pin is built at a feasible state projected from q0 (see _add_pin_point): set q0 first
            self.set_state(plant.q0, plant.qd0)
            self._add_constraints()
        #: whether a batch may step a copy of this skeleton in a world holding every case's (DartBatchStepper)
        self._shares_a_world = bool(
            self._identity and not plant.constraints and not kept_limits and self._contact_record is None
        )

    def _enforce_position_limits(self) -> None:
        """Enforce ``plant.position_limits`` ((n, 2) rad or m) with DART's joint-limit constraint at the preset's
        stabilisation (:data:`LIMIT_CONSTRAINT`); a joint with no finite limit stays unenforced."""
        preset = self.settings.contact_preset
        wanted = LIMIT_CONSTRAINT[preset]
        joint_constraint = dart.constraint.JointConstraint
        joint_constraint.setErrorReductionParameter(wanted["erp"])
        joint_constraint.setErrorAllowance(wanted["error_allowance"])
        joint_constraint.setMaxErrorReductionVelocity(wanted["max_error_reduction_velocity"])
        joint_constraint.setConstraintForceMixing(wanted["cfm"])
        applied = {
            "erp": joint_constraint.getErrorReductionParameter(),
            "error_allowance": joint_constraint.getErrorAllowance(),
            "max_error_reduction_velocity": joint_constraint.getMaxErrorReductionVelocity(),
            "cfm": joint_constraint.getConstraintForceMixing(),
        }
        if applied != wanted:
            raise EngineError(f"engine 'dart': joint-limit stabilisation did not take: asked {wanted}, got {applied}")
        limits = np.asarray(self.plant.position_limits, dtype=float).reshape(self.n, 2)
        enforced = []
        for name, (lower, upper) in zip(self.plant.joints, limits):
            if not (np.isfinite(lower) or np.isfinite(upper)):
                continue
            joint = self.skeleton.getJoint(name)
            joint.setPositionLowerLimit(0, float(lower))
            joint.setPositionUpperLimit(0, float(upper))
            joint.setVelocityLowerLimit(0, -np.inf)  # limit enforcement also enforces the URDF's velocity limit
            joint.setVelocityUpperLimit(0, np.inf)
            joint.setLimitEnforcement(True)
            enforced.append(name)
        options = self.world.getDeactivationOptions()
        self._limit_record = {
            "preset": preset,
            "joints": enforced,
            "position_limits": limits.tolist(),
            "joint_constraint": applied,
            "deactivation_enabled": bool(options.mEnabled),
        }
        self.neutralised += [
            f"joint position limits enforced on {enforced} (JointConstraint, limit enforcement on), velocity limits "
            "infinite",
            f"JointConstraint (joint limits) ERP {applied['erp']} (DART default 0.01), error allowance "
            f"{applied['error_allowance']} rad (default 0), max error reduction velocity "
            f"{applied['max_error_reduction_velocity']} rad/s (default 10), CFM {applied['cfm']:g} (default 1e-9): "
            f"preset {preset!r}, process-wide statics (the last DART engine built sets them)",
            f"deactivation (sleeping) {'left on' if options.mEnabled else 'off (for contact)'} (DART default on): "
            "measured without "
            "effect on a fixed-base skeleton, resting at a limit or not",
        ]

    def _add_constraints(self) -> None:
        erp = self.option_values["dart_erp"]
        max_erv = self.option_values["dart_max_error_reduction_velocity"]
        cfm = self.option_values["dart_cfm"]
        joint_constraint = dart.constraint.DynamicJointConstraint
        joint_constraint.setErrorReductionParameter(erp)
        joint_constraint.setMaxErrorReductionVelocity(max_erv)
        joint_constraint.setConstraintForceMixing(cfm)
        applied = (
            joint_constraint.getErrorReductionParameter(),
            joint_constraint.getMaxErrorReductionVelocity(),
            joint_constraint.getConstraintForceMixing(),
        )
        if applied != (erp, max_erv, cfm):
            raise EngineError(
                f"engine 'dart': constraint stabilisation did not take: asked {(erp, max_erv, cfm)}, got {applied}"
            )
        self._constraint_solver = {"erp": erp, "max_error_reduction_velocity": max_erv, "cfm": cfm}
        self._translate_constraints()
        self.neutralised += [
            f"DynamicJointConstraint (BallJointConstraint) ERP {erp} (DART default 0.01, process-wide static), max "
            f"error "
            f"reduction velocity {max_erv} m/s (default 10), CFM {cfm:g} (default 1e-9)",
            *(f"constraint {r['type']}: {r['dart']}" for r in self._constraint_record),
        ]

    def _add_pin_point(self, constraint) -> None:
        # BallJointConstraint(body, p) stores p in the body frame at the CURRENT state and p in the world:
        # build it at a feasible configuration so both equal the spec, then put the state back. Its two
        # offsets stay fixed afterwards, so a later set_state does not re-anchor it.
        host, pose = self.plant.prepared.frame_in_engine[constraint.link]
        body = self._body.get(host)
        if body is None or host == self.plant.prepared.root:
            raise UnsupportedFeatureError(f"engine 'dart' cannot pin a point of link {host!r} ({constraint!r})")
        q, qd = self.get_state()
        feasible = self.plant.constraint_model().project(q)
        self.set_state(feasible, np.zeros(self.n))
        point_in_body = pose[:3, :3] @ np.asarray(constraint.point_in_link) + pose[:3, 3]
        transform = body.getWorldTransform()
        world_point = np.asarray(transform.rotation()) @ point_in_body + np.asarray(transform.translation())
        gap = float(np.linalg.norm(world_point - np.asarray(constraint.anchor_in_world)))
        ball = dart.constraint.BallJointConstraint(body, np.asarray(constraint.anchor_in_world, dtype=float))
        self.world.getConstraintSolver().addConstraint(ball)
        self._pending_constraints.append(ball)
        self.set_state(q, qd)
        self._constraint_record.append(
            {
                **constraint.describe(),
                "dart": f"BallJointConstraint(body {host!r}, world anchor), built at a feasible "
                f"q "
                f"(point-anchor gap {gap:.2g} m there)",
                "body": host,
                "feasible_q": feasible.tolist(),
            }
        )

    def _add_couple_joints(self, constraint) -> None:
        # joint_b becomes a MIMIC joint of joint_a with a bilateral CouplerConstraint (the default Motor type
        # acts on joint_b only, with no reaction on joint_a). Traps measured here, dartpy 6.20:
        # - mMimicDofProps must have exactly getNumDofs() entries: the 6 default entries of JointProperties
        #   make CouplerConstraint::excite dereference null reference joints (segfault in world.step);
        # - a MIMIC joint ignores its commanded force, so joint_b's torque is applied as the equal and
        #   opposite moment pair tau_b * axis on its child and parent bodies (exactly a joint torque);
        # - the coupler removes the whole position error each step (no ERP) but its impulse model reads
        #   only joint_b's velocity change, so it is not exact: see the report in tests/constraints.
        joint_a = self.skeleton.getJoint(constraint.joint_a)
        joint_b = self.skeleton.getJoint(constraint.joint_b)
        if not isinstance(joint_b, dart.dynamics.RevoluteJoint):
            raise UnsupportedFeatureError(
                f"engine 'dart' cannot couple {constraint.joint_b!r} ({type(joint_b).__name__}): only a revolute "
                f"joint_b is supported ({constraint!r})"
            )
        props = joint_b.getRevoluteJointProperties()
        mimic = dart.dynamics.MimicDofProperties()
        mimic.mReferenceJoint = joint_a
        mimic.mReferenceDofIndex = 0
        mimic.mMultiplier = float(constraint.ratio)
        mimic.mOffset = float(constraint.offset)
        mimic.mConstraintType = dart.dynamics.MimicConstraintType.Coupler
        props.mMimicDofProps = [mimic]
        props.mActuatorType = dart.dynamics.ActuatorType.MIMIC
        joint_b.setProperties(props)
        joint_b.setUseCouplerConstraint(True)
        child, parent = joint_b.getChildBodyNode(), joint_b.getParentBodyNode()
        rotation = np.asarray(joint_b.getTransformFromChildBodyNode().rotation())
        axis = rotation @ np.asarray(joint_b.getAxis(), dtype=float)
        self._mimic.append((self.plant.joints.index(constraint.joint_b), child, parent, axis))
        self._constraint_record.append(
            {
                **constraint.describe(),
                "dart": f"{constraint.joint_b!r} MIMIC of {constraint.joint_a!r}, "
                f"MimicConstraintType.Coupler, "
                "its torque applied as a moment pair on its child/parent bodies",
            }
        )

    def _apply_mimic_torques(self, tau: np.ndarray) -> None:
        bodies = {}
        for _, child, parent, _ in self._mimic:
            for body in (child, parent):
                if body is not None:
                    bodies[body.getName()] = body
        for body in bodies.values():
            body.setExtTorque(np.zeros(3), False)
        for i, child, parent, axis in self._mimic:
            moment = float(tau[i]) * (np.asarray(child.getWorldTransform().rotation()) @ axis)
            child.addExtTorque(moment, False)
            if parent is not None:
                parent.addExtTorque(-moment, False)

    def _full(self, x: np.ndarray) -> np.ndarray:
        if self._identity:
            return x
        out = np.empty(self.n)
        out[self._index] = x
        return out

    # -- state and stepping (the hooks of EngineBase)
    def _write_state(self, q, qd) -> None:
        self.skeleton.setPositions(self._full(q))
        self.skeleton.setVelocities(self._full(qd))

    def _read_state(self) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(self.skeleton.getPositions(), dtype=float)
        qd = np.asarray(self.skeleton.getVelocities(), dtype=float)
        if self._identity:
            return q, qd
        return q[self._index], qd[self._index]

    def _apply_torque(self, tau: np.ndarray) -> None:
        # world.step() clears the forces: the base sets them before every step
        self._set_forces(tau if self._identity else self._full(tau))
        if self._mimic:  # a MIMIC joint ignores its force: its torque acts as a moment pair on its bodies
            self._apply_mimic_torques(tau)

    def _physics_step(self) -> None:
        self.world.step()

    def contact_report(self) -> dict[str, Any] | None:
        """The last step's robot-environment contacts and, without an environment, the limit force
        (``dart_contact.contact_report``); None for a plant with neither."""
        return contact_report(self.world, self.skeleton, self._index, *self._reports) if any(self._reports) else None

    @classmethod
    def batch_stepper(cls, engines, threads: int = 1) -> "DartBatchStepper":
        return DartBatchStepper(engines, threads)

    # -- audit
    def _at(self, q, qd) -> None:
        self.set_state(q, qd)

    def _pick(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return x if self._identity else x[self._index]

    def mass_matrix(self, q) -> np.ndarray:
        with self._state_kept():
            self._at(q, np.zeros(self.n))
            m = np.asarray(self.skeleton.getMassMatrix(), dtype=float)
            return m if self._identity else m[np.ix_(self._index, self._index)]

    def bias(self, q, qd) -> np.ndarray:
        with self._state_kept():
            self._at(q, qd)
            return self._pick(self.skeleton.getCoriolisAndGravityForces()).copy()

    def raw_loop(self, steps: int) -> float:
        skel, world = self.skeleton, self.world
        tau = np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(steps):
            skel.setForces(tau)
            world.step()
            skel.getPositions(), skel.getVelocities()
        return time.perf_counter() - start

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        with self._state_kept():
            return self._forward_dynamics(q, qd, tau)

    def _forward_dynamics(self, q, qd, tau) -> np.ndarray:
        self._at(q, qd)
        self.skeleton.setForces(self._full(self._vector(tau, self.n, "tau")))
        if self._mimic:
            self._apply_mimic_torques(self._vector(tau, self.n, "tau"))
        self.skeleton.computeForwardDynamics()
        qdd = self._pick(self.skeleton.getAccelerations()).copy()
        self.skeleton.resetGeneralizedForces()
        if self._mimic:
            self.skeleton.clearExternalForces()
        return qdd

    @classmethod
    def version(cls) -> str:
        return str(dart.__version__)

    def settings_record(self) -> dict[str, Any]:
        record = super().settings_record()
        record["native"] = {
            "time_step": float(self.world.getTimeStep()),
            "gravity": np.asarray(self.world.getGravity()).tolist(),
        }
        if self._constraint_record:
            record["constraints"] = {
                "constraints": list(self._constraint_record),
                "solver": dict(self._constraint_solver),
            }
        if self._limit_record is not None:
            record["joint_limits"] = dict(self._limit_record)
        if self._contact_record is not None:
            record["contact"] = dict(self._contact_record)
        return record

    def close(self) -> None:
        if getattr(self, "world", None) is not None:
            self.world.removeAllSkeletons()
            self.world = self._physics_step = self._set_forces = None


class DartBatchStepper(BatchStepper):
    """B DART engines: each engine's own ``setForces`` and ``world.step`` in one tight loop (no Python frame per
    engine and step), and the B states read into one array; a plant with a MIMIC joint or another joint order takes
    the hooks (:class:`BatchStepper`).

    Skeletons that need no solver (no constraint, kept limit, contact or damping, the plant's joint order) are
    stepped as copies (``Skeleton.clone``, not collidable: the copies overlap) in one world, one ``world.step`` a
    step for all of them. Measured (pendulum3, 2000 random torques a step): every copy's state bit-identical to
    its own engine's at B = 2 and 10, and with another copy's velocity at 1e12; 5.3-5.4 against 6.7 us a case-step
    at B = 10, 6.5 against 10.0 at B = 2. A diverged copy left in the world makes DART warn at every step (and step
    at 49 us a case): a row left out of a step is taken out of the world, its state kept, and put back when asked
    again."""

    method = "dart: setForces + world.step per engine"
    api_calls = "setForces, world.step, getPositions, getVelocities (per engine, or one world.step for all copies)"

    def __init__(self, engines, threads: int = 1) -> None:
        super().__init__(engines, threads)
        self._direct = all(engine._identity and not engine._mimic for engine in self.engines)
        self._world = None
        skeletons = [engine.skeleton for engine in self.engines]
        if self._direct and self.size > 1 and not self._has_damping:
            if all(engine._shares_a_world for engine in self.engines):
                skeletons = self._start_world()
        # (setForces, the world.step that advances it): with the shared world, one call steps every copy
        self._calls = [
            (skeleton.setForces, (engine.world if self._world is None else self._world).step)
            for skeleton, engine in zip(skeletons, self.engines)
        ]
        self._getters = [(skeleton.getPositions, skeleton.getVelocities) for skeleton in skeletons]

    def _start_world(self) -> list:
        """The copies of the engines' skeletons in one new world, each in its engine's state."""
        first = self.engines[0]
        world = dart.simulation.World()
        world.setTimeStep(first.settings.dt)
        world.setGravity(np.asarray(first.settings.gravity, dtype=float))
        copies = []
        for row, engine in enumerate(self.engines):
            copy = engine.skeleton.clone(f"{engine.skeleton.getName()}_case{row}")
            for index in range(copy.getNumBodyNodes()):
                copy.getBodyNode(index).setCollidable(False)
            copy.setPositions(engine.skeleton.getPositions())
            copy.setVelocities(engine.skeleton.getVelocities())
            world.addSkeleton(copy)
            copies.append(copy)
        self._world, self._copies = world, copies
        self._frozen: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # {row: (q, q')} of rows out of the world
        self._left_out = LeftOutRows(self.size)
        self.method = "dart: one world holding a copy of every case's skeleton (one world.step a step)"
        return copies

    def _keep_rows(self, rows: np.ndarray) -> None:
        """Take the rows left out of this step out of the world (their state kept) and put back the ones asked for
        again."""
        leaving, back = self._left_out.changes(rows)
        for row in leaving:
            copy = self._copies[row]
            self._frozen[row] = (
                np.asarray(copy.getPositions(), dtype=float),
                np.asarray(copy.getVelocities(), dtype=float),
            )
            self._world.removeSkeleton(copy)
        for row in back:
            copy, (q, qd) = self._copies[row], self._frozen.pop(row)
            copy.setPositions(q)
            copy.setVelocities(qd)
            self._world.addSkeleton(copy)

    def _hold(self, rows, tau, n_steps) -> dict:
        if not self._direct:
            return super()._hold(rows, tau, n_steps)
        calls = self._calls
        if self._world is not None:
            self._keep_rows(np.asarray(rows))
            step, forces = self._world.step, [(calls[row][0], torque) for row, torque in zip(rows, tau)]
            for _ in range(n_steps):  # world.step() clears the forces: set before every step
                for set_forces, torque in forces:
                    set_forces(torque)
                step()
            return {}
        for row, torque in zip(rows, tau):
            set_forces, step = calls[row]
            for _ in range(n_steps):  # world.step() clears the forces: set before every step
                set_forces(torque)
                step()
        return {}

    def api_loop(self, ticks: int) -> float:
        if self._world is None:
            return super().api_loop(ticks)
        setters, getters, step, zero = [c[0] for c in self._calls], self._getters, self._world.step, np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(ticks):
            for set_forces in setters:
                set_forces(zero)
            step()
            for positions, velocities in getters:
                positions(), velocities()
        elapsed = time.perf_counter() - start
        self._write_back()  # the engines stepped, as the base's api_loop leaves them
        return elapsed

    def _read(self, rows) -> tuple[np.ndarray, np.ndarray]:
        if not self._direct:
            return super()._read(rows)
        getters = self._getters
        q = np.array([getters[row][0]() for row in rows], dtype=float)
        qd = np.array([getters[row][1]() for row in rows], dtype=float)
        if self._world is not None and self._frozen:
            for position, row in enumerate(rows.tolist()):
                if row in self._frozen:
                    q[position], qd[position] = self._frozen[row]
        return q, qd

    def _write_back(self) -> None:
        """Each engine's own skeleton set to its row's state (its copy's, or the one kept)."""
        q, qd = self._read(np.arange(self.size))
        for engine, q_row, qd_row in zip(self.engines, q, qd):
            engine.skeleton.setPositions(q_row)
            engine.skeleton.setVelocities(qd_row)

    def close(self) -> None:
        """Leave each engine holding its row's state (its copy's, written back) and empty the shared world."""
        if self._world is not None:
            try:
                self._write_back()
            finally:
                self._world.removeAllSkeletons()
                self._world = None
