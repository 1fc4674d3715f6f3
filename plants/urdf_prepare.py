"""Normalising a checked URDF (step 2 of ``plants.urdf``): :func:`prepare` writes the reference and engine
URDFs into the cache and describes them in a :class:`PreparedURDF`; the floors, placeholders and policies it
applies are defined here (see the ``plants.urdf`` docstring for what each copy holds)."""

from __future__ import annotations

import hashlib
import numbers
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from plants.urdf_cache import _cache_dir, _ensure_file
from plants.urdf_collision import (
    CollisionShape,
    check_collision_policy,
    collision_change,
    collision_element,
    collision_shapes,
)
from plants.urdf_limits import LIMITED_TYPES, check_limit_policy, kept_bounds, limit_change, position_limits
from plants.urdf_limits import UNLIMITED_POSITION_TEXT as UNLIMITED
from plants.urdf_read import (
    MAX_JOINTS,
    MOVING_TYPES,
    Inertial,
    JointInfo,
    URDFError,
    URDFModel,
    _breaks_triangle,
    _inertia_error,
    matrix_to_rpy,
    size_limit,
)
from plants.urdf_read import format_floats as _fmt


@dataclass(frozen=True)
class PreparedURDF:
    """The two normalised URDFs of a plant and what the normalisation did.

    ``frame_in_engine`` maps every link name of the original URDF to ``(engine_link, transform)``: the link
    of the engine URDF it was merged into and the (4, 4) pose of the original link frame in that link.

    The files live in a content-addressed cache folder that anyone can edit. :meth:`verified` checks that they
    still hold ``texts`` and rewrites them if not; ``Plant.prepared`` calls it on every access, so an engine
    that reads ``plant.prepared.engine_path`` reads the model the plant was prepared with.
    """

    reference_path: Path
    engine_path: Path
    joints: tuple[str, ...]
    damping: np.ndarray
    effort: np.ndarray
    frame_in_engine: dict[str, tuple[str, np.ndarray]]
    engine_links: tuple[str, ...]
    root: str
    changes: tuple[str, ...]
    #: (n, 2) (lower, upper) position limits kept in both URDFs, rad (or m); -inf, +inf where none is kept
    position_limits: np.ndarray
    #: (reference URDF text, engine URDF text): what the two files must hold
    texts: tuple[str, str] = field(default=("", ""), repr=False, compare=False)
    #: moving joints whose URDF effort limit is written as 0 (``effort`` holds inf for them, as for no limit)
    zero_effort: tuple[str, ...] = ()
    #: the primitive collision shapes the engine URDF keeps (``collision="primitives"``, ``plants.urdf_collision``),
    #: each on its link of the original URDF (a frame of the reference model)
    collision_shapes: tuple[CollisionShape, ...] = field(default=(), repr=False)

    def verified(self) -> "PreparedURDF":
        """``self``, after making sure both cached files hold ``texts`` (rewritten if edited or deleted).

        Cheap on the hot path: one ``os.stat`` per file while the file is unchanged since this process last
        compared it; a changed file (inode, size, mtime or ctime) or a new process compares the bytes.
        Raises :class:`URDFError` if a file has to be written and the cache folder is not writable.
        """
        _ensure_file(self.reference_path, self.texts[0])
        _ensure_file(self.engine_path, self.texts[1])
        return self


def _inertial_element(inertial: Inertial) -> ET.Element:
    elem = ET.Element("inertial")
    ET.SubElement(elem, "origin", xyz=_fmt(inertial.com), rpy="0 0 0")
    ET.SubElement(elem, "mass", value=repr(float(inertial.mass)))
    i = inertial.inertia
    ET.SubElement(
        elem,
        "inertia",
        ixx=repr(float(i[0, 0])),
        ixy=repr(float(i[0, 1])),
        ixz=repr(float(i[0, 2])),
        iyy=repr(float(i[1, 1])),
        iyz=repr(float(i[1, 2])),
        izz=repr(float(i[2, 2])),
    )
    return elem


def _combine(a: Inertial, b: Inertial, b_in_a: np.ndarray) -> Inertial:
    """Composite of ``a`` and ``b`` (b's frame at pose ``b_in_a``), expressed in a's frame."""
    rot, pos = b_in_a[:3, :3], b_in_a[:3, 3]
    com_b = rot @ b.com + pos
    inertia_b = rot @ b.inertia @ rot.T
    mass = a.mass + b.mass
    if mass <= 0:
        return Inertial(0.0, np.zeros(3), np.zeros((3, 3)))
    com = (a.mass * a.com + b.mass * com_b) / mass

    def shifted(m: float, inertia: np.ndarray, c: np.ndarray) -> np.ndarray:
        d = c - com
        return inertia + m * (d @ d * np.eye(3) - np.outer(d, d))

    return Inertial(mass, com, shifted(a.mass, a.inertia, a.com) + shifted(b.mass, inertia_b, com_b))


def _joint_element(
    joint: JointInfo,
    jtype: str,
    parent: str,
    origin: np.ndarray,
    effort: float,
    bounds: tuple[float, float] | None = None,
) -> ET.Element:
    """A normalised ``<joint>``; ``bounds`` (rad, or m) are the position limits kept, None for the placeholders."""
    elem = ET.Element("joint", name=joint.name, type=jtype)
    ET.SubElement(elem, "origin", xyz=_fmt(origin[:3, 3]), rpy=_fmt(matrix_to_rpy(origin[:3, :3])))
    ET.SubElement(elem, "parent", link=parent)
    ET.SubElement(elem, "child", link=joint.child)
    if jtype != "fixed":
        ET.SubElement(elem, "axis", xyz=_fmt(joint.axis))
    if jtype in LIMITED_TYPES:
        lower, upper = (repr(float(b)) for b in bounds) if bounds else ("-" + UNLIMITED, UNLIMITED)
        ET.SubElement(elem, "limit", lower=lower, upper=upper, effort=repr(effort), velocity="1e6")
    elif jtype == "continuous":
        ET.SubElement(elem, "limit", effort=repr(effort), velocity="1e6")
    return elem


#: PyBullet reads a URDF with ``readLine(file, buffer, 8192)`` and appends a newline after every piece, so
#: a line of 8192 bytes or more is cut in two: a number at the cut splits (``-0.5`` becomes ``-0`` and
#: ``.5``) and the file loads as a different model or not at all. Every written line must be shorter.
PYBULLET_MAX_LINE = 8191


def _urdf_text(robot: ET.Element) -> str:
    """The text of a normalised URDF: one element per line (see ``PYBULLET_MAX_LINE``), floats as ``repr``."""
    ET.indent(robot, space="  ")
    text = ET.tostring(robot, encoding="unicode") + "\n"
    longest = max(text.splitlines(), key=len)
    if len(longest.encode()) >= PYBULLET_MAX_LINE:  # only reachable with kilobyte-long names
        raise URDFError(
            f"a line of the normalised URDF of {robot.get('name')!r} is {len(longest.encode())} bytes long; PyBullet "
            f"cuts lines at {PYBULLET_MAX_LINE} bytes: shorten the names in {longest[:60]!r}..."
        )
    return text


#: Mass (kg) and principal inertia (kg m^2) given to a massless link that ends a moving joint, in
#: the reference and engine URDF alike: MuJoCo refuses massless moving bodies, the others would give 1 kg.
PLACEHOLDER_MASS = 1e-9
PLACEHOLDER_INERTIA = 1e-12

# Floors for every moving body the engines see (a link with the links welded to it merged in), checked before
# any engine loads the model. Measured with mujoco 4.0.1: its compiler refuses a moving body lighter than
# mjMINVAL = 1e-15 kg ("mass and inertia of moving bodies must be larger than mjMINVAL") and, on ANY body,
# a non-zero inertia tensor whose smallest principal moment is below mjEPS = 1e-14 kg m^2 ("inertia must
# have positive eigenvalues": its URDF import passes every non-zero tensor as fullinertia), while PyBullet,
# DART and Pinocchio load such bodies; the plant would fail in MuJoCo alone.
#: Smallest principal moment (kg m^2) of a moving body: 100x MuJoCo's mjEPS, because MuJoCo re-diagonalises
#: the tensor and loses ~1e-16 of the largest moment, so bodies up to 1e2 kg m^2 stay clear of its limit.
#: Equal to PLACEHOLDER_INERTIA.
MIN_PRINCIPAL_INERTIA = 1e-12
#: Smallest mass (kg) of a moving body: the harness's own placeholder for a massless frame. A lighter "mass"
#: is a massless frame in all but name (write mass 0 to have it treated as one); no inertia it could have
#: (m k^2, radius of gyration k of a few mm) clears MuJoCo's 1e-14 kg m^2 (a 1e-12 kg link fails there).
MIN_BODY_MASS = PLACEHOLDER_MASS
#: Mass (kg) and principal inertia (kg m^2) the engines get for a root link whose own are massless or
#: degenerate: the root is welded to the world, so they cannot act.
ROOT_PLACEHOLDER_MASS = 1.0
ROOT_PLACEHOLDER_INERTIA = 1e-3


def _well_formed(body: Inertial) -> bool:
    return body.mass >= MIN_BODY_MASS and float(np.linalg.eigvalsh(body.inertia)[0]) >= MIN_PRINCIPAL_INERTIA


def _moments_text(body: Inertial) -> str:
    return ", ".join(f"{m:.3g}" for m in np.linalg.eigvalsh(body.inertia))


def _check_moving_body(
    model: URDFModel, joint: JointInfo, body: Inertial, frame_in_engine: dict[str, tuple[str, np.ndarray]]
) -> None:
    """Refuse a moving engine body (``joint.child`` with its welded links merged) below the floors."""
    if _well_formed(body):
        return
    welded = sorted(name for name, (host, _) in frame_in_engine.items() if host == joint.child and name != joint.child)
    what = f"link {joint.child!r}" + (f" (with {', '.join(map(repr, welded))} welded to it)" if welded else "")
    if body.mass < MIN_BODY_MASS:
        raise URDFError(
            f"{model.path}: {what}, moved by joint {joint.name!r}, weighs {body.mass:.3g} kg, below the "
            f"{MIN_BODY_MASS:g} kg floor of a moving body (plants.urdf.MIN_BODY_MASS); give it its real mass, or "
            "mass 0 if it is a massless frame"
        )
    raise URDFError(
        f"{model.path}: {what}, moved by joint {joint.name!r}, has principal moments of inertia "
        f"{_moments_text(body)} kg m^2, a point mass or a thin rod: the smallest is below the "
        f"{MIN_PRINCIPAL_INERTIA:g} kg m^2 floor of a moving body (plants.urdf.MIN_PRINCIPAL_INERTIA; MuJoCo refuses "
        "such bodies); give the link its inertia tensor"
    )


#: What ``prepare`` does with Coulomb friction (``<dynamics friction>``) on a moving joint: ``"refuse"`` it
#: (MuJoCo frictionloss, PyBullet motors and DART Coulomb friction are different models), or ``"drop"`` it for
#: every engine and the reference alike, recorded in ``PreparedURDF.changes``.
FRICTION_POLICIES = ("refuse", "drop")
#: What ``prepare`` does with viscous damping (``<dynamics damping>``) on a moving joint: ``"keep"`` it (the
#: default: taken out of the engine models and applied by the harness as -damping * q' on every engine and in
#: the reference, see the module docstring) or ``"drop"`` it for every engine and the reference alike,
#: recorded in ``PreparedURDF.changes``. Explicit damping diverges when it is too stiff for the time step:
#: see ``plants.check_damping``.
DAMPING_POLICIES = ("keep", "drop")

#: An unphysical inertia tensor is accepted, replaced by the nearest physical one and listed in
#: ``PreparedURDF.changes``, in two cases only; anything else is refused as before:
#:
#: - on a link welded to the world (the root, or joined to it by fixed joints, locked joints included), which
#:   cannot act on the dynamics: negative principal moments are set to 0 and, if then I1 + I2 < I3, I2 is raised
#:   to I3 - I1 (TIAGo's base_antenna_left_link has -3.5e-8, 3.5e-8, 9.1e-8 kg m^2);
#: - on a link that moves, a negative moment no larger than ``NEGATIVE_MOMENT_REL`` times the link's largest
#:   moment (the exporter's rounding), raised to ``MIN_PRINCIPAL_INERTIA`` (1e-12 kg m^2: 0 would be a thin rod,
#:   which MuJoCo refuses), provided the moments then satisfy the triangle inequality. The dynamics change by
#:   at most that moment plus 1e-12 kg m^2, on every engine and in the reference alike.
NEGATIVE_MOMENT_REL = 1e-6

#: Largest |position| (rad, or m for a prismatic joint) a joint without position limits may be locked at:
#: the normalised URDFs' own unreachable limits (see ``_joint_element``).
LOCK_RANGE = 1e6


def _check_lock(model: URDFModel, joint: JointInfo, value) -> None:
    """Refuse a locked position that is not finite or lies outside the joint's limits (or +-``LOCK_RANGE``)."""
    unit = "m" if joint.type == "prismatic" else "rad"
    limited = joint.lower is not None and joint.upper is not None and joint.lower <= joint.upper
    lower, upper = (joint.lower, joint.upper) if limited else (-LOCK_RANGE, LOCK_RANGE)
    slack = 1e-9 * max(1.0, abs(lower), abs(upper))  # a position written from the limit's own decimal text
    ok = isinstance(value, numbers.Real) and np.isfinite(value) and lower - slack <= value <= upper + slack
    if not ok:
        where = "the joint's limits" if limited else "the range of a joint without position limits"
        raise URDFError(
            f"{model.path}: locked joint {joint.name!r} = {value!r}; a locked position must be a finite number within "
            f"{where}, [{lower:g}, {upper:g}] {unit}"
        )


def _welded_to_world(model: URDFModel, joints: list[JointInfo]) -> set[str]:
    """The links that cannot move: the root and every link joined to it by fixed joints only."""
    fixed_children: dict[str, list[str]] = {}
    for joint in joints:
        if joint.type == "fixed":
            fixed_children.setdefault(joint.parent, []).append(joint.child)
    welded, stack = {model.root}, [model.root]
    while stack:
        for child in fixed_children.get(stack.pop(), []):
            welded.add(child)
            stack.append(child)
    return welded


def _repair_inertia(model: URDFModel, joints: list[JointInfo], links: dict[str, Inertial], changes: list[str]) -> None:
    """Replace the tensors of ``model.bad_inertia`` in ``links`` where ``NEGATIVE_MOMENT_REL`` allows it, each
    recorded in ``changes``; refuse the others with the message ``read_urdf`` always gave."""
    if not model.bad_inertia:
        return
    welded = _welded_to_world(model, joints)
    for name, (a, b, c) in model.bad_inertia.items():
        raised = sorted(MIN_PRINCIPAL_INERTIA if m < 0 else m for m in (a, b, c))
        if name in welded:
            fixed = [max(a, 0.0), max(b, 0.0), max(c, 0.0)]
            fixed[1] = max(fixed[1], fixed[2] - fixed[0])
            why = "welded to the world: no effect on the dynamics"
        elif a >= -NEGATIVE_MOMENT_REL * c and not _breaks_triangle(*raised):
            fixed = raised
            why = f"a moving link: within {NEGATIVE_MOMENT_REL:g} of its largest moment, raised to the floor"
        else:
            raise _inertia_error(model.path, name, (a, b, c))
        body = links[name]
        _, axes = np.linalg.eigh(body.inertia)
        inertia = (axes * np.array(fixed)) @ axes.T
        links[name] = Inertial(body.mass, body.com, (inertia + inertia.T) / 2)
        changes.append(
            f"link {name!r}: unphysical principal moments {a:.3g}, {b:.3g}, {c:.3g} kg m^2 replaced by "
            f"{fixed[0]:.3g}, {fixed[1]:.3g}, {fixed[2]:.3g} ({why})"
        )


def prepare(
    model: URDFModel,
    locked_joints: dict[str, float] | None = None,
    friction: str = "refuse",
    damping: str = "keep",
    limits: str = "remove",
    collision: str = "none",
) -> PreparedURDF:
    """Write the reference and engine URDFs for ``model`` (see the module docstring) and describe them.

    ``locked_joints`` maps joint names to the position (rad or m) at which they are welded, within the joint's
    limits (or +-``LOCK_RANGE`` without limits); ``friction`` is one of ``FRICTION_POLICIES``, ``damping`` one
    of ``DAMPING_POLICIES``, ``limits`` one of ``plants.urdf_limits.LIMIT_POLICIES``, ``collision`` one of
    ``plants.urdf_collision.COLLISION_POLICIES``.
    """
    if friction not in FRICTION_POLICIES:
        raise URDFError(f"friction={friction!r}; valid values: {', '.join(map(repr, FRICTION_POLICIES))}")
    if damping not in DAMPING_POLICIES:
        raise URDFError(f"damping={damping!r}; valid values: {', '.join(map(repr, DAMPING_POLICIES))}")
    check_limit_policy(limits)
    check_collision_policy(collision)
    shapes = collision_shapes(model, collision)
    locked = dict(locked_joints or {})
    _check_locks_and_size(model, locked)
    changes: list[str] = []
    links = dict(model.links)
    joints = _normalised_joints(model, locked, friction, damping, changes)
    _repair_inertia(model, joints, links, changes)

    moving = [j for j in joints if j.type in MOVING_TYPES]
    if not moving:
        raise URDFError(f"{model.path}: no moving joints; a plant needs at least one degree of freedom")
    bounds = position_limits(model, moving, limits)
    ref = _reference_robot(model, links, joints, limits)
    children_of: dict[str, list[JointInfo]] = {}
    for joint in joints:
        children_of.setdefault(joint.parent, []).append(joint)
    frame_in_engine, order = _engine_frames(model, children_of)
    merged: dict[str, Inertial] = {name: Inertial.zero() for name in order}
    for name, (host, pose) in frame_in_engine.items():
        merged[host] = _combine(merged[host], links[name], pose)
    merged_away = sorted(n for n, (h, _) in frame_in_engine.items() if h != n)
    if merged_away:
        changes.append(f"fixed links merged into their parents for the engines: {', '.join(merged_away)}")
    for joint in moving:
        if merged[joint.child].mass == 0:
            _give_placeholder(model, joint, merged, links, ref, frame_in_engine, children_of, changes)
        else:
            _check_moving_body(model, joint, merged[joint.child], frame_in_engine)
    _fill_root(model, merged, changes)
    eng = _engine_robot(model, order, merged, moving, frame_in_engine, limits, shapes)
    changes.extend(_summary_changes(model, moving, limits, shapes, collision))

    ref_text, eng_text = _urdf_text(ref), _urdf_text(eng)
    digest = hashlib.sha256((ref_text + eng_text).encode()).hexdigest()[:16]
    folder = _cache_dir() / "urdf" / digest
    prepared = PreparedURDF(
        reference_path=folder / "reference.urdf",
        engine_path=folder / "engine.urdf",
        joints=tuple(j.name for j in moving),
        damping=np.array([j.damping for j in moving]),
        effort=np.array([j.effort if j.effort else np.inf for j in moving]),
        frame_in_engine=frame_in_engine,
        engine_links=tuple(order),
        root=model.root,
        changes=tuple(changes),
        position_limits=bounds,
        texts=(ref_text, eng_text),
        zero_effort=tuple(j.name for j in moving if j.zero_effort),
        collision_shapes=shapes,
    )
    return prepared.verified()


def _check_locks_and_size(model: URDFModel, locked: dict[str, float]) -> None:
    """Refuse a locked joint that is not a moving one or is locked out of range, and a plant of more than
    ``MAX_JOINTS`` (or ``$SIMXVAL_MAX_JOINTS``) moving joints left unlocked."""
    by_name = {j.name: j for j in model.joints}
    for name, value in locked.items():
        if name not in by_name or by_name[name].type not in MOVING_TYPES:
            raise URDFError(f"{model.path}: locked joint {name!r} is not a moving joint of this URDF")
        _check_lock(model, by_name[name], value)
    n_moving = sum(j.type in MOVING_TYPES and j.name not in locked for j in model.joints)
    limit = size_limit("SIMXVAL_MAX_JOINTS", MAX_JOINTS)
    if n_moving > limit:
        raise URDFError(
            f"{model.path}: {n_moving} moving joints, more than the limit of {limit} (plants.urdf.MAX_JOINTS); "
            "bigger plants are refused before any engine compiles them: set SIMXVAL_MAX_JOINTS to raise the limit"
        )


def _normalised_joints(
    model: URDFModel, locked: dict[str, float], friction: str, damping: str, changes: list[str]
) -> list[JointInfo]:
    """The model's joints with the locked ones made fixed and friction or damping dropped by their policies,
    each change appended to ``changes``; ``<mimic>`` and (unless dropped) Coulomb friction refused."""
    joints: list[JointInfo] = []
    dropped_friction: list[str] = []
    dropped_damping: list[str] = []
    for joint in model.joints:
        if joint.name in locked:
            joint = _locked(joint, locked[joint.name])
            changes.append(f"joint {joint.name!r} locked at {locked[joint.name]}")
        elif joint.type in MOVING_TYPES:
            _refuse_unmodelled(model, joint, friction)
            if joint.friction != 0:
                dropped_friction.append(f"{joint.name} {joint.friction:g}")
                joint = replace(joint, friction=0.0)
            if joint.damping != 0 and damping == "drop":
                dropped_damping.append(f"{joint.name} {joint.damping:g}")
                joint = replace(joint, damping=0.0)
        joints.append(joint)
    if dropped_friction:
        changes.append(
            f"Coulomb friction dropped for every engine and the reference (friction='drop'): "
            f"{', '.join(dropped_friction)} (N m, or N for prismatic joints)"
        )
    if dropped_damping:
        changes.append(
            f"joint damping dropped for every engine and the reference (damping='drop'): "
            f"{', '.join(dropped_damping)} (N m s/rad, or N s/m for prismatic joints)"
        )
    return joints


def _locked(joint: JointInfo, value: float) -> JointInfo:
    """``joint`` welded at position ``value`` (rad or m): a fixed joint whose origin includes the motion."""
    move = np.eye(4)
    if joint.type == "prismatic":
        move[:3, 3] = joint.axis * value
    else:
        from scipy.spatial.transform import Rotation

        move[:3, :3] = Rotation.from_rotvec(joint.axis * value).as_matrix()
    return JointInfo(
        joint.name, "fixed", joint.parent, joint.child, joint.origin @ move, joint.axis, 0.0, 0.0, None, None
    )


def _refuse_unmodelled(model: URDFModel, joint: JointInfo, friction: str) -> None:
    """Refuse a moving joint with ``<mimic>``, or with Coulomb friction under ``friction="refuse"``."""
    if joint.mimic is not None:
        raise URDFError(
            f"{model.path}: joint {joint.name!r} mimics {joint.mimic!r}; PyBullet ignores <mimic>, so lock the "
            "joint (locked_joints={...}) or express the coupling as a plants.CoupleJoints constraint"
        )
    if joint.friction != 0 and friction == "refuse":
        raise URDFError(
            f"{model.path}: joint {joint.name!r} has Coulomb friction {joint.friction}; each engine models it "
            "differently (MuJoCo frictionloss, PyBullet motor, DART Coulomb), so set friction to 0 or pass "
            "friction='drop' to remove it on every engine"
        )


def _reference_robot(model: URDFModel, links: dict[str, Inertial], joints: list[JointInfo], limits: str) -> ET.Element:
    """The reference URDF (for Pinocchio): the tree kept, the parts normalised, ``continuous`` as ``revolute``
    (with the placeholder limits), position limits kept or not by ``limits``."""
    ref = ET.Element("robot", name=model.robot_name)
    for name, inertial in links.items():
        link = ET.SubElement(ref, "link", name=name)
        if inertial.mass > 0:
            link.append(_inertial_element(inertial))
    for joint in joints:
        jtype = "revolute" if joint.type == "continuous" else joint.type
        bounds = kept_bounds(model, joint, limits)
        ref.append(_joint_element(joint, jtype, joint.parent, joint.origin, joint.effort or 1e6, bounds))
    return ref


def _engine_frames(
    model: URDFModel, children_of: dict[str, list[JointInfo]]
) -> tuple[dict[str, tuple[str, np.ndarray]], list[str]]:
    """Every link -> (the engine link it is merged into, its (4, 4) pose there), and the engine links in tree
    order (the root, then the child of each moving joint)."""
    frame_in_engine: dict[str, tuple[str, np.ndarray]] = {model.root: (model.root, np.eye(4))}
    order: list[str] = [model.root]
    stack = [model.root]  # walk the tree: a fixed joint may come before its parent's joint in the file
    while stack:
        link = stack.pop()
        for joint in reversed(children_of.get(link, [])):
            if joint.type == "fixed":
                host, pose = frame_in_engine[joint.parent]
                frame_in_engine[joint.child] = (host, pose @ joint.origin)
            else:
                frame_in_engine[joint.child] = (joint.child, np.eye(4))
                order.append(joint.child)
            stack.append(joint.child)
    return frame_in_engine, order


def _give_placeholder(
    model: URDFModel,
    joint: JointInfo,
    merged: dict[str, Inertial],
    links: dict[str, Inertial],
    ref: ET.Element,
    frame_in_engine: dict[str, tuple[str, np.ndarray]],
    children_of: dict[str, list[JointInfo]],
    changes: list[str],
) -> None:
    """Give the massless engine body moved by ``joint`` the placeholder mass, in ``merged``, ``links`` and the
    reference URDF ``ref`` alike; refuse a joint that moves only massless links (M would be singular)."""
    subtree_has_mass = False
    stack = [joint.child]
    while stack:
        link = stack.pop()
        for child_joint in children_of.get(link, []):
            if merged.get(frame_in_engine[child_joint.child][0], Inertial.zero()).mass > 0:
                subtree_has_mass = True
            stack.append(child_joint.child)
    if not subtree_has_mass:
        raise URDFError(
            f"{model.path}: joint {joint.name!r} moves only massless links; its mass matrix would be singular"
        )
    placeholder = Inertial(PLACEHOLDER_MASS, np.zeros(3), np.eye(3) * PLACEHOLDER_INERTIA)
    merged[joint.child] = placeholder
    links[joint.child] = placeholder
    changes.append(
        f"massless moving link {joint.child!r} given {PLACEHOLDER_MASS} kg in the reference and every engine"
    )
    # keep the reference in step with the placeholder
    for elem in ref.findall("link"):
        if elem.get("name") == joint.child:
            for old in elem.findall("inertial"):
                elem.remove(old)
            elem.append(_inertial_element(placeholder))


def _fill_root(model: URDFModel, merged: dict[str, Inertial], changes: list[str]) -> None:
    """Give a massless or degenerate root body the root placeholder in ``merged`` (recorded in ``changes``).

    The root is welded to the world, so its mass properties cannot act; DART warns on (and may crash with) a
    massless body and MuJoCo refuses a degenerate tensor even on a static body."""
    root_body = merged[model.root]
    if root_body.mass != 0 and _well_formed(root_body):
        return
    merged[model.root] = Inertial(ROOT_PLACEHOLDER_MASS, np.zeros(3), np.eye(3) * ROOT_PLACEHOLDER_INERTIA)
    if root_body.mass == 0:
        changes.append(f"massless root link {model.root!r} given 1 kg for the engines (welded to the world: no effect)")
    else:
        changes.append(
            f"root link {model.root!r} ({root_body.mass:.6g} kg, principal moments "
            f"{_moments_text(root_body)} kg m^2) given {ROOT_PLACEHOLDER_MASS} kg and {ROOT_PLACEHOLDER_INERTIA} "
            "kg m^2 for the engines (welded to the world: no effect)"
        )


def _engine_robot(
    model: URDFModel,
    order: list[str],
    merged: dict[str, Inertial],
    moving: list[JointInfo],
    frame_in_engine: dict[str, tuple[str, np.ndarray]],
    limits: str,
    shapes: tuple[CollisionShape, ...] = (),
) -> ET.Element:
    """The engine URDF: one link per engine body (fixed joints merged) with the collision ``shapes`` of the links
    merged into it; every moving revolute ``continuous`` unless ``limits == "keep"`` (then revolute and prismatic
    joints carry their URDF position limits)."""
    eng = ET.Element("robot", name=model.robot_name)
    for name in order:
        link = ET.SubElement(eng, "link", name=name)
        link.append(_inertial_element(merged[name]))
        for shape in shapes:
            host, pose = frame_in_engine[shape.link]
            if host == name:
                link.append(collision_element(shape, pose @ shape.pose))
    for joint in moving:
        host, pose = frame_in_engine[joint.parent]
        bounds = kept_bounds(model, joint, limits)
        jtype = joint.type if bounds else ("continuous" if joint.type in ("revolute", "continuous") else "prismatic")
        eng.append(_joint_element(joint, jtype, host, pose @ joint.origin, joint.effort or 1e6, bounds))
    return eng


def _summary_changes(
    model: URDFModel, moving: list[JointInfo], limits: str, shapes: tuple[CollisionShape, ...], collision: str
) -> list[str]:
    """What the normalisation took out (or kept) for every engine: position limits, damping, collision shapes,
    meshes (only visual ones reach here with ``collision="primitives"``: a collision mesh is refused)."""
    changes = [line] if (line := limit_change(moving, limits)) else []
    if any(j.damping for j in moving):
        changes.append("joint damping taken out of the URDF and applied by the harness as -damping * qd")
    if line := collision_change(shapes, collision):
        changes.append(line)
    if model.meshes and collision == "none":
        changes.append(f"{len(model.meshes)} visual/collision meshes dropped (simxval plants are contact-free)")
    elif model.meshes:
        changes.append(f"{len(model.meshes)} visual meshes dropped")
    return changes
