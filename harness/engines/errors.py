"""The errors of the engine layer: one family under :class:`EngineError`, so a caller can catch any engine
failure at once or tell a refused setting from a missing capability and a divergence."""

from __future__ import annotations


class EngineError(RuntimeError):
    """An engine could not load or simulate a plant."""


class EngineSettingsError(EngineError, ValueError):
    """A setting or engine option that does not exist or has a value the engine cannot take."""


class UnsupportedFeatureError(EngineError):
    """An engine was asked for a capability it does not have."""


class PhysicsError(EngineError):
    """The simulation diverged: non-finite or runaway state, or the engine itself flagged instability."""


class EngineBuildError(EngineError):
    """The simulator raised while an engine was being built for a plant (its error, in one line naming the engine)."""
