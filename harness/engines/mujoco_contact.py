"""MuJoCo contact with a plant's environment (a ground plane z = 0 and fixed boxes): built into the ``MjSpec`` before
it compiles, with every contact value MuJoCo would otherwise default, and the record of what was set.

Used by :class:`harness.engines.mujoco_engine.MujocoEngine` for a plant whose ``environment`` is not empty; a
contact-free plant never reaches this module. Traps handled here (each measured with mujoco 4.0.1, 1 ms step):
- Self-collision: MuJoCo's default contype = conaffinity = 1 lets every pair of geoms collide (bodies that are not
  parent and child). The robot's geoms get contype 1, conaffinity 0 and the environment's contype 0, conaffinity 1,
  so only robot-environment pairs are tested.
- Friction combines as the maximum of both geoms' values (equal priorities), and a URDF collision geom gets
  MuJoCo's default (1, 0.005, 0.0001): every geom, robot and environment, gets (mu, 0, 0), so max(mu, mu) = mu.
  Left at the default, the 2-link arm pressing 10 N on a box with mu = 0.5 slips at a lateral ratio of about 1
  instead of 0.5. condim 3 (normal and two tangential directions, pyramidal cone); margin and gap 0; solmix 1.
- Restitution: MuJoCo has no coefficient; the rebound comes from solref and does not shrink with dt or stiffness
  (of the impact speed: 0.13 default, 0.15 rigid at 1 ms, 0.23 rigid at 0.25 ms): it is judged as a band.
- Stiffness: MuJoCo's default solref (0.02, 1) and solimp (0.9, 0.95, 0.001, 0.5, 2) let a 1 kg ball dropped
  0.45 m sink 2.0e-2 m into the ground (2.1e-2 m at 0.25 ms) and rest 6.8e-5 m deep. The "rigid" preset sets
  solref (2 dt, 1) and solimp :data:`RIGID_SOLIMP` on every geom: peak 1.8e-3 m at 1 ms, 6.9e-4 m at 0.25 ms,
  resting 6.1e-10 m (3.8e-11 m at 0.25 ms); the resting force is m g to 1e-15 relative on both. The time
  constant is clamped up to 2 dt unless ``mjDSBL_REFSAFE`` is set (k = 1 / (dmax^2 tau^2 zeta^2),
  b = 2 / (dmax tau)), so 2 dt is the stiffest value MuJoCo applies as written.
- A link without an ``<inertial>`` gets its mass from its collision geoms (``inertiafromgeom="auto"``, density
  1000 kg/m^3): :data:`CONTACT_COMPILER` sets ``inertiafromgeom="false"`` so collision shapes never add mass.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from harness.engines.contact_log import ReportedContact

#: The "rigid" preset's solimp (d0, dwidth, width, mid, power), for joint limits and contacts: impedance 0.9999 at
#: every depth, so the resting offset is 1e-4 of the default's.
RIGID_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: The "rigid" preset's solref damping ratio (critical), for joint limits and contacts.
RIGID_DAMPING_RATIO = 1.0


def rigid_solref(dt: float) -> tuple[float, float]:
    """The "rigid" preset's solref (time constant s, damping ratio) at time step ``dt`` (s): (2 dt, 1), the
    tightest time constant MuJoCo does not clamp."""
    return (2.0 * dt, RIGID_DAMPING_RATIO)


#: The URDF compiler element: static bodies kept, visuals dropped, inertia as written (angles in rad).
COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true" balanceinertia="false" angle="radian"/></mujoco>'
#: :data:`COMPILER` for a plant keeping its collision shapes (``collision = "primitives"``): they never add mass.
CONTACT_COMPILER = COMPILER.replace('angle="radian"', 'angle="radian" inertiafromgeom="false"')

#: Collision filter bits: a robot geom (contype 1, conaffinity 0) and an environment geom (contype 0,
#: conaffinity 1) collide; two robot geoms never do (MuJoCo tests contype_a & conaffinity_b | contype_b &
#: conaffinity_a).
ROBOT_FILTER = (1, 0)
ENVIRONMENT_FILTER = (0, 1)
#: The geom types a plant's primitive collision shapes become (URDF sphere, box, cylinder).
PRIMITIVE_TYPES = (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER)
#: MuJoCo's own contact defaults, recorded beside the values set.
MUJOCO_DEFAULTS = {
    "friction": [1.0, 0.005, 0.0001],
    "solref": [0.02, 1.0],
    "solimp": [0.9, 0.95, 0.001, 0.5, 2.0],
    "contype": 1,
    "conaffinity": 1,
}
#: Name prefix of the geoms this module adds to the world body.
GEOM_PREFIX = "simxval_"


def add_environment(spec: mujoco.MjSpec, environment, contact_preset: str, dt: float) -> None:
    """Add the ground (an infinite plane z = 0, normal +z) and the fixed boxes of ``environment`` to the world body
    of ``spec``, and set every geom's contact values (see the module docstring). ``contact_preset`` "rigid" or
    "default"; ``dt`` the time step (s). Raises ValueError if the robot has no primitive collision geom."""
    robot = list(spec.geoms)
    shapes = [g for g in robot if g.type in PRIMITIVE_TYPES]
    others = [g for g in robot if g.type not in PRIMITIVE_TYPES]
    if others:
        raise ValueError(
            f"collision geom(s) of type {', '.join(sorted({g.type.name for g in others}))}; contact takes sphere, "
            "box and cylinder shapes"
        )
    if not shapes:
        raise ValueError("the robot has no collision shape (sphere, box or cylinder) to touch its environment")
    world = spec.worldbody
    added = []
    if environment.ground:
        added.append(world.add_geom(name=f"{GEOM_PREFIX}ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1]))
    for box in environment.boxes:
        added.append(
            world.add_geom(
                name=f"{GEOM_PREFIX}box_{box.name}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=list(box.position),
                size=[0.5 * s for s in box.size],  # MuJoCo's box size is half the extents
            )
        )
    for geom, (contype, conaffinity) in [(g, ROBOT_FILTER) for g in shapes] + [(g, ENVIRONMENT_FILTER) for g in added]:
        geom.contype, geom.conaffinity = contype, conaffinity
        geom.friction = [environment.friction, 0.0, 0.0]  # torsional and rolling: none
        geom.condim = 3
        geom.margin = geom.gap = 0.0
        geom.priority, geom.solmix = 0, 1.0
        if contact_preset == "rigid":
            geom.solref = list(rigid_solref(dt))
            geom.solimp = list(RIGID_SOLIMP)


def contact_record(model: mujoco.MjModel, environment, contact_preset: str) -> dict[str, Any]:
    """What the compiled ``model`` has for contact: the environment, the preset, every geom's values and the
    solver options (for ``settings_record()["contact"]``)."""
    geoms = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])) or "world"
        geoms.append(
            {
                "geom": name or f"{body}#{g}",
                "body": body,
                "role": "environment" if name.startswith(GEOM_PREFIX) else "robot",
                "type": mujoco.mjtGeom(int(model.geom_type[g])).name,
                "size": model.geom_size[g].tolist(),
                "friction": model.geom_friction[g].tolist(),
                "condim": int(model.geom_condim[g]),
                "contype": int(model.geom_contype[g]),
                "conaffinity": int(model.geom_conaffinity[g]),
                "solref": model.geom_solref[g].tolist(),
                "solimp": model.geom_solimp[g].tolist(),
                "margin": float(model.geom_margin[g]),
                "gap": float(model.geom_gap[g]),
            }
        )
    return {
        "environment": environment.describe(),
        "contact_preset": contact_preset,
        "friction_rule": "max of both geoms (equal priority): every geom gets (mu, 0, 0)",
        "restitution": "none in MuJoCo: the rebound follows solref (a band)",
        "geoms": geoms,
        "cone": mujoco.mjtCone(int(model.opt.cone)).name,
        "impratio": float(model.opt.impratio),
        "noslip_iterations": int(model.opt.noslip_iterations),
        "iterations": int(model.opt.iterations),
        "tolerance": float(model.opt.tolerance),
        "mujoco_defaults": dict(MUJOCO_DEFAULTS),
    }


def neutralised_lines(record: dict[str, Any]) -> list[str]:
    """One line per value :func:`add_environment` set (for ``EngineBase.neutralised``)."""
    preset = record["contact_preset"]
    source = (
        f"rigid preset: solref (2 dt, 1) (MuJoCo clamps a time constant below 2 dt), solimp {list(RIGID_SOLIMP)}"
        if preset == "rigid"
        else f"default preset: MuJoCo's own solref {MUJOCO_DEFAULTS['solref']}, solimp {MUJOCO_DEFAULTS['solimp']}"
    )
    lines = [
        f"contact with the environment on ({source})",
        f"no self-collision: robot geoms contype {ROBOT_FILTER[0]} conaffinity {ROBOT_FILTER[1]}, environment "
        f"geoms contype {ENVIRONMENT_FILTER[0]} conaffinity {ENVIRONMENT_FILTER[1]} (MuJoCo default 1, 1)",
        f"friction (mu, 0, 0) = {record['geoms'][0]['friction']} on every geom: the pair's max is mu (MuJoCo default "
        f"{MUJOCO_DEFAULTS['friction']}); condim 3, margin 0, gap 0",
        f"restitution 0: {record['restitution']}",
    ]
    lines += [
        f"geom {g['geom']!r} ({g['role']}, {g['type']}): solref {g['solref']}, solimp {g['solimp']}"
        for g in record["geoms"]
    ]
    return lines


def environment_geoms(model: mujoco.MjModel) -> frozenset[int]:
    """The ids of the geoms :func:`add_environment` added (named with :data:`GEOM_PREFIX`)."""
    names = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(model.ngeom))
    return frozenset(g for g, name in enumerate(names) if name.startswith(GEOM_PREFIX))


def reported_contacts(model: mujoco.MjModel, data: mujoco.MjData, environment: frozenset[int]) -> list[ReportedContact]:
    """The robot-environment contacts of the last ``mj_step`` (``data.contact``, found at the state the step
    started from) with the force the solver applied (``mj_contactForce``); ``environment`` the environment's geom ids.

    Trap: ``mj_contactForce`` gives the force in the contact frame (normal first, then the two tangents), exerted by
    geom1 on geom2; the frame's first row is the normal from geom1 to geom2. Rotated to world axes and flipped when
    the robot is geom1. ``dist`` < 0 is the penetration."""
    found, local = [], np.zeros(6)
    for i in range(data.ncon):
        contact = data.contact[i]
        if contact.efc_address < 0:  # excluded or beyond the margin: no force
            continue
        mujoco.mj_contactForce(model, data, i, local)
        frame = contact.frame.reshape(3, 3)
        sign = 1.0 if int(contact.geom1) in environment else -1.0
        found.append(
            ReportedContact(contact.pos.copy(), sign * frame[0], sign * (frame.T @ local[:3]), -float(contact.dist))
        )
    return found


def limit_torque(model: mujoco.MjModel, data: mujoco.MjData, dofs: np.ndarray) -> np.ndarray:
    """The generalized force (nv picked at ``dofs``, N m or N) of the joint-limit rows of the last step's
    constraints: efc_J^T efc_force over the rows of type ``mjCNSTR_LIMIT_JOINT`` (``qfrc_constraint`` would add the
    contacts)."""
    rows = data.efc_type[: data.nefc] == int(mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)
    force = np.where(rows, data.efc_force[: data.nefc], 0.0)
    generalized = np.zeros(model.nv)
    if data.nefc:
        mujoco.mj_mulJacTVec(model, data, generalized, force)
    return generalized[dofs]
