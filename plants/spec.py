"""The plant specification: a URDF, its actuated joints, limits, initial state and constraints."""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from plants.urdf import FRICTION_POLICIES, PreparedURDF, URDFError, _cache_dir, prepare, read_urdf
from plants.validate import joint_vector

if TYPE_CHECKING:
    from plants.constraints import Constraint, ConstraintModel
    from plants.reference import ReferenceDynamics


class PlantError(ValueError):
    """A plant specification that cannot be used (bad names, shapes or values)."""


def _vector(values, n: int, what: str, plant: str, *, positive: bool = False) -> tuple[float, ...] | None:
    if values is None:
        return None
    arr = joint_vector(
        values,
        n,
        what,
        error=PlantError,
        where=f"plant {plant!r}",
        broadcast=True,
        positive=positive,
        allow_inf=positive,
    )
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class Plant:
    """A fully actuated, fixed-base mechanism described by a URDF.

    Attributes:
        name: registry name, e.g. ``"pendulum3"``.
        urdf: path of the user's URDF (never modified; normalised copies are cached, see ``plants.urdf``).
        joints: actuated joint names; this order is the order of q, q' and tau everywhere in simxval.
        torque_limits: (n,) actuator limits in N m (N for prismatic joints), or None for unlimited.
            The harness applies them when a run asks for the plant's limits; engines' own clamps stay off.
        q0, qd0: default initial state, (n,) in rad and rad/s.
        constraints: holonomic constraints (``plants.PinPoint``, ``plants.CoupleJoints``).
        package_dirs: folders searched for ``package://`` meshes.
        locked_joints: (joint, position) pairs welded in place before anything simulates the URDF.
        friction: what to do with Coulomb friction in the URDF, one of ``plants.urdf.FRICTION_POLICIES``:
            ``"refuse"`` (the default: engines model it differently) or ``"drop"`` (removed for every engine and
            the reference; listed in ``prepared.changes`` and so in every result's provenance).
        description: one line for listings and reports.
    """

    name: str
    urdf: Path
    joints: tuple[str, ...]
    torque_limits: tuple[float, ...] | None = None
    q0: tuple[float, ...] = ()
    qd0: tuple[float, ...] = ()
    constraints: tuple["Constraint", ...] = ()
    package_dirs: tuple[Path, ...] = ()
    locked_joints: tuple[tuple[str, float], ...] = ()
    friction: str = "refuse"
    description: str = ""

    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike,
        *,
        name: str | None = None,
        joints: Sequence[str] | None = None,
        torque_limits: Sequence[float] | float | str | None = None,
        q0: Sequence[float] | None = None,
        qd0: Sequence[float] | None = None,
        constraints: Iterable["Constraint"] = (),
        package_dirs: Iterable[str | os.PathLike] = (),
        locked_joints: dict[str, float] | None = None,
        friction: str = "refuse",
        description: str = "",
    ) -> "Plant":
        """Read, check and describe a URDF; raise ``URDFError``/``PlantError`` with a one-line reason.

        ``joints`` defaults to every moving joint in file order; ``torque_limits="urdf"`` takes the URDF's
        ``effort`` limits; ``friction="drop"`` removes Coulomb friction instead of refusing the URDF. The URDF is
        parsed and normalised here, so a bad file fails now, not in a worker.
        """
        path = Path(path).expanduser().resolve()
        dirs = tuple(Path(d).expanduser().resolve() for d in package_dirs)
        model = read_urdf(path, dirs)
        locked = _locked_joints(locked_joints or {}, name or model.robot_name)
        _check_friction(friction, name or model.robot_name)
        prepared = _prepare(path, dirs, locked, friction, _mtime(path), _cache_dir())
        name = name or model.robot_name
        if joints is None:
            joints = prepared.joints
        joints = tuple(joints)
        if sorted(joints) != sorted(prepared.joints) or len(set(joints)) != len(joints):
            raise PlantError(
                f"plant {name!r}: joints must be a permutation of the moving joints {list(prepared.joints)}, "
                f"got {list(joints)}"
                " (lock any joint you do not actuate)"
            )
        n = len(joints)
        if isinstance(torque_limits, str):
            if torque_limits != "urdf":
                raise PlantError(
                    f"plant {name!r}: torque_limits={torque_limits!r}; use 'urdf', a number or {n} numbers"
                )
            order = [prepared.joints.index(j) for j in joints]
            torque_limits = prepared.effort[order]
        plant = cls(
            name=name,
            urdf=path,
            joints=joints,
            torque_limits=_vector(torque_limits, n, "torque_limits", name, positive=True),
            q0=_vector(q0 if q0 is not None else np.zeros(n), n, "q0", name),
            qd0=_vector(qd0 if qd0 is not None else np.zeros(n), n, "qd0", name),
            constraints=tuple(constraints),
            package_dirs=dirs,
            locked_joints=locked,
            friction=friction,
            description=description,
        )
        plant.validate()
        return plant

    # -- derived data (cached per process; the dataclass itself stays a frozen, hashable value)
    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joints)

    @property
    def prepared(self) -> PreparedURDF:
        """The normalised reference and engine URDFs (see ``plants.urdf.prepare``), their cached files checked
        on every access (``PreparedURDF.verified``: rewritten if someone edited them)."""
        key = (self.urdf, self.package_dirs, self.locked_joints, self.friction, _mtime(self.urdf), _cache_dir())
        return _prepare(*key).verified()

    @property
    def damping(self) -> np.ndarray:
        """Viscous joint damping (n,) in N m s/rad, applied by the harness on every engine."""
        prepared = self.prepared
        return prepared.damping[[prepared.joints.index(j) for j in self.joints]]

    def reference(self) -> "ReferenceDynamics":
        """The Pinocchio reference dynamics (one instance per process and plant)."""
        return _reference(self)

    def constraint_model(self) -> "ConstraintModel":
        """phi(q), J(q), psi(q, q') and the paper's projectors for this plant's constraints."""
        from plants.constraints import ConstraintModel

        return _constraint_model(self, ConstraintModel)

    def project(self, q) -> np.ndarray:
        """The configuration nearest to q (n,) that satisfies the plant's constraints (q itself if none)."""
        from plants.constraints import project

        return project(self, q)

    def validate(self) -> None:
        """Check the spec against its URDF; raise ``PlantError`` naming what is wrong."""
        if not self.name or not isinstance(self.name, str):
            raise PlantError("a plant needs a non-empty name")
        for what, values in (("q0", self.q0), ("qd0", self.qd0)):
            joint_vector(values, self.n, what, error=PlantError, where=f"plant {self.name!r}")
        _locked_joints(dict(self.locked_joints), self.name)
        _check_friction(self.friction, self.name)
        for constraint in self.constraints:
            constraint.check(self)

    def with_(self, **changes: Any) -> "Plant":
        """A copy with some fields changed, validated (``dataclasses.replace`` + ``validate``)."""
        plant = replace(self, **changes)
        plant.validate()
        return plant

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly record of the spec, for provenance."""
        return {
            "name": self.name,
            "urdf": str(self.urdf),
            "joints": list(self.joints),
            "torque_limits": None if self.torque_limits is None else list(self.torque_limits),
            "q0": list(self.q0),
            "qd0": list(self.qd0),
            "constraints": [c.describe() for c in self.constraints],
            "locked_joints": dict(self.locked_joints),
            "friction": self.friction,
            "damping": self.damping.tolist(),
            "normalisation": list(self.prepared.changes),
        }


def _locked_joints(locked: dict[str, float], plant: str) -> tuple[tuple[str, float], ...]:
    """``locked`` as sorted (joint, position) pairs; PlantError for a position that is not a finite number."""
    out = []
    for joint, value in locked.items():
        try:
            position = float(value)
        except (TypeError, ValueError):
            position = math.nan
        if not math.isfinite(position):
            raise PlantError(
                f"plant {plant!r}: locked_joints[{joint!r}] = {value!r}; a locked joint's position must be a finite "
                "number (rad, or m for a prismatic joint)"
            )
        out.append((str(joint), position))
    return tuple(sorted(out))


def _check_friction(friction: Any, plant: str) -> None:
    if friction not in FRICTION_POLICIES:
        raise PlantError(
            f"plant {plant!r}: friction={friction!r}; valid values: 'refuse' (a URDF with Coulomb friction is "
            "refused, the default) or 'drop' (it is removed for every engine and the reference, and recorded)"
        )


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0


@functools.lru_cache(maxsize=None)
def _prepare(
    path: Path,
    package_dirs: tuple[Path, ...],
    locked: tuple[tuple[str, float], ...],
    friction: str,
    mtime: float,
    cache: Path,
) -> PreparedURDF:
    # keyed by the user's file's mtime and the cache folder: an edited URDF or a new SIMXVAL_CACHE prepares again
    return prepare(read_urdf(path, package_dirs), dict(locked), friction)


@functools.lru_cache(maxsize=None)
def _reference(plant: Plant) -> "ReferenceDynamics":
    from plants.reference import ReferenceDynamics

    return ReferenceDynamics(plant.prepared.reference_path, plant.joints, plant.damping)


@functools.lru_cache(maxsize=None)
def _constraint_model(plant: Plant, cls):
    return cls(plant)


__all__ = ["Plant", "PlantError", "URDFError"]
