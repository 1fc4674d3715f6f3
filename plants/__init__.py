"""Plants: URDF-described mechanisms, their registry and their Pinocchio reference dynamics.

>>> import plants
>>> "pendulum3" in plants.names()
True
>>> p = plants.get("pendulum3"); p.n
3
"""

from plants.builtin import register_builtins as _register_builtins
from plants.constraints import ConstraintError, CoupleJoints, PinPoint
from plants.damping import check_damping
from plants.registry import (
    PLANTS,
    Registry,
    UnknownNameError,
    UnknownPlantError,
    get,
    names,
    register,
    registry,
    unregister,
)
from plants.spec import DampingError, Plant, PlantError, check_within_limits, urdf_torque_limits
from plants.urdf import URDFError

_register_builtins()
PLANTS.mark_builtin()

__all__ = [
    "ConstraintError",
    "CoupleJoints",
    "DampingError",
    "PLANTS",
    "PinPoint",
    "Plant",
    "PlantError",
    "Registry",
    "URDFError",
    "UnknownNameError",
    "UnknownPlantError",
    "check_damping",
    "check_within_limits",
    "get",
    "names",
    "register",
    "registry",
    "unregister",
    "urdf_torque_limits",
]
