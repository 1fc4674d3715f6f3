"""The experiment file's schema: every key of every table with its TOML type(s), unit, default, what it does and an
example (:data:`SCHEMA`; ``docs/experiments.md`` is generated from it by ``harness.spec.schema_doc``), and the
vocabulary of the file (:data:`TABLES`, :data:`URDF_KEYS`, :data:`GAMMA_SHAPES`, ...).

A default shown here is generated from where it is defined (``harness.spec.defaults`` and the fields of
``harness.verdict.metrics.Tolerances``), never restated.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from harness.spec.defaults import (
    DEFAULT_AUDIT,
    DEFAULT_GAMMA_SHAPE,
    DEFAULT_REPEAT_NOISE_FREE_SEEDS,
    DEFAULT_SEEDS,
    SCENARIO_DEFAULTS,
)
from harness.verdict.metrics import TRACKING_ERROR, TRACKING_TIME_FRACTION, Tolerances


class ExperimentError(ValueError):
    """An experiment file or name that cannot be used."""


def toml_literal(value: Any) -> str:
    """``value`` as the TOML text that gives it, as short as it stays exact (``1e-3`` for 0.001, ``5.0``, ``"none"``,
    ``[0]``, ``false``): how the schema shows a default."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(map(toml_literal, value)) + "]"
    if isinstance(value, float) and value != 0 and abs(value) < 1e-2:
        for digits in range(17):  # the shortest exponent form that reads back as the same float
            mantissa, exponent = f"{value:.{digits}e}".split("e")
            if float(f"{mantissa}e{exponent}") == value:
                return f"{mantissa}e{int(exponent)}"
    return repr(value)


#: The default of each ``[tolerances]`` key, as the schema shows it: the fields of Tolerances.
_TOLERANCE_DEFAULTS = {spec.name: toml_literal(spec.default) for spec in dataclasses.fields(Tolerances)}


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
            "Noise seeds; each seed is a case. Integers in [0, 2^63). A noise-free case (noise_std = 0) does not "
            "depend on its seed: it runs for the first seed only, and its cases.parquet row lists the other seeds "
            "in duplicate_seeds (see repeat_noise_free_seeds).",
            default=toml_literal(list(DEFAULT_SEEDS)),
            example="[0, 1, 2]",
        ),
        Key(
            "repeat_noise_free_seeds",
            (bool,),
            "Run a noise-free case once per seed anyway (each seed's case stored and compared on its own), e.g. to "
            "show that the runs are bit-identical. By default it runs for the first seed only.",
            default=toml_literal(DEFAULT_REPEAT_NOISE_FREE_SEEDS),
            example="true",
        ),
        Key(
            "audit",
            (bool,),
            "Write the full model audit (20 random states per plant and engine) to audit.json "
            "and the report. A short audit gates every (plant, engine) pair anyway.",
            default=toml_literal(DEFAULT_AUDIT),
            example="true",
        ),
    ),
    "tolerances": (
        Key(
            "q_max_dev",
            _NUMBER,
            "Largest allowed pairwise max |q_a - q_b| over a run.",
            default=_TOLERANCE_DEFAULTS["q_max_dev"],
            unit="rad",
            example="1e-8",
        ),
        Key(
            "metric_rel_spread",
            _NUMBER,
            "Metrics agree when max - min <= this x |mean| ...",
            default=_TOLERANCE_DEFAULTS["metric_rel_spread"],
            example="1e-6",
        ),
        Key(
            "metric_abs_floor",
            _NUMBER,
            "... or <= this absolute floor (the metric's own unit), for values near 0.",
            default=_TOLERANCE_DEFAULTS["metric_abs_floor"],
            example="1e-8",
        ),
        Key(
            "status_time_dev",
            _NUMBER,
            "Cases that diverge on every engine agree when their divergence times differ by at most this.",
            default=_TOLERANCE_DEFAULTS["status_time_dev"],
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
            default=toml_literal(SCENARIO_DEFAULTS.friction),
            example='"drop"',
        ),
        Key(
            "damping",
            (str,),
            '"keep" (the urdf\'s joint damping is applied by the harness as -damping * qd on every engine and in '
            'the reference) or "drop" (removed on every engine and in the reference, and recorded). Kept damping '
            "c on a joint of effective inertia m diverges when c dt / m > 2 (plants.check_damping). Only with urdf.",
            default=toml_literal(SCENARIO_DEFAULTS.damping),
            example='"drop"',
        ),
        Key(
            "limits",
            (str,),
            '"remove" (no engine sees the urdf\'s joint position limits) or "keep" (each revolute and prismatic '
            "joint keeps its <limit lower upper>, in the reference model too; only engines declaring joint_limits "
            "run the scenario, and q0 must lie within the limits). Only with urdf.",
            default=toml_literal(SCENARIO_DEFAULTS.limits),
            example='"keep"',
        ),
        Key(
            "collision",
            (str,),
            '"none" (the urdf\'s collision shapes are dropped: the plant is contact-free) or "primitives" (its '
            "sphere, box and cylinder <collision> shapes stay in the engines' model, moved with merged fixed links; "
            "a collision mesh is an error). Only with urdf.",
            default=toml_literal(SCENARIO_DEFAULTS.collision),
            example='"primitives"',
        ),
        Key(
            "environment",
            (dict,),
            'What the urdf\'s collision shapes can touch (needs collision = "primitives"): ground (true: the plane '
            "z = 0), boxes (an array of { name, position, size }: the centre and the full extents along the world "
            "axes, m), friction (the Coulomb coefficient of every contact pair, each engine's combination rule "
            "inverted; default 0.5) and restitution (only 0). Only with urdf; a registered plant brings its own.",
            default="{} (nothing to touch)",
            example="{ ground = true, friction = 0.5 }",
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
            "duration",
            _NUMBER,
            "Simulated time; at least one control period.",
            default=toml_literal(SCENARIO_DEFAULTS.duration),
            unit="s",
            example="5.0",
        ),
        Key(
            "dt",
            (int, float, list),
            "Physics time step; a list is a grid (each case at each step, control_dt then each step: give no "
            "control_dt), e.g. the contact verdict's convergent quantities against the finer step.",
            default=toml_literal(SCENARIO_DEFAULTS.dt),
            unit="s",
            example="1e-3",
        ),
        Key("control_dt", _NUMBER, "Control period, a whole multiple of dt.", default="dt", unit="s", example="1e-3"),
        Key(
            "torque_limits",
            (str, list),
            '"none", "plant" (the plant\'s limits), "urdf" (the effort limits written in the plant\'s URDF, '
            "recorded in each case as numbers; an effort of 0 or none on a joint is an error) or one limit per "
            "joint; a list of these is a grid. Applied by the harness, unknown to the controller.",
            default=toml_literal(SCENARIO_DEFAULTS.torque_limits),
            unit="N m",
            example='["none", "plant"]',
        ),
        Key(
            "noise_std",
            (int, float, list),
            "Std of the Gaussian position noise; a list is a grid.",
            default=toml_literal(SCENARIO_DEFAULTS.noise_std),
            unit="rad",
            example="1e-4",
        ),
        Key(
            "quantization",
            (int, float, list),
            "Sensor resolution (0 = none); a list is a grid.",
            default=toml_literal(SCENARIO_DEFAULTS.quantization),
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
            default=toml_literal(TRACKING_ERROR),
            unit="rad",
            example="1e-4",
        ),
        Key(
            "tracking_time",
            _NUMBER,
            "Tracking verdict: the time from which the error must stay in the band.",
            default=f"{TRACKING_TIME_FRACTION:g} x duration",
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
            default=toml_literal(SCENARIO_DEFAULTS.log_every),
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
            default=toml_literal(DEFAULT_GAMMA_SHAPE),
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
URDF_KEYS = ("package_dirs", "locked_joints", "friction", "damping", "limits", "collision", "environment")
#: Named gain shapes of ``gamma_shape``.
GAMMA_SHAPES = ("scalar", "inertia")
#: Largest seed (numpy accepts any integer; the cases table stores int64).
MAX_SEED = 2**63 - 1
#: The torque_limits words (any other value is one limit per joint, N m).
TORQUE_LIMIT_WORDS = ("none", "plant", "urdf")


def schema_keys(table: str) -> dict[str, Key]:
    """Key name -> Key of one table of :data:`SCHEMA`."""
    return {key.name: key for key in SCHEMA[table]}


def scenario_grid(scenario: Mapping[str, Any], key: str, default: Any) -> list:
    """The values of a grid-able scenario key (a list is a grid; torque_limits' own list form is one value)."""
    value = scenario.get(key, default)
    if key == "torque_limits":
        is_grid = isinstance(value, list) and (not value or not isinstance(value[0], (int, float)))
        return value if is_grid else [value]
    return value if isinstance(value, list) else [value]
