"""What an engine may declare it can do (``EngineBase.capabilities``), and what a plant needs of it."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from plants import Plant

CAP_AUDIT = "audit"  # mass_matrix / bias / forward_dynamics of the engine's own model
CAP_PIN_POINT = "pin_point"  # plants.PinPoint constraints (hook _add_pin_point)
CAP_COUPLE_JOINTS = "couple_joints"  # plants.CoupleJoints constraints (hook _add_couple_joints)
CAP_INTEGRATORS = "integrators"  # more than one integrator (see EngineBase.integrators)
CAP_JOINT_LIMITS = "joint_limits"  # enforces a plant's kept joint position limits (Plant.limits == "keep")
CAP_CONTACT = "contact"  # builds a plant's environment and its primitive collision shapes (Plant.environment)
#: Every capability name an engine may declare.
CAPABILITIES = frozenset({CAP_AUDIT, CAP_PIN_POINT, CAP_COUPLE_JOINTS, CAP_INTEGRATORS, CAP_JOINT_LIMITS, CAP_CONTACT})


def missing_for(plant: "Plant", capabilities: frozenset[str]) -> str | None:
    """What ``plant`` needs that an engine with ``capabilities`` lacks, as the end of a sentence, or None."""
    if getattr(plant, "limits", "remove") == "keep" and CAP_JOINT_LIMITS not in capabilities:
        return f"cannot enforce joint position limits (plant {plant.name!r} keeps them; needs {CAP_JOINT_LIMITS!r})"
    environment = getattr(plant, "environment", None)
    if environment is not None and not environment.empty and CAP_CONTACT not in capabilities:
        return f"cannot simulate contact (plant {plant.name!r} has an environment; needs {CAP_CONTACT!r})"
    return None
