"""MuJoCo backend. The only module that imports ``mujoco``.

Traps handled here (each measured, see shared/notes/engines.md):
- URDF import fuses static bodies and balances inertia unless told not to: a ``<mujoco><compiler>``
  element is inserted into the engine URDF.
- A non-finite or huge state triggers a SILENT reset to the default pose: ``mjDSBL_AUTORESET`` is set and
  ``d.warning`` is checked after every step.
- Torques go through ``qfrc_applied``, which is never clamped (URDF effort limits become actuator
  ``ctrlrange`` clamps, so no actuators are created).
- Contacts are disabled (``mjDSBL_CONTACT``): simxval plants are contact-free and the engine URDF has no
  geometry, but a default contype/conaffinity of 1 would make non-adjacent links collide.
- The default time step is 2 ms: it is always set from the settings. Armature, damping, frictionloss and
  stiffness are checked to be zero after compilation.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from harness.engines.base import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    EngineBase,
    EngineError,
    EngineSettings,
    PhysicsError,
    UnsupportedFeatureError,
)

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}

_WARNINGS = tuple(int(w) for w in mujoco.mjtWarning.__members__.values() if w.name != "mjNWARNING")

_COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true" balanceinertia="false" angle="radian"/></mujoco>'


class MujocoEngine(EngineBase):
    """A plant in MuJoCo (``mujoco`` package), stepped with ``mj_step``."""

    name: ClassVar[str] = "mujoco"
    capabilities: ClassVar[frozenset[str]] = frozenset({CAP_AUDIT, CAP_INTEGRATORS, CAP_PIN_POINT, CAP_COUPLE_JOINTS})
    integrators: ClassVar[tuple[str, ...]] = tuple(_INTEGRATORS)

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)
        text = plant.prepared.engine_path.read_text()
        head, sep, tail = text.partition(">")  # end of the <robot ...> opening tag
        if not head.startswith("<robot"):
            raise EngineError(f"{plant.prepared.engine_path}: not an engine URDF")
        try:
            self.spec = mujoco.MjSpec.from_string(head + sep + _COMPILER + tail)
            self._add_constraints()
            self.model = self.spec.compile()
        except ValueError as exc:
            raise EngineError(f"MuJoCo could not load {plant.urdf}: {exc}") from None
        m = self.model
        m.opt.timestep = self.settings.dt
        m.opt.integrator = _INTEGRATORS[self.settings.integrator]
        m.opt.gravity[:] = self.settings.gravity
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.neutralised += [
            f"time step {self.settings.dt} s (MuJoCo default 0.002 s)",
            "mjDSBL_AUTORESET set: a diverging state is reported, not silently reset",
            "mjDSBL_CONTACT set: no self-collision (default contype = conaffinity = 1)",
            "URDF compiler: fusestatic=false, discardvisual=true, balanceinertia=false",
            "torques through qfrc_applied (no actuators, so no ctrlrange clamp)",
        ]
        for field in ("dof_armature", "dof_damping", "dof_frictionloss", "jnt_stiffness"):
            values = getattr(m, field)
            if np.any(values != 0):
                raise EngineError(f"MuJoCo model of {plant.name!r} has non-zero {field} {values}; expected zeros")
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
        self._full_m = np.zeros((self.n, self.n))
        self.set_state(np.array(plant.q0), np.array(plant.qd0))

    # -- constraints (issue 4 adds the translations)
    def _add_constraints(self) -> None:
        for constraint in self.plant.constraints:
            translate = getattr(self, f"_add_{type(constraint).__name__}", None)
            if translate is None:
                raise UnsupportedFeatureError(f"engine 'mujoco' cannot enforce constraint {constraint!r}")
            translate(constraint)

    # -- state
    def set_state(self, q, qd) -> None:
        q = self._vector(q, self.n, "q")
        qd = self._vector(qd, self.n, "qd")
        d = self.data
        d.qpos[self._qadr] = q
        d.qvel[self._vadr] = qd
        d.qacc_warmstart[:] = 0
        mujoco.mj_forward(self.model, d)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        if self._identity:
            return d.qpos.copy(), d.qvel.copy()
        return d.qpos[self._qadr], d.qvel[self._vadr]

    def step(self, tau, n_steps: int = 1) -> None:
        m, d = self.model, self.data
        applied = d.qfrc_applied
        tau = np.asarray(tau, dtype=float)
        for _ in range(n_steps):
            if self._has_damping:
                qd = d.qvel if self._identity else d.qvel[self._vadr]
                total = tau - self._damping * qd
            else:
                total = tau
            if self._identity:
                applied[:] = total
            else:
                applied[self._vadr] = total
            mujoco.mj_step(m, d)
        warning = d.warning  # indexing is cheap; iterating the list is not (~40 us)
        count = sum(warning[i].number for i in _WARNINGS)
        if count != self._warnings:
            self._warnings = count
            names = [mujoco.mjtWarning(i).name for i in _WARNINGS if warning[i].number]
            raise PhysicsError(f"engine 'mujoco' flagged instability ({', '.join(names)}) at t = {d.time:.6g} s")
        q, qd = self.get_state()
        self._check_state(q, qd)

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
        self._at(q, np.zeros(self.n))
        mujoco.mj_fullM(self.model, self.data, self._full_m)
        return self._full_m[np.ix_(self._vadr, self._vadr)].copy()

    def bias(self, q, qd) -> np.ndarray:
        self._at(q, qd)
        return self.data.qfrc_bias[self._vadr].copy()

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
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
        return record

    def close(self) -> None:
        self.data = None
