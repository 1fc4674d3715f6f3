"""The checks of a parsed experiment file: every table against :data:`harness.spec.schema.SCHEMA` (unknown keys,
wrong types, missing required keys) and every value that can be judged without building a plant (names, seeds,
engines, time steps, grids, the controller's resolved keys). Each failure is one ExperimentError line naming the
file and the key.
"""

from __future__ import annotations

import math
import re
from typing import Any, Mapping

from harness.engines.settings import MIN_DT
from harness.sim.inputs import control_ticks
from harness.spec.defaults import DEFAULT_SEEDS, SCENARIO_DEFAULTS
from harness.spec.schema import (
    GAMMA_SHAPES,
    MAX_SEED,
    MIN_LOGGED_SAMPLES,
    TIME_STEP_KEYS,
    TORQUE_LIMIT_WORDS,
    URDF_KEYS,
    ExperimentError,
    scenario_grid,
    schema_keys,
)

_CONTROL_CHARACTERS = re.compile(r"[\x00-\x1f\x7f]")


def check_table(table: Any, schema: str, where: str, source: str) -> dict:
    """``table`` if it is a table whose keys are those of ``SCHEMA[schema]``, of their types, required ones given."""
    if not isinstance(table, dict):
        raise ExperimentError(f"{source}: {where} must be a table")
    allowed = schema_keys(schema)
    for name, value in table.items():
        if name not in allowed:
            raise ExperimentError(f"{source}: unknown key {where}.{name}; valid keys: {', '.join(sorted(allowed))}")
        key = allowed[name]
        if (isinstance(value, bool) and bool not in key.types) or not isinstance(value, key.types):
            raise ExperimentError(f"{source}: {where}.{name} = {value!r} should be {key.type_names}")
    for key in allowed.values():
        if key.required and key.name not in table:
            raise ExperimentError(f"{source}: {where} needs the key {key.name!r}")
    return table


def check_name(value: str, where: str, source: str) -> None:
    if not value.strip() or _CONTROL_CHARACTERS.search(value) or len(value) > 200:
        raise ExperimentError(f"{source}: {where} = {value!r} must be 1 to 200 printable characters")


def check_tolerances(values: Mapping[str, Any], where: str, source: str) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value >= 0):
            raise ExperimentError(f"{source}: {where}.{name} = {value!r} must be a finite number >= 0")


# ---------------------------------------------------------------------------------------------------------
# [experiment]


def check_engines(head: Mapping[str, Any], source: str) -> list[str]:
    """``experiment.engines`` (default: every registered simulator), each known and listed once."""
    from harness.engines import engine_names

    known_engines = engine_names(include_reference=True)
    engines = head.get("engines", engine_names())
    for engine in engines:
        if engine not in known_engines:
            raise ExperimentError(
                f"{source}: experiment.engines: unknown engine {engine!r}; known engines: {', '.join(known_engines)}"
            )
    if not engines:
        raise ExperimentError(f"{source}: experiment.engines is empty; list at least one of {', '.join(known_engines)}")
    if len(set(engines)) != len(engines):
        raise ExperimentError(f"{source}: experiment.engines = {engines!r} lists an engine twice")
    return list(engines)


def check_seeds(head: Mapping[str, Any], source: str) -> list[int]:
    """``experiment.seeds``: distinct integers in [0, MAX_SEED]."""
    seeds = head.get("seeds", list(DEFAULT_SEEDS))
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r} must be a non-empty list of integers")
    if not all(0 <= s <= MAX_SEED for s in seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r}: each seed must be in [0, 2^63 - 1]")
    if len(set(seeds)) != len(seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r} lists a seed twice")
    return list(seeds)


def check_tables(data: Mapping[str, Any], table: str, source: str) -> list:
    """The ``[[table]]`` list of the file: at least one."""
    tables = data.get(table, [])
    if not isinstance(tables, list) or not tables:
        raise ExperimentError(f"{source}: an experiment needs at least one [[{table}]]")
    return tables


# ---------------------------------------------------------------------------------------------------------
# [[scenario]]


def check_scenario(scenario: Any, i: int, names: set[str], engines: list[str], source: str) -> None:
    """One ``[[scenario]]`` (the i-th): its keys, name (added to ``names``), plant, grids and time steps."""
    where = f"scenario[{i}]"
    check_table(scenario, "scenario", where, source)
    check_name(scenario["name"], f"{where}.name", source)
    if scenario["name"] in names:
        raise ExperimentError(f"{source}: scenario name {scenario['name']!r} is used twice")
    names.add(scenario["name"])
    check_table(scenario.get("tolerances", {}), "tolerances", f"{where}.tolerances", source)
    check_tolerances(scenario.get("tolerances", {}), f"{where}.tolerances", source)
    here = f"{source}: {where}"
    _check_grids(scenario, here)
    _check_time_steps(scenario, here)
    _check_urdf_options(scenario, here)
    _check_tracking(scenario, here)
    _check_registered_plant(scenario, here)
    _check_torque_limit_words(scenario, here)
    _check_timing(scenario, here)
    _check_engine_settings(scenario.get("engine_settings", {}), engines, f"{here}.engine_settings")


def _check_grids(scenario: Mapping[str, Any], where: str) -> None:
    """noise_std, quantization and torque_limits: no empty grid, no value twice (torque_limits: no empty grid)."""
    for key in ("noise_std", "quantization", "torque_limits"):
        value = scenario.get(key)
        if isinstance(value, list) and not value:
            raise ExperimentError(f"{where}.{key} is an empty list; give a value or a non-empty grid")
        if isinstance(value, list) and key != "torque_limits" and len(set(map(str, value))) != len(value):
            raise ExperimentError(f"{where}.{key} = {value!r} lists a value twice")


def _check_time_steps(scenario: Mapping[str, Any], where: str) -> None:
    """duration, dt and control_dt: finite and > 0, the time steps at least MIN_DT."""
    for key in ("duration", "dt", "control_dt"):
        if key not in scenario:
            continue
        values = scenario[key] if key == "dt" and isinstance(scenario[key], list) else [scenario[key]]
        if key == "dt" and not values:
            raise ExperimentError(f"{where}.dt is an empty list; give a value or a non-empty grid")
        for value in values:
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ExperimentError(f"{where}.{key} = {scenario[key]!r}; give numbers of seconds")
            if not (value > 0 and math.isfinite(value)):
                raise ExperimentError(f"{where}.{key} = {scenario[key]!r} must be > 0")
            if key != "duration" and value < MIN_DT:
                raise ExperimentError(
                    f"{where}.{key} = {scenario[key]!r} s is below the smallest time step, {MIN_DT:g} s"
                )


def _check_urdf_options(scenario: Mapping[str, Any], where: str) -> None:
    """plant or urdf (not both), and the urdf's options (only with a urdf): package_dirs, locked_joints, friction,
    limits, collision, environment."""
    from plants.environment import Environment, SceneError
    from plants.urdf_collision import COLLISION_POLICIES
    from plants.urdf_limits import LIMIT_POLICIES

    if "plant" in scenario and "urdf" in scenario:
        raise ExperimentError(
            f"{where} names both plant = {scenario['plant']!r} and urdf = {scenario['urdf']!r}; give one"
        )
    for key in URDF_KEYS:
        if key in scenario and "urdf" not in scenario:
            raise ExperimentError(
                f'{where}.{key} is an option of urdf = "PATH" scenarios; a registered plant brings its own'
            )
    for i, folder in enumerate(scenario.get("package_dirs", [])):
        if not isinstance(folder, str):
            raise ExperimentError(f"{where}.package_dirs[{i}] = {folder!r} is not a folder path; give a string")
        if not folder.strip():
            raise ExperimentError(
                f"{where}.package_dirs[{i}] = {folder!r} is an empty path; give a folder (relative to the "
                'experiment file\'s folder, or "." for that folder itself)'
            )
    for joint, position in scenario.get("locked_joints", {}).items():
        if isinstance(position, bool) or not isinstance(position, (int, float)) or not math.isfinite(position):
            raise ExperimentError(
                f"{where}.locked_joints.{joint} = {position!r} must be a finite number "
                "(rad, or m for a prismatic joint)"
            )
    if scenario.get("friction", SCENARIO_DEFAULTS.friction) not in ("refuse", "drop"):
        raise ExperimentError(f'{where}.friction = {scenario["friction"]!r}; use "refuse" (the default) or "drop"')
    if scenario.get("limits", SCENARIO_DEFAULTS.limits) not in LIMIT_POLICIES:
        raise ExperimentError(f'{where}.limits = {scenario["limits"]!r}; use "remove" (the default) or "keep"')
    if scenario.get("collision", SCENARIO_DEFAULTS.collision) not in COLLISION_POLICIES:
        raise ExperimentError(
            f'{where}.collision = {scenario["collision"]!r}; use "none" (the default) or "primitives"'
        )
    try:
        environment = Environment.from_dict(scenario.get("environment"))
    except SceneError as exc:
        raise ExperimentError(
            f"{where}.{exc}" if str(exc).startswith("environment") else f"{where}.environment: {exc}"
        ) from None
    if not environment.empty and scenario.get("collision", SCENARIO_DEFAULTS.collision) != "primitives":
        raise ExperimentError(
            f'{where}.environment needs collision = "primitives": without collision shapes nothing can touch it'
        )


def _check_registered_plant(scenario: Mapping[str, Any], where: str) -> None:
    """A registered plant that exists (or that its registry can build)."""
    import plants

    if "plant" in scenario and scenario["plant"] not in plants.names():
        try:
            plants.get(scenario["plant"])
        except plants.PlantError as exc:
            raise ExperimentError(f"{where}.plant: {exc}") from None


def _check_torque_limit_words(scenario: Mapping[str, Any], where: str) -> None:
    for item in scenario_grid(scenario, "torque_limits", SCENARIO_DEFAULTS.torque_limits):
        if isinstance(item, str) and item not in TORQUE_LIMIT_WORDS:
            raise ExperimentError(f'{where}.torque_limits = {item!r}; use "none", "plant", "urdf" or a list of N m')


def _check_tracking(scenario: Mapping[str, Any], where: str) -> None:
    """tracking_error finite and > 0 (rad), tracking_time finite and >= 0 (s)."""
    for key in ("tracking_error", "tracking_time"):
        value = scenario.get(key)
        if value is not None and not (math.isfinite(value) and (value > 0 if key == "tracking_error" else value >= 0)):
            raise ExperimentError(
                f"{where}.{key} = {value!r} must be a finite number "
                f"{'> 0 (rad)' if key == 'tracking_error' else '>= 0 (s)'}"
            )


def _check_timing(scenario: Mapping[str, Any], where: str) -> None:
    """control_dt a whole multiple of dt, at least one control period simulated, log_every within the run."""
    from harness.sim.loop import LoopError, control_substeps

    dts = scenario_grid(scenario, "dt", SCENARIO_DEFAULTS.dt)
    if isinstance(scenario.get("dt"), list):
        if len(set(map(float, dts))) != len(dts):
            raise ExperimentError(f"{where}.dt = {scenario['dt']!r}; a dt grid lists each step once")
        if "control_dt" in scenario:
            raise ExperimentError(f"{where}: a dt grid runs each case at control_dt = dt; give no control_dt")
    for dt in map(float, dts):
        control_dt = float(scenario.get("control_dt", dt))
        try:
            control_substeps(dt, control_dt)
        except LoopError as exc:
            raise ExperimentError(f"{where}: {exc}") from None
        duration = float(scenario.get("duration", SCENARIO_DEFAULTS.duration))
        if duration < control_dt * (1 - 1e-9):
            raise ExperimentError(
                f"{where}.duration = {duration!r} s is shorter than one control period "
                f"({control_dt:g} s): nothing would be simulated"
            )
        _check_log_every(scenario, duration, control_dt, where)


def _check_log_every(scenario: Mapping[str, Any], duration: float, control_dt: float, where: str) -> None:
    """log_every: at most the run's control ticks, and at least MIN_LOGGED_SAMPLES samples kept (the loop keeps
    ticks 0, N, 2N, ... and the last: ``harness.sim.batch.simulate_batch``)."""
    if "log_every" not in scenario:
        return
    every = scenario["log_every"]
    name = f"{where}.log_every = {every!r} (scenario {scenario['name']!r})"
    if not every >= 1:
        raise ExperimentError(f"{name} must be a whole number of control ticks >= 1")
    ticks = control_ticks(duration, control_dt)
    if every > ticks:
        raise ExperimentError(
            f"{name} is more than the run's {ticks} control ticks ({duration:g} s at control_dt {control_dt:g} s)"
        )
    kept = -(-(ticks + 1) // every) + (1 if ticks % every else 0)
    needed = min(MIN_LOGGED_SAMPLES, ticks + 1)
    if kept < needed:
        least = str(needed) if needed == MIN_LOGGED_SAMPLES else f"all {needed} (a run of < {MIN_LOGGED_SAMPLES})"
        raise ExperimentError(
            f"{name} keeps {kept} of the run's {ticks + 1} samples; the verdict needs at least {least}: "
            f"log_every <= {max(1, ticks // (needed - 1))} here"
        )


def _check_engine_settings(settings: Mapping[str, Any], engines: list[str], where: str) -> None:
    """Every engine setting must mean something to an engine of the experiment (see
    ``harness.engines.check_engine_settings``)."""
    from harness import engines as engines_pkg

    for key in TIME_STEP_KEYS:
        if key in settings:
            raise ExperimentError(
                f"{where}.{key} = {settings[key]!r}: the time steps are the scenario's, not an engine setting; set "
                f"{key} = {settings[key]!r} in the scenario itself (engine_settings would override it unrecorded)"
            )
    check = getattr(engines_pkg, "check_engine_settings", None)
    if check is None or not settings:
        return
    for engine in engines:
        try:
            check(engine, settings)
        except (engines_pkg.EngineError, ValueError, TypeError) as exc:
            raise ExperimentError(f"{where}: {exc}") from None


# ---------------------------------------------------------------------------------------------------------
# [[controller]]


def check_controller(controller: Any, i: int, labels: set[str], scenario_names: set[str], source: str) -> None:
    """One ``[[controller]]`` (the i-th): its keys, label (added to ``labels``), type, scenarios, grid, expectation
    and resolved keys, and one instance built from its first grid point so a wrong parameter fails here."""
    where = f"controller[{i}]"
    check_table(controller, "controller", where, source)
    check_name(controller["label"], f"{where}.label", source)
    if controller["label"] in labels:
        raise ExperimentError(f"{source}: controller label {controller['label']!r} is used twice")
    labels.add(controller["label"])
    _check_references(controller, scenario_names, f"{source}: {where}")
    _check_grid(controller.get("grid", {}), f"{source}: {where}.grid")
    named = f"{source}: {where} ({controller['label']})"
    if "expect" in controller:
        from harness.verdict.metrics import check_expect

        try:
            check_expect(controller["expect"], controller.get("grid", {}), controller.get("scenarios", scenario_names))
        except ValueError as exc:
            raise ExperimentError(f"{named}: {exc}") from None
    _check_resolved_keys(controller, named)
    _check_builds(controller, named)


def _check_references(controller: Mapping[str, Any], scenario_names: set[str], where: str) -> None:
    """A registered type, and scenarios of this experiment."""
    import controllers

    known = controllers.controller_names()
    if controller["type"] not in known:
        raise ExperimentError(
            f"{where}.type: unknown controller {controller['type']!r}; known controllers: {', '.join(known)}"
        )
    for scenario_name in controller.get("scenarios", []):
        if scenario_name not in scenario_names:
            raise ExperimentError(
                f"{where}.scenarios: unknown scenario {scenario_name!r}; scenarios: {', '.join(sorted(scenario_names))}"
            )


def _check_grid(grid: Mapping[str, Any], where: str) -> None:
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ExperimentError(f"{where}.{key} must be a non-empty list")
        if len(set(map(repr, values))) != len(values):
            raise ExperimentError(f"{where}.{key} = {values!r} lists a value twice")


def _is_gamma_shape(shape: Any) -> bool:
    """A named shape, or one positive number per joint."""
    return shape in GAMMA_SHAPES or (
        isinstance(shape, list)
        and bool(shape)
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in shape)
    )


def _check_resolved_keys(controller: Mapping[str, Any], where: str) -> None:
    """gamma_shape, u0 and gamma (in params or grid): the values resolve_controller knows."""
    grid = controller.get("grid", {})
    combined = {**controller.get("params", {}), **grid}
    for shape in _as_grid(combined, "gamma_shape", grid):
        if not _is_gamma_shape(shape):
            raise ExperimentError(
                f"{where}: gamma_shape = {shape!r}; use {', '.join(map(repr, GAMMA_SHAPES))} or one positive number "
                "per joint"
            )
    for u0 in _as_grid(combined, "u0", grid):
        if isinstance(u0, str) and u0 != "gravity":
            raise ExperimentError(
                f'{where}: u0 = {u0!r}; give one torque per joint (N m) or "gravity" (g(q0) from the reference model)'
            )
    for gamma in _as_grid(combined, "gamma", grid):
        if isinstance(gamma, str) and gamma != "best":
            raise ExperimentError(f'{where}: gamma = {gamma!r}; give a number, one per joint, a matrix or "best"')


def _check_builds(controller: Mapping[str, Any], where: str) -> None:
    """Build one instance now (first grid point, model-derived keys stood in for) so a wrong parameter fails here,
    not in a worker."""
    import controllers

    try:
        params = {**controller.get("params", {}), **{k: v[0] for k, v in controller.get("grid", {}).items()}}
        if "gamma_fraction" in params and "gamma" in params:
            raise ValueError("give gamma or gamma_fraction, not both")
        if "gamma_fraction" in params:  # any positive gamma builds the instance; the bound comes with the plant
            params["gamma"] = params.pop("gamma_fraction")
        shape = params.pop("gamma_shape", "scalar")
        if params.get("gamma") == "best" or shape != "scalar":  # a scale; the shape comes with the plant
            params["gamma"] = 1.0
        if params.get("u0") == "gravity":
            params["u0"] = None
        controllers.make_controller(controller["type"], **params)
    except (TypeError, ValueError) as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def _as_grid(params: Mapping[str, Any], key: str, grid: Mapping[str, Any]) -> list:
    """The values ``key`` takes: its grid list, or its one value in params (none if absent)."""
    if key in grid:
        return list(grid[key])
    return [params[key]] if key in params else []
