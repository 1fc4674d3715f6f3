"""What a convergence study runs: its case and its engine rows.

Cases (see :func:`resolve_case` and :data:`TARGET_FORMS`): a free swing (the ``zero_torque`` controller from q0,
q'0) or a closed loop with a registered controller, from a simple dict, a stored case (``OUT/cases/<id>`` or its
``case.json``), or one case of an experiment (``"paper:fig1:computed_torque:0"``). Every case is a
:class:`harness.spec.cases.CaseSpec` built by the experiment's own case builder and run by :meth:`CaseSpec.run`
like any case of a sweep.

Engines are given as ``"name"`` (its default integrator, ``"euler"``) or ``"name:integrator"``
(``"mujoco:rk4"``): each is a row of its own (:func:`parse_engine`, :func:`default_engines`).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Union

import numpy as np

if TYPE_CHECKING:
    from harness.spec.cases import CaseSpec
    from plants import Plant

#: The continuous reference: engine and integrator.
REFERENCE_ENGINE = "reference"
REFERENCE_INTEGRATOR = "dop853"
#: Default duration of a free swing (s) when a spec gives none.
DEFAULT_DURATION = 1.0
#: The controller of a free swing.
FREE_SWING_CONTROLLER = "zero_torque"


class ConvergeError(ValueError):
    """A convergence study that cannot be set up (bad case, engine or time-step settings)."""


#: How many cases ``simxval converge EXPERIMENT`` lists (and a CaseChoiceError's message names) unless asked for all.
LISTED_CASES = 24


class CaseChoiceError(ConvergeError):
    """A target that names several cases where a study takes one: ``head`` (what was named and how to choose) and
    ``choices``, one line per case (its selector and what sets it apart). ``simxval converge`` prints them as its
    normal output; the message lists the first :data:`LISTED_CASES`."""

    def __init__(self, head: str, choices: list[str]) -> None:
        self.head, self.choices = head, list(choices)
        more = f"; ... and {len(choices) - LISTED_CASES} more" if len(choices) > LISTED_CASES else ""
        super().__init__(f"{head}: {'; '.join(choices[:LISTED_CASES])}{more}")

    def listing(self, every: bool = False) -> list[str]:
        """Lines to print: the head, one indented line per case (the first :data:`LISTED_CASES` unless ``every``),
        and how many were left out."""
        shown = self.choices if every else self.choices[:LISTED_CASES]
        lines = [f"{self.head}:"] + [f"  {choice}" for choice in shown]
        if len(shown) < len(self.choices):
            lines.append(f"  ... and {len(self.choices) - len(shown)} more (--all lists all {len(self.choices)})")
        return lines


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
    Several cases raise CaseChoiceError listing the selectors to choose from; a bad name or index, ConvergeError."""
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
        raise CaseChoiceError(
            f"{experiment!s} names {len(chosen)} cases; a convergence study takes one, choose it with "
            "EXPERIMENT:SCENARIO:CONTROLLER[:N]",
            [_describe_target(sel, case) for sel, case in chosen],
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
    from harness.results.layout import CASE_RECORD, CASES_FOLDER

    text = str(target)
    path = Path(text)
    if path.is_dir() and (path / CASE_RECORD).is_file():
        path = path / CASE_RECORD
    elif not path.exists() and (path.parent / CASES_FOLDER / path.name / CASE_RECORD).is_file():
        from harness.results.store import RunFolder

        record = RunFolder(path.parent).load_record(path.name)
        if record is None:
            raise ConvergeError(f"{path.parent / CASES_FOLDER / path.name / CASE_RECORD}: not a readable case record")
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
