"""Engines: the protocol and template (:mod:`~harness.engines.base`), settings (:mod:`~harness.engines.settings`),
the batch stepper (:mod:`~harness.engines.stepper`), the registry (:mod:`~harness.engines.registry`) filled from
the table of built-in engines (:mod:`~harness.engines.table`), one module per simulator (``<name>_engine.py``).

Built-in engines are lazy ``"module:Class"`` entries imported only when first used, so a missing simulator
costs nothing until it is asked for, and then fails with the install command; ``import harness`` imports no
simulator. Installed packages add engines through the ``simxval.engines`` entry-point group.
"""

from __future__ import annotations

from typing import Any, Mapping

from harness.engines.base import (
    CAP_AUDIT,
    CAP_CONTACT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_JOINT_LIMITS,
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
from harness.engines.registry import (
    ENGINES,
    EngineRegistry,
    UnknownEngineError,
    engine_names,
    engines,
    get_engine_class,
    register_engine,
    unregister_engine,
)
from harness.engines.table import ENGINE_TABLE, BuiltinEngine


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
    "ENGINE_TABLE",
    "BatchStepper",
    "BuiltinEngine",
    "CAPABILITIES",
    "CAP_AUDIT",
    "CAP_CONTACT",
    "CAP_COUPLE_JOINTS",
    "CAP_INTEGRATORS",
    "CAP_JOINT_LIMITS",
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
