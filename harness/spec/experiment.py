"""Experiments as data: a TOML file that expands into cases (plants x scenarios x controllers x engines x seeds).

The file's schema is :data:`SCHEMA` (every key with its type, unit, default and an example; ``docs/experiments.md``
is generated from it). Every key is checked when the file is parsed; unknown keys, wrong types and impossible
values are one-line errors naming the file and the key. A short example::

    [experiment]
    name = "paper"
    engines = ["dart", "mujoco", "pybullet"]

    [[scenario]]
    name = "step"
    plant = "pendulum3"
    target = [0.5, 0.0, 0.0]
    torque_limits = ["none", "plant"]          # a list of settings is a grid

    [[controller]]
    label = "model_free"
    type = "model_free"
    params = { kp = 25.0, kd = 10.0 }
    grid = { gamma_fraction = [0.25, 0.5] }     # each combination is a case

``gamma_fraction`` (in params or grid) sets ``gamma = gamma_fraction * controllers.gamma_bound(plant,
control_dt)``, so an experiment can span the stable range of any plant. With ``gamma_shape = "inertia"`` (or a
per-joint pattern) the gain is Gamma = s diag M(target) (or s diag(pattern)) and ``gamma_fraction`` is the fraction
of the upper end of that shape's predicted window (``controllers.gamma_window``); ``gamma = "best"`` takes the
shape's fastest predicted gain (``controllers.gamma_best``) and ``u0 = "gravity"`` the torque g(q0) from the
reference model. These are resolved in one place, :func:`resolve_controller`, and each gain or torque computed from
the model is recorded in the case's ``model_knowledge``. A robot with meshes loads from its URDF with
``package_dirs`` (and ``locked_joints``, ``friction``), paths relative to the experiment file.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from harness.engines.base import MIN_DT
from harness.spec.cases import ID_SCHEME, CaseSpec, ControllerSpec, ScenarioSpec, digest, rounded
from harness.verdict.metrics import Tolerances

#: The case class the runner works with (a typed, hashed spec).
Case = CaseSpec


class ExperimentError(ValueError):
    """An experiment file or name that cannot be used."""


# ---------------------------------------------------------------------------------------------------------
# the schema


@dataclass(frozen=True)
class Key:
    """One key of the experiment file: TOML type(s), unit, default, what it does, an example value."""

    name: str
    types: tuple[type, ...]
    doc: str
    default: str = ""
    unit: str = ""
    example: str = ""
    required: bool = False

    @property
    def type_names(self) -> str:
        return "/".join(
            {"str": "string", "list": "array", "dict": "table", "int": "integer", "float": "float", "bool": "boolean"}[
                t.__name__
            ]
            for t in self.types
        )


_NUMBER = (int, float)
#: The fewest logged samples a run with log_every > 1 may keep (the verdict compares positions at those samples).
MIN_LOGGED_SAMPLES = 100
#: Keys refused inside a scenario's engine_settings: the scenario's own dt and control_dt are the time steps (an
#: engine_settings dt would run the engines at another step than the spec, cases.parquet and the report say).
TIME_STEP_KEYS = ("dt", "control_dt")

SCHEMA: dict[str, tuple[Key, ...]] = {
    "experiment": (
        Key(
            "name",
            (str,),
            "Name of the experiment; the default output folder is reports/<name>.",
            required=True,
            example='"paper"',
        ),
        Key("description", (str,), "One line for the report.", example='"Fig. 1 on every engine"'),
        Key(
            "engines",
            (list,),
            "Engines to run every case on (any registered engine).",
            default="every registered simulator",
            example='["dart", "mujoco", "pybullet"]',
        ),
        Key(
            "seeds",
            (list,),
            "Noise seeds; each seed is a case. Integers in [0, 2^63).",
            default="[0]",
            example="[0, 1, 2]",
        ),
        Key(
            "audit",
            (bool,),
            "Write the full model audit (20 random states per plant and engine) to audit.json "
            "and the report. A short audit gates every (plant, engine) pair anyway.",
            default="false",
            example="true",
        ),
    ),
    "tolerances": (
        Key(
            "q_max_dev",
            _NUMBER,
            "Largest allowed pairwise max |q_a - q_b| over a run.",
            default="1e-8",
            unit="rad",
            example="1e-8",
        ),
        Key(
            "metric_rel_spread",
            _NUMBER,
            "Metrics agree when max - min <= this x |mean| ...",
            default="1e-6",
            example="1e-6",
        ),
        Key(
            "metric_abs_floor",
            _NUMBER,
            "... or <= this absolute floor (the metric's own unit), for values near 0.",
            default="1e-8",
            example="1e-8",
        ),
        Key(
            "status_time_dev",
            _NUMBER,
            "Cases that diverge on every engine agree when their divergence times differ by at most this.",
            default="0.01",
            unit="s",
            example="0.01",
        ),
    ),
    "scenario": (
        Key("name", (str,), "Unique name of the scenario.", required=True, example='"step"'),
        Key("description", (str,), "One line for the report.", example='"0.5 rad step of joint 1"'),
        Key(
            "plant", (str,), "A registered plant (`simxval list`). Give plant or urdf, not both.", example='"pendulum3"'
        ),
        Key(
            "urdf",
            (str,),
            "A URDF file, relative to the experiment file. Give plant or urdf, not both.",
            example='"robots/arm.urdf"',
        ),
        Key(
            "package_dirs",
            (list,),
            "Folders searched for package:// meshes of the urdf (each holds the package "
            "folders), relative to the experiment file. Only with urdf.",
            default="[]",
            example='["robots/share"]',
        ),
        Key(
            "locked_joints",
            (dict,),
            "Joints of the urdf welded at a position before anything simulates it (grippers, fingers): a finite "
            "number within the joint's URDF limits (within +-1e6 for a joint without limits). Only with urdf.",
            default="{}",
            unit="rad (m for prismatic)",
            example="{ finger_joint1 = 0.0 }",
        ),
        Key(
            "friction",
            (str,),
            '"refuse" (a urdf with Coulomb friction is an error: engines model it differently) '
            'or "drop" (removed on every engine and in the reference, and recorded). Only with urdf.',
            default='"refuse"',
            example='"drop"',
        ),
        Key(
            "damping",
            (str,),
            '"keep" (the urdf\'s joint damping is applied by the harness as -damping * qd on every engine and in '
            'the reference) or "drop" (removed on every engine and in the reference, and recorded). Kept damping '
            "c on a joint of effective inertia m diverges when c dt / m > 2 (plants.check_damping). Only with urdf.",
            default='"keep"',
            example='"drop"',
        ),
        Key(
            "q0",
            (list,),
            "Initial joint positions (projected onto the constraints if any).",
            default="the plant's",
            unit="rad",
            example="[0.0, 0.0, 0.0]",
        ),
        Key(
            "target",
            (list,),
            "The step target (projected onto the constraints if any).",
            required=True,
            unit="rad",
            example="[0.5, 0.0, 0.0]",
        ),
        Key(
            "duration", _NUMBER, "Simulated time; at least one control period.", default="5.0", unit="s", example="5.0"
        ),
        Key("dt", _NUMBER, "Physics time step.", default="1e-3", unit="s", example="1e-3"),
        Key("control_dt", _NUMBER, "Control period, a whole multiple of dt.", default="dt", unit="s", example="1e-3"),
        Key(
            "torque_limits",
            (str, list),
            '"none", "plant" (the plant\'s limits), "urdf" (the effort limits written in the plant\'s URDF, '
            "recorded in each case as numbers; an effort of 0 or none on a joint is an error) or one limit per "
            "joint; a list of these is a grid. Applied by the harness, unknown to the controller.",
            default='"none"',
            unit="N m",
            example='["none", "plant"]',
        ),
        Key(
            "noise_std",
            (int, float, list),
            "Std of the Gaussian position noise; a list is a grid.",
            default="0.0",
            unit="rad",
            example="1e-4",
        ),
        Key(
            "quantization",
            (int, float, list),
            "Sensor resolution (0 = none); a list is a grid.",
            default="0.0",
            unit="rad",
            example="1e-5",
        ),
        Key(
            "engine_settings",
            (dict,),
            "EngineSettings fields (integrator, gravity, ...) and engine options "
            "(<engine>_<option>); unknown keys are errors.",
            default="{}",
            example="{ mujoco_solref = [0.002, 1.0] }",
        ),
        Key(
            "tolerances",
            (dict,),
            "Overrides of [tolerances] for this scenario's verdicts.",
            default="{}",
            example="{ q_max_dev = 1e-3 }",
        ),
        Key(
            "tracking_error",
            _NUMBER,
            "Tracking verdict: the band max |q - q_ref| must stay within from "
            "tracking_time to the end of the run (column `tracking`: tracked / not tracking).",
            default="1e-3",
            unit="rad",
            example="1e-4",
        ),
        Key(
            "tracking_time",
            _NUMBER,
            "Tracking verdict: the time from which the error must stay in the band.",
            default="0.8 x duration",
            unit="s",
            example="4.0",
        ),
        Key(
            "log_every",
            (int,),
            "Keep every N-th control tick (and the last) in a case's stored trajectory and in "
            "memory while it runs: bounds both for long runs. Metrics and the cross-engine verdict are computed from "
            "the kept ticks, so N may be at most the run's control ticks and must leave at least "
            f"{MIN_LOGGED_SAMPLES} samples (every tick of a shorter run: N = 1). Recorded as the case's "
            "settings.loop.log_every.",
            default="1",
            unit="control ticks",
            example="10",
        ),
    ),
    "controller": (
        Key(
            "label", (str,), "Unique label of the controller in this experiment.", required=True, example='"model_free"'
        ),
        Key("type", (str,), "A registered controller (`simxval list`).", required=True, example='"model_free"'),
        Key("description", (str,), "One line for the report.", example='"the paper\'s eq. 5/20"'),
        Key("scenarios", (list,), "Scenarios this controller runs in.", default="all", example='["step"]'),
        Key(
            "params",
            (dict,),
            "Constructor parameters, and the keys of [controller.params] below that the "
            "experiment resolves from the plant's model first.",
            default="{}",
            example="{ kp = 25.0, kd = 10.0, gamma_fraction = 0.5 }",
        ),
        Key(
            "grid",
            (dict,),
            "Parameters to sweep: each combination of the listed values is a case.",
            default="{}",
            example="{ gamma_fraction = [0.25, 0.5] }",
        ),
        Key(
            "expect",
            (str, list),
            'The outcome the experiment expects of this controller\'s cases: "tracked", "not_tracking", '
            '"diverged" or "mixed" (engines differ) for all of them, or a list of { when = { KEY = VALUE }, '
            "outcome = ... } tables, KEY a grid key of this controller or scenario, the first matching entry "
            "deciding (one without when matches every case). Compared with each group's outcome (verdicts: "
            "expected, as_expected; an unexpected one is printed); a case expected not to track or to diverge gets "
            "no gamma warning. Not part of the case ids.",
            default="nothing declared",
            example='[{ when = { gamma_fraction = 0.1 }, outcome = "not_tracking" }]',
        ),
    ),
    # not a table of its own: keys of a controller's params (or grid) that the experiment turns into constructor
    # parameters from the plant's reference model, per scenario (resolve_controller)
    "controller.params": (
        Key(
            "gamma_fraction",
            _NUMBER,
            "Sets gamma from the model, for a model-free controller. Scalar shape: "
            "gamma = f x gamma_bound(plant, control_dt) at the plant's q0 (the delay-only bound, as in the paper). "
            "Other shapes: Gamma = f x high x shape, high the upper end of the shape's predicted window at the "
            "target (controllers.gamma_window).",
            unit="1",
            example="0.5",
        ),
        Key(
            "gamma_shape",
            (str, list),
            '"scalar" (Gamma = gamma I), "inertia" (Gamma = s diag M(target): the same '
            "window for every joint) or one positive number per joint (Gamma = s diag(pattern)); s comes from "
            'gamma_fraction, gamma = "best" or a number gamma.',
            default='"scalar"',
            example='"inertia"',
        ),
        Key(
            "gamma",
            _NUMBER + (str, list),
            "A number (with gamma_shape: the scale s), one number per joint, a "
            'symmetric positive-definite matrix (a list of rows), or "best": the fastest predicted decay of the '
            "shape that stays stable at twice the gain (controllers.gamma_best).",
            unit="N m/s per rad/s^2 (the scale of inertia: 1/s)",
            example='"best"',
        ),
        Key(
            "u0",
            (str, list),
            'The initial torque: one number per joint, or "gravity" for g(q0) from the reference '
            "model (recorded as model knowledge the controller was given).",
            default="zeros",
            unit="N m",
            example='"gravity"',
        ),
    ),
}

#: The tables of the file (``[[...]]`` for scenario and controller).
TABLES = ("experiment", "tolerances", "scenario", "controller")
#: Scenario keys that only a urdf scenario may give (Plant.from_urdf options).
URDF_KEYS = ("package_dirs", "locked_joints", "friction", "damping")
#: Named gain shapes of ``gamma_shape``.
GAMMA_SHAPES = ("scalar", "inertia")
#: Largest seed (numpy accepts any integer; the cases table stores int64).
MAX_SEED = 2**63 - 1
_CONTROL_CHARACTERS = re.compile(r"[\x00-\x1f\x7f]")


def _keys(table: str) -> dict[str, Key]:
    return {key.name: key for key in SCHEMA[table]}


def _check_table(table: Any, schema: str, where: str, source: str) -> dict:
    if not isinstance(table, dict):
        raise ExperimentError(f"{source}: {where} must be a table")
    allowed = _keys(schema)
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


def _check_name(value: str, where: str, source: str) -> None:
    if not value.strip() or _CONTROL_CHARACTERS.search(value) or len(value) > 200:
        raise ExperimentError(f"{source}: {where} = {value!r} must be 1 to 200 printable characters")


def safe_name(text: str) -> str:
    """``text`` as a file or folder name: letters, digits, ``._-`` kept, anything else replaced, and a short
    hash appended when anything changed, so two names never map to one file (``"a/b"`` -> ``"a_b-3f2c..."``)."""
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:80] or "unnamed"
    return slug if slug == text else f"{slug}-{digest(text)[:8]}"


def _check_tolerances(values: Mapping[str, Any], where: str, source: str) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value >= 0):
            raise ExperimentError(f"{source}: {where}.{name} = {value!r} must be a finite number >= 0")


def _vector(values: Any, n: int, what: str, where: str) -> list[float]:
    from plants.validate import joint_vector

    if not isinstance(values, list):
        raise ExperimentError(f"{where}: {what} = {values!r} must be an array of {n} finite numbers (rad)")
    return joint_vector(values, n, what, error=ExperimentError, where=where).tolist()


def _grid(scenario: Mapping[str, Any], key: str, default: Any) -> list:
    """The values of a grid-able scenario key (a list is a grid; torque_limits' own list form is one value)."""
    value = scenario.get(key, default)
    if key == "torque_limits":
        is_grid = isinstance(value, list) and (not value or not isinstance(value[0], (int, float)))
        return value if is_grid else [value]
    return value if isinstance(value, list) else [value]


def resolve_controller(
    plant, control_dt: float, params: Mapping[str, Any], *, dt: float | None = None, q0=None, target=None
) -> tuple[dict[str, Any], dict[str, str]]:
    """Controller parameters with the model-derived keys resolved, and what the model told the controller.

    The only place that does it (see [controller.params] in :data:`SCHEMA`):

    - ``gamma_fraction`` f with the scalar shape: gamma = f x gamma_bound(plant, control_dt, plant.q0) (unchanged
      since the paper's experiment, so its case ids are too, and not listed as model knowledge, as before);
    - ``gamma_shape`` "inertia" or a per-joint pattern: Gamma = s x shape at ``target`` with s = f x the upper end
      of the shape's window (``gamma_fraction``), the shape's best gain (``gamma = "best"``) or a given number;
    - ``gamma = "best"`` (any shape): ``controllers.gamma_best`` (gain margin 2);
    - ``u0 = "gravity"``: g(q0) from the reference model.

    The window uses the controller's own kp, kd and estimator (default finite_difference), the physics step ``dt``
    (default control_dt) and the linearisation at ``target`` (default plant.q0); ``q0`` defaults to plant.q0.
    Returns (params, model_knowledge: parameter -> how the model gave it). Raises ValueError (ControllerError) for a
    window that cannot be predicted (a nonlinear estimator, a constrained plant, an unstable shape)."""
    import numpy as np

    import controllers

    resolved = dict(params)
    knowledge: dict[str, str] = {}
    start = np.asarray(plant.q0 if q0 is None else q0, dtype=float)
    goal = np.asarray(plant.q0 if target is None else target, dtype=float)
    if isinstance(resolved.get("u0"), str):
        if resolved["u0"] != "gravity":
            raise ValueError(f'u0 = {resolved["u0"]!r}; give one torque per joint (N m) or "gravity"')
        resolved["u0"] = plant.reference().gravity(start).tolist()
        knowledge["u0"] = "g(q0) from the reference model (Pinocchio)"
    shape = resolved.pop("gamma_shape", "scalar")
    fraction = resolved.pop("gamma_fraction", None)
    gamma = resolved.get("gamma")
    if fraction is not None and gamma is not None:
        raise ValueError("give gamma or gamma_fraction, not both")
    scalar = isinstance(shape, str) and shape == "scalar"
    if scalar and fraction is not None:
        resolved["gamma"] = float(fraction) * controllers.gamma_bound(plant, control_dt)
        return resolved, knowledge
    if scalar and gamma != "best":
        return resolved, knowledge
    loop = controllers.closed_loop(
        plant,
        control_dt,
        kp=resolved.get("kp", 1.0),
        kd=resolved.get("kd", 1.0),
        estimator=resolved.get("estimator", "finite_difference"),
        q=goal,
        shape=shape,
        dt=dt,
    )
    name = shape if isinstance(shape, str) else f"pattern {list(shape)}"
    where = "diag M(target)" if shape == "inertia" else ("I" if scalar else "diag(pattern)")
    if gamma == "best":
        scale = loop.best()
        how = f"the best {name} gain of the loop linearised at the target (controllers.gamma_best, margin 2)"
    elif fraction is not None:
        scale = float(fraction) * loop.upper()
        how = f"{float(fraction):g} x the upper end of the {name} shape's window at the target"
    elif isinstance(gamma, (int, float)) and not isinstance(gamma, bool):
        scale = float(gamma)
        how = f"{scale:g} x {where} at the target"
    else:
        raise ValueError(
            f'gamma_shape = {shape!r} needs gamma_fraction, gamma = "best" or a number gamma (the '
            f"scale), got gamma = {gamma!r}"
        )
    value = loop.gain(scale)
    resolved["gamma"] = float(value) if np.ndim(value) == 0 else np.asarray(value).tolist()
    knowledge["gamma"] = f"{how}: {scale:.6g} x {where}"
    return resolved, knowledge


def resolve_controller_params(plant, control_dt: float, params: Mapping[str, Any], **where: Any) -> dict[str, Any]:
    """The parameters of :func:`resolve_controller` (``where``: dt, q0, target), without the model knowledge."""
    return resolve_controller(plant, control_dt, params, **where)[0]


# ---------------------------------------------------------------------------------------------------------
# the parsed experiment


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

    def tolerances_for(self, scenario: Mapping[str, Any] | str) -> Tolerances:
        if isinstance(scenario, str):
            scenario = next(s for s in self.scenarios if s["name"] == scenario)
        return Tolerances(**{**self.tolerances, **scenario.get("tolerances", {})})

    @property
    def folder_name(self) -> str:
        """The experiment's name as a folder name (the default output is ``reports/<folder_name>``)."""
        return safe_name(self.name)

    def experiment_id(self) -> str:
        """A hash of the experiment's name and case groups (not of its engines, so ``--engine`` narrowing keeps
        it, nor of its tolerances, which only the verdicts read): an output folder records it."""
        return digest([self.name, sorted({case.group_id for case in self.cases(self.engines[:1])})])

    def legacy_experiment_id(self) -> str:
        """The id id-scheme 1 gave this experiment (``CaseSpec.legacy_group_id``), for adopting old folders."""
        digests = {name: legacy_plant_digest(plant) for name, plant in self.plants().items()}
        groups = {case.legacy_ids(digests[case.scenario.name])[1] for case in self.cases(self.engines[:1])}
        return digest([self.name, sorted(groups)])

    def cases(self, engines: list[str] | None = None) -> list[CaseSpec]:
        """Expand the matrix into cases, in a stable order; ``engines`` narrows the engine list."""
        chosen = list(dict.fromkeys(engines or self.engines))
        plants_by_scenario = self.plants()
        out: list[CaseSpec] = []
        for scenario in self.scenarios:
            plant = plants_by_scenario[scenario["name"]]
            for base in self.scenario_cases(scenario, plant):
                out.extend(base.with_engine(engine) for engine in chosen)
        return out

    def scenario_cases(self, scenario: Mapping[str, Any], plant) -> list[CaseSpec]:
        """The cases of one scenario table on ``plant``, engine left empty: the one case builder (``simxval run``,
        ``simxval converge`` and replays all build their cases here)."""
        import plants

        where = f"{self.source}: scenario {scenario['name']!r}"
        for key in ("noise_std", "quantization"):
            for value in _grid(scenario, key, 0.0):
                if (
                    not isinstance(value, (int, float))
                    or isinstance(value, bool)
                    or not (value >= 0 and math.isfinite(value))
                ):
                    raise ExperimentError(f"{where}: {key} = {value!r}; it must be a number >= 0 (rad)")
        limit_grid = [
            _urdf_limits(plant, where) if item == "urdf" else item for item in _grid(scenario, "torque_limits", "none")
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
        dt = float(scenario.get("dt", 1e-3))
        control_dt = float(scenario.get("control_dt", dt))
        q0 = _vector(scenario.get("q0", list(plant.q0)), plant.n, "q0", where)
        target = _vector(scenario["target"], plant.n, "target", where)
        declared_q0, declared_target = tuple(q0), tuple(target)
        if plant.constraints:
            q0, target = self._feasible(plant, q0, target, where)
        try:
            plants.check_damping(plant, dt, q0)
        except plants.PlantError as exc:
            raise ExperimentError(f"{where}: {exc}") from None
        scenario_spec = dict(
            name=scenario["name"],
            plant=plant.name,
            urdf=scenario.get("urdf"),
            plant_digest=plant_digest(plant),
            q0=tuple(q0),
            target=tuple(target),
            duration=float(scenario.get("duration", 5.0)),
            dt=dt,
            control_dt=control_dt,
            engine_settings=dict(scenario.get("engine_settings", {})),
            tracking_error=_optional(scenario, "tracking_error"),
            tracking_time=_optional(scenario, "tracking_time"),
            log_every=int(scenario.get("log_every", 1)),
            plant_source=plant_source(plant, registered="urdf" not in scenario),
            declared_q0=declared_q0 if declared_q0 != tuple(q0) else (),
            declared_target=declared_target if declared_target != tuple(target) else (),
        )
        out = []
        for controller in self.controllers:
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
                controller_spec = ControllerSpec(
                    label=controller["label"],
                    type=controller["type"],
                    params=params,
                    grid_point=point,
                    model_knowledge=knowledge,
                    declared=given if given != params else {},
                )
                for noise, quantization, limits in itertools.product(
                    _grid(scenario, "noise_std", 0.0), _grid(scenario, "quantization", 0.0), limit_grid
                ):
                    spec = ScenarioSpec(
                        **scenario_spec,
                        noise_std=float(noise or 0.0),
                        quantization=float(quantization or 0.0),
                        torque_limits=limits if isinstance(limits, str) else tuple(map(float, limits)),
                    )
                    out.extend(
                        CaseSpec(
                            experiment=self.name, scenario=spec, controller=controller_spec, seed=int(seed), engine=""
                        )
                        for seed in self.seeds
                    )
        return out

    @staticmethod
    def _feasible(plant, q0: list[float], target: list[float], where: str) -> tuple[list[float], list[float]]:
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


def _scenario_plant(scenario: Mapping[str, Any], base_dir: Path, source: str):
    import plants

    where = f"{source}: scenario {scenario.get('name')!r}"
    if "urdf" in scenario:
        path = _relative(scenario["urdf"], base_dir)
        options = {
            "package_dirs": [_relative(folder, base_dir) for folder in scenario.get("package_dirs", [])],
            "locked_joints": dict(scenario.get("locked_joints", {})),
            "friction": scenario.get("friction", "refuse"),
            "damping": scenario.get("damping", "keep"),
        }
        for folder in options["package_dirs"]:
            if not folder.is_dir():
                raise ExperimentError(f"{where}: package_dirs: {folder} is not a folder")
        try:  # always the user's file, never a registered plant of the same name
            return plants.Plant.from_urdf(path, name=f"{path.stem} (urdf)", **options)
        except (plants.URDFError, plants.PlantError) as exc:
            raise ExperimentError(f"{where}: {exc}") from None
    if "plant" not in scenario:
        raise ExperimentError(f'{where} needs plant = "NAME" or urdf = "PATH"')
    try:
        return plants.get(scenario["plant"])
    except plants.PlantError as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def _urdf_limits(plant, where: str) -> list[float]:
    """``torque_limits = "urdf"``: the effort limits of the plant's URDF (N m), or a one-line error naming a joint."""
    import plants

    try:
        return list(plants.urdf_torque_limits(plant))
    except plants.PlantError as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def _relative(path: str, base_dir: Path) -> Path:
    """A path of the experiment file: relative to the file's folder unless absolute; ``~`` expanded."""
    candidate = Path(path).expanduser()
    return candidate if candidate.is_absolute() else base_dir / candidate


def _optional(table: Mapping[str, Any], key: str) -> float | None:
    return None if key not in table else float(table[key])


#: Plant fields added after case ids were first published: left out of the digest at their default, so a case
#: keeps its id (and --resume its results) across versions.
_LATER_PLANT_FIELDS = {"friction": "refuse", "damping_policy": "keep"}


def plant_digest(plant) -> str:
    """A hash of everything that defines a plant: the content of the user's URDF, the spec's declared fields
    (joints, torque limits, q0, locked joints, friction policy, constraints) and ``harness.spec.cases.ID_SCHEME`` (the
    code's version of the normalisation), so a case id changes when the model does, not when a path does.

    The normalised URDFs are NOT hashed: they hold inertias merged and rotated with numpy, whose last bits depend on
    the BLAS kernel (pendulum3's normalised file differed between OPENBLAS_CORETYPE=Prescott and Haswell). The one
    derived part of a spec, a constraint's anchor computed by forward kinematics, is hashed rounded to 1e-12 (m)."""
    import hashlib

    description = plant.describe()
    for key in ("urdf", "normalisation", "damping"):  # the path, and what the code derives from the file
        description.pop(key, None)
    for key, default in _LATER_PLANT_FIELDS.items():
        if description.get(key) == default:
            description.pop(key)
    description["constraints"] = rounded(description.get("constraints", []))
    source = hashlib.sha256(Path(plant.urdf).read_bytes()).hexdigest()[:16]
    return digest({"id_scheme": ID_SCHEME, "urdf_sha256": source, **description})


def plant_source(plant, *, registered: bool) -> dict[str, Any]:
    """How to rebuild ``plant`` on any machine that has its files (``ScenarioSpec.build_plant``): a registered
    plant by name, a URDF plant by ``Plant.source()`` (the file's absolute path and SHA-256 and every option of
    ``Plant.from_urdf`` it was loaded with)."""
    return {"registered": plant.name} if registered else plant.source()


def legacy_plant_digest(plant) -> str:
    """The plant digest of id scheme 1 (0.1: the normalised URDF text, exact), by which a folder written then
    names its cases (``harness.spec.cases.CaseSpec.legacy_ids``)."""
    import hashlib

    description = plant.describe()
    description.pop("urdf", None)
    for key, default in _LATER_PLANT_FIELDS.items():
        if description.get(key) == default:
            description.pop(key)
    for key in [k for k in description if k not in _SCHEME1_PLANT_FIELDS]:
        description.pop(key)
    prepared = plant.prepared
    texts = [
        re.sub(r">\s+<", "><", path.read_text().strip()) for path in (prepared.reference_path, prepared.engine_path)
    ]
    return digest({"urdf": hashlib.sha256("".join(texts).encode()).hexdigest()[:16], **description})


#: The fields of ``Plant.describe()`` in 0.1 (id scheme 1).
_SCHEME1_PLANT_FIELDS = (
    "name",
    "joints",
    "torque_limits",
    "q0",
    "qd0",
    "constraints",
    "locked_joints",
    "friction",
    "damping",
    "normalisation",
)


# ---------------------------------------------------------------------------------------------------------
# parsing


def parse(text: str, source: str = "<string>", base_dir: Path | None = None) -> Experiment:
    """Parse and check an experiment from TOML text."""
    from harness.engines import engine_names

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{source}: not valid TOML ({exc})") from None
    for key in data:
        if key not in TABLES:
            raise ExperimentError(f"{source}: unknown top-level key {key!r}; valid: {', '.join(TABLES)}")
    head = _check_table(data.get("experiment"), "experiment", "experiment", source)
    _check_name(head["name"], "experiment.name", source)
    tolerances = _check_table(data.get("tolerances", {}), "tolerances", "tolerances", source)
    _check_tolerances(tolerances, "tolerances", source)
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
    seeds = head.get("seeds", [0])
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r} must be a non-empty list of integers")
    if not all(0 <= s <= MAX_SEED for s in seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r}: each seed must be in [0, 2^63 - 1]")
    if len(set(seeds)) != len(seeds):
        raise ExperimentError(f"{source}: experiment.seeds = {seeds!r} lists a seed twice")
    scenarios = data.get("scenario", [])
    if not isinstance(scenarios, list) or not scenarios:
        raise ExperimentError(f"{source}: an experiment needs at least one [[scenario]]")
    names: set[str] = set()
    for i, scenario in enumerate(scenarios):
        _check_scenario(scenario, i, names, engines, source)
    controller_list = data.get("controller", [])
    if not isinstance(controller_list, list) or not controller_list:
        raise ExperimentError(f"{source}: an experiment needs at least one [[controller]]")
    labels: set[str] = set()
    for i, controller in enumerate(controller_list):
        _check_controller(controller, i, labels, names, source)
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


def _check_scenario(scenario: Any, i: int, names: set[str], engines: list[str], source: str) -> None:
    import plants
    from harness.sim.loop import LoopError, control_substeps

    where = f"scenario[{i}]"
    _check_table(scenario, "scenario", where, source)
    _check_name(scenario["name"], f"{where}.name", source)
    if scenario["name"] in names:
        raise ExperimentError(f"{source}: scenario name {scenario['name']!r} is used twice")
    names.add(scenario["name"])
    _check_table(scenario.get("tolerances", {}), "tolerances", f"{where}.tolerances", source)
    _check_tolerances(scenario.get("tolerances", {}), f"{where}.tolerances", source)
    for key in ("noise_std", "quantization", "torque_limits"):
        value = scenario.get(key)
        if isinstance(value, list) and not value:
            raise ExperimentError(f"{source}: {where}.{key} is an empty list; give a value or a non-empty grid")
        if isinstance(value, list) and key != "torque_limits" and len(set(map(str, value))) != len(value):
            raise ExperimentError(f"{source}: {where}.{key} = {value!r} lists a value twice")
    for key in ("duration", "dt", "control_dt"):
        if key in scenario and not (scenario[key] > 0 and math.isfinite(scenario[key])):
            raise ExperimentError(f"{source}: {where}.{key} = {scenario[key]!r} must be > 0")
        if key != "duration" and key in scenario and scenario[key] < MIN_DT:
            raise ExperimentError(
                f"{source}: {where}.{key} = {scenario[key]!r} s is below the smallest time step, {MIN_DT:g} s"
            )
    if "plant" in scenario and "urdf" in scenario:
        raise ExperimentError(
            f"{source}: {where} names both plant = {scenario['plant']!r} and urdf = {scenario['urdf']!r}; give one"
        )
    for key in URDF_KEYS:
        if key in scenario and "urdf" not in scenario:
            raise ExperimentError(
                f'{source}: {where}.{key} is an option of urdf = "PATH" scenarios; a registered plant brings its own'
            )
    folders = scenario.get("package_dirs", [])
    if not all(isinstance(folder, str) and folder for folder in folders):
        raise ExperimentError(f"{source}: {where}.package_dirs = {folders!r} must be a list of folder paths (strings)")
    for joint, position in scenario.get("locked_joints", {}).items():
        if isinstance(position, bool) or not isinstance(position, (int, float)) or not math.isfinite(position):
            raise ExperimentError(
                f"{source}: {where}.locked_joints.{joint} = {position!r} must be a finite number "
                "(rad, or m for a prismatic joint)"
            )
    if scenario.get("friction", "refuse") not in ("refuse", "drop"):
        raise ExperimentError(
            f'{source}: {where}.friction = {scenario["friction"]!r}; use "refuse" (the default) or "drop"'
        )
    for key in ("tracking_error", "tracking_time"):
        value = scenario.get(key)
        if value is not None and not (math.isfinite(value) and (value > 0 if key == "tracking_error" else value >= 0)):
            raise ExperimentError(
                f"{source}: {where}.{key} = {value!r} must be a finite number "
                f"{'> 0 (rad)' if key == 'tracking_error' else '>= 0 (s)'}"
            )
    if "plant" in scenario and scenario["plant"] not in plants.names():
        try:
            plants.get(scenario["plant"])
        except plants.PlantError as exc:
            raise ExperimentError(f"{source}: {where}.plant: {exc}") from None
    for item in _grid(scenario, "torque_limits", "none"):
        if isinstance(item, str) and item not in ("none", "plant", "urdf"):
            raise ExperimentError(
                f'{source}: {where}.torque_limits = {item!r}; use "none", "plant", "urdf" or a list of N m'
            )
    dt = float(scenario.get("dt", 1e-3))
    control_dt = float(scenario.get("control_dt", dt))
    try:
        control_substeps(dt, control_dt)
    except LoopError as exc:
        raise ExperimentError(f"{source}: {where}: {exc}") from None
    duration = float(scenario.get("duration", 5.0))
    if duration < control_dt * (1 - 1e-9):
        raise ExperimentError(
            f"{source}: {where}.duration = {duration!r} s is shorter than one control period "
            f"({control_dt:g} s): nothing would be simulated"
        )
    _check_log_every(scenario, duration, control_dt, f"{source}: {where}")
    _check_engine_settings(scenario.get("engine_settings", {}), engines, f"{source}: {where}.engine_settings")


def _check_log_every(scenario: Mapping[str, Any], duration: float, control_dt: float, where: str) -> None:
    """log_every: at most the run's control ticks, and at least MIN_LOGGED_SAMPLES samples kept (the loop keeps
    ticks 0, N, 2N, ... and the last: ``harness.sim.batch.simulate_batch``)."""
    if "log_every" not in scenario:
        return
    every = scenario["log_every"]
    name = f"{where}.log_every = {every!r} (scenario {scenario['name']!r})"
    if not every >= 1:
        raise ExperimentError(f"{name} must be a whole number of control ticks >= 1")
    ticks = int(math.floor(duration / control_dt + 1e-9))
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


def _check_controller(controller: Any, i: int, labels: set[str], scenario_names: set[str], source: str) -> None:
    import controllers

    where = f"controller[{i}]"
    _check_table(controller, "controller", where, source)
    _check_name(controller["label"], f"{where}.label", source)
    if controller["label"] in labels:
        raise ExperimentError(f"{source}: controller label {controller['label']!r} is used twice")
    labels.add(controller["label"])
    known = controllers.controller_names()
    if controller["type"] not in known:
        raise ExperimentError(
            f"{source}: {where}.type: unknown controller {controller['type']!r}; known controllers: {', '.join(known)}"
        )
    for scenario_name in controller.get("scenarios", []):
        if scenario_name not in scenario_names:
            raise ExperimentError(
                f"{source}: {where}.scenarios: unknown scenario {scenario_name!r}; "
                f"scenarios: {', '.join(sorted(scenario_names))}"
            )
    for key, values in controller.get("grid", {}).items():
        if not isinstance(values, list) or not values:
            raise ExperimentError(f"{source}: {where}.grid.{key} must be a non-empty list")
        if len(set(map(repr, values))) != len(values):
            raise ExperimentError(f"{source}: {where}.grid.{key} = {values!r} lists a value twice")
    if "expect" in controller:
        from harness.verdict.metrics import check_expect

        try:
            check_expect(controller["expect"], controller.get("grid", {}), controller.get("scenarios", scenario_names))
        except ValueError as exc:
            raise ExperimentError(f"{source}: {where} ({controller['label']}): {exc}") from None
    combined = {**controller.get("params", {}), **controller.get("grid", {})}
    for shape in _as_grid(combined, "gamma_shape", controller.get("grid", {})):
        if not (
            shape in GAMMA_SHAPES
            or (
                isinstance(shape, list)
                and shape
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in shape)
            )
        ):
            raise ExperimentError(
                f"{source}: {where} ({controller['label']}): gamma_shape = {shape!r}; use "
                f"{', '.join(map(repr, GAMMA_SHAPES))} or one positive number per joint"
            )
    for u0 in _as_grid(combined, "u0", controller.get("grid", {})):
        if isinstance(u0, str) and u0 != "gravity":
            raise ExperimentError(
                f"{source}: {where} ({controller['label']}): u0 = {u0!r}; give one torque per "
                'joint (N m) or "gravity" (g(q0) from the reference model)'
            )
    for gamma in _as_grid(combined, "gamma", controller.get("grid", {})):
        if isinstance(gamma, str) and gamma != "best":
            raise ExperimentError(
                f"{source}: {where} ({controller['label']}): gamma = {gamma!r}; give a number, one "
                'per joint, a matrix or "best"'
            )
    try:  # build one instance now so a wrong parameter fails here, not in a worker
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
        raise ExperimentError(f"{source}: {where} ({controller['label']}): {exc}") from None


def _as_grid(params: Mapping[str, Any], key: str, grid: Mapping[str, Any]) -> list:
    """The values ``key`` takes: its grid list, or its one value in params (none if absent)."""
    if key in grid:
        return list(grid[key])
    return [params[key]] if key in params else []


def experiment_names() -> list[str]:
    """Names of the built-in experiments (files in ``harness/experiment_files/``)."""
    folder = resources.files("harness") / "experiment_files"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | Path) -> Experiment:
    """A built-in experiment by name, or an experiment file by path."""
    candidate = Path(name_or_path)
    names = experiment_names()
    # a folder named like a built-in experiment (say reports/paper, seen from reports/) does not hide it
    is_builtin = str(name_or_path) in names and candidate.suffix != ".toml" and not candidate.is_file()
    if not is_builtin and (candidate.suffix == ".toml" or candidate.exists()):
        if candidate.is_dir():
            raise ExperimentError(
                f"{candidate}: a folder, not an experiment file; give a .toml file or one of the "
                f"built-in experiments: {', '.join(names)}"
            )
        if not candidate.is_file():
            raise ExperimentError(f"{candidate}: experiment file not found")
        try:
            text = candidate.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ExperimentError(f"{candidate}: cannot read the experiment file ({exc})") from None
        return parse(text, source=str(candidate), base_dir=candidate.resolve().parent)
    if str(name_or_path) not in names:
        raise ExperimentError(
            f"unknown experiment {str(name_or_path)!r}; built-in experiments: {', '.join(names)} (or give a .toml path)"
        )
    path = resources.files("harness") / "experiment_files" / f"{name_or_path}.toml"
    return parse(path.read_text(), source=f"experiment {name_or_path!r}", base_dir=Path(str(path)).parent)
