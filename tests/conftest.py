"""Shared fixtures: the engine and plant registries as parametrised fixtures, the tolerance table and an
engine factory that closes what it builds.

Parametrisation comes from the registries (``harness.engine_names()``, ``plants.names()``), so a newly
registered engine or plant is picked up by every test that asks for ``engine_name`` / ``plant_name``.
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


@pytest.fixture(params=harness.engine_names(), ids=str)
def engine_name(request) -> str:
    """Every registered engine name."""
    return request.param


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
