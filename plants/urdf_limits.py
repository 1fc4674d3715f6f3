"""Joint position limits in the normalised URDFs: removed (the default) or kept for engines that enforce them.

A position limit is a contact-like event: each engine resolves it its own way (MuJoCo's soft constraint, PyBullet's
and DART's LCP with their ERP, Drake SAP's compliant constraint), so by default (``limits="remove"``) the
normalised URDFs carry none and no engine can hit one. ``limits="keep"`` keeps each revolute and prismatic joint's
``<limit lower upper>`` in the reference URDF (Pinocchio reads them into ``model.lowerPositionLimit`` /
``upperPositionLimit``) and in the engine URDF; only engines declaring ``harness.engines.base.CAP_JOINT_LIMITS``
accept such a plant. A ``continuous`` joint has no limits either way (-inf, +inf).
"""

from __future__ import annotations

import numpy as np

from plants.urdf_read import JointInfo, URDFError, URDFModel

#: What ``prepare`` does with the position limits (``<limit lower upper>``) of revolute and prismatic joints:
#: ``"remove"`` them (the default: revolute joints become ``continuous`` for the engines, placeholders of
#: +-``UNLIMITED_POSITION`` stand in where a URDF needs numbers), or ``"keep"`` them in both normalised URDFs.
LIMIT_POLICIES = ("remove", "keep")

#: The bound (rad, or m) written where a URDF needs a ``<limit lower upper>`` that must never act: Pinocchio needs
#: one for a revolute joint and PyBullet checks lower <= upper. The text is what the normalised files hold.
UNLIMITED_POSITION_TEXT = "1e6"
UNLIMITED_POSITION = float(UNLIMITED_POSITION_TEXT)

#: Joint types whose URDF ``<limit lower upper>`` ``limits="keep"`` keeps (``continuous`` joints have none).
LIMITED_TYPES = ("revolute", "prismatic")


def check_limit_policy(limits: object) -> None:
    """URDFError unless ``limits`` is one of :data:`LIMIT_POLICIES`."""
    if limits not in LIMIT_POLICIES:
        raise URDFError(f"limits={limits!r}; valid values: {', '.join(map(repr, LIMIT_POLICIES))}")


def kept_bounds(model: URDFModel, joint: JointInfo, limits: str) -> tuple[float, float] | None:
    """``(lower, upper)`` (rad, or m) of a moving ``joint`` under ``limits``, or None when it gets none.

    With ``limits="keep"`` a revolute or prismatic joint must give both bounds as finite numbers with
    lower < upper (the URDF default for a missing bound is 0, which would lock the joint): URDFError otherwise.
    """
    if limits != "keep" or joint.type not in LIMITED_TYPES:
        return None
    if joint.lower is None or joint.upper is None:
        raise URDFError(
            f"{model.path}: joint {joint.name!r} ({joint.type}) has no finite <limit lower=... upper=...>, which "
            "limits='keep' needs; write both bounds, make it type=\"continuous\", or use limits='remove'"
        )
    if not joint.lower < joint.upper:
        raise URDFError(
            f"{model.path}: joint {joint.name!r} has position limits lower={joint.lower:g} >= upper={joint.upper:g}; "
            "limits='keep' needs lower < upper (lock the joint with locked_joints to hold it still)"
        )
    return joint.lower, joint.upper


def position_limits(model: URDFModel, moving: list[JointInfo], limits: str) -> np.ndarray:
    """(n, 2) (lower, upper) of the ``moving`` joints in their order, rad (or m); -inf, +inf where none is kept."""
    out = np.tile([-np.inf, np.inf], (len(moving), 1))
    for i, joint in enumerate(moving):
        bounds = kept_bounds(model, joint, limits)
        if bounds is not None:
            out[i] = bounds
    return out


def limit_change(moving: list[JointInfo], limits: str) -> str | None:
    """The line ``PreparedURDF.changes`` records about position limits, or None when there is nothing to say."""
    if limits == "keep":
        if any(j.type in LIMITED_TYPES for j in moving):
            return "position limits kept (enforced by engines declaring joint_limits)"
        return None
    if any(j.type == "revolute" for j in moving):
        return "revolute position limits removed (no engine enforces them alike)"
    return None


def unlimited_as_inf(bounds: np.ndarray) -> np.ndarray:
    """``bounds`` with the +-:data:`UNLIMITED_POSITION` placeholders (and beyond) as -inf / +inf."""
    bounds = np.array(bounds, dtype=float)
    bounds[bounds >= UNLIMITED_POSITION] = np.inf
    bounds[bounds <= -UNLIMITED_POSITION] = -np.inf
    return bounds
