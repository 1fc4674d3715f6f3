"""URDF checking and normalisation (plants.urdf): bad input fails early in one line naming the file and the
offending element; good features that engines handle differently come out as the same model."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import plants
from plants import Plant, URDFError
from plants.urdf import read_urdf

MODELS = Path(plants.__file__).parent / "models"

INERTIA = 'ixx="0.021" ixy="0.001" ixz="-0.0015" iyy="0.023" iyz="0.0008" izz="0.004"'


def link(name: str, mass: float | None = 1.0, inertia: str = INERTIA, extra: str = "") -> str:
    if mass is None:
        return f'<link name="{name}">{extra}</link>'
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 -0.25" rpy="0.3 -0.2 0.5"/><mass value="{mass}"/>'
        f"<inertia {inertia}/></inertial>{extra}</link>"
    )


def joint(
    name: str,
    parent: str,
    child: str,
    jtype: str = "revolute",
    axis: str | None = "0 1 0",
    extra: str = "",
    limit: str = '<limit lower="-3" upper="3" effort="50" velocity="20"/>',
) -> str:
    axis_elem = f'<axis xyz="{axis}"/>' if axis is not None else ""
    return (
        f'<joint name="{name}" type="{jtype}"><origin xyz="0 0 -0.5" rpy="0 0 0"/><parent link="{parent}"/>'
        f'<child link="{child}"/>{axis_elem}{limit if jtype != "fixed" else ""}{extra}</joint>'
    )


def write(tmp_path: Path, *parts: str, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text('<?xml version="1.0"?>\n<robot name="testbot">' + "".join(parts) + "</robot>\n")
    return path


def two_link(**second_joint) -> tuple[str, ...]:
    """base -> (joint1) -> link1 -> (joint2, customisable) -> link2."""
    return (
        link("base", None),
        joint("joint1", "base", "link1"),
        link("link1"),
        joint("joint2", "link1", "link2", **second_joint),
        link("link2", 0.5),
    )


def assert_one_line_error(info, path: Path, *fragments: str) -> None:
    message = str(info.value)
    assert "\n" not in message, message
    assert str(path.resolve()) in message or str(path) in message, message
    for fragment in fragments:
        assert fragment in message, message


# ------------------------------------------------------------------------------------------------------
# bad input


def test_missing_file(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, "not found")


def test_malformed_xml(tmp_path):
    text = (MODELS / "pendulum1.urdf").read_text()
    path = tmp_path / "truncated.urdf"
    path.write_text(text[: len(text) // 2])
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, "malformed")


def test_root_element_not_robot(tmp_path):
    path = tmp_path / "model.sdf"
    path.write_text('<sdf version="1.6"><model name="m"/></sdf>')
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, "<sdf>", "<robot>")


# (parts of the URDF, fragments the message must contain)
BAD = {
    "negative_mass": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm", -1.0)),
        ["'arm'", "negative mass"],
    ),
    "non_numeric_mass": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm", "heavy")),
        ["'arm'", "mass"],
    ),
    "triangle_inequality": (
        lambda: (
            link("base", None),
            joint("j", "base", "arm"),
            link("arm", 1.0, 'ixx="1" iyy="1" izz="3" ixy="0" ixz="0" iyz="0"'),
        ),
        ["'arm'", "triangle inequality"],
    ),
    "not_psd": (  # eigenvalues -1, 1, 3
        lambda: (
            link("base", None),
            joint("j", "base", "arm"),
            link("arm", 1.0, 'ixx="1" iyy="1" izz="1" ixy="2" ixz="0" iyz="0"'),
        ),
        ["'arm'", "negative principal moment"],
    ),
    "zero_axis": (lambda: two_link(axis="0 0 0"), ["'joint2'", "zero axis"]),
    "floating_joint": (lambda: two_link(jtype="floating"), ["'joint2'", "'floating'"]),
    "planar_joint": (lambda: two_link(jtype="planar"), ["'joint2'", "'planar'"]),
    "mimic_not_locked": (
        lambda: two_link(extra='<mimic joint="joint1" multiplier="1"/>'),
        ["'joint2'", "mimic", "locked_joints"],
    ),
    "coulomb_friction": (
        lambda: two_link(extra='<dynamics damping="0" friction="0.1"/>'),
        ["'joint2'", "Coulomb friction", "friction='drop'"],
    ),
    "negative_damping": (lambda: two_link(extra='<dynamics damping="-0.1"/>'), ["'joint2'", "negative damping"]),
    "child_of_two_joints": (
        lambda: (link("base", None), joint("j1", "base", "arm"), joint("j2", "base", "arm"), link("arm")),
        ["'arm'", "child of two joints"],
    ),
    "undefined_link": (
        lambda: (link("base", None), joint("j", "base", "ghost"), link("arm")),
        ["'j'", "'ghost'", "not defined"],
    ),
    "link_defined_twice": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm"), link("arm")),
        ["'arm'", "twice"],
    ),
    "two_roots": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm"), link("stray")),
        ["root link", "stray"],
    ),
    # tree shapes that once ended in a bare KeyError ("simxval: error: b") or a message naming no joint
    "loop_of_two_links": (
        lambda: (
            link("base", None),
            joint("j", "base", "arm"),
            link("arm"),
            joint("ab", "a", "b"),
            joint("ba", "b", "a"),
            link("a"),
            link("b"),
        ),
        ["loop", "'ab' (a -> b)", "'ba' (b -> a)", "'a'", "'b'"],
    ),
    "loop_of_three_links": (
        lambda: (
            link("base", None),
            joint("j", "base", "arm"),
            link("arm"),
            joint("ab", "a", "b"),
            joint("bc", "b", "c"),
            joint("ca", "c", "a"),
            link("a"),
            link("b"),
            link("c"),
        ),
        ["loop", "'ab'", "'bc'", "'ca'", "'a', 'b', 'c'"],
    ),
    "root_is_a_child": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm"), joint("back", "arm", "base")),
        ["loop", "'j' (base -> arm)", "'back' (arm -> base)", "no link is left as the root"],
    ),
    "joint_to_itself": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm"), joint("self", "arm", "arm")),
        ["'self'", "both parent and child"],
    ),
    "joint_defined_twice": (
        lambda: (link("base", None), joint("j", "base", "arm"), link("arm"), joint("j", "arm", "hand"), link("hand")),
        ["'j'", "twice"],
    ),
    "no_links": (lambda: (), ["no <link>"]),
    "no_moving_joint": (
        lambda: (link("base"), joint("j", "base", "arm", jtype="fixed"), link("arm")),
        ["no moving joints"],
    ),
    "only_massless_links_move": (
        lambda: (link("base"), joint("j", "base", "arm"), link("arm", None)),
        ["'j'", "massless"],
    ),
    "bad_origin": (
        lambda: (link("base", None), joint("j", "base", "arm").replace('xyz="0 0 -0.5"', 'xyz="0 0"'), link("arm")),
        ["'j'", "origin xyz"],
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_urdf(tmp_path, case):
    parts, fragments = BAD[case]
    path = write(tmp_path, *parts())
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, *fragments)


def test_locked_joint_must_be_a_moving_joint(tmp_path):
    path = write(tmp_path, *two_link())
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path, locked_joints={"elbow": 0.0})
    assert_one_line_error(info, path, "'elbow'", "locked joint")


# Joint numbers that once escaped the one-line URDFError (bare float() errors) or were accepted and failed
# later in Pinocchio, far from the file: each must now be refused at read time, naming file and joint.
BAD_NUMBERS = {
    "damping_not_a_number": '<dynamics damping="abc"/>',
    "friction_not_a_number": '<dynamics friction="abc"/>',
    "damping_nan": '<dynamics damping="nan"/>',
    "effort_not_a_number": 'effort="abc"',
    "effort_nan": 'effort="nan"',
    "effort_negative": 'effort="-5"',
}


@pytest.mark.parametrize("case", list(BAD_NUMBERS))
def test_bad_joint_numbers(tmp_path, case):
    snippet = BAD_NUMBERS[case]
    if snippet.startswith("effort"):
        parts = two_link(limit=f'<limit lower="-3" upper="3" {snippet} velocity="20"/>')
    else:
        parts = two_link(extra=snippet)
    path = write(tmp_path, *parts)
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, "'joint2'")


def mesh_urdf(tmp_path, filename: str) -> Path:
    visual = f'<visual><geometry><mesh filename="{filename}"/></geometry></visual>'
    return write(tmp_path, link("base", None), joint("j", "base", "arm"), link("arm", 1.0, extra=visual))


def test_missing_package_mesh(tmp_path):
    path = mesh_urdf(tmp_path, "package://pkg/meshes/arm.stl")
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, "'arm'", "package://pkg/meshes/arm.stl", "package_dirs")


def test_package_mesh_found_with_package_dirs(tmp_path):
    mesh = tmp_path / "share" / "pkg" / "meshes" / "arm.stl"
    mesh.parent.mkdir(parents=True)
    mesh.write_text("solid arm\nendsolid arm\n")
    path = mesh_urdf(tmp_path, "package://pkg/meshes/arm.stl")
    plant = Plant.from_urdf(path, package_dirs=[tmp_path / "share"])
    assert plant.joints == ("j",)
    assert any("meshes dropped" in change for change in plant.prepared.changes)
    assert "mesh" not in plant.prepared.engine_path.read_text()


def test_relative_mesh(tmp_path):
    path = mesh_urdf(tmp_path, "meshes/arm.stl")
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    assert_one_line_error(info, path, "meshes/arm.stl")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "arm.stl").write_text("solid arm\nendsolid arm\n")
    assert Plant.from_urdf(path).n == 1


# ------------------------------------------------------------------------------------------------------
# good features that must behave identically


def _scaled_axes(tmp_path: Path, source: Path, scale: float, name: str) -> Path:
    tree = ET.parse(source)
    for elem in tree.getroot().iter("axis"):
        axis = np.array([float(v) for v in elem.get("xyz").split()])
        elem.set("xyz", " ".join(repr(float(v)) for v in scale * axis / np.linalg.norm(axis)))
    path = tmp_path / f"{name}.urdf"
    tree.write(path)
    return path


def _worst_reference_difference(a, b, n: int, samples: int = 10) -> float:
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(samples):
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)
        for x, y in ((a.mass_matrix(q), b.mass_matrix(q)), (a.bias(q, qd), b.bias(q, qd))):
            worst = max(worst, float(np.linalg.norm(x - y) / np.linalg.norm(y)))
    return worst


@pytest.fixture(scope="module")
def axis_variants(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("axes")
    source = MODELS / "pendulum3.urdf"  # joint2's axis is already scaled by 2 there
    unit = Plant.from_urdf(_scaled_axes(tmp, source, 1.0, "unit"), name="unit")
    scaled = Plant.from_urdf(_scaled_axes(tmp, source, 3.0, "scaled"), name="scaled")
    return unit, scaled


def test_unnormalised_axis_reference(axis_variants, tol):
    unit, scaled = axis_variants
    assert _worst_reference_difference(scaled.reference(), unit.reference(), unit.n) <= tol.SAME_MODEL_REL


@pytest.mark.engines
def test_unnormalised_axis_audit(axis_variants, engine_name, tol):
    from harness.checks.audit import audit

    unit, scaled = axis_variants
    a, b = audit(unit, engine_name, samples=10), audit(scaled, engine_name, samples=10)
    for field, bound in (
        ("mass_rel_err", tol.AUDIT_MASS_REL),
        ("bias_rel_err", tol.AUDIT_BIAS_REL),
        ("qdd_rel_err", tol.AUDIT_QDD_REL),
    ):
        assert getattr(b, field) <= bound
        assert abs(getattr(a, field) - getattr(b, field)) <= bound


@pytest.fixture(scope="module")
def continuous_pendulum(tmp_path_factory):
    text = (MODELS / "pendulum1.urdf").read_text()
    revolute = '<joint name="joint1" type="revolute">'
    assert revolute in text
    text = text.replace(revolute, '<joint name="joint1" type="continuous">')
    text = text.replace(
        '<limit lower="-3.14" upper="3.14" effort="50" velocity="20"/>', '<limit effort="50" velocity="20"/>'
    )
    path = tmp_path_factory.mktemp("continuous") / "continuous.urdf"
    path.write_text(text)
    return Plant.from_urdf(path, name="continuous")


def test_continuous_joint_reference(continuous_pendulum, tol):
    ref = continuous_pendulum.reference()
    assert ref.model.nq == ref.model.nv == 1  # q is an angle, not (cos, sin)
    revolute = plants.get("pendulum1").reference()
    assert _worst_reference_difference(ref, revolute, 1) <= tol.SAME_MODEL_REL


@pytest.mark.engines
def test_continuous_joint_spins_unwrapped(continuous_pendulum, engine_name, make, tol):
    # 0.5 s at ~20 rad/s: well past 2 pi; the angle must not be wrapped and must match the reference
    plant = continuous_pendulum
    engine = make(engine_name, plant)
    q, qd = np.array([0.2]), np.array([20.0])
    engine.set_state(q, qd)
    ref = plant.reference()
    for _ in range(500):
        q, qd = ref.step_euler(q, qd, np.zeros(1), engine.settings.dt)
    engine.step(np.zeros(1), n_steps=500)
    q_engine, _ = engine.get_state()
    assert q[0] > 2 * np.pi
    assert abs(q_engine[0] - q[0]) <= tol.FREE_SWING_PENDULUM3


def _pin_mass_matrix_from_engine_urdf(plant, q: np.ndarray) -> np.ndarray:
    """M(q) of a Pinocchio model built from the engine URDF (continuous joints: q as (cos, sin))."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(plant.prepared.engine_path))
    data = model.createData()
    q_pin = pin.neutral(model)
    index = []
    for name, value in zip(plant.joints, q):
        j = model.joints[model.getJointId(name)]
        if j.nq == 2:
            q_pin[j.idx_q : j.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q_pin[j.idx_q] = value
        index.append(j.idx_v)
    m = pin.crba(model, data, q_pin)
    m = np.triu(m) + np.triu(m, 1).T
    return m[np.ix_(index, index)]


def test_fixed_joint_mass_merged(tol):
    # arm4: the 0.25 kg 'sensor' on a fixed joint is merged into 'forearm' for the engines
    plant = plants.get("arm4")
    engine_links = read_urdf(plant.prepared.engine_path).links
    original = read_urdf(plant.urdf).links
    assert "sensor" not in engine_links and "tool" not in engine_links
    assert engine_links["forearm"].mass == pytest.approx(original["forearm"].mass + original["sensor"].mass, rel=1e-15)
    assert sum(i.mass for i in engine_links.values()) == pytest.approx(
        sum(i.mass for i in original.values()), rel=1e-15
    )
    ref = plant.reference()
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, plant.n)
        m_ref = ref.mass_matrix(q)
        assert (
            np.linalg.norm(_pin_mass_matrix_from_engine_urdf(plant, q) - m_ref) / np.linalg.norm(m_ref)
            <= tol.SAME_MODEL_REL
        )


def test_massless_fixed_frame_kept_in_reference():
    plant = plants.get("pendulum1")
    ref = plant.reference()
    for angle in (0.0, 0.7, -2.0):
        tip = ref.point_position("tip", [angle])
        np.testing.assert_allclose(tip, [-0.5 * np.sin(angle), 0.0, -0.5 * np.cos(angle)], rtol=0, atol=1e-15)
    host, pose = plant.prepared.frame_in_engine["tip"]
    assert host == "link1"
    np.testing.assert_array_equal(pose[:3, 3], [0.0, 0.0, -0.5])
    assert "tip" not in read_urdf(plant.prepared.engine_path).links
    with pytest.raises(KeyError, match="known frames"):
        ref.point_position("no_such_frame", [0.0])


def test_locked_joint_equals_full_plant_at_that_position(tol):
    locked = Plant.from_urdf(MODELS / "pendulum2.urdf", name="pendulum2_locked", locked_joints={"joint2": 0.3})
    assert locked.joints == ("joint1",)
    assert any("locked at 0.3" in change for change in locked.prepared.changes)
    full, ref = plants.get("pendulum2").reference(), locked.reference()
    for q1 in np.linspace(-3.0, 3.0, 7):
        m_full = full.mass_matrix([q1, 0.3])[0, 0]
        assert abs(ref.mass_matrix([q1])[0, 0] - m_full) <= tol.SAME_MODEL_REL * abs(m_full)
        g_full = full.gravity([q1, 0.3])[0]
        assert abs(ref.gravity([q1])[0] - g_full) <= tol.SAME_MODEL_REL * max(abs(g_full), 1.0)


def test_locked_mimic_joint_is_accepted(tmp_path):
    path = write(tmp_path, *two_link(extra='<mimic joint="joint1" multiplier="1"/>'))
    plant = Plant.from_urdf(path, locked_joints={"joint2": 0.0})
    assert plant.joints == ("joint1",)


def test_damping_kept_for_the_harness():
    plant = plants.get("arm4")
    np.testing.assert_array_equal(plant.damping, [0.0, 0.05, 0.0, 0.0])
    for path in (plant.prepared.engine_path, plant.prepared.reference_path):
        assert "damping" not in path.read_text()


def test_prepare_is_content_addressed():
    plant = plants.get("pendulum3")
    again = Plant.from_urdf(plant.urdf, name="pendulum3_again")
    assert again.prepared.engine_path == plant.prepared.engine_path
    assert again.prepared.reference_path == plant.prepared.reference_path


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf"), "abc", [0.1], None])
def test_locked_joint_position_must_be_finite(value):
    # a NaN lock once gave a NaN model that DART audited as "ok"
    with pytest.raises(plants.PlantError) as info:
        Plant.from_urdf(MODELS / "pendulum2.urdf", name="locked_bad", locked_joints={"joint2": value})
    message = str(info.value)
    assert "\n" not in message and "'joint2'" in message and "finite" in message, message


def test_locked_joint_position_checked_on_copies():
    plant = Plant.from_urdf(MODELS / "pendulum2.urdf", name="locked_ok", locked_joints={"joint2": 0.3})
    with pytest.raises(plants.PlantError, match="'joint2'.*finite"):
        plant.with_(locked_joints=(("joint2", float("nan")),))


def test_prepare_refuses_a_non_finite_lock():
    from plants.urdf import prepare

    path = MODELS / "pendulum2.urdf"
    with pytest.raises(URDFError) as info:
        prepare(read_urdf(path), {"joint2": float("nan")})
    assert_one_line_error(info, path, "'joint2'", "finite")


# ------------------------------------------------------------------------------------------------------
# friction policy: refuse (default) or drop


@pytest.fixture
def friction_urdfs(tmp_path) -> tuple[Path, Path]:
    """(two_link with Coulomb friction on joint2, the same URDF without it)."""
    with_friction = write(tmp_path, *two_link(extra='<dynamics damping="0.02" friction="0.3"/>'), name="friction.urdf")
    without = write(tmp_path, *two_link(extra='<dynamics damping="0.02" friction="0"/>'), name="no_friction.urdf")
    return with_friction, without


def test_friction_drop_is_recorded(friction_urdfs):
    plant = Plant.from_urdf(friction_urdfs[0], friction="drop")
    assert plant.friction == "drop"
    dropped = [c for c in plant.prepared.changes if "Coulomb friction dropped" in c]
    assert len(dropped) == 1 and "joint2 0.3" in dropped[0], plant.prepared.changes
    described = plant.describe()
    assert described["friction"] == "drop" and dropped[0] in described["normalisation"]
    for path in (plant.prepared.engine_path, plant.prepared.reference_path):
        assert "friction" not in path.read_text()
    np.testing.assert_array_equal(plant.damping, [0.0, 0.02])  # damping stays, applied by the harness


def test_friction_drop_equals_the_friction_free_model(friction_urdfs, tol):
    dropped = Plant.from_urdf(friction_urdfs[0], friction="drop")
    free = Plant.from_urdf(friction_urdfs[1])
    assert dropped.prepared.engine_path.read_text() == free.prepared.engine_path.read_text()
    assert _worst_reference_difference(dropped.reference(), free.reference(), 2) <= tol.SAME_MODEL_REL


@pytest.mark.engines
def test_friction_drop_audit(friction_urdfs, engine_name, tol):
    from harness.checks.audit import audit

    result = audit(Plant.from_urdf(friction_urdfs[0], friction="drop"), engine_name, samples=10)
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL and result.bias_rel_err <= tol.AUDIT_BIAS_REL
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL


def test_friction_policy_is_part_of_the_plant(friction_urdfs):
    free = friction_urdfs[1]  # a friction-free URDF loads under both policies, as two different plants
    refuse, drop = Plant.from_urdf(free, name="p"), Plant.from_urdf(free, name="p", friction="drop")
    assert refuse.friction == "refuse" and refuse != drop and hash(refuse) != hash(drop)
    assert refuse.describe()["friction"] == "refuse" and drop.describe()["friction"] == "drop"


@pytest.mark.parametrize("value", ["ignore", "", None, "DROP"])
def test_friction_policy_must_be_known(friction_urdfs, value):
    with pytest.raises(plants.PlantError) as info:
        Plant.from_urdf(friction_urdfs[0], friction=value)
    message = str(info.value)
    assert "\n" not in message and repr(value) in message and "'refuse'" in message and "'drop'" in message


def test_friction_policy_checked_on_copies(friction_urdfs):
    with pytest.raises(plants.PlantError, match="'refuse'.*'drop'"):
        Plant.from_urdf(friction_urdfs[1]).with_(friction="ignore")
