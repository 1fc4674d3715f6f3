"""Typed case specs: what one run is, hashed for its id, and turned into ``simulate()`` arguments in one place.

An experiment file (``harness.spec.experiment``) expands into :class:`CaseSpec` values; every later stage (the
runner, the executors, the store, the report, the convergence study) reads their fields. A case's id is a hash
of :meth:`CaseSpec.to_dict`, which is also what ``case.json`` stores, so a stored case can be read back with
:meth:`CaseSpec.from_dict` and rerun exactly.

>>> spec = CaseSpec.from_dict(stored["spec"])       # doctest: +SKIP
>>> trajectory = spec.run(plant)                     # doctest: +SKIP
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from harness.spec.defaults import SCENARIO_DEFAULTS
from harness.spec.identity import ID_SCHEME, digest, rounded

__all__ = [
    "ID_SCHEME",
    "CaseSpec",
    "ControllerSpec",
    "ScenarioSpec",
    "digest",
    "rounded",
    "split_noise_free_duplicates",
]

if TYPE_CHECKING:
    from controllers import Controller
    from harness.sim.loop import Trajectory
    from harness.verdict.metrics import Tracking
    from plants import Plant


def _tuple(values) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def _optional_float(value) -> float | None:
    return None if value is None else float(value)


@dataclass(frozen=True)
class ScenarioSpec:
    """The plant, initial state, reference and loop settings of a case.

    Attributes:
        name: the scenario's name in its experiment file.
        plant: the plant's name (a registered plant, or ``"<stem> (urdf)"`` for a file named by path).
        urdf: the URDF path a scenario named, or None for a registered plant.
        plant_digest: hash of everything that defines the plant's dynamics (``harness.spec.identity.plant_digest``).
        q0, target: (n,) rad, already projected onto the plant's constraints; qd0: (n,) rad/s, () for rest.
        duration, dt, control_dt: s.
        torque_limits: ``"none"``, ``"plant"`` or (n,) N m, applied by the harness.
        noise_std, quantization: sensor noise std and resolution, rad.
        engine_settings: ``EngineSettings`` fields and engine options, shared by every engine of the case.
        tracking_error (rad), tracking_time (s): the tracking verdict's band and deadline
            (``harness.verdict.metrics.Tracking``); None means the default (1e-3 rad; 80 % of the duration). Left out of
            :meth:`to_dict` when None, so the ids of cases written before these keys existed do not change.
        log_every: keep every N-th control tick of the trajectory (and the last); 1 (every tick) is left out of
            :meth:`to_dict`, for the same reason.
        declared_q0, declared_target: the q0 and target the experiment declared, where projecting them onto the
            plant's constraints changed them (else empty): the ids hash these, never the projection's last bits.
        plant_source: how to rebuild the plant (``harness.spec.identity.plant_source``): ``{"registered": name}`` or
            the URDF's absolute path and the options it was loaded with; not part of the ids (a path is not the
            model: ``plant_digest`` is). :meth:`build_plant` rebuilds it and checks the digest.
    """

    name: str
    plant: str
    urdf: str | None
    plant_digest: str
    q0: tuple[float, ...]
    target: tuple[float, ...]
    duration: float
    dt: float
    control_dt: float
    torque_limits: str | tuple[float, ...] = SCENARIO_DEFAULTS.torque_limits
    noise_std: float = SCENARIO_DEFAULTS.noise_std
    quantization: float = SCENARIO_DEFAULTS.quantization
    engine_settings: Mapping[str, Any] = field(default_factory=dict)
    qd0: tuple[float, ...] = ()
    tracking_error: float | None = None
    tracking_time: float | None = None
    log_every: int = SCENARIO_DEFAULTS.log_every
    declared_q0: tuple[float, ...] = ()
    declared_target: tuple[float, ...] = ()
    plant_source: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        limits = self.torque_limits if isinstance(self.torque_limits, str) else list(self.torque_limits)
        out = {
            "name": self.name,
            "plant": self.plant,
            "urdf": self.urdf,
            "plant_digest": self.plant_digest,
            "q0": list(self.q0),
            "target": list(self.target),
            "duration": self.duration,
            "dt": self.dt,
            "control_dt": self.control_dt,
            "torque_limits": limits,
            "noise_std": self.noise_std,
            "quantization": self.quantization,
            "engine_settings": dict(self.engine_settings),
        }
        if any(self.qd0):  # at rest it is left out, so the ids of cases from rest never change
            out["qd0"] = list(self.qd0)
        tracking = {k: v for k, v in (("error", self.tracking_error), ("time", self.tracking_time)) if v is not None}
        if tracking:  # at the defaults it is left out, for the same reason
            out["tracking"] = tracking
        if self.log_every != SCENARIO_DEFAULTS.log_every:
            out["log_every"] = self.log_every
        declared = {k: list(v) for k, v in (("q0", self.declared_q0), ("target", self.declared_target)) if v}
        if declared:
            out["declared"] = declared
        if self.plant_source:
            out["plant_source"] = dict(self.plant_source)
        return out

    def identity_dict(self) -> dict[str, Any]:
        """:meth:`to_dict` as the ids hash it: the declared q0 and target in place of their projections."""
        out = self.to_dict()
        out.update(out.pop("declared", {}))
        out.pop("plant_source", None)
        return out

    def build_plant(self, imports: tuple[str, ...] = ()) -> "Plant":
        """The plant of this case, rebuilt from :attr:`plant_source` (after importing the user modules ``imports``
        that register it); ValueError (one line) if it cannot be, or if it is no longer the model the case ran
        (its URDF or options changed: the digest differs)."""
        import plants
        from harness.spec.identity import plant_digest

        source = dict(self.plant_source) or {"registered": self.plant}
        if imports:
            from harness.plugins import import_user_modules

            import_user_modules(list(imports))
        try:
            if "registered" in source:
                plant = plants.get(source["registered"])
            else:
                plant = plants.Plant.from_source(source)
        except (plants.PlantError, plants.URDFError, OSError) as exc:
            raise ValueError(f"plant {self.plant!r} of scenario {self.name!r} cannot be rebuilt: {exc}") from None
        now = plant_digest(plant)
        if self.plant_digest and now != self.plant_digest:
            raise ValueError(
                f"plant {self.plant!r} of scenario {self.name!r} is not the model this case ran (digest "
                f"{self.plant_digest}, now {now}): its URDF or options changed since"
            )
        return plant

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ScenarioSpec":
        limits = data.get("torque_limits", SCENARIO_DEFAULTS.torque_limits)
        tracking = data.get("tracking") or {}
        return cls(
            name=data["name"],
            plant=data["plant"],
            urdf=data.get("urdf"),
            plant_digest=data.get("plant_digest", ""),
            q0=_tuple(data["q0"]),
            target=_tuple(data["target"]),
            duration=float(data["duration"]),
            dt=float(data["dt"]),
            control_dt=float(data["control_dt"]),
            torque_limits="none" if limits is None else (limits if isinstance(limits, str) else _tuple(limits)),
            noise_std=float(data.get("noise_std", SCENARIO_DEFAULTS.noise_std)),
            quantization=float(data.get("quantization", SCENARIO_DEFAULTS.quantization)),
            engine_settings=dict(data.get("engine_settings") or {}),
            qd0=_tuple(data.get("qd0") or ()),
            tracking_error=_optional_float(tracking.get("error")),
            tracking_time=_optional_float(tracking.get("time")),
            log_every=int(data.get("log_every", SCENARIO_DEFAULTS.log_every)),
            declared_q0=_tuple((data.get("declared") or {}).get("q0") or ()),
            declared_target=_tuple((data.get("declared") or {}).get("target") or ()),
            plant_source=dict(data.get("plant_source") or {}),
        )

    @property
    def tracking(self) -> "Tracking":
        """The tracking verdict's tolerances (``harness.verdict.metrics.Tracking``)."""
        from harness.verdict.metrics import TRACKING_ERROR, Tracking

        return Tracking(
            error=TRACKING_ERROR if self.tracking_error is None else self.tracking_error, time=self.tracking_time
        )

    @property
    def simulate_limits(self) -> str | tuple[float, ...] | None:
        """``torque_limits`` as ``simulate()`` takes it (None for "none")."""
        return None if self.torque_limits == "none" else self.torque_limits


@dataclass(frozen=True)
class ControllerSpec:
    """A controller of a case: its label in the experiment, registry type and resolved parameters.

    ``params`` are what ``controllers.make_controller(type, **params)`` receives (``gamma_fraction``,
    ``gamma_shape``, ``gamma = "best"`` and ``u0 = "gravity"`` already resolved); ``grid_point`` the experiment-grid
    values that picked this case (for labels); ``model_knowledge`` parameter -> how the model gave it, for every
    parameter the experiment computed from the plant's reference model (e.g. ``u0`` from g(q0)): what a model-free
    controller was told. Empty (and then left out of :meth:`to_dict`) when none was. ``declared``: the parameters
    as the experiment gave them (``gamma_fraction = 0.5``, ``u0 = "gravity"``) where resolving changed them, else
    empty; the ids hash these, so a gain computed from an eigenvalue never makes an id depend on the CPU.
    """

    label: str
    type: str
    params: Mapping[str, Any] = field(default_factory=dict)
    grid_point: Mapping[str, Any] = field(default_factory=dict)
    model_knowledge: Mapping[str, str] = field(default_factory=dict)
    declared: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {"label": self.label, "type": self.type, "params": dict(self.params), "grid_point": dict(self.grid_point)}
        if self.model_knowledge:
            out["model_knowledge"] = dict(self.model_knowledge)
        if self.declared:
            out["declared"] = dict(self.declared)
        return out

    def identity_dict(self) -> dict[str, Any]:
        """:meth:`to_dict` as the ids hash it: the declared parameters in place of the resolved ones (which, and
        the model knowledge that describes them, follow from the declared ones, the plant and :data:`ID_SCHEME`)."""
        out = self.to_dict()
        out.pop("model_knowledge", None)
        if "declared" in out:
            out["params"] = out.pop("declared")
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ControllerSpec":
        return cls(
            label=data["label"],
            type=data["type"],
            params=dict(data.get("params") or {}),
            grid_point=dict(data.get("grid_point") or {}),
            model_knowledge=dict(data.get("model_knowledge") or {}),
            declared=dict(data.get("declared") or {}),
        )

    def build(self) -> "Controller":
        import controllers

        return controllers.make_controller(self.type, **self.params)

    @property
    def variant(self) -> str:
        """The label and grid point, e.g. ``"model_free gamma_fraction=0.5"``."""
        return self.label + "".join(f" {k}={v}" for k, v in sorted(self.grid_point.items()))


@dataclass(frozen=True)
class CaseSpec:
    """One run: experiment, scenario, controller, noise seed and engine.

    ``case_id`` hashes the declared spec (:meth:`identity_dict`); ``group_id`` hashes it without the engine, so the
    cases of a group differ only in the engine and are what a cross-engine verdict compares. Both are the same on
    every machine: they hash what the experiment declared, never a float derived from the model (whose last bits
    depend on the BLAS kernel), plus :data:`ID_SCHEME`.
    """

    experiment: str
    scenario: ScenarioSpec
    controller: ControllerSpec
    seed: int
    engine: str

    # -- identity
    def to_dict(self) -> dict[str, Any]:
        """The JSON form stored in ``case.json`` (the exact resolved values the run used, and the declared ones)."""
        return {**self._group_dict(), "engine": self.engine}

    def _group_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "scenario": self.scenario.to_dict(),
            "controller": self.controller.to_dict(),
            "seed": self.seed,
        }

    def identity_dict(self) -> dict[str, Any]:
        """What :attr:`case_id` hashes: the declared form of :meth:`to_dict` and the id scheme."""
        return {**self._group_identity(), "engine": self.engine}

    def _group_identity(self) -> dict[str, Any]:
        return {
            "id_scheme": ID_SCHEME,
            "experiment": self.experiment,
            "scenario": self.scenario.identity_dict(),
            "controller": self.controller.identity_dict(),
            "seed": self.seed,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "CaseSpec":
        return cls(
            experiment=data["experiment"],
            scenario=ScenarioSpec.from_dict(data["scenario"]),
            controller=ControllerSpec.from_dict(data["controller"]),
            seed=int(data["seed"]),
            engine=data["engine"],
        )

    @functools.cached_property
    def case_id(self) -> str:
        return digest(self.identity_dict())

    @functools.cached_property
    def group_id(self) -> str:
        return digest(self._group_identity())

    def legacy_ids(self, legacy_plant_digest: str) -> tuple[str, str]:
        """(case id, group id) of id scheme 1 (0.1: a hash of the exact resolved spec, and so of the machine's last
        bits), given the plant digest of that scheme (``harness.spec.identity.legacy_plant_digest``): how a folder
        written then names this case (``RunFolder.adopt_cases``)."""
        group = self._group_dict()
        for key in ("declared", "plant_source"):  # keys scheme 1 did not have
            group["scenario"].pop(key, None)
        group["controller"].pop("declared", None)
        group["scenario"]["plant_digest"] = legacy_plant_digest
        return digest({**group, "engine": self.engine}), digest(group)

    @property
    def spec(self) -> dict[str, Any]:
        """``to_dict()`` (the stored form)."""
        return self.to_dict()

    @property
    def label(self) -> str:
        """``scenario/controller grid`` without the engine, e.g. ``"fig1/model_free gamma_fraction=0.5"``."""
        return f"{self.scenario.name}/{self.controller.variant}"

    def with_engine(self, engine: str) -> "CaseSpec":
        return replace(self, engine=engine)

    # -- running
    def simulate_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``harness.simulate`` for this case (all but plant, engine, controller)."""
        import numpy as np

        s = self.scenario
        return {
            "q_ref": np.array(s.target),
            "duration": s.duration,
            "dt": s.dt,
            "control_dt": s.control_dt,
            "q0": np.array(s.q0),
            "qd0": np.array(s.qd0) if s.qd0 else None,
            "torque_limits": s.simulate_limits,
            "noise_std": s.noise_std,
            "quantization": s.quantization,
            "seed": self.seed,
            **dict(s.engine_settings),
        }

    def run(self, plant: "Plant", **overrides: Any) -> "Trajectory":
        """Simulate this case on ``plant`` (the scenario's plant); ``overrides`` replace simulate() arguments
        (a convergence study changes ``dt`` and the integrator)."""
        from harness.sim.loop import simulate

        kwargs = {**self.simulate_kwargs(), **overrides}
        engine = kwargs.pop("engine", self.engine)
        return simulate(plant, engine, self.controller.build(), **kwargs)


def split_noise_free_duplicates(
    cases: Sequence[CaseSpec], *, repeat: bool = False
) -> tuple[list[CaseSpec], dict[str, list[CaseSpec]]]:
    """The cases to run, and the noise-free duplicates left out: kept case's id -> the cases it stands for.
    ``repeat`` (``[experiment] repeat_noise_free_seeds``): run them all, ``(list(cases), {})``.

    The seed only seeds the sensor noise (``harness.sim.tick.Sensor``), so a case with ``noise_std == 0`` gives the
    same trajectory for every seed (bit for bit: tests/spec/test_noise_free_seeds.py). Of the noise-free cases that
    differ only in the seed (same experiment, scenario, controller, grid point, settings and engine) the first in
    ``cases``' order (the experiment's first seed) is kept; the others, in order, are its duplicates. Cases with
    noise, and every kept case, keep their order and their ids."""
    kept: list[CaseSpec] = []
    duplicates: dict[str, list[CaseSpec]] = {}
    if repeat:
        return list(cases), duplicates
    first: dict[str, CaseSpec] = {}
    for case in cases:
        if case.scenario.noise_std != 0:
            kept.append(case)
            continue
        key = digest({**case.identity_dict(), "seed": None})
        if key in first:
            duplicates.setdefault(first[key].case_id, []).append(case)
        else:
            first[key] = case
            kept.append(case)
    return kept, duplicates
