"""Shared fixtures: the engine and plant registries as parametrised fixtures, the tolerance table and an
engine factory that closes what it builds.

The engines come from simxval's own pytest plugin (``harness/pytest_plugin.py``, the ``pytest11`` entry point):
``engine_name`` is its ``simxval_engine`` fixture under the name this suite has always used, so every test
asking for it runs once per registered engine (``harness.engine_names()``, or ``--simxval-engines``), is skipped
with the reason when the engine lacks a capability named in ``@pytest.mark.simxval(requires=[...])``, and a newly
registered engine is picked up. ``plant_name`` is parametrised over ``plants.names()`` the same way.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Callable

import pytest

import harness
import plants


def _load_tolerances():
    # Loaded by path under a unique name: tests/ is not a package (tests/plants would shadow `plants`).
    path = Path(__file__).parent / "engines" / "tolerances.py"
    spec = importlib.util.spec_from_file_location("simxval_test_tolerances", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TOLERANCES = _load_tolerances()


#: Test files marked ``slow`` (left out by ``make test-fast``; ``make test`` runs everything): the files whose tests
#: took most of the suite's time on a 2-core machine (seconds of test time, `pytest --durations=0`, summed per file):
#: the executors' signal, timeout, Dask and robustness tests wait on real processes and clusters (74, 56, 40, 20 s),
#: the constraint, paper-claim, example and arm sweeps run whole experiments (34, 30, 23, 13 s), and so on down to
#: about 7 s a file. Together they are about 360 of the suite's 430 s. The example notebook's test starts a Jupyter
#: kernel that runs four engines (5.5-6 s alone). The contact verdict's file runs the contact experiment and the
#: report's readability file draws real reports (14 and 10 s of a slow hour's 115 s left to test-fast, which took
#: 64-73 s on that host then; 59 s with the first marked).
SLOW_FILES = frozenset(
    {
        "api/test_api_plugins.py",
        "constraints/test_constraint_engines.py",
        "converge/test_converge_study.py",
        "docs/test_notebook.py",
        "plugin/test_user_tests.py",
        "report/test_report_early.py",
        "report/test_report_readable.py",
        "report/test_report_sweep.py",
        "run/test_runner_arms.py",
        "run/test_runner_dask.py",
        "run/test_runner_executors.py",
        "run/test_runner_faults.py",
        "run/test_runner_reproducible.py",
        "run/test_runner_robustness.py",
        "run/test_runner_run.py",
        "run/test_runner_signals.py",
        "run/test_runner_timeouts.py",
        "sim/loop/test_loop_paper_claims.py",
        "test_cli_run.py",
        "verdict/test_contact_verdict.py",
    }
)


def pytest_collection_modifyitems(config, items) -> None:
    root = Path(__file__).parent
    for item in items:
        try:
            relative = Path(str(item.fspath)).relative_to(root).as_posix()
        except ValueError:  # a test file outside tests/ (a user's, run through the plugin)
            continue
        if relative in SLOW_FILES:
            item.add_marker(pytest.mark.slow)


def pytest_configure(config) -> None:
    if not config.pluginmanager.has_plugin("simxval"):
        raise pytest.UsageError(
            "the simxval pytest plugin is not loaded: install the project (`make install`, or "
            "`pip install -e .`) and do not pass -p no:simxval"
        )


@pytest.fixture
def engine_name(simxval_engine) -> str:
    """Every registered engine name (the plugin's ``simxval_engine``)."""
    return simxval_engine


@pytest.fixture(params=plants.names(), ids=str)
def plant_name(request) -> str:
    """Every registered plant name."""
    return request.param


@pytest.fixture(scope="session")
def tol():
    """The named tolerance table (tests/engines/tolerances.py): ``tol.AUDIT_MASS_REL`` etc."""
    return TOLERANCES


@pytest.fixture
def make():
    """``make(engine_name, plant, settings=None, **options)``: build an engine, closed at teardown."""
    built = []

    def _make(name, plant, settings=None, **options):
        engine = harness.make_engine(name, plants.get(plant) if isinstance(plant, str) else plant, settings, **options)
        built.append(engine)
        return engine

    yield _make
    for engine in built:
        engine.close()


@pytest.fixture
def cli(capsys) -> Callable[[list[str]], tuple[int, str, str]]:
    """``cli(argv) -> (exit code, stdout, stderr)`` of ``harness.cli.main(argv)``; a normal return is 0."""
    from harness.cli import main

    def run(argv: list[str]) -> tuple[int, str, str]:
        try:
            main([str(a) for a in argv])
            code = 0
        except SystemExit as exc:
            code = 0 if exc.code is None else exc.code
        out, err = capsys.readouterr()
        return code, out, err

    return run
