"""The pytest plugin (harness/pytest_plugin.py), through pytest itself: test files written in a temporary
folder and run in this process by ``pytester``, with the plugin loaded from its ``pytest11`` entry point.

The inner tests only record which engine they were given, so these runs cost milliseconds; the suite's own
``engine_name`` fixture (tests/conftest.py) is the plugin's ``simxval_engine``, which tests the plugin by use.
"""

from __future__ import annotations

import itertools
from importlib.metadata import entry_points

import pytest

import harness
from harness.engines import get_engine_class

pytest_plugins = ["pytester"]

SIMULATORS = harness.engine_names()
#: the built-in engines without capability "integrators" (only MuJoCo offers more than semi-implicit Euler)
SINGLE_INTEGRATOR = [e for e in SIMULATORS if "integrators" not in get_engine_class(e).capabilities]


def run(pytester, source: str, *args: str):
    pytester.makepyfile(test_user=source)
    return pytester.runpytest("-p", "no:cacheprovider", "-rsx", "--strict-markers", *args)


def test_the_plugin_is_registered_through_the_pytest11_entry_point(pytestconfig):
    (entry,) = [e for e in entry_points(group="pytest11") if e.name == "simxval"]
    assert entry.value == "harness.pytest_plugin"
    assert pytestconfig.pluginmanager.has_plugin("simxval")


def test_simxval_engine_runs_once_per_registered_engine_with_readable_ids(pytester):
    result = run(
        pytester,
        """
        def test_step(simxval_engine):
            assert isinstance(simxval_engine, str)
    """,
        "-v",
    )
    result.assert_outcomes(passed=len(SIMULATORS))
    result.stdout.fnmatch_lines([f"*test_user.py::test_step[[]{engine}[]] PASSED*" for engine in SIMULATORS])
    result.stdout.fnmatch_lines([f"simxval engines: {', '.join(SIMULATORS)} (every registered engine)"])


def test_an_engine_lacking_a_required_capability_is_skipped_with_the_reason(pytester):
    result = run(
        pytester,
        """
        import pytest

        from harness.engines import get_engine_class

        @pytest.mark.simxval(requires=["integrators"])
        def test_rk4(simxval_engine):
            assert "integrators" in get_engine_class(simxval_engine).capabilities
    """,
    )
    result.assert_outcomes(passed=len(SIMULATORS) - len(SINGLE_INTEGRATOR), skipped=len(SINGLE_INTEGRATOR))
    result.stdout.fnmatch_lines(
        [
            f"SKIPPED * engine '{engine}' lacks capability 'integrators' (the test requires integrators)"
            for engine in SINGLE_INTEGRATOR
        ]
    )


def test_the_marker_narrows_the_engines_and_the_option_intersects(pytester):
    source = """
        import pytest

        pytestmark = pytest.mark.simxval(engines=["pybullet", "dart"])

        def test_marked(simxval_engine):
            pass

        @pytest.mark.simxval(engines=["mujoco"])
        def test_closest_marker_wins(simxval_engine):
            assert simxval_engine == "mujoco"
    """
    run(pytester, source).assert_outcomes(passed=3)
    result = run(pytester, source, "--simxval-engines", "mujoco")
    result.assert_outcomes(passed=1, skipped=1)
    result.stdout.fnmatch_lines(
        ["SKIPPED * no engine to run on: the test runs on pybullet, dart; --simxval-engines selected mujoco"]
    )


def test_simxval_engines_option_and_ini(pytester):
    source = """
        def test_one(simxval_engine):
            pass
    """
    run(pytester, source, "--simxval-engines", "mujoco,dart").assert_outcomes(passed=2)
    pytester.makeini("[pytest]\nsimxval_engines = pybullet\n")
    result = run(pytester, source, "-v")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["simxval engines: pybullet (--simxval-engines)", "*test_one[[]pybullet[]] PASSED*"])


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--simxval-engines", "mujoko"],
            "ERROR: --simxval-engines: unknown engine 'mujoko' (did you mean 'mujoco'?); registered engines: *",
        ),
        (["--simxval-engines", "dart,dart"], "ERROR: --simxval-engines: dart, dart lists an engine twice"),
    ],
)
def test_a_bad_engine_option_is_a_usage_error(pytester, args, message):
    result = run(pytester, "def test_x(simxval_engine): pass", *args)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines([message])


@pytest.mark.parametrize(
    "marker, message",
    [
        (
            'requires=["pin_pont"]',
            "*unknown capability 'pin_pont' (did you mean 'pin_point'?); engine capabilities: audit, *",
        ),
        ('engines=["drak"]', "*unknown engine 'drak'*; registered engines: *"),
        ('"mujoco"', "*give keywords, engines=* and requires=* not ('mujoco',)"),
    ],
)
def test_a_bad_marker_names_the_test_and_what_is_valid(pytester, marker, message):
    result = run(
        pytester,
        f"""
        import pytest

        @pytest.mark.simxval({marker})
        def test_x(simxval_engine):
            pass
    """,
    )
    assert result.ret == pytest.ExitCode.INTERRUPTED  # a collection error, shown as one line
    result.stdout.fnmatch_lines(
        [f"E   pytest.UsageError: @pytest.mark.simxval on test_user.py::test_x: {message.lstrip('*')}"]
    )


def test_engine_pairs_and_the_engine_list(pytester):
    result = run(
        pytester,
        """
        import itertools
        import harness
        import pytest

        def test_pair(simxval_engine_pair):
            a, b = simxval_engine_pair
            assert a < b

        def test_list(simxval_engines):
            assert simxval_engines == harness.engine_names()

        @pytest.mark.simxval(engines=["mujoco", "dart"], requires=["integrators"])
        def test_list_needs_two(simxval_engines):
            pass
    """,
        "-v",
    )
    pairs = [f"{a}-{b}" for a, b in itertools.combinations(SIMULATORS, 2)]
    result.assert_outcomes(passed=len(pairs) + 1, skipped=1)
    result.stdout.fnmatch_lines([f"*test_pair[[]{pair}[]] PASSED*" for pair in pairs])
    result.stdout.fnmatch_lines(
        ["SKIPPED * fewer than two engines to compare (selected: mujoco; engine 'dart' lacks capability 'integrators'*"]
    )


def test_a_newly_registered_engine_is_picked_up(pytester):
    """An engine registered in a conftest.py (a subclass of a real engine class) joins every test."""
    pytester.makeconftest("""
        from harness.engines import get_engine_class, register_engine, unregister_engine

        def pytest_configure(config):
            class Copy(get_engine_class("mujoco")):
                name = "mujoco_copy"
            register_engine("mujoco_copy", Copy, overwrite=True)

        def pytest_unconfigure(config):
            unregister_engine("mujoco_copy")
    """)
    result = run(
        pytester,
        """
        def test_step(simxval_engine):
            pass
    """,
        "-v",
    )
    result.assert_outcomes(passed=len(SIMULATORS) + 1)
    result.stdout.fnmatch_lines(["*test_step[[]mujoco_copy[]] PASSED*"])
    assert "mujoco_copy" not in harness.engine_names()


def test_simxval_plant_builds_registers_and_unregisters(pytester):
    result = run(
        pytester,
        """
        import plants
        from pathlib import Path

        def test_factory(simxval_plant):
            assert simxval_plant("pendulum2").n == 2
            limited = simxval_plant("pendulum2", torque_limits=(1.0, 2.0))
            assert limited.torque_limits == (1.0, 2.0)
            urdf = plants.get("pendulum1").urdf
            mine = simxval_plant(Path(urdf), name="my_pendulum", register=True)
            assert "my_pendulum" in plants.names() and mine.n == 1
            assert simxval_plant(str(urdf), name="other").name == "other"

        def test_registration_ended_with_the_test():
            assert "my_pendulum" not in plants.names()
    """,
    )
    result.assert_outcomes(passed=2)


def test_asking_for_the_engine_at_run_time_is_refused_with_the_reason(pytester):
    result = run(
        pytester,
        """
        def test_dynamic(request):
            request.getfixturevalue("simxval_engine")
    """,
    )
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(
        ["*simxval_engine is parametrised when tests are collected: ask for it as an argument*"]
    )
