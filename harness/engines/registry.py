"""The engine registry (:data:`ENGINES`, on the generic :class:`simxval.registry.Registry`), filled from the one
table of built-in engines (:mod:`harness.engines.table`), and the functions that register and look up engines.

Built-in engines are lazy ``"module:Class"`` entries imported only when first used, so a missing simulator
costs nothing until it is asked for, and then fails with the install command. Installed packages add engines
through the ``simxval.engines`` entry-point group.
"""

from __future__ import annotations

from typing import Any, Mapping, Union

from harness.engines.errors import EngineError
from harness.engines.table import ENGINE_TABLE
from simxval.registry import Registry, UnknownNameError


class UnknownEngineError(EngineError, UnknownNameError):
    """An engine name that is not registered; the message suggests the closest and lists the known ones."""


def _accept_engine(name: str, entry: Any) -> None:
    if not isinstance(entry, type):
        raise EngineError(
            f"engine {name!r}: register a class or a 'module:Class' string, got {type(entry).__name__} {entry!r}"
        )
    required = ("name", "capabilities", "integrators", "step", "get_state", "set_state", "close")
    missing = [attribute for attribute in required if not hasattr(entry, attribute)]
    if missing:
        raise EngineError(
            f"engine {name!r}: {entry.__qualname__} lacks {', '.join(missing)}; subclass harness.engines.EngineBase"
        )


class EngineRegistry(Registry[type]):
    """The engine registry: a :class:`Registry` that also knows which engines are *references* (models to
    compare against rather than simulators under test, such as ``"reference"``, Pinocchio + DOP853)."""

    def __init__(self) -> None:
        super().__init__(
            "engine",
            error=EngineError,
            unknown_error=UnknownEngineError,
            group="simxval.engines",
            accept=_accept_engine,
            install_hints={engine.name: engine.install_hint for engine in ENGINE_TABLE},
        )
        self.references: set[str] = set()

    def register(
        self, name: str, entry: Any, *, overwrite: bool = False, builtin: bool = False, reference: bool = False
    ) -> None:
        super().register(name, entry, overwrite=overwrite, builtin=builtin)
        if reference:
            self.references.add(name)
        else:
            self.references.discard(name)

    def unregister(self, name: str) -> None:
        super().unregister(name)
        self.references.discard(name)


#: The engine registry (entries: an EngineBase subclass or a lazy "module:Class" string).
ENGINES = EngineRegistry()
for _engine in ENGINE_TABLE:
    ENGINES.register(_engine.name, _engine.entry, builtin=True, reference=_engine.reference)
del _engine


def register_engine(name: str, engine: Union[str, type], *, overwrite: bool = False, reference: bool = False) -> None:
    """Register an engine class (or a lazy ``"module:Class"`` string) under ``name``; a taken name is refused
    unless ``overwrite=True``.

    ``reference=True`` marks a reference model rather than a simulator under test: it is accepted
    wherever an engine name is, but ``engine_names()`` lists it only with ``include_reference=True``.
    """
    ENGINES.register(name, engine, overwrite=overwrite, reference=reference)


def unregister_engine(name: str) -> None:
    """Remove a registered engine: UnknownEngineError for an unknown name, EngineError for a built-in one."""
    ENGINES.unregister(name)


def engine_names(*, include_reference: bool = False, builtin_only: bool = False) -> list[str]:
    """Sorted names of the registered simulators (``["dart", "drake", "mujoco", "pybullet"]`` out of the box).

    ``include_reference``: also reference engines such as ``"reference"`` (Pinocchio integrated by DOP853);
    ``builtin_only``: only the built-in simulators.
    """
    names = ENGINES.names()
    if builtin_only:
        names = [name for name in names if ENGINES.is_builtin(name)]
    return [name for name in names if include_reference or name not in ENGINES.references]


def engines() -> Mapping[str, Union[str, type]]:
    """A read-only view of the engine registry (classes, or lazy ``"module:Class"`` strings not yet imported)."""
    return ENGINES.view()


def get_engine_class(name: str) -> type:
    """The engine class registered as ``name``, importing its module on first use (UnknownEngineError for an
    unknown name, EngineError naming the package to install for a missing simulator)."""
    return ENGINES.get(name)
