"""Plants: URDF-described mechanisms, their registry and their Pinocchio reference dynamics.

>>> import plants
>>> "pendulum3" in plants.names()
True
>>> p = plants.get("pendulum3"); p.n
3
"""

from plants.builtin import register_builtins as _register_builtins
from plants.constraints import ConstraintError, CoupleJoints, PinPoint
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
from plants.spec import Plant, PlantError
from plants.urdf import URDFError

_register_builtins()
PLANTS.mark_builtin()

__all__ = [
    "ConstraintError",
    "CoupleJoints",
    "PLANTS",
    "PinPoint",
    "Plant",
    "PlantError",
    "Registry",
    "URDFError",
    "UnknownNameError",
    "UnknownPlantError",
    "get",
    "names",
    "register",
    "registry",
    "unregister",
]
