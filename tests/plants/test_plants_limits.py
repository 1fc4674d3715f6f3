"""Joint position limits on the plant side: ``Plant.limits`` ("remove" | "keep"), ``Plant.position_limits``,
the normalised URDFs and the reference model that carry them, the built-in ``pendulum1_limit``, the experiment
key ``limits`` and the digests of the plants that do not keep them."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import plants
from harness.spec.experiment import ExperimentError, parse
from harness.spec.identity import plant_digest
from plants import Plant, PlantError, URDFError
from plants.models.generate import LIMIT_PENDULUM_BOUNDS

INF = np.inf


def _one_line(exc: BaseException, *fragments: str) -> str:
    message = str(exc)
    assert "\n" not in message and "Traceback" not in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def _link(name: str) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 -0.25"/><mass value="1"/>'
        '<inertia ixx="0.02" iyy="0.02" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )


def _joint(name: str, jtype: str, parent: str, child: str, limit: str = 'effort="10" velocity="5"') -> str:
    axis = "0 0 1" if jtype == "prismatic" else "0 1 0"
    return (
        f'<joint name="{name}" type="{jtype}"><origin xyz="0 0 -0.5"/><parent link="{parent}"/>'
        f'<child link="{child}"/><axis xyz="{axis}"/><limit {limit}/></joint>'
    )


def _urdf(tmp_path, *parts: str, name: str = "arm") -> str:
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<?xml version="1.0"?><robot name="{name}"><link name="base"/>{"".join(parts)}</robot>')
    return str(path)


def _two_joints(tmp_path) -> str:
    """j1 revolute within [-1.2, 0.7] rad, j2 continuous."""
    return _urdf(
        tmp_path,
        _joint("j1", "revolute", "base", "upper", 'lower="-1.2" upper="0.7" effort="10" velocity="5"'),
        _link("upper"),
        _joint("j2", "continuous", "upper", "lower"),
        _link("lower"),
    )


def _joint_types(text: str) -> dict[str, tuple[str, str | None, str | None]]:
    """joint name -> (type, limit lower, limit upper) of a normalised URDF's moving joints."""
    out = {}
    for joint in ET.fromstring(text).iter("joint"):
        if joint.get("type") != "fixed":
            limit = joint.find("limit")
            out[joint.get("name")] = (joint.get("type"), limit.get("lower"), limit.get("upper"))
    return out


# ---------------------------------------------------------------------------------------------- position_limits


def test_pendulum1_limit_keeps_its_limits_in_the_plant_the_urdfs_and_the_reference():
    plant = plants.get("pendulum1_limit")
    lower, upper = LIMIT_PENDULUM_BOUNDS
    assert (lower, upper) == (-3.0, 0.5)
    assert plant.limits == "keep" and plant.torque_limits is None and plant.joints == ("joint1",)
    assert plant.position_limits.shape == (1, 2) and plant.position_limits.tolist() == [[-3.0, 0.5]]
    reference = plant.reference()
    assert reference.position_limits.tolist() == [[-3.0, 0.5]]
    assert reference.model.lowerPositionLimit.tolist() == [-3.0]  # Pinocchio read them from the reference URDF
    assert reference.model.upperPositionLimit.tolist() == [0.5]
    for text in plant.prepared.texts:
        assert _joint_types(text) == {"joint1": ("revolute", "-3.0", "0.5")}
    assert "position limits kept (enforced by engines declaring joint_limits)" in plant.describe()["normalisation"]
    assert plant.describe()["limits"] == "keep" and plant.source()["limits"] == "keep"
    # hangs at q = 0 under gravity -z, swinging in the x-z plane: 1 kg at 0.5 m
    assert reference.gravity([0.0]) == pytest.approx([0.0], abs=1e-15)
    assert reference.gravity([0.5]) == pytest.approx([0.5 * 9.81 * np.sin(0.5)], rel=1e-12)
    assert reference.point_position("tip", [0.0]) == pytest.approx([0.0, 0.0, -0.5], abs=1e-15)
    assert abs(reference.point_position("tip", [0.3])[1]) < 1e-15


def test_a_continuous_joint_has_no_limits_and_the_rows_follow_the_plant_order(tmp_path):
    path = _two_joints(tmp_path)
    kept = Plant.from_urdf(path, limits="keep")
    assert kept.position_limits.shape == (2, 2)
    assert kept.position_limits.tolist() == [[-1.2, 0.7], [-INF, INF]]
    assert kept.reference().position_limits.tolist() == [[-1.2, 0.7], [-INF, INF]]
    assert _joint_types(kept.prepared.texts[1]) == {"j1": ("revolute", "-1.2", "0.7"), "j2": ("continuous", None, None)}
    # the reference writes continuous as revolute (q an angle) with the placeholders, read back as +-inf
    assert _joint_types(kept.prepared.texts[0]) == {
        "j1": ("revolute", "-1.2", "0.7"),
        "j2": ("revolute", "-1e6", "1e6"),
    }
    swapped = Plant.from_urdf(path, joints=("j2", "j1"), limits="keep")
    assert swapped.position_limits.tolist() == [[-INF, INF], [-1.2, 0.7]]
    assert swapped.reference().position_limits.tolist() == [[-INF, INF], [-1.2, 0.7]]


def test_remove_gives_every_joint_infinite_limits_and_the_urdfs_none(tmp_path):
    removed = Plant.from_urdf(_two_joints(tmp_path))
    assert removed.limits == "remove"
    assert removed.position_limits.tolist() == [[-INF, INF], [-INF, INF]]
    assert removed.reference().position_limits.tolist() == [[-INF, INF], [-INF, INF]]
    assert _joint_types(removed.prepared.texts[1]) == {
        "j1": ("continuous", None, None),
        "j2": ("continuous", None, None),
    }
    assert "revolute position limits removed (no engine enforces them alike)" in removed.prepared.changes
    assert "limits" not in removed.describe() and "limits" not in removed.source()
    for plant in (removed, plants.get("arm4"), plants.get("pendulum3")):
        assert np.all(np.isinf(plant.position_limits)) and plant.position_limits.shape == (plant.n, 2)


def test_a_prismatic_joint_keeps_its_limits_in_metres(tmp_path):
    path = _urdf(
        tmp_path,
        _joint("slide", "prismatic", "base", "cart", 'lower="-0.25" upper="0.4" effort="10" velocity="5"'),
        _link("cart"),
    )
    kept = Plant.from_urdf(path, limits="keep")
    assert kept.position_limits.tolist() == [[-0.25, 0.4]] == kept.reference().position_limits.tolist()
    assert _joint_types(kept.prepared.texts[1]) == {"slide": ("prismatic", "-0.25", "0.4")}
    removed = Plant.from_urdf(path)
    assert _joint_types(removed.prepared.texts[1]) == {"slide": ("prismatic", "-1e6", "1e6")}
    assert removed.position_limits.tolist() == [[-INF, INF]]


# ---------------------------------------------------------------------------------------- digests and records

#: plant_digest of the in-repository built-in plants before ``Plant.limits`` existed: "remove" keeps them.
DIGESTS_BEFORE_LIMITS = {
    "arm4": "93cf7d211fe4dcc1",
    "fourbar": "de74dce5889086f2",
    "pendulum1": "3fc41d103e40c8f8",
    "pendulum2": "1390cef73c0f1a8b",
    "pendulum3": "b083f784e7528c88",
    "pendulum3_coupled": "381ca1234acc379d",
}


@pytest.mark.parametrize("name", sorted(DIGESTS_BEFORE_LIMITS))
def test_remove_keeps_the_digest_of_every_builtin_plant(name):
    plant = plants.get(name)
    assert plant.limits == "remove"
    assert plant_digest(plant) == DIGESTS_BEFORE_LIMITS[name]


def test_no_other_builtin_plant_records_the_field_at_its_default():
    for name in plants.names():
        plant = plants.get(name)
        if name == "pendulum1_limit":
            continue
        assert plant.limits == "remove", name
        assert "limits" not in plant.describe() and "limits" not in plant.source(), name
        assert not any("position limits kept" in change for change in plant.prepared.changes), name


def test_keep_changes_the_digest_and_survives_source_and_from_source(tmp_path):
    path = _two_joints(tmp_path)
    kept, removed = Plant.from_urdf(path, limits="keep"), Plant.from_urdf(path)
    assert plant_digest(kept) != plant_digest(removed)
    assert kept.prepared.reference_path != removed.prepared.reference_path
    again = Plant.from_source(json.loads(json.dumps(kept.source())))
    assert again == kept and plant_digest(again) == plant_digest(kept)
    assert Plant.from_source(removed.source()).limits == "remove"
    assert kept.with_(limits="remove").position_limits.tolist() == removed.position_limits.tolist()


# ----------------------------------------------------------------------------------------------- the TOML key

EXPERIMENT = """
[experiment]
name = "limits"
engines = ["mujoco"]

[[scenario]]
name = "s"
{plant}
target = [0.0, 0.0]
duration = 0.01
{extra}

[[controller]]
label = "zero"
type = "zero_torque"
"""


def _parse(tmp_path, extra: str = "", plant: str | None = None):
    path = _two_joints(tmp_path)
    text = EXPERIMENT.format(plant=plant or f'urdf = "{path}"', extra=extra)
    return parse(text, source="limits.toml", base_dir=tmp_path)


def test_the_experiment_key_limits(tmp_path):
    assert _parse(tmp_path).plants()["s"].limits == "remove"
    kept = _parse(tmp_path, 'limits = "keep"').plants()["s"]
    assert kept.limits == "keep" and kept.position_limits.tolist() == [[-1.2, 0.7], [-INF, INF]]
    assert _parse(tmp_path, 'limits = "remove"').plants()["s"].limits == "remove"
    case = _parse(tmp_path, 'limits = "keep"').cases()[0]
    assert (
        case.scenario.plant_source["limits"] == "keep"
        and "limits" not in _parse(tmp_path).cases()[0].scenario.plant_source
    )
    assert case.scenario.build_plant() == kept  # a stored case rebuilds the plant that keeps its limits


def test_bad_values_of_the_experiment_key_are_one_line_errors(tmp_path):
    with pytest.raises(ExperimentError) as info:
        _parse(tmp_path, 'limits = "hard"')
    _one_line(info.value, "limits.toml", "scenario[0].limits = 'hard'", '"remove"', '"keep"')
    with pytest.raises(ExperimentError) as info:
        _parse(tmp_path, "limits = true")
    _one_line(info.value, "limits.toml", "limits")
    with pytest.raises(ExperimentError) as info:
        _parse(tmp_path, 'limits = "keep"', plant='plant = "pendulum2"')
    _one_line(info.value, "limits", "is an option of urdf")
    with pytest.raises(ExperimentError) as info:
        _parse(tmp_path, 'limits = "keep"\nq0 = [1.0, 0.0]').cases()
    _one_line(info.value, "limits.toml", "q0['j1'] = 1", "[-1.2, 0.7]")


# ------------------------------------------------------------------------------------------------- bad values


def test_bad_values_are_one_line_errors(tmp_path):
    path = _two_joints(tmp_path)
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(path, limits="hard")
    _one_line(info.value, "limits='hard'", "'remove'", "'keep'")
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(path, limits="keep", q0=(0.0, 0.0)).with_(limits=None)
    _one_line(info.value, "limits=None")
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(path, limits="keep", q0=(0.8, 0.0))
    _one_line(info.value, "q0['j1'] = 0.8", "[-1.2, 0.7]", "limits='keep'")
    assert Plant.from_urdf(path, q0=(0.8, 0.0)).q0 == (0.8, 0.0)  # no limits, no bound on q0
    with pytest.raises(PlantError) as info:
        plants.get("pendulum1_limit").with_(q0=(0.6,))
    _one_line(info.value, "pendulum1_limit", "q0['joint1'] = 0.6")


@pytest.mark.parametrize(
    "limit, fragments",
    [
        ('upper="0.7" effort="10" velocity="5"', ["joint 'j1' (revolute)", "no finite <limit", "continuous"]),
        ('lower="abc" upper="0.7" effort="10" velocity="5"', ["joint 'j1' (revolute)", "no finite <limit"]),
        ('lower="-inf" upper="0.7" effort="10" velocity="5"', ["no finite <limit"]),
        ('lower="0.7" upper="0.7" effort="10" velocity="5"', ["lower=0.7 >= upper=0.7", "locked_joints"]),
        ('lower="1" upper="-1" effort="10" velocity="5"', ["lower=1 >= upper=-1"]),
    ],
)
def test_keep_refuses_limits_it_cannot_use_and_remove_ignores_them(tmp_path, limit, fragments):
    path = _urdf(tmp_path, _joint("j1", "revolute", "base", "upper", limit), _link("upper"))
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path, limits="keep")
    _one_line(info.value, path, *fragments)
    assert Plant.from_urdf(path).position_limits.tolist() == [[-INF, INF]]


def test_a_locked_joint_has_no_row_and_keeps_no_limit(tmp_path):
    path = _two_joints(tmp_path)
    plant = Plant.from_urdf(path, limits="keep", locked_joints={"j1": 0.2})
    assert plant.joints == ("j2",) and plant.position_limits.tolist() == [[-INF, INF]]
    assert _joint_types(plant.prepared.texts[1]) == {"j2": ("continuous", None, None)}
