"""A user's own 7-joint arm through the whole pipeline: TIAGo's arm from example-robot-data's URDF (meshes behind
package:// paths, wheels, torso and head locked, the URDF's joint friction and damping dropped), a step of every
arm joint with computed torque on two engines, 0.3 s. Its report names the arm's seven joints in the metrics table
and the step figure's panels, and lists what simxval changed in the plant."""

from __future__ import annotations

import json

import pytest

from harness import run_experiment
from harness.spec.experiment import parse
from plants.builtin import example_robot_data_dir

pytestmark = pytest.mark.engines

ARM = [f"arm_{i}_joint" for i in range(1, 8)]
LOCKED = {"wheel_right_joint": 0.0, "wheel_left_joint": 0.0, "torso_lift_joint": 0.15, "head_1_joint": 0.0,
          "head_2_joint": 0.0}  # fmt: skip


def _experiment():
    share = example_robot_data_dir()
    urdf = share / "example-robot-data" / "robots" / "tiago_description" / "robots" / "tiago_no_hand.urdf"
    locked = ", ".join(f"{name} = {value}" for name, value in LOCKED.items())
    text = f"""
[experiment]
name = "tiago_arm"
engines = ["mujoco", "pybullet"]

[[scenario]]
name = "arm_step"
urdf = {json.dumps(str(urdf))}
package_dirs = [{json.dumps(str(share))}]
locked_joints = {{ {locked} }}
friction = "drop"
damping = "drop"
q0 = [0.2, 0.0, -0.3, 0.9, 0.0, 0.0, 0.0]
target = [0.3, 0.2, -0.2, 1.0, 0.1, 0.1, 0.1]
duration = 0.3
torque_limits = "none"

[[controller]]
label = "computed_torque"
type = "computed_torque"
params = {{ kp = 25.0, kd = 10.0 }}
"""
    return parse(text, source="tiago.toml")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiago")
    summary = run_experiment(_experiment(), out, executor="serial", progress=False)
    assert summary.statuses == {"ok": 2}
    return out


def test_the_metrics_table_names_every_arm_joint(report):
    md = (report / "report.md").read_text()
    metrics = md.split("## Metrics per engine", 1)[1].split("\n## ", 1)[0]
    for joint in ARM:
        assert f"iae {joint} (rad s)" in metrics
    assert "iae_joint" not in metrics


def test_the_report_lists_what_simxval_changed_in_the_plant(report):
    md = (report / "report.md").read_text()
    changes = md.split("## What simxval changed in tiago_no_hand", 1)[1].split("\n## ", 1)[0]
    for joint, value in LOCKED.items():
        assert f"joint '{joint}' locked at {value}" in changes
    assert "Coulomb friction dropped" in changes and "joint damping dropped" in changes
    assert "meshes dropped" in changes
    assert "fixed links merged" in changes
    assert "position limits removed" in changes


def test_each_change_is_listed_once(report):
    """A locked joint, dropped friction and dropped damping appear once, from the normalisation (with values), not
    again from the policies."""
    md = (report / "report.md").read_text()
    changes = md.split("## What simxval changed in tiago_no_hand", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in changes.splitlines() if line.startswith("| ") and not line.startswith("| what")]
    for joint in LOCKED:
        assert sum(joint in row for row in rows) == 1, joint
    assert sum("friction" in row for row in rows) == 1
    assert sum("damping" in row for row in rows) == 1
