"""The engine protocol: the only seam between simxval and a physics simulator.

An engine simulates one :class:`plants.Plant` from the plant's normalised *engine URDF*
(``plant.prepared.engine_path``; fixed joints merged, geometry dropped, see ``plants.urdf``). State is in
the plant's joint order: q (n,) in rad, q' (n,) in rad/s; torques (n,) in N m.

Each engine module (``harness/engines/<name>.py``) is the only place that imports its simulator. It switches
off every default that would make it disagree with the others and lists what it changed in
:attr:`Engine.settings_record`, so results can carry it.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from plants import Plant


class EngineError(RuntimeError):
    """An engine could not load or simulate a plant."""


class UnsupportedFeatureError(EngineError):
    """An engine was asked for a capability it does not have."""


class PhysicsError(EngineError):
    """The simulation diverged: non-finite or runaway state, or the engine itself flagged instability."""


#: Capability names an engine may declare.
CAP_AUDIT = "audit"  # mass_matrix / bias / forward_dynamics of the engine's own model
CAP_PIN_POINT = "pin_point"  # plants.PinPoint constraints
CAP_COUPLE_JOINTS = "couple_joints"  # plants.CoupleJoints constraints
CAP_INTEGRATORS = "integrators"  # more than one integrator (see Engine.integrators)


@dataclass(frozen=True)
class EngineSettings:
    """Settings every engine takes. Engine-specific options go into ``options``.

    Attributes:
        dt: physics time step in s.
        integrator: ``"euler"`` (semi-implicit Euler, every engine) or an engine-specific name listed in
            ``Engine.integrators`` (MuJoCo: ``"implicitfast"``, ``"rk4"``).
        gravity: (3,) in m/s^2, world frame.
        max_abs_q, max_abs_qd: divergence thresholds (rad, rad/s): a state beyond them raises PhysicsError.
        options: engine-specific settings (for example constraint stabilisation), recorded as given.
    """

    dt: float = 1e-3
    integrator: str = "euler"
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    max_abs_q: float = 1e4
    max_abs_qd: float = 1e4
    options: tuple[tuple[str, Any], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, (int, float)) and np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt = {self.dt!r} s; the physics time step must be a positive number of seconds")

    def option(self, key: str, default: Any = None) -> Any:
        return dict(self.options).get(key, default)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["options"] = dict(self.options)
        out["gravity"] = list(self.gravity)
        return out


@runtime_checkable
class Engine(Protocol):
    """One simulator instance holding one plant.

    Class attributes: ``name`` (registry name), ``capabilities`` (frozenset of ``CAP_*``), ``integrators``
    (tuple of accepted ``EngineSettings.integrator`` values).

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
        """Everything that defines how this engine runs: version, settings, neutralised defaults."""

    def close(self) -> None:
        """Release the simulator (idempotent)."""


class EngineBase:
    """Shared plumbing for engine implementations: settings checks, capability checks, state guards."""

    name: ClassVar[str] = ""
    capabilities: ClassVar[frozenset[str]] = frozenset()
    integrators: ClassVar[tuple[str, ...]] = ("euler",)

    def __init__(self, plant: "Plant", settings: EngineSettings | None = None):
        self.plant = plant
        self.settings = settings or EngineSettings()
        if self.settings.integrator not in self.integrators:
            raise UnsupportedFeatureError(
                f"engine {self.name!r} has no integrator {self.settings.integrator!r}; "
                f"it offers {', '.join(self.integrators)}"
            )
        self.n = plant.n
        self._damping = plant.damping.copy()
        self._has_damping = bool(np.any(self._damping))
        #: human-readable list of every engine default switched off or changed
        self.neutralised: list[str] = []

    def require(self, capability: str, what: str = "") -> None:
        """Raise UnsupportedFeatureError unless this engine declares ``capability``."""
        if capability not in self.capabilities:
            raise UnsupportedFeatureError(
                f"engine {self.name!r} does not support {what or capability} (capability {capability!r})"
            )

    def _check_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        # the common case in ~0.5 us for small n (numpy reductions cost ~1 us each on tiny arrays);
        # the sum catches NaN and inf, which max/min comparisons can miss
        ql, qdl = q.tolist(), qd.tolist()
        if (
            math.isfinite(sum(ql) + sum(qdl))
            and max(ql) <= self.settings.max_abs_q and -min(ql) <= self.settings.max_abs_q
            and max(qdl) <= self.settings.max_abs_qd and -min(qdl) <= self.settings.max_abs_qd
        ):
            return
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise PhysicsError(f"engine {self.name!r}: non-finite state q={q}, qd={qd}")
        if np.max(np.abs(q)) > self.settings.max_abs_q or np.max(np.abs(qd)) > self.settings.max_abs_qd:
            raise PhysicsError(
                f"engine {self.name!r}: runaway state (|q| max {np.max(np.abs(q)):.3g} rad, "
                f"|qd| max {np.max(np.abs(qd)):.3g} rad/s)"
            )

    def _translate_constraints(self) -> None:
        """Hand each of the plant's constraints to the engine's ``_add_<ConstraintType>`` method;
        UnsupportedFeatureError naming the engine and the constraint if there is none."""
        for constraint in self.plant.constraints:
            translate = getattr(self, f"_add_{type(constraint).__name__}", None)
            if translate is None:
                raise UnsupportedFeatureError(f"engine {self.name!r} cannot enforce constraint {constraint!r}")
            translate(constraint)

    def _torque(self, tau) -> np.ndarray:
        """tau as a float (n,) array; ValueError for a wrong shape, PhysicsError for a non-finite value
        (MuJoCo would reset, PyBullet poison its state and DART drop the torque, each silently)."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.n,):
            raise ValueError(f"engine {self.name!r}: tau has shape {tau.shape}; expected ({self.n},)")
        if not math.isfinite(sum(tau.tolist())):  # any NaN or inf makes the sum non-finite
            raise PhysicsError(f"engine {self.name!r}: non-finite torque {tau.tolist()}")
        return tau

    @contextmanager
    def _state_kept(self):
        """Restore (q, q') afterwards: the audit queries must not move a running simulation."""
        q, qd = self.get_state()
        try:
            yield
        finally:
            self.set_state(q, qd)

    def raw_loop(self, steps: int) -> float:
        """Seconds for ``steps`` iterations of: apply a torque, step, read (q, q') through the simulator's
        native API with nothing else (the benchmark baseline). Engines override it."""
        zero = np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(steps):
            self.step(zero)
            self.get_state()
        return time.perf_counter() - start

    @staticmethod
    def _vector(values, n: int, what: str) -> np.ndarray:
        arr = np.asarray(values, dtype=float)
        if arr.shape != (n,):
            raise ValueError(f"{what} must have shape ({n},), got {arr.shape}")
        return arr

    def settings_record(self) -> dict[str, Any]:
        return {
            "engine": self.name,
            "version": self.version(),
            "settings": self.settings.to_dict(),
            "neutralised_defaults": list(self.neutralised),
        }

    @classmethod
    def version(cls) -> str:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:  # pragma: no cover - overridden
        pass
