"""What a plant can touch: a ground plane and fixed boxes, declared once and built by each engine its own way, with
one set of contact parameters that every engine maps onto its own knobs.

Frames: the world frame of the plant's URDF (z up, gravity along -z by default). Lengths in m, angles in rad.

>>> Environment(ground=True, boxes=(Box("table", position=(0.6, 0.0, 0.1), size=(0.4, 0.4, 0.2)),), friction=0.5)
... # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

#: Restitution values an engine can reproduce alike: none of the four engines models a coefficient of restitution
#: the same way (MuJoCo has none, PyBullet's is a velocity threshold rule, DART's and Drake's differ), so the
#: environment declares an inelastic contact and the rebound is judged as a band (harness.verdict.contact).
RESTITUTIONS = (0.0,)


class SceneError(ValueError):
    """An environment that cannot be built (a bad size, pose or contact parameter); one line naming it."""


@dataclass(frozen=True)
class Box:
    """A fixed box: ``position`` (3,) m of its centre in the world frame, ``size`` (3,) m its full extents along the
    world axes (no rotation), ``name`` for records and errors."""

    name: str
    position: tuple[float, float, float]
    size: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SceneError(f"box name = {self.name!r}; give a non-empty name")
        for what, values, positive in (("position", self.position, False), ("size", self.size, True)):
            ok = (
                isinstance(values, (list, tuple))
                and len(values) == 3
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)
                and (not positive or all(v > 0 for v in values))
            )
            if not ok:
                rule = "3 finite numbers > 0 (m)" if positive else "3 finite numbers (m)"
                raise SceneError(f"box {self.name!r}: {what} = {values!r}; give {rule}")
            object.__setattr__(self, what, tuple(float(v) for v in values))

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "position": list(self.position), "size": list(self.size)}


@dataclass(frozen=True)
class Environment:
    """The fixed world a plant's collision shapes can touch, and the contact parameters of every pair.

    Attributes:
        ground: a ground plane z = 0 (its normal +z), or none.
        boxes: fixed boxes (:class:`Box`).
        friction: the Coulomb coefficient mu every contact pair gets (each engine's combination rule is inverted
            so that the pair, not each body, has this value).
        restitution: 0 (inelastic); see :data:`RESTITUTIONS`.
    """

    ground: bool = False
    boxes: tuple[Box, ...] = field(default_factory=tuple)
    friction: float = 0.5
    restitution: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.ground, bool):
            raise SceneError(f"ground = {self.ground!r}; give true or false")
        boxes = tuple(self.boxes)
        if not all(isinstance(b, Box) for b in boxes):
            raise SceneError("boxes must be Box values")
        names = [b.name for b in boxes]
        if len(set(names)) != len(names):
            raise SceneError(f"box names {names} repeat; give each box its own name")
        object.__setattr__(self, "boxes", boxes)
        mu = self.friction
        if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not (math.isfinite(mu) and 0 <= mu <= 10):
            raise SceneError(f"friction = {mu!r}; give a Coulomb coefficient between 0 and 10")
        object.__setattr__(self, "friction", float(mu))
        if self.restitution not in RESTITUTIONS:
            raise SceneError(
                f"restitution = {self.restitution!r}; only {RESTITUTIONS} (inelastic) is modelled alike by every "
                "engine: the rebound each engine gives is reported as a band"
            )

    @property
    def empty(self) -> bool:
        """Nothing to touch (the contact-free default)."""
        return not self.ground and not self.boxes

    def describe(self) -> dict[str, Any]:
        return {
            "ground": self.ground,
            "boxes": [b.describe() for b in self.boxes],
            "friction": self.friction,
            "restitution": self.restitution,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "Environment":
        """The environment of a JSON or TOML table (``describe()``'s form); SceneError for a bad one."""
        if not data:
            return cls()
        unknown = sorted(set(data) - {"ground", "boxes", "friction", "restitution"})
        if unknown:
            raise SceneError(
                f"environment: unknown key(s) {', '.join(unknown)}; valid: ground, boxes, friction, restitution"
            )
        boxes: Sequence[Any] = data.get("boxes") or ()
        if not isinstance(boxes, (list, tuple)):
            raise SceneError(f"environment.boxes = {boxes!r}; give an array of {{ name, position, size }} tables")
        built = []
        for i, box in enumerate(boxes):
            if not isinstance(box, Mapping) or set(box) - {"name", "position", "size"}:
                raise SceneError(f"environment.boxes[{i}] = {box!r}; give {{ name, position, size }}")
            built.append(Box(str(box.get("name", f"box{i}")), box.get("position"), box.get("size")))
        return cls(
            ground=data.get("ground", False),
            boxes=tuple(built),
            friction=data.get("friction", 0.5),
            restitution=data.get("restitution", 0.0),
        )
