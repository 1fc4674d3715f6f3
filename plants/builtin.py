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


def register_builtins() -> None:
    for n in (1, 2, 3):
        register(lambda n=n: pendulum(n), name=f"pendulum{n}")
    register(arm4, name="arm4")
    register(panda, name="panda")
