"""The built-in engines, once: registry name, the lazy ``"module:Class"`` entry, and the pip distributions the
engine needs. The engine registry registers them from here, its install hints (the ``pip install`` arguments
named when a simulator is missing) are the distributions, and provenance records their versions.

Imports nothing: the table is read before any simulator is.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BuiltinEngine:
    """One built-in engine.

    Attributes:
        name: the registry name (``"mujoco"``).
        entry: ``"module:Class"``, imported when the engine is first used.
        packages: the pip distributions the engine's module imports (their versions go into provenance).
        reference: a reference model to compare against (Pinocchio + DOP853) rather than a simulator under test.
    """

    name: str
    entry: str
    packages: tuple[str, ...]
    reference: bool = False

    @property
    def install_hint(self) -> str:
        """The ``pip install`` argument that provides this engine (``"pin scipy"``)."""
        return " ".join(self.packages)


#: Every built-in engine, in registration order (by name: the registry's raw view keeps this order).
ENGINE_TABLE: tuple[BuiltinEngine, ...] = (
    BuiltinEngine("dart", "harness.engines.dart_engine:DartEngine", ("dartpy",)),
    BuiltinEngine("drake", "harness.engines.drake_engine:DrakeEngine", ("drake",)),
    BuiltinEngine("mujoco", "harness.engines.mujoco_engine:MujocoEngine", ("mujoco",)),
    BuiltinEngine("pybullet", "harness.engines.pybullet_engine:PybulletEngine", ("pybullet",)),
    BuiltinEngine("reference", "harness.engines.reference_engine:ReferenceEngine", ("pin", "scipy"), reference=True),
)


def engine_packages() -> tuple[str, ...]:
    """The pip distributions of every built-in engine, in table order, each once."""
    return tuple(dict.fromkeys(package for engine in ENGINE_TABLE for package in engine.packages))
