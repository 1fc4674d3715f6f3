"""DART backend (``dartpy``, camelCase API). The only module that imports ``dartpy``.

Traps handled here (each measured, see shared/notes/engines.md):
- ``DartLoader.parseSkeleton`` gives a FLOATING root unless told FIXED, and returns ``None`` (instead of
  raising) for a bad file, a relative path or a missing mesh package: turned into EngineError.
- A link without ``<inertial>`` gets 1 kg: the engine URDF always writes one (``plants.urdf``).
- ``setPositions`` with a wrong-size vector only logs: sizes are checked here first.
- URDF limits are not enforced; damping, Coulomb friction and springs are zeroed explicitly; actuators are
  FORCE type and torques go through ``setForces`` (``setCommands`` would clamp to effort).
- Forces are cleared by ``world.step()``: they are set before every step. Self-collision is off.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import dartpy as dart
import numpy as np

from harness.engines.base import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_PIN_POINT,
    EngineBase,
    EngineError,
    EngineSettings,
    UnsupportedFeatureError,
)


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
    capabilities: ClassVar[frozenset[str]] = frozenset({CAP_AUDIT, CAP_PIN_POINT, CAP_COUPLE_JOINTS})
    integrators: ClassVar[tuple[str, ...]] = ("euler",)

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
        self.neutralised += [
            f"time step {self.settings.dt} s (DART default 0.001 s)",
            "root joint FIXED (DartLoader default FLOATING)",
            "joint position limits not enforced, damping 0, Coulomb friction 0, spring stiffness 0",
            "FORCE actuators driven by setForces (setCommands would clamp to effort); force limits infinite",
            "self-collision check off",
            "forces re-set before every world.step() (step clears them)",
        ]
        self._body = {skel.getBodyNode(i).getName(): skel.getBodyNode(i) for i in range(skel.getNumBodyNodes())}
        self._pending_constraints: list = []
        self.set_state(np.array(plant.q0), np.array(plant.qd0))
        self._add_constraints()

    def _add_constraints(self) -> None:
        for constraint in self.plant.constraints:
            translate = getattr(self, f"_add_{type(constraint).__name__}", None)
            if translate is None:
                raise UnsupportedFeatureError(f"engine 'dart' cannot enforce constraint {constraint!r}")
            translate(constraint)

    def _full(self, x: np.ndarray) -> np.ndarray:
        if self._identity:
            return x
        out = np.empty(self.n)
        out[self._index] = x
        return out

    def set_state(self, q, qd) -> None:
        q = self._vector(q, self.n, "q")
        qd = self._vector(qd, self.n, "qd")
        self.skeleton.setPositions(self._full(q))
        self.skeleton.setVelocities(self._full(qd))

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(self.skeleton.getPositions(), dtype=float)
        qd = np.asarray(self.skeleton.getVelocities(), dtype=float)
        if self._identity:
            return q, qd
        return q[self._index], qd[self._index]

    def step(self, tau, n_steps: int = 1) -> None:
        skel, world = self.skeleton, self.world
        tau = np.asarray(tau, dtype=float)
        full = self._full(tau)
        for _ in range(n_steps):
            if self._has_damping:
                full = self._full(tau - self._damping * self.get_state()[1])
            skel.setForces(full)
            world.step()
        q, qd = self.get_state()
        self._check_state(q, qd)

    # -- audit
    def _at(self, q, qd) -> None:
        self.set_state(q, qd)

    def _pick(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return x if self._identity else x[self._index]

    def mass_matrix(self, q) -> np.ndarray:
        self._at(q, np.zeros(self.n))
        m = np.asarray(self.skeleton.getMassMatrix(), dtype=float)
        return m if self._identity else m[np.ix_(self._index, self._index)]

    def bias(self, q, qd) -> np.ndarray:
        self._at(q, qd)
        return self._pick(self.skeleton.getCoriolisAndGravityForces()).copy()

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        self._at(q, qd)
        self.skeleton.setForces(self._full(self._vector(tau, self.n, "tau")))
        self.skeleton.computeForwardDynamics()
        qdd = self._pick(self.skeleton.getAccelerations()).copy()
        self.skeleton.resetGeneralizedForces()
        return qdd

    @classmethod
    def version(cls) -> str:
        return str(dart.__version__)

    def settings_record(self) -> dict[str, Any]:
        record = super().settings_record()
        record["native"] = {"time_step": float(self.world.getTimeStep()), "gravity": np.asarray(self.world.getGravity()).tolist()}
        return record

    def close(self) -> None:
        if getattr(self, "world", None) is not None:
            self.world.removeAllSkeletons()
            self.world = None
