"""The plant specification: a URDF, its actuated joints, limits, initial state, constraints and what it can touch."""

from __future__ import annotations

import functools
import hashlib
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import numpy as np

from plants.environment import Environment
from plants.urdf import (
    COLLISION_POLICIES,
    DAMPING_POLICIES,
    FRICTION_POLICIES,
    LIMIT_POLICIES,
    PreparedURDF,
    URDFError,
    _cache_dir,
    prepare,
    read_urdf,
)
from plants.urdf_collision import sphere_records
from plants.validate import joint_vector

if TYPE_CHECKING:
    from plants.constraints import Constraint, ConstraintModel
    from plants.reference import ReferenceDynamics


class PlantError(ValueError):
    """A plant specification that cannot be used (bad names, shapes or values)."""


class DampingError(PlantError):
    """A plant whose explicit joint damping diverges at the chosen time step (see :func:`check_damping`)."""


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
        damping_policy: what to do with the URDF's viscous joint damping, one of
            ``plants.urdf.DAMPING_POLICIES``: ``"keep"`` (the default: applied by the harness as
            -damping * q' on every engine and in the reference, see :attr:`damping` and :func:`check_damping`)
            or ``"drop"`` (removed everywhere, listed in ``prepared.changes``). ``from_urdf(damping=...)``.
        limits: the joint position limits, one of ``plants.urdf.LIMIT_POLICIES``: ``"remove"`` (the default: no
            engine sees any) or ``"keep"`` (the URDF's revolute and prismatic ``<limit lower upper>`` stay in the
            engine and reference URDFs; only engines declaring ``CAP_JOINT_LIMITS`` run the plant). See
            :attr:`position_limits` and ``plants.urdf_limits``.
        collision: the URDF's collision shapes, one of ``plants.urdf.COLLISION_POLICIES``: ``"none"`` (the default:
            dropped, the plant is contact-free) or ``"primitives"`` (its sphere, box and cylinder shapes stay in the
            engine URDF; a collision mesh is refused). See :attr:`collision_spheres` and ``plants.urdf_collision``.
        environment: what the collision shapes can touch (``plants.environment.Environment``: a ground plane,
            fixed boxes, the friction of every pair); empty by default. A non-empty environment needs
            ``collision="primitives"`` and at least one kept shape; a mapping is read by ``Environment.from_dict``.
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
    damping_policy: str = "keep"
    limits: str = "remove"
    collision: str = "none"
    environment: Environment = Environment()

    def __post_init__(self) -> None:
        environment = self.environment
        if isinstance(environment, Mapping) or environment is None:
            environment = Environment.from_dict(environment)
        if not isinstance(environment, Environment):
            raise PlantError(
                f"plant {self.name!r}: environment = {environment!r}; give a plants.environment.Environment"
            )
        # an empty environment is the default whatever its contact parameters: nothing to touch, nothing to record
        object.__setattr__(self, "environment", Environment() if environment.empty else environment)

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
        damping: str = "keep",
        limits: str = "remove",
        collision: str = "none",
        environment: Environment | Mapping[str, Any] | None = None,
    ) -> "Plant":
        """Read, check and describe a URDF; raise ``URDFError``/``PlantError`` with a one-line reason.

        ``joints`` defaults to every moving joint in file order; ``torque_limits="urdf"`` takes the URDF's
        ``effort`` limits (N m, or N): a joint without one is unlimited (inf), and one written as ``effort="0"``
        is an error naming the joint (many URDFs write 0 for "not given": give the limits as numbers);
        ``friction="drop"`` removes Coulomb friction instead of refusing the URDF; ``damping="drop"`` removes
        the URDF's viscous damping (``"keep"``, the default, applies it: see :func:`check_damping`);
        ``limits="keep"`` keeps the URDF's position limits (each revolute and prismatic joint must give finite
        lower < upper; ``q0`` must lie within them); ``collision="primitives"`` keeps the URDF's sphere, box and
        cylinder collision shapes for the engines (a collision mesh is a URDFError naming its link) and
        ``environment`` (an ``Environment`` or its ``describe()`` table) is what they can touch.
        ``locked_joints`` positions must lie within each joint's limits. The URDF is parsed and normalised here,
        so a bad file fails now, not in a worker; files above ``plants.urdf.MAX_URDF_BYTES`` and plants above
        ``plants.urdf.MAX_JOINTS`` moving joints are refused before any engine sees them.
        """
        path = Path(path).expanduser().resolve()
        dirs = tuple(Path(d).expanduser().resolve() for d in package_dirs)
        model = read_urdf(path, dirs)
        locked = _locked_joints(locked_joints or {}, name or model.robot_name)
        _check_friction(friction, name or model.robot_name)
        _check_damping_policy(damping, name or model.robot_name)
        _check_limit_policy(limits, name or model.robot_name)
        _check_collision_policy(collision, name or model.robot_name)
        prepared = _prepare(path, dirs, locked, friction, damping, limits, collision, _mtime(path), _cache_dir())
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
            torque_limits = _urdf_limits(prepared, joints, name)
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
            damping_policy=damping,
            limits=limits,
            collision=collision,
            environment=Environment.from_dict(environment) if isinstance(environment, Mapping) else environment,
        )
        plant.validate()
        return plant

    @classmethod
    def from_source(cls, source: dict[str, Any], *, check_digest: bool = True) -> "Plant":
        """The plant :meth:`source` describes, rebuilt with :meth:`from_urdf`.

        With ``check_digest`` a URDF whose bytes no longer have ``source["urdf_sha256"]`` is a PlantError (the
        stored results belong to another model). Constraints are rebuilt from their ``describe()`` records.
        """
        from plants.constraints import CoupleJoints, PinPoint

        where = f"plant {source.get('name')!r}"
        path = Path(source["urdf"])
        if not path.is_file():
            raise PlantError(f"{where}: its URDF {path} does not exist any more")
        if check_digest and source.get("urdf_sha256") and urdf_sha256(path) != source["urdf_sha256"]:
            raise PlantError(
                f"{where}: {path} has changed since it was recorded (sha256 {urdf_sha256(path)[:16]}..., recorded "
                f"{source['urdf_sha256'][:16]}...)"
            )
        kinds = {"PinPoint": PinPoint, "CoupleJoints": CoupleJoints}
        constraints = []
        for record in source.get("constraints", ()):
            fields = dict(record)
            kind = fields.pop("type", None)
            if kind not in kinds:
                raise PlantError(f"{where}: unknown constraint type {kind!r}; known: {', '.join(kinds)}")
            constraints.append(kinds[kind](**fields))
        return cls.from_urdf(
            path,
            name=source["name"],
            joints=source.get("joints"),
            torque_limits=source.get("torque_limits"),
            q0=source.get("q0"),
            qd0=source.get("qd0"),
            constraints=constraints,
            package_dirs=source.get("package_dirs", ()),
            locked_joints=source.get("locked_joints") or {},
            friction=source.get("friction", "refuse"),
            damping=source.get("damping", "keep"),
            limits=source.get("limits", "remove"),
            collision=source.get("collision", "none"),
            environment=source.get("environment"),
            description=source.get("description", ""),
        )

    # -- derived data (cached per process; the dataclass itself stays a frozen, hashable value)
    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joints)

    @property
    def prepared(self) -> PreparedURDF:
        """The normalised reference and engine URDFs (see ``plants.urdf.prepare``), their cached files checked
        on every access (``PreparedURDF.verified``: rewritten if someone edited them)."""
        key = (
            self.urdf,
            self.package_dirs,
            self.locked_joints,
            self.friction,
            self.damping_policy,
            self.limits,
            self.collision,
        )
        return _prepare(*key, _mtime(self.urdf), _cache_dir()).verified()

    @property
    def damping(self) -> np.ndarray:
        """Viscous joint damping (n,) in N m s/rad, applied by the harness on every engine (zeros with
        ``damping_policy == "drop"``)."""
        prepared = self.prepared
        return prepared.damping[[prepared.joints.index(j) for j in self.joints]]

    @property
    def position_limits(self) -> np.ndarray:
        """(n, 2) joint position limits (lower, upper) in plant order, rad (m for prismatic joints): the URDF's
        with ``limits == "keep"``, -inf / +inf for a continuous joint and for every joint with ``"remove"``."""
        prepared = self.prepared
        return prepared.position_limits[[prepared.joints.index(j) for j in self.joints]]

    @property
    def collision_spheres(self) -> tuple[tuple[str, tuple[float, float, float], float], ...]:
        """(link, centre (3,) m in the link frame, radius m) of each sphere collision shape the engines keep
        (``collision == "primitives"``; empty otherwise). The links are those of the user's URDF, so frames of
        the reference model: the centre in the world is ``reference().frame_placement(link, q)`` applied to it."""
        return sphere_records(self.prepared.collision_shapes)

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
        _check_damping_policy(self.damping_policy, self.name)
        _check_limit_policy(self.limits, self.name)
        _check_collision_policy(self.collision, self.name)
        _check_environment(self)
        check_within_limits(self, self.q0)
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
            "damping_policy": self.damping_policy,
            "damping": self.damping.tolist(),
            "normalisation": list(self.prepared.changes),
            **_limits_field(self),
            **_contact_fields(self),
        }

    def source(self) -> dict[str, Any]:
        """Everything :meth:`from_source` (so :meth:`from_urdf`) needs to rebuild this plant, JSON-friendly.

        Keys: ``name``, ``urdf`` (absolute path of the user's file), ``urdf_sha256`` (64 hex digits of the file's
        bytes, to tell a stored case's model from an edited file), ``package_dirs`` (absolute paths),
        ``locked_joints`` ({joint: rad or m}), ``friction`` and ``damping`` (the policies), ``torque_limits``
        (``"urdf"`` when they are the URDF's effort limits, else (n,) N m or None), ``joints``, ``q0`` (rad),
        ``qd0`` (rad/s), ``constraints`` (their ``describe()`` records), ``description``, ``limits`` (only
        when ``"keep"``, as in :meth:`describe`: a plant at the default reads as it did before the field),
        ``collision`` (only when ``"primitives"``) and ``environment`` (its ``describe()``, only when not empty). Unlike
        :meth:`describe`, nothing here enters a plant's digest: paths and policies name the inputs, the digest
        hashes what they produce.
        """
        limits: Any = None if self.torque_limits is None else list(self.torque_limits)
        if limits is not None:
            order = [self.prepared.joints.index(j) for j in self.joints]
            if not self.prepared.zero_effort and list(self.prepared.effort[order]) == limits:
                limits = "urdf"
        return {
            "name": self.name,
            "urdf": str(self.urdf),
            "urdf_sha256": urdf_sha256(self.urdf),
            "package_dirs": [str(d) for d in self.package_dirs],
            "locked_joints": dict(self.locked_joints),
            "friction": self.friction,
            "damping": self.damping_policy,
            "torque_limits": limits,
            "joints": list(self.joints),
            "q0": list(self.q0),
            "qd0": list(self.qd0),
            "constraints": [c.describe() for c in self.constraints],
            "description": self.description,
            **_limits_field(self),
            **_contact_fields(self),
        }


def urdf_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 (64 hex digits) of a file's bytes; cached per (path, size, mtime)."""
    path = Path(path)
    try:
        stat = path.stat()
    except OSError:
        raise PlantError(f"{path}: URDF file not found") from None
    return _sha256(path, stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=256)
def _sha256(path: Path, size: int, mtime_ns: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _urdf_limits(prepared: PreparedURDF, joints: Sequence[str], plant: str) -> np.ndarray:
    """The URDF's effort limits (N m, or N) in ``joints`` order; inf where none is given, PlantError for 0."""
    zero = [j for j in joints if j in prepared.zero_effort]
    if zero:
        raise PlantError(
            f"plant {plant!r}: torque_limits='urdf' but joint {zero[0]!r} has effort=\"0\" in the URDF"
            + (f" (and {len(zero) - 1} more)" if len(zero) > 1 else "")
            + "; a zero effort limit is no actuator: give the limits as numbers (N m), or fix the URDF's effort"
        )
    return prepared.effort[[prepared.joints.index(j) for j in joints]]


def urdf_torque_limits(plant: Plant) -> tuple[float, ...]:
    """The effort limits written in ``plant``'s URDF, (n,) N m (N for prismatic joints) in plant order.

    A PlantError names the first joint whose effort is 0 or missing: unlike ``from_urdf(torque_limits="urdf")``,
    which takes a missing effort as no limit, this is for a case that records its limits as finite numbers.
    """
    limits = _urdf_limits(plant.prepared, plant.joints, plant.name)
    missing = [j for j, v in zip(plant.joints, limits) if not np.isfinite(v)]
    if missing:
        raise PlantError(
            f'plant {plant.name!r}: torque_limits = "urdf" but joint {missing[0]!r} has no effort limit in the URDF'
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
            + "; give the limits as numbers (N m)"
        )
    return tuple(float(v) for v in limits)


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


def _check_damping_policy(damping: Any, plant: str) -> None:
    if damping not in DAMPING_POLICIES:
        raise PlantError(
            f"plant {plant!r}: damping={damping!r}; valid values: 'keep' (the URDF's joint damping is applied by the "
            "harness on every engine, the default) or 'drop' (it is removed for every engine and the reference, "
            "and recorded)"
        )


def _check_limit_policy(limits: Any, plant: str) -> None:
    if limits not in LIMIT_POLICIES:
        raise PlantError(
            f"plant {plant!r}: limits={limits!r}; valid values: 'remove' (no engine sees the URDF's position limits, "
            "the default) or 'keep' (they stay in the model, for engines that enforce joint limits)"
        )


def check_within_limits(plant: Plant, q: Sequence[float], what: str = "q0") -> None:
    """Raise :class:`PlantError` if a position limit the plant keeps excludes ``q`` (n,) in rad (or m), named
    ``what`` in the message: a run started there would begin inside a limit. A no-op with ``limits="remove"``."""
    if plant.limits != "keep":
        return
    for joint, value, (lower, upper) in zip(plant.joints, q, plant.position_limits):
        if not lower <= value <= upper:
            raise PlantError(
                f"plant {plant.name!r}: {what}[{joint!r}] = {value:g} lies outside the joint's position limits "
                f"[{lower:g}, {upper:g}] (limits='keep'); start within them"
            )


def _check_collision_policy(collision: Any, plant: str) -> None:
    if collision not in COLLISION_POLICIES:
        raise PlantError(
            f"plant {plant!r}: collision={collision!r}; valid values: 'none' (the URDF's collision shapes are dropped, "
            "the default) or 'primitives' (its sphere, box and cylinder shapes stay, for contact with an environment)"
        )


def _check_environment(plant: Plant) -> None:
    """A non-empty environment needs collision shapes to touch it: PlantError otherwise."""
    if plant.environment.empty:
        return
    if plant.collision != "primitives":
        raise PlantError(
            f"plant {plant.name!r}: an environment is given but collision={plant.collision!r}: nothing of the plant "
            "could touch it; use collision='primitives'"
        )
    if not plant.prepared.collision_shapes:
        raise PlantError(
            f"plant {plant.name!r}: an environment is given but its URDF has no sphere, box or cylinder "
            "<collision> shape to touch it"
        )


def _contact_fields(plant: Plant) -> dict[str, Any]:
    """``collision`` and ``environment`` when not at their defaults (as :func:`_limits_field`): a contact-free plant's
    records and digest stay as they were; a non-empty environment is part of the model, so of the digest."""
    fields: dict[str, Any] = {}
    if plant.collision != "none":
        fields["collision"] = plant.collision
    if not plant.environment.empty:
        fields["environment"] = plant.environment.describe()
    return fields


def _limits_field(plant: Plant) -> dict[str, str]:
    """``{"limits": ...}`` when the plant keeps its limits, else nothing: a field added after results were first
    published, left out at its default so a contact-free plant's records (and digest) stay as they were."""
    return {} if plant.limits == "remove" else {"limits": plant.limits}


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
    damping: str,
    limits: str,
    collision: str,
    mtime: float,
    cache: Path,
) -> PreparedURDF:
    # keyed by the user's file's mtime and the cache folder: an edited URDF or a new SIMXVAL_CACHE prepares again
    return prepare(read_urdf(path, package_dirs), dict(locked), friction, damping, limits, collision)


@functools.lru_cache(maxsize=None)
def _reference(plant: Plant) -> "ReferenceDynamics":
    from plants.reference import ReferenceDynamics

    return ReferenceDynamics(plant.prepared.reference_path, plant.joints, plant.damping)


@functools.lru_cache(maxsize=None)
def _constraint_model(plant: Plant, cls):
    return cls(plant)


__all__ = [
    "DampingError",
    "Plant",
    "PlantError",
    "URDFError",
    "check_within_limits",
    "urdf_sha256",
    "urdf_torque_limits",
]
