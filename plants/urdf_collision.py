"""Collision shapes in the normalised URDFs: dropped (the default) or, for contact with an environment
(:mod:`plants.environment`), the primitive ones kept in the engine URDF.

By default (``collision="none"``) neither normalised URDF carries any geometry: simxval plants are contact-free and
no engine can touch anything. ``collision="primitives"`` keeps each link's ``<collision>`` elements whose geometry
is a sphere, a box or a cylinder (:data:`PRIMITIVE_SHAPES`) in the engine URDF, moved with their link when fixed
links merge into their parent; a mesh (or any other geometry) is refused in one line naming the link. The
reference URDF stays without geometry: the verdict layer computes penetration from Pinocchio's frame placements
and :attr:`plants.Plant.collision_spheres` (the link frames of the original URDF, which the reference keeps).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from plants.urdf_read import CollisionElement, URDFError, URDFModel, format_floats, matrix_to_rpy, pose_from_text

#: What ``prepare`` does with the URDF's ``<collision>`` elements: ``"none"`` (the default: dropped, the plant is
#: contact-free) or ``"primitives"`` (the sphere, box and cylinder shapes kept in the engine URDF).
COLLISION_POLICIES = ("none", "primitives")

#: The collision geometries ``collision="primitives"`` keeps, each with the attributes of its size in URDF order
#: and how many numbers each holds: sphere ``radius``; box ``size`` (full extents x y z in its own frame);
#: cylinder ``radius`` and ``length`` (along its own z axis). Every size is in m and must be finite and > 0.
PRIMITIVE_SHAPES: dict[str, tuple[tuple[str, int], ...]] = {
    "sphere": (("radius", 1),),
    "box": (("size", 3),),
    "cylinder": (("radius", 1), ("length", 1)),
}


@dataclass(frozen=True)
class CollisionShape:
    """A primitive collision shape of one link of the original URDF.

    Attributes:
        link: the link it belongs to (a link of the original URDF, so a frame of the reference model).
        kind: one of :data:`PRIMITIVE_SHAPES`.
        pose: (4, 4) pose of the shape's frame in the link frame (m).
        size: the numbers of its size attributes in :data:`PRIMITIVE_SHAPES` order (m): (radius,) for a sphere,
            (x, y, z) for a box, (radius, length) for a cylinder.
    """

    link: str
    kind: str
    pose: np.ndarray
    size: tuple[float, ...]


def check_collision_policy(collision: object) -> None:
    """URDFError unless ``collision`` is one of :data:`COLLISION_POLICIES`."""
    if collision not in COLLISION_POLICIES:
        raise URDFError(f"collision={collision!r}; valid values: {', '.join(map(repr, COLLISION_POLICIES))}")


def collision_shapes(model: URDFModel, collision: str) -> tuple[CollisionShape, ...]:
    """The primitive collision shapes ``prepare`` keeps under ``collision``, links in file order (none with
    ``"none"``); URDFError for a mesh or any other geometry, or a size that is not finite and > 0."""
    if collision != "primitives":
        return ()
    return tuple(_shape(model, link, element) for link, elements in model.collisions.items() for element in elements)


def _shape(model: URDFModel, link: str, element: CollisionElement) -> CollisionShape:
    if element.geometry not in PRIMITIVE_SHAPES:
        if element.geometry == "mesh":
            what = "a mesh"
        elif element.geometry:
            what = f"a {element.geometry!r} geometry"
        else:
            what = "a <collision> without geometry"
        raise URDFError(
            f"{model.path}: collision = primitives takes sphere, box and cylinder shapes; link {link!r} has {what}"
        )
    attributes = dict(element.attributes)
    size: list[float] = []
    for key, count in PRIMITIVE_SHAPES[element.geometry]:
        text = attributes.get(key)
        try:
            values = [float(v) for v in (text or "").split()]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) and v > 0 for v in values):
            raise URDFError(
                f"{model.path}: link {link!r}: collision {element.geometry} {key} = {text!r}; give {count} finite "
                f"number{'s' if count > 1 else ''} > 0 (m)"
            )
        size.extend(values)
    pose = pose_from_text(element.xyz, element.rpy, f"link {link!r} collision", model.path)
    return CollisionShape(link, element.geometry, pose, tuple(size))


def collision_element(shape: CollisionShape, pose_in_host: np.ndarray) -> ET.Element:
    """The engine URDF's ``<collision>`` of ``shape``, placed at ``pose_in_host`` (4, 4) in its engine link."""
    elem = ET.Element("collision")
    ET.SubElement(
        elem, "origin", xyz=format_floats(pose_in_host[:3, 3]), rpy=format_floats(matrix_to_rpy(pose_in_host[:3, :3]))
    )
    geometry = ET.SubElement(elem, "geometry")
    values = iter(shape.size)
    ET.SubElement(
        geometry,
        shape.kind,
        {key: format_floats([next(values) for _ in range(count)]) for key, count in PRIMITIVE_SHAPES[shape.kind]},
    )
    return elem


def sphere_records(shapes: tuple[CollisionShape, ...]) -> tuple[tuple[str, tuple[float, float, float], float], ...]:
    """(link, centre (3,) m in the link frame, radius m) of each sphere among ``shapes``."""
    return tuple((s.link, tuple(float(c) for c in s.pose[:3, 3]), s.size[0]) for s in shapes if s.kind == "sphere")


def collision_change(shapes: tuple[CollisionShape, ...], collision: str) -> str | None:
    """The line ``PreparedURDF.changes`` records about collision shapes, or None with ``collision="none"``."""
    if collision != "primitives":
        return None
    if not shapes:
        return "collision shapes kept for the engines (collision='primitives'): the URDF has none"
    kept = ", ".join(f"{s.kind} on {s.link}" for s in shapes)
    return f"collision shapes kept for the engines, not the reference (collision='primitives'): {kept}"
