"""Add a plant from a URDF that simxval does not ship, and cross-validate it on every engine.

The UR5 of the offline ``example-robot-data`` package (meshes behind package:// paths) is registered,
audited against Pinocchio, and driven by computed torque on MuJoCo, PyBullet and DART.

Run: python examples/add_plant.py
"""

import numpy as np

import controllers
import harness
import plants
from plants.builtin import example_robot_data_dir

share = example_robot_data_dir()
ur5 = plants.Plant.from_urdf(
    share / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf",
    name="ur5_example",
    package_dirs=[share],
    q0=[0.0, -1.2, 1.0, -0.5, 0.3, 0.0],
)
plants.register(ur5, overwrite=True)

for engine in harness.engine_names(builtin_only=True):
    result = harness.audit("ur5_example", engine)
    print(
        f"audit {engine:9s} M {result.mass_rel_err:.1e}  bias {result.bias_rel_err:.1e}  qdd {result.qdd_rel_err:.1e}"
    )

target = np.array(ur5.q0) + [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]
runs = {
    engine: harness.simulate(ur5, engine, controllers.ComputedTorque(kp=100.0, kd=20.0), q_ref=target, duration=1.0)
    for engine in harness.engine_names(builtin_only=True)
}
names = sorted(runs)
worst = max(np.max(np.abs(runs[a].q - runs[b].q)) for i, a in enumerate(names) for b in names[i + 1 :])
print(
    f"computed torque, 1 s: final error {np.max(np.abs(runs['mujoco'].error[-1])):.2e} rad, "
    f"worst cross-engine deviation {worst:.2e} rad"
)
assert worst < 1e-7, worst
