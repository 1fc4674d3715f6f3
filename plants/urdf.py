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
     joint written as ``continuous`` (position limits are contact-like events that each engine resolves
     differently) and every inertia written as a full tensor in an unrotated frame.
   - ``limits="keep"`` (:mod:`plants.urdf_limits`) keeps each revolute and prismatic joint's position limits in
     both copies instead, for the engines that declare they enforce them.
   - ``collision="primitives"`` (:mod:`plants.urdf_collision`) keeps the sphere, box and cylinder collision shapes
     in the engine copy (moved with merged links; a collision mesh is refused), for contact with an environment.

3. Joint damping (``<dynamics damping>``) is not left to the engines (MuJoCo integrates it implicitly,
   PyBullet and DART explicitly): the plant keeps it (``damping="keep"``, the default) and the harness applies
   tau = -damping * q' before every physics step on every engine, and the reference dynamics subtract the same
   torque; ``damping="drop"`` removes it everywhere instead. Explicit damping c on a joint of effective inertia
   m diverges when c dt / m > 2: ``plants.check_damping(plant, dt)`` refuses such a plant and time step.

The steps live in :mod:`plants.urdf_read` (parsing and checks), :mod:`plants.urdf_prepare` (normalisation, with
:mod:`plants.urdf_limits` for position limits and :mod:`plants.urdf_collision` for collision shapes) and
:mod:`plants.urdf_cache` (the cache folder); this module gathers their public names.
"""

from __future__ import annotations

from plants.urdf_cache import _cache_dir
from plants.urdf_collision import COLLISION_POLICIES, PRIMITIVE_SHAPES, CollisionShape
from plants.urdf_limits import LIMIT_POLICIES
from plants.urdf_prepare import (
    DAMPING_POLICIES,
    FRICTION_POLICIES,
    LOCK_RANGE,
    MIN_BODY_MASS,
    MIN_PRINCIPAL_INERTIA,
    NEGATIVE_MOMENT_REL,
    PLACEHOLDER_INERTIA,
    PLACEHOLDER_MASS,
    PYBULLET_MAX_LINE,
    ROOT_PLACEHOLDER_INERTIA,
    ROOT_PLACEHOLDER_MASS,
    PreparedURDF,
    prepare,
)
from plants.urdf_read import (
    MAX_JOINTS,
    MAX_URDF_BYTES,
    MOVING_TYPES,
    SUPPORTED_TYPES,
    Inertial,
    JointInfo,
    URDFError,
    URDFModel,
    matrix_to_rpy,
    read_urdf,
    rpy_to_matrix,
    size_limit,
)

__all__ = [
    "COLLISION_POLICIES",
    "DAMPING_POLICIES",
    "FRICTION_POLICIES",
    "LIMIT_POLICIES",
    "LOCK_RANGE",
    "MAX_JOINTS",
    "MAX_URDF_BYTES",
    "MIN_BODY_MASS",
    "MIN_PRINCIPAL_INERTIA",
    "MOVING_TYPES",
    "NEGATIVE_MOMENT_REL",
    "PLACEHOLDER_INERTIA",
    "PLACEHOLDER_MASS",
    "PRIMITIVE_SHAPES",
    "PYBULLET_MAX_LINE",
    "ROOT_PLACEHOLDER_INERTIA",
    "ROOT_PLACEHOLDER_MASS",
    "SUPPORTED_TYPES",
    "CollisionShape",
    "Inertial",
    "JointInfo",
    "PreparedURDF",
    "URDFError",
    "URDFModel",
    "_cache_dir",
    "matrix_to_rpy",
    "prepare",
    "read_urdf",
    "rpy_to_matrix",
    "size_limit",
]
