"""Experiment files: expansion into cases, one-line errors naming the file and the key, stable case ids.

Nothing here simulates; parsing builds one controller per [[controller]] and the plants' reference
models (Pinocchio), so the whole file runs in about a second.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import controllers
import plants
import plants.constraints
from harness.spec.experiment import ExperimentError, experiment_names, load, parse

SOURCE = "bad.toml"

GRID = """
[experiment]
name = "grid"
engines = {engines}
seeds = [0, 1]

[[scenario]]
name = "a"
plant = "pendulum1"
target = [0.3]
duration = 0.5
dt = 1e-3
control_dt = 2e-3
torque_limits = ["none", "plant", [2.0]]
noise_std = [0.0, 1e-4]

[[scenario]]
name = "b"
plant = "pendulum2"
target = [0.2, 0.0]
duration = 0.5

[[controller]]
label = "ct"
type = "computed_torque"
scenarios = ["a"]
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ kp = [10.0, 25.0] }}

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0 }}
grid = {{ gamma_fraction = [0.25, 0.5] }}
"""

#: One valid case on one engine; the invalid inputs below are one edit of it.
BASE = """
[experiment]
name = "base"
engines = ["mujoco"]
seeds = [0]

[tolerances]
q_max_dev = 1e-8

[[scenario]]
name = "s"
plant = "pendulum1"
target = [0.3]
duration = 0.2
dt = 1e-3
control_dt = 1e-3

[[controller]]
label = "mf"
type = "model_free"
params = { kp = 25.0, kd = 10.0, gamma_fraction = 0.5, estimator = "finite_difference" }
"""

SECOND_SCENARIO = '\n[[scenario]]\nname = "s"\nplant = "pendulum1"\ntarget = [0.1]\n'
SECOND_CONTROLLER = '\n[[controller]]\nlabel = "mf"\ntype = "pd"\nparams = { kp = 1.0, kd = 1.0 }\n'


def edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def expect_error(text: str, *fragments: str, at_cases: bool = False) -> str:
    """The ExperimentError message of ``text`` (raised by parse, or by cases() if ``at_cases``)."""
    with pytest.raises(ExperimentError) as info:
        experiment = parse(text, source=SOURCE)
        if at_cases:
            experiment.cases()
    message = str(info.value)
    assert "\n" not in message, message
    assert message.startswith(f"{SOURCE}:"), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def test_base_is_valid():
    cases = parse(BASE, source="base.toml").cases()
    assert len(cases) == 1


def test_grid_expands_into_every_combination(engines_toml):
    experiment = parse(GRID.format(engines=engines_toml), source="grid.toml")
    engines = json.loads(engines_toml)
    cases = experiment.cases()
    # a: (ct 2 kp + mf 2 gamma) x 3 torque limits x 2 noise x 2 seeds; b: mf 2 gamma x 2 seeds (ct is a-only)
    groups_a, groups_b = 4 * 3 * 2 * 2, 2 * 2
    assert len(cases) == (groups_a + groups_b) * len(engines)
    assert len({c.case_id for c in cases}) == len(cases)
    by_group: dict[str, list] = {}
    for case in cases:
        by_group.setdefault(case.group_id, []).append(case)
    assert len(by_group) == groups_a + groups_b
    for members in by_group.values():  # a group is the same spec on every engine
        assert sorted(c.engine for c in members) == sorted(engines)
        specs = [{k: v for k, v in c.spec.items() if k != "engine"} for c in members]
        assert all(s == specs[0] for s in specs)
    a = [c.spec for c in cases if c.spec["scenario"]["name"] == "a"]
    b = [c.spec for c in cases if c.spec["scenario"]["name"] == "b"]
    assert {json.dumps(s["scenario"]["torque_limits"]) for s in a} == {'"none"', '"plant"', "[2.0]"}
    assert {s["scenario"]["noise_std"] for s in a} == {0.0, 1e-4}
    assert {s["seed"] for s in a + b} == {0, 1}
    assert {s["controller"]["label"] for s in b} == {"mf"}
    assert {s["controller"]["params"]["kp"] for s in a if s["controller"]["label"] == "ct"} == {10.0, 25.0}
    assert experiment.cases() == cases  # a stable order


@pytest.mark.parametrize("scenario, plant, control_dt", [("a", "pendulum1", 2e-3), ("b", "pendulum2", 1e-3)])
def test_gamma_fraction_resolves_against_the_plant_bound(engines_toml, scenario, plant, control_dt):
    cases = parse(GRID.format(engines=engines_toml), source="grid.toml").cases()
    bound = controllers.gamma_bound(plants.get(plant), control_dt)
    seen = set()
    for case in cases:
        spec = case.spec
        if spec["scenario"]["name"] != scenario or spec["controller"]["label"] != "mf":
            continue
        fraction = spec["controller"]["grid_point"]["gamma_fraction"]
        assert "gamma_fraction" not in spec["controller"]["params"]
        assert spec["controller"]["params"]["gamma"] == fraction * bound
        assert spec["scenario"]["control_dt"] == control_dt
        seen.add(fraction)
    assert seen == {0.25, 0.5}


def test_builtin_experiments_parse():
    assert {"paper", "quick"} <= set(experiment_names())
    quick = load("quick")
    assert len(quick.cases()) == 2 * len(quick.engines)
    paper = load("paper")
    # fig1: (computed torque + 4 model-free gammas) x 2 torque-limit settings; fourbar: 2 rho values
    assert len(paper.cases()) == (5 * 2 + 2) * len(paper.engines)


INVALID = {
    "unknown top-level key": (BASE + "\n[bogus]\nx = 1\n", ["'bogus'", "experiment, tolerances, scenario, controller"]),
    "unknown experiment key": (
        edit('name = "base"', 'name = "base"\ncolour = "red"'),
        ["experiment.colour", "valid keys"],
    ),
    "unknown scenario key": (edit("duration = 0.2", "duration = 0.2\nspeed = 2"), ["scenario[0].speed", "duration"]),
    "unknown controller key": (BASE + "gains = 1\n", ["controller[0].gains", "params"]),
    "unknown tolerance key": (edit("q_max_dev = 1e-8", "q_max = 1e-8"), ["tolerances.q_max", "q_max_dev"]),
    "unknown scenario tolerance key": (
        edit("duration = 0.2", "duration = 0.2\ntolerances = { rel = 1 }"),
        ["scenario[0].tolerances.rel"],
    ),
    "duration is a string": (
        edit("duration = 0.2", 'duration = "5"'),
        ["scenario[0].duration", "'5'", "integer/float"],
    ),
    "duration is a bool": (edit("duration = 0.2", "duration = true"), ["scenario[0].duration", "True"]),
    "engines is a string": (edit('engines = ["mujoco"]', 'engines = "mujoco"'), ["experiment.engines", "array"]),
    "params is a list": (edit("params = {", "params = [1]\nxparams = {"), ["controller[0].params", "table"]),
    "missing experiment name": (edit('name = "base"', 'description = "x"'), ["experiment", "'name'"]),
    "missing experiment table": ("[[scenario]]" + BASE.split("[[scenario]]")[1], ["experiment must be a table"]),
    "missing scenario name": (edit('name = "s"', 'description = "s"'), ["scenario[0]", "'name'"]),
    "missing target": (edit("target = [0.3]", ""), ["scenario[0]", "'target'"]),
    "missing controller label": (edit('label = "mf"', ""), ["controller[0]", "'label'"]),
    "missing controller type": (edit('type = "model_free"', ""), ["controller[0]", "'type'"]),
    "no scenario": (
        BASE.split("[[scenario]]")[0] + "[[controller]]" + BASE.split("[[controller]]")[1],
        ["[[scenario]]"],
    ),
    "no controller": (BASE.split("[[controller]]")[0], ["[[controller]]"]),
    "duplicate scenario name": (
        edit("[[controller]]", SECOND_SCENARIO + "\n[[controller]]"),
        ["scenario name 's' is used twice"],
    ),
    "duplicate controller label": (BASE + SECOND_CONTROLLER, ["controller label 'mf' is used twice"]),
    "unknown plant": (
        edit('plant = "pendulum1"', 'plant = "pendulum9"'),
        ["scenario[0].plant", "'pendulum9'", "pendulum1"],
    ),
    "unknown engine": (
        edit('engines = ["mujoco"]', 'engines = ["mujoco", "gazebo"]'),
        ["experiment.engines", "'gazebo'", "mujoco"],
    ),
    "unknown controller type": (
        edit('type = "model_free"', 'type = "lqr"'),
        ["controller[0].type", "'lqr'", "model_free"],
    ),
    "unknown scenario reference": (
        BASE + 'scenarios = ["step"]\n',
        ["controller[0].scenarios", "'step'", "scenarios: s"],
    ),
    "bad estimator": (
        edit('estimator = "finite_difference"', 'estimator = "magic"'),
        ["controller[0] (mf)", "'magic'", "finite_difference"],
    ),
    "unknown controller param": (
        edit("kd = 10.0,", "kd = 10.0, ki = 1.0,"),
        ["controller[0] (mf)", "ki", "valid params"],
    ),
    "missing controller param": (edit("gamma_fraction = 0.5, ", ""), ["controller[0] (mf)", "gamma"]),
    "negative gain": (edit("kp = 25.0", "kp = -25.0"), ["controller[0] (mf)", "kp"]),
    "grid value not a list": (BASE + "grid = { kp = 5.0 }\n", ["controller[0].grid.kp", "non-empty list"]),
    "control_dt not a multiple of dt": (
        edit("control_dt = 1e-3", "control_dt = 2.5e-3"),
        ["scenario[0]", "control_dt = 0.0025", "dt = 0.001"],
    ),
    "control_dt below dt": (edit("control_dt = 1e-3", "control_dt = 5e-4"), ["scenario[0]", "control_dt"]),
    "zero duration": (edit("duration = 0.2", "duration = 0.0"), ["scenario[0].duration", "> 0"]),
    "negative duration": (edit("duration = 0.2", "duration = -1.0"), ["scenario[0].duration", "> 0"]),
    "infinite duration": (edit("duration = 0.2", "duration = inf"), ["scenario[0].duration"]),
    "negative dt": (edit("dt = 1e-3", "dt = -1e-3"), ["scenario[0].dt"]),
    "torque_limits bogus": (
        edit("duration = 0.2", 'duration = 0.2\ntorque_limits = "bogus"'),
        ["scenario[0].torque_limits", "'bogus'", '"plant"'],
    ),
    "torque_limits grid with bogus": (
        edit("duration = 0.2", 'duration = 0.2\ntorque_limits = ["none", "max"]'),
        ["scenario[0].torque_limits", "'max'"],
    ),
    "empty seeds": (edit("seeds = [0]", "seeds = []"), ["experiment.seeds"]),
    "fractional seed": (edit("seeds = [0]", "seeds = [0.5]"), ["experiment.seeds", "integers"]),
    "invalid TOML": (edit("target = [0.3]", "target = [0.3"), ["not valid TOML"]),
}


@pytest.mark.parametrize("text, fragments", INVALID.values(), ids=INVALID.keys())
def test_invalid_file_raises_naming_file_and_key(text, fragments):
    expect_error(text, *fragments)


AT_CASES = {
    "nan in q0": (edit("target = [0.3]", "target = [0.3]\nq0 = [nan]"), ["scenario 's'", "q0", "finite"]),
    "q0 of the wrong length": (
        edit("target = [0.3]", "target = [0.3]\nq0 = [0.0, 0.0]"),
        ["scenario 's'", "q0", "1 finite"],
    ),
    "nan in target": (edit("target = [0.3]", "target = [nan]"), ["scenario 's'", "target"]),
    "target of the wrong length": (edit("target = [0.3]", "target = [0.3, 0.0]"), ["scenario 's'", "target"]),
    "neither plant nor urdf": (edit('plant = "pendulum1"', ""), ["scenario 's'", "plant", "urdf"]),
}


@pytest.mark.parametrize("text, fragments", AT_CASES.values(), ids=AT_CASES.keys())
def test_invalid_values_raise_at_cases(text, fragments):
    expect_error(text, *fragments, at_cases=True)


@pytest.fixture
def pinned_plant():
    """pendulum3 with its tip pinned 5 m away (the chain is 1.5 m long), at a non-singular q0; and the same
    at pendulum3's straight hanging q0, where the pin's Jacobian loses rank."""
    base = plants.get("pendulum3")
    pin = plants.constraints.PinPoint("tip", (0.0, 0.0, 0.0), (5.0, 0.0, 0.0))
    names = ["test_unreachable", "test_singular"]
    plants.register(base.with_(name=names[0], q0=(0.3, 0.4, 0.5), constraints=(pin,)), overwrite=True)
    plants.register(base.with_(name=names[1], constraints=(pin,)), overwrite=True)
    yield names
    for name in names:
        plants.unregister(name)


def _pinned(name: str) -> str:
    text = edit('plant = "pendulum1"', f'plant = "{name}"')
    text = edit("target = [0.3]", "target = [0.3, 0.0, 0.0]", text)
    return edit('type = "model_free"', 'type = "computed_torque"', edit("gamma_fraction = 0.5, ", "", text))


@pytest.mark.parametrize("which", [0, 1], ids=["unreachable", "singular"])
def test_infeasible_constrained_plant_is_one_line_error(pinned_plant, which):
    expect_error(_pinned(pinned_plant[which]), "scenario 's'", pinned_plant[which], at_cases=True)


def test_infeasible_error_names_the_failing_vector(pinned_plant):
    message = expect_error(_pinned(pinned_plant[0]), at_cases=True)
    assert "q0" in message and "0.3, 0.4, 0.5" in message, message


def test_load_unknown_name_lists_builtins():
    with pytest.raises(ExperimentError) as info:
        load("papers")
    message = str(info.value)
    assert "'papers'" in message and "paper, quick" in message and ".toml" in message


def test_load_missing_file(tmp_path):
    missing = tmp_path / "nothere.toml"
    with pytest.raises(ExperimentError, match="not found") as info:
        load(missing)
    assert str(missing) in str(info.value)


def test_load_file_resolves_relative_paths_and_names_the_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(edit("duration = 0.2", 'duration = "long"'))
    with pytest.raises(ExperimentError) as info:
        load(path)
    assert str(info.value).startswith(f"{path}:") and "scenario[0].duration" in str(info.value)


# ---- case ids


def _ids(text: str) -> list[str]:
    return [c.case_id for c in parse(text, source="a.toml").cases()]


def test_ids_are_stable_within_a_process():
    assert _ids(BASE) == _ids(BASE)
    # the source name and the cosmetic descriptions are not part of the spec
    assert [c.case_id for c in parse(BASE, source="other/place.toml").cases()] == _ids(BASE)
    described = edit('name = "s"', 'name = "s"\ndescription = "a step"')
    assert _ids(described) == _ids(BASE)


def test_ids_are_stable_across_processes(engines_toml):
    text = GRID.format(engines=engines_toml)
    script = (
        "import json, sys\nfrom harness.spec.experiment import parse\n"
        "cases = parse(sys.stdin.read(), source='grid.toml').cases()\n"
        "print(json.dumps([[c.case_id, c.group_id] for c in cases]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], input=text, capture_output=True, text=True, timeout=60, check=True
    )
    here = [[c.case_id, c.group_id] for c in parse(text, source="grid.toml").cases()]
    assert json.loads(done.stdout) == here


CHANGES = {
    "dt": ("dt = 1e-3", "dt = 5e-4"),
    "control_dt": ("control_dt = 1e-3", "control_dt = 2e-3"),
    "gain": ("kp = 25.0", "kp = 24.0"),
    "gamma_fraction": ("gamma_fraction = 0.5", "gamma_fraction = 0.4"),
    "estimator": ('estimator = "finite_difference"', 'estimator = "ideal"'),
    "seed": ("seeds = [0]", "seeds = [1]"),
    "engine": ('engines = ["mujoco"]', 'engines = ["dart"]'),
    "target": ("target = [0.3]", "target = [0.31]"),
    "q0": ("target = [0.3]", "target = [0.3]\nq0 = [0.1]"),
    "duration": ("duration = 0.2", "duration = 0.3"),
    "noise": ("duration = 0.2", "duration = 0.2\nnoise_std = 1e-4"),
    "torque limits": ("duration = 0.2", "duration = 0.2\ntorque_limits = [3.0]"),
    "engine settings": ("duration = 0.2", 'duration = 0.2\nengine_settings = { integrator = "rk4" }'),
    "plant": ('plant = "pendulum1"\ntarget = [0.3]', 'plant = "pendulum2"\ntarget = [0.3, 0.0]'),
}


def test_any_spec_change_changes_the_id():
    ids = {"base": _ids(BASE)}
    for name, (old, new) in CHANGES.items():
        ids[name] = _ids(edit(old, new))
    flat = [i for values in ids.values() for i in values]
    assert all(len(v) == 1 for v in ids.values())
    assert len(set(flat)) == len(flat), {k: v for k, v in ids.items() if flat.count(v[0]) > 1}


def test_narrowing_engines_keeps_ids(engines_toml):
    experiment = parse(GRID.format(engines=engines_toml), source="grid.toml")
    everything = {c.case_id for c in experiment.cases()}
    one = experiment.cases(["mujoco"])
    assert {c.engine for c in one} == {"mujoco"} and {c.case_id for c in one} <= everything


# ---- bugs found while writing these tests, fixed since (each test failed before its fix)


@pytest.mark.parametrize(
    "old, new",
    [('engines = ["mujoco"]', 'engines = ["mujoco", "mujoco"]'), ("seeds = [0]", "seeds = [0, 0]")],
    ids=["engines", "seeds"],
)
def test_duplicates_are_refused(old, new):
    expect_error(edit(old, new), at_cases=True)


@pytest.mark.parametrize(
    "old, new",
    [
        ("duration = 0.2", "duration = 0.2\nnoise_std = []"),
        ("duration = 0.2", "duration = 0.2\ntorque_limits = []"),
        ('engines = ["mujoco"]', "engines = []"),
    ],
    ids=["noise_std", "torque_limits", "engines"],
)
def test_empty_grids_are_refused(old, new):
    expect_error(edit(old, new), at_cases=True)


@pytest.mark.parametrize("new", ["noise_std = -1e-3", "torque_limits = [1.0, 2.0]", "torque_limits = [-1.0]"])
def test_bad_values_are_refused_before_running(new):
    expect_error(edit("duration = 0.2", f"duration = 0.2\n{new}"), at_cases=True)


GOOD_URDF = (Path(plants.__file__).parent / "models" / "pendulum1.urdf").read_text()


def test_missing_urdf_is_an_experiment_error(tmp_path):
    text = edit('plant = "pendulum1"', 'urdf = "missing.urdf"')
    with pytest.raises(ExperimentError, match=f"^{SOURCE}: .*scenario"):
        parse(text, source=SOURCE, base_dir=tmp_path).cases()


def test_urdf_content_is_part_of_the_id(tmp_path):
    urdf = tmp_path / "mine.urdf"
    urdf.write_text(GOOD_URDF)
    text = edit('plant = "pendulum1"', 'urdf = "mine.urdf"')
    before = [c.case_id for c in parse(text, source="a.toml", base_dir=tmp_path).cases()]
    urdf.write_text(GOOD_URDF.replace('<mass value="1.0"/>', '<mass value="1.2"/>'))
    after = [c.case_id for c in parse(text, source="a.toml", base_dir=tmp_path).cases()]
    assert before != after


def test_urdf_named_like_a_builtin_plant_is_read(tmp_path):
    (tmp_path / "pendulum1.urdf").write_text(GOOD_URDF.replace('<mass value="1.0"/>', '<mass value="-1.0"/>'))
    text = edit('plant = "pendulum1"', 'urdf = "pendulum1.urdf"')
    experiment = parse(text, source="a.toml", base_dir=tmp_path)
    with pytest.raises((ExperimentError, ValueError), match="negative mass"):
        experiment.cases()
