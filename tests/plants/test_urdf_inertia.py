"""Inertia rules, enforced before any engine sees a model (plants.urdf): a massless link has no inertia, and every
moving engine body (a link with the links welded to it merged in) clears MIN_BODY_MASS and MIN_PRINCIPAL_INERTIA.
Each of these models was accepted before: the first had a 21 % wrong M(q) on every engine, the others loaded in
PyBullet, DART and Pinocchio and failed in MuJoCo alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.checks.audit import audit
from plants import Plant, URDFError
from plants.urdf import MIN_BODY_MASS, MIN_PRINCIPAL_INERTIA, PLACEHOLDER_INERTIA, PLACEHOLDER_MASS, read_urdf

FULL = 'ixx="0.021" ixy="0.001" ixz="-0.0015" iyy="0.023" iyz="0.0008" izz="0.004"'  # kg m^2, positive definite
ZERO = 'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'


def isotropic(moment: float) -> str:
    return f'ixx="{moment!r}" ixy="0" ixz="0" iyy="{moment!r}" iyz="0" izz="{moment!r}"'


def link(name: str, mass: float | None = 1.0, inertia: str = FULL, com: str = "0.01 0.015 -0.25") -> str:
    if mass is None:
        return f'<link name="{name}"/>'
    return (
        f'<link name="{name}"><inertial><origin xyz="{com}" rpy="0.3 -0.2 0.5"/><mass value="{mass!r}"/>'
        f"<inertia {inertia}/></inertial></link>"
    )


def joint(
    name: str, parent: str, child: str, jtype: str = "revolute", xyz: str = "0 0 -0.5", axis: str = "0 1 0"
) -> str:
    limit = '<limit lower="-3" upper="3" effort="50" velocity="20"/>' if jtype != "fixed" else ""
    return (
        f'<joint name="{name}" type="{jtype}"><origin xyz="{xyz}" rpy="0 0 0"/><parent link="{parent}"/>'
        f'<child link="{child}"/><axis xyz="{axis}"/>{limit}</joint>'
    )


def write(tmp_path: Path, *parts: str) -> Path:
    path = tmp_path / "robot.urdf"
    path.write_text('<?xml version="1.0"?>\n<robot name="inertiabot">' + "".join(parts) + "</robot>\n")
    return path


def arm(second_link: str, *extra: str) -> tuple[str, ...]:
    """base -> (j1) upper -> (j2) <second_link's name must be 'lower'> [+ extra parts]."""
    return (
        link("base", None),
        joint("j1", "base", "upper"),
        link("upper"),
        joint("j2", "upper", "lower"),
        second_link,
        *extra,
    )


def refused(tmp_path: Path, *parts: str) -> str:
    path = write(tmp_path, *parts)
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    return message


# ------------------------------------------------------------------------------------------------------
# refused


def test_massless_link_with_inertia(tmp_path):
    # a mass-0 tool welded to 'lower': the reference dropped its inertia, the engines kept it (M off by 21 %)
    message = refused(tmp_path, *arm(link("lower"), joint("tool_joint", "lower", "tool", "fixed"), link("tool", 0.0)))
    assert "'tool'" in message and "mass 0" in message and "inertia" in message


def test_massless_link_with_tiny_inertia(tmp_path):
    message = refused(
        tmp_path,
        *arm(link("lower"), joint("tool_joint", "lower", "tool", "fixed"), link("tool", 0.0, isotropic(1e-20))),
    )
    assert "'tool'" in message and "mass 0" in message


def test_moving_point_mass_at_the_end(tmp_path):
    message = refused(tmp_path, *arm(link("lower", 1.0, ZERO)))
    assert "'lower'" in message and "'j2'" in message and "point mass" in message


def test_moving_point_mass_in_the_middle(tmp_path):
    # its child has inertia, but the body that joint j1 moves is a point mass all the same
    message = refused(
        tmp_path,
        link("base", None),
        joint("j1", "base", "upper"),
        link("upper", 1.0, ZERO),
        joint("j2", "upper", "lower"),
        link("lower"),
    )
    assert "'upper'" in message and "'j1'" in message and "point mass" in message


def test_two_welded_point_masses_make_a_rod(tmp_path):
    # judged after merging: two point masses on a fixed joint are a rod with no inertia about its axis
    message = refused(
        tmp_path,
        *arm(
            link("lower", 1.0, ZERO, com="0 0 0"),
            joint("weld", "lower", "weight", "fixed"),
            link("weight", 1.0, ZERO, com="0 0 0"),
        ),
    )
    assert "'lower'" in message and "'weight' welded to it" in message and "thin rod" in message


def test_numerically_zero_inertia(tmp_path):
    message = refused(tmp_path, *arm(link("lower", 1.0, isotropic(MIN_PRINCIPAL_INERTIA / 10))))
    assert "'lower'" in message and "MIN_PRINCIPAL_INERTIA" in message


@pytest.mark.parametrize("mass", [1e-12, MIN_BODY_MASS / 2])
def test_mass_below_the_floor(tmp_path, mass):
    message = refused(tmp_path, *arm(link("lower", mass)))
    assert "'lower'" in message and "'j2'" in message and "MIN_BODY_MASS" in message and "mass 0" in message


def test_light_link_in_the_middle(tmp_path):
    message = refused(
        tmp_path,
        link("base", None),
        joint("j1", "base", "upper"),
        link("upper", 1e-12),
        joint("j2", "upper", "lower"),
        link("lower"),
    )
    assert "'upper'" in message and "'j1'" in message


# ------------------------------------------------------------------------------------------------------
# accepted: the merged bodies are well formed, and every engine agrees with Pinocchio


def audit_everywhere(plant, engine_name, tol) -> None:
    result = audit(plant, engine_name, samples=20, seed=0)
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL, result
    assert result.bias_rel_err <= tol.AUDIT_BIAS_REL, result
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL, result


@pytest.mark.engines
def test_point_mass_welded_to_a_body_with_inertia(tmp_path, engine_name, tol):
    path = write(
        tmp_path,
        *arm(link("lower"), joint("weld", "lower", "weight", "fixed", xyz="0.05 0 -0.4"), link("weight", 0.3, ZERO)),
    )
    plant = Plant.from_urdf(path)
    assert "weight" not in read_urdf(plant.prepared.engine_path).links
    audit_everywhere(plant, engine_name, tol)


@pytest.mark.engines
def test_light_link_welded_to_a_heavy_one(tmp_path, engine_name, tol):
    path = write(tmp_path, *arm(link("lower"), joint("weld", "lower", "marker", "fixed"), link("marker", 1e-12, ZERO)))
    audit_everywhere(Plant.from_urdf(path), engine_name, tol)


@pytest.mark.engines
def test_bodies_at_the_floors(tmp_path, engine_name, tol):
    # a moving body of exactly MIN_BODY_MASS and MIN_PRINCIPAL_INERTIA (with a heavy child, so M(q) stays
    # well conditioned) loads in every engine, MuJoCo included, and matches Pinocchio
    path = write(
        tmp_path,
        link("base", None),
        joint("j1", "base", "upper"),
        link("upper", MIN_BODY_MASS, isotropic(MIN_PRINCIPAL_INERTIA)),
        joint("j2", "upper", "lower", axis="1 0 0"),
        link("lower"),
    )
    audit_everywhere(Plant.from_urdf(path), engine_name, tol)


@pytest.mark.engines
def test_massless_moving_link_gets_the_placeholder(tmp_path, engine_name, tol):
    # a two-axis joint written as two joints with a massless link between them: the harness's placeholder
    path = write(
        tmp_path,
        link("base", None),
        joint("yaw", "base", "gimbal", axis="0 0 1"),
        link("gimbal", None),
        joint("pitch", "gimbal", "arm", xyz="0 0 0"),
        link("arm"),
    )
    plant = Plant.from_urdf(path)
    assert any("massless moving link 'gimbal'" in change for change in plant.prepared.changes)
    gimbal = read_urdf(plant.prepared.engine_path).links["gimbal"]
    assert gimbal.mass == PLACEHOLDER_MASS
    np.testing.assert_array_equal(gimbal.inertia, np.eye(3) * PLACEHOLDER_INERTIA)
    audit_everywhere(plant, engine_name, tol)


def test_placeholder_clears_the_floors():
    assert PLACEHOLDER_MASS >= MIN_BODY_MASS and PLACEHOLDER_INERTIA >= MIN_PRINCIPAL_INERTIA


@pytest.mark.engines
def test_degenerate_root_is_replaced_for_the_engines(tmp_path, engine_name, tol):
    # a heavy base with a numerically zero tensor: MuJoCo refused the root (static, but its tensor is checked)
    path = write(
        tmp_path,
        link("base", 5.0, isotropic(1e-16)),
        joint("j1", "base", "upper"),
        link("upper"),
        joint("j2", "upper", "lower"),
        link("lower"),
    )
    plant = Plant.from_urdf(path)
    assert any("root link 'base'" in change and "welded to the world" in change for change in plant.prepared.changes)
    audit_everywhere(plant, engine_name, tol)
