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

Cases (see :func:`resolve_case`): a free swing (zero torque from q0, q'0) or a closed loop with a registered
controller, from a simple dict, a stored case (``OUT/cases/<id>`` or its ``case.json``), or a built-in
experiment with a scenario and controller label (``"paper:fig1:model_free"``, also ``"paper/fig1"``).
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
    """One scenario to study: a plant, an initial state and either zero torque or a controller.

    Attributes:
        plant: the plant.
        q0, qd0: initial state (n,) rad, rad/s (projected onto the constraints for a constrained plant).
        duration: simulated time in s.
        controller: None for a free swing (zero torque), else ``{"type": name, "params": {...}}`` for
            ``controllers.make_controller`` (``gamma_fraction`` is resolved against the control period).
        target: (n,) rad, the constant reference of a closed loop (ignored by a free swing).
        torque_limits: None, ``"plant"`` or (n,) N m (applied by the harness).
        noise_std, quantization, seed: sensor settings of ``harness.simulate``.
        control_dt: the case's own control period in s, or None (see :func:`converge`).
        engine_settings: extra ``EngineSettings`` fields / engine options (the integrator is set per row).
        label: a short name for tables and figure titles.
    """

    plant: "Plant"
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    duration: float
    controller: Mapping[str, Any] | None = None
    target: tuple[float, ...] | None = None
    torque_limits: Any = None
    noise_std: float = 0.0
    quantization: float = 0.0
    seed: int = 0
    control_dt: float | None = None
    engine_settings: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""
    custom: bool = False  # set for a user runner: then only plant (may be None), duration and label mean anything

    @property
    def kind(self) -> str:
        if self.custom:
            return "custom runner"
        return "free swing" if self.controller is None else f"closed loop ({self.controller['type']})"

    def describe(self) -> dict[str, Any]:
        return {
            "label": self.label, "plant": getattr(self.plant, "name", None), "kind": self.kind, "q0": list(self.q0), "qd0": list(self.qd0),
            "duration": self.duration, "controller": None if self.controller is None else dict(self.controller),
            "target": None if self.target is None else list(self.target), "torque_limits": self.torque_limits,
            "noise_std": self.noise_std, "quantization": self.quantization, "seed": self.seed,
            "engine_settings": dict(self.engine_settings),
        }


class _ZeroTorque:
    """The free-swing "controller": zero torque at every tick."""

    name = "zero_torque"

    def reset(self, plant, control_dt: float) -> None:
        self._zeros = np.zeros(plant.n)

    def compute(self, measurement) -> np.ndarray:
        return self._zeros

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


def case_from_dict(spec: Mapping[str, Any], label: str = "") -> ConvergeCase:
    """A case from a simple dict, a stored experiment spec or a stored ``case.json`` record.

    Simple dict keys: ``plant`` (registered name, required), ``q0``, ``qd0`` (default the plant's),
    ``duration`` (s, default 1), ``controller`` (None / absent = free swing, or ``{"type", "params"}``),
    ``target`` (required with a controller), ``torque_limits`` (None, ``"none"``, ``"plant"`` or N m),
    ``noise_std``, ``quantization``, ``seed``, ``control_dt``, ``engine_settings``, ``label``.
    """
    import plants

    spec = dict(spec)
    if "spec" in spec and isinstance(spec["spec"], Mapping):  # a stored case.json record
        label = label or str(spec.get("case_id", ""))
        spec = dict(spec["spec"])
    if "scenario" in spec and isinstance(spec["scenario"], Mapping):  # an experiment case spec
        scenario, controller = dict(spec["scenario"]), spec.get("controller")
        label = label or "/".join(x for x in (str(spec.get("experiment", "")), scenario.get("name", ""), (controller or {}).get("label", "")) if x)
        flat = {
            "plant": scenario["plant"], "q0": scenario.get("q0"), "duration": scenario.get("duration", 5.0),
            "controller": None if controller is None else {"type": controller["type"], "params": dict(controller.get("params", {}))},
            "target": scenario.get("target"), "torque_limits": scenario.get("torque_limits"),
            "noise_std": scenario.get("noise_std", 0.0), "quantization": scenario.get("quantization", 0.0),
            "seed": spec.get("seed", 0), "control_dt": scenario.get("control_dt"), "engine_settings": scenario.get("engine_settings", {}),
        }
        spec = flat
    known = {"plant", "q0", "qd0", "duration", "controller", "target", "torque_limits", "noise_std", "quantization", "seed",
             "control_dt", "engine_settings", "label"}
    unknown = sorted(set(spec) - known)
    if unknown:
        raise ConvergeError(f"case spec: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(sorted(known))}")
    if "plant" not in spec:
        raise ConvergeError("case spec needs a 'plant' (a registered plant name)")
    plant = spec["plant"] if not isinstance(spec["plant"], str) else plants.get(spec["plant"])
    n = plant.n

    def vector(key, default):
        value = spec.get(key)
        arr = np.asarray(default if value is None else value, dtype=float)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ConvergeError(f"case spec: {key} = {value!r} must be {n} finite numbers")
        return arr

    q0, qd0 = vector("q0", plant.q0), vector("qd0", plant.qd0)
    if plant.constraints:  # start on the constraint manifold, moving along it
        model = plant.constraint_model()
        q0 = model.project(q0)
        qd0 = model.projector_beta(q0) @ qd0
    controller = spec.get("controller")
    target = None
    if controller is not None:
        if isinstance(controller, str):
            controller = {"type": controller, "params": {}}
        if "type" not in controller:
            raise ConvergeError(f"case spec: controller = {controller!r} needs a 'type'")
        controller = {"type": controller["type"], "params": dict(controller.get("params", {}))}
        if spec.get("target") is None:
            raise ConvergeError("case spec: a closed loop needs a 'target' (rad)")
        target = vector("target", None)
        if plant.constraints:
            target = plant.constraint_model().project(target)
    limits = spec.get("torque_limits")
    limits = None if limits in (None, "none") else limits
    duration = float(spec.get("duration") or DEFAULT_DURATION)
    if not (duration > 0 and math.isfinite(duration)):
        raise ConvergeError(f"case spec: duration = {duration!r} s must be > 0")
    control_dt = spec.get("control_dt")
    kind = "free" if controller is None else controller["type"]
    return ConvergeCase(
        plant=plant, q0=tuple(q0.tolist()), qd0=tuple(qd0.tolist()), duration=duration, controller=controller,
        target=None if target is None else tuple(target.tolist()), torque_limits=limits,
        noise_std=float(spec.get("noise_std") or 0.0), quantization=float(spec.get("quantization") or 0.0),
        seed=int(spec.get("seed") or 0), control_dt=None if control_dt is None else float(control_dt),
        engine_settings=dict(spec.get("engine_settings") or {}), label=label or spec.get("label") or f"{plant.name} {kind}",
    )


def case_from_experiment(experiment: str | Path, scenario: str | None = None, controller: str | None = None) -> ConvergeCase:
    """The first case of ``experiment`` (a built-in name or a .toml path) for a scenario and controller
    label (default: the first of each). Grid points, torque-limit and noise grids and seeds: the first."""
    from harness.experiments import load

    exp = load(experiment)
    cases = exp.cases()
    scenarios = list(dict.fromkeys(c.spec["scenario"]["name"] for c in cases))
    scenario = scenario or scenarios[0]
    chosen = [c for c in cases if c.spec["scenario"]["name"] == scenario]
    if not chosen:
        raise ConvergeError(f"experiment {exp.name!r} has no scenario {scenario!r}; scenarios: {', '.join(scenarios)}")
    labels = list(dict.fromkeys(c.spec["controller"]["label"] for c in chosen))
    controller = controller or labels[0]
    chosen = [c for c in chosen if c.spec["controller"]["label"] == controller]
    if not chosen:
        raise ConvergeError(f"experiment {exp.name!r} scenario {scenario!r} has no controller {controller!r}; controllers: {', '.join(labels)}")
    first = chosen[0]
    return case_from_dict(first.spec, label=f"{exp.name}/{first.label}")


def resolve_case(target: Union[str, Path, Mapping[str, Any], ConvergeCase]) -> ConvergeCase:
    """Turn what the user named into a :class:`ConvergeCase`.

    - a ConvergeCase, or a dict (see :func:`case_from_dict`);
    - a stored case: ``OUT/cases/<id>`` (folder), ``OUT/cases/<id>/case.json``, or ``OUT/<id>``;
    - a JSON file with a simple dict spec or a case record;
    - an experiment: ``"NAME[:SCENARIO[:CONTROLLER_LABEL]]"`` (``/`` works too for built-in names), or
      ``"path/exp.toml[:SCENARIO[:CONTROLLER_LABEL]]"``.
    """
    if isinstance(target, ConvergeCase):
        return target
    if isinstance(target, Mapping):
        return case_from_dict(target)
    text = str(target)
    path = Path(text)
    if path.is_dir() and (path / "case.json").is_file():
        path = path / "case.json"
    elif not path.exists() and (path.parent / "cases" / path.name / "case.json").is_file():
        from harness.store import RunFolder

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
        parts = [p for p in re.split(r"[:/]", rest) if p]
        return case_from_experiment(head + ".toml", *parts[:2])
    parts = [p for p in re.split(r"[:/]", text) if p]
    if not parts:
        raise ConvergeError(f"{text!r}: name a stored case folder, a JSON spec or an experiment (NAME[:SCENARIO[:CONTROLLER]])")
    if len(parts) > 3:
        raise ConvergeError(f"{text!r}: expected EXPERIMENT[:SCENARIO[:CONTROLLER]]")
    from harness.experiments import ExperimentError

    try:
        return case_from_experiment(*parts)
    except ExperimentError as exc:
        raise ConvergeError(f"{text!r} is neither a stored case (folder with case.json) nor an experiment: {exc}") from None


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
    every integrator it offers: ``["dart", "mujoco", "mujoco:implicitfast", "mujoco:rk4", "pybullet"]`` out
    of the box. Ask for ``"reference"`` (Pinocchio + semi-implicit Euler, the discrete rule) explicitly."""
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
            for b in ok[i + 1:]:
                gap = float(np.max(np.abs(a.q[0] - b.q[0])))
                extrap = float(np.max(np.abs(a.q_extrap - b.q_extrap))) if a.q_extrap is not None and b.q_extrap is not None else math.nan
                romb = float(np.max(np.abs(a.q_romberg - b.q_romberg))) if a.q_romberg is not None and b.q_romberg is not None else math.nan
                out.append({"a": a.label, "b": b.label, "gap_at_dt": gap, "extrapolated_gap": _finite(extrap), "romberg_gap": _finite(romb)})
        return out

    def to_frame(self) -> "pd.DataFrame":
        """Long format: one row per (engine, dt) with columns engine, integrator, dt, error (rad)."""
        import pandas as pd

        records = [
            {"engine": r.label, "integrator": r.integrator, "dt": h, "error": e}
            for r in self.rows for h, e in zip(r.dts, r.errors)
        ]
        return pd.DataFrame(records, columns=["engine", "integrator", "dt", "error"])

    def to_dict(self) -> dict[str, Any]:
        return {
            "case": self.case.describe(),
            "dts": list(self.dts),
            "control_dt": self.control_dt,
            "reference": {"engine": REFERENCE_ENGINE, "integrator": REFERENCE_INTEGRATOR,
                          "accuracy": _finite(self.reference_accuracy), "settings": self.reference_settings},
            "engines": self.summary(),
            "pairs": self.pairs(),
            "wall_time_s": self.wall_time_s,
        }


# ---------------------------------------------------------------------------------------------------------
# the study

#: run(engine, dt=..., control_dt=..., integrator=..., **options) -> object with .t (K,), .q (K, n), .status
Runner = Callable[..., Any]


def _case_runner(case: ConvergeCase) -> Runner:
    """A runner that simulates ``case`` with ``harness.simulate``."""
    import controllers
    from harness.loop import simulate

    def run(engine: str, *, dt: float, control_dt: float, integrator: str, **options):
        if case.controller is None:
            controller = _ZeroTorque()
            q_ref = np.zeros(case.plant.n)
        else:
            params = dict(case.controller["params"])
            if "gamma_fraction" in params:
                params["gamma"] = float(params.pop("gamma_fraction")) * controllers.gamma_bound(case.plant, control_dt)
            controller = controllers.make_controller(case.controller["type"], **params)
            q_ref = np.array(case.target)
        settings = {**dict(case.engine_settings), **options, "integrator": integrator}
        return simulate(
            case.plant, engine, controller, q_ref=q_ref, duration=case.duration, dt=dt, control_dt=control_dt,
            q0=case.q0, qd0=case.qd0, torque_limits=case.torque_limits, noise_std=case.noise_std,
            quantization=case.quantization, seed=case.seed, **settings,
        )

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


def order_for_extrapolation(order_finest: float, order_fit: float) -> float:
    """The finest pair's order rounded to an integer if within ``ORDER_SNAP`` of it, else the fitted order."""
    if math.isfinite(order_finest) and round(order_finest) >= 1 and abs(order_finest - round(order_finest)) <= ORDER_SNAP:
        return float(round(order_finest))
    return order_fit


def richardson(q_coarse: np.ndarray, q_fine: np.ndarray, ratio: float, order: float) -> np.ndarray:
    """q(h/r) + (q(h/r) - q(h)) / (r^p - 1): the dt -> 0 extrapolation of a method of order p."""
    return q_fine + (q_fine - q_coarse) / (ratio ** order - 1.0)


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
    from harness.loop import LoopError, control_substeps

    started = time.perf_counter()
    if not isinstance(levels, int) or levels < 2:
        raise ConvergeError(f"levels = {levels!r}; a convergence study needs at least 2 time steps")
    if not (dt > 0 and math.isfinite(dt)):
        raise ConvergeError(f"dt = {dt!r} s must be > 0")
    if callable(case_spec_or_callable) and not isinstance(case_spec_or_callable, (ConvergeCase, Mapping)):
        run = case_spec_or_callable
        import plants as plants_pkg

        the_plant = plants_pkg.get(plant) if isinstance(plant, str) else plant
        case = ConvergeCase(plant=the_plant, q0=(), qd0=(), duration=duration or math.nan,
                            label=getattr(run, "__name__", "custom"), custom=True)
    else:
        case = resolve_case(case_spec_or_callable)
        if duration is not None:
            case = replace(case, duration=float(duration))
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

    reference = run(REFERENCE_ENGINE, dt=control_dt, control_dt=control_dt, integrator=REFERENCE_INTEGRATOR,
                    reference_rtol=reference_rtol, reference_atol=reference_atol)
    if getattr(reference, "status", "ok") != "ok":
        raise ConvergeError(f"the continuous reference diverged: {getattr(reference, 'message', '')}")
    q_ref = np.asarray(reference.q)
    accuracy = math.nan
    if reference_check:
        # tighter tolerances AND at least 4 steps per control period: a different discretisation, so the
        # difference measures the reference's error (DOP853 often takes one step per period, which a
        # tighter tolerance alone would not change)
        tight = run(REFERENCE_ENGINE, dt=control_dt, control_dt=control_dt, integrator=REFERENCE_INTEGRATOR,
                    reference_rtol=max(reference_rtol / 100, 2.3e-14), reference_atol=reference_atol / 100,
                    reference_max_step=control_dt / 4)
        accuracy = float(np.max(np.abs(np.asarray(tight.q) - q_ref)))

    rows = []
    for label in labels:
        name, integrator = parse_engine(label)
        row = EngineConvergence(label=_row_label(name, integrator), engine=name, integrator=integrator, dts=dts, errors=[math.nan] * levels)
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
            row.message = (f"errors reach {min(row.errors):.1e} rad, near the round-off floor (< {ROUNDOFF_FLOOR:g} rad): order and "
                           "extrapolation may be unreliable; use a coarser dt")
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
        case=case, dts=dts, control_dt=control_dt, t=np.asarray(reference.t), reference_q=q_ref, rows=rows,
        reference_accuracy=accuracy, reference_settings=getattr(reference, "settings", {}).get("engine", {}),
        wall_time_s=time.perf_counter() - started,
    )


# ---------------------------------------------------------------------------------------------------------
# presentation


def converge_table(result: ConvergenceResult) -> "pd.DataFrame":
    """One row per engine: engine, integrator, status, one ``error@dt`` column per level (rad), order
    (least-squares), order_finest, order_used, residual, residual_coarse and residual_romberg (rad),
    numerical (rad)."""
    import pandas as pd

    columns = ["engine", "integrator", "status", *[f"error@{h:g}" for h in result.dts], "order", "order_finest",
               "order_used", "residual", "residual_coarse", "residual_romberg", "numerical"]
    rows = [{k: v for k, v in s.items() if k in columns} for s in result.summary()]
    return pd.DataFrame(rows, columns=columns)


def converge_figure(result: ConvergenceResult, path: str | Path) -> Path:
    """A log-log figure of error vs dt per engine row, with slope-1 and slope-4 guides and each row's
    extrapolated modelling residual as a dotted line. ``path`` is a file, or a folder (then
    ``converge.png`` inside it). Returns the file written."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix == "" or path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        path = path / "converge.png"
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
    h = np.asarray(result.dts)
    fig, ax = plt.subplots(figsize=(7.0, 5.0), constrained_layout=True)
    finite = []
    markers = ("o", "s", "^", "D", "v", "P", "X")
    for i, row in enumerate(result.rows):
        e = np.asarray(row.errors, dtype=float)
        good = np.isfinite(e) & (e > 0)
        if not good.any():
            continue
        color = f"C{i % 10}"
        order = f", p = {row.order:.2f}" if math.isfinite(row.order) else ""
        # rows often coincide (every Euler engine): shrinking open markers keep each one visible
        ax.loglog(h[good], e[good], linestyle="-", marker=markers[i % len(markers)], markersize=11 - 1.2 * (i % 6),
                  markerfacecolor="none", linewidth=2.2 - 0.3 * (i % 6), color=color, label=f"{row.label}{order}")
        finite.extend(e[good])
        if math.isfinite(row.residual) and row.residual > 0:
            ax.axhline(row.residual, color=color, linestyle=":", linewidth=1)
            finite.append(row.residual)
    if finite:
        lo, hi = min(finite), max(finite)
        h0 = h[0]
        for slope, style in ((1, "--"), (4, "-.")):
            guide = hi / 5 * (h / h0) ** slope  # below the largest error, so data do not hide it
            ax.loglog(h, guide, color="0.5", linestyle=style, linewidth=1, label=f"slope {slope}")
        ax.set_ylim(max(lo / 10, 1e-17), hi * 10)
    if math.isfinite(result.reference_accuracy) and result.reference_accuracy > 0:
        ax.axhline(result.reference_accuracy, color="k", linestyle=":", linewidth=1, label="reference accuracy")
    ax.set_xlabel("physics time step dt (s)")
    ax.set_ylabel("max |q - q_reference| over control ticks and joints (rad)")
    ax.set_title(f"Convergence to the continuous reference: {result.case.label}\n"
                 f"{result.case.kind}, control period {result.control_dt:g} s; dotted: extrapolated residual", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def converge_cli(
    target: str,
    dt: float = 1e-3,
    levels: int = 4,
    engines: list[str] | None = None,
    fmt: str = "table",
    out: str | None = None,
    duration: float | None = None,
) -> int:
    """``simxval converge CASE_OR_EXPERIMENT``: print the table (rich) or JSON (``fmt="json"``: a list of
    objects with engine, integrator, order, residual, errors...); with ``out`` (a folder) also write
    ``converge.png``, ``converge.json`` (the full result) and ``converge.csv`` (the long frame). Returns 0."""
    if fmt not in ("table", "json"):
        raise ConvergeError(f"format {fmt!r}; use 'table' or 'json'")
    result = converge(target, engines=engines or None, dt=dt, levels=levels, duration=duration)
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        converge_figure(result, folder / "converge.png")
        (folder / "converge.json").write_text(json.dumps(result.to_dict(), indent=2, default=str))
        result.to_frame().to_csv(folder / "converge.csv", index=False)
    if fmt == "json":
        print(json.dumps(result.summary(), indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    def fmt_num(x, spec=".2e"):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)

    table = Table(title=f"{result.case.label}: {result.case.kind}, {result.case.duration:g} s, control period {result.control_dt:g} s "
                        f"(error = max |q - q_reference| at control ticks, rad)")
    table.add_column("engine")
    for h in result.dts:
        table.add_column(f"dt={h:g}", justify="right")
    for name in ("order", "p finest", "residual (rad)", "romberg (rad)", "numerical (rad)", "status"):
        table.add_column(name, justify="right")
    for s in result.summary():
        table.add_row(
            s["engine"], *[fmt_num(e) for e in s["errors"]], fmt_num(s["order"], ".2f"), fmt_num(s["order_finest"], ".2f"),
            fmt_num(s["residual"]), fmt_num(s["residual_romberg"]), fmt_num(s["numerical"]), s["status"] + (" *" if s.get("message") else ""),
        )
    console = Console()
    if not console.is_terminal:  # piped: do not squeeze the table into 80 columns
        console = Console(width=200)
    console.print(table)
    for s in result.summary():
        if s.get("message"):
            console.print(f"* {s['engine']}: {s['message']}")
    pairs = [p for p in result.pairs() if p["extrapolated_gap"] is not None]
    if pairs:
        gaps = Table(title="cross-engine gap (rad): at the coarsest dt and extrapolated to dt -> 0", title_justify="left")
        for name in ("a", "b", "at dt", "dt -> 0", "dt -> 0 (romberg)"):
            gaps.add_column(name, justify="left" if name in ("a", "b") else "right")
        for p in pairs:
            gaps.add_row(p["a"], p["b"], fmt_num(p["gap_at_dt"]), fmt_num(p["extrapolated_gap"]), fmt_num(p["romberg_gap"]))
        console.print(gaps)
    console.print(f"reference: Pinocchio + DOP853; accuracy (vs a 100x tighter run) {fmt_num(result.reference_accuracy)} rad; "
                  f"wall time {result.wall_time_s:.1f} s")
    if out is not None:
        console.print(f"wrote {Path(out) / 'converge.png'}, converge.json, converge.csv")
    return 0
