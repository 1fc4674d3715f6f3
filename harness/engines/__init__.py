"""The engine registry, on the generic :class:`plants.registry.Registry`.

Built-in engines are lazy ``"module:Class"`` entries imported only when first used, so a missing simulator
costs nothing until it is asked for, and then fails with the install command; ``import harness`` imports no
simulator. Installed packages add engines through the ``simxval.engines`` entry-point group.
"""

from __future__ import annotations

from typing import Any, Mapping, Union

from harness.engines.base import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    CAPABILITIES,
    MIN_DT,
    SETTINGS_FIELDS,
    BatchStepper,
    Engine,
    EngineBase,
    EngineBuildError,
    EngineError,
    EngineOption,
    EngineSettings,
    EngineSettingsError,
    PhysicsError,
    UnsupportedFeatureError,
    number,
    numbers,
    settings_from,
)
from plants.registry import Registry, UnknownNameError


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
            install_hints={
                "dart": "dartpy",
                "drake": "drake",
                "mujoco": "mujoco",
                "pybullet": "pybullet",
                "reference": "pin scipy",
            },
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
ENGINES.register("dart", "harness.engines.dart_engine:DartEngine", builtin=True)
ENGINES.register("drake", "harness.engines.drake_engine:DrakeEngine", builtin=True)
ENGINES.register("mujoco", "harness.engines.mujoco_engine:MujocoEngine", builtin=True)
ENGINES.register("pybullet", "harness.engines.pybullet_engine:PybulletEngine", builtin=True)
ENGINES.register("reference", "harness.engines.reference_engine:ReferenceEngine", builtin=True, reference=True)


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


def check_engine_settings(engine_name: str, settings: Mapping[str, Any] | EngineSettings) -> None:
    """Raise :class:`EngineSettingsError` (an EngineError; one line naming the engine, the key and the valid
    keys) unless engine ``engine_name`` accepts ``settings``: ``EngineSettings`` fields and engine options as
    one mapping (an experiment scenario's ``engine_settings``), or an ``EngineSettings``.

    Options of other registered engines are ignored. Builds no engine (it imports the engine's class). Whether
    the engine offers the integrator is a capability, checked when it is built (UnsupportedFeatureError).
    """
    cls = get_engine_class(engine_name)
    if isinstance(settings, EngineSettings):
        resolved = settings
    else:
        try:
            resolved = settings_from(None, **dict(settings))
        except EngineSettingsError as exc:
            raise EngineSettingsError(f"engine {engine_name!r}: {exc}") from None
    cls.resolve_options(resolved)


def make_engine(name: str, plant, settings: EngineSettings | None = None, **options: Any) -> Engine:
    """Build engine ``name`` holding ``plant``. Keyword options become ``EngineSettings`` fields
    (``dt``, ``integrator``, ...) or, if not fields, engine options (``mujoco_solref``, ...); an unknown
    keyword raises EngineSettingsError listing the valid ones."""
    cls = get_engine_class(name)
    if options:
        settings = settings_from(settings, **options)
    return cls(plant, settings or EngineSettings())


__all__ = [
    "BatchStepper",
    "CAPABILITIES",
    "CAP_AUDIT",
    "CAP_COUPLE_JOINTS",
    "CAP_INTEGRATORS",
    "CAP_PIN_POINT",
    "ENGINES",
    "MIN_DT",
    "Engine",
    "EngineBase",
    "EngineBuildError",
    "EngineError",
    "EngineOption",
    "EngineRegistry",
    "EngineSettings",
    "EngineSettingsError",
    "PhysicsError",
    "SETTINGS_FIELDS",
    "UnknownEngineError",
    "UnsupportedFeatureError",
    "check_engine_settings",
    "engine_names",
    "engines",
    "get_engine_class",
    "make_engine",
    "number",
    "numbers",
    "register_engine",
    "settings_from",
    "unregister_engine",
]
