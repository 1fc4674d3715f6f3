"""The plant registry: built-in plants, user plants and plants from ``simxval.plants`` entry points.

Entries are built lazily (a built-in plant's URDF is read the first time the plant is asked for), so
``import plants`` stays cheap and a broken third-party plant only fails when it is used.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Callable, Mapping, Union

from plants.spec import Plant, PlantError

PlantFactory = Callable[[], Plant]

_entries: dict[str, Union[Plant, PlantFactory]] = {}
_entry_points_loaded = False


class UnknownPlantError(PlantError, KeyError):
    """A plant name that is not registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


def register(plant: Plant | PlantFactory, *, name: str | None = None, overwrite: bool = False) -> None:
    """Add a plant (or a zero-argument factory that builds one) under ``name`` (default ``plant.name``).

    A name that is already taken is refused unless ``overwrite=True``.
    """
    if name is None:
        if not isinstance(plant, Plant):
            raise PlantError("register(factory) needs name=...")
        name = plant.name
    if isinstance(plant, Plant) and plant.name != name:
        raise PlantError(f"plant is named {plant.name!r} but registered as {name!r}")
    if name in _entries and not overwrite:
        raise PlantError(f"a plant named {name!r} is already registered; pass overwrite=True to replace it")
    _entries[name] = plant


def unregister(name: str) -> None:
    """Remove a registered plant (tests and notebooks use this to clean up)."""
    _entries.pop(name, None)


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group="simxval.plants"):
        if ep.name not in _entries:
            _entries[ep.name] = ep.load


def names() -> list[str]:
    """Sorted names of every registered plant."""
    _load_entry_points()
    return sorted(_entries)


def get(name: str) -> Plant:
    """The plant registered as ``name``; unknown names raise with the list of known ones."""
    _load_entry_points()
    if name not in _entries:
        raise UnknownPlantError(f"unknown plant {name!r}; known plants: {', '.join(sorted(_entries))}")
    entry = _entries[name]
    if not isinstance(entry, Plant):
        plant = entry()
        if callable(plant) and not isinstance(plant, Plant):  # an entry point may name a factory
            plant = plant()
        if not isinstance(plant, Plant):
            raise PlantError(f"the factory registered for plant {name!r} returned {type(plant).__name__}, not a Plant")
        _entries[name] = entry = plant
    return entry


def registry() -> Mapping[str, Union[Plant, PlantFactory]]:
    """A read-only view of the registry (entries may still be unbuilt factories)."""
    _load_entry_points()
    return MappingProxyType(_entries)
