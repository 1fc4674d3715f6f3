"""The engine protocol and its template: the only seam between simxval and a physics simulator.

An engine simulates one :class:`plants.Plant` from the plant's normalised *engine URDF*
(``plant.prepared.engine_path``; fixed joints merged, geometry dropped, see ``plants.urdf``). State is in
the plant's joint order: q (n,) in rad, q' (n,) in rad/s; torques (n,) in N m.

Each engine module (``harness/engines/<name>_engine.py``) is the only place that imports its simulator. It switches
off every default that would make it disagree with the others and lists what it changed in
:attr:`EngineBase.neutralised`, so results can carry it (docs/engines.md has the measured facts).

:class:`EngineBase` is a template (dm_control's ``Physics`` is the model): it owns ``step``, ``set_state``
and ``get_state`` and keeps every rule that must hold on every simulator in one place - the torque's shape
and finiteness, the plant's joint damping recomputed before every physics step, the divergence check after
each call, the engine's settings and options, and the translation of the plant's constraints from the
declared capabilities. An engine fills in small hooks only it knows::

    _write_state(q, qd)          put (q, q') into the simulator                        (required)
    _read_state() -> (q, qd)     fresh (n,) arrays from the simulator                  (required)
    _apply_torque(tau)           joint torque (n,) N m for the next physics step only  (required)
    _physics_step()              advance one physics step of settings.dt                (required)
    version(), close()                                                                  (required)
    _hold_torque(tau, n)         an undamped interval: apply tau before each of n physics steps (default: the
                                 two hooks above; override with the simulator's own tight loop for speed)
    _joint_velocities()          q' for the damping torque (default: _read_state()[1])
    _simulator_instability()     the simulator's own divergence flag (default: none)
    _integrate_interval(tau, n)  instead of n physics steps, integrate the whole zero-order-hold interval at once
                                 (the reference's DOP853); the base keeps every check
    _add_pin_point(c)            required with CAP_PIN_POINT
    _add_couple_joints(c)        required with CAP_COUPLE_JOINTS
    mass_matrix, bias, forward_dynamics   required with CAP_AUDIT

Batches (``harness.simulate_batch``): :class:`harness.engines.stepper.BatchStepper` steps B engines of one class
in lock-step under the same rules as ``step``; ``EngineBase.batch_stepper`` may return a subclass that uses the
simulator's own batch machinery (MuJoCo: ``mujoco.batch.Batch``). The settings every engine takes and the
declaration of its options are in :mod:`harness.engines.settings`, the errors in :mod:`harness.engines.errors`;
this module re-exports them for the engine modules.
"""

from __future__ import annotations

import abc
import difflib
import math
import time
from contextlib import contextmanager
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from harness.engines.capabilities import (
    CAP_AUDIT,
    CAP_CONTACT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_JOINT_LIMITS,
    CAP_PIN_POINT,
    CAPABILITIES,
    missing_for,
)
from harness.engines.errors import (
    EngineBuildError,
    EngineError,
    EngineSettingsError,
    PhysicsError,
    UnsupportedFeatureError,
)
from harness.engines.settings import (
    MIN_DT,
    SETTINGS_FIELDS,
    EngineOption,
    EngineSettings,
    number,
    numbers,
    settings_from,
)
from harness.engines.stepper import BatchStepper

if TYPE_CHECKING:
    from plants import Plant


#: constraint capability -> (constraint class in plants.constraints, the hook that translates one)
CONSTRAINT_HOOKS: Mapping[str, tuple[str, str]] = MappingProxyType(
    {
        CAP_PIN_POINT: ("PinPoint", "_add_pin_point"),
        CAP_COUPLE_JOINTS: ("CoupleJoints", "_add_couple_joints"),
    }
)
_AUDIT_METHODS = ("mass_matrix", "bias", "forward_dynamics")
#: the template methods: an engine implements the hooks they call instead
_TEMPLATE_METHODS = ("step", "set_state", "get_state")

#: the names engine modules and ``harness.engines`` import from here (defined in settings, errors and stepper)
__all__ = [
    "CAPABILITIES",
    "CAP_AUDIT",
    "CAP_COUPLE_JOINTS",
    "CAP_INTEGRATORS",
    "CAP_JOINT_LIMITS",
    "CAP_CONTACT",
    "CAP_PIN_POINT",
    "CONSTRAINT_HOOKS",
    "MIN_DT",
    "SETTINGS_FIELDS",
    "BatchStepper",
    "Engine",
    "EngineBase",
    "EngineBuildError",
    "EngineError",
    "EngineOption",
    "EngineSettings",
    "EngineSettingsError",
    "PhysicsError",
    "UnsupportedFeatureError",
    "number",
    "numbers",
    "settings_from",
]


# ---------------------------------------------------------------------------------------------------------
# the protocol (what the harness relies on) and the template (how built-in engines implement it)


@runtime_checkable
class Engine(Protocol):
    """One simulator instance holding one plant.

    Class attributes: ``name`` (registry name), ``capabilities`` (frozenset of ``CAP_*``), ``integrators``
    (tuple of accepted ``EngineSettings.integrator`` values), ``options`` (name -> :class:`EngineOption`).

    Construction: ``Engine(plant, settings)`` loads the plant, applies ``plant.constraints`` (raising
    :class:`UnsupportedFeatureError` for any it cannot do) and sets the state to ``plant.q0, plant.qd0``.
    """

    name: ClassVar[str]
    capabilities: ClassVar[frozenset[str]]
    integrators: ClassVar[tuple[str, ...]]

    plant: "Plant"
    settings: EngineSettings

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set joint positions (n,) rad and velocities (n,) rad/s."""

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities, fresh (n,) arrays."""

    def step(self, tau: np.ndarray, n_steps: int = 1) -> None:
        """Advance n_steps physics steps holding joint torques tau (n,) N m (plus the plant's joint
        damping, -damping * q', recomputed before every step). Raises PhysicsError on divergence."""

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The engine's own M(q), (n, n) kg m^2 (capability ``audit``)."""

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The engine's own C(q, q') q' + g(q), (n,) N m, without damping (capability ``audit``)."""

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The engine's own q'' for torque tau, without damping, (n,) rad/s^2 (capability ``audit``)."""

    def settings_record(self) -> dict[str, Any]:
        """Everything that defines how this engine runs: version, settings, options, neutralised defaults."""

    def close(self) -> None:
        """Release the simulator (idempotent)."""


class _EngineMeta(abc.ABCMeta):
    """Runs :meth:`EngineBase._finish_construction` after the outermost ``__init__`` of an engine."""

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        try:
            engine = super().__call__(*args, **kwargs)
        # a TypeError: a mistake in the engine class (an abstract hook) or call; a ValueError: the harness's own
        # one-line refusal of the plant or a setting (URDFError, PlantError), already naming what is wrong
        except (EngineError, TypeError, ValueError):
            raise
        except Exception as exc:  # the simulator's own error (Drake's RuntimeError, ...): one line naming the engine
            raise EngineBuildError(_build_failure(cls, args, exc)) from exc
        try:
            engine._finish_construction()
        except EngineError:
            engine.close()
            raise
        except Exception as exc:
            engine.close()
            raise EngineBuildError(_build_failure(cls, args, exc)) from exc
        except BaseException:
            engine.close()
            raise
        return engine


def _build_failure(cls: type, args: tuple, exc: Exception) -> str:
    """One line: which engine failed to build which plant, and the simulator's own words."""
    plant = getattr(args[0], "name", None) if args else None
    what = f" plant {plant!r}" if plant else " the plant"
    words = " ".join(str(exc).split()) or "(no message)"
    return f"engine {getattr(cls, 'name', cls.__qualname__)!r} could not build{what}: {type(exc).__name__}: {words}"


class EngineBase(metaclass=_EngineMeta):
    """The engine template. Subclasses declare the class attributes, load the plant in ``__init__`` (after
    ``super().__init__``) and implement the hooks listed in the module docstring; docs/howto-engine.md walks
    through one.

    Construction (the base's part): the settings and options are checked (:class:`EngineSettingsError`),
    the integrator and every plant constraint must be declared (:class:`UnsupportedFeatureError`, before the
    simulator loads anything); after the engine's ``__init__`` the base translates the plant's constraints
    through the capability hooks (unless the engine called :meth:`_translate_constraints` itself, at the
    moment its simulator needs) and sets the state to ``plant.q0, plant.qd0``.
    """

    name: ClassVar[str] = ""
    capabilities: ClassVar[frozenset[str]] = frozenset()
    integrators: ClassVar[tuple[str, ...]] = ("euler",)
    #: the options this engine accepts: name ("<engine>_<what>") -> EngineOption
    options: ClassVar[Mapping[str, EngineOption]] = MappingProxyType({})
    _reports_instability: ClassVar[bool] = False  # set by __init_subclass__: _simulator_instability overridden
    _integrates_interval: bool = False  # set by __init_subclass__ (_integrate_interval overridden), or per instance

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        where = f"engine class {cls.__qualname__}"
        for method in _TEMPLATE_METHODS:
            if method in cls.__dict__:
                raise TypeError(
                    f"{where} overrides {method}(), which EngineBase owns (torque, damping and state "
                    f"checks); "
                    "implement the hooks instead (_write_state, _read_state, _apply_torque, _physics_step)"
                )
        if not isinstance(cls.capabilities, frozenset) or not cls.capabilities <= CAPABILITIES:
            raise TypeError(
                f"{where}: capabilities = {cls.capabilities!r} must be a frozenset of {sorted(CAPABILITIES)}"
            )
        integrators = cls.integrators
        if not isinstance(integrators, tuple) or not integrators or not all(isinstance(i, str) for i in integrators):
            raise TypeError(f"{where}: integrators = {cls.integrators!r} must be a non-empty tuple of names")
        if (CAP_INTEGRATORS in cls.capabilities) != (len(cls.integrators) > 1):
            raise TypeError(
                f"{where}: declare capability {CAP_INTEGRATORS!r} exactly when it offers more than one "
                f"integrator (integrators = {cls.integrators})"
            )
        for capability, (constraint, hook) in CONSTRAINT_HOOKS.items():
            if capability in cls.capabilities and getattr(cls, hook) is getattr(EngineBase, hook):
                raise TypeError(
                    f"{where} declares capability {capability!r} but does not implement "
                    f"{hook}(constraint), "
                    f"which translates a plants.{constraint}"
                )
        if CAP_AUDIT in cls.capabilities:
            missing = [m for m in _AUDIT_METHODS if getattr(cls, m) is getattr(EngineBase, m)]
            if missing:
                raise TypeError(
                    f"{where} declares capability {CAP_AUDIT!r} but does not implement {', '.join(missing)}"
                )
        if "options" in cls.__dict__:
            options = cls.options
            if not isinstance(options, Mapping) or not all(isinstance(o, EngineOption) for o in options.values()):
                raise TypeError(f"{where}: options must map option names to EngineOption")
            wrong = [o for o in cls.options if not (cls.name and o.startswith(f"{cls.name}_"))]
            if wrong:
                raise TypeError(f"{where}: option(s) {', '.join(wrong)} must be named '{cls.name or '<name>'}_<what>'")
            cls.options = MappingProxyType(dict(cls.options))
        cls._reports_instability = cls._simulator_instability is not EngineBase._simulator_instability
        cls._integrates_interval = cls._integrate_interval is not EngineBase._integrate_interval

    def __init__(self, plant: "Plant", settings: EngineSettings | None = None):
        self.plant = plant
        settings = EngineSettings() if settings is None else settings
        if not isinstance(settings, EngineSettings):
            raise EngineSettingsError(
                f"engine {self.name!r}: settings must be an EngineSettings, got {type(settings).__name__}"
            )
        self.settings = settings
        if settings.integrator not in self.integrators:
            raise UnsupportedFeatureError(
                f"engine {self.name!r} has no integrator {settings.integrator!r}; "
                f"it offers {', '.join(self.integrators)}"
            )
        missing = missing_for(plant, self.capabilities)
        if missing:
            raise UnsupportedFeatureError(f"engine {self.name!r} {missing}")
        #: every option this engine declares, with the value in use (defaults included)
        self.option_values: Mapping[str, Any] = MappingProxyType(self.resolve_options(settings))
        self._constraint_hooks = self._hooks_for(plant.constraints)
        self._constraints_translated = not plant.constraints
        self.n = plant.n
        self._shape = (plant.n,)
        self._damping = plant.damping.copy()
        self._has_damping = bool(np.any(self._damping))
        #: the state read after the last step, handed out once by get_state (None: read the simulator)
        self._state_after_step: tuple[np.ndarray, np.ndarray] | None = None
        #: human-readable list of every engine default switched off or changed
        self.neutralised: list[str] = []

    # -- options
    @classmethod
    def resolve_options(cls, settings: EngineSettings) -> dict[str, Any]:
        """This engine's options from ``settings.options``, checked, with defaults for those not given.

        An option named after another registered engine (its name and ``_``) is left to that engine; any
        other unknown name, or a value the option's check refuses, raises :class:`EngineSettingsError`
        naming the engine, the key and the valid keys.
        """
        given = dict(settings.options)
        resolved: dict[str, Any] = {}
        for key, option in cls.options.items():
            value = given.pop(key) if key in given else option.default_for(settings)
            try:
                resolved[key] = option.check(value)
            except (TypeError, ValueError) as exc:
                raise EngineSettingsError(f"engine {cls.name!r}: {key} = {value!r} {exc} ({option.doc})") from None
        unknown = [key for key in given if not _belongs_to_another_engine(key, cls.name)]
        if unknown:
            valid = [*SETTINGS_FIELDS, *cls.options]
            close = difflib.get_close_matches(unknown[0], valid, n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise EngineSettingsError(
                f"engine {cls.name!r}: unknown setting {unknown[0]!r}{hint}; valid settings: {', '.join(valid)} "
                "(options of other engines, named '<engine>_<what>', are ignored)"
            )
        return resolved

    # -- constraints
    def _hooks_for(self, constraints: Sequence[Any]) -> list[tuple[Any, Callable[[Any], None]]]:
        """(constraint, hook) for each of the plant's constraints; UnsupportedFeatureError naming the engine and
        the constraint for one whose capability this engine does not declare."""
        if not constraints:
            return []
        import plants.constraints as spec

        out = []
        for constraint in constraints:
            for capability, (kind, hook) in CONSTRAINT_HOOKS.items():
                if isinstance(constraint, getattr(spec, kind)):
                    if capability not in self.capabilities:
                        raise UnsupportedFeatureError(
                            f"engine {self.name!r} cannot enforce constraint {constraint!r} "
                            f"(it lacks capability {capability!r})"
                        )
                    out.append((constraint, getattr(self, hook)))
                    break
            else:
                raise UnsupportedFeatureError(
                    f"engine {self.name!r} cannot enforce constraint {constraint!r} (no capability covers it)"
                )
        return out

    def _translate_constraints(self) -> None:
        """Hand each of the plant's constraints to its capability's hook. Called by the base after
        ``__init__``, or earlier by an engine whose simulator needs its constraints at a set moment (MuJoCo:
        before compiling the model); only once."""
        if self._constraints_translated and self.plant.constraints:
            raise EngineError(f"engine {self.name!r}: constraints translated twice")
        self._constraints_translated = True
        for constraint, hook in self._constraint_hooks:
            hook(constraint)

    def _add_pin_point(self, constraint) -> None:
        """Enforce a ``plants.PinPoint`` (required with CAP_PIN_POINT)."""
        raise UnsupportedFeatureError(f"engine {self.name!r} cannot pin a point ({constraint!r})")

    def _add_couple_joints(self, constraint) -> None:
        """Enforce a ``plants.CoupleJoints`` (required with CAP_COUPLE_JOINTS)."""
        raise UnsupportedFeatureError(f"engine {self.name!r} cannot couple joints ({constraint!r})")

    def _finish_construction(self) -> None:
        if not self._constraints_translated:
            self._translate_constraints()
        self.set_state(self.plant.q0, self.plant.qd0)

    # -- the template
    def step(self, tau, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps holding joint torques tau (n,) N m, plus the plant's joint
        damping -damping * q' recomputed before every physics step.

        Raises ValueError for a wrong shape or n_steps < 1, PhysicsError for a non-finite torque (MuJoCo
        would reset, PyBullet poison its state and DART drop the torque, each silently) and for a non-finite
        or runaway state, or one the simulator flags, after the call.
        """
        tau = self._torque(tau)
        if not n_steps >= 1:
            raise ValueError(f"engine {self.name!r}: n_steps = {n_steps!r}; it must be a whole number >= 1")
        try:
            if self._integrates_interval:  # the whole zero-order-hold interval at once (the reference's DOP853)
                self._integrate_interval(tau, n_steps)
            else:
                apply, physics_step = self._apply_torque, self._physics_step
                if self._has_damping:
                    damping, velocities = self._damping, self._joint_velocities
                    for _ in range(n_steps):
                        apply(tau - damping * velocities())  # the damping torque, recomputed before every step
                        physics_step()
                else:
                    self._hold_torque(tau, n_steps)
            if self._reports_instability:
                flagged = self._simulator_instability()
                if flagged:
                    raise PhysicsError(f"engine {self.name!r} {flagged}")
        except BaseException:
            self._state_after_step = None  # never hand out the state from before a failed step
            raise
        state = self._state_after_step = self._read_state()
        self._check_state(*state)

    def set_state(self, q, qd) -> None:
        """Set joint positions (n,) rad and velocities (n,) rad/s (finite)."""
        q = self._vector(q, self.n, "q")
        qd = self._vector(qd, self.n, "qd")
        finite = math.isfinite(sum(q.tolist()) + sum(qd.tolist()))  # any NaN or inf makes the sum non-finite
        finite = finite or bool(np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))  # (or an overflow: look closer)
        if not finite:
            raise ValueError(
                f"engine {self.name!r}: set_state needs finite values, got q = {q.tolist()}, qd = {qd.tolist()}"
            )
        self._state_after_step = None
        self._write_state(q, qd)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (n,) rad and velocities (n,) rad/s, fresh arrays."""
        state = self._state_after_step
        if state is None:
            return self._read_state()
        # step() already read the state to check it: hand those arrays out once instead of reading again
        self._state_after_step = None
        return state

    # -- hooks
    @abc.abstractmethod
    def _write_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Put q (n,) rad and q' (n,) rad/s (checked float arrays; copy them to keep them) into the simulator."""

    @abc.abstractmethod
    def _read_state(self) -> tuple[np.ndarray, np.ndarray]:
        """q (n,) rad and q' (n,) rad/s from the simulator, as fresh arrays the caller may keep."""

    @abc.abstractmethod
    def _apply_torque(self, tau: np.ndarray) -> None:
        """Make joint torque tau (n,) N m (plant joint order, damping included) act during the next physics step."""

    @abc.abstractmethod
    def _physics_step(self) -> None:
        """Advance the simulation by one physics step of ``settings.dt`` seconds."""

    def _joint_velocities(self) -> np.ndarray:
        """q' (n,) rad/s for the damping torque (read before every physics step of a damped plant)."""
        return self._read_state()[1]

    def _hold_torque(self, tau: np.ndarray, n_steps: int) -> None:
        """Apply tau (checked, (n,) N m; the plant is undamped) before each of ``n_steps`` physics steps.

        The default calls the two hooks; an engine may override it with its simulator's own tight loop (it is
        the inner loop of every closed-loop tick). It must not check or change anything: ``step`` does."""
        apply, physics_step = self._apply_torque, self._physics_step
        for _ in range(n_steps):
            apply(tau)
            physics_step()

    def _integrate_interval(self, tau: np.ndarray, n_steps: int) -> None:
        """Hold ``tau`` (checked, (n,) N m, damping NOT included) for ``n_steps * settings.dt`` seconds in one go.

        Only for an engine that integrates the zero-order-hold interval as a whole (the reference's DOP853,
        whose damping is continuous inside its ODE); ``step`` uses it instead of the physics-step loop when
        ``self._integrates_interval`` is true (set by ``__init_subclass__`` when this is overridden; an engine
        may set it per instance). The base still checks the torque before and the state after."""
        raise NotImplementedError(f"engine {self.name!r} does not integrate whole intervals")

    def _simulator_instability(self) -> str | None:
        """The simulator's own divergence warning raised during the last interval, as a message completing
        "engine 'name' ...", or None (checked after every step call, before the state)."""
        return None

    def contact_report(self) -> dict[str, Any] | None:
        """After a step: its contact and limit forces from the engine's own API (see engines.contact_log), or None."""
        return None

    # -- audit (required with CAP_AUDIT)
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The engine's own M(q), (n, n) kg m^2."""
        self.require(CAP_AUDIT, "mass_matrix")
        raise NotImplementedError

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The engine's own C(q, q') q' + g(q), (n,) N m, without damping."""
        self.require(CAP_AUDIT, "bias")
        raise NotImplementedError

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The engine's own q'' (n,) rad/s^2 for torque tau, without damping."""
        self.require(CAP_AUDIT, "forward_dynamics")
        raise NotImplementedError

    # -- helpers for engines
    def require(self, capability: str, what: str = "") -> None:
        """Raise UnsupportedFeatureError unless this engine declares ``capability``."""
        if capability not in self.capabilities:
            raise UnsupportedFeatureError(
                f"engine {self.name!r} does not support {what or capability} (capability {capability!r})"
            )

    def _check_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        # the common case: hypot (the Euclidean norm, in C, from Python floats) bounds every |x| and is NaN or inf
        # for any NaN or inf (then the comparison fails); one call per vector costs less than numpy reductions
        # (~1-2 us each on tiny arrays) or max/min/sum builtins; anything else gets the exact check below
        max_q, max_qd = self.settings.max_abs_q, self.settings.max_abs_qd
        if math.hypot(*q.tolist()) <= max_q and math.hypot(*qd.tolist()) <= max_qd:
            return
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise PhysicsError(f"engine {self.name!r}: non-finite state q={q}, qd={qd}")
        if np.max(np.abs(q)) > max_q or np.max(np.abs(qd)) > max_qd:  # else: within the bounds, joint by joint
            raise PhysicsError(
                f"engine {self.name!r}: runaway state (|q| max {np.max(np.abs(q)):.3g} rad, "
                f"|qd| max {np.max(np.abs(qd)):.3g} rad/s)"
            )

    def _torque(self, tau) -> np.ndarray:
        """tau as a float (n,) array; ValueError for a wrong shape, PhysicsError for a non-finite value."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != self._shape:
            raise ValueError(f"engine {self.name!r}: tau has shape {tau.shape}; expected ({self.n},)")
        # any NaN or inf makes the sum non-finite (and so may an overflow of huge finite values: look closer)
        if not math.isfinite(sum(tau.tolist())) and not np.all(np.isfinite(tau)):
            raise PhysicsError(f"engine {self.name!r}: non-finite torque {tau.tolist()}")
        return tau

    @contextmanager
    def _state_kept(self):
        """Restore (q, q') afterwards: the audit queries must not move a running simulation."""
        q, qd = self._read_state()
        try:
            yield
        finally:
            self._write_state(q, qd)

    @staticmethod
    def _vector(values, n: int, what: str) -> np.ndarray:
        from plants.validate import joint_vector

        return joint_vector(values, n, what)

    @classmethod
    def batch_stepper(cls, engines: Sequence["EngineBase"], threads: int = 1) -> BatchStepper:
        """A :class:`BatchStepper` for engines of this class (their states as they are now). ``threads``: threads
        the simulator's own batch machinery may use (the default stepper ignores it)."""
        return BatchStepper(engines, threads)

    def raw_loop(self, steps: int) -> float:
        """Seconds for ``steps`` iterations of: apply a torque, step, read (q, q') through the simulator's
        native API with nothing else (the benchmark baseline). Engines override it."""
        zero = np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(steps):
            self._apply_torque(zero)
            self._physics_step()
            self._read_state()
        return time.perf_counter() - start

    # -- records
    def settings_record(self) -> dict[str, Any]:
        """engine, version, settings (with ``options``: every option this engine declares, defaults included,
        and ``ignored_options``: those given for other engines), neutralised_defaults."""
        settings = self.settings.to_dict()
        given = settings.pop("options")
        settings["options"] = {key: (list(v) if isinstance(v, tuple) else v) for key, v in self.option_values.items()}
        ignored = {key: v for key, v in given.items() if key not in self.option_values}
        if ignored:
            settings["ignored_options"] = ignored
        return {
            "engine": self.name,
            "version": self.version(),
            "settings": settings,
            "neutralised_defaults": list(self.neutralised),
        }

    @classmethod
    @abc.abstractmethod
    def version(cls) -> str:
        """The simulator's version string."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the simulator (idempotent)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _belongs_to_another_engine(key: str, own: str) -> bool:
    """Whether option ``key`` is named after a registered engine other than ``own`` (the longest registered
    name that prefixes it wins, so 'dart_x_gain' belongs to an engine 'dart_x', not to 'dart')."""
    from harness.engines.registry import ENGINES

    owners = [name for name in ENGINES.names() if key.startswith(f"{name}_")]
    return bool(owners) and max(owners, key=len) != own
