"""The example-robot-data robots registered as plants (plants.builtin.EXAMPLE_ROBOTS): each audits on every engine
within the tolerances, actuates what it says with the URDF's effort limits, and starts from a sensible pose."""

from __future__ import annotations

import numpy as np
import pytest

import plants
from harness.checks.audit import audit
from plants.builtin import EXAMPLE_ROBOTS, example_robot_data_dir
from plants.urdf import MOVING_TYPES, read_urdf

ROBOTS = [name for name in EXAMPLE_ROBOTS if name in plants.names()]
#: Smallest singular value of the (6, n) end-effector Jacobian at q0 (m/rad and rad/rad mixed, as the
#: manipulability literature uses it): the chosen poses measure 0.08 (so101, so100) to 0.30 (ur10).
MIN_SINGULAR_VALUE = 0.05


def test_required_robots_are_registered():
    # the users: a UR5 and the 6-joint Kinova of example-robot-data (installed with the project)
    assert {"ur5", "kinova"} <= set(ROBOTS)
    assert len(ROBOTS) == len(EXAMPLE_ROBOTS), "example-robot-data lacks some robots; see plants.builtin"


@pytest.mark.engines
@pytest.mark.parametrize("name", ROBOTS)
def test_robot_audit(name, engine_name, tol):
    result = audit(plants.get(name), engine_name, samples=20, seed=0)
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL, result
    assert result.bias_rel_err <= tol.AUDIT_BIAS_REL, result
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL, result


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_spec(name):
    robot, plant = EXAMPLE_ROBOTS[name], plants.get(name)
    urdf = read_urdf(plant.urdf, plant.package_dirs)
    moving = {j.name: j for j in urdf.joints if j.type in MOVING_TYPES}
    assert plant.joints == robot.joints
    # every moving joint of the URDF is either actuated or locked (grippers, fingers)
    assert sorted(plant.joints + tuple(dict(robot.locked))) == sorted(moving)
    assert dict(plant.locked_joints) == dict(robot.locked)
    assert plant.torque_limits == tuple(moving[j].effort for j in plant.joints)
    assert plant.friction == robot.friction
    if any(moving[j].friction for j in plant.joints):
        assert robot.friction == "drop" and any("Coulomb friction dropped" in c for c in plant.prepared.changes)
    np.testing.assert_array_equal(plant.damping, [moving[j].damping for j in plant.joints])
    assert plant.q0 == robot.q0 and plant.description == robot.description


def _full_model(name: str):
    """Pinocchio model (every URDF joint moving), collision geometry and q of the plant's q0 with its locks."""
    import pinocchio as pin

    robot, plant = EXAMPLE_ROBOTS[name], plants.get(name)
    share = example_robot_data_dir()
    model = pin.buildModelFromUrdf(str(plant.urdf))
    geometry = pin.buildGeomFromUrdf(model, str(plant.urdf), pin.GeometryType.COLLISION, package_dirs=[str(share)])
    geometry.addAllCollisionPairs()
    if robot.srdf:
        pin.removeCollisionPairs(model, geometry, str(share / "example-robot-data" / "robots" / robot.srdf))
    # bodies on one joint or on a parent and child joint touch at the joint by construction
    kept = []
    for pair in geometry.collisionPairs:
        a, b = (geometry.geometryObjects[i].parentJoint for i in (pair.first, pair.second))
        if a != b and model.parents[a] != b and model.parents[b] != a:
            kept.append(pair)
    geometry.removeAllCollisionPairs()
    for pair in kept:
        geometry.addCollisionPair(pair)
    q = pin.neutral(model)
    for joint, value in (*zip(plant.joints, plant.q0), *robot.locked):
        j = model.joints[model.getJointId(joint)]
        q[j.idx_q : j.idx_q + j.nq] = (np.cos(value), np.sin(value)) if j.nq == 2 else value
    return model, geometry, q


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_q0_is_a_sensible_pose(name):
    import pinocchio as pin

    robot, plant = EXAMPLE_ROBOTS[name], plants.get(name)
    model, geometry, q = _full_model(name)
    # inside the real robot's position limits (the harness removes them, the robot has them)
    for joint, value in (*zip(plant.joints, plant.q0), *robot.locked):
        j = model.joints[model.getJointId(joint)]
        if j.nq == 1:
            assert model.lowerPositionLimit[j.idx_q] <= value <= model.upperPositionLimit[j.idx_q], (joint, value)
    # no self-collision of the collision meshes (plants are contact-free: nothing would stop the links)
    data, geometry_data = model.createData(), pin.GeometryData(geometry)
    assert len(geometry.collisionPairs) > 0
    pin.computeCollisions(model, data, geometry, geometry_data, q, False)
    hits = [
        (geometry.geometryObjects[pair.first].name, geometry.geometryObjects[pair.second].name)
        for pair, result in zip(geometry.collisionPairs, geometry_data.collisionResults)
        if result.isCollision()
    ]
    assert hits == [], hits
    # away from singularities
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jacobian = pin.getFrameJacobian(model, data, model.getFrameId(robot.tip), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    columns = [model.joints[model.getJointId(j)].idx_v for j in plant.joints]
    assert np.linalg.svd(jacobian[:, columns], compute_uv=False).min() >= MIN_SINGULAR_VALUE
    # the motors can hold the pose against gravity
    assert np.all(np.abs(plant.reference().gravity(plant.q0)) <= np.array(plant.torque_limits))
