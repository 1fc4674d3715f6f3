"""Where does a disagreement come from? Time-step convergence against the continuous reference.

Two engines that disagree by 1e-3 rad may both be right up to their time step (semi-implicit Euler is
first order: its error shrinks by half each time dt does), or one of them may model the plant differently
(an error that stays as dt -> 0). :func:`converge` separates the two:

1. run the case on every engine at dt, dt/2, dt/4, ... (``levels`` time steps) with the control period
   ``control_dt`` FIXED, so the controller samples, and holds its torque, at identical instants on every
   level (default: the case's control period if dt divides it, else the coarsest dt);
2. run the continuous reference once: engine ``"reference"`` with ``integrator="dop853"`` (Pinocchio +
   DOP853, joint damping continuous, torque held over each control period). It integrates whole control
   periods, so its result does not depend on dt; its own accuracy is estimated by a second run at 100x
   tighter tolerances and at least four DOP853 steps per control period (``reference_check``);
3. error e(h) = max over control ticks and joints of |q_engine(h) - q_reference| in rad;
4. observed order: p_i = log(e(h_i) / e(h_i+1)) / log(h_i / h_i+1) for each pair of successive levels, and
   the least-squares slope of log e against log h (``order``);
5. Richardson extrapolation of each engine's trajectory to dt -> 0 from its two finest levels,
   q_extrap = q(h/2) + (q(h/2) - q(h)) / (2^p - 1), with p the finest pair's observed order rounded to the
   nearest integer if within 0.3 of it, else the fitted order (``order_used``);
6. the gap to the reference splits into a *numerical* part, max |q(h) - q_extrap| (vanishes with dt), and a
   *modelling residual*, max |q_extrap - q_reference| (rad): what would remain with an infinitely small
   step. ``residual_coarse`` is the same residual from the coarser pair: if the residual shrinks from one
   pair to the next it is still numerical, if it stays it is modelling. ``residual_romberg`` repeats the
   extrapolation over all levels (orders p, p + 1, ...), which removes the O(h^(p+1)) leftover that bounds
   the two-level ``residual`` (for Euler at 1e-3 s / 4 levels: 2.5e-7 rad two-level, far less with all
   levels). The extrapolated cross-engine gap of every pair of engines is in
   :meth:`ConvergenceResult.pairs`.

A residual is only meaningful above the reference's own accuracy and above what the finest level can
resolve: round-off (about 1e-13 rad over 1e3..1e4 steps) and the neglected O(h^(p+1)) term of the
extrapolation, which for first-order engines is roughly e(h_finest)^2 / (rad scale); keep the finest errors
well above 1e-12 rad (for RK4, use coarser dt).

Engines are given as ``"name"`` (its default integrator, ``"euler"``) or ``"name:integrator"``
(``"mujoco:rk4"``): each is a row of its own.

Cases (see :func:`resolve_case`): a free swing (the ``zero_torque`` controller from q0, q'0) or a closed loop
with a registered controller, from a simple dict, a stored case (``OUT/cases/<id>`` or its ``case.json``), or
one case of an experiment (``"paper:fig1:computed_torque:0"``). Every case is a :class:`harness.spec.cases.CaseSpec`,
run by :meth:`CaseSpec.run` like any case of a sweep.

A row whose observed order is far from its integrator's (sensor noise or estimator lag that does not shrink with
dt) gets status ``"not applicable"``: its residual would say nothing about modelling. Tables and figures are in
:mod:`harness.converge.presentation`; the command is ``simxval converge`` (``harness.cli``).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence, Union

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

    from harness.spec.cases import CaseSpec
    from plants import Plant

#: The continuous reference: engine and integrator.
REFERENCE_ENGINE = "reference"
REFERENCE_INTEGRATOR = "dop853"
#: Within this of an integer, the observed order is taken as that integer for the extrapolation.
ORDER_SNAP = 0.3
#: Below this finest-level error (rad) a row is at the round-off floor: its order and extrapolation say
#: nothing (semi-implicit Euler and RK4 over 1e3..1e4 steps accumulate ~1e-14..1e-13 rad of round-off).
ROUNDOFF_FLOOR = 1e-12
#: Default duration of a free swing (s) when a spec gives none.
DEFAULT_DURATION = 1.0


class ConvergeError(ValueError):
    """A convergence study that cannot be set up (bad case, engine or time-step settings)."""


# ---------------------------------------------------------------------------------------------------------
# cases


@dataclass(frozen=True)
class ConvergeCase:
    """One scenario to study: a case spec (a free swing is the ``zero_torque`` controller) on its plant.

    ``spec`` is the same :class:`harness.spec.cases.CaseSpec` an experiment runs (its engine is set per row), so a
    study reruns exactly what a sweep ran; ``label`` names it in tables and figure titles; ``custom`` marks a
    user-supplied runner, for which only ``plant`` (may be None), ``duration`` and ``label`` mean anything.
    """

    plant: "Plant | None"
    spec: "CaseSpec | None"
    label: str = ""
    custom: bool = False
    custom_duration: float = math.nan

    # -- the spec's fields, for tables and tests
    @property
    def controller(self) -> dict[str, Any] | None:
        """None for a free swing, else ``{"type": ..., "params": {...}}`` (gamma resolved)."""
        if self.spec is None or self.spec.controller.type == FREE_SWING_CONTROLLER:
            return None
        return {"type": self.spec.controller.type, "params": dict(self.spec.controller.params)}

    @property
    def q0(self) -> tuple[float, ...]:
        return () if self.spec is None else self.spec.scenario.q0

    @property
    def qd0(self) -> tuple[float, ...]:
        if self.spec is None:
            return ()
        return self.spec.scenario.qd0 or (0.0,) * len(self.spec.scenario.q0)

    @property
    def target(self) -> tuple[float, ...] | None:
        return None if self.controller is None else self.spec.scenario.target

    @property
    def duration(self) -> float:
        return self.custom_duration if self.spec is None else self.spec.scenario.duration

    @property
    def control_dt(self) -> float | None:
        return None if self.spec is None else self.spec.scenario.control_dt

    @property
    def sensor_noise(self) -> bool:
        return self.spec is not None and (self.spec.scenario.noise_std > 0 or self.spec.scenario.quantization > 0)

    @property
    def kind(self) -> str:
        if self.custom:
            return "custom runner"
        return "free swing" if self.controller is None else f"closed loop ({self.controller['type']})"

    def describe(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "plant": getattr(self.plant, "name", None),
            "kind": self.kind,
            "duration": self.duration,
            "spec": None if self.spec is None else self.spec.to_dict(),
        }


#: The controller of a free swing.
FREE_SWING_CONTROLLER = "zero_torque"
_SIMPLE_KEYS = (
    "plant",
    "q0",
    "qd0",
    "duration",
    "controller",
    "target",
    "torque_limits",
    "noise_std",
    "quantization",
    "seed",
    "control_dt",
    "engine_settings",
    "label",
)


def case_from_dict(spec: Mapping[str, Any], label: str = "") -> ConvergeCase:
    """A case from a simple dict, a stored experiment spec or a stored ``case.json`` record.

    Simple dict keys: ``plant`` (registered name, required), ``q0``, ``qd0`` (default the plant's),
    ``duration`` (s, default 1), ``controller`` (None / absent = free swing, or ``{"type", "params"}``, where
    ``gamma_fraction`` is resolved against the control period), ``target`` (required with a controller),
    ``torque_limits`` (None, ``"none"``, ``"plant"`` or N m), ``noise_std``, ``quantization``, ``seed``,
    ``control_dt`` (default 1 ms), ``engine_settings``, ``label``.
    """
    from harness.spec.cases import CaseSpec

    spec = dict(spec)
    if "spec" in spec and isinstance(spec["spec"], Mapping):  # a stored case.json record
        label = label or str(spec.get("case_id", ""))
        spec = dict(spec["spec"])
    if "scenario" in spec and isinstance(spec["scenario"], Mapping):  # an experiment case spec
        return case_from_spec(CaseSpec.from_dict({**spec, "engine": spec.get("engine", "")}), label)
    unknown = sorted(set(spec) - set(_SIMPLE_KEYS))
    if unknown:
        raise ConvergeError(
            f"case spec: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(sorted(_SIMPLE_KEYS))}"
        )
    if "plant" not in spec:
        raise ConvergeError("case spec needs a 'plant' (a registered plant name)")
    return case_from_spec(_simple_spec(spec), label or spec.get("label") or "")


def _simple_spec(spec: Mapping[str, Any]) -> "CaseSpec":
    """The case of a simple dict, expanded by the experiment's own case builder (``Experiment.scenario_cases``), so
    it resolves gains and ``u0 = "gravity"`` exactly as ``simxval run`` does (g(q0) at the case's own q0)."""
    from dataclasses import replace

    import plants
    from harness.spec.experiment import Experiment, ExperimentError

    plant = spec["plant"] if not isinstance(spec["plant"], str) else plants.get(spec["plant"])

    def vector(key, default):
        from plants.validate import joint_vector

        value = spec.get(key)
        return joint_vector(default if value is None else value, plant.n, key, error=ConvergeError, where="case spec")

    q0, qd0 = vector("q0", plant.q0), vector("qd0", plant.qd0)
    controller = spec.get("controller")
    control_dt = float(spec.get("control_dt") or 1e-3)
    if controller is None:
        table: dict[str, Any] = {"label": "free swing", "type": FREE_SWING_CONTROLLER}
        target = q0
    else:
        if isinstance(controller, str):
            controller = {"type": controller, "params": {}}
        if "type" not in controller:
            raise ConvergeError(f"case spec: controller = {controller!r} needs a 'type'")
        if spec.get("target") is None:
            raise ConvergeError("case spec: a closed loop needs a 'target' (rad)")
        target = vector("target", None)
        table = {"label": controller["type"], "type": controller["type"], "params": dict(controller.get("params", {}))}
    limits = spec.get("torque_limits")
    duration = float(spec.get("duration") or DEFAULT_DURATION)
    if not (duration > 0 and math.isfinite(duration)):
        raise ConvergeError(f"case spec: duration = {duration!r} s must be > 0")
    scenario = {
        "name": "converge",
        "plant": plant.name,
        "q0": [float(v) for v in q0],
        "target": [float(v) for v in target],
        "duration": duration,
        "dt": control_dt,
        "control_dt": control_dt,
        "torque_limits": "none"
        if limits is None
        else limits
        if isinstance(limits, str)
        else [float(v) for v in limits],
        "noise_std": float(spec.get("noise_std") or 0.0),
        "quantization": float(spec.get("quantization") or 0.0),
        "engine_settings": dict(spec.get("engine_settings") or {}),
    }
    experiment = Experiment(
        name="converge",
        source="case spec",
        description="",
        engines=[],
        seeds=[int(spec.get("seed") or 0)],
        audit=False,
        tolerances={},
        scenarios=[scenario],
        controllers=[table],
    )
    try:
        (case,) = experiment.scenario_cases(scenario, plant)
    except ExperimentError as exc:
        raise ConvergeError(str(exc)) from None
    if plant.constraints:  # moving along the constraint manifold
        qd0 = plant.constraint_model().projector_beta(np.array(case.scenario.q0)) @ qd0
    return replace(case, scenario=replace(case.scenario, qd0=tuple(float(v) for v in qd0)))


def case_from_spec(spec: "CaseSpec", label: str = "") -> ConvergeCase:
    """A case from an experiment's CaseSpec (its plant from the registry, or its URDF)."""
    try:  # the plant as the case stored it: a registered name, or the URDF with its package_dirs and options
        plant = spec.scenario.build_plant()
    except ValueError as exc:
        raise ConvergeError(f"case {label or spec.label}: {exc}") from None
    kind = "free" if spec.controller.type == FREE_SWING_CONTROLLER else spec.controller.type
    return ConvergeCase(plant=plant, spec=spec, label=label or f"{plant.name} {kind}")


def experiment_targets(experiment: str | Path) -> list[tuple[str, "CaseSpec"]]:
    """``(selector, case)`` for every case group of an experiment, in its order: the selector is
    ``EXPERIMENT:SCENARIO:CONTROLLER`` when that names one group, else with ``:N`` (0, 1, ...) appended."""
    from harness.spec.experiment import load

    exp = load(experiment)
    head = str(experiment)
    groups: dict[tuple[str, str], list] = {}
    for case in exp.cases(exp.engines[:1]):
        groups.setdefault((case.scenario.name, case.controller.label), []).append(case)
    out = []
    for (scenario, label), members in groups.items():
        for i, case in enumerate(members):
            suffix = "" if len(members) == 1 else f":{i}"
            out.append((f"{head}:{scenario}:{label}{suffix}", case))
    return out


def _describe_target(selector: str, case: "CaseSpec") -> str:
    s = case.scenario
    extras = [f"{k}={v}" for k, v in sorted(case.controller.grid_point.items())]
    extras += [f"torque_limits={s.torque_limits if isinstance(s.torque_limits, str) else list(s.torque_limits)}"]
    if s.noise_std:
        extras.append(f"noise_std={s.noise_std:g}")
    extras.append(f"seed={case.seed}")
    return f"{selector} ({', '.join(extras)})"


def case_from_experiment(
    experiment: str | Path, scenario: str | None = None, controller: str | None = None, index: int | None = None
) -> ConvergeCase:
    """The case of ``experiment`` (a built-in name or a .toml path) named by scenario, controller label and,
    when that names several cases (grid points, torque-limit or noise settings, seeds), their index.
    Anything short of one case raises ConvergeError listing the selectors to choose from."""
    targets = experiment_targets(experiment)
    scenarios = list(dict.fromkeys(case.scenario.name for _, case in targets))
    if scenario is not None and scenario not in scenarios:
        raise ConvergeError(
            f"experiment {str(experiment)!r} has no scenario {scenario!r}; scenarios: {', '.join(scenarios)}"
        )
    chosen = [(sel, case) for sel, case in targets if scenario is None or case.scenario.name == scenario]
    labels = list(dict.fromkeys(case.controller.label for _, case in chosen))
    if controller is not None and controller not in labels:
        raise ConvergeError(
            f"experiment {str(experiment)!r} scenario {scenario!r} has no controller {controller!r}; "
            f"controllers: {', '.join(labels)}"
        )
    chosen = [(sel, case) for sel, case in chosen if controller is None or case.controller.label == controller]
    if index is not None:
        if scenario is None or controller is None or not 0 <= index < len(chosen):
            raise ConvergeError(
                f"{experiment}:{scenario}:{controller}:{index}: no such case; choose one of: "
                + "; ".join(_describe_target(sel, case) for sel, case in chosen)
            )
        chosen = chosen[index : index + 1]
    if len(chosen) != 1:
        listing = "; ".join(_describe_target(sel, case) for sel, case in chosen[:24])
        more = f"; ... and {len(chosen) - 24} more" if len(chosen) > 24 else ""
        raise ConvergeError(
            f"{experiment!s} names {len(chosen)} cases; a convergence study takes one, choose it with "
            f"EXPERIMENT:SCENARIO:CONTROLLER[:N]: {listing}{more}"
        )
    selector, case = chosen[0]
    return case_from_spec(case, label=selector)


#: The target forms ``simxval converge`` takes (for --help and error messages).
TARGET_FORMS = (
    "EXPERIMENT:SCENARIO:CONTROLLER[:N]  a case of a built-in experiment (e.g. paper:fig1:computed_torque:0)",
    "path/exp.toml:SCENARIO:CONTROLLER[:N]  a case of an experiment file",
    "OUT/cases/<case_id>  a case stored by `simxval run` (the folder or its case.json)",
    "case.json  a JSON file: a stored case record or a simple spec "
    '({"plant": ..., "q0": ..., "duration": ..., "controller": {...}, "target": ...}; no controller = free swing)',
)


def resolve_case(target: Union[str, Path, Mapping[str, Any], ConvergeCase]) -> ConvergeCase:
    """Turn what the user named into a :class:`ConvergeCase` (see :data:`TARGET_FORMS`): a ConvergeCase, a dict
    (see :func:`case_from_dict`), a stored case (``OUT/cases/<id>`` folder, its ``case.json``, or ``OUT/<id>``), a
    JSON file with a simple spec or a case record, or an experiment case ``"NAME:SCENARIO:CONTROLLER[:N]"``
    (``/`` works too for built-in names) or ``"path/exp.toml:SCENARIO:CONTROLLER[:N]"``."""
    if isinstance(target, ConvergeCase):
        return target
    if isinstance(target, Mapping):
        return case_from_dict(target)
    text = str(target)
    path = Path(text)
    if path.is_dir() and (path / "case.json").is_file():
        path = path / "case.json"
    elif not path.exists() and (path.parent / "cases" / path.name / "case.json").is_file():
        from harness.results.store import RunFolder

        record = RunFolder(path.parent).load_record(path.name)
        if record is None:
            raise ConvergeError(f"{path.parent / 'cases' / path.name / 'case.json'}: not a readable case record")
        return case_from_dict(record)
    if path.is_file() and path.suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConvergeError(f"{path}: not a readable JSON case ({exc})") from None
        return case_from_dict(data, label="" if "spec" in data else path.stem)
    if ".toml" in text:
        head, _, rest = text.partition(".toml")
        return _experiment_case(head + ".toml", [p for p in re.split(r"[:/]", rest) if p], text)
    parts = [p for p in re.split(r"[:/]", text) if p]
    if not parts:
        raise ConvergeError(f"{text!r}: name a case; forms: " + "; ".join(TARGET_FORMS))
    from harness.spec.experiment import ExperimentError

    try:
        return _experiment_case(parts[0], parts[1:], text)
    except ExperimentError as exc:
        raise ConvergeError(
            f"{text!r} is neither a stored case (folder with case.json) nor an experiment: {exc}"
        ) from None


def _experiment_case(experiment: str, parts: list[str], text: str) -> ConvergeCase:
    if len(parts) > 3 or (len(parts) == 3 and not parts[2].isdigit()):
        raise ConvergeError(f"{text!r}: expected EXPERIMENT:SCENARIO:CONTROLLER[:N]")
    index = int(parts[2]) if len(parts) == 3 else None
    return case_from_experiment(experiment, *(parts[:2] + [None] * (2 - len(parts[:2]))), index=index)


# ---------------------------------------------------------------------------------------------------------
# engines as rows


def parse_engine(text: str) -> tuple[str, str]:
    """``"mujoco:rk4"`` -> ``("mujoco", "rk4")``; ``"dart"`` -> ``("dart", "euler")``."""
    name, _, integrator = str(text).partition(":")
    if not name:
        raise ConvergeError(f"engine {text!r}: expected NAME or NAME:INTEGRATOR")
    return name, integrator or "euler"


def default_engines() -> list[str]:
    """Every registered simulator (``harness.engine_names()``, which leaves out the reference engine) with
    every integrator it offers: ``["dart", "drake", "drake:rk3", "drake:implicit_euler", "mujoco",
    "mujoco:implicitfast", "mujoco:rk4", "pybullet"]`` out of the box. Ask for ``"reference"`` (Pinocchio +
    semi-implicit Euler, the discrete rule) explicitly."""
    from harness.engines import engine_names, get_engine_class

    out = []
    for name in engine_names():
        try:
            integrators = get_engine_class(name).integrators
        except Exception:  # an engine whose simulator is not installed: not a row
            continue
        for integrator in integrators:
            if (name, integrator) == (REFERENCE_ENGINE, REFERENCE_INTEGRATOR):  # the yardstick itself
                continue
            out.append(name if integrator == "euler" else f"{name}:{integrator}")
    return out


def _row_label(name: str, integrator: str) -> str:
    return name if integrator == "euler" else f"{name}:{integrator}"


# ---------------------------------------------------------------------------------------------------------
# results

#: The order each built-in integrator converges with; an ok row far from it is "not applicable".
NOMINAL_ORDER = {
    "euler": 1.0,
    "implicitfast": 1.0,
    "rk4": 4.0,
    # Drake's continuous plant: error-controlled, so these hold while the step dt binds rather than the
    # accuracy (rk3 at Drake's default 1e-4 on pendulum3: 2.99 .. 3.00)
    "rk3": 3.0,
    "implicit_euler": 1.0,
}
#: Largest distance of the observed order from the nominal one before a row is "not applicable"
#: (measured: semi-implicit Euler 0.9989 .. 1.0001, MuJoCo RK4 3.98 .. 3.99 on pendulum3).
APPLICABLE_ORDER_TOL = 0.3
STATUS_NOT_APPLICABLE = "not applicable"


@dataclass
class EngineConvergence:
    """One engine row of a convergence study. Errors in rad, time steps in s.

    ``q`` holds the position trajectory (K, n) at the control ticks for each level (not in JSON).
    """

    label: str
    engine: str
    integrator: str
    dts: list[float]
    errors: list[float]
    status: str = "ok"
    message: str = ""
    orders: list[float] = field(default_factory=list)
    order: float = math.nan
    order_used: float = math.nan
    residual: float = math.nan
    residual_coarse: float = math.nan
    numerical: float = math.nan
    q: list[np.ndarray] = field(default_factory=list, repr=False)
    residual_romberg: float = math.nan
    q_extrap: np.ndarray | None = field(default=None, repr=False)
    q_romberg: np.ndarray | None = field(default=None, repr=False)

    def summary(self) -> dict[str, Any]:
        row: dict[str, Any] = {
            "engine": self.label,
            "integrator": self.integrator,
            "status": self.status,
            "order": _finite(self.order),
            "order_finest": _finite(self.orders[-1]) if self.orders else None,
            "order_used": _finite(self.order_used),
            "residual": _finite(self.residual),
            "residual_coarse": _finite(self.residual_coarse),
            "residual_romberg": _finite(self.residual_romberg),
            "numerical": _finite(self.numerical),
            "dts": list(self.dts),
            "errors": [_finite(e) for e in self.errors],
            "orders": [_finite(p) for p in self.orders],
        }
        for h, e in zip(self.dts, self.errors):
            row[f"error@{h:g}"] = _finite(e)
        if self.message:
            row["message"] = self.message
        return row


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


@dataclass
class ConvergenceResult:
    """What :func:`converge` found. ``rows`` one per engine row; ``reference_q`` (K, n) rad at ``t`` (K,) s.

    ``reference_accuracy`` (rad) is max |q_ref - q_ref_check| (the reference against a run with 100x tighter
    tolerances and at least 4 steps per control period), NaN if not checked.
    """

    case: ConvergeCase
    dts: list[float]
    control_dt: float
    t: np.ndarray
    reference_q: np.ndarray
    rows: list[EngineConvergence]
    reference_accuracy: float = math.nan
    reference_settings: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = math.nan

    def row(self, label: str) -> EngineConvergence:
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(f"no engine row {label!r}; rows: {', '.join(r.label for r in self.rows)}")

    def summary(self) -> list[dict[str, Any]]:
        """One dict per engine row: engine, integrator, order (fitted), order_finest, order_used, residual
        (rad), residual_coarse (rad), numerical (rad, at the coarsest dt), errors per level (rad)."""
        return [r.summary() for r in self.rows]

    def pairs(self) -> list[dict[str, Any]]:
        """Per pair of engine rows: the gap at the coarsest dt, the extrapolated (dt -> 0) gap and the same
        from the all-level (Romberg) extrapolation, rad."""
        out = []
        ok = [r for r in self.rows if r.status == "ok" and r.q]
        for i, a in enumerate(ok):
            for b in ok[i + 1 :]:
                gap = float(np.max(np.abs(a.q[0] - b.q[0])))
                extrap = (
                    float(np.max(np.abs(a.q_extrap - b.q_extrap)))
                    if a.q_extrap is not None and b.q_extrap is not None
                    else math.nan
                )
                romb = (
                    float(np.max(np.abs(a.q_romberg - b.q_romberg)))
                    if a.q_romberg is not None and b.q_romberg is not None
                    else math.nan
                )
                out.append(
                    {
                        "a": a.label,
                        "b": b.label,
                        "gap_at_dt": gap,
                        "extrapolated_gap": _finite(extrap),
                        "romberg_gap": _finite(romb),
                    }
                )
        return out

    def to_frame(self) -> "pd.DataFrame":
        """Long format: one row per (engine, dt) with columns engine, integrator, dt, error (rad)."""
        import pandas as pd

        records = [
            {"engine": r.label, "integrator": r.integrator, "dt": h, "error": e}
            for r in self.rows
            for h, e in zip(r.dts, r.errors)
        ]
        return pd.DataFrame(records, columns=["engine", "integrator", "dt", "error"])

    def to_dict(self) -> dict[str, Any]:
        return {
            "case": self.case.describe(),
            "dts": list(self.dts),
            "control_dt": self.control_dt,
            "reference": {
                "engine": REFERENCE_ENGINE,
                "integrator": REFERENCE_INTEGRATOR,
                "accuracy": _finite(self.reference_accuracy),
                "settings": self.reference_settings,
            },
            "engines": self.summary(),
            "pairs": self.pairs(),
            "wall_time_s": self.wall_time_s,
        }


# ---------------------------------------------------------------------------------------------------------
# the study

#: run(engine, dt=..., control_dt=..., integrator=..., **options) -> object with .t (K,), .q (K, n), .status
Runner = Callable[..., Any]


def _case_runner(case: ConvergeCase) -> Runner:
    """A runner that simulates ``case`` (its CaseSpec, with the row's engine, time steps and integrator)."""

    def run(engine: str, *, dt: float, control_dt: float, integrator: str, **options):
        return case.spec.run(case.plant, engine=engine, dt=dt, control_dt=control_dt, integrator=integrator, **options)

    return run


def observed_orders(dts: Sequence[float], errors: Sequence[float]) -> tuple[list[float], float]:
    """Successive observed orders log(e_i / e_i+1) / log(h_i / h_i+1) and the least-squares slope of
    log e against log h (NaN where an error is zero or not finite)."""
    h = np.asarray(dts, dtype=float)
    e = np.asarray(errors, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        pairs = np.log(e[:-1] / e[1:]) / np.log(h[:-1] / h[1:])
    good = np.isfinite(e) & (e > 0)
    fit = float(np.polyfit(np.log(h[good]), np.log(e[good]), 1)[0]) if good.sum() >= 2 else math.nan
    return [float(p) if math.isfinite(p) else math.nan for p in pairs], fit


def _check_applicable(row: "EngineConvergence", case: ConvergeCase) -> None:
    """Mark an ok row "not applicable" when its error is not dominated by the time step: its observed order is
    far from its integrator's (sensor noise and estimator lag, for example, do not shrink with dt)."""
    nominal = NOMINAL_ORDER.get(row.integrator)
    if nominal is None or row.message:  # an integrator without a fixed order, or at round-off already
        return
    finest = row.orders[-1] if row.orders else math.nan
    if all(math.isfinite(p) and abs(p - nominal) <= APPLICABLE_ORDER_TOL for p in (row.order, finest)):
        return
    why = []
    if case.sensor_noise:
        s = case.spec.scenario
        why.append(f"the case has sensor noise (noise_std {s.noise_std:g} rad, quantization {s.quantization:g} rad)")
    estimator = (case.controller or {}).get("params", {}).get("estimator")
    if estimator not in (None, "ideal", "finite_difference"):
        why.append(f"its estimator {estimator!r} adds lag of its own")
    row.status = STATUS_NOT_APPLICABLE
    row.message = (
        f"the error is not dominated by the time step: observed order {row.order:.2f} (finest pair {finest:.2f}), "
        f"{row.integrator} converges with order {nominal:g}"
        + (f"; {', '.join(why)}" if why else "")
        + "; the residual says nothing about modelling"
    )


def order_for_extrapolation(order_finest: float, order_fit: float) -> float:
    """The finest pair's order rounded to an integer if within ``ORDER_SNAP`` of it, else the fitted order."""
    if (
        math.isfinite(order_finest)
        and round(order_finest) >= 1
        and abs(order_finest - round(order_finest)) <= ORDER_SNAP
    ):
        return float(round(order_finest))
    return order_fit


def richardson(q_coarse: np.ndarray, q_fine: np.ndarray, ratio: float, order: float) -> np.ndarray:
    """q(h/r) + (q(h/r) - q(h)) / (r^p - 1): the dt -> 0 extrapolation of a method of order p."""
    return q_fine + (q_fine - q_coarse) / (ratio**order - 1.0)


def romberg(qs: Sequence[np.ndarray], ratio: float, order: float) -> np.ndarray:
    """Repeated Richardson over all levels (coarse to fine, each ``ratio`` finer), assuming the global error
    expands in powers order, order + 1, ...: removes len(qs) - 1 terms instead of one."""
    table = [np.asarray(q, dtype=float) for q in qs]
    for k in range(1, len(table)):
        factor = ratio ** (order + k - 1) - 1.0
        table = [table[i] + (table[i] - table[i - 1]) / factor for i in range(1, len(table))]
    return table[-1]


def converge(
    case_spec_or_callable: Union[str, Path, Mapping[str, Any], ConvergeCase, Runner],
    engines: Sequence[str] | None = None,
    dt: float = 1e-3,
    levels: int = 4,
    control_dt: float | None = None,
    *,
    duration: float | None = None,
    reference_rtol: float = 1e-12,
    reference_atol: float = 1e-12,
    reference_check: bool = True,
    plant: "Plant | str | None" = None,
) -> ConvergenceResult:
    """Time-step convergence of each engine towards the continuous reference (see the module docstring).

    Args:
        case_spec_or_callable: anything :func:`resolve_case` takes, or a runner
            ``run(engine, *, dt, control_dt, integrator, **options)`` returning a Trajectory-like object
            (``.t`` (K,) s, ``.q`` (K, n) rad, ``.status``); with a runner pass ``plant`` for labels.
        engines: rows such as ``["mujoco", "mujoco:rk4", "dart"]`` (default :func:`default_engines`).
        dt: the coarsest physics time step in s; levels: number of time steps dt, dt/2, ..., dt/2^(levels-1).
        control_dt: the fixed control period in s (a whole multiple of dt); default the case's control
            period if dt divides it, else dt.
        duration: override the case's duration, s.
        reference_rtol, reference_atol: DOP853 tolerances of the reference; reference_check: also run it at
            100x tighter tolerances and report the difference as ``reference_accuracy``.

    An engine row whose engine lacks a feature of the plant is kept with status ``"unsupported"``; one that
    diverges at some level gets status ``"diverged"`` and NaN errors from that level on.
    """
    import time
    from dataclasses import replace

    from harness.engines import UnsupportedFeatureError
    from harness.sim.loop import LoopError, control_substeps

    started = time.perf_counter()
    if not isinstance(levels, int) or levels < 2:
        raise ConvergeError(f"levels = {levels!r}; a convergence study needs at least 2 time steps")
    if not (dt > 0 and math.isfinite(dt)):
        raise ConvergeError(f"dt = {dt!r} s must be > 0")
    if callable(case_spec_or_callable) and not isinstance(case_spec_or_callable, (ConvergeCase, Mapping)):
        run = case_spec_or_callable
        import plants as plants_pkg

        the_plant = plants_pkg.get(plant) if isinstance(plant, str) else plant
        case = ConvergeCase(
            plant=the_plant,
            spec=None,
            label=getattr(run, "__name__", "custom"),
            custom=True,
            custom_duration=duration or math.nan,
        )
    else:
        case = resolve_case(case_spec_or_callable)
        if duration is not None:
            spec = case.spec
            case = replace(case, spec=replace(spec, scenario=replace(spec.scenario, duration=float(duration))))
        run = _case_runner(case)
    if control_dt is None:
        control_dt = dt
        if case.control_dt is not None:
            try:
                control_substeps(dt, case.control_dt)
                control_dt = case.control_dt
            except LoopError:
                pass
    try:
        control_substeps(dt, control_dt)
    except LoopError as exc:
        raise ConvergeError(str(exc)) from None
    dts = [dt / 2**i for i in range(levels)]
    labels = list(engines) if engines else default_engines()
    if len(set(labels)) != len(labels):
        raise ConvergeError(f"engines {labels} name a row twice")

    reference = run(
        REFERENCE_ENGINE,
        dt=control_dt,
        control_dt=control_dt,
        integrator=REFERENCE_INTEGRATOR,
        reference_rtol=reference_rtol,
        reference_atol=reference_atol,
    )
    if getattr(reference, "status", "ok") != "ok":
        raise ConvergeError(f"the continuous reference diverged: {getattr(reference, 'message', '')}")
    q_ref = np.asarray(reference.q)
    accuracy = math.nan
    if reference_check:
        # tighter tolerances AND at least 4 steps per control period: a different discretisation, so the
        # difference measures the reference's error (DOP853 often takes one step per period, which a
        # tighter tolerance alone would not change)
        tight = run(
            REFERENCE_ENGINE,
            dt=control_dt,
            control_dt=control_dt,
            integrator=REFERENCE_INTEGRATOR,
            reference_rtol=max(reference_rtol / 100, 2.3e-14),
            reference_atol=reference_atol / 100,
            reference_max_step=control_dt / 4,
        )
        accuracy = float(np.max(np.abs(np.asarray(tight.q) - q_ref)))

    rows = []
    for label in labels:
        name, integrator = parse_engine(label)
        row = EngineConvergence(
            label=_row_label(name, integrator), engine=name, integrator=integrator, dts=dts, errors=[math.nan] * levels
        )
        rows.append(row)
        for i, h in enumerate(dts):
            try:
                traj = run(name, dt=h, control_dt=control_dt, integrator=integrator)
            except UnsupportedFeatureError as exc:
                row.status, row.message = "unsupported", str(exc)
                break
            q = np.asarray(traj.q)
            if getattr(traj, "status", "ok") != "ok" or q.shape != q_ref.shape:
                row.status, row.message = "diverged", f"at dt = {h:g} s: {getattr(traj, 'message', '')}"
                break
            row.q.append(q)
            row.errors[i] = float(np.max(np.abs(q - q_ref)))
        if row.status != "ok":
            row.q = []
            continue
        row.orders, row.order = observed_orders(dts, row.errors)
        if min(row.errors) < ROUNDOFF_FLOOR:
            row.message = (
                f"errors reach {min(row.errors):.1e} rad, near the round-off floor (< {ROUNDOFF_FLOOR:g} rad): "
                "order and "
                "extrapolation may be unreliable; use a coarser dt"
            )
        _check_applicable(row, case)
        row.order_used = order_for_extrapolation(row.orders[-1], row.order)
        if math.isfinite(row.order_used) and row.order_used > 0:
            row.q_extrap = richardson(row.q[-2], row.q[-1], dts[-2] / dts[-1], row.order_used)
            row.residual = float(np.max(np.abs(row.q_extrap - q_ref)))
            row.numerical = float(np.max(np.abs(row.q[0] - row.q_extrap)))
            if levels >= 3:
                coarse = richardson(row.q[-3], row.q[-2], dts[-3] / dts[-2], row.order_used)
                row.residual_coarse = float(np.max(np.abs(coarse - q_ref)))
                row.q_romberg = romberg(row.q, 2.0, row.order_used)
                row.residual_romberg = float(np.max(np.abs(row.q_romberg - q_ref)))
        else:  # no convergence to speak of (e.g. identical to the reference): the gap is all there is
            row.residual = row.errors[-1]
    return ConvergenceResult(
        case=case,
        dts=dts,
        control_dt=control_dt,
        t=np.asarray(reference.t),
        reference_q=q_ref,
        rows=rows,
        reference_accuracy=accuracy,
        reference_settings=getattr(reference, "settings", {}).get("engine", {}),
        wall_time_s=time.perf_counter() - started,
    )
