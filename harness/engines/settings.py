"""What every engine is told: :class:`EngineSettings` (time step, integrator, gravity, divergence thresholds,
engine options) and the declaration of an engine's own options (:class:`EngineOption`, checked by
:func:`number` and :func:`numbers`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from harness.engines.errors import EngineSettingsError

#: The smallest physics time step (s) an engine takes. A microsecond-scale step is already far below what any
#: engine here needs for a stiff plant; at 1e-320 s (a subnormal) 1 / dt overflows to inf and every gain bound
#: becomes 0 or NaN. 1e-7 s keeps 1 / dt and dt^2 far inside double range and leaves three decades of margin.
MIN_DT = 1e-7
#: Values of ``EngineSettings.contact_preset``.
CONTACT_PRESETS = ("rigid", "default")


@dataclass(frozen=True)
class EngineSettings:
    """Settings every engine takes. Engine-specific options go into ``options``.

    Attributes:
        dt: physics time step in s.
        integrator: ``"euler"`` (semi-implicit Euler, every engine) or an engine-specific name listed in
            ``EngineBase.integrators`` (MuJoCo: ``"implicitfast"``, ``"rk4"``).
        gravity: (3,) in m/s^2, world frame.
        max_abs_q, max_abs_qd: divergence thresholds (rad, rad/s): a state beyond them raises PhysicsError.
        contact_preset: how an engine sets its joint-limit (and contact) constraints: ``"rigid"`` (each engine's
            stiffest stable setting: MuJoCo solref (2 dt, 1) and solimp 0.9999, PyBullet and DART erp 0.8, Drake
            SAP's near-rigid regularisation) or ``"default"`` (each engine's own defaults, recorded). Acts only
            on plants that keep their limits.
        options: engine options as (name, value) pairs, each named ``"<engine>_<what>"`` and declared by that
            engine (``EngineBase.options``). An option of another registered engine is ignored, so one set
            of options can serve every engine of an experiment; any other name is an error.
    """

    dt: float = 1e-3
    integrator: str = "euler"
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    max_abs_q: float = 1e4
    max_abs_qd: float = 1e4
    contact_preset: str = "rigid"
    options: tuple[tuple[str, Any], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not _is_number(self.dt) or not (math.isfinite(self.dt) and self.dt >= MIN_DT):
            raise EngineSettingsError(
                f"dt = {self.dt!r} s; the physics time step must be a finite number of seconds >= {MIN_DT:g}"
            )
        if not isinstance(self.integrator, str) or not self.integrator:
            raise EngineSettingsError(
                f"integrator = {self.integrator!r}; it must be an integrator name such as 'euler'"
            )
        gravity = tuple(self.gravity) if isinstance(self.gravity, (list, tuple, np.ndarray)) else None
        if gravity is None or len(gravity) != 3 or not all(_is_number(g) and math.isfinite(g) for g in gravity):
            raise EngineSettingsError(f"gravity = {self.gravity!r}; it must be 3 finite numbers (m/s^2)")
        object.__setattr__(self, "gravity", tuple(float(g) for g in gravity))
        for name in ("max_abs_q", "max_abs_qd"):
            value = getattr(self, name)
            if not _is_number(value) or not value > 0:
                raise EngineSettingsError(f"{name} = {value!r}; the divergence threshold must be a positive number")
        if self.contact_preset not in CONTACT_PRESETS:
            raise EngineSettingsError(
                f"contact_preset = {self.contact_preset!r}; use one of {', '.join(map(repr, CONTACT_PRESETS))}"
            )
        options = self.options
        if isinstance(options, Mapping):
            options = tuple(sorted(options.items()))
        pairs = isinstance(options, tuple) and all(
            isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str) for p in options
        )
        if not pairs:
            raise EngineSettingsError(f"options = {self.options!r}; give a mapping of option names to values")
        object.__setattr__(self, "options", options)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["options"] = dict(self.options)
        out["gravity"] = list(self.gravity)
        return out


#: The EngineSettings fields, in declaration order (valid keyword settings besides engine options).
SETTINGS_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(EngineSettings) if f.name != "options")


def settings_from(base: EngineSettings | None = None, **settings: Any) -> EngineSettings:
    """``EngineSettings`` with fields and engine options taken from keyword arguments: a keyword that is
    an ``EngineSettings`` field sets it, any other keyword becomes an engine option (checked by the engine)."""
    base = base or EngineSettings()
    direct = {k: v for k, v in settings.items() if k in SETTINGS_FIELDS}
    extra = dict(base.options)
    extra.update({k: v for k, v in settings.items() if k not in SETTINGS_FIELDS and k != "options"})
    if "options" in settings:
        extra.update(dict(settings["options"]))
    return replace(base, **direct, options=tuple(sorted(extra.items())))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class EngineOption:
    """One option an engine accepts (``EngineBase.options`` maps its name, ``"<engine>_<what>"``, to this).

    Attributes:
        default: the value used when the option is not given, or a function ``default(settings) -> value``
            of the engine's :class:`EngineSettings` (e.g. MuJoCo's solref time constant 2 dt).
        check: ``check(value) -> value`` returns the value in its canonical form (float, tuple...) or raises
            ValueError / TypeError with what would be valid (see :func:`number`, :func:`numbers`).
        doc: one line: what the option does, its unit, and when it acts.
    """

    default: Any
    check: Callable[[Any], Any]
    doc: str

    def default_for(self, settings: EngineSettings) -> Any:
        return self.default(settings) if callable(self.default) else self.default


def number(
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
    allow_none: bool = False,
) -> Callable[[Any], Any]:
    """An option check: a (finite unless a bound is infinite) number in the interval, as float (or int)."""
    left, right = "(" if low_open else "[", ")" if high_open else "]"
    kind = "an integer" if integer else "a number"
    interval = f" in {left}{low:g}, {high:g}{right}" if (math.isfinite(low) or math.isfinite(high)) else ""
    valid = f"{kind}{interval}" + (" or none" if allow_none else "")

    def check(value: Any) -> Any:
        if value is None and allow_none:
            return None
        if not _is_number(value) or (integer and float(value) != int(value)) or math.isnan(value):
            raise ValueError(f"must be {valid}")
        value = int(value) if integer else float(value)
        if value < low or value > high or (low_open and value == low) or (high_open and value == high):
            raise ValueError(f"must be {valid}")
        return value

    return check


def numbers(*lengths: int) -> Callable[[Any], tuple[float, ...]]:
    """An option check: a sequence of finite numbers whose length is one of ``lengths``, as a tuple of floats."""
    valid = " or ".join(str(n) for n in lengths)

    def check(value: Any) -> tuple[float, ...]:
        if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
            raise ValueError(f"must be a list of {valid} numbers")
        if len(value) not in lengths or not all(_is_number(v) and math.isfinite(v) for v in value):
            raise ValueError(f"must be a list of {valid} finite numbers")
        return tuple(float(v) for v in value)

    return check
