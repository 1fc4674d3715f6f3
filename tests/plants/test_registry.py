"""The plant registry and Plant.from_urdf's checks of the spec (not the file: see test_urdf.py)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import plants
from plants import Plant, PlantError, UnknownPlantError

MODELS = Path(plants.__file__).parent / "models"
BUILTIN = ("arm4", "panda", "pendulum1", "pendulum2", "pendulum3")


@pytest.fixture
def scratch_name():
    """A registry name that is removed again after the test."""
    name = "test_registry_scratch_plant"
    yield name
    if name in plants.names():
        plants.unregister(name)


def pendulum1(name: str, **kwargs) -> Plant:
    return Plant.from_urdf(MODELS / "pendulum1.urdf", name=name, **kwargs)


def test_builtins_registered():
    names = plants.names()
    assert names == sorted(names)
    assert set(BUILTIN) <= set(names)


@pytest.mark.parametrize("name", BUILTIN)
def test_get_builtin(name):
    plant = plants.get(name)
    assert isinstance(plant, Plant) and plant.name == name
    assert plants.get(name) is plant  # built once, then cached
    assert len(plant.q0) == len(plant.qd0) == plant.n == len(plant.joints)
    assert plant.description


def test_builtin_details():
    assert plants.get("pendulum3").torque_limits == (8.0, 4.0, 1.5)
    assert plants.get("arm4").torque_limits == (40.0, 40.0, 20.0, 10.0)  # torque_limits="urdf"
    panda = plants.get("panda")
    assert panda.n == 7 and all(j.startswith("panda_joint") for j in panda.joints)
    assert dict(panda.locked_joints) == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}


def test_unknown_plant_lists_known_ones():
    with pytest.raises(UnknownPlantError) as info:
        plants.get("no_such_plant")
    message = str(info.value)
    assert "'no_such_plant'" in message and "\n" not in message
    for name in plants.names():
        assert name in message
    assert isinstance(info.value, KeyError) and isinstance(info.value, PlantError)


def test_register_plant(scratch_name):
    plant = pendulum1(scratch_name)
    plants.register(plant)
    assert scratch_name in plants.names()
    assert plants.get(scratch_name) is plant
    assert plants.registry()[scratch_name] is plant
    plants.unregister(scratch_name)
    assert scratch_name not in plants.names()


def test_register_factory_is_lazy(scratch_name):
    calls = []

    def factory():
        calls.append(1)
        return pendulum1(scratch_name)

    plants.register(factory, name=scratch_name)
    assert calls == []
    assert plants.get(scratch_name).name == scratch_name
    plants.get(scratch_name)
    assert calls == [1]


def test_duplicate_refused_unless_overwrite(scratch_name):
    first, second = pendulum1(scratch_name), pendulum1(scratch_name, q0=[0.3])
    plants.register(first)
    with pytest.raises(PlantError, match="already registered"):
        plants.register(second)
    assert plants.get(scratch_name) is first
    plants.register(second, overwrite=True)
    assert plants.get(scratch_name) is second


def test_builtin_name_refused():
    with pytest.raises(PlantError, match="'pendulum1' is already registered"):
        plants.register(pendulum1("pendulum1"))


def test_register_name_mismatch(scratch_name):
    with pytest.raises(PlantError, match="registered as"):
        plants.register(pendulum1("other"), name=scratch_name)


def test_register_factory_needs_name():
    with pytest.raises(PlantError, match="name="):
        plants.register(lambda: pendulum1("x"))


def test_factory_returning_non_plant(scratch_name):
    plants.register(lambda: 42, name=scratch_name)
    with pytest.raises(PlantError, match="returned int"):
        plants.get(scratch_name)


@pytest.mark.parametrize("entry", [42, "pendulum1", None, Plant], ids=["int", "string", "None", "class"])
def test_register_refuses_what_is_not_a_plant(scratch_name, entry):
    with pytest.raises(PlantError, match="register a plants.Plant|module:attr"):
        plants.register(entry, name=scratch_name)
    assert scratch_name not in plants.names()


def test_unregister_unknown_and_builtin():
    with pytest.raises(UnknownPlantError, match="unknown plant 'no_such_plant'"):
        plants.unregister("no_such_plant")
    with pytest.raises(PlantError, match="built in"):
        plants.unregister("pendulum3")
    assert "pendulum3" in plants.names()


def test_unknown_plant_suggests_the_closest():
    with pytest.raises(UnknownPlantError, match=r"unknown plant 'pendulm3' \(did you mean 'pendulum3'\?\)"):
        plants.get("pendulm3")


def test_registry_view_is_read_only():
    with pytest.raises(TypeError):
        plants.registry()["x"] = None


# ------------------------------------------------------------------------------------------------------
# Plant.from_urdf spec checks


def test_joint_order_is_kept():
    plant = Plant.from_urdf(MODELS / "pendulum2.urdf", name="p2", joints=["joint2", "joint1"])
    assert plant.joints == ("joint2", "joint1")
    # the reference follows the plant's order: swapping joints swaps M's rows and columns
    base = plants.get("pendulum2").reference().mass_matrix([0.3, -0.7])
    swapped = plant.reference().mass_matrix([-0.7, 0.3])
    assert swapped[0, 0] == pytest.approx(base[1, 1], rel=1e-14)
    assert swapped[0, 1] == pytest.approx(base[1, 0], rel=1e-14)


@pytest.mark.parametrize(
    "joints", [["joint1"], ["joint1", "joint1"], ["joint1", "nope"], ["joint1", "joint2", "joint3"]], ids=str
)
def test_wrong_joints_list(joints):
    with pytest.raises(PlantError, match="permutation") as info:
        Plant.from_urdf(MODELS / "pendulum2.urdf", name="p2", joints=joints)
    assert "\n" not in str(info.value) and "'p2'" in str(info.value)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"torque_limits": (1.0, 2.0, 3.0)}, "torque_limits = (1.0, 2.0, 3.0) has 3 values"),
        ({"torque_limits": (1.0, 0.0)}, "must be > 0"),
        ({"torque_limits": (1.0, math.nan)}, "NaN"),
        ({"torque_limits": "max"}, "torque_limits='max'"),
        ({"q0": (math.nan, 0.0)}, "q0"),
        ({"q0": (0.0, 0.0, 0.0)}, "q0 = (0.0, 0.0, 0.0) has 3 values"),
        ({"qd0": (math.inf, 0.0)}, "qd0"),
    ],
    ids=[
        "torque_limits_length",
        "torque_limit_zero",
        "torque_limit_nan",
        "torque_limits_word",
        "q0_nan",
        "q0_length",
        "qd0_inf",
    ],
)
def test_bad_spec(kwargs, fragment):
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(MODELS / "pendulum2.urdf", name="p2", **kwargs)
    message = str(info.value)
    assert fragment in message and "'p2'" in message and "\n" not in message


def test_scalar_and_infinite_torque_limits():
    assert pendulum1("p", torque_limits=3.0).torque_limits == (3.0,)
    assert pendulum1("p", torque_limits=math.inf).torque_limits == (math.inf,)  # unlimited is allowed


def test_with_validates():
    plant = plants.get("pendulum2")
    assert plant.with_(q0=(0.1, 0.2)).q0 == (0.1, 0.2)
    with pytest.raises(PlantError, match="NaN"):
        plant.with_(q0=(math.nan, 0.0))
    with pytest.raises(PlantError, match=r"q0 = \(0.1,\) has 1 values"):
        plant.with_(q0=(0.1,))


def test_describe_is_json_friendly():
    import json

    record = plants.get("arm4").describe()
    assert json.loads(json.dumps(record)) == record
    assert record["damping"] == [0.0, 0.05, 0.0, 0.0]
    assert record["normalisation"]


def test_constraint_specs_are_exported_where_the_how_to_says():
    """docs/howto-plant.md names plants.PinPoint and plants.CoupleJoints (before: they did not exist there)."""
    import plants.constraints

    assert plants.PinPoint is plants.constraints.PinPoint and plants.CoupleJoints is plants.constraints.CoupleJoints
    doc = (Path(plants.__file__).parent.parent / "docs" / "howto-plant.md").read_text()
    assert "plants.PinPoint(" in doc and "plants.CoupleJoints(" in doc
