"""The built-in plants. Each is registered as a factory, so its URDF is read only when first used."""

from __future__ import annotations

import functools
import sysconfig
from dataclasses import dataclass
from pathlib import Path

from plants.environment import Box, Environment
from plants.models.generate import (
    ARM2_Q0,
    ARM2_TABLE_SIZE,
    BALL_DROP_HEIGHT,
    LIMIT_PENDULUM_BOUNDS,
    SPHERE_RADIUS,
)
from plants.registry import register
from plants.spec import Plant, PlantError

MODELS = Path(__file__).parent / "models"

#: Torque limits (N m) of the paper-style triple pendulum for the torque-limited experiment.
PENDULUM3_TORQUE_LIMITS = (8.0, 4.0, 1.5)


def pendulum(n: int) -> Plant:
    limits = {1: (8.0,), 2: (8.0, 4.0), 3: PENDULUM3_TORQUE_LIMITS}[n]
    return Plant.from_urdf(
        MODELS / f"pendulum{n}.urdf",
        name=f"pendulum{n}",
        torque_limits=limits,
        description=f"fully actuated planar {n}-link pendulum, 0.5 m links, hanging at q = 0",
    )


def pendulum1_limit() -> Plant:
    return Plant.from_urdf(
        MODELS / "pendulum1_limit.urdf",
        name="pendulum1_limit",
        limits="keep",
        description="one-link pendulum, 1 kg at 0.5 m, hanging at q = 0, position limits kept: "
        "[{:.1f}, {:.1f}] rad".format(*LIMIT_PENDULUM_BOUNDS),
    )


#: The Coulomb coefficient of every contact pair of the built-in contact plants.
CONTACT_FRICTION = 0.5


def ball_drop() -> Plant:
    return Plant.from_urdf(
        MODELS / "ball_drop.urdf",
        name="ball_drop",
        q0=(BALL_DROP_HEIGHT,),
        collision="primitives",
        environment=Environment(ground=True, friction=CONTACT_FRICTION),
        description=f"1 kg sphere of radius {SPHERE_RADIUS} m on a vertical prismatic joint over the ground, "
        f"q = height of its centre, dropped from {BALL_DROP_HEIGHT} m",
    )


#: The box ``arm2_press`` presses on: under the base, its top face z = 0 where the tip sphere rests at q0.
ARM2_TABLE = Box("table", position=(0.0, 0.0, -ARM2_TABLE_SIZE[2] / 2), size=ARM2_TABLE_SIZE)


def arm2_press() -> Plant:
    return Plant.from_urdf(
        MODELS / "arm2.urdf",
        name="arm2_press",
        q0=ARM2_Q0,
        collision="primitives",
        environment=Environment(boxes=(ARM2_TABLE,), friction=CONTACT_FRICTION),
        description=f"planar 2-link arm, 0.5 m links, its {SPHERE_RADIUS} m tip sphere resting on a box's top face "
        f"at q0 = {ARM2_Q0} rad, mu = {CONTACT_FRICTION}",
    )


def arm4() -> Plant:
    return Plant.from_urdf(
        MODELS / "arm4.urdf",
        name="arm4",
        torque_limits="urdf",
        q0=(0.0, 0.3, -0.4, 0.2),
        description="non-planar 4-joint arm: skew axes, a continuous joint, damping, a fixed sensor link",
    )


@functools.lru_cache(maxsize=1)
def example_robot_data_dir() -> Path:
    """The ``share`` folder of the offline ``example-robot-data`` package (holds ``example-robot-data/robots``)."""
    for key in ("purelib", "platlib"):
        share = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share"
        if (share / "example-robot-data" / "robots").is_dir():
            return share
    raise PlantError(
        "the example-robot-data package is not installed; run `make install` (pip install example-robot-data)"
    )


def panda() -> Plant:
    share = example_robot_data_dir()
    urdf = share / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"
    return Plant.from_urdf(
        urdf,
        name="panda",
        package_dirs=[share],
        locked_joints={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
        torque_limits="urdf",
        q0=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
        description="Franka Panda, 7 arm joints (example-robot-data), fingers locked shut",
    )


@dataclass(frozen=True)
class ExampleRobot:
    """A fixed-base, contact-free robot of the example-robot-data package, as a simxval plant.

    ``urdf`` and ``srdf`` are paths under ``example-robot-data/robots``; ``joints`` the actuated joints, base
    to tip; ``q0`` (rad) a pose inside the URDF's position limits, away from singularities and self-collision
    (checked with the package's collision meshes in tests/plants/test_robots.py); ``locked`` grippers and
    fingers welded at a position (rad or m); ``tip`` the end-effector frame those checks use.
    """

    urdf: str
    joints: tuple[str, ...]
    q0: tuple[float, ...]
    tip: str
    description: str
    locked: tuple[tuple[str, float], ...] = ()
    friction: str = "refuse"
    srdf: str | None = None


_UR_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: Elbow up, wrist_2 away from its singular 0 and pi.
_UR_Q0 = (0.0, -1.2, 1.4, -1.8, -1.57, 0.0)
_SO_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll")

#: The example-robot-data robots registered as plants (when the installed package has their URDF). Left out:
#: floating-base robots (legged, humanoid, flying), mobile bases (their wheels need ground contact), and
#: xarm7 (its URDF damping, 2 N m s/rad on a 1.4e-4 kg m^2 wrist, makes the harness's explicit -c q'
#: diverge at dt = 1 ms on every engine), baxter (PyBullet's M is off by 1.7e-8, beyond the audit's 1e-9),
#: allegro hands (link_3.0 breaks the triangle inequality), so100 (a link and a joint are both named 'gripper',
#: and ReferenceDynamics.frame_id cannot tell the two Pinocchio frames apart).
EXAMPLE_ROBOTS: dict[str, ExampleRobot] = {
    "ur3": ExampleRobot(
        "ur_description/urdf/ur3_robot.urdf",
        _UR_JOINTS,
        _UR_Q0,
        "tool0",
        "Universal Robots UR3, 6 joints (example-robot-data)",
    ),
    "ur5": ExampleRobot(
        "ur_description/urdf/ur5_robot.urdf",
        _UR_JOINTS,
        _UR_Q0,
        "tool0",
        "Universal Robots UR5, 6 joints (example-robot-data)",
        srdf="ur_description/srdf/ur5.srdf",
    ),
    "ur10": ExampleRobot(
        "ur_description/urdf/ur10_robot.urdf",
        _UR_JOINTS,
        _UR_Q0,
        "tool0",
        "Universal Robots UR10, 6 joints (example-robot-data)",
    ),
    "kinova": ExampleRobot(
        "kinova_description/robots/kinova.urdf",
        tuple(f"j2s6s200_joint_{i}" for i in range(1, 7)),
        (0.0, 2.9, 1.3, -2.07, 1.4, 0.0),
        "j2s6s200_end_effector",
        "Kinova Jaco2 j2s6s200, 6 joints, spherical wrist (the 6-joint Kinova of example-robot-data), fingers fixed",
        srdf="kinova_description/srdf/kinova.srdf",
    ),
    "z1": ExampleRobot(
        "z1_description/urdf/z1.urdf",
        tuple(f"joint{i}" for i in range(1, 7)),
        (0.0, 1.4, -1.0, 0.0, 0.3, 0.0),
        "gripperMover",
        "Unitree Z1, 6 arm joints, gripper locked shut, URDF Coulomb friction dropped, URDF damping applied",
        locked=(("jointGripper", 0.0),),
        friction="drop",
        srdf="z1_description/srdf/z1.srdf",
    ),
    "so101": ExampleRobot(
        "so_arm_description/urdf/so101.urdf",
        _SO_JOINTS,
        (0.0, -0.8, 0.8, 0.0, 0.3),
        "gripper_frame_link",
        "SO-101 arm, 5 joints, gripper locked shut",
        locked=(("gripper", 0.0),),
    ),
    "talos_left_arm": ExampleRobot(
        "talos_data/robots/talos_left_arm.urdf",
        tuple(f"arm_left_{i}_joint" for i in range(2, 8)),
        (0.1, 0.8, -1.8, 0.0, -0.1, 0.4),
        "gripper_left_base_link",
        "PAL Talos left arm, joints 2-7 (the URDF starts at arm_left_1_link), gripper locked, URDF Coulomb friction "
        "dropped, URDF damping applied",
        locked=(("gripper_left_joint", 0.0),),
        friction="drop",
        srdf="talos_data/srdf/talos.srdf",
    ),
    "finger_edu": ExampleRobot(
        "finger_edu_description/robots/finger_edu.urdf",
        ("finger_base_to_upper_joint", "finger_upper_to_middle_joint", "finger_middle_to_lower_joint"),
        (0.0, 0.5, -1.5),
        "finger_tip_link",
        "TriFinger-edu finger, 3 joints, fixed base",
        srdf="finger_edu_description/srdf/finger_edu.srdf",
    ),
}


def _example_robot_urdf(robot: ExampleRobot) -> Path | None:
    """The robot's URDF in the installed example-robot-data package, or None if it is not there."""
    try:
        path = example_robot_data_dir() / "example-robot-data" / "robots" / robot.urdf
    except PlantError:
        return None
    return path if path.is_file() else None


def example_robot(name: str) -> Plant:
    """The plant of ``EXAMPLE_ROBOTS[name]``: torque limits from the URDF's efforts, meshes resolved and dropped."""
    robot = EXAMPLE_ROBOTS[name]
    urdf = _example_robot_urdf(robot)
    if urdf is None:
        raise PlantError(
            f"plant {name!r}: {robot.urdf} is not in the installed example-robot-data package; run `make install` "
            "(pip install example-robot-data)"
        )
    return Plant.from_urdf(
        urdf,
        name=name,
        joints=robot.joints,
        package_dirs=[example_robot_data_dir()],
        locked_joints=dict(robot.locked),
        friction=robot.friction,
        torque_limits="urdf",
        q0=robot.q0,
        description=robot.description,
    )


#: The four-bar: pendulum3's tip pinned where it is at this configuration (rad).
FOURBAR_Q0 = (0.5, -1.3, 1.6)


def fourbar() -> Plant:
    from plants.constraints import PinPoint

    base = pendulum(3)
    anchor = base.reference().point_position("tip", FOURBAR_Q0)
    return base.with_(
        name="fourbar",
        q0=FOURBAR_Q0,
        constraints=(PinPoint("tip", (0.0, 0.0, 0.0), tuple(anchor)),),
        description="pendulum3 with its tip pinned to a world point: a closed planar chain, 1 dof, 3 motors",
    )


def pendulum3_coupled() -> Plant:
    from plants.constraints import CoupleJoints

    return pendulum(3).with_(
        name="pendulum3_coupled",
        constraints=(CoupleJoints("joint1", "joint2", ratio=1.0, offset=0.0),),
        description="pendulum3 with joint2 = joint1 enforced by a joint coupling, 2 dof, 3 motors",
    )


def register_builtins() -> None:
    for n in (1, 2, 3):
        register(lambda n=n: pendulum(n), name=f"pendulum{n}")
    register(pendulum1_limit, name="pendulum1_limit")
    register(ball_drop, name="ball_drop")
    register(arm2_press, name="arm2_press")
    register(arm4, name="arm4")
    register(panda, name="panda")
    register(fourbar, name="fourbar")
    register(pendulum3_coupled, name="pendulum3_coupled")
    for name, robot in EXAMPLE_ROBOTS.items():
        if _example_robot_urdf(robot) is not None:
            register(lambda name=name: example_robot(name), name=name)
