"""Reading and checking a user's URDF (step 1 of ``plants.urdf``): the parsed model (:class:`URDFModel` of
:class:`Inertial` links and :class:`JointInfo` joints) and :func:`read_urdf`, which refuses a file above
``MAX_URDF_BYTES`` unread, then parses it and checks what could make engines disagree or fail silently:
negative mass, inertia tensors that break the triangle inequality, a massless link with an inertia tensor,
zero joint axes, unsupported joint types, joints that do not form one tree (loops, several roots), meshes that
cannot be found. Each problem raises :class:`URDFError` naming the file.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Joint types that become a degree of freedom.
MOVING_TYPES = ("revolute", "continuous", "prismatic")
SUPPORTED_TYPES = MOVING_TYPES + ("fixed",)

#: Absolute tolerance used when checking inertia tensors (kg m^2).
_INERTIA_TOL = 1e-12


class URDFError(ValueError):
    """A URDF that simxval cannot simulate identically on every engine."""


@dataclass(frozen=True)
class Inertial:
    """Mass properties of one link, expressed in the link frame.

    mass in kg, com (3,) in m, inertia (3, 3) in kg m^2 about the centre of mass in link-frame axes.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @staticmethod
    def zero() -> "Inertial":
        return Inertial(0.0, np.zeros(3), np.zeros((3, 3)))


@dataclass(frozen=True)
class JointInfo:
    """One URDF joint after normalisation. Lengths in m, angles in rad, axis a unit (3,) vector."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) homogeneous transform parent -> joint frame
    axis: np.ndarray
    damping: float
    friction: float
    effort: float | None  # None when the URDF gives none or writes 0 (see ``zero_effort``)
    mimic: str | None
    #: position limits (rad or m) of the URDF's ``<limit lower upper>``, None when not given
    lower: float | None = None
    upper: float | None = None
    #: the URDF wrote ``effort="0"`` (many URDFs mean "not given"; ``torque_limits="urdf"`` refuses it)
    zero_effort: bool = False


@dataclass(frozen=True)
class CollisionElement:
    """One ``<collision>`` of a link as written, unchecked: only ``collision="primitives"`` reads it
    (``plants.urdf_collision``), so a contact-free plant is never refused for its collision geometry.

    ``geometry`` is the tag inside ``<geometry>`` (``"sphere"``, ``"box"``, ``"cylinder"``, ``"mesh"``, ...; ``""``
    when there is none), ``attributes`` its attributes as (name, text) pairs, ``xyz`` and ``rpy`` the texts of the
    ``<origin>`` (None when absent).
    """

    geometry: str
    attributes: tuple[tuple[str, str], ...]
    xyz: str | None
    rpy: str | None


@dataclass
class URDFModel:
    """A parsed, checked URDF: links with their mass properties and joints in document order."""

    path: Path
    robot_name: str
    links: dict[str, Inertial]
    joints: list[JointInfo]
    root: str
    meshes: list[str] = field(default_factory=list)
    #: link -> principal moments (ascending, kg m^2) of each link whose inertia tensor is not physical (a moment
    #: below ``-_INERTIA_TOL`` or the triangle inequality broken); ``prepare`` repairs or refuses them once it
    #: knows which links move (see ``NEGATIVE_MOMENT_REL``)
    bad_inertia: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    #: link -> its ``<collision>`` elements in file order (links without any are left out)
    collisions: dict[str, tuple[CollisionElement, ...]] = field(default_factory=dict)


def _floats(text: str | None, n: int, default: float, what: str, path: Path) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise URDFError(f"{path}: {what} = {text!r} is not a list of {n} numbers") from None
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise URDFError(f"{path}: {what} = {text!r} must be {n} finite numbers")
    return values


def _scalar(elem: ET.Element | None, key: str, default: float | None, what: str, path: Path) -> float | None:
    """A finite float attribute of ``elem`` (``default`` when the element or attribute is absent)."""
    if elem is None or elem.get(key) is None:
        return default
    text = elem.get(key)
    try:
        value = float(text)
    except ValueError:
        raise URDFError(f"{path}: {what} {key} = {text!r} is not a number") from None
    if not np.isfinite(value):
        raise URDFError(f"{path}: {what} {key} = {text!r} must be finite")
    return value


def _position_limit(limit: ET.Element | None, key: str) -> float | None:
    """``<limit lower|upper>`` as a float, None when absent, not a number or not finite: the URDF is not refused
    for it here (by default no engine sees position limits: they only bound where a joint may be locked);
    ``limits="keep"`` refuses such a joint (``plants.urdf_limits.kept_bounds``)."""
    try:
        value = float(limit.get(key)) if limit is not None and limit.get(key) is not None else None
    except ValueError:
        return None
    return value if value is not None and np.isfinite(value) else None


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw (rad) to a (3, 3) rotation: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def format_floats(values) -> str:
    """Numbers as a normalised URDF writes them: each float's ``repr`` (exact), separated by spaces."""
    return " ".join(repr(float(v)) for v in np.ravel(values))


def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix` (rad)."""
    pitch = np.arctan2(-rot[2, 0], np.hypot(rot[0, 0], rot[1, 0]))
    if abs(np.cos(pitch)) < 1e-12:  # gimbal lock: put everything into yaw
        return np.array([0.0, pitch, np.arctan2(-rot[0, 1], rot[1, 1])])
    return np.array([np.arctan2(rot[2, 1], rot[2, 2]), pitch, np.arctan2(rot[1, 0], rot[0, 0])])


def _origin(elem: ET.Element | None, what: str, path: Path) -> np.ndarray:
    if elem is None:
        return np.eye(4)
    return pose_from_text(elem.get("xyz"), elem.get("rpy"), what, path)


def pose_from_text(xyz: str | None, rpy: str | None, what: str, path: Path) -> np.ndarray:
    """The (4, 4) pose of an ``<origin xyz rpy>`` (m, rad; absent texts are zeros); URDFError naming ``what``."""
    transform = np.eye(4)
    transform[:3, :3] = rpy_to_matrix(_floats(rpy, 3, 0.0, f"{what} origin rpy", path))
    transform[:3, 3] = _floats(xyz, 3, 0.0, f"{what} origin xyz", path)
    return transform


def _breaks_triangle(a: float, b: float, c: float) -> bool:
    """Principal moments a <= b <= c (kg m^2) with I1 + I2 < I3 beyond rounding."""
    return a + b < c - 1e-9 * max(c, 1e-300) - _INERTIA_TOL


def _check_inertia(inertia: np.ndarray) -> tuple[float, float, float] | None:
    """The principal moments (ascending, kg m^2) of a tensor that is not physical (a moment below
    ``-_INERTIA_TOL``, or the triangle inequality broken), else None; ``prepare`` accepts or refuses those once
    it knows which links move (see ``NEGATIVE_MOMENT_REL``)."""
    a, b, c = (float(m) for m in np.linalg.eigvalsh(inertia))
    return (a, b, c) if a < -_INERTIA_TOL or _breaks_triangle(a, b, c) else None


def _inertia_error(path: Path, link: str, moments: tuple[float, float, float]) -> URDFError:
    """The refusal of an unphysical tensor (a negative moment first, then the triangle inequality)."""
    a, b, c = moments
    if a < -_INERTIA_TOL:
        return URDFError(
            f"{path}: link {link!r} has an inertia tensor with a negative principal moment "
            f"({a:.3g} kg m^2); a physical inertia is positive semi-definite"
        )
    return URDFError(
        f"{path}: link {link!r} has principal moments {a:.6g}, {b:.6g}, {c:.6g} kg m^2 that violate the "
        "triangle inequality (I1 + I2 >= I3); no rigid body has such an inertia"
    )


def _resolve_mesh(filename: str, urdf_dir: Path, package_dirs: tuple[Path, ...]) -> Path | None:
    if filename.startswith("package://"):
        rest = filename[len("package://") :]
        package, _, relative = rest.partition("/")
        for base in package_dirs:
            for candidate in (base / package / relative, base / relative):
                if candidate.exists():
                    return candidate
        return None
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    candidate = Path(filename)
    if not candidate.is_absolute():
        candidate = urdf_dir / candidate
    return candidate if candidate.exists() else None


#: Bounded work: the largest plant simxval builds. A URDF file of more than ``MAX_URDF_BYTES`` bytes is refused
#: before it is parsed, and a plant of more than ``MAX_JOINTS`` moving joints (locked joints do not count)
#: before anything is written or compiled; the environment variables ``SIMXVAL_MAX_URDF_BYTES`` and
#: ``SIMXVAL_MAX_JOINTS`` raise (or lower) them. Measured: a 1000-link chain grew to 24 GB in the engines and a
#: 10^4-link chain spent over 400 s in MuJoCo's compiler, while the biggest robot of example-robot-data
#: (tiago_dual, 211 kB) is 20 times below the byte limit and the longest chain the tests audit has 60 joints.
MAX_URDF_BYTES = 4_000_000
MAX_JOINTS = 200


def size_limit(variable: str, default: int) -> int:
    """The limit ``default``, or the whole number > 0 in environment variable ``variable``; URDFError if not one."""
    text = os.environ.get(variable, "").strip()
    if not text:
        return default
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise URDFError(f"{variable} = {text!r}; it must be a whole number > 0 (the default is {default})")
    return value


def read_urdf(path: str | os.PathLike, package_dirs: tuple[Path, ...] = ()) -> URDFModel:
    """Parse and check a URDF file; raise :class:`URDFError` naming the file for anything unsupported.

    A file of more than ``MAX_URDF_BYTES`` (or ``$SIMXVAL_MAX_URDF_BYTES``) bytes is refused before it is read.
    """
    path = Path(path)
    root = _parse(path)
    links, meshes, bad_inertia = _read_links(root, path, package_dirs)
    joints = _read_joints(root, path, links)
    root_link = _tree_root(path, links, joints)
    collisions = {link.get("name"): shapes for link in root.findall("link") if (shapes := _collisions(link))}
    return URDFModel(path, root.get("name", path.stem), links, joints, root_link, meshes, bad_inertia, collisions)


def _collisions(link: ET.Element) -> tuple[CollisionElement, ...]:
    """The ``<collision>`` elements of one link, as written."""
    out = []
    for collision in link.findall("collision"):
        geometry = collision.find("geometry")
        shape = None if geometry is None else next(iter(geometry), None)
        origin = collision.find("origin")
        out.append(
            CollisionElement(
                geometry="" if shape is None else str(shape.tag),
                attributes=() if shape is None else tuple(sorted(shape.attrib.items())),
                xyz=None if origin is None else origin.get("xyz"),
                rpy=None if origin is None else origin.get("rpy"),
            )
        )
    return tuple(out)


def _parse(path: Path) -> ET.Element:
    """The ``<robot>`` element of the file at ``path``, refused unread above the size limit."""
    if not path.is_file():
        raise URDFError(f"{path}: URDF file not found")
    size, limit = path.stat().st_size, size_limit("SIMXVAL_MAX_URDF_BYTES", MAX_URDF_BYTES)
    if size > limit:
        raise URDFError(
            f"{path}: the URDF is {size} bytes, more than the limit of {limit} bytes (plants.urdf.MAX_URDF_BYTES); "
            "set SIMXVAL_MAX_URDF_BYTES to raise the limit"
        )
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"{path}: malformed URDF ({exc})") from None
    if root.tag != "robot":
        raise URDFError(f"{path}: the root element is <{root.tag}>, a URDF needs <robot>")
    return root


def _read_links(
    root: ET.Element, path: Path, package_dirs: tuple[Path, ...]
) -> tuple[dict[str, Inertial], list[str], dict[str, tuple[float, float, float]]]:
    """Every ``<link>``: name -> mass properties, the mesh file names, and link -> principal moments of the
    links whose inertia tensor is not physical (repaired or refused by ``prepare``)."""
    links: dict[str, Inertial] = {}
    meshes: list[str] = []
    bad_inertia: dict[str, tuple[float, float, float]] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise URDFError(f"{path}: a <link> has no name")
        if name in links:
            raise URDFError(f"{path}: link {name!r} is defined twice")
        meshes.extend(_link_meshes(link, name, path, package_dirs))
        inertial = link.find("inertial")
        if inertial is None:
            links[name] = Inertial.zero()
            continue
        links[name], moments = _link_inertial(inertial, name, path)
        if moments is not None:
            bad_inertia[name] = moments
    return links, meshes, bad_inertia


def _link_meshes(link: ET.Element, name: str, path: Path, package_dirs: tuple[Path, ...]) -> list[str]:
    """The mesh file names of one link, each of which must resolve to a file."""
    meshes = []
    for mesh in link.iter("mesh"):
        filename = mesh.get("filename", "")
        if _resolve_mesh(filename, path.parent, package_dirs) is None:
            hint = (
                " (pass package_dirs=[...] with the folder that holds the package)"
                if filename.startswith("package://")
                else ""
            )
            raise URDFError(f"{path}: link {name!r} refers to mesh {filename!r} that cannot be found{hint}")
        meshes.append(filename)
    return meshes


def _link_inertial(inertial: ET.Element, name: str, path: Path) -> tuple[Inertial, tuple[float, float, float] | None]:
    """A link's ``<inertial>`` in the link frame, and its principal moments if the tensor is not physical."""
    mass_elem = inertial.find("mass")
    mass = float(_floats(None if mass_elem is None else mass_elem.get("value"), 1, 0.0, f"link {name!r} mass", path)[0])
    if mass < 0:
        raise URDFError(f"{path}: link {name!r} has negative mass {mass} kg; mass must be >= 0")
    frame = _origin(inertial.find("origin"), f"link {name!r} inertial", path)
    elem = inertial.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    vals = {k: 0.0 for k in keys}
    if elem is not None:
        for k in keys:
            vals[k] = float(_floats(elem.get(k), 1, 0.0, f"link {name!r} inertia {k}", path)[0])
    local = np.array(
        [
            [vals["ixx"], vals["ixy"], vals["ixz"]],
            [vals["ixy"], vals["iyy"], vals["iyz"]],
            [vals["ixz"], vals["iyz"], vals["izz"]],
        ]
    )
    moments = _check_inertia(local)
    if mass == 0 and np.any(local != 0):
        # the reference drops the inertial of a massless link while the engines would keep its tensor
        raise URDFError(
            f"{path}: link {name!r} has mass 0 but a non-zero inertia tensor (largest entry "
            f"{np.abs(local).max():.3g} kg m^2); a massless link has no inertia: give it its mass or zero the "
            "tensor"
        )
    rot = frame[:3, :3]
    return Inertial(mass, frame[:3, 3].copy(), rot @ local @ rot.T), moments


def _read_joints(root: ET.Element, path: Path, links: dict[str, Inertial]) -> list[JointInfo]:
    """Every ``<joint>``, in document order, checked to have known links and one parent per link."""
    joints: list[JointInfo] = []
    children: set[str] = set()
    joint_names: set[str] = set()
    for joint in root.findall("joint"):
        name, jtype, parent, child = _joint_header(joint, path, links)
        if child in children:
            raise URDFError(f"{path}: link {child!r} is the child of two joints; URDF needs a tree")
        if name in joint_names:
            raise URDFError(f"{path}: joint {name!r} is defined twice")
        joint_names.add(name)
        children.add(child)
        joints.append(_joint_info(joint, path, name, jtype, parent, child))
    return joints


def _joint_header(joint: ET.Element, path: Path, links: dict[str, Inertial]) -> tuple[str, str, str, str]:
    """A joint's name, type, parent and child link, each checked."""
    name = joint.get("name")
    jtype = joint.get("type")
    if not name:
        raise URDFError(f"{path}: a <joint> has no name")
    if jtype not in SUPPORTED_TYPES:
        raise URDFError(f"{path}: joint {name!r} has type {jtype!r}; supported types are {', '.join(SUPPORTED_TYPES)}")
    parent_elem, child_elem = joint.find("parent"), joint.find("child")
    if parent_elem is None or child_elem is None:
        raise URDFError(f"{path}: joint {name!r} needs <parent link=...> and <child link=...>")
    parent, child = parent_elem.get("link"), child_elem.get("link")
    for end in (parent, child):
        if end not in links:
            raise URDFError(f"{path}: joint {name!r} refers to link {end!r} which is not defined")
    if parent == child:
        raise URDFError(f"{path}: joint {name!r} has link {child!r} as both parent and child; URDF needs a tree")
    return name, jtype, parent, child


def _joint_info(joint: ET.Element, path: Path, name: str, jtype: str, parent: str, child: str) -> JointInfo:
    """A joint's axis, dynamics, limits and origin, checked."""
    axis = _floats(
        joint.find("axis").get("xyz") if joint.find("axis") is not None else None,
        3,
        0.0,
        f"joint {name!r} axis",
        path,
    )
    if joint.find("axis") is None:
        axis = np.array([1.0, 0.0, 0.0])  # the URDF default
    norm = float(np.linalg.norm(axis))
    if jtype in MOVING_TYPES and norm < 1e-9:
        raise URDFError(f"{path}: joint {name!r} has a zero axis; give a non-zero direction")
    dyn = joint.find("dynamics")
    damping = _scalar(dyn, "damping", 0.0, f"joint {name!r} dynamics", path)
    friction = _scalar(dyn, "friction", 0.0, f"joint {name!r} dynamics", path)
    if damping < 0:
        raise URDFError(f"{path}: joint {name!r} has negative damping {damping} N m s/rad; it must be >= 0")
    limit = joint.find("limit")
    effort = _scalar(limit, "effort", None, f"joint {name!r} limit", path)
    if effort is not None and effort < 0:
        raise URDFError(f"{path}: joint {name!r} has effort limit {effort}; it must be >= 0 (N m or N)")
    zero_effort = effort == 0
    if zero_effort:  # many URDFs write 0 for "not given" (fixed joints, xacro defaults)
        effort = None
    lower, upper = _position_limit(limit, "lower"), _position_limit(limit, "upper")
    mimic = joint.find("mimic")
    return JointInfo(
        name=name,
        type=jtype,
        parent=parent,
        child=child,
        origin=_origin(joint.find("origin"), f"joint {name!r}", path),
        axis=axis / norm if norm > 0 else axis,
        damping=damping,
        friction=friction,
        effort=effort,
        mimic=mimic.get("joint") if mimic is not None else None,
        lower=lower,
        upper=upper,
        zero_effort=zero_effort,
    )


def _tree_root(path: Path, links: dict[str, Inertial], joints: list[JointInfo]) -> str:
    """The root link of a URDF whose joints must form one tree; URDFError naming the loop or the strays."""
    if not links:
        raise URDFError(f"{path}: no <link> elements; a URDF needs at least a root link and one moving joint")
    parent_joint = {j.child: j for j in joints}  # one parent per link is checked while reading
    roots = [name for name in links if name not in parent_joint]
    if len(roots) > 1:
        raise URDFError(
            f"{path}: {len(roots)} links are the child of no joint ({', '.join(roots[:5])}); a URDF is one tree "
            "with one root link: connect the others with a joint or remove them"
        )
    reached = set(roots)
    children_of: dict[str, list[str]] = {}
    for j in joints:
        children_of.setdefault(j.parent, []).append(j.child)
    stack = list(roots)
    while stack:
        for child in children_of.get(stack.pop(), []):
            reached.add(child)
            stack.append(child)
    unreached = [name for name in links if name not in reached]
    if unreached:  # every link has a parent joint, so following parents from any of them ends in a loop
        link, seen = unreached[0], []
        while link not in seen:
            seen.append(link)
            link = parent_joint[link].parent
        loop = [parent_joint[c] for c in seen[seen.index(link) :][::-1]]  # parent -> child order
        first = min(range(len(loop)), key=lambda i: joints.index(loop[i]))  # start at the first in the file
        loop = loop[first:] + loop[:first]
        steps = ", ".join(f"{j.name!r} ({j.parent} -> {j.child})" for j in loop)
        without_root = " and no link is left as the root" if not roots else ""
        links_text = ", ".join(repr(j.parent) for j in loop)
        raise URDFError(
            f"{path}: joints {steps} form a loop through links {links_text}{without_root}; "
            "a URDF must be a tree (model a closed chain with a plants.PinPoint constraint)"
        )
    return roots[0]
