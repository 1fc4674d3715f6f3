"""The user's test file of examples/user_tests (written the way docs/howto-pytest.md says: a user URDF, a user
controller, the plugin's fixtures and harness.cross_validate), run by pytest in a subprocess from a copy of
the folder outside the project, as a user would run it.

Run on the real engines it passes; run with one engine made to disagree (``mujoco_damped``, MuJoCo with
0.05 N m s/rad of joint damping that no other engine applies, tests/plugin/damped_engine.py) its
cross-validation fails with a message that says which engines disagree, by how much, on which joint and when.
"""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import pytest

import harness
from harness.engines import get_engine_class

pytest_plugins = ["pytester"]
pytestmark = [pytest.mark.engines, pytest.mark.slow]

USER_TESTS = Path(__file__).resolve().parents[2] / "examples" / "user_tests"
HERE = Path(__file__).resolve().parent


@pytest.fixture
def user_folder(pytester, monkeypatch):
    shutil.copytree(USER_TESTS, pytester.path, dirs_exist_ok=True)
    monkeypatch.setenv("PYTHONPATH", str(HERE))  # damped_engine.py, for -p damped_engine
    return pytester


def test_the_users_tests_pass_on_every_engine(user_folder):
    engines = harness.engine_names()
    single = [e for e in engines if "integrators" not in get_engine_class(e).capabilities]
    result = user_folder.runpytest_subprocess("-p", "no:cacheprovider", "-rs")
    pairs = len(list(itertools.combinations(engines, 2)))
    result.assert_outcomes(passed=len(engines) + 1 + pairs + (len(engines) - len(single)), skipped=len(single))
    result.stdout.fnmatch_lines(
        [f"SKIPPED * engine '{e}' lacks capability 'integrators' (the test requires integrators)" for e in single]
    )


def test_one_engine_made_to_disagree_fails_readably(user_folder):
    result = user_folder.runpytest_subprocess(
        "-p", "no:cacheprovider", "-p", "damped_engine", "-rfs", "--simxval-engines", "dart,mujoco_damped,pybullet"
    )
    # per engine: the step is reached on all three; across engines: the cross-validation and the two pairs
    # with mujoco_damped fail, dart-pybullet passes; another integrator: only mujoco_damped has one
    result.assert_outcomes(passed=3 + 1 + 1, failed=1 + 2, skipped=2)
    result.stdout.fnmatch_lines(
        [
            "FAILED test_my_arm.py::test_behaves_the_same_on_every_engine - AssertionError*",
            "FAILED test_my_arm.py::test_each_pair_of_engines_agrees[[]dart-mujoco_damped[]]*",
            "FAILED test_my_arm.py::test_each_pair_of_engines_agrees[[]mujoco_damped-pybullet[]]*",
        ],
        consecutive=False,
    )
    result.stdout.fnmatch_lines(
        [  # the message, line by line (pytest puts "E" and an indent before each)
            "E*AssertionError: controller 'gravity_pd' on plant 'two_link_arm': engine-dependent (engines dart, "
            "mujoco_damped, pybullet; q_max_dev 1e-08 rad)",
            "E*- q deviation dart-mujoco_damped = * rad > q_max_dev 1e-08 rad",
            "E*- q deviation mujoco_damped-pybullet = * rad > q_max_dev 1e-08 rad",
            "E*worst pair: * vs *: max |q_a - q_b| = * on joint '*' at t = * s",
            "E*pairwise max |q_a - q_b| (rad):",
            "E*dart-mujoco_damped  *",
            "E*dart-pybullet       *e-1*",
            "E*statuses: dart=ok, mujoco_damped=ok, pybullet=ok",
        ]
    )
    result.stdout.fnmatch_lines(
        ["E*AssertionError: dart vs mujoco_damped: max |q_a - q_b| = * on joint '*' at t = * s"]
    )
