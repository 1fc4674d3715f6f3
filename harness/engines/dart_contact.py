"""DART contact with a plant's environment (:class:`plants.environment.Environment`): the ground plane and fixed
boxes built as one immobile skeleton, the plant's primitive collision shapes kept, every pair's friction and
restitution set, the preset's LCP solver and DART's traps neutralised. Used by :mod:`harness.engines.dart_engine`.

Measured on dartpy 6.20 (a 1 kg sphere r = 0.05 m on a vertical prismatic joint dropped from 0.5 m; the two-link arm
pressing its sphere tip with 10 N, then a lateral ramp of 0.5 mu/s, slip = tip speed > 1 cm/s):
- friction combines as the MIN of both shapes' coefficients (robot 0.3 / ground 0.6 slips at 0.317, 0.5 / 1.0 and
  1.0 / 0.5 both at 0.5155), restitution as their product: both shapes get the pair's value;
- sleeping (deactivation) is on by default: the resting ball freezes and the collision result reports 0 N;
- the default boxed-LCP solver (Dantzig, PGS as fallback) under-enforces friction on the arm: slip at 0.92, 0.77,
  0.60 mu for mu = 0.25, 0.5, 1; PGS as the only solver: 1.07, 1.031, 1.011 mu (the same on a plane and a box).
  Setting the fallback PGS as primary while it is still the fallback logs "Ignoring this request" (yet takes): the
  fallback is cleared first here. Above mu = 1 PGS is looser: 0.93 mu at mu = 1.5 (one step logs "Primary LCP
  solver failed ... impulses set to zero"; a Dantzig fallback or 1000 iterations give 0.93-0.94 too);
- contact penetration is corrected at DART's ContactConstraint error-reduction velocity cap (not bound in dartpy:
  :data:`PENETRATION_CORRECTION_SPEED`): after the 1 ms drop (peak 1.8 mm) the ball rises at that speed;
- contact onset is one step after the free crossing; the collision detector is FCL with primitive shapes (a
  sphere is a sphere, not a mesh) and DART's contact-point computation; a PlaneShape ground and a box give the
  same contact point, depth and slip onset.
"""

from __future__ import annotations

from typing import Any

import dartpy as dart
import numpy as np

from harness.engines.contact_log import LIMIT_FIELD, ReportedContact, reduce_contacts
from harness.engines.errors import EngineError

#: The contact LCP solvers of each ``EngineSettings.contact_preset``: (primary, fallback), by DART class name.
#: "default" is DART 6.20's own; "rigid" is PGS alone (friction enforced to 1.01-1.07 mu, see the module).
CONTACT_SOLVERS: dict[str, tuple[str, str | None]] = {
    "rigid": ("PgsBoxedLcpSolver", None),
    "default": ("DantzigBoxedLcpSolver", "PgsBoxedLcpSolver"),
}

#: DART 6.20's contact penetration correction speed cap, m/s (ContactConstraint's max error reduction velocity, a
#: static dartpy does not bind: recorded, not set). Measured: the ball rises out of its 1.8 mm peak at this speed.
PENETRATION_CORRECTION_SPEED = 1e-3

#: Name of the immobile skeleton that holds the environment's shapes.
ENVIRONMENT_SKELETON = "environment"


def build_contact(world, skeleton, plant, environment, preset: str) -> tuple[dict[str, Any], list[str]]:
    """Build ``environment`` in ``world`` beside the plant's ``skeleton`` (already added) and set every contact
    value; returns (the record for ``settings_record()["contact"]``, the lines for ``neutralised``).

    EngineError if the plant has no collision shape or a setting does not take.
    """
    options = world.getDeactivationOptions()
    options.mEnabled = False
    world.setDeactivationOptions(options)
    robot = _shape_nodes(skeleton)  # DartLoader built them from the engine URDF's <collision> elements
    if not robot:
        raise EngineError(
            f"engine 'dart': plant {plant.name!r} has an environment but no collision shape to touch it with "
            "(collision = primitives keeps the URDF's sphere, box and cylinder shapes)"
        )
    scene = _environment_skeleton(environment)
    world.addSkeleton(scene)
    mu = float(environment.friction)
    for node in robot + _shape_nodes(scene):
        aspect = node.getDynamicsAspect()
        aspect.setFrictionCoeff(mu)
        aspect.setRestitutionCoeff(float(environment.restitution))
    solvers = _set_solvers(world.getConstraintSolver(), preset)
    detector = world.getConstraintSolver().getCollisionDetector()
    record = {
        "preset": preset,
        "environment": environment.describe(),
        "robot_shapes": [f"{n.getBodyNodePtr().getName()}: {type(n.getShape()).__name__}" for n in robot],
        "friction": {"pair": mu, "per_shape": mu, "combination": "min of both shapes"},
        "restitution": {"pair": float(environment.restitution), "combination": "product of both shapes"},
        "lcp_solver": solvers[0],
        "secondary_lcp_solver": solvers[1],
        "pgs_option": _pgs_option_record(),
        "deactivation_enabled": bool(world.getDeactivationOptions().mEnabled),
        "self_collision": bool(skeleton.getSelfCollisionCheck()),
        "collision_detector": type(detector).__name__,
        "primitive_shape_type": str(detector.getPrimitiveShapeType()),
        "contact_point_method": str(detector.getContactPointComputationMethod()),
        "split_impulse": bool(world.getConstraintSolver().isSplitImpulseEnabled()),
        "penetration_correction_speed": PENETRATION_CORRECTION_SPEED,
    }
    neutralised = [
        f"contact environment {environment.describe()} built as the immobile skeleton {ENVIRONMENT_SKELETON!r} "
        "(ground: PlaneShape z = 0; boxes: BoxShape on welded bodies); robot against environment only "
        "(self-collision off)",
        f"friction {mu} on every shape (DART combines a pair as the min of both; the loader's default is 1.0), "
        f"restitution {environment.restitution} on every shape (combined as the product)",
        "deactivation (sleeping) off (DART default on: a resting body freezes and reports 0 N)",
        f"contact LCP solver {solvers[0]}, fallback {solvers[1]}: preset {preset!r} (DART default Dantzig with PGS "
        "fallback, which under-enforces friction: slip at 0.60-0.92 mu)",
        f"contact penetration corrected at {PENETRATION_CORRECTION_SPEED} m/s (DART's ContactConstraint cap, not "
        "bound in dartpy: left as is)",
        f"collision detector {record['collision_detector']}, {record['primitive_shape_type']}, contact points "
        f"{record['contact_point_method']} (DART defaults, checked)",
    ]
    if record["collision_detector"] != "FCLCollisionDetector" or "PRIMITIVE" not in record["primitive_shape_type"]:
        raise EngineError(f"engine 'dart': expected FCL with primitive shapes, got {record['collision_detector']}")
    return record, neutralised


def _set_solvers(solver, preset: str) -> tuple[str, str | None]:
    """Put the preset's (primary, fallback) boxed-LCP solvers (:data:`CONTACT_SOLVERS`) on ``solver`` and return
    the class names read back. The PGS instance is the one DART builds as fallback (dartpy binds no constructor)."""
    wanted = CONTACT_SOLVERS[preset]
    instances = {type(s).__name__: s for s in (solver.getBoxedLcpSolver(), solver.getSecondaryBoxedLcpSolver()) if s}
    solver.setSecondaryBoxedLcpSolver(None)  # before the primary: DART refuses a primary equal to the fallback
    solver.setBoxedLcpSolver(instances[wanted[0]])
    solver.setSecondaryBoxedLcpSolver(None if wanted[1] is None else instances[wanted[1]])
    primary, fallback = solver.getBoxedLcpSolver(), solver.getSecondaryBoxedLcpSolver()
    applied = (type(primary).__name__, None if fallback is None else type(fallback).__name__)
    if applied != wanted:
        raise EngineError(f"engine 'dart': contact LCP solvers did not take: asked {wanted}, got {applied}")
    return applied


def _pgs_option_record() -> dict[str, Any]:
    """The PGS solver's options (DART's defaults, left as they are: 30 iterations; raising them to 1000 and the
    tolerances to 1e-14 / 1e-12 did not move the slip onset)."""
    option = dart.constraint.PgsBoxedLcpSolverOption()
    return {
        "max_iteration": int(option.mMaxIteration),
        "delta_x_threshold": float(option.mDeltaXThreshold),
        "relative_delta_x_tolerance": float(option.mRelativeDeltaXTolerance),
        "epsilon_for_division": float(option.mEpsilonForDivision),
        "randomize_constraint_order": bool(option.mRandomizeConstraintOrder),
    }


def _shape_nodes(skeleton) -> list:
    """Every shape node of ``skeleton`` that collides (has a collision and a dynamics aspect)."""
    nodes = []
    for i in range(skeleton.getNumBodyNodes()):
        for node in skeleton.getBodyNode(i).getShapeNodes():
            if node.getCollisionAspect() is not None and node.getDynamicsAspect() is not None:
                nodes.append(node)
    return nodes


def _add_shape(body, shape, position) -> None:
    """A colliding shape node on ``body`` at ``position`` (3,) m in the body frame (no rotation)."""
    transform = dart.math.Isometry3()
    transform.set_translation(np.asarray(position, dtype=float))
    node = body.createShapeNode(shape)
    node.setRelativeTransform(transform)
    node.createCollisionAspect()
    node.createDynamicsAspect()


def _environment_skeleton(environment):
    """One immobile skeleton: the ground plane z = 0 (normal +z) and each box on its own welded body."""
    scene = dart.dynamics.Skeleton(ENVIRONMENT_SKELETON)
    if environment.ground:
        _, body = scene.createWeldJointAndBodyNodePair()
        body.setName("ground")
        _add_shape(body, dart.dynamics.PlaneShape(np.array([0.0, 0.0, 1.0]), 0.0), np.zeros(3))
    for box in environment.boxes:
        _, body = scene.createWeldJointAndBodyNodePair()
        body.setName(f"box_{box.name}")
        _add_shape(body, dart.dynamics.BoxShape(np.asarray(box.size, dtype=float)), box.position)
    scene.setMobile(False)
    scene.setSelfCollisionCheck(False)
    return scene


def _in_environment(collision_object) -> bool:
    return collision_object.getShapeFrame().getBodyNodePtr().getSkeleton().getName() == ENVIRONMENT_SKELETON


def reported_contacts(world) -> list[ReportedContact]:
    """The robot-environment contacts of the last ``world.step()`` (``getLastCollisionResult``: found at the state
    the step started from) with the force the constraint solver applied in it.

    Traps: ``Contact.force`` is the force (N, not the impulse) on ``collisionObject1``'s body and ``normal`` points
    from object 2 to object 1: both are flipped when the environment is object 1. A sleeping (deactivated) world
    reports 0 N at rest (:func:`build_contact` turns sleeping off)."""
    found = []
    for contact in world.getLastCollisionResult().getContacts():
        sign = -1.0 if _in_environment(contact.collisionObject1) else 1.0
        normal, force = np.asarray(contact.normal, dtype=float), np.asarray(contact.force, dtype=float)
        found.append(
            ReportedContact(
                np.asarray(contact.point, dtype=float), sign * normal, sign * force, contact.penetrationDepth
            )
        )
    return found


def contact_report(world, skeleton, dofs: np.ndarray, environment: bool, limits: bool) -> dict | None:
    """The ``harness.engines.contact_log`` record of the last step: the environment's contacts
    (:func:`reported_contacts`) if ``environment``, and if ``limits`` the joint-limit force, the skeleton's
    ``getConstraintForces()`` at ``dofs`` (N m or N). That is every constraint's generalized force, so with an
    environment the contacts would be in it too: the limit force is then not reported."""
    record = reduce_contacts(reported_contacts(world)) if environment else {}
    if limits and not environment:
        record[LIMIT_FIELD] = np.asarray(skeleton.getConstraintForces(), dtype=float)[dofs]
    return record or None
