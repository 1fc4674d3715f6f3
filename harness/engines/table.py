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
        max_batch: the most cases ``--batch auto`` steps in one lock-step batch on this engine (see
            the table's comment).
    """

    name: str
    entry: str
    packages: tuple[str, ...]
    reference: bool = False
    max_batch: int = 64

    @property
    def install_hint(self) -> str:
        """The ``pip install`` argument that provides this engine (``"pin scipy"``)."""
        return " ".join(self.packages)


#: Why DART, Drake and PyBullet have ``max_batch`` = 16: their own calls slow down with many instances in one
#: loop (each instance's state leaves the caches before its next step). Measured on a shared 2-core machine
#: (pendulum3, batched case-steps/s over the single-instance raw loop, computed torque / model-free, two runs):
#: Drake 0.46-0.57 / 0.41-0.63 at B = 8, 0.38-0.54 / 0.38-0.51 at 16, 0.24-0.27 / 0.29-0.32 at 32, 0.21 / 0.18
#: at 64; PyBullet 0.44-0.47 / 0.48-0.50 at 8, 0.51-0.54 / 0.53-0.58 at 16, 0.26-0.46 / 0.25-0.53 at 32, 0.23 /
#: 0.28 at 64; DART 0.32-0.57 / 0.63-0.70 at 16, 0.32-0.51 / 0.39-0.86 at 32; a loop of the engines' own calls
#: alone (BatchStepper.api_loop) 0.80-1.27 of raw at 16 and 0.26-0.44 at 64. MuJoCo's ``mujoco.batch`` gains up to
#: 64 (0.58 / 0.82 at 16, 1.02 / 1.37 at 64).
#:
#: Every built-in engine, in registration order (by name: the registry's raw view keeps this order).
ENGINE_TABLE: tuple[BuiltinEngine, ...] = (
    BuiltinEngine("dart", "harness.engines.dart_engine:DartEngine", ("dartpy",), max_batch=16),
    BuiltinEngine("drake", "harness.engines.drake_engine:DrakeEngine", ("drake",), max_batch=16),
    BuiltinEngine("mujoco", "harness.engines.mujoco_engine:MujocoEngine", ("mujoco",)),
    BuiltinEngine("pybullet", "harness.engines.pybullet_engine:PybulletEngine", ("pybullet",), max_batch=16),
    BuiltinEngine("reference", "harness.engines.reference_engine:ReferenceEngine", ("pin", "scipy"), reference=True),
)


def engine_packages() -> tuple[str, ...]:
    """The pip distributions of every built-in engine, in table order, each once."""
    return tuple(dict.fromkeys(package for engine in ENGINE_TABLE for package in engine.packages))


def auto_batch_limit(engine: str, default: int) -> int:
    """The most cases ``--batch auto`` puts in one batch on ``engine``: a built-in engine's ``max_batch`` (at most
    ``default``), else ``default``."""
    for builtin in ENGINE_TABLE:
        if builtin.name == engine:
            return min(builtin.max_batch, default)
    return default
