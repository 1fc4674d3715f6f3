"""Experiments as data: a TOML file that expands into cases (plants x scenarios x controllers x engines x seeds).

This module holds the parsed experiment (:class:`Experiment`), :func:`parse`, :func:`load` and
:func:`experiment_names`; the flow behind them is split by what it does:

- ``harness.spec.schema``: the file's schema, :data:`SCHEMA` (every key with its type, unit, default and an
  example; ``docs/experiments.md`` is generated from it), and :class:`ExperimentError`;
- ``harness.spec.defaults``: the defaults of the scenario keys, stated once;
- ``harness.spec.validate``: the checks of a parsed file. Every key is checked when the file is parsed; unknown
  keys, wrong types and impossible values are one-line errors naming the file and the key;
- ``harness.spec.expand``: declared values -> cases (:func:`resolve_controller`, the one case builder);
- ``harness.spec.identity``: the hashes that name cases and plants (:func:`plant_digest`).

Their public names are re-exported here. A short example::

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

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from harness.spec.cases import CaseSpec
from harness.spec.defaults import DEFAULT_AUDIT, DEFAULT_REPEAT_NOISE_FREE_SEEDS
from harness.spec.expand import resolve_controller, resolve_controller_params, scenario_cases, scenario_plant
from harness.spec.identity import digest, legacy_plant_digest, plant_digest, plant_source, safe_name
from harness.spec.schema import (
    GAMMA_SHAPES,
    MAX_SEED,
    MIN_LOGGED_SAMPLES,
    SCHEMA,
    TABLES,
    TIME_STEP_KEYS,
    URDF_KEYS,
    ExperimentError,
    Key,
)
from harness.spec.validate import (
    check_controller,
    check_engines,
    check_name,
    check_scenario,
    check_seeds,
    check_table,
    check_tables,
    check_tolerances,
)
from harness.verdict.metrics import Tolerances

#: The names other modules and users import from here (each defined in the module named beside it above).
__all__ = [
    "GAMMA_SHAPES",
    "MAX_SEED",
    "MIN_LOGGED_SAMPLES",
    "SCHEMA",
    "TABLES",
    "TIME_STEP_KEYS",
    "URDF_KEYS",
    "Case",
    "Experiment",
    "ExperimentError",
    "Key",
    "experiment_names",
    "legacy_plant_digest",
    "load",
    "parse",
    "plant_digest",
    "plant_source",
    "resolve_controller",
    "resolve_controller_params",
    "safe_name",
]

#: The case class the runner works with (a typed, hashed spec).
Case = CaseSpec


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
    #: run a noise-free case once per seed (``[experiment] repeat_noise_free_seeds``); by default its first seed only
    repeat_noise_free_seeds: bool = DEFAULT_REPEAT_NOISE_FREE_SEEDS

    def plants(self) -> dict[str, Any]:
        """Scenario name -> Plant."""
        return {s["name"]: scenario_plant(s, self.base_dir, self.source) for s in self.scenarios}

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
        ``simxval converge`` and replays all build their cases here; ``harness.spec.expand.scenario_cases``)."""
        return scenario_cases(
            scenario,
            plant,
            experiment=self.name,
            source=self.source,
            controller_tables=self.controllers,
            seeds=self.seeds,
        )


def parse(text: str, source: str = "<string>", base_dir: Path | None = None) -> Experiment:
    """Parse and check an experiment from TOML text (``harness.spec.validate``); ExperimentError (one line naming
    ``source`` and the key) for anything the file gets wrong."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{source}: not valid TOML ({exc})") from None
    for key in data:
        if key not in TABLES:
            raise ExperimentError(f"{source}: unknown top-level key {key!r}; valid: {', '.join(TABLES)}")
    head = check_table(data.get("experiment"), "experiment", "experiment", source)
    check_name(head["name"], "experiment.name", source)
    tolerances = check_table(data.get("tolerances", {}), "tolerances", "tolerances", source)
    check_tolerances(tolerances, "tolerances", source)
    engines = check_engines(head, source)
    seeds = check_seeds(head, source)
    scenarios = check_tables(data, "scenario", source)
    names: set[str] = set()
    for i, scenario in enumerate(scenarios):
        check_scenario(scenario, i, names, engines, source)
    controller_list = check_tables(data, "controller", source)
    labels: set[str] = set()
    for i, controller in enumerate(controller_list):
        check_controller(controller, i, labels, names, source)
    return Experiment(
        name=head["name"],
        source=source,
        description=head.get("description", ""),
        engines=engines,
        seeds=seeds,
        audit=bool(head.get("audit", DEFAULT_AUDIT)),
        tolerances=tolerances,
        scenarios=scenarios,
        controllers=controller_list,
        base_dir=base_dir or Path.cwd(),
        repeat_noise_free_seeds=bool(head.get("repeat_noise_free_seeds", DEFAULT_REPEAT_NOISE_FREE_SEEDS)),
    )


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
