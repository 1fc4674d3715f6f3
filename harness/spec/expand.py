"""Declared values -> cases: the one case builder (:func:`scenario_cases`: ``simxval run``, ``simxval converge`` and
replays all build their cases here), the one place that turns model-derived controller keys into parameters
(:func:`resolve_controller`), and the plant a scenario names (:func:`scenario_plant`).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from harness.spec.cases import CaseSpec, ControllerSpec, ScenarioSpec
from harness.spec.defaults import SCENARIO_DEFAULTS
from harness.spec.identity import plant_digest, plant_source
from harness.spec.schema import ExperimentError, scenario_grid


def resolve_controller(
    plant, control_dt: float, params: Mapping[str, Any], *, dt: float | None = None, q0=None, target=None
) -> tuple[dict[str, Any], dict[str, str]]:
    """Controller parameters with the model-derived keys resolved, and what the model told the controller.

    The only place that does it (see [controller.params] in ``harness.spec.schema.SCHEMA``):

    - ``gamma_fraction`` f with the scalar shape: gamma = f x gamma_bound(plant, control_dt, plant.q0) (unchanged
      since the paper's experiment, so its case ids are too, and not listed as model knowledge, as before);
    - ``gamma_shape`` "inertia" or a per-joint pattern: Gamma = s x shape at ``target`` with s = f x the upper end
      of the shape's window (``gamma_fraction``), the shape's best gain (``gamma = "best"``) or a given number;
    - ``gamma = "best"`` (any shape): ``controllers.gamma_best`` (gain margin 2);
    - ``u0 = "gravity"``: g(q0) from the reference model.

    The rule is :func:`controllers.model_free.resolve_model_keys` (``ModelFree(gamma="best")`` resolves with it at
    reset): the window uses the controller's own kp, kd and estimator (default finite_difference), the physics step
    ``dt`` (default control_dt) and the linearisation at ``target`` (default plant.q0); ``q0`` defaults to plant.q0.
    Returns (params, model_knowledge: parameter -> how the model gave it). Raises ValueError (ControllerError) for a
    window that cannot be predicted (a nonlinear estimator, a constrained plant, an unstable shape)."""
    from controllers.model_free import resolve_model_keys

    python_only = sorted({"gamma_target", "physics_dt"} & set(params))
    if python_only:  # ModelFree's own reset-time keys: a file resolves the gain here, at the scenario's target and dt
        raise ValueError(
            f"{', '.join(python_only)} is a Python-only argument of ModelFree; an experiment file linearises at the "
            "scenario's target and dt (set those instead)"
        )
    return resolve_model_keys(plant, control_dt, params, dt=dt, q0=q0, target=target)


def resolve_controller_params(plant, control_dt: float, params: Mapping[str, Any], **where: Any) -> dict[str, Any]:
    """The parameters of :func:`resolve_controller` (``where``: dt, q0, target), without the model knowledge."""
    return resolve_controller(plant, control_dt, params, **where)[0]


# ---------------------------------------------------------------------------------------------------------
# the cases of a scenario


def scenario_cases(
    scenario: Mapping[str, Any],
    plant,
    *,
    experiment: str,
    source: str,
    controller_tables: Sequence[Mapping[str, Any]],
    seeds: Sequence[int],
) -> list[CaseSpec]:
    """The cases of one scenario table on ``plant``, engine left empty, for the controller tables ``controller_tables``
    and the noise ``seeds`` of experiment ``experiment`` (read from ``source``): the one case builder. Order: dt (a
    dt grid), controller, its grid points (sorted keys), noise_std x quantization x torque_limits, seed."""
    where = f"{source}: scenario {scenario['name']!r}"
    _check_sensor_grids(scenario, where)
    limit_grid = _torque_limit_grid(scenario, plant, where)
    settings = list(
        itertools.product(
            scenario_grid(scenario, "noise_std", SCENARIO_DEFAULTS.noise_std),
            scenario_grid(scenario, "quantization", SCENARIO_DEFAULTS.quantization),
            limit_grid,
        )
    )
    out = []
    # a dt grid: the cases at each step in turn, each as the same scenario declared with that one dt (so a scalar
    # dt gives exactly the cases, and the ids, it always gave)
    for dt in scenario_grid(scenario, "dt", SCENARIO_DEFAULTS.dt):
        fields = _scenario_fields({**scenario, "dt": dt}, plant, where)
        for controller_spec in _controller_specs(scenario, plant, fields, controller_tables, where):
            for noise, quantization, limits in settings:
                spec = ScenarioSpec(
                    **fields,
                    noise_std=float(noise or 0.0),
                    quantization=float(quantization or 0.0),
                    torque_limits=limits if isinstance(limits, str) else tuple(map(float, limits)),
                )
                out.extend(
                    CaseSpec(
                        experiment=experiment, scenario=spec, controller=controller_spec, seed=int(seed), engine=""
                    )
                    for seed in seeds
                )
    return out


def _check_sensor_grids(scenario: Mapping[str, Any], where: str) -> None:
    """Every noise_std and quantization value a number >= 0 (rad)."""
    for key in ("noise_std", "quantization"):
        for value in scenario_grid(scenario, key, getattr(SCENARIO_DEFAULTS, key)):
            if (
                not isinstance(value, (int, float))
                or isinstance(value, bool)
                or not (value >= 0 and math.isfinite(value))
            ):
                raise ExperimentError(f"{where}: {key} = {value!r}; it must be a number >= 0 (rad)")


def _torque_limit_grid(scenario: Mapping[str, Any], plant, where: str) -> list:
    """The scenario's torque_limits grid on ``plant``: "none", "plant" or n positive N m ("urdf" read from it)."""
    limit_grid = [
        _urdf_limits(plant, where) if item == "urdf" else item
        for item in scenario_grid(scenario, "torque_limits", SCENARIO_DEFAULTS.torque_limits)
    ]
    for item in limit_grid:
        if isinstance(item, list) and (
            len(item) != plant.n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in item)
        ):
            raise ExperimentError(
                f'{where}: torque_limits = {item!r}; give {plant.n} positive numbers (N m), "none" or "plant"'
            )
        if item == "plant" and plant.torque_limits is None:
            raise ExperimentError(f'{where}: torque_limits = "plant" but plant {plant.name!r} has no torque limits')
    return limit_grid


def _scenario_fields(scenario: Mapping[str, Any], plant, where: str) -> dict[str, Any]:
    """The ScenarioSpec fields every case of the scenario shares (all but noise_std, quantization, torque_limits):
    q0 and target projected onto the plant's constraints (the declared ones kept where that changed them)."""
    import plants

    dt = float(scenario.get("dt", SCENARIO_DEFAULTS.dt))
    q0 = _vector(scenario.get("q0", list(plant.q0)), plant.n, "q0", where)
    target = _vector(scenario["target"], plant.n, "target", where)
    declared_q0, declared_target = tuple(q0), tuple(target)
    if plant.constraints:
        q0, target = _feasible(plant, q0, target, where)
    try:
        plants.check_damping(plant, dt, q0)
        plants.check_within_limits(plant, q0)
    except plants.PlantError as exc:
        raise ExperimentError(f"{where}: {exc}") from None
    return dict(
        name=scenario["name"],
        plant=plant.name,
        urdf=scenario.get("urdf"),
        plant_digest=plant_digest(plant),
        q0=tuple(q0),
        target=tuple(target),
        duration=float(scenario.get("duration", SCENARIO_DEFAULTS.duration)),
        dt=dt,
        control_dt=float(scenario.get("control_dt", dt)),
        engine_settings=dict(scenario.get("engine_settings", {})),
        tracking_error=_optional(scenario, "tracking_error"),
        tracking_time=_optional(scenario, "tracking_time"),
        log_every=int(scenario.get("log_every", SCENARIO_DEFAULTS.log_every)),
        plant_source=plant_source(plant, registered="urdf" not in scenario),
        declared_q0=declared_q0 if declared_q0 != tuple(q0) else (),
        declared_target=declared_target if declared_target != tuple(target) else (),
    )


def _controller_specs(
    scenario: Mapping[str, Any],
    plant,
    fields: Mapping[str, Any],
    controller_tables: Sequence[Mapping[str, Any]],
    where: str,
) -> Iterator[ControllerSpec]:
    """Each controller table that runs in the scenario, at each point of its grid (sorted keys), resolved on
    ``plant`` at the scenario's time steps, q0 and target (``fields``)."""
    dt, control_dt = fields["dt"], fields["control_dt"]
    q0, target = list(fields["q0"]), list(fields["target"])
    for controller in controller_tables:
        if "scenarios" in controller and scenario["name"] not in controller["scenarios"]:
            continue
        grid = controller.get("grid", {})
        keys = sorted(grid)
        for values in itertools.product(*(grid[k] for k in keys)):
            point = dict(zip(keys, values))
            given = {**controller.get("params", {}), **point}
            try:
                params, knowledge = resolve_controller(plant, control_dt, given, dt=dt, q0=q0, target=target)
            except ValueError as exc:
                raise ExperimentError(f"{where}: controller {controller['label']!r}: {exc}") from None
            _check_gamma_size(params, controller, plant, where)
            yield ControllerSpec(
                label=controller["label"],
                type=controller["type"],
                params=params,
                grid_point=point,
                model_knowledge=knowledge,
                declared=given if given != params else {},
            )


def _feasible(plant, q0: list[float], target: list[float], where: str) -> tuple[list[float], list[float]]:
    """q0 and target projected onto the plant's constraints."""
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
    return projected["q0"], projected["target"]


def _check_gamma_size(params: Mapping[str, Any], controller: Mapping[str, Any], plant, where: str) -> None:
    """A model-free controller's gamma: a scalar, one value per joint of ``plant`` or an n x n matrix; otherwise an
    ExperimentError naming the file, the scenario and the controller."""
    import numpy as np

    import controllers

    gamma = params.get("gamma")
    cls = controllers.CONTROLLERS.get(controller["type"])
    if (
        gamma is None
        or isinstance(gamma, str)
        or not (isinstance(cls, type) and issubclass(cls, controllers.ModelFree))
    ):
        return
    shape = np.shape(gamma)
    if shape in ((), (plant.n,), (plant.n, plant.n)):
        return
    raise ExperimentError(
        f"{where}: controller {controller['label']!r}: gamma = {gamma!r} has shape {shape}; plant {plant.name!r} has "
        f"{plant.n} joints: give a scalar, {plant.n} values (one per joint) or a {plant.n} x {plant.n} matrix"
    )


def _vector(values: Any, n: int, what: str, where: str) -> list[float]:
    from plants.validate import joint_vector

    if not isinstance(values, list):
        raise ExperimentError(f"{where}: {what} = {values!r} must be an array of {n} finite numbers (rad)")
    return joint_vector(values, n, what, error=ExperimentError, where=where).tolist()


def _urdf_limits(plant, where: str) -> list[float]:
    """``torque_limits = "urdf"``: the effort limits of the plant's URDF (N m), or a one-line error naming a joint."""
    import plants

    try:
        return list(plants.urdf_torque_limits(plant))
    except plants.PlantError as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def _optional(table: Mapping[str, Any], key: str) -> float | None:
    return None if key not in table else float(table[key])


# ---------------------------------------------------------------------------------------------------------
# the plant of a scenario


def scenario_plant(scenario: Mapping[str, Any], base_dir: Path, source: str):
    """The plant a scenario table names: its ``urdf`` (paths relative to ``base_dir``) or its registered ``plant``."""
    import plants
    from plants.environment import SceneError

    where = f"{source}: scenario {scenario.get('name')!r}"
    if "urdf" in scenario:
        path = _relative(scenario["urdf"], base_dir)
        options = {
            "package_dirs": [_relative(folder, base_dir) for folder in scenario.get("package_dirs", [])],
            "locked_joints": dict(scenario.get("locked_joints", {})),
            "friction": scenario.get("friction", SCENARIO_DEFAULTS.friction),
            "damping": scenario.get("damping", SCENARIO_DEFAULTS.damping),
            "limits": scenario.get("limits", SCENARIO_DEFAULTS.limits),
            "collision": scenario.get("collision", SCENARIO_DEFAULTS.collision),
            "environment": scenario.get("environment"),
        }
        for folder in options["package_dirs"]:
            if not folder.is_dir():
                problem = "is a file, not a folder" if folder.exists() else "does not exist"
                raise ExperimentError(
                    f"{where}: package_dirs: {folder} {problem}; give a folder that holds the URDF's packages "
                    "(relative paths are read from the experiment file's folder)"
                )
        try:  # always the user's file, never a registered plant of the same name
            return plants.Plant.from_urdf(path, name=f"{path.stem} (urdf)", **options)
        except (plants.URDFError, plants.PlantError, SceneError) as exc:
            raise ExperimentError(f"{where}: {exc}") from None
    if "plant" not in scenario:
        raise ExperimentError(f'{where} needs plant = "NAME" or urdf = "PATH"')
    try:
        return plants.get(scenario["plant"])
    except plants.PlantError as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def _relative(path: str, base_dir: Path) -> Path:
    """A path of the experiment file: relative to the file's folder unless absolute; ``~`` expanded."""
    candidate = Path(path).expanduser()
    return candidate if candidate.is_absolute() else base_dir / candidate
