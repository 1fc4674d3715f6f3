"""PyBullet contact with a plant's environment (``Plant.environment``, issue 21): the ground plane and fixed boxes
built as static bodies, the robot's primitive collision shapes (those the engine URDF keeps) touching them only,
every pair's friction and restitution set, and the contact preset. Used by ``harness.engines.pybullet_engine`` for a
plant whose environment is not empty; a contact-free plant never imports this module.

Traps handled here (measured on PyBullet 3.2.7, 1 ms unless said):
- ``changeDynamics`` with ``maxJointVelocity`` in the same call silently drops ``lateralFriction`` and
  ``restitution`` on links >= 0 (``getDynamicsInfo`` keeps the old value; the pressing arm then slips at 0.268 of
  its commanded normal force instead of 0.515 with mu = 0.5): contact properties are set in a call of their own.
- A pair's friction is the product of both bodies' ``lateralFriction`` (Bullet's combination rule, clamped to 10, the
  largest mu an Environment takes):
  the robot's links get 1 and each environment body mu, so the pair gets mu (both at mu: mu^2, slip at 0.268).
- ``contactSlop`` (default 1e-5 m) is the penetration the solver leaves at rest: the "rigid" preset sets it to 0
  (resting and peak penetration 0 for the ball and the arm at 1 ms and 0.25 ms; 1e-5 m under "default").
- The environment is made of ``createMultiBody(baseMass=0)`` bodies: against those the contact is speculative (a
  contact point is found before touching, the step that would cross the surface stops on it: onset on the free
  crossing step, peak penetration = contactSlop, rebound 0). The same ground loaded as a fixed-base URDF body is not
  (onset one step after the crossing, peak penetration 1.8e-3 / 7.0e-4 m at 1 / 0.25 ms, rebound 0.05).
- ``useSplitImpulse`` changed nothing for multibody contact: left at its default. Sleeping is off for a URDF loaded
  without ``URDF_ENABLE_SLEEPING`` (a resting ball keeps reporting m g).
- Collision filters: the robot's links form group ``ROBOT_GROUP`` and collide with ``ENVIRONMENT_GROUP`` only
  (no self-collision), the environment bodies the other way round.
"""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np
import pybullet

from harness.engines.contact_log import ReportedContact, reduce_contacts

#: Collision filter groups (bit masks): the robot's links touch the environment, never each other.
ROBOT_GROUP, ENVIRONMENT_GROUP = 1, 2
#: lateralFriction of every robot link: the pair's coefficient is the product, so the environment body carries mu.
ROBOT_FRICTION = 1.0
#: contactSlop under the "rigid" preset (PyBullet default 1e-5 m: the penetration left at rest), m.
RIGID_CONTACT_SLOP = 0.0


def _static_body(client: int, shape: int, position) -> int:
    return pybullet.createMultiBody(
        baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=list(position), physicsClientId=client
    )


def _contact_properties(client: int, body: int, link: int, friction: float) -> None:
    # a call of its own: with maxJointVelocity in the same call lateralFriction and restitution are dropped
    pybullet.changeDynamics(
        body,
        link,
        lateralFriction=friction,
        spinningFriction=0.0,
        rollingFriction=0.0,
        restitution=0.0,
        physicsClientId=client,
    )


def build_environment(client: int, environment) -> list[dict[str, Any]]:
    """The ground plane z = 0 (normal +z) and the fixed axis-aligned boxes of ``environment`` as static bodies with
    lateralFriction ``environment.friction``, restitution 0, colliding with the robot only. One record per body."""
    bodies = []
    if environment.ground:
        shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client)
        body = _static_body(client, shape, (0.0, 0.0, 0.0))
        bodies.append({"name": "ground", "shape": "GEOM_PLANE", "position": [0.0, 0.0, 0.0], "id": body})
    for box in environment.boxes:
        half = [s / 2 for s in box.size]
        shape = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half, physicsClientId=client)
        body = _static_body(client, shape, box.position)
        bodies.append(
            {"name": box.name, "shape": "GEOM_BOX", "position": list(box.position), "halfExtents": half, "id": body}
        )
    for record in bodies:
        _contact_properties(client, record["id"], -1, environment.friction)
        pybullet.setCollisionFilterGroupMask(record["id"], -1, ENVIRONMENT_GROUP, ROBOT_GROUP, physicsClientId=client)
        record["lateralFriction"] = environment.friction
    return bodies


def robot_contact(client: int, body: int, links: Iterable[int]) -> None:
    """The robot's links (-1 = base): lateralFriction ``ROBOT_FRICTION``, no spinning or rolling friction,
    restitution 0, colliding with the environment only."""
    for link in links:
        _contact_properties(client, body, link, ROBOT_FRICTION)
        robot_collides(client, body, link, True)


def robot_collides(client: int, body: int, link: int, on: bool) -> None:
    """Let ``link`` of the robot touch the environment (``on``) or nothing (the audit's tree model)."""
    mask = ENVIRONMENT_GROUP if on else 0
    pybullet.setCollisionFilterGroupMask(body, link, ROBOT_GROUP if on else 0, mask, physicsClientId=client)


def contact_preset(client: int, preset: str) -> dict[str, Any]:
    """The contact parameters of ``preset`` ("rigid": contactSlop 0; "default": PyBullet's own), set and returned."""
    if preset != "rigid":
        return {}
    params = {"contactSlop": RIGID_CONTACT_SLOP}
    pybullet.setPhysicsEngineParameter(**params, physicsClientId=client)
    return params


def neutralised_lines(environment, bodies: list[dict[str, Any]], params: dict[str, Any], preset: str) -> list[str]:
    """What :func:`build_environment`, :func:`robot_contact` and :func:`contact_preset` changed, one line each."""
    mu = environment.friction
    lines = [
        f"environment body {b['name']!r}: {b['shape']} static (createMultiBody baseMass 0) at {b['position']} m"
        + (f", halfExtents {b['halfExtents']} m" if "halfExtents" in b else "")
        for b in bodies
    ]
    lines += [
        f"friction: pair mu {mu} = robot links' lateralFriction {ROBOT_FRICTION} x environment's {mu} (PyBullet "
        "multiplies both bodies' values; contact properties set in a call of their own: with maxJointVelocity "
        "they are dropped)",
        "restitution 0, spinningFriction 0, rollingFriction 0 on every robot link and environment body",
        f"collision filters: robot group {ROBOT_GROUP} mask {ENVIRONMENT_GROUP}, environment group "
        f"{ENVIRONMENT_GROUP} mask {ROBOT_GROUP} (no self-collision)",
        f"contact preset {preset}: "
        + (
            f"contactSlop {params['contactSlop']} m (default 1e-5 m: the penetration left at rest)"
            if params
            else "PyBullet's own contactSlop (1e-5 m) and contactERP (0.2)"
        ),
    ]
    return lines


def contact_record(environment, bodies: list[dict[str, Any]], params: dict[str, Any], preset: str) -> dict[str, Any]:
    """``settings_record()["contact"]``: every value set for contact."""
    mu = environment.friction
    return {
        "contact_preset": preset,
        "environment": environment.describe(),
        "bodies": [{k: v for k, v in b.items() if k != "id"} for b in bodies],
        "friction": {
            "pair": mu,
            "combination": "product of both bodies' lateralFriction",
            "robot_lateralFriction": ROBOT_FRICTION,
            "environment_lateralFriction": mu,
        },
        "restitution": 0.0,
        "spinningFriction": 0.0,
        "rollingFriction": 0.0,
        "self_collision": False,
        "collision_filters": {
            "robot": [ROBOT_GROUP, ENVIRONMENT_GROUP],
            "environment": [ENVIRONMENT_GROUP, ROBOT_GROUP],
        },
        "parameters": dict(params) or "PyBullet defaults (contactSlop 1e-5 m, contactERP 0.2)",
    }


def reported_contacts(client: int, body: int) -> list[ReportedContact]:
    """The robot's contacts of the last ``stepSimulation`` (``getContactPoints(bodyA=robot)``: only the environment
    touches it) with the force the solver applied in that step.

    Traps: the manifold is the last step's (read after ``stepSimulation``; nothing before the first step), and a
    contact is listed from a distance on (speculative: ``contactDistance`` > 0, usually with 0 N). The normal
    (``contactNormalOnB``) points from the environment (B) to the robot (A); the force on the robot is
    normalForce n + lateralFriction1 d1 + lateralFriction2 d2 (measured against the implied force of the step).
    The point is positionOnA, on the robot's surface (the middle of positionOnA and positionOnB puts the force
    2.6e-6 of its generalized value off while the arm slides); penetration = -contactDistance."""
    found = []
    for point in pybullet.getContactPoints(bodyA=body, physicsClientId=client):
        normal = np.asarray(point[7], dtype=float)
        force = point[9] * normal + point[10] * np.asarray(point[11]) + point[12] * np.asarray(point[13])
        on_robot = np.asarray(point[5], dtype=float)  # positionOnA: where the solver applies the robot's force
        found.append(ReportedContact(on_robot, normal, force, -float(point[8])))
    return found


def contact_report(client: int, body: int) -> dict[str, float]:
    """The ``harness.engines.contact_log`` record of :func:`reported_contacts`."""
    return reduce_contacts(reported_contacts(client, body))
