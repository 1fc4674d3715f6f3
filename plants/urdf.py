"""Reading, checking and normalising user URDFs so every engine and Pinocchio see one model.

A URDF goes through three steps before anything simulates it:

1. ``read_urdf`` refuses a file above ``MAX_URDF_BYTES`` unread, then parses it and checks what could make
   engines disagree or fail silently: negative mass, inertia tensors that break the triangle inequality, a
   massless link with an inertia tensor, zero joint axes, unsupported joint types, joints that do not form one
   tree (loops, several roots), meshes that cannot be found. Each problem raises :class:`URDFError` naming the
   file.
2. ``prepare`` refuses plants of more than ``MAX_JOINTS`` moving joints, locked positions outside a joint's
   limits, ``<mimic>`` (ignored by PyBullet) and Coulomb friction (modelled differently by every engine;
   ``friction="drop"`` removes it instead), negative principal moments of inertia except where they cannot act
   (``NEGATIVE_MOMENT_REL``: those are set to 0 and recorded), and moving bodies below ``MIN_BODY_MASS`` or
   ``MIN_PRINCIPAL_INERTIA`` (MuJoCo alone would refuse them). It writes two normalised copies, one element
   per line (``PYBULLET_MAX_LINE``), into a content-addressed cache folder whose files are checked before
   every use (``PreparedURDF.verified``):

   - the *reference* URDF, for Pinocchio: geometry stripped, axes normalised, ``continuous`` written as
     ``revolute`` (so that q is an angle, nq == nv), locked joints made fixed, damping removed (the harness
     applies it, see below), fixed joints and massless frames kept so their frames can be queried;
   - the *engine* URDF, for MuJoCo, PyBullet and DART: the same, plus every fixed joint merged into its
     parent (composite mass, centre of mass and inertia), so no engine ever sees a massless link or a
     fixed joint (PyBullet and DART would give a link without ``<inertial>`` 1 kg), every moving revolute
     joint written as ``continuous`` (no engine enforces position limits: they are contact-like events that
     each engine resolves differently) and every inertia written as a full tensor in an unrotated frame.

3. Joint damping (``<dynamics damping>``) is not left to the engines (MuJoCo integrates it implicitly,
   PyBullet and DART explicitly): the plant keeps it (``damping="keep"``, the default) and the harness applies
   tau = -damping * q' before every physics step on every engine, and the reference dynamics subtract the same
   torque; ``damping="drop"`` removes it everywhere instead. Explicit damping c on a joint of effective inertia
   m diverges when c dt / m > 2: ``plants.check_damping(plant, dt)`` refuses such a plant and time step.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import numbers
import os
import secrets
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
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
    """``<limit lower|upper>`` as a float, None when absent, not a number or not finite: simxval only reads
    position limits to check where a joint is locked (no engine enforces them), so it does not refuse a URDF
    for them."""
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


def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix` (rad)."""
    pitch = np.arctan2(-rot[2, 0], np.hypot(rot[0, 0], rot[1, 0]))
    if abs(np.cos(pitch)) < 1e-12:  # gimbal lock: put everything into yaw
        return np.array([0.0, pitch, np.arctan2(-rot[0, 1], rot[1, 1])])
    return np.array([np.arctan2(rot[2, 1], rot[2, 2]), pitch, np.arctan2(rot[1, 0], rot[0, 0])])


def _origin(elem: ET.Element | None, what: str, path: Path) -> np.ndarray:
    transform = np.eye(4)
    if elem is None:
        return transform
    transform[:3, :3] = rpy_to_matrix(_floats(elem.get("rpy"), 3, 0.0, f"{what} origin rpy", path))
    transform[:3, 3] = _floats(elem.get("xyz"), 3, 0.0, f"{what} origin xyz", path)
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

    links: dict[str, Inertial] = {}
    meshes: list[str] = []
    bad_inertia: dict[str, tuple[float, float, float]] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise URDFError(f"{path}: a <link> has no name")
        if name in links:
            raise URDFError(f"{path}: link {name!r} is defined twice")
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
        inertial = link.find("inertial")
        if inertial is None:
            links[name] = Inertial.zero()
            continue
        mass_elem = inertial.find("mass")
        mass = float(
            _floats(None if mass_elem is None else mass_elem.get("value"), 1, 0.0, f"link {name!r} mass", path)[0]
        )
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
        if moments is not None:
            bad_inertia[name] = moments
        if mass == 0 and np.any(local != 0):
            # the reference drops the inertial of a massless link while the engines would keep its tensor
            raise URDFError(
                f"{path}: link {name!r} has mass 0 but a non-zero inertia tensor (largest entry "
                f"{np.abs(local).max():.3g} kg m^2); a massless link has no inertia: give it its mass or zero the "
                "tensor"
            )
        rot = frame[:3, :3]
        links[name] = Inertial(mass, frame[:3, 3].copy(), rot @ local @ rot.T)

    joints: list[JointInfo] = []
    children: set[str] = set()
    joint_names: set[str] = set()
    for joint in root.findall("joint"):
        name = joint.get("name")
        jtype = joint.get("type")
        if not name:
            raise URDFError(f"{path}: a <joint> has no name")
        if jtype not in SUPPORTED_TYPES:
            raise URDFError(
                f"{path}: joint {name!r} has type {jtype!r}; supported types are {', '.join(SUPPORTED_TYPES)}"
            )
        parent_elem, child_elem = joint.find("parent"), joint.find("child")
        if parent_elem is None or child_elem is None:
            raise URDFError(f"{path}: joint {name!r} needs <parent link=...> and <child link=...>")
        parent, child = parent_elem.get("link"), child_elem.get("link")
        for end in (parent, child):
            if end not in links:
                raise URDFError(f"{path}: joint {name!r} refers to link {end!r} which is not defined")
        if parent == child:
            raise URDFError(f"{path}: joint {name!r} has link {child!r} as both parent and child; URDF needs a tree")
        if child in children:
            raise URDFError(f"{path}: link {child!r} is the child of two joints; URDF needs a tree")
        if name in joint_names:
            raise URDFError(f"{path}: joint {name!r} is defined twice")
        joint_names.add(name)
        children.add(child)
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
        joints.append(
            JointInfo(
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
        )
    root_link = _tree_root(path, links, joints)
    return URDFModel(path, root.get("name", path.stem), links, joints, root_link, meshes, bad_inertia)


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


# --------------------------------------------------------------------------------------------------
# Writing the normalised copies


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
    #: (reference URDF text, engine URDF text): what the two files must hold
    texts: tuple[str, str] = field(default=("", ""), repr=False, compare=False)
    #: moving joints whose URDF effort limit is written as 0 (``effort`` holds inf for them, as for no limit)
    zero_effort: tuple[str, ...] = ()

    def verified(self) -> "PreparedURDF":
        """``self``, after making sure both cached files hold ``texts`` (rewritten if edited or deleted).

        Cheap on the hot path: one ``os.stat`` per file while the file is unchanged since this process last
        compared it; a changed file (inode, size, mtime or ctime) or a new process compares the bytes.
        Raises :class:`URDFError` if a file has to be written and the cache folder is not writable.
        """
        _ensure_file(self.reference_path, self.texts[0])
        _ensure_file(self.engine_path, self.texts[1])
        return self


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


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


def _joint_element(joint: JointInfo, jtype: str, parent: str, origin: np.ndarray, effort: float) -> ET.Element:
    elem = ET.Element("joint", name=joint.name, type=jtype)
    ET.SubElement(elem, "origin", xyz=_fmt(origin[:3, 3]), rpy=_fmt(matrix_to_rpy(origin[:3, :3])))
    ET.SubElement(elem, "parent", link=parent)
    ET.SubElement(elem, "child", link=joint.child)
    if jtype != "fixed":
        ET.SubElement(elem, "axis", xyz=_fmt(joint.axis))
    if jtype in ("revolute", "prismatic"):
        # Limits far outside any reachable state: Pinocchio needs them for revolute, PyBullet enforces
        # lower <= upper, and none of them should ever act.
        ET.SubElement(elem, "limit", lower="-1e6", upper="1e6", effort=repr(effort), velocity="1e6")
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


def _cache_dir() -> Path:
    """The simxval cache folder: ``$SIMXVAL_CACHE``, else ``~/.cache/simxval`` (read on every call, cheaply)."""
    return _cache_dir_from(os.environ.get("SIMXVAL_CACHE"), os.environ.get("HOME"))


@functools.lru_cache(maxsize=8)
def _cache_dir_from(base: str | None, home: str | None) -> Path:
    if base:
        return Path(base).expanduser()
    try:
        return Path.home() / ".cache" / "simxval"
    except RuntimeError:  # no HOME and no passwd entry
        message = "cannot find a home folder for the URDF cache; set SIMXVAL_CACHE to a writable folder"
        raise URDFError(message) from None


#: path of a cached file -> (inode, size, mtime_ns, ctime_ns) when this process last found it holding the
#: right bytes. ctime cannot be set from user space, so any write or replace changes the signature.
_verified_files: dict[Path, tuple[int, int, int, int]] = {}


def _signature(stat: os.stat_result) -> tuple[int, int, int, int]:
    return (stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)


def _ensure_file(path: Path, text: str) -> None:
    """Make ``path`` hold ``text`` (UTF-8): trust an unchanged signature, else compare, else rewrite."""
    try:
        stat = os.stat(path)
    except OSError:  # missing, or a path through a file (NotADirectoryError): written below
        stat = None
    if stat is not None and _verified_files.get(path) == _signature(stat):
        return
    data = text.encode()
    if stat is not None:
        try:
            intact = stat.st_size == len(data) and path.read_bytes() == data
        except OSError:
            intact = False
        if intact:
            _verified_files[path] = _signature(stat)  # the stat taken before reading: a later edit shows
            return
    try:
        _write_atomic(path, data)
        _verified_files[path] = _signature(os.stat(path))
    except OSError as exc:
        root = path.parent.parent.parent  # <cache>/urdf/<digest>/<file>
        where = f" ({exc.filename})" if exc.filename else ""
        raise URDFError(
            f"cannot write the URDF cache in {root}: {exc.strerror or exc}{where}; set SIMXVAL_CACHE to a "
            "writable folder"
        ) from None


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file next to ``path`` and rename it over ``path``.

    Readers see the old file or the new one, never a part; a failed write (full disk, quota, file size
    limit) removes the temporary file and raises the OSError.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with open(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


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
) -> PreparedURDF:
    """Write the reference and engine URDFs for ``model`` (see the module docstring) and describe them.

    ``locked_joints`` maps joint names to the position (rad or m) at which they are welded, within the joint's
    limits (or +-``LOCK_RANGE`` without limits); ``friction`` is one of ``FRICTION_POLICIES``, ``damping`` one
    of ``DAMPING_POLICIES``.
    """
    if friction not in FRICTION_POLICIES:
        raise URDFError(f"friction={friction!r}; valid values: {', '.join(map(repr, FRICTION_POLICIES))}")
    if damping not in DAMPING_POLICIES:
        raise URDFError(f"damping={damping!r}; valid values: {', '.join(map(repr, DAMPING_POLICIES))}")
    locked = dict(locked_joints or {})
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
    changes: list[str] = []
    links = dict(model.links)
    joints: list[JointInfo] = []
    dropped_friction: list[str] = []
    dropped_damping: list[str] = []
    for joint in model.joints:
        if joint.name in locked:
            value = locked[joint.name]
            move = np.eye(4)
            if joint.type == "prismatic":
                move[:3, 3] = joint.axis * value
            else:
                from scipy.spatial.transform import Rotation

                move[:3, :3] = Rotation.from_rotvec(joint.axis * value).as_matrix()
            joint = JointInfo(
                joint.name, "fixed", joint.parent, joint.child, joint.origin @ move, joint.axis, 0.0, 0.0, None, None
            )
            changes.append(f"joint {joint.name!r} locked at {value}")
        elif joint.type in MOVING_TYPES:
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
    _repair_inertia(model, joints, links, changes)

    moving = [j for j in joints if j.type in MOVING_TYPES]
    if not moving:
        raise URDFError(f"{model.path}: no moving joints; a plant needs at least one degree of freedom")
    # --- reference URDF: keep the tree, normalise the parts
    ref = ET.Element("robot", name=model.robot_name)
    for name, inertial in links.items():
        link = ET.SubElement(ref, "link", name=name)
        if inertial.mass > 0:
            link.append(_inertial_element(inertial))
    for joint in joints:
        jtype = "revolute" if joint.type == "continuous" else joint.type
        ref.append(_joint_element(joint, jtype, joint.parent, joint.origin, joint.effort or 1e6))

    # --- engine URDF: merge fixed joints into their parents
    frame_in_engine: dict[str, tuple[str, np.ndarray]] = {model.root: (model.root, np.eye(4))}
    order: list[str] = [model.root]
    children_of: dict[str, list[JointInfo]] = {}
    for joint in joints:
        children_of.setdefault(joint.parent, []).append(joint)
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
    merged: dict[str, Inertial] = {name: Inertial.zero() for name in order}
    for name, (host, pose) in frame_in_engine.items():
        merged[host] = _combine(merged[host], links[name], pose)
    merged_away = sorted(n for n, (h, _) in frame_in_engine.items() if h != n)
    if merged_away:
        changes.append(f"fixed links merged into their parents for the engines: {', '.join(merged_away)}")
    for joint in moving:
        if merged[joint.child].mass == 0:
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
        else:
            _check_moving_body(model, joint, merged[joint.child], frame_in_engine)

    root_body = merged[model.root]
    if root_body.mass == 0 or not _well_formed(root_body):
        # The root is welded to the world, so its mass properties cannot act; DART warns on (and may crash
        # with) a massless body and MuJoCo refuses a degenerate tensor even on a static body.
        merged[model.root] = Inertial(ROOT_PLACEHOLDER_MASS, np.zeros(3), np.eye(3) * ROOT_PLACEHOLDER_INERTIA)
        if root_body.mass == 0:
            changes.append(
                f"massless root link {model.root!r} given 1 kg for the engines (welded to the world: no effect)"
            )
        else:
            changes.append(
                f"root link {model.root!r} ({root_body.mass:.6g} kg, principal moments "
                f"{_moments_text(root_body)} kg m^2) given {ROOT_PLACEHOLDER_MASS} kg and {ROOT_PLACEHOLDER_INERTIA} "
                "kg m^2 for the engines (welded to the world: no effect)"
            )
    eng = ET.Element("robot", name=model.robot_name)
    for name in order:
        link = ET.SubElement(eng, "link", name=name)
        link.append(_inertial_element(merged[name]))
    for joint in moving:
        host, pose = frame_in_engine[joint.parent]
        jtype = "continuous" if joint.type in ("revolute", "continuous") else "prismatic"
        eng.append(_joint_element(joint, jtype, host, pose @ joint.origin, joint.effort or 1e6))
    if any(j.type == "revolute" for j in moving):
        changes.append("revolute position limits removed (no engine enforces them alike)")
    if any(j.damping for j in moving):
        changes.append("joint damping taken out of the URDF and applied by the harness as -damping * qd")
    if model.meshes:
        changes.append(f"{len(model.meshes)} visual/collision meshes dropped (simxval plants are contact-free)")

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
        texts=(ref_text, eng_text),
        zero_effort=tuple(j.name for j in moving if j.zero_effort),
    )
    return prepared.verified()
