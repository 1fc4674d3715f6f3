"""Holonomic constraints phi(q) = 0, written once and translated by each engine (see issue 4)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from plants.spec import Plant


class Constraint(Protocol):
    """What every constraint spec offers: a check against its plant and a JSON-friendly description."""

    def check(self, plant: "Plant") -> None: ...

    def describe(self) -> dict[str, Any]: ...
