"""PyBullet backend. The only module that imports ``pybullet``, with ``harness.engines.pybullet_contact`` (contact).

Traps handled here (each measured, see docs/engines.md):
- Every joint has a velocity motor by default: switched off with VELOCITY_CONTROL and forces = 0.
- Inertia is recomputed from collision shapes unless ``URDF_USE_INERTIA_FROM_FILE``.
- Links have linear/angular damping 0.04 and joints a speed clamp of 100 rad/s: both set to 0 / off.
- Gravity defaults to 0 and the time step to 1/240 s: both set from the settings.
- ``TORQUE_CONTROL`` forces are cleared after every ``stepSimulation``: they are sent before every step.
- A load failure raises ``pybullet.error``: turned into EngineError naming the file.
- Each engine owns its own DIRECT physics client, so several engines can live in one process. A batch of bodies
  that need no solver steps copies of them in shared clients (``harness.engines.pybullet_batch``).
- Joint position limits (a plant with ``limits == "keep"``) are PyBullet's native ones (a multibody joint-limit
  constraint per joint), set from ``Plant.position_limits`` with ``changeDynamics(jointLowerLimit,
  jointUpperLimit)`` in a call of their own: passed in the same call as ``maxJointVelocity``, ``linearDamping`` or
  ``angularDamping`` they are silently dropped (measured on 3.2.7: the pendulum below swings through its limit), as
  ``lateralFriction`` and ``restitution`` are with ``maxJointVelocity``; lower > upper does not remove a limit.
  ``getJointInfo`` keeps reporting the URDF's limits, so the values set are recorded here. Under the "rigid"
  preset the global erp is ``pybullet_global_erp`` (0.8) and the solver options apply; under "default" PyBullet's
  own (erp 0.2, 50 iterations). Measured on a pendulum driven by 5 N m into a 0.5 rad limit at 1 ms: peak
  penetration 1.7e-3 rad either way (the last step's travel: erp does not move it), resting offset 0 at erp 0.8
  and 2.2e-16 (one ulp of 0.5) at 0.2, rebound 0.41 against 0.10 of the impact speed (a band: only erp moves it).
  Rigid takes the smaller resting offset, and the erp a constrained plant's pin already uses.
- Contact with a plant's environment (ground plane, fixed boxes): ``harness.engines.pybullet_contact`` (its traps:
  friction dropped beside maxJointVelocity, the product combination rule, contactSlop), imported only then. The
  "rigid" preset adds the solver options above and contactSlop 0.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from contextlib import contextmanager
from typing import Any, ClassVar

import numpy as np

from harness.engines.base import (
    CAP_AUDIT,
    CAP_CONTACT,
    CAP_COUPLE_JOINTS,
    CAP_JOINT_LIMITS,
    CAP_PIN_POINT,
    EngineBase,
    EngineError,
    EngineOption,
    EngineSettings,
    UnsupportedFeatureError,
    number,
)
from harness.engines.pybullet_batch import PybulletBatchStepper, PybulletCalls
from plants.urdf import LOCK_RANGE


@contextmanager
def _quiet_stdout():
    """pybullet prints its build time on import (to stderr) and warnings on load (to stdout) from C."""
    import ctypes

    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        libc.fflush(None)  # C stdio buffers would otherwise print after the descriptors are restored
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


with _quiet_stdout():
    import pybullet

# bound once: the hooks below run before / at every physics step
_set_joint_motors, _TORQUE_CONTROL = pybullet.setJointMotorControlArray, pybullet.TORQUE_CONTROL
_step_simulation, _get_joint_states = pybullet.stepSimulation, pybullet.getJointStates


def _new_client(settings: EngineSettings) -> int:
    """A new DIRECT physics client with the settings' time step and gravity (``neutralised``)."""
    client = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.resetSimulation(physicsClientId=client)
        pybullet.setGravity(*settings.gravity, physicsClientId=client)
        pybullet.setPhysicsEngineParameter(
            fixedTimeStep=settings.dt, numSubSteps=0, deterministicOverlappingPairs=1, physicsClientId=client
        )
    except BaseException:
        pybullet.disconnect(physicsClientId=client)
        raise
    return client


def _shared_world(engines) -> tuple[int, list[int]]:
    """A new physics client holding one body per engine of ``engines`` (one plant and settings), each configured
    as the engine's own and in its current state: (client, bodies)."""
    first = engines[0]
    client = _new_client(first.settings)
    try:
        bodies = []
        for engine in engines:
            body = first._load_body(client)
            first._configure_body(client, body)
            q, qd = engine._read_state()
            pybullet.resetJointStatesMultiDof(
                body, first.joint_index, [[v] for v in q], targetVelocities=[[v] for v in qd], physicsClientId=client
            )
            bodies.append(body)
    except BaseException:
        pybullet.disconnect(physicsClientId=client)
        raise
    return client, bodies


#: PyBullet's calls as the batch stepper (``harness.engines.pybullet_batch``) makes them
_CALLS = PybulletCalls(
    set_joint_motors=_set_joint_motors,
    torque_control=_TORQUE_CONTROL,
    step_simulation=_step_simulation,
    get_joint_states=_get_joint_states,
    reset_joint_states=pybullet.resetJointStatesMultiDof,
    shared_world=_shared_world,
    disconnect=pybullet.disconnect,
)


class PybulletEngine(EngineBase):
    """A plant in PyBullet (Featherstone multibody, ``stepSimulation``)."""

    name: ClassVar[str] = "pybullet"
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {CAP_AUDIT, CAP_PIN_POINT, CAP_COUPLE_JOINTS, CAP_JOINT_LIMITS, CAP_CONTACT}
    )
    integrators: ClassVar[tuple[str, ...]] = ("euler",)
    # docs/engines.md: erp 0.8, maxForce 1e6 held the pin to 8.3e-6 m; a constraint's own erp acts on JOINT_GEAR
    # only (changeConstraint(erp=...) has no effect on a multibody point-to-point constraint: measured on PyBullet
    # 3.2.7, identical trajectories for 0.2 and 0.8), the global erp on the pin
    options = {
        "pybullet_erp": EngineOption(
            0.8,
            number(0.0, 1.0),
            "JOINT_GEAR (joint coupling) error reduction per step, fraction; constrained plants only",
        ),
        "pybullet_max_force": EngineOption(
            1e8, number(0.0, low_open=True), "force cap of every constraint, N or N m; constrained plants only"
        ),
        "pybullet_global_erp": EngineOption(
            0.8,
            number(0.0, 1.0),
            "global error reduction (acts on the pin), fraction (default 0.2); constrained plants only",
        ),
        "pybullet_solver_iterations": EngineOption(
            200, number(1, integer=True), "numSolverIterations (PyBullet default 50); constrained plants only"
        ),
        "pybullet_solver_residual": EngineOption(
            1e-12, number(0.0), "solverResidualThreshold (PyBullet default 1e-7); constrained plants only"
        ),
    }

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)
        self.client = c = _new_client(self.settings)
        try:
            self.body = self._load_body(c)
            names = {}
            for index in range(pybullet.getNumJoints(self.body, physicsClientId=c)):
                info = pybullet.getJointInfo(self.body, index, physicsClientId=c)
                names[info[1].decode()] = (index, info[2])
            missing = [j for j in plant.joints if j not in names]
            if missing or len(names) != self.n:
                raise EngineError(
                    f"PyBullet model of {plant.name!r} has joints {sorted(names)}; expected {list(plant.joints)}"
                )
            self.joint_index = [names[j][0] for j in plant.joints]
            # the _physics_step hook, bound without a Python frame
            self._physics_step = functools.partial(_step_simulation, physicsClientId=c)
            self._link_index = {
                pybullet.getJointInfo(self.body, i, physicsClientId=c)[12].decode(): i for i in range(self.n)
            }
            self._link_index[plant.prepared.root] = -1
            self._configure_body(c, self.body)
            self.neutralised += [
                f"time step {self.settings.dt} s (PyBullet default 1/240 s), numSubSteps 0",
                f"gravity {list(self.settings.gravity)} m/s^2 (PyBullet default 0)",
                "velocity motors off (VELOCITY_CONTROL, forces = 0)",
                "URDF_USE_INERTIA_FROM_FILE (default recomputes inertia from collision shapes)",
                "link linear/angular damping 0 (default 0.04), joint damping 0",
                f"maxJointVelocity {float(self.settings.max_abs_qd) * 10} rad/s (default clamp 100 rad/s)",
                "collision filter masks 0 (no self-collision)",
                "torques re-sent before every stepSimulation (TORQUE_CONTROL is cleared each step)",
            ]
            self._constraint_ids: list[int] = []
            self._constraint_record: list[dict[str, Any]] = []
            self._solver_params: dict[str, Any] = {}
            self._limit_record: list[dict[str, Any]] = []
            self._keeps_limits = getattr(plant, "limits", "remove") == "keep"
            environment = getattr(plant, "environment", None)
            self._environment = None if environment is None or environment.empty else environment
            self._contact_record: dict[str, Any] = {}
            self._report = None  # pybullet_contact.contact_report of this client and body, with an environment
            # a body that needs no solver (no constraint, limit or contact) can share a client (PybulletBatchStepper)
            self._shareable = not plant.constraints and not self._keeps_limits and self._environment is None
            if plant.constraints:
                self._translate_constraints()
                self._configure_constraint_solver()
            elif (self._keeps_limits or self._environment is not None) and self.settings.contact_preset == "rigid":
                self._configure_solver()
            if self._keeps_limits:
                self._configure_limits()
            if self._environment is not None:
                self._configure_contact()
        except BaseException:
            self.close()
            raise

    def _load_body(self, client: int) -> int:
        """The plant's URDF loaded into ``client`` (fixed base, the file's inertia); EngineError if PyBullet cannot."""
        try:
            with _quiet_stdout():
                return pybullet.loadURDF(
                    str(self.plant.prepared.engine_path),
                    useFixedBase=True,
                    flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                    physicsClientId=client,
                )
        except pybullet.error as exc:
            raise EngineError(f"PyBullet could not load {self.plant.urdf}: {exc}") from None

    def _configure_body(self, client: int, body: int) -> None:
        """Switch off ``body``'s hidden defaults (``neutralised``): velocity motors, damping, the joint speed clamp
        and self-collision."""
        pybullet.setJointMotorControlArray(
            body, self.joint_index, pybullet.VELOCITY_CONTROL, forces=[0.0] * self.n, physicsClientId=client
        )
        for link in range(-1, self.n):
            pybullet.changeDynamics(
                body,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
                maxJointVelocity=float(self.settings.max_abs_qd) * 10,
                physicsClientId=client,
            )
            pybullet.setCollisionFilterGroupMask(body, link, 0, 0, physicsClientId=client)

    def _add_pin_point(self, constraint) -> None:
        c = self.client
        host, pose = self.plant.prepared.frame_in_engine[constraint.link]
        link = self._link_index[host]
        if link < 0:
            raise UnsupportedFeatureError(
                f"engine 'pybullet' cannot pin a point of the fixed root link {host!r} ({constraint!r})"
            )
        point = pose[:3, :3] @ np.asarray(constraint.point_in_link) + pose[:3, 3]  # in the engine link frame
        # constraint pivots are given in the link's inertial (COM) frame, not its URDF link frame
        info = pybullet.getDynamicsInfo(self.body, link, physicsClientId=c)
        com_pos, com_orn = np.asarray(info[3]), info[4]
        rot = np.asarray(pybullet.getMatrixFromQuaternion(com_orn)).reshape(3, 3)
        pivot = rot.T @ (point - com_pos)
        max_force = self.option_values["pybullet_max_force"]
        uid = pybullet.createConstraint(
            self.body,
            link,
            -1,
            -1,
            pybullet.JOINT_POINT2POINT,
            [0.0, 0.0, 0.0],
            parentFramePosition=pivot.tolist(),
            childFramePosition=list(constraint.anchor_in_world),
            physicsClientId=c,
        )
        # the global erp of setPhysicsEngineParameter governs the pin, so that is what is recorded
        pybullet.changeConstraint(uid, maxForce=max_force, physicsClientId=c)
        self._constraint_ids.append(uid)
        global_erp = self.option_values["pybullet_global_erp"]
        self._constraint_record.append(
            {
                **constraint.describe(),
                "pybullet": "JOINT_POINT2POINT to the world (-1), stabilised by the global erp",
                "link_index": link,
                "pivot_in_com_frame": pivot.tolist(),
                "erp": global_erp,
                "maxForce": max_force,
            }
        )

    def _add_couple_joints(self, constraint) -> None:
        # btMultiBodyGearConstraint holds q_parent + gearRatio * q_child = relativePositionTarget; with
        # parent = joint_a, child = joint_b: q_b = ratio q_a + offset <=> q_a - q_b / ratio = -offset / ratio.
        c = self.client
        index = dict(zip(self.plant.joints, self.joint_index))
        a, b = index[constraint.joint_a], index[constraint.joint_b]
        gear_ratio = -1.0 / float(constraint.ratio)
        target = -float(constraint.offset) / float(constraint.ratio)
        erp, max_force = self.option_values["pybullet_erp"], self.option_values["pybullet_max_force"]
        uid = pybullet.createConstraint(
            self.body,
            a,
            self.body,
            b,
            pybullet.JOINT_GEAR,
            [0.0, 1.0, 0.0],
            parentFramePosition=[0.0, 0.0, 0.0],
            childFramePosition=[0.0, 0.0, 0.0],
            physicsClientId=c,
        )
        pybullet.changeConstraint(
            uid, gearRatio=gear_ratio, relativePositionTarget=target, maxForce=max_force, erp=erp, physicsClientId=c
        )
        self._constraint_ids.append(uid)
        self._constraint_record.append(
            {
                **constraint.describe(),
                "pybullet": "JOINT_GEAR (q_a + gearRatio q_b = relativePositionTarget)",
                "gearRatio": gear_ratio,
                "relativePositionTarget": target,
                "erp": erp,
                "maxForce": max_force,
            }
        )

    def _configure_solver(self) -> None:
        """Global solver settings from the options, changed only for constrained plants and plants keeping their
        limits under the "rigid" preset (the others keep PyBullet's defaults)."""
        params = {
            "erp": self.option_values["pybullet_global_erp"],
            "numSolverIterations": self.option_values["pybullet_solver_iterations"],
            "solverResidualThreshold": self.option_values["pybullet_solver_residual"],
        }
        pybullet.setPhysicsEngineParameter(**params, physicsClientId=self.client)
        self._solver_params = params
        self.neutralised.append(
            f"constraint solver: global erp {params['erp']} (default 0.2), numSolverIterations "
            f"{params['numSolverIterations']} (default 50), solverResidualThreshold "
            f"{params['solverResidualThreshold']:g} (default 1e-7)"
        )

    def _configure_constraint_solver(self) -> None:
        """Global solver settings and the record of every constraint (constrained plants only)."""
        self._configure_solver()
        self.neutralised += [
            *(
                f"constraint {r['type']}: {r['pybullet']}, erp {r['erp']}, maxForce {r['maxForce']:g}"
                for r in self._constraint_record
            ),
        ]

    def _set_joint_limits(self, link: int, lower: float, upper: float) -> None:
        # a call of its own: with maxJointVelocity or link damping in the same call the limits are silently dropped
        pybullet.changeDynamics(
            self.body, link, jointLowerLimit=lower, jointUpperLimit=upper, physicsClientId=self.client
        )

    def _configure_limits(self) -> None:
        """Enforce ``plant.position_limits`` ((n, 2) lower, upper in rad or m; +-inf: no limit on that side) with
        PyBullet's native joint limits; one infinite side becomes +-``LOCK_RANGE``. Every value is recorded."""
        limits = np.asarray(self.plant.position_limits, dtype=float).reshape(self.n, 2)
        for joint, link, (lower, upper) in zip(self.plant.joints, self.joint_index, limits):
            if not (np.isfinite(lower) or np.isfinite(upper)):
                self._limit_record.append({"joint": joint, "limited": False})
                continue
            bounds = (
                float(lower) if np.isfinite(lower) else -LOCK_RANGE,
                float(upper) if np.isfinite(upper) else LOCK_RANGE,
            )
            self._set_joint_limits(link, *bounds)
            self._limit_record.append({"joint": joint, "limited": True, "link_index": link, "range": list(bounds)})
        # getPhysicsEngineParameters does not report erp: the value set is the one recorded
        erp = self._solver_params.get("erp", "0.2 (PyBullet default)")
        source = (
            "rigid preset: pybullet_global_erp and the solver options; resting offset 0 (2.2e-16 rad at erp 0.2)"
            if self.settings.contact_preset == "rigid"
            else "default preset: PyBullet's own erp and solver"
        )
        self.neutralised += [
            f"joint limits kept: native joint-limit constraints, global erp {erp} ({source})",
            *(
                f"joint {r['joint']!r}: changeDynamics jointLowerLimit {r['range'][0]}, jointUpperLimit "
                f"{r['range'][1]} (a call of its own: maxJointVelocity in the same call drops them)"
                if r["limited"]
                else f"joint {r['joint']!r}: no position limit"
                for r in self._limit_record
            ),
        ]

    def _configure_contact(self) -> None:
        """Build ``self._environment`` and set every contact value (``harness.engines.pybullet_contact``)."""
        from harness.engines import pybullet_contact as contact

        c, environment, preset = self.client, self._environment, self.settings.contact_preset
        bodies = contact.build_environment(c, environment)
        contact.robot_contact(c, self.body, range(-1, self.n))
        params = contact.contact_preset(c, preset)
        self.neutralised += contact.neutralised_lines(environment, bodies, params, preset)
        self._contact_record = contact.contact_record(environment, bodies, params, preset)
        self._contact_record["solver"] = dict(self._solver_params) or "PyBullet defaults"
        self._robot_collides = functools.partial(contact.robot_collides, c, self.body)
        self._report = functools.partial(contact.contact_report, c, self.body)

    def contact_report(self) -> dict[str, Any] | None:
        """The last step's robot-environment contacts (``pybullet_contact.reported_contacts``), or None. PyBullet
        reports no joint-limit force: the joint's reaction wrench (``enableJointForceTorqueSensor``) is the whole
        wrench the joint transmits (1.16 N m about the axis of pendulum1_limit swinging free)."""
        return None if self._report is None else self._report()

    # -- state and stepping (the hooks of EngineBase)
    def _write_state(self, q, qd) -> None:
        pybullet.resetJointStatesMultiDof(
            self.body,
            self.joint_index,
            [[v] for v in q],
            targetVelocities=[[v] for v in qd],
            physicsClientId=self.client,
        )

    def _read_state(self) -> tuple[np.ndarray, np.ndarray]:
        q, qd = list(zip(*_get_joint_states(self.body, self.joint_index, physicsClientId=self.client)))[:2]
        return np.array(q), np.array(qd)

    def _joint_velocities(self) -> np.ndarray:
        return np.array([s[1] for s in _get_joint_states(self.body, self.joint_index, physicsClientId=self.client)])

    def _apply_torque(self, tau: np.ndarray) -> None:
        # TORQUE_CONTROL forces are cleared by every stepSimulation: the base sends them before each step
        _set_joint_motors(
            self.body, self.joint_index, _TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=self.client
        )

    def _physics_step(self) -> None:
        _step_simulation(physicsClientId=self.client)

    def _hold_torque(self, tau: np.ndarray, n_steps: int) -> None:
        body, joints, client, forces = self.body, self.joint_index, self.client, tau.tolist()
        for _ in range(n_steps):  # stepSimulation clears TORQUE_CONTROL forces: send them before every step
            _set_joint_motors(body, joints, _TORQUE_CONTROL, forces=forces, physicsClientId=client)
            _step_simulation(physicsClientId=client)

    @classmethod
    def batch_stepper(cls, engines, threads: int = 1) -> PybulletBatchStepper:
        return PybulletBatchStepper(engines, threads, _CALLS)

    def raw_loop(self, steps: int) -> float:
        c, body, joints = self.client, self.body, self.joint_index
        forces = [0.0] * self.n
        start = time.perf_counter()
        for _ in range(steps):
            pybullet.setJointMotorControlArray(body, joints, pybullet.TORQUE_CONTROL, forces=forces, physicsClientId=c)
            pybullet.stepSimulation(physicsClientId=c)
            pybullet.getJointStates(body, joints, physicsClientId=c)
        return time.perf_counter() - start

    # -- audit
    # calculateMassMatrix and calculateInverseDynamics take and give joint vectors in PyBullet's own joint
    # order (the engine URDF's), which differs from the plant's when the plant lists its joints otherwise
    def _to_bullet(self, x: np.ndarray) -> list[float]:
        out = np.empty(self.n)
        out[self.joint_index] = x
        return out.tolist()

    def mass_matrix(self, q) -> np.ndarray:
        q = self._vector(q, self.n, "q")
        m = np.array(pybullet.calculateMassMatrix(self.body, self._to_bullet(q), physicsClientId=self.client))
        return m[np.ix_(self.joint_index, self.joint_index)]

    def bias(self, q, qd) -> np.ndarray:
        q = self._vector(q, self.n, "q")
        qd = self._vector(qd, self.n, "qd")
        bias = pybullet.calculateInverseDynamics(
            self.body, self._to_bullet(q), self._to_bullet(qd), [0.0] * self.n, physicsClientId=self.client
        )
        return np.array(bias)[self.joint_index]

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """PyBullet exposes no forward dynamics call: take one step from (q, q') with tau and read the
        velocity change (exact for its semi-implicit Euler: q'+ = q' + dt q''), then restore the state."""
        q = self._vector(q, self.n, "q")
        qd = self._vector(qd, self.n, "qd")
        tau = self._vector(tau, self.n, "tau")
        c = self.client
        saved = pybullet.saveState(physicsClientId=c)
        # the audit compares the tree model: constraints are relaxed (maxForce 0) and joint limits widened to
        # +-LOCK_RANGE for this one step (lower > upper, which the URDF loader reads as "no limit", leaves an
        # existing limit in force: measured on 3.2.7), and the robot touches nothing
        for uid in self._constraint_ids:
            pybullet.changeConstraint(uid, maxForce=0.0, physicsClientId=c)
        limited = [r for r in self._limit_record if r["limited"]]
        for record in limited:
            self._set_joint_limits(record["link_index"], -LOCK_RANGE, LOCK_RANGE)
        self._contact_enabled(False)
        try:
            self._write_state(q, qd)
            self._apply_torque(tau)
            self._physics_step()
            _, qd_next = self._read_state()
        finally:
            pybullet.restoreState(saved, physicsClientId=c)
            pybullet.removeState(saved, physicsClientId=c)
            for uid, record in zip(self._constraint_ids, self._constraint_record):
                pybullet.changeConstraint(uid, maxForce=record["maxForce"], physicsClientId=c)
            for record in limited:
                self._set_joint_limits(record["link_index"], *record["range"])
            self._contact_enabled(True)
        return (qd_next - qd) / self.settings.dt

    def _contact_enabled(self, on: bool) -> None:
        """Let the robot touch its environment (``on``) or nothing (the audit's one-step tree model)."""
        if self._environment is not None:
            for link in range(-1, self.n):
                self._robot_collides(link, on)

    @classmethod
    def version(cls) -> str:
        from importlib.metadata import version

        return f"{version('pybullet')} (API {pybullet.getAPIVersion()})"

    def settings_record(self) -> dict[str, Any]:
        record = super().settings_record()
        params = pybullet.getPhysicsEngineParameters(physicsClientId=self.client) if self.client is not None else {}
        record["native"] = {k: (float(v) if isinstance(v, (int, float)) else str(v)) for k, v in params.items()}
        if self._constraint_record:
            record["constraints"] = {"constraints": list(self._constraint_record), "solver": dict(self._solver_params)}
        if self._keeps_limits:
            record["limits"] = {
                "contact_preset": self.settings.contact_preset,
                "joints": list(self._limit_record),
                "solver": dict(self._solver_params) or "PyBullet defaults",
            }
        if self._contact_record:
            record["contact"] = dict(self._contact_record)
        return record

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            try:
                pybullet.disconnect(physicsClientId=self.client)
            except pybullet.error:  # pragma: no cover - already gone
                pass
            self.client = self._physics_step = None
