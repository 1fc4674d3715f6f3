"""The built-in plants. Each is registered as a factory, so its URDF is read only when first used."""

from __future__ import annotations

import sysconfig
from pathlib import Path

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


def arm4() -> Plant:
    return Plant.from_urdf(
        MODELS / "arm4.urdf",
        name="arm4",
        torque_limits="urdf",
        q0=(0.0, 0.3, -0.4, 0.2),
        description="non-planar 4-joint arm: skew axes, a continuous joint, damping, a fixed sensor link",
    )


def example_robot_data_dir() -> Path:
    """The ``share`` folder of the offline ``example-robot-data`` package (holds ``example-robot-data/robots``)."""
    for key in ("purelib", "platlib"):
        share = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share"
        if (share / "example-robot-data" / "robots").is_dir():
            return share
    raise PlantError("the example-robot-data package is not installed; run `make install` (pip install example-robot-data)")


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
    register(arm4, name="arm4")
    register(panda, name="panda")
    register(fourbar, name="fourbar")
    register(pendulum3_coupled, name="pendulum3_coupled")
