"""The contact and joint-limit forces an engine reports from its own API after a step
(``EngineBase.contact_report``), reduced to a fixed-size record that the closed loop logs per recorded tick into
``Trajectory.extras`` (extra columns of trajectory.parquet). Engine-free: each engine's helper module
(``mujoco_contact``, ``pybullet_contact``, ``dart_contact``, ``drake_contact``) reads its simulator and hands the
contacts between the robot and the environment over as :class:`ReportedContact`.

The record (all floats; the contact fields only for a plant with an environment, ``limit_torque`` only where the
engine reports it):

- ``contact_count``: the number of robot-environment contact points the engine reports (1).
- ``contact_normal_force`` (N): sum over the contacts of f_i . n_i (>= 0 pushes the robot out).
- ``contact_tangential_force`` (N): |sum over the contacts of f_i - (f_i . n_i) n_i|.
- ``contact_force_x/_y/_z`` (N): the total force on the robot, world axes.
- ``contact_point_x/_y/_z`` (m): the contacts' points weighted by their normal force (their mean if it is zero).
- ``contact_normal_x/_y/_z``: the unit normal from the environment onto the robot (the normal-force-weighted sum,
  normalised; the deepest contact's if it is zero).
- ``contact_penetration`` (m): the deepest contact's penetration as the engine reports it (> 0 overlapping, < 0 a
  contact reported at a distance); NaN with no contact.
- ``limit_torque`` (n,) N m or N: the generalized force of the joint position limits, in the plant's joint order.

With no contact the forces and the count are 0 and the point, normal and penetration NaN. The forces are those the
engine applied during the step just taken (at the state the step started from): the same step as the implied
constraint force tau_c[k] of ``harness.verdict.contact_common``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

#: The per-tick fields of a plant with an environment, in order.
CONTACT_FIELDS = (
    "contact_count",
    "contact_normal_force",
    "contact_tangential_force",
    "contact_force_x",
    "contact_force_y",
    "contact_force_z",
    "contact_point_x",
    "contact_point_y",
    "contact_point_z",
    "contact_normal_x",
    "contact_normal_y",
    "contact_normal_z",
    "contact_penetration",
)
#: The per-tick, per-joint field of the joint-limit generalized force (N m or N).
LIMIT_FIELD = "limit_torque"


@dataclass(frozen=True)
class ReportedContact:
    """One contact point between the robot and the environment, as an engine reported it: ``position`` (3,) m and
    ``normal`` (3,) unit (from the environment onto the robot) in world axes, ``force`` (3,) N on the robot in world
    axes, ``penetration`` m (> 0 overlapping)."""

    position: np.ndarray
    normal: np.ndarray
    force: np.ndarray
    penetration: float


def reduce_contacts(contacts: Iterable[ReportedContact]) -> dict[str, float]:
    """The :data:`CONTACT_FIELDS` record of ``contacts`` (see the module docstring)."""
    contacts = list(contacts)
    if not contacts:
        return dict(_NO_CONTACT)
    if len(contacts) == 1:  # the common case, in floats (a tick's numpy calls would cost more than the step)
        return _one_contact(contacts[0])
    record = dict.fromkeys(CONTACT_FIELDS, math.nan)
    record["contact_count"] = float(len(contacts))
    position = np.array([c.position for c in contacts], dtype=float)
    normal = np.array([c.normal for c in contacts], dtype=float)
    force = np.array([c.force for c in contacts], dtype=float)
    depth = np.array([c.penetration for c in contacts], dtype=float)
    along = np.sum(force * normal, axis=1)
    total = force.sum(axis=0)
    tangential = total - (along[:, None] * normal).sum(axis=0)
    weight = np.maximum(along, 0.0)
    point = (weight @ position) / weight.sum() if weight.sum() > 0 else position.mean(axis=0)
    direction = weight @ normal
    size = float(np.linalg.norm(direction))
    direction = direction / size if size > 0 else normal[int(np.argmax(depth))]
    record.update(
        contact_normal_force=float(along.sum()),
        contact_tangential_force=float(np.linalg.norm(tangential)),
        contact_penetration=float(depth.max()),
    )
    for axis, name in enumerate("xyz"):
        record[f"contact_force_{name}"] = float(total[axis])
        record[f"contact_point_{name}"] = float(point[axis])
        record[f"contact_normal_{name}"] = float(direction[axis])
    return record


#: The record of a step without contact.
_NO_CONTACT = {
    **dict.fromkeys(CONTACT_FIELDS, math.nan),
    "contact_count": 0.0,
    "contact_normal_force": 0.0,
    "contact_tangential_force": 0.0,
    "contact_force_x": 0.0,
    "contact_force_y": 0.0,
    "contact_force_z": 0.0,
}


def _one_contact(contact: ReportedContact) -> dict[str, float]:
    """:func:`reduce_contacts` of one contact (the same values to rounding, computed on floats)."""
    fx, fy, fz = (float(v) for v in contact.force)
    nx, ny, nz = (float(v) for v in contact.normal)
    px, py, pz = (float(v) for v in contact.position)
    along = fx * nx + fy * ny + fz * nz
    tx, ty, tz = fx - along * nx, fy - along * ny, fz - along * nz
    return {
        "contact_count": 1.0,
        "contact_normal_force": along,
        "contact_tangential_force": math.sqrt(tx * tx + ty * ty + tz * tz),
        "contact_force_x": fx,
        "contact_force_y": fy,
        "contact_force_z": fz,
        "contact_point_x": px,
        "contact_point_y": py,
        "contact_point_z": pz,
        "contact_normal_x": nx,
        "contact_normal_y": ny,
        "contact_normal_z": nz,
        "contact_penetration": float(contact.penetration),
    }
