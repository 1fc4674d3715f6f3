"""Contact on the plant side: ``Plant.collision`` ("none" | "primitives"), ``Plant.environment``, the engine URDF
that keeps primitive collision shapes (moved with merged fixed links; a mesh refused), ``Plant.collision_spheres``,
the built-in ``ball_drop`` and ``arm2_press``, the experiment keys ``collision`` and ``environment``, and the
records and digests of the plants that do not use them."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import plants
from harness.spec.experiment import ExperimentError, parse
from harness.spec.identity import plant_digest
from plants import Plant, PlantError, URDFError
from plants.environment import Box, Environment, SceneError
from plants.models.generate import ARM2_Q0, BALL_DROP_HEIGHT, SPHERE_RADIUS


def _one_line(exc: BaseException, *fragments: str) -> str:
    message = str(exc)
    assert "\n" not in message and "Traceback" not in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


_INERTIAL = (
    '<inertial><origin xyz="0 0 -0.25"/><mass value="1"/>'
    '<inertia ixx="0.02" iyy="0.02" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>'
)


def _urdf(tmp_path, collisions: str = "", tool_collisions: str = "", name: str = "arm", file: str = "arm") -> str:
    """One revolute joint about y; ``collisions`` inside the moving link, ``tool_collisions`` inside a massless
    tool link welded to it by a fixed joint 0.5 m down and yawed by 0.3 rad."""
    text = (
        f'<robot name="{name}"><link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="link1"/><axis xyz="0 1 0"/>'
        '<limit lower="-2" upper="2" effort="10" velocity="5"/></joint>'
        f'<link name="link1">{_INERTIAL}{collisions}</link>'
        '<joint name="tool_joint" type="fixed"><origin xyz="0 0 -0.5" rpy="0 0 0.3"/><parent link="link1"/>'
        f'<child link="tool"/></joint><link name="tool">{tool_collisions}</link></robot>'
    )
    path = tmp_path / f"{file}.urdf"
    path.write_text(text)
    return str(path)


def _sphere(radius: float = 0.05, xyz: str = "0 0 0", rpy: str = "0 0 0") -> str:
    return f'<collision><origin xyz="{xyz}" rpy="{rpy}"/><geometry><sphere radius="{radius}"/></geometry></collision>'


def _engine_collisions(plant: Plant) -> dict[str, list[ET.Element]]:
    root = ET.fromstring(plant.prepared.texts[1])
    return {link.get("name"): link.findall("collision") for link in root.iter("link")}


# ------------------------------------------------------------------------------- contact-free plants unchanged

#: plant_digest of the in-repository built-in plants before ``Plant.collision`` and ``Plant.environment`` existed.
DIGESTS_BEFORE_CONTACT = {
    "arm4": "93cf7d211fe4dcc1",
    "fourbar": "de74dce5889086f2",
    "pendulum1": "3fc41d103e40c8f8",
    "pendulum1_limit": "33017a25c42a1688",
    "pendulum2": "1390cef73c0f1a8b",
    "pendulum3": "b083f784e7528c88",
    "pendulum3_coupled": "381ca1234acc379d",
}


@pytest.mark.parametrize("name", sorted(DIGESTS_BEFORE_CONTACT))
def test_the_defaults_keep_the_digest_of_every_builtin_plant(name):
    plant = plants.get(name)
    assert plant.collision == "none" and plant.environment.empty and plant.collision_spheres == ()
    assert plant_digest(plant) == DIGESTS_BEFORE_CONTACT[name]


def test_no_contact_free_plant_records_the_fields():
    for name in plants.names():
        plant = plants.get(name)
        if name in ("ball_drop", "arm2_press"):
            continue
        for record in (plant.describe(), plant.source()):
            assert "collision" not in record and "environment" not in record, name
        assert not any("collision shapes kept" in change for change in plant.prepared.changes), name


def test_collision_none_ignores_collision_elements(tmp_path):
    """The same URDF with and without <collision> elements gives the same normalised texts by default."""
    bare = Plant.from_urdf(_urdf(tmp_path, file="bare"))
    box = '<collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>'
    with_shapes = Plant.from_urdf(_urdf(tmp_path, _sphere() + box, _sphere(0.02), file="shaped"))
    assert with_shapes.prepared.texts == bare.prepared.texts
    assert with_shapes.prepared.changes == bare.prepared.changes and with_shapes.collision_spheres == ()


# ------------------------------------------------------------------------------------ primitive shapes kept


def test_primitives_are_kept_in_the_engine_urdf_only_and_move_with_merged_links(tmp_path):
    path = _urdf(
        tmp_path,
        _sphere(0.04, xyz="0.1 0 -0.2")
        + '<collision><origin xyz="0 0 -0.25"/><geometry><box size="0.1 0.2 0.5"/></geometry></collision>',
        _sphere(0.03, xyz="0.02 0 0")
        + '<collision><geometry><cylinder radius="0.01" length="0.05"/></geometry></collision>',
    )
    plant = Plant.from_urdf(path, collision="primitives")
    assert "<collision" not in plant.prepared.texts[0]  # the reference has no geometry
    kept = _engine_collisions(plant)
    assert "tool" not in kept  # merged into link1
    shapes = [(c.find("geometry")[0].tag, dict(c.find("geometry")[0].attrib)) for c in kept["link1"]]
    assert shapes == [
        ("sphere", {"radius": "0.04"}),
        ("box", {"size": "0.1 0.2 0.5"}),
        ("sphere", {"radius": "0.03"}),
        ("cylinder", {"radius": "0.01", "length": "0.05"}),
    ]
    tool_sphere = kept["link1"][2].find("origin")
    xyz = [float(v) for v in tool_sphere.get("xyz").split()]
    rpy = [float(v) for v in tool_sphere.get("rpy").split()]
    np.testing.assert_allclose(xyz, [0.02 * np.cos(0.3), 0.02 * np.sin(0.3), -0.5], atol=1e-15)
    np.testing.assert_allclose(rpy, [0.0, 0.0, 0.3], atol=1e-15)
    # the spheres in the frames of the user's links (frames of the reference model)
    assert plant.collision_spheres == (("link1", (0.1, 0.0, -0.2), 0.04), ("tool", (0.02, 0.0, 0.0), 0.03))
    centre = plant.reference().point_position("tool", [0.0], plant.collision_spheres[1][1])
    np.testing.assert_allclose(centre, [0.02 * np.cos(0.3), 0.02 * np.sin(0.3), -0.5], atol=1e-15)
    assert any("sphere on link1, box on link1, sphere on tool, cylinder on tool" in c for c in plant.prepared.changes)
    assert plant.prepared.engine_path != Plant.from_urdf(path).prepared.engine_path


def test_a_collision_mesh_is_refused_in_one_line_naming_the_link(tmp_path):
    (tmp_path / "hand.stl").write_text("solid x\nendsolid x\n")
    path = _urdf(tmp_path, tool_collisions='<collision><geometry><mesh filename="hand.stl"/></geometry></collision>')
    assert Plant.from_urdf(path).collision == "none"  # contact-free: the mesh is dropped as before
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path, collision="primitives")
    _one_line(info.value, "collision = primitives takes sphere, box and cylinder shapes; link 'tool' has a mesh")


@pytest.mark.parametrize(
    "collision, fragments",
    [
        ('<collision><geometry><capsule radius="0.1" length="0.2"/></geometry></collision>', ["'capsule' geometry"]),
        ("<collision/>", ["without geometry"]),
        ('<collision><geometry><sphere radius="-1"/></geometry></collision>', ["sphere radius = '-1'", "> 0 (m)"]),
        ('<collision><geometry><box size="1 2"/></geometry></collision>', ["box size = '1 2'", "3 finite numbers"]),
        ('<collision><geometry><cylinder radius="0.1"/></geometry></collision>', ["cylinder length = None"]),
        ('<collision><origin xyz="0 0"/><geometry><sphere radius="1"/></geometry></collision>', ["collision origin"]),
    ],
)
def test_bad_collision_shapes_are_one_line_errors(tmp_path, collision, fragments):
    path = _urdf(tmp_path, collision)
    Plant.from_urdf(path)  # ignored by default
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path, collision="primitives")
    _one_line(info.value, "link1" if "origin" not in collision else "link 'link1' collision", *fragments)


# --------------------------------------------------------------------------------------- the built-in plants


def test_ball_drop():
    plant = plants.get("ball_drop")
    assert plant.joints == ("z",) and plant.q0 == (BALL_DROP_HEIGHT,) and plant.torque_limits is None
    assert plant.limits == "remove" and plant.collision == "primitives"
    assert plant.environment == Environment(ground=True, friction=0.5)
    assert plant.collision_spheres == (("ball", (0.0, 0.0, 0.0), SPHERE_RADIUS),)
    reference = plant.reference()
    for height in (0.5, 0.05, 0.0):  # q is the height of the centre above the ground
        np.testing.assert_allclose(reference.point_position("ball", [height]), [0.3, 0.0, height], atol=1e-15)
    np.testing.assert_allclose(reference.mass_matrix([0.2]), [[1.0]], atol=1e-15)
    np.testing.assert_allclose(reference.gravity([0.2]), [9.81], rtol=1e-12)


def test_arm2_press_rests_its_tip_on_the_box_at_q0():
    plant = plants.get("arm2_press")
    assert plant.joints == ("joint1", "joint2") and plant.q0 == ARM2_Q0
    assert plant.collision == "primitives" and not plant.environment.ground
    (table,) = plant.environment.boxes
    assert table == Box("table", position=(0.0, 0.0, -0.05), size=(2.0, 2.0, 0.1))
    assert plant.environment.friction == 0.5
    ((link, centre, radius),) = plant.collision_spheres
    assert (link, centre, radius) == ("link2", (0.0, 0.0, -0.5), SPHERE_RADIUS)
    tip = plant.reference().point_position(link, plant.q0, centre)
    top = table.position[2] + table.size[2] / 2
    assert abs(tip[2] - radius - top) < 1e-15
    assert abs(tip[0] - table.position[0]) < table.size[0] / 2 - 0.5  # room to slide either way


def test_the_environment_enters_the_digest_and_survives_source_and_from_source():
    ball = plants.get("ball_drop")
    record = ball.describe()
    assert record["collision"] == "primitives" and record["environment"]["ground"] is True
    again = Plant.from_source(json.loads(json.dumps(ball.source())))
    assert again == ball and plant_digest(again) == plant_digest(ball)
    slippery = ball.with_(environment={"ground": True, "friction": 0.3})
    assert slippery.environment.friction == 0.3 and plant_digest(slippery) != plant_digest(ball)
    bare = ball.with_(environment=Environment())
    assert "environment" not in bare.describe() and plant_digest(bare) != plant_digest(ball)
    # an empty environment is the default whatever its friction: nothing to touch, nothing recorded
    assert ball.with_(environment=Environment(friction=0.9)) == bare


def test_an_environment_needs_shapes_to_touch_it(tmp_path):
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(_urdf(tmp_path, _sphere()), environment=Environment(ground=True))
    _one_line(info.value, "collision='none'", "collision='primitives'")
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(_urdf(tmp_path), collision="primitives", environment={"ground": True})
    _one_line(info.value, "no sphere, box or cylinder")
    with pytest.raises(PlantError) as info:
        Plant.from_urdf(_urdf(tmp_path), collision="spheres")
    _one_line(info.value, "collision='spheres'", "'primitives'")
    with pytest.raises(SceneError) as info:
        Plant.from_urdf(_urdf(tmp_path, _sphere()), collision="primitives", environment={"ground": True, "mu": 1})
    _one_line(info.value, "unknown key(s) mu")
    with pytest.raises(PlantError) as info:
        plants.get("ball_drop").with_(environment="ground")
    _one_line(info.value, "environment = 'ground'")


# ------------------------------------------------------------------------------------------- the TOML keys

EXPERIMENT = """
[experiment]
name = "contact"
engines = ["mujoco"]

[[scenario]]
name = "s"
{plant}
target = [0.0]
duration = 0.01
{extra}

[[controller]]
label = "zero"
type = "zero_torque"
"""


def _parse(tmp_path, extra: str = "", plant: str | None = None):
    path = _urdf(tmp_path, _sphere())
    text = EXPERIMENT.format(plant=plant or f'urdf = "{path}"', extra=extra)
    return parse(text, source="contact.toml", base_dir=tmp_path)


def test_the_experiment_keys_collision_and_environment(tmp_path):
    plain = _parse(tmp_path).plants()["s"]
    assert plain.collision == "none" and plain.environment.empty
    extra = (
        'collision = "primitives"\n'
        'environment = { ground = true, friction = 0.7, boxes = [{ name = "wall", position = [1, 0, 0.5], '
        "size = [0.1, 2, 1] }] }"
    )
    plant = _parse(tmp_path, extra).plants()["s"]
    assert plant.collision == "primitives" and plant.collision_spheres == (("link1", (0.0, 0.0, 0.0), 0.05),)
    assert plant.environment == Environment(
        ground=True, boxes=(Box("wall", (1.0, 0.0, 0.5), (0.1, 2.0, 1.0)),), friction=0.7
    )
    case = _parse(tmp_path, extra).cases()[0]
    assert case.scenario.plant_source["environment"]["friction"] == 0.7
    assert "environment" not in _parse(tmp_path).cases()[0].scenario.plant_source
    assert case.scenario.build_plant() == plant  # a stored case rebuilds the plant with its environment


@pytest.mark.parametrize(
    "extra, fragments",
    [
        ('collision = "meshes"', ["scenario[0].collision = 'meshes'", '"none"', '"primitives"']),
        ("collision = true", ["collision"]),
        ("environment = 3", ["environment"]),
        ('collision = "primitives"\nenvironment = { ground = "yes" }', ["scenario[0].environment: ground = 'yes'"]),
        ('collision = "primitives"\nenvironment = { floor = true }', ["scenario[0].environment: unknown key(s) floor"]),
        ('collision = "primitives"\nenvironment = { ground = true, friction = -1 }', ["friction = -1"]),
        ('collision = "primitives"\nenvironment = { ground = true, restitution = 0.5 }', ["restitution = 0.5"]),
        ('collision = "primitives"\nenvironment = { boxes = 3 }', ["scenario[0].environment.boxes = 3"]),
        (
            'collision = "primitives"\nenvironment = { boxes = [{ name = "b", position = [0, 0], size = [1, 1, 1] }] }',
            ["environment", "box 'b': position = [0, 0]"],
        ),
        ("environment = { ground = true }", ['scenario[0].environment needs collision = "primitives"']),
    ],
)
def test_bad_values_of_the_experiment_keys_are_one_line_errors(tmp_path, extra, fragments):
    with pytest.raises(ExperimentError) as info:
        _parse(tmp_path, extra)
    _one_line(info.value, "contact.toml", *fragments)


def test_a_registered_plant_brings_its_own_environment(tmp_path):
    for extra in ('collision = "primitives"', "environment = { ground = true }"):
        with pytest.raises(ExperimentError) as info:
            _parse(tmp_path, extra, plant='plant = "ball_drop"')
        _one_line(info.value, "contact.toml", "is an option of urdf")
    plant = _parse(tmp_path, plant='plant = "ball_drop"').plants()["s"]
    assert plant is plants.get("ball_drop")
