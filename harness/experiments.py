"""Experiments as data: a TOML file that expands into cases (plants x scenarios x controllers x engines x seeds).

File layout (every key is checked; unknown keys and wrong types are errors naming the file and the key)::

    [experiment]
    name = "paper"                     # required
    description = "..."
    engines = ["dart", "mujoco", "pybullet"]   # default: the three simulators; any registered engine may be named
    seeds = [0]                        # noise seeds; each seed is a case
    audit = true                       # also audit every plant used, on every engine

    [tolerances]                       # verdict thresholds (harness.metrics.Tolerances)
    q_max_dev = 1e-8                   # rad
    metric_rel_spread = 1e-6

    [[scenario]]
    name = "step"                      # required, unique
    plant = "pendulum3"                # a registered plant, or
    # urdf = "robots/my.urdf"          # a URDF path, relative to this file
    q0 = [0.0, 0.0, 0.0]               # rad; default the plant's
    target = [0.5, 0.0, 0.0]           # rad, the step target (projected onto the constraints if any)
    duration = 5.0                     # s
    dt = 1e-3                          # s, physics step
    control_dt = 1e-3                  # s, control period (a multiple of dt)
    torque_limits = ["none", "plant"]  # "none", "plant" or [N m, ...]; a list of these is a grid
    noise_std = 0.0                    # rad, or a list (grid)
    quantization = 0.0                 # rad, or a list (grid)
    engine_settings = {}               # EngineSettings fields / engine options
    tolerances = { q_max_dev = 1e-3 }  # overrides for this scenario's verdicts

    [[controller]]
    label = "model_free"               # required, unique
    type = "model_free"                # a registered controller (controllers.controller_names())
    scenarios = ["step"]               # default: all scenarios
    params = { kp = 25.0, kd = 10.0, estimator = "finite_difference" }
    grid = { gamma_fraction = [0.25, 0.5] }   # each combination is a case

``gamma_fraction`` (in params or grid) sets ``gamma = gamma_fraction * controllers.gamma_bound(plant,
control_dt)``, so an experiment can span the stable range of any plant.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from harness.metrics import Tolerances


class ExperimentError(ValueError):
    """An experiment file or name that cannot be used."""


_EXPERIMENT_KEYS = {"name": str, "description": str, "engines": list, "seeds": list, "audit": bool}
_SCENARIO_KEYS = {
    "name": str, "plant": str, "urdf": str, "q0": list, "target": list, "duration": (int, float), "dt": (int, float),
    "control_dt": (int, float), "torque_limits": (str, list), "noise_std": (int, float, list),
    "quantization": (int, float, list), "engine_settings": dict, "tolerances": dict, "description": str,
}
_CONTROLLER_KEYS = {"label": str, "type": str, "scenarios": list, "params": dict, "grid": dict, "description": str}
_TOLERANCE_KEYS = {"q_max_dev": (int, float), "metric_rel_spread": (int, float), "metric_abs_floor": (int, float)}


def _check_table(table: Any, allowed: dict[str, Any], where: str, source: str, required: tuple[str, ...] = ()) -> dict:
    if not isinstance(table, dict):
        raise ExperimentError(f"{source}: {where} must be a table")
    for key, value in table.items():
        if key not in allowed:
            raise ExperimentError(f"{source}: unknown key {where}.{key}; valid keys: {', '.join(sorted(allowed))}")
        expected = allowed[key]
        if isinstance(value, bool) and expected is not bool and bool not in (expected if isinstance(expected, tuple) else (expected,)):
            raise ExperimentError(f"{source}: {where}.{key} = {value!r} has the wrong type")
        if not isinstance(value, expected):
            names = "/".join(t.__name__ for t in (expected if isinstance(expected, tuple) else (expected,)))
            raise ExperimentError(f"{source}: {where}.{key} = {value!r} should be {names}")
    for key in required:
        if key not in table:
            raise ExperimentError(f"{source}: {where} needs the key {key!r}")
    return table


@dataclass(frozen=True)
class Case:
    """One run: a fully resolved spec, its stable id and the id of its engine-independent group."""

    spec: dict[str, Any]
    case_id: str
    group_id: str

    @property
    def engine(self) -> str:
        return self.spec["engine"]

    @property
    def label(self) -> str:
        s = self.spec
        return f"{s['scenario']['name']}/{s['controller']['label']}{_params_label(s['controller'].get('grid_point', {}))}"


def _params_label(point: dict[str, Any]) -> str:
    return "".join(f" {k}={v}" for k, v in sorted(point.items()))


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


@dataclass
class Experiment:
    """A parsed, checked experiment file."""

    name: str
    source: str
    description: str
    engines: list[str]
    seeds: list[int]
    audit: bool
    tolerances: dict[str, Any]
    scenarios: list[dict[str, Any]]
    controllers: list[dict[str, Any]]
    base_dir: Path = field(default_factory=Path.cwd)

    def plants(self) -> dict[str, Any]:
        """Scenario name -> Plant."""
        return {s["name"]: _scenario_plant(s, self.base_dir, self.source) for s in self.scenarios}

    def tolerances_for(self, scenario: dict[str, Any]) -> Tolerances:
        merged = {**self.tolerances, **scenario.get("tolerances", {})}
        return Tolerances(**merged)

    def cases(self, engines: list[str] | None = None) -> list[Case]:
        """Expand the matrix into cases, in a stable order; ``engines`` narrows the engine list."""
        import controllers

        chosen = self.engines if not engines else engines
        for engine in chosen:
            if engine not in self.engines and engines is None:
                raise ExperimentError(f"{self.source}: engine {engine!r} is not in experiment.engines")
        plants_by_scenario = self.plants()
        out: list[Case] = []
        for scenario in self.scenarios:
            plant = plants_by_scenario[scenario["name"]]
            digest_of_plant = plant_digest(plant)
            where = f"{self.source}: scenario {scenario['name']!r}"
            for key in ("noise_std", "quantization"):
                values = scenario.get(key, 0.0)
                for value in values if isinstance(values, list) else [values]:
                    if not isinstance(value, (int, float)) or isinstance(value, bool) or not (value >= 0 and math.isfinite(value)):
                        raise ExperimentError(f"{where}: {key} = {value!r}; it must be a number >= 0 (rad)")
            limit_values = scenario.get("torque_limits", "none")
            for item in limit_values if isinstance(limit_values, list) and limit_values and not isinstance(limit_values[0], (int, float)) else [limit_values]:
                if isinstance(item, list) and (len(item) != plant.n or not all(isinstance(v, (int, float)) and v > 0 for v in item)):
                    raise ExperimentError(f"{where}: torque_limits = {item!r}; give {plant.n} positive numbers (N m), \"none\" or \"plant\"")
                if item == "plant" and plant.torque_limits is None:
                    raise ExperimentError(f"{where}: torque_limits = \"plant\" but plant {plant.name!r} has no torque limits")
            grids = {k: scenario[k] if isinstance(scenario.get(k), list) and k != "torque_limits" else [scenario.get(k)] for k in ("noise_std", "quantization")}
            limits = scenario.get("torque_limits", "none")
            limit_grid = limits if isinstance(limits, list) and (not limits or not isinstance(limits[0], (int, float))) else [limits]
            dt = float(scenario.get("dt", 1e-3))
            control_dt = float(scenario.get("control_dt", dt))
            q0 = list(map(float, scenario.get("q0", plant.q0)))
            if len(q0) != plant.n or not all(math.isfinite(v) for v in q0):
                raise ExperimentError(f"{self.source}: scenario {scenario['name']!r} q0 = {q0} must be {plant.n} finite numbers")
            if "target" not in scenario:
                raise ExperimentError(f"{self.source}: scenario {scenario['name']!r} needs a target")
            target = list(map(float, scenario["target"]))
            if len(target) != plant.n or not all(math.isfinite(v) for v in target):
                raise ExperimentError(f"{self.source}: scenario {scenario['name']!r} target = {target} must be {plant.n} finite numbers")
            if plant.constraints:
                from plants.constraints import ConstraintError

                try:
                    model = plant.constraint_model()
                except ConstraintError as exc:
                    raise ExperimentError(f"{where}: {exc}") from None
                projected = {}
                for what, vector in (("q0", q0), ("target", target)):
                    try:
                        projected[what] = model.project(vector).tolist()
                    except ConstraintError as exc:
                        raise ExperimentError(f"{where}: {what} = {vector} cannot be made feasible: {exc}") from None
                q0, target = projected["q0"], projected["target"]
            for controller in self.controllers:
                if "scenarios" in controller and scenario["name"] not in controller["scenarios"]:
                    continue
                grid = controller.get("grid", {})
                keys = sorted(grid)
                for values in itertools.product(*(grid[k] for k in keys)):
                    point = dict(zip(keys, values))
                    params = {**controller.get("params", {}), **point}
                    resolved = dict(params)
                    if "gamma_fraction" in resolved:
                        fraction = float(resolved.pop("gamma_fraction"))
                        resolved["gamma"] = fraction * controllers.gamma_bound(plant, control_dt)
                    for noise, quant, lim in itertools.product(grids["noise_std"], grids["quantization"], limit_grid):
                        for seed in self.seeds:
                            base = {
                                "experiment": self.name,
                                "scenario": {
                                    "name": scenario["name"],
                                    "plant": plant.name,
                                    "urdf": scenario.get("urdf"),
                                    "plant_digest": digest_of_plant,
                                    "q0": q0,
                                    "target": target,
                                    "duration": float(scenario.get("duration", 5.0)),
                                    "dt": dt,
                                    "control_dt": control_dt,
                                    "torque_limits": lim if lim is not None else "none",
                                    "noise_std": float(noise or 0.0),
                                    "quantization": float(quant or 0.0),
                                    "engine_settings": scenario.get("engine_settings", {}),
                                },
                                "controller": {"label": controller["label"], "type": controller["type"], "params": resolved, "grid_point": point},
                                "seed": int(seed),
                            }
                            group = _digest(base)
                            for engine in dict.fromkeys(chosen):
                                spec = {**base, "engine": engine}
                                out.append(Case(spec=spec, case_id=_digest(spec), group_id=group))
        return out


def _scenario_plant(scenario: dict[str, Any], base_dir: Path, source: str):
    import plants

    where = f"{source}: scenario {scenario.get('name')!r}"
    if "urdf" in scenario:
        path = Path(scenario["urdf"])
        path = path if path.is_absolute() else (base_dir / path)
        # always the user's file, never a registered plant of the same name
        name = scenario.get("plant") or f"{path.stem} (urdf)"
        try:
            return plants.Plant.from_urdf(path, name=name)
        except (plants.URDFError, plants.PlantError) as exc:
            raise ExperimentError(f"{where}: {exc}") from None
    if "plant" not in scenario:
        raise ExperimentError(f"{where} needs plant = \"NAME\" or urdf = \"PATH\"")
    try:
        return plants.get(scenario["plant"])
    except plants.UnknownPlantError as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def plant_digest(plant) -> str:
    """A hash of everything that defines a plant's dynamics (normalised URDF content, joints, limits,
    constraints, initial state), so a case id changes when the model does, not when a path does."""
    description = plant.describe()
    description.pop("urdf", None)
    return _digest({"urdf": plant.prepared.reference_path.parent.name, **description})


def parse(text: str, source: str = "<string>", base_dir: Path | None = None) -> Experiment:
    """Parse and check an experiment from TOML text."""
    import controllers
    import plants
    from harness.engines import engine_names

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{source}: not valid TOML ({exc})") from None
    for key in data:
        if key not in ("experiment", "tolerances", "scenario", "controller"):
            raise ExperimentError(f"{source}: unknown top-level key {key!r}; valid: experiment, tolerances, scenario, controller")
    head = _check_table(data.get("experiment"), _EXPERIMENT_KEYS, "experiment", source, required=("name",))
    tolerances = _check_table(data.get("tolerances", {}), _TOLERANCE_KEYS, "tolerances", source)
    known_engines = engine_names(include_reference=True)
    engines = head.get("engines", engine_names())
    for engine in engines:
        if engine not in known_engines:
            raise ExperimentError(f"{source}: experiment.engines: unknown engine {engine!r}; known engines: {', '.join(known_engines)}")
    if not engines:
        raise ExperimentError(f"{source}: experiment.engines is empty; list at least one of {', '.join(known_engines)}")
    if len(set(engines)) != len(engines):
        raise ExperimentError(f"{source}: experiment.engines = {engines!r} lists an engine twice")
    seeds = head.get("seeds", [0])
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r} must be a non-empty list of integers")
    if len(set(seeds)) != len(seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r} lists a seed twice")
    scenarios = data.get("scenario", [])
    if not isinstance(scenarios, list) or not scenarios:
        raise ExperimentError(f"{source}: an experiment needs at least one [[scenario]]")
    names = set()
    for i, scenario in enumerate(scenarios):
        _check_table(scenario, _SCENARIO_KEYS, f"scenario[{i}]", source, required=("name", "target"))
        if scenario["name"] in names:
            raise ExperimentError(f"{source}: scenario name {scenario['name']!r} is used twice")
        names.add(scenario["name"])
        _check_table(scenario.get("tolerances", {}), _TOLERANCE_KEYS, f"scenario[{i}].tolerances", source)
        for key in ("noise_std", "quantization", "torque_limits"):
            if isinstance(scenario.get(key), list) and not scenario[key]:
                raise ExperimentError(f"{source}: scenario[{i}].{key} is an empty list; give a value or a non-empty grid")
            if isinstance(scenario.get(key), list) and len(set(map(str, scenario[key]))) != len(scenario[key]) and key != "torque_limits":
                raise ExperimentError(f"{source}: scenario[{i}].{key} = {scenario[key]!r} lists a value twice")
        for key in ("duration", "dt", "control_dt"):
            if key in scenario and not (scenario[key] > 0 and math.isfinite(scenario[key])):
                raise ExperimentError(f"{source}: scenario[{i}].{key} = {scenario[key]!r} must be > 0")
        if "plant" in scenario and "urdf" not in scenario and scenario["plant"] not in plants.names():
            raise ExperimentError(f"{source}: scenario[{i}].plant: unknown plant {scenario['plant']!r}; known plants: {', '.join(plants.names())}")
        limits = scenario.get("torque_limits", "none")
        for item in limits if isinstance(limits, list) and limits and not isinstance(limits[0], (int, float)) else [limits]:
            if isinstance(item, str) and item not in ("none", "plant"):
                raise ExperimentError(f"{source}: scenario[{i}].torque_limits = {item!r}; use \"none\", \"plant\" or a list of N m")
        from harness.loop import LoopError, control_substeps

        try:
            control_substeps(float(scenario.get("dt", 1e-3)), float(scenario.get("control_dt", scenario.get("dt", 1e-3))))
        except LoopError as exc:
            raise ExperimentError(f"{source}: scenario[{i}]: {exc}") from None
    controller_list = data.get("controller", [])
    if not isinstance(controller_list, list) or not controller_list:
        raise ExperimentError(f"{source}: an experiment needs at least one [[controller]]")
    labels = set()
    known_controllers = controllers.controller_names()
    for i, controller in enumerate(controller_list):
        _check_table(controller, _CONTROLLER_KEYS, f"controller[{i}]", source, required=("label", "type"))
        if controller["label"] in labels:
            raise ExperimentError(f"{source}: controller label {controller['label']!r} is used twice")
        labels.add(controller["label"])
        if controller["type"] not in known_controllers:
            raise ExperimentError(f"{source}: controller[{i}].type: unknown controller {controller['type']!r}; known controllers: {', '.join(known_controllers)}")
        for scenario_name in controller.get("scenarios", []):
            if scenario_name not in names:
                raise ExperimentError(f"{source}: controller[{i}].scenarios: unknown scenario {scenario_name!r}; scenarios: {', '.join(sorted(names))}")
        for key, values in controller.get("grid", {}).items():
            if not isinstance(values, list) or not values:
                raise ExperimentError(f"{source}: controller[{i}].grid.{key} must be a non-empty list")
            if len(set(map(repr, values))) != len(values):
                raise ExperimentError(f"{source}: controller[{i}].grid.{key} = {values!r} lists a value twice")
        try:  # build one instance now so a wrong parameter fails here, not in a worker
            params = {**controller.get("params", {}), **{k: v[0] for k, v in controller.get("grid", {}).items()}}
            if "gamma_fraction" in params:
                params["gamma"] = params.pop("gamma_fraction")
            controllers.make_controller(controller["type"], **params)
        except (TypeError, ValueError) as exc:
            raise ExperimentError(f"{source}: controller[{i}] ({controller['label']}): {exc}") from None
    return Experiment(
        name=head["name"],
        source=source,
        description=head.get("description", ""),
        engines=list(engines),
        seeds=list(seeds),
        audit=bool(head.get("audit", False)),
        tolerances=tolerances,
        scenarios=scenarios,
        controllers=controller_list,
        base_dir=base_dir or Path.cwd(),
    )


def experiment_names() -> list[str]:
    """Names of the built-in experiments (files in ``harness/experiment_files/``)."""
    folder = resources.files("harness") / "experiment_files"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | Path) -> Experiment:
    """A built-in experiment by name, or an experiment file by path."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise ExperimentError(f"{candidate}: experiment file not found")
        return parse(candidate.read_text(), source=str(candidate), base_dir=candidate.resolve().parent)
    names = experiment_names()
    if str(name_or_path) not in names:
        raise ExperimentError(f"unknown experiment {str(name_or_path)!r}; built-in experiments: {', '.join(names)} (or give a .toml path)")
    path = resources.files("harness") / "experiment_files" / f"{name_or_path}.toml"
    return parse(path.read_text(), source=f"experiment {name_or_path!r}", base_dir=Path(str(path)).parent)
