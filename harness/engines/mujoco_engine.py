"""MuJoCo backend. With :mod:`harness.engines.mujoco_contact` (contact with a plant's environment), the only module
that imports ``mujoco``.

Traps handled here (each measured, see docs/engines.md):
- URDF import fuses static bodies and balances inertia unless told not to: a ``<mujoco><compiler>``
  element is inserted into the engine URDF.
- A non-finite or huge state triggers a SILENT reset to the default pose: ``mjDSBL_AUTORESET`` is set and
  ``d.warning`` is checked after every step.
- Torques go through ``qfrc_applied``, which is never clamped (URDF effort limits become actuator
  ``ctrlrange`` clamps, so no actuators are created).
- Contacts are disabled (``mjDSBL_CONTACT``) for a contact-free plant (an empty ``environment``): its engine URDF
  has no geometry, but a default contype/conaffinity of 1 would make non-adjacent links collide. A plant with an
  environment keeps its primitive collision shapes, touching the environment only (:mod:`mujoco_contact`).
- The default time step is 2 ms: it is always set from the settings. Armature, damping, frictionloss and
  stiffness are checked to be zero after compilation.
- Joint position limits (a plant with ``limits == "keep"``): ``jnt_limited`` / ``jnt_range`` are set per joint from
  ``Plant.position_limits``. MuJoCo's limits are soft: its default solref (0.02, 1) and solimp (0.9, 0.95, ...)
  let a pendulum driven by 5 N m into a 0.5 rad limit sink 2.4e-2 rad in and rest 3.1e-4 rad past it at 1 ms. The
  "rigid" preset sets solref (2 dt, 1) (MuJoCo clamps a time constant below 2 dt up to 2 dt) and solimp
  (0.9999, 0.9999, 0.001, 0.5, 2): peak 1.7e-3 rad, resting offset 3.2e-9 rad at 1 ms; the rebound (0.13 of the
  impact speed) does not move with either. The "default" preset keeps MuJoCo's own values, recorded.

Batches step on ``mujoco.batch.Batch`` (:class:`MujocoBatchStepper`): one call advances every case's
mjSTATE_INTEGRATION row, bit-identically to ``mj_step`` on each case's own MjData. Measured on pendulum3 with
64 cases (one thread): about 2x the case-steps/s of a single MjData stepped alone in a Python loop, and 2.6x a
Python loop over 64 MjData; a second thread was slower on this 2-core machine, so the default is one thread.
The divergence flags are the batch's per-simulation warning counters (``Batch.warning``).
"""

from __future__ import annotations

import functools
import logging
import time
from typing import Any, ClassVar

import mujoco
import numpy as np

from harness.engines.base import (
    CAP_AUDIT,
    CAP_CONTACT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_JOINT_LIMITS,
    CAP_PIN_POINT,
    BatchStepper,
    EngineBase,
    EngineError,
    EngineOption,
    EngineSettings,
    number,
    numbers,
)
from harness.engines.contact_log import LIMIT_FIELD, reduce_contacts
from harness.engines.mujoco_contact import (
    COMPILER,
    CONTACT_COMPILER,
    RIGID_SOLIMP,
    add_environment,
    contact_record,
    environment_geoms,
    limit_torque,
    neutralised_lines,
    reported_contacts,
    rigid_solref,
)
from plants.urdf import LOCK_RANGE

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}

_WARNINGS = tuple(int(w) for w in mujoco.mjtWarning.__members__.values() if w.name != "mjNWARNING")
# the warnings that mean a diverging state (the others, e.g. a full contact buffer, cannot occur here)
_BADQPOS, _BADQVEL, _BADQACC = (
    int(getattr(mujoco.mjtWarning, n)) for n in ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")
)


#: MuJoCo's warnings (a diverging state, ...) go to this logger instead of MuJoCo's own handler, which prints them and
#: appends them to MUJOCO_LOG.TXT in the current working folder (the user's). The harness reports a divergence as
#: the case's status from the data's warning counters either way. MuJoCo's errors raise in Python already.
LOGGER = logging.getLogger(__name__)


def _route_warning(message: str) -> None:
    LOGGER.warning("MuJoCo: %s", " ".join(str(message).split()))


mujoco.set_mju_user_warning(_route_warning)


def _solimp(value) -> tuple[float, ...]:
    """(d0, dwidth[, width[, mid, power]]) -> all five, completed with MuJoCo's defaults (0.001, 0.5, 2)."""
    solimp = numbers(2, 3, 5)(value)
    return solimp + (0.001, 0.5, 2.0)[len(solimp) - 2 :]


class MujocoEngine(EngineBase):
    """A plant in MuJoCo (``mujoco`` package), stepped with ``mj_step``."""

    name: ClassVar[str] = "mujoco"
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {CAP_AUDIT, CAP_INTEGRATORS, CAP_PIN_POINT, CAP_COUPLE_JOINTS, CAP_JOINT_LIMITS, CAP_CONTACT}
    )
    integrators: ClassVar[tuple[str, ...]] = tuple(_INTEGRATORS)
    # MuJoCo clamps a time constant below 2 dt up to 2 dt, so the tightest usable one is 2 dt (docs/engines.md:
    # the default (0.02, 1) left the connect 0.57 rad off after 3 s)
    options = {
        "mujoco_solref": EngineOption(
            lambda settings: (2.0 * settings.dt, 1.0),
            numbers(2),
            "equality constraints' solref (time constant s, damping ratio); default (2 dt, 1); constrained plants only",
        ),
        "mujoco_solimp": EngineOption(
            (0.99, 0.999, 0.001, 0.5, 2.0),
            _solimp,
            "equality constraints' solimp (d0, dwidth, width, mid, power), 2, 3 or 5 values; constrained plants only",
        ),
        "mujoco_iterations": EngineOption(
            100, number(1, integer=True), "constraint solver iterations (MuJoCo default 100); constrained plants only"
        ),
        "mujoco_tolerance": EngineOption(
            1e-12, number(0.0), "constraint solver tolerance (MuJoCo default 1e-8); constrained plants only"
        ),
    }

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)
        text = plant.prepared.engine_path.read_text()
        head, sep, tail = text.partition(">")  # end of the <robot ...> opening tag
        if not head.startswith("<robot"):
            raise EngineError(f"{plant.prepared.engine_path}: not an engine URDF")
        environment = getattr(plant, "environment", None)
        #: the plant's environment, or None for a contact-free plant (whose model has no geoms and no contacts)
        self._environment = None if environment is None or environment.empty else environment
        keeps_shapes = getattr(plant, "collision", "none") == "primitives"  # the engine URDF has collision elements
        compiler = CONTACT_COMPILER if keeps_shapes else COMPILER
        try:
            self.spec = mujoco.MjSpec.from_string(head + sep + compiler + tail)
            self._constraint_record: list[dict[str, Any]] = []
            self._translate_constraints()  # into the spec: equalities must exist before compiling
            if self._environment is not None:
                add_environment(self.spec, self._environment, self.settings.contact_preset, self.settings.dt)
            self.model = self.spec.compile()
        except ValueError as exc:
            raise EngineError(f"MuJoCo could not load {plant.urdf}: {exc}") from None
        m = self.model
        self._keeps_limits = getattr(plant, "limits", "remove") == "keep"
        self._limit_record: list[dict[str, Any]] = []
        if plant.constraints:
            self._configure_constraint_solver()
        elif (self._keeps_limits or self._environment is not None) and self.settings.contact_preset == "rigid":
            self._configure_solver()
        m.opt.timestep = self.settings.dt
        m.opt.integrator = _INTEGRATORS[self.settings.integrator]
        m.opt.gravity[:] = self.settings.gravity
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        contact_free = self._environment is None
        if contact_free:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.neutralised += [
            f"time step {self.settings.dt} s (MuJoCo default 0.002 s)",
            "mjDSBL_AUTORESET set: a diverging state is reported, not silently reset",
            *(["mjDSBL_CONTACT set: no self-collision (default contype = conaffinity = 1)"] if contact_free else []),
            "URDF compiler: fusestatic=false, discardvisual=true, balanceinertia=false"
            + (", inertiafromgeom=false (collision shapes add no mass)" if keeps_shapes else ""),
            "torques through qfrc_applied (no actuators, so no ctrlrange clamp)",
        ]
        self._contact_record = (
            None if contact_free else contact_record(m, self._environment, self.settings.contact_preset)
        )
        if self._contact_record is not None:
            self.neutralised += neutralised_lines(self._contact_record)
        self._environment_geoms = None if contact_free else environment_geoms(m)
        for field in ("dof_armature", "dof_damping", "dof_frictionloss", "jnt_stiffness"):
            values = getattr(m, field)
            if np.any(values != 0):
                raise EngineError(f"MuJoCo model of {plant.name!r} has non-zero {field} {values}; expected zeros")
        if self._keeps_limits:
            self._configure_limits()  # after the zero checks: jnt_stiffness etc. stay untouched
        self.data = mujoco.MjData(m)
        qadr, vadr = [], []
        for joint in plant.joints:
            j = m.joint(joint)
            if int(j.type[0]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise EngineError(f"MuJoCo made joint {joint!r} of type {j.type}; expected hinge or slide")
            qadr.append(int(j.qposadr[0]))
            vadr.append(int(j.dofadr[0]))
        if m.nq != self.n or m.nv != self.n:
            raise EngineError(f"MuJoCo model of {plant.name!r} has nq={m.nq}, nv={m.nv}; expected {self.n}")
        self._qadr = np.array(qadr)
        self._vadr = np.array(vadr)
        self._identity = bool(np.all(self._qadr == np.arange(self.n)) and np.all(self._vadr == np.arange(self.n)))
        self._warnings = 0
        self._bad_state_warnings = tuple(self.data.warning[i] for i in (_BADQPOS, _BADQVEL, _BADQACC))
        self._full_m = np.zeros((self.n, self.n))
        self._applied = self.data.qfrc_applied
        self._physics_step = functools.partial(mujoco.mj_step, m, self.data)  # the hook below, without a Python frame

    # -- constraints
    def _solref_solimp(self) -> tuple[list[float], list[float]]:
        """Constraint stiffness: solref (time constant s, damping ratio), solimp (d0, dwidth, width, mid, power)."""
        return list(self.option_values["mujoco_solref"]), list(self.option_values["mujoco_solimp"])

    def _add_pin_point(self, constraint) -> None:
        # A body-based connect stores its anchor from qpos0; two sites pin the point and the world anchor
        # independently of any state.
        host, pose = self.plant.prepared.frame_in_engine[constraint.link]
        point = pose[:3, :3] @ np.asarray(constraint.point_in_link) + pose[:3, 3]
        k = len(self._constraint_record)
        body = self.spec.body(host)
        if body is None and host == self.plant.prepared.root:
            body = self.spec.worldbody
        if body is None:
            raise EngineError(f"MuJoCo model of {self.plant.name!r} has no body {host!r} for {constraint!r}")
        on_link, on_world = f"simxval_pin{k}_point", f"simxval_pin{k}_anchor"
        body.add_site(name=on_link, pos=point.tolist())
        self.spec.worldbody.add_site(name=on_world, pos=list(constraint.anchor_in_world))
        solref, solimp = self._solref_solimp()
        self.spec.add_equality(
            name=f"simxval_pin{k}",
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=on_link,
            name2=on_world,
            solref=solref,
            solimp=solimp,
        )
        self._constraint_record.append(
            {
                **constraint.describe(),
                "mujoco": "equality connect between sites",
                "site_body": host,
                "site_pos_in_body": point.tolist(),
                "solref": solref,
                "solimp": solimp,
            }
        )

    def _add_couple_joints(self, constraint) -> None:
        # mjEQ_JOINT: joint1 - qpos0_1 = poly(joint2 - qpos0_2), poly = data[0] + data[1] x + ... + data[4] x^4.
        # Here joint1 = joint_b, joint2 = joint_a; URDF hinges and slides have qpos0 = 0 (checked after compile).
        solref, solimp = self._solref_solimp()
        k = len(self._constraint_record)
        equality = self.spec.add_equality(
            name=f"simxval_couple{k}",
            type=mujoco.mjtEq.mjEQ_JOINT,
            name1=constraint.joint_b,
            name2=constraint.joint_a,
            solref=solref,
            solimp=solimp,
        )
        data = np.zeros(len(equality.data))
        data[:2] = float(constraint.offset), float(constraint.ratio)
        equality.data = data
        self._constraint_record.append(
            {
                **constraint.describe(),
                "mujoco": "equality joint, polycoef [offset, ratio, 0, 0, 0] (joint_b = poly(joint_a))",
                "solref": solref,
                "solimp": solimp,
            }
        )

    def _configure_constraint_solver(self) -> None:
        """Solver settings for constrained plants (unconstrained ones keep MuJoCo's defaults untouched)."""
        m = self.model
        for constraint in self.plant.constraints:
            if type(constraint).__name__ == "CoupleJoints":
                for joint in (constraint.joint_a, constraint.joint_b):
                    if m.qpos0[int(m.joint(joint).qposadr[0])] != 0:
                        raise EngineError(f"MuJoCo joint {joint!r} has qpos0 != 0; the coupling polynomial assumes 0")
        self._configure_solver()
        self.neutralised += [
            *(
                f"constraint {c['type']}: {c['mujoco']}, solref {c['solref']}, solimp {c['solimp']} "
                "(MuJoCo default solref (0.02, 1), solimp (0.9, 0.95, 0.001, 0.5, 2))"
                for c in self._constraint_record
            ),
        ]

    def _configure_solver(self) -> None:
        """Constraint solver iterations and tolerance from the options (constrained plants, and plants keeping
        their limits or touching an environment under the "rigid" preset; the others keep MuJoCo's defaults)."""
        m = self.model
        m.opt.iterations = self.option_values["mujoco_iterations"]
        m.opt.tolerance = self.option_values["mujoco_tolerance"]
        self.neutralised.append(
            f"constraint solver: iterations {m.opt.iterations}, tolerance {m.opt.tolerance:g} (MuJoCo default 100, "
            f"1e-8)"
        )

    def _configure_limits(self) -> None:
        """Enforce ``plant.position_limits`` ((n, 2) lower, upper in rad or m; +-inf: no limit on that side).

        A joint with both sides infinite gets ``jnt_limited = 0``; one infinite side becomes +-``LOCK_RANGE``
        (MuJoCo's range is two-sided). Under the "rigid" preset each limited joint gets solref (2 dt, 1) and
        ``RIGID_SOLIMP``; under "default" MuJoCo's compiled values stay. Every value is recorded.
        """
        m = self.model
        rigid = self.settings.contact_preset == "rigid"
        limits = np.asarray(self.plant.position_limits, dtype=float).reshape(self.n, 2)
        for joint, (lower, upper) in zip(self.plant.joints, limits):
            j = int(m.joint(joint).id)
            limited = bool(np.isfinite(lower) or np.isfinite(upper))
            m.jnt_limited[j] = int(limited)
            if not limited:
                self._limit_record.append({"joint": joint, "limited": False})
                continue
            m.jnt_range[j] = (lower if np.isfinite(lower) else -LOCK_RANGE, upper if np.isfinite(upper) else LOCK_RANGE)
            if rigid:
                m.jnt_solref[j] = rigid_solref(self.settings.dt)
                m.jnt_solimp[j] = RIGID_SOLIMP
            if m.jnt_margin[j] != 0:
                raise EngineError(f"MuJoCo joint {joint!r} has margin {m.jnt_margin[j]}; expected 0")
            self._limit_record.append(
                {
                    "joint": joint,
                    "limited": True,
                    "range": m.jnt_range[j].tolist(),
                    "solref": m.jnt_solref[j].tolist(),
                    "solimp": m.jnt_solimp[j].tolist(),
                }
            )
        source = (
            "rigid preset: solref (2 dt, 1) (MuJoCo clamps a time constant below 2 dt), solimp 0.9999"
            if rigid
            else "default preset: MuJoCo's own solref, solimp"
        )
        self.neutralised += [
            f"joint limits kept ({source})",
            *(
                f"joint {r['joint']!r}: jnt_limited 1, jnt_range {r['range']}, jnt_solref {r['solref']}, "
                f"jnt_solimp {r['solimp']}"
                if r["limited"]
                else f"joint {r['joint']!r}: jnt_limited 0 (no position limit)"
                for r in self._limit_record
            ),
        ]

    # -- state and stepping (the hooks of EngineBase)
    def _write_state(self, q, qd) -> None:
        d = self.data
        d.qpos[self._qadr] = q
        d.qvel[self._vadr] = qd
        d.qacc_warmstart[:] = 0
        mujoco.mj_forward(self.model, d)

    def _read_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        if self._identity:
            return d.qpos.copy(), d.qvel.copy()
        return d.qpos[self._qadr], d.qvel[self._vadr]

    def _joint_velocities(self) -> np.ndarray:
        return self.data.qvel if self._identity else self.data.qvel[self._vadr]  # a view: only read

    def _apply_torque(self, tau: np.ndarray) -> None:
        if self._identity:
            self._applied[:] = tau
        else:
            self._applied[self._vadr] = tau

    def _physics_step(self) -> None:
        mujoco.mj_step(self.model, self.data)

    def _hold_torque(self, tau: np.ndarray, n_steps: int) -> None:
        # qfrc_applied persists across mj_step: set once for the whole undamped interval
        self._apply_torque(tau)
        step, m, d = mujoco.mj_step, self.model, self.data
        for _ in range(n_steps):
            step(m, d)

    def _simulator_instability(self) -> str | None:
        bad_qpos, bad_qvel, bad_qacc = self._bad_state_warnings  # live views into d.warning
        count = bad_qpos.number + bad_qvel.number + bad_qacc.number
        if count == self._warnings:
            return None
        self._warnings = count
        warning = self.data.warning
        names = [mujoco.mjtWarning(i).name for i in _WARNINGS if warning[i].number]
        return f"flagged instability ({', '.join(names)}) at t = {self.data.time:.6g} s"

    # -- audit
    def _at(self, q, qd, tau=None) -> None:
        d = self.data
        d.qpos[self._qadr] = self._vector(q, self.n, "q")
        d.qvel[self._vadr] = self._vector(qd, self.n, "qd")
        d.qfrc_applied[:] = 0
        if tau is not None:
            d.qfrc_applied[self._vadr] = self._vector(tau, self.n, "tau")
        mujoco.mj_forward(self.model, d)

    def mass_matrix(self, q) -> np.ndarray:
        with self._state_kept():
            self._at(q, np.zeros(self.n))
            mujoco.mj_fullM(self.model, self.data, self._full_m)
            return self._full_m[np.ix_(self._vadr, self._vadr)].copy()

    def bias(self, q, qd) -> np.ndarray:
        with self._state_kept():
            self._at(q, qd)
            return self.data.qfrc_bias[self._vadr].copy()

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        with self._state_kept():
            return self._forward_dynamics(q, qd, tau)

    def contact_report(self) -> dict[str, Any] | None:
        """The last step's robot-environment contacts (``mujoco_contact.reported_contacts``) and joint-limit torque
        (``mujoco_contact.limit_torque``), for a plant with an environment or kept limits; else None."""
        if self._environment_geoms is None and not self._keeps_limits:
            return None
        m, d = self.model, self.data
        record = (
            {} if self._environment_geoms is None else reduce_contacts(reported_contacts(m, d, self._environment_geoms))
        )
        if self._keeps_limits:
            record[LIMIT_FIELD] = limit_torque(m, d, self._vadr)
        return record

    @classmethod
    def batch_stepper(cls, engines, threads: int = 1) -> BatchStepper:
        # mujoco.batch.Batch steps its own data, not the engines': a plant whose contacts are logged takes the hooks
        if engines and engines[0].contact_report() is not None:
            return BatchStepper(engines, threads)
        return MujocoBatchStepper(engines, threads)

    def raw_loop(self, steps: int) -> float:
        m, d = self.model, self.data
        tau = np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(steps):
            d.qfrc_applied[:] = tau
            mujoco.mj_step(m, d)
            d.qpos.copy(), d.qvel.copy()
        return time.perf_counter() - start

    def _forward_dynamics(self, q, qd, tau) -> np.ndarray:
        if self.plant.constraints or self._keeps_limits or self._environment is not None:
            # the audit compares the tree model: equality constraints, limits and contacts are switched off for this
            # call only
            m = self.model
            saved = int(m.opt.disableflags)
            off = int(mujoco.mjtDisableBit.mjDSBL_EQUALITY) if self.plant.constraints else 0
            if self._keeps_limits:
                off |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
            if self._environment is not None:
                off |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
            m.opt.disableflags = saved | off
            try:
                self._at(q, qd, tau)
            finally:
                m.opt.disableflags = saved
            return self.data.qacc[self._vadr].copy()
        self._at(q, qd, tau)
        return self.data.qacc[self._vadr].copy()

    @classmethod
    def version(cls) -> str:
        return mujoco.__version__

    def settings_record(self) -> dict[str, Any]:
        record = super().settings_record()
        m = self.model
        record["native"] = {
            "timestep": float(m.opt.timestep),
            "integrator": mujoco.mjtIntegrator(m.opt.integrator).name,
            "disableflags": int(m.opt.disableflags),
            "gravity": m.opt.gravity.tolist(),
        }
        if self._constraint_record:
            record["constraints"] = {
                "equalities": list(self._constraint_record),
                "iterations": int(m.opt.iterations),
                "tolerance": float(m.opt.tolerance),
                "solver": mujoco.mjtSolver(m.opt.solver).name,
            }
        if self._keeps_limits:
            record["limits"] = {
                "contact_preset": self.settings.contact_preset,
                "joints": list(self._limit_record),
                "iterations": int(m.opt.iterations),
                "tolerance": float(m.opt.tolerance),
            }
        if self._contact_record is not None:
            record["contact"] = dict(self._contact_record)
        return record

    def close(self) -> None:
        self.data = self._applied = self._physics_step = None


_INTEGRATION_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION)
_BAD_STATE = [_BADQPOS, _BADQVEL, _BADQACC]


class MujocoBatchStepper(BatchStepper):
    """B MuJoCo engines stepped as one ``mujoco.batch.Batch`` on ``threads`` threads (the caller's included).

    Each case's mjSTATE_INTEGRATION (time, qpos, qvel, warm start, applied forces...) is copied from its engine
    into a row of the batch; ``qfrc_applied``, ``qpos`` and ``qvel`` are live views of those rows, so applying B
    torques, stepping B simulations and reading B states are one operation each. ``close()`` copies every row
    back into its engine's MjData (the state; its warning counters stay the engine's own). The rules are
    :class:`BatchStepper`'s; the instability flag is each row's rise
    in the bad-state warning counters, named as :meth:`MujocoEngine._simulator_instability` names it."""

    method = "mujoco.batch.Batch"

    def __init__(self, engines, threads: int = 1) -> None:
        from mujoco import batch as mujoco_batch

        super().__init__(engines, threads)
        first = self.engines[0]
        self._batch = mujoco_batch.Batch(first.model, self.size, nthread=max(1, int(threads)))
        state = self._batch.state
        for row, engine in enumerate(self.engines):
            mujoco.mj_getState(engine.model, engine.data, state[row], _INTEGRATION_STATE)
        self._qpos, self._qvel = self._batch.bind("qpos"), self._batch.bind("qvel")
        self._qfrc, self._time = self._batch.bind("qfrc_applied"), self._batch.bind("time")
        self._identity = first._identity
        self._qadr, self._vadr = first._qadr, first._vadr
        # warnings each engine's MjData had counted before the batch, which the batch's counters start after
        self._earlier = np.array([[engine.data.warning[i].number for i in _WARNINGS] for engine in self.engines])
        self._seen = np.zeros(self.size, dtype=int)  # the batch's bad-state warnings seen so far, per row
        self._total = 0
        first_bad, last_bad = min(_BAD_STATE), max(_BAD_STATE)
        assert _BAD_STATE == list(range(first_bad, last_bad + 1))  # contiguous: a view of the live counters
        self._bad_counts = self._batch.warning[:, first_bad : last_bad + 1, 1]

    def _all(self, rows: np.ndarray):
        return slice(None) if len(rows) == self.size else rows

    def _set_torque(self, rows: np.ndarray, tau: np.ndarray) -> None:
        if self._identity:
            self._qfrc[self._all(rows)] = tau
        else:
            self._qfrc[np.ix_(rows, self._vadr)] = tau

    def _ids(self, rows: np.ndarray):
        return None if len(rows) == self.size else rows

    def _hold(self, rows, tau, n_steps) -> dict:
        self._set_torque(rows, tau)  # qfrc_applied persists across steps: set once for the undamped interval
        self._batch.step(self._ids(rows), nstep=n_steps)
        return {}

    def _hold_damped(self, rows, tau, n_steps) -> dict:
        damping, every = self._damping, self._all(rows)
        for _ in range(n_steps):
            qvel = self._qvel[every]
            self._set_torque(rows, tau - damping * (qvel if self._identity else qvel[:, self._vadr]))
            self._batch.step(self._ids(rows), nstep=1)
        return {}

    def _instability(self, rows) -> dict[int, str]:
        total = int(self._bad_counts.sum())  # rows not stepped keep their counts: the total rises with a new flag
        if total == self._total:
            return {}
        self._total = total
        counts = self._bad_counts[rows].sum(axis=1)  # this batch's bad-state warnings per row
        risen = counts != self._seen[rows]
        out = {}
        for position in np.flatnonzero(risen):
            row = rows[position]
            self._seen[row] = counts[position]
            numbers = self._earlier[row] + self._batch.warning[row][list(_WARNINGS), 1]
            names = [mujoco.mjtWarning(w).name for w, number in zip(_WARNINGS, numbers) if number]
            out[int(position)] = f"flagged instability ({', '.join(names)}) at t = {self._time[row]:.6g} s"
        return out

    def _read(self, rows) -> tuple[np.ndarray, np.ndarray]:
        every = len(rows) == self.size
        qpos = self._qpos.copy() if every else self._qpos[rows]
        qvel = self._qvel.copy() if every else self._qvel[rows]
        if self._identity:
            return qpos, qvel
        return qpos[:, self._qadr], qvel[:, self._vadr]

    def close(self) -> None:
        """Copy every row's state back into its engine (then mj_forward, as set_state does)."""
        state = self._batch.state
        for row, engine in enumerate(self.engines):
            if engine.data is None:  # closed already
                continue
            mujoco.mj_setState(engine.model, engine.data, state[row], _INTEGRATION_STATE)
            mujoco.mj_forward(engine.model, engine.data)
