"""Real URDFs (issue 19): tiny unphysical inertias where they cannot act, damping kept or dropped and checked
against the time step, torque_limits = "urdf", locked positions within limits, bounded plant sizes, and
``Plant.source()`` rebuilding a plant."""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest

import harness
import plants
from harness.spec.experiment import ExperimentError, parse, plant_digest
from plants import DampingError, Plant, PlantError, URDFError, check_damping
from plants.builtin import example_robot_data_dir
from plants.urdf import MAX_JOINTS, NEGATIVE_MOMENT_REL

#: TIAGo's base_antenna_left_link, exactly as example-robot-data ships it: principal moments -3.5e-8, 3.5e-8,
#: 9.1e-8 kg m^2 (negative, and breaking the triangle inequality).
TIAGO_ANTENNA = (
    'ixx="0.00000002371" ixy="0.00000006119" ixz="0.00000001179" iyy="0.00000002833" iyz="0.00000000774" '
    'izz="0.00000003849"'
)
BOX = 'ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"'


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMXVAL_CACHE", str(tmp_path / "cache"))


def _link(name: str, mass: float | None = 1.0, inertia: str = BOX, com: str = "0 0 -0.25") -> str:
    if mass is None:
        return f'<link name="{name}"/>'
    return (
        f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
        f"<inertia {inertia}/></inertial></link>"
    )


def _joint(name: str, parent: str, child: str, jtype: str = "revolute", axis: str = "0 1 0", extra: str = "") -> str:
    limit = '<limit lower="-3" upper="3" effort="50" velocity="20"/>' if jtype == "revolute" else ""
    if jtype == "continuous":
        limit = '<limit effort="50" velocity="20"/>'
    return (
        f'<joint name="{name}" type="{jtype}"><origin xyz="0 0 -0.5"/><parent link="{parent}"/>'
        f'<child link="{child}"/><axis xyz="{axis}"/>{limit}{extra}</joint>'
    )


def _urdf(tmp_path, *parts: str, name: str = "robot") -> str:
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(parts) + "\n</robot>\n")
    return path


def _one_line(exc: BaseException, *fragments: str) -> str:
    message = str(exc)
    assert "\n" not in message and "Traceback" not in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def _arm(tmp_path, antenna_parent: str = "base", antenna_joint: str = "fixed", antenna=TIAGO_ANTENNA, **kw):
    """A 2-joint arm with TIAGo's antenna attached to ``antenna_parent`` by an ``antenna_joint`` joint."""
    return _urdf(
        tmp_path,
        _link("base", 5.0),
        _joint("j1", "base", "upper"),
        _link("upper"),
        _joint("j2", "upper", "lower"),
        _link("lower"),
        _joint("antenna_joint", antenna_parent, "antenna", jtype=antenna_joint),
        _link("antenna", 0.000001, antenna, com="0 0 0"),
        **kw,
    )


# ----------------------------------------------------------------------------------------- 1. inertia


def test_tiago_antenna_welded_to_the_world_is_accepted_and_recorded(tmp_path):
    plant = Plant.from_urdf(_arm(tmp_path), name="arm")
    records = [r for r in plant.describe()["normalisation"] if "'antenna'" in r]
    assert len(records) == 1, plant.describe()["normalisation"]
    assert "-3.53e-08" in records[0] and "welded to the world" in records[0]
    # it cannot act: the dynamics are those of the arm without it, to the last bit of M and g
    bare = Plant.from_urdf(
        _urdf(
            tmp_path,
            _link("base", 5.0),
            _joint("j1", "base", "upper"),
            _link("upper"),
            _joint("j2", "upper", "lower"),
            _link("lower"),
            name="bare",
        ),
        name="bare",
    )
    q = np.array([0.4, -0.7])
    assert np.array_equal(plant.reference().mass_matrix(q), bare.reference().mass_matrix(q))
    assert np.array_equal(plant.reference().gravity(q), bare.reference().gravity(q))


def test_a_link_welded_by_a_locked_joint_counts_as_welded(tmp_path):
    path = _arm(tmp_path, antenna_joint="revolute")  # the antenna moves, unless its joint is locked
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    _one_line(info.value, "'antenna'", "negative principal moment (-3.53e-08 kg m^2)")
    plant = Plant.from_urdf(path, locked_joints={"antenna_joint": 0.2})
    assert plant.joints == ("j1", "j2")
    assert any("'antenna'" in r and "welded to the world" in r for r in plant.describe()["normalisation"])


def test_tiago_from_example_robot_data_loads(tmp_path):
    share = example_robot_data_dir()
    urdf = share / "example-robot-data" / "robots" / "tiago_description" / "robots" / "tiago_no_hand.urdf"
    plant = Plant.from_urdf(urdf, package_dirs=[share], friction="drop")
    welded = [r for r in plant.describe()["normalisation"] if "welded to the world" in r and "principal" in r]
    assert [r.split("'")[1] for r in welded] == ["base_antenna_left_link", "base_antenna_right_link"]


def test_a_rounding_error_on_a_moving_link_is_accepted_within_the_stated_tolerance(tmp_path):
    # principal moments (-5e-9, 0.01, 0.01): -5e-7 of the largest, within NEGATIVE_MOMENT_REL = 1e-6
    assert NEGATIVE_MOMENT_REL == 1e-6
    tiny = 'ixx="-5e-9" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"'
    path = _urdf(tmp_path, _link("base", None), _joint("j1", "base", "arm"), _link("arm", 1.0, tiny))
    plant = Plant.from_urdf(path)
    record = next(r for r in plant.describe()["normalisation"] if "'arm'" in r)
    assert "-5e-09" in record and "a moving link" in record
    engine_inertia = plants.urdf.read_urdf(plant.prepared.engine_path).links["arm"].inertia
    assert np.linalg.eigvalsh(engine_inertia)[0] >= 0


@pytest.mark.parametrize(
    "inertia, message",
    [
        # -2e-8 of 0.01 is 2e-6 of the largest moment: beyond the tolerance, the message of today
        (
            'ixx="-2e-8" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"',
            "has an inertia tensor with a negative principal moment (-2e-08 kg m^2); a physical inertia is positive "
            "semi-definite",
        ),
        # TIAGo's antenna tensor on a link that moves
        (TIAGO_ANTENNA, "negative principal moment (-3.53e-08 kg m^2)"),
        ('ixx="1" iyy="1" izz="3" ixy="0" ixz="0" iyz="0"', "violate the triangle inequality"),
    ],
    ids=["beyond_tolerance", "tiago_antenna_moving", "triangle"],
)
def test_a_wrong_inertia_on_a_moving_link_is_still_refused(tmp_path, inertia, message):
    path = _urdf(tmp_path, _link("base", None), _joint("j1", "base", "arm"), _link("arm", 1.0, inertia))
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    _one_line(info.value, str(path), "link 'arm'", message)


@pytest.mark.engines
def test_the_arm_with_the_antenna_builds_and_matches_the_reference(tmp_path, engine_name, tol):
    result = harness.audit(Plant.from_urdf(_arm(tmp_path), name="arm"), engine_name, samples=3, seed=0)
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL, result
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL, result


# ----------------------------------------------------------------------------------------- 2. damping

#: A light wrist: 0.1 kg, 4e-6 kg m^2 about its (vertical) axis, damping 1 N m s/rad, as TIAGo's arm_7_joint.
WRIST_INERTIA = 4e-6


def _wrist(tmp_path, damping: float = 1.0):
    inertia = f'ixx="{WRIST_INERTIA}" iyy="{WRIST_INERTIA}" izz="{WRIST_INERTIA}" ixy="0" ixz="0" iyz="0"'
    return _urdf(
        tmp_path,
        _link("base", None),
        _joint("wrist", "base", "hand", axis="0 0 1", extra=f'<dynamics damping="{damping}"/>'),
        _link("hand", 0.1, inertia, com="0 0 0"),
        name="wrist",
    )


def test_kept_damping_that_diverges_at_dt_is_a_one_line_error_naming_the_joint(tmp_path):
    plant = Plant.from_urdf(_wrist(tmp_path))
    assert plant.damping_policy == "keep" and plant.damping.tolist() == [1.0]
    with pytest.raises(DampingError) as info:
        check_damping(plant, 1e-3)
    assert isinstance(info.value, PlantError)
    assert _one_line(info.value) == (
        "plant 'wrist': joint 'wrist' damping 1 N m s/rad is unstable at dt = 0.001 s with its inertia 4e-06 kg m^2 "
        '(c dt / m = 250 > 2); use damping = "drop" or a smaller dt'
    )
    check_damping(plant, 1e-6)  # c dt / m = 0.25


def test_damping_drop_removes_it_everywhere_and_records_it(tmp_path):
    plant = Plant.from_urdf(_wrist(tmp_path), damping="drop")
    assert plant.damping.tolist() == [0.0] and plant.reference().damping.tolist() == [0.0]
    assert any("damping='drop'" in r and "wrist 1" in r for r in plant.describe()["normalisation"])
    check_damping(plant, 1e-3)
    kept = Plant.from_urdf(plant.urdf)
    assert plant_digest(kept) != plant_digest(plant)
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(plant.urdf, damping="implicit")
    _one_line(info.value, "damping='implicit'", "'keep'", "'drop'")


def test_damping_drop_on_a_plant_without_damping_changes_no_model(tmp_path):
    path = _arm(tmp_path)
    dropped, kept = Plant.from_urdf(path, damping="drop"), Plant.from_urdf(path)
    assert dropped.prepared.texts == kept.prepared.texts
    assert dropped.describe()["normalisation"] == kept.describe()["normalisation"]
    assert kept.describe()["damping_policy"] == "keep" and dropped.describe()["damping_policy"] == "drop"


@pytest.mark.engines
@pytest.mark.parametrize("ratio, diverges", [(2.2, True), (1.8, False)])
def test_the_bound_is_where_the_engines_diverge(tmp_path, engine_name, ratio, diverges):
    """c dt / m just above 2 grows on every engine, just below 2 decays: the bound of check_damping."""
    plant = Plant.from_urdf(_wrist(tmp_path), qd0=[0.1])
    dt = ratio * WRIST_INERTIA / 1.0
    assert (ratio > 2) == diverges
    if diverges:
        with pytest.raises(DampingError):
            check_damping(plant, dt)
    else:
        check_damping(plant, dt)
    from controllers import ZeroTorque

    traj = harness.simulate(plant, engine_name, ZeroTorque(), q_ref=[0.0], duration=300 * dt, dt=dt)
    speed = np.abs(traj.qd[:, 0])
    if diverges:
        assert traj.status == "diverged" or speed.max() > 1e6, (traj.status, speed.max())
    else:
        assert traj.status == "ok" and speed[-1] < 1e-20, (traj.status, speed[-1])


def test_coupled_damping_is_checked_with_lambda_max(tmp_path):
    """Two coaxial joints of equal inertia I, damping c each: M^-1 = [[1, -1], [-1, 2]] / I, so each joint's own
    c dt (M^-1)_ii is at most 2 c dt / I, while the coupled rate is 2.618 c dt / I. At c dt / I = 0.9 each joint
    passes (1.8) and the pair diverges (2.36): the check must say so, and the Euler rule must agree."""
    inertia = 'ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"'
    damping = '<dynamics damping="1"/>'
    path = _urdf(
        tmp_path,
        _link("base", None),
        _joint("j1", "base", "a", axis="0 0 1", extra=damping),
        _link("a", 1.0, inertia, com="0 0 0"),
        _joint("j2", "a", "b", axis="0 0 1", extra=damping),
        _link("b", 1.0, inertia, com="0 0 0"),
        name="coaxial",
    )
    plant = Plant.from_urdf(path)
    ref = plant.reference()
    for scale, unstable in ((0.9, True), (0.7, False)):  # 2.618 x 0.7 = 1.83
        dt = scale * 0.01
        q, qd = np.zeros(2), np.array([0.1, -0.05])
        for _ in range(200):
            q, qd = ref.step_euler(q, qd, np.zeros(2), dt)
        assert (np.abs(qd).max() > 1e3) == unstable, (scale, qd)
        if unstable:
            with pytest.raises(DampingError) as info:
                check_damping(plant, dt)
            _one_line(info.value, "lambda_max(M^-1 C) = 2.36 > 2", "use damping")
        else:
            check_damping(plant, dt)


@pytest.mark.parametrize(
    "urdf, joint",
    [("xarm_description/urdf/xarm7.urdf", "joint7"), ("tiago_description/robots/tiago_no_hand.urdf", "arm_7_joint")],
)
def test_the_issues_robots_are_refused_at_1_ms_unless_damping_is_dropped(urdf, joint):
    share = example_robot_data_dir()
    path = share / "example-robot-data" / "robots" / urdf
    with pytest.raises(DampingError) as info:
        check_damping(Plant.from_urdf(path, package_dirs=[share], friction="drop"), 1e-3)
    _one_line(info.value, f"joint {joint!r}", "dt = 0.001 s", 'damping = "drop"')
    check_damping(Plant.from_urdf(path, package_dirs=[share], friction="drop", damping="drop"), 1e-3)


def test_the_builtin_plants_are_stable_at_1_ms():
    for name in plants.names():
        check_damping(plants.get(name), 1e-3)


def test_check_damping_refuses_a_bad_dt(tmp_path):
    with pytest.raises(PlantError) as info:
        check_damping(Plant.from_urdf(_wrist(tmp_path)), 0.0)
    _one_line(info.value, "dt = 0.0", "> 0")


EXPERIMENT = """
[experiment]
name = "real"
engines = ["mujoco"]

[[scenario]]
name = "s"
urdf = "{urdf}"
target = {target}
duration = 0.01
{extra}

[[controller]]
label = "zero"
type = "zero_torque"
"""


def _experiment(tmp_path, urdf, extra: str = "", target=(0.0,)):
    text = EXPERIMENT.format(urdf=urdf, target=list(target), extra=extra)
    return parse(text, source="real.toml", base_dir=tmp_path)


def test_the_experiment_key_damping(tmp_path):
    path = _wrist(tmp_path)
    assert _experiment(tmp_path, path.name).plants()["s"].damping.tolist() == [1.0]
    assert _experiment(tmp_path, path.name, 'damping = "drop"').plants()["s"].damping.tolist() == [0.0]
    with pytest.raises(ExperimentError) as info:
        _experiment(tmp_path, path.name, 'damping = "soft"').cases()
    _one_line(info.value, "real.toml", "damping='soft'", "'keep'", "'drop'")
    with pytest.raises(ExperimentError) as info:
        parse(
            EXPERIMENT.format(urdf=path.name, target=[0.0, 0.0, 0.0], extra="").replace(
                f'urdf = "{path.name}"', 'plant = "pendulum3"\ndamping = "drop"'
            ),
            source="real.toml",
        )
    _one_line(info.value, "damping", "urdf")


# ----------------------------------------------------------------------------------------- 3. torque limits


def test_torque_limits_urdf_refuses_an_effort_of_zero(tmp_path):
    zero = _joint("j2", "upper", "lower").replace('effort="50"', 'effort="0"')
    path = _urdf(tmp_path, _link("base", None), _joint("j1", "base", "upper"), _link("upper"), zero, _link("lower"))
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(path, torque_limits="urdf")
    _one_line(info.value, "joint 'j2'", 'effort="0"', "give the limits as numbers")
    assert Plant.from_urdf(path).torque_limits is None  # efforts are only read when asked for
    assert Plant.from_urdf(path, torque_limits=[50, 10]).torque_limits == (50.0, 10.0)


def test_toml_torque_limits_urdf_are_the_urdf_efforts(tmp_path):
    path = _urdf(
        tmp_path,
        _link("base", None),
        _joint("j1", "base", "upper"),
        _link("upper"),
        _joint("j2", "upper", "lower").replace('effort="50"', 'effort="7.5"'),
        _link("lower"),
    )
    exp = _experiment(tmp_path, path.name, 'torque_limits = ["none", "urdf"]', target=(0.1, 0.0))
    assert sorted(str(c.scenario.torque_limits) for c in exp.cases()) == ["(50.0, 7.5)", "none"]
    # a registered plant: "urdf" is its URDF's efforts, not the plant's own limits ("plant")
    pendulum = parse(
        EXPERIMENT.format(urdf="", target=[0.0, 0.0, 0.0], extra='torque_limits = ["plant", "urdf"]').replace(
            'urdf = ""', 'plant = "pendulum3"'
        ),
        source="real.toml",
    )
    assert [c.scenario.torque_limits for c in pendulum.cases()] == ["plant", (50.0, 50.0, 50.0)]


@pytest.mark.parametrize("limit", ['effort="0"', 'velocity="1"'], ids=["zero", "missing"])
def test_toml_torque_limits_urdf_needs_an_effort_on_every_joint(tmp_path, limit):
    joint2 = _joint("j2", "upper", "lower", jtype="continuous").replace('effort="50" velocity="20"', limit)
    path = _urdf(tmp_path, _link("base", None), _joint("j1", "base", "upper"), _link("upper"), joint2, _link("lower"))
    with pytest.raises(ExperimentError) as info:
        _experiment(tmp_path, path.name, 'torque_limits = "urdf"', target=(0.1, 0.0)).cases()
    _one_line(info.value, "real.toml", "joint 'j2'", "give the limits as numbers")


# ----------------------------------------------------------------------------------------- 4. locked joints


@pytest.mark.parametrize(
    "joint, value, fragment",
    [
        ("joint2", 1e200, "within the joint's limits, [-3.14, 3.14] rad"),
        ("joint2", 3.2, "within the joint's limits, [-3.14, 3.14] rad"),
        ("j2", 1e200, "within the range of a joint without position limits, [-1e+06, 1e+06] rad"),
    ],
)
def test_a_locked_position_outside_the_range_is_a_one_line_error(tmp_path, joint, value, fragment):
    if joint == "joint2":
        path = plants.builtin.MODELS / "pendulum3.urdf"
    else:
        path = _urdf(
            tmp_path,
            _link("base", None),
            _joint("j1", "base", "upper"),
            _link("upper"),
            _joint("j2", "upper", "lower", jtype="continuous"),
            _link("lower"),
        )
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path, locked_joints={joint: value})
    _one_line(info.value, f"locked joint {joint!r} = {value!r}", fragment)


def test_a_locked_position_in_toml_is_checked_against_the_limits(tmp_path):
    path = _arm(tmp_path)
    with pytest.raises(ExperimentError) as info:
        _experiment(tmp_path, path.name, "locked_joints = { j2 = 1e200 }").cases()
    _one_line(info.value, "real.toml", "'j2'", "[-3, 3] rad")
    assert _experiment(tmp_path, path.name, "locked_joints = { j2 = 3.0 }").plants()["s"].joints == ("j1",)


# ----------------------------------------------------------------------------------------- 5. bounded work


def _chain(tmp_path, n: int):
    parts = [_link("base", None)]
    for i in range(1, n + 1):
        parts += [_joint(f"j{i}", "base" if i == 1 else f"l{i - 1}", f"l{i}"), _link(f"l{i}")]
    return _urdf(tmp_path, *parts, name=f"chain{n}")


def test_a_1000_link_chain_is_refused_before_anything_is_built(tmp_path):
    path = _chain(tmp_path, 1000)
    assert MAX_JOINTS == 200
    tracemalloc.start()
    try:
        with pytest.raises(URDFError) as info:
            Plant.from_urdf(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _one_line(info.value, str(path), "1000 moving joints", "limit of 200", "SIMXVAL_MAX_JOINTS")
    assert peak < 50e6, peak  # the parsed file, nothing of a model (it grew to 24 GB in the engines)
    assert not (tmp_path / "cache").exists()  # nothing was written: no normalised URDF, no engine


def test_the_joint_limit_can_be_raised_and_locked_joints_do_not_count(tmp_path, monkeypatch):
    path = _chain(tmp_path, 4)
    monkeypatch.setenv("SIMXVAL_MAX_JOINTS", "3")
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    _one_line(info.value, "4 moving joints", "limit of 3")
    assert Plant.from_urdf(path, locked_joints={"j4": 0.0}).n == 3
    monkeypatch.setenv("SIMXVAL_MAX_JOINTS", "4")
    assert Plant.from_urdf(path).n == 4
    monkeypatch.setenv("SIMXVAL_MAX_JOINTS", "many")
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(_chain(tmp_path, 2))
    _one_line(info.value, "SIMXVAL_MAX_JOINTS = 'many'", "whole number > 0")


def test_a_big_file_is_refused_unread(tmp_path, monkeypatch):
    path = tmp_path / "big.urdf"
    path.write_bytes(b"<" * 4_000_001)  # not even XML: the size is checked before parsing
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    _one_line(info.value, "4000001 bytes", "limit of 4000000 bytes", "SIMXVAL_MAX_URDF_BYTES")
    monkeypatch.setenv("SIMXVAL_MAX_URDF_BYTES", "5000000")
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    _one_line(info.value, "malformed URDF")


# ----------------------------------------------------------------------------------------- source()


@pytest.mark.parametrize("name", ["panda", "z1", "fourbar", "arm4", "pendulum3_coupled"])
def test_source_rebuilds_the_builtin_plants(name):
    plant = plants.get(name)
    source = json.loads(json.dumps(plant.source()))
    rebuilt = Plant.from_source(source)
    assert rebuilt == plant
    assert plant_digest(rebuilt) == plant_digest(plant)
    assert source["urdf_sha256"] == __import__("hashlib").sha256(plant.urdf.read_bytes()).hexdigest()
    expected = {"panda": "urdf", "arm4": "urdf", "z1": "urdf", "fourbar": [8.0, 4.0, 1.5]}
    if name in expected:
        assert source["torque_limits"] == expected[name]


def test_source_records_the_policies_and_refuses_an_edited_urdf(tmp_path):
    path = _arm(tmp_path)
    plant = Plant.from_urdf(path, name="arm", damping="drop", locked_joints={"j2": 0.3}, q0=[0.2])
    source = plant.source()
    assert {k: source[k] for k in ("damping", "friction", "locked_joints", "package_dirs", "name")} == {
        "damping": "drop",
        "friction": "refuse",
        "locked_joints": {"j2": 0.3},
        "package_dirs": [],
        "name": "arm",
    }
    assert Plant.from_source(source) == plant
    path.write_text(path.read_text().replace('<mass value="5.0"/>', '<mass value="6.0"/>'))
    with pytest.raises(PlantError) as info:
        Plant.from_source(source)
    _one_line(info.value, "plant 'arm'", "has changed since it was recorded")
    assert Plant.from_source(source, check_digest=False).urdf == plant.urdf
