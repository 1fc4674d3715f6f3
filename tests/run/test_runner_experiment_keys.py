"""The experiment keys of real arms: robots from URDF files with package_dirs, locked_joints and friction; gains
shaped by the model (gamma_shape, gamma = "best", gamma_fraction of the shape's window); u0 = "gravity"; the tracking
tolerances; and the case ids of files written before these keys existed, which must not change.

Nothing here runs an engine except the start-position check, which steps the reference engine for 2 ms.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import controllers
import plants
from harness.spec.cases import CaseSpec
from harness.spec.experiment import ExperimentError, load, parse, resolve_controller
from harness.verdict.metrics import TRACKING_ERROR
from plants.builtin import example_robot_data_dir

BASE = """
[experiment]
name = "keys"
engines = ["mujoco"]

[[scenario]]
name = "s"
plant = "pendulum3"
target = [0.2, 0.1, 0.0]
duration = 1.0

[[controller]]
label = "mf"
type = "model_free"
params = { kp = 25.0, kd = 10.0, gamma_fraction = 0.5 }
"""


def edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def cases(text: str, tmp_path=None):
    return parse(text, source="keys.toml", base_dir=tmp_path).cases()


def expect_error(text: str, *fragments: str, tmp_path=None) -> str:
    with pytest.raises(ExperimentError) as info:
        cases(text, tmp_path)
    message = str(info.value)
    assert "\n" not in message and message.startswith("keys.toml"), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def test_new_keys_at_their_defaults_leave_the_spec_alone():
    spec = cases(BASE)[0].to_dict()
    assert "tracking" not in spec["scenario"] and "model_knowledge" not in spec["controller"]
    assert spec["controller"]["params"]["gamma"] == 0.5 * controllers.gamma_bound(plants.get("pendulum3"), 1e-3)


@pytest.mark.parametrize("line", ["tracking_error = 1e-4", "tracking_time = 0.5"])
def test_tracking_keys_are_part_of_the_case(line):
    case = cases(edit("duration = 1.0", f"duration = 1.0\n{line}"))[0]
    assert case.case_id != cases(BASE)[0].case_id
    again = CaseSpec.from_dict(json.loads(json.dumps(case.to_dict())))
    assert again == case and again.case_id == case.case_id
    tracking = case.scenario.tracking
    assert (tracking.error, tracking.time) == ((1e-4, None) if "error" in line else (TRACKING_ERROR, 0.5))


@pytest.mark.parametrize(
    "line, fragment",
    [
        ("tracking_error = 0.0", "tracking_error = 0.0 must be a finite number > 0"),
        ("tracking_time = -1.0", "tracking_time = -1.0 must be a finite number >= 0"),
        ('tracking_error = "tight"', "should be integer/float"),
    ],
)
def test_bad_tracking_keys_are_one_line_errors(line, fragment):
    expect_error(edit("duration = 1.0", f"duration = 1.0\n{line}"), fragment)


# ---- u0 and the shaped gains


def test_u0_gravity_is_g_of_q0_and_recorded_as_model_knowledge():
    text = edit("target = [0.2, 0.1, 0.0]", "target = [0.2, 0.1, 0.0]\nq0 = [0.3, -0.2, 0.1]")
    case = cases(edit("gamma_fraction = 0.5 }", 'gamma_fraction = 0.5, u0 = "gravity" }', text))[0]
    plant = plants.get("pendulum3")
    assert case.controller.params["u0"] == plant.reference().gravity(np.array([0.3, -0.2, 0.1])).tolist()
    assert set(case.controller.model_knowledge) == {"u0"} and "g(q0)" in case.controller.model_knowledge["u0"]
    assert case.controller.build().u0.tolist() == case.controller.params["u0"]


def test_an_explicit_u0_passes_through():
    case = cases(edit("gamma_fraction = 0.5 }", "gamma_fraction = 0.5, u0 = [1.0, 0.5, 0.1] }"))[0]
    assert case.controller.params["u0"] == [1.0, 0.5, 0.1] and not case.controller.model_knowledge


def _loop(shape, estimator="finite_difference", target=(0.2, 0.1, 0.0)):
    return controllers.closed_loop(
        plants.get("pendulum3"), 1e-3, kp=25.0, kd=10.0, estimator=estimator, shape=shape, q=list(target)
    )


def test_inertia_shape_with_gamma_fraction_is_a_fraction_of_its_window():
    case = cases(edit("gamma_fraction = 0.5 }", 'gamma_fraction = 0.5, gamma_shape = "inertia" }'))[0]
    loop = _loop("inertia")
    assert np.allclose(case.controller.params["gamma"], loop.gain(0.5 * loop.upper()), rtol=1e-12)
    m = plants.get("pendulum3").reference().mass_matrix(np.array([0.2, 0.1, 0.0]))
    ratio = np.asarray(case.controller.params["gamma"]) / np.diag(m)
    assert np.allclose(ratio, ratio[0], rtol=1e-12)  # Gamma = s diag M(target)
    assert "upper end of the inertia shape" in case.controller.model_knowledge["gamma"]


def test_gamma_best_for_the_scalar_and_a_pattern():
    scalar = cases(edit("gamma_fraction = 0.5 }", 'gamma = "best" }'))[0]
    assert scalar.controller.params["gamma"] == pytest.approx(_loop(None).best(), rel=1e-12)
    pattern = cases(edit("gamma_fraction = 0.5 }", 'gamma = "best", gamma_shape = [3.0, 1.0, 0.2] }'))[0]
    loop = _loop([3.0, 1.0, 0.2])
    assert np.allclose(pattern.controller.params["gamma"], loop.best() * np.array([3.0, 1.0, 0.2]), rtol=1e-12)
    assert scalar.case_id != pattern.case_id


def test_a_shape_with_a_number_gamma_is_its_scale():
    case = cases(edit("gamma_fraction = 0.5 }", 'gamma = 40.0, gamma_shape = "inertia" }'))[0]
    assert np.allclose(case.controller.params["gamma"], _loop("inertia").gain(40.0), rtol=1e-12)


def test_gamma_shape_can_be_a_grid():
    text = edit(
        "params = { kp = 25.0, kd = 10.0, gamma_fraction = 0.5 }",
        'params = { kp = 25.0, kd = 10.0, gamma = "best" }\ngrid = { gamma_shape = ["scalar", "inertia"] }',
    )
    found = {case.controller.grid_point["gamma_shape"]: case.controller.params["gamma"] for case in cases(text)}
    assert isinstance(found["scalar"], float) and len(found["inertia"]) == 3


def test_resolve_controller_keeps_the_old_call_working():
    plant = plants.get("pendulum3")
    params, knowledge = resolve_controller(plant, 1e-3, {"kp": 25.0, "kd": 10.0, "gamma_fraction": 0.25})
    assert params == {"kp": 25.0, "kd": 10.0, "gamma": 0.25 * controllers.gamma_bound(plant, 1e-3)} and knowledge == {}


@pytest.mark.parametrize(
    "params, fragments",
    [
        ('gamma_fraction = 0.5, gamma_shape = "diagonal"', ["gamma_shape = 'diagonal'", "'scalar', 'inertia'"]),
        ('gamma_fraction = 0.5, u0 = "zero"', ["u0 = 'zero'", '"gravity"']),
        ('gamma = "fastest"', ["gamma = 'fastest'", '"best"']),
        ("gamma_fraction = 0.5, gamma = 3.0", ["give gamma or gamma_fraction, not both"]),
    ],
)
def test_bad_shaped_gains_are_one_line_errors_when_parsed(params, fragments):
    with pytest.raises(ExperimentError) as info:
        parse(edit("gamma_fraction = 0.5 }", params + " }"), source="keys.toml")
    assert "\n" not in str(info.value) and all(f in str(info.value) for f in fragments), str(info.value)


@pytest.mark.parametrize(
    "params, fragments",
    [
        ('gamma = "best", estimator = "levant"', ["controller 'mf'", "estimator 'levant' is a nonlinear"]),
        ('gamma = "best", gamma_shape = [1.0, 2.0]', ["controller 'mf'", r"shape has shape (2,)"]),
    ],
)
def test_shaped_gains_that_cannot_be_predicted_fail_at_expansion(params, fragments):
    expect_error(edit("gamma_fraction = 0.5 }", params + " }"), "scenario 's'", *fragments)


def test_a_shape_on_the_kinova_with_no_scalar_window_names_it():
    text = edit(
        'plant = "pendulum3"\ntarget = [0.2, 0.1, 0.0]', 'plant = "kinova"\ntarget = [0.0, 2.9, 1.3, -2.07, 1.4, 0.0]'
    )
    expect_error(edit("gamma_fraction = 0.5 }", 'gamma = "best" }', text), "no gain of this shape is stable")


# ---- robots from URDF files


def _robots():
    return example_robot_data_dir() / "example-robot-data" / "robots"


def _urdf_scenario(urdf, extra: str = "", target=None) -> str:
    target = target or [0.0] * 6
    body = f'urdf = "{urdf}"\ntarget = {json.dumps(target)}\n' + (f"{extra}\n" if extra else "")
    text = edit('plant = "pendulum3"\ntarget = [0.2, 0.1, 0.0]\n', body)
    return edit("gamma_fraction = 0.5 }", 'gamma_fraction = 0.5, estimator = "ideal" }', text)


def test_package_dirs_are_relative_to_the_experiment_file(tmp_path):
    urdf = _robots() / "kinova_description" / "robots" / "kinova.urdf"
    relative = os.path.relpath(example_robot_data_dir(), tmp_path)
    assert not relative.startswith("/")
    experiment = parse(_urdf_scenario(urdf, f'package_dirs = ["{relative}"]'), source="keys.toml", base_dir=tmp_path)
    plant = experiment.plants()["s"]
    assert plant.package_dirs == (example_robot_data_dir().resolve(),) and plant.n == 6
    assert len(experiment.cases()) == 1


def test_a_urdf_with_meshes_and_no_package_dirs_says_what_to_give(tmp_path):
    urdf = _robots() / "kinova_description" / "robots" / "kinova.urdf"
    expect_error(_urdf_scenario(urdf), "package", tmp_path=tmp_path)


def test_a_missing_package_dir_is_named(tmp_path):
    urdf = _robots() / "kinova_description" / "robots" / "kinova.urdf"
    expect_error(
        _urdf_scenario(urdf, 'package_dirs = ["nowhere"]'),
        "package_dirs",
        "nowhere",
        "does not exist",
        tmp_path=tmp_path,
    )


def test_locked_joints_weld_the_panda_fingers(tmp_path):
    urdf = _robots() / "panda_description" / "urdf" / "panda.urdf"
    extra = (
        f'package_dirs = ["{example_robot_data_dir()}"]\n'
        "locked_joints = { panda_finger_joint1 = 0.0, panda_finger_joint2 = 0.0 }"
    )
    experiment = parse(_urdf_scenario(urdf, extra, target=[0.0] * 7), source="keys.toml", base_dir=tmp_path)
    plant = experiment.plants()["s"]
    assert plant.n == 7 and dict(plant.locked_joints) == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    # without the lock the second finger's <mimic> is refused, and the message says to lock it
    unlocked = _urdf_scenario(urdf, f'package_dirs = ["{example_robot_data_dir()}"]', target=[0.0] * 7)
    expect_error(unlocked, "mimic", "locked_joints", tmp_path=tmp_path)


def test_friction_drop_loads_a_urdf_with_coulomb_friction(tmp_path):
    urdf = _robots() / "z1_description" / "urdf" / "z1.urdf"
    extra = f'package_dirs = ["{example_robot_data_dir()}"]\nlocked_joints = {{ jointGripper = 0.0 }}'
    expect_error(_urdf_scenario(urdf, extra), "friction", tmp_path=tmp_path)  # refused by default
    experiment = parse(_urdf_scenario(urdf, extra + '\nfriction = "drop"'), source="keys.toml", base_dir=tmp_path)
    plant = experiment.plants()["s"]
    assert plant.friction == "drop" and any("friction" in change for change in plant.describe()["normalisation"])
    assert experiment.cases()[0].scenario.plant == "z1 (urdf)"


@pytest.mark.parametrize(
    "line, fragments",
    [
        ('package_dirs = ["x"]', ["scenario[0].package_dirs is an option of urdf"]),
        ("locked_joints = { a = 0.0 }", ["scenario[0].locked_joints is an option of urdf"]),
        ('friction = "drop"', ["scenario[0].friction is an option of urdf"]),
    ],
)
def test_urdf_options_on_a_registered_plant_are_refused(line, fragments):
    with pytest.raises(ExperimentError) as info:
        parse(edit("duration = 1.0", f"duration = 1.0\n{line}"), source="keys.toml")
    assert all(f in str(info.value) for f in fragments), str(info.value)


@pytest.mark.parametrize(
    "line, fragment",
    [
        ('friction = "keep"', "friction = 'keep'"),
        ("locked_joints = { j = true }", "locked_joints.j = True must be a finite number"),
        ("package_dirs = [1]", "package_dirs[0] = 1 is not a folder path; give a string"),
    ],
)
def test_bad_urdf_options_are_one_line_errors(tmp_path, line, fragment):
    urdf = _robots() / "kinova_description" / "robots" / "kinova.urdf"
    with pytest.raises(ExperimentError, match="^keys.toml") as info:
        parse(_urdf_scenario(urdf, line), source="keys.toml", base_dir=tmp_path)
    assert fragment in str(info.value), str(info.value)


# ---- the start position reaches the estimator


def test_a_scenario_q0_primes_the_estimator():
    # pendulum3's q0 is 0; the scenario starts at 0.3 rad. A finite-difference estimator primed with plant.q0 read
    # the 0.3 rad gap as 300 rad/s and 3e5 rad/s^2 at the first tick: u1 = -gamma dt (3e5 + ...) ~ -2e3 N m
    text = edit("target = [0.2, 0.1, 0.0]", "target = [0.2, 0.1, 0.0]\nq0 = [0.3, 0.0, 0.0]")
    case = cases(edit("gamma_fraction = 0.5 }", 'gamma_fraction = 0.5, estimator = "finite_difference" }', text))[0]
    trajectory = case.run(plants.get("pendulum3"), engine="reference", duration=2e-3)
    gamma = case.controller.params["gamma"]
    expected = -1e-3 * gamma * 25.0 * (np.array([0.3, 0.0, 0.0]) - np.array([0.2, 0.1, 0.0]))  # at rest, no kick
    assert np.allclose(trajectory.tau[0], expected, rtol=0, atol=1e-12)
    assert trajectory.settings["loop"]["q0"] == [0.3, 0.0, 0.0]


def test_the_paper_declares_its_smallest_gamma_and_warns_only_without_the_declaration():
    # at 0.1 x gamma_bound the loop linearised at the target grows slowly (the notes' "still oscillates 0.2 rad after
    # 5 s"); 0.25 .. 0.75 x are inside the window, and the constrained fourbar falls back to the delay-only check.
    # paper.toml declares the 0.1 cases "not_tracking", so the paper prints no warning; without it, one naming the case
    from pathlib import Path

    from harness.run.runner import gamma_warnings
    from harness.spec import experiment as experiments

    paper = load("paper")
    cases = paper.cases(paper.engines[:1])
    assert gamma_warnings(cases, paper.plants(), paper.controllers) == []
    path = Path(experiments.__file__).parents[1] / "experiment_files" / "paper.toml"
    text = path.read_text()
    declaration = 'expect = [{ when = { gamma_fraction = 0.1 }, outcome = "not_tracking" }]\n'
    assert text.count(declaration) == 1
    copy = parse(text.replace(declaration, ""), source="paper_copy.toml", base_dir=path.parent)
    lines = gamma_warnings(copy.cases(copy.engines[:1]), copy.plants(), copy.controllers)
    assert len(lines) == 1, lines
    assert lines[0].startswith(
        "fig1/model_free gamma_fraction=0.1: gamma = 1.463 is below the stable range: the "
        "closed loop linearised at the target grows by 0.18/s"
    ), lines


@pytest.mark.parametrize("key, value", [("gamma_target", "[0.2, 0.1, 0.0]"), ("physics_dt", "1e-3")])
def test_modelfrees_python_only_keys_are_refused_in_a_file(key, value):
    expect_error(edit("gamma_fraction = 0.5 }", f"gamma_fraction = 0.5, {key} = {value} }}"), key, "Python-only")
