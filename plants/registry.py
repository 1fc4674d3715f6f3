"""The plant registry, on the generic :class:`simxval.registry.Registry` (re-exported here with
:class:`UnknownNameError` and :func:`accept_class` for code that imports them from ``plants.registry``).

>>> import plants
>>> plants.get("pendulum3").n
3
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Union

from plants.spec import Plant, PlantError
from simxval.registry import Registry, UnknownNameError, accept_class

__all__ = [
    "PLANTS",
    "PlantFactory",
    "Registry",
    "UnknownNameError",
    "UnknownPlantError",
    "accept_class",
    "get",
    "names",
    "register",
    "registry",
    "unregister",
]

# ---------------------------------------------------------------------------------------------------------
# plants


class UnknownPlantError(PlantError, UnknownNameError):
    """A plant name that is not registered."""


PlantFactory = Callable[[], Plant]


def _accept_plant(name: str, entry: Any) -> None:
    if isinstance(entry, Plant):
        if entry.name != name:
            raise PlantError(f"plant is named {entry.name!r} but registered as {name!r}")
        return
    if not callable(entry) or isinstance(entry, type):
        raise PlantError(
            f"plant {name!r}: register a plants.Plant, a zero-argument function returning one, or a 'module:function' "
            f"string; got {type(entry).__name__} {entry!r}"
        )


def _build_plant(name: str, entry: Any) -> Plant:
    plant = entry
    for _ in range(2):  # a factory, or an entry point naming a function that returns a factory
        if isinstance(plant, Plant) or not callable(plant):
            break
        plant = plant()
    if not isinstance(plant, Plant):
        raise PlantError(
            f"the factory registered for plant {name!r} returned {type(plant).__name__}, not a plants.Plant"
        )
    if plant.name != name:
        raise PlantError(f"the factory registered for plant {name!r} returned a plant named {plant.name!r}")
    return plant


#: The plant registry (entries: a Plant, a zero-argument factory, or a lazy "module:function" string).
PLANTS: Registry[Plant] = Registry(
    "plant",
    error=PlantError,
    unknown_error=UnknownPlantError,
    group="simxval.plants",
    accept=_accept_plant,
    build=_build_plant,
)


def register(plant: Plant | PlantFactory | str, *, name: str | None = None, overwrite: bool = False) -> None:
    """Add a plant, or a zero-argument factory that builds one (``name`` needed then), under ``name``
    (default ``plant.name``). A taken name is refused unless ``overwrite=True``."""
    if name is None:
        if not isinstance(plant, Plant):
            raise PlantError(
                f"register({type(plant).__name__}) needs name=...; only a plants.Plant carries its own name"
            )
        name = plant.name
    PLANTS.register(name, plant, overwrite=overwrite)


def unregister(name: str) -> None:
    """Remove a registered plant (tests and notebooks use this to clean up); unknown names raise."""
    PLANTS.unregister(name)


def names() -> list[str]:
    """Sorted names of every registered plant."""
    return PLANTS.names()


def get(name: str) -> Plant:
    """The plant registered as ``name``; unknown names raise with a suggestion and the known ones."""
    return PLANTS.get(name)


def registry() -> Mapping[str, Union[Plant, PlantFactory, str]]:
    """A read-only view of the registry (entries may still be unbuilt factories)."""
    return PLANTS.view()
