"""The engine registry. Built-in engines are ``"module:Class"`` strings imported only when first used,
so a missing simulator costs nothing until it is asked for, and then fails with the install command."""

from __future__ import annotations

import importlib
from types import MappingProxyType
from typing import Mapping, Union

from harness.engines.base import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    Engine,
    EngineBase,
    EngineError,
    EngineSettings,
    PhysicsError,
    UnsupportedFeatureError,
)

_entries: dict[str, Union[str, type]] = {
    "dart": "harness.engines.dart_engine:DartEngine",
    "mujoco": "harness.engines.mujoco_engine:MujocoEngine",
    "pybullet": "harness.engines.pybullet_engine:PybulletEngine",
    "reference": "harness.engines.reference_engine:ReferenceEngine",
}
_install_hint = {"dart": "dartpy", "mujoco": "mujoco", "pybullet": "pybullet", "reference": "pin scipy"}
_BUILTIN = ("dart", "mujoco", "pybullet")
#: Engines that are references rather than simulators under test: accepted wherever an engine name is,
#: but not listed by ``engine_names()`` (so "every engine" means every simulator).
_REFERENCES = {"reference"}
_entry_points_loaded = False


class UnknownEngineError(EngineError, KeyError):
    """An engine name that is not registered."""

    def __str__(self) -> str:
        return self.args[0]


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group="simxval.engines"):
        _entries.setdefault(ep.name, ep.value)


def register_engine(name: str, engine: Union[str, type], *, overwrite: bool = False, reference: bool = False) -> None:
    """Register an engine class (or a lazy ``"module:Class"`` string) under ``name``.

    ``reference=True`` marks a reference model rather than a simulator under test: it is accepted
    wherever an engine name is, but ``engine_names()`` lists it only with ``include_reference=True``.
    """
    if name in _entries and not overwrite:
        raise EngineError(f"an engine named {name!r} is already registered; pass overwrite=True to replace it")
    _entries[name] = engine
    if reference:
        _REFERENCES.add(name)
    else:
        _REFERENCES.discard(name)


def unregister_engine(name: str) -> None:
    """Remove a registered engine (not the built-in ones)."""
    if name in _BUILTIN or name == "reference":
        raise EngineError(f"engine {name!r} is built in and cannot be removed")
    _entries.pop(name, None)
    _REFERENCES.discard(name)


def engine_names(*, builtin_only: bool = False, include_reference: bool = False) -> list[str]:
    """Sorted names of the registered simulators (``["dart", "mujoco", "pybullet"]`` out of the box).

    ``builtin_only``: only the three built-in simulators; ``include_reference``: also reference engines
    such as ``"reference"`` (Pinocchio integrated by DOP853).
    """
    if builtin_only:
        return sorted(_BUILTIN)
    _load_entry_points()
    return sorted(name for name in _entries if include_reference or name not in _REFERENCES)


def engines() -> Mapping[str, Union[str, type]]:
    """A read-only view of the engine registry."""
    _load_entry_points()
    return MappingProxyType(_entries)


def get_engine_class(name: str) -> type:
    """The engine class registered as ``name``, importing its module on first use."""
    _load_entry_points()
    if name not in _entries:
        raise UnknownEngineError(f"unknown engine {name!r}; known engines: {', '.join(sorted(_entries))}")
    entry = _entries[name]
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        try:
            entry = getattr(importlib.import_module(module), attr)
        except ImportError as exc:
            hint = _install_hint.get(name, name)
            raise EngineError(f"engine {name!r} needs a package that is not installed ({exc}); pip install {hint}") from None
        _entries[name] = entry
    return entry


def make_engine(name: str, plant, settings: EngineSettings | None = None, **options) -> Engine:
    """Build engine ``name`` holding ``plant``. Keyword options become ``EngineSettings`` fields
    (``dt``, ``integrator``, ...) or, if not fields, engine-specific ``options``."""
    cls = get_engine_class(name)
    if options:
        settings = settings_from(settings, **options)
    return cls(plant, settings or EngineSettings())


def settings_from(base: EngineSettings | None = None, **options) -> EngineSettings:
    """``EngineSettings`` with fields and engine options taken from keyword arguments."""
    from dataclasses import fields, replace

    base = base or EngineSettings()
    names = {f.name for f in fields(EngineSettings)}
    direct = {k: v for k, v in options.items() if k in names}
    extra = dict(base.options)
    extra.update({k: v for k, v in options.items() if k not in names})
    if "gravity" in direct:
        direct["gravity"] = tuple(direct["gravity"])
    return replace(base, **direct, options=tuple(sorted(extra.items())))


__all__ = [
    "CAP_AUDIT", "CAP_COUPLE_JOINTS", "CAP_INTEGRATORS", "CAP_PIN_POINT", "Engine", "EngineBase", "EngineError",
    "EngineSettings", "PhysicsError", "UnknownEngineError", "UnsupportedFeatureError", "engine_names", "engines",
    "get_engine_class", "make_engine", "register_engine", "settings_from", "unregister_engine",
]
