"""simxval's pytest plugin: your own tests, once per registered engine.

Installed with simxval and registered through the ``pytest11`` entry point (named ``simxval``), so it is
active in every pytest run of an environment holding simxval (``-p no:simxval`` switches it off). It imports
nothing heavy until a test asks for one of its fixtures.

Fixtures:

- ``simxval_engine`` (str): one engine name per test instance, parametrised over the selected engines with
  the engine's name as id (``test_step[mujoco]``); an instance is skipped, with the reason, when its engine
  lacks a capability the test requires or its simulator is not installed.
- ``simxval_engine_pair`` ((str, str)): every unordered pair of selected engines (id ``dart-mujoco``).
- ``simxval_engines`` (list[str]): all selected engines that have the required capabilities, at once (for
  :func:`harness.cross_validate`); skipped when fewer than two remain.
- ``simxval_plant``: a factory, ``simxval_plant(name_or_urdf_or_plant, *, register=False, **options)`` ->
  :class:`plants.Plant` (see :func:`simxval_plant`).

Marker, registered here: ``@pytest.mark.simxval(engines=[...], requires=[...])`` narrows the engines of a
test, class or module (the closest marker naming ``engines`` wins) and lists the engine capabilities it
needs (``harness.engines.CAPABILITIES``: ``"audit"``, ``"pin_point"``, ``"couple_joints"``,
``"integrators"``; the requirements of every enclosing marker add up).

Option: ``pytest --simxval-engines dart,mujoco`` (or the ini setting ``simxval_engines = dart,mujoco``)
selects the engines for the whole run; by default every engine in ``harness.engine_names()``, so a newly
registered engine (an entry point of the ``simxval.engines`` group, or ``harness.register_engine`` in a
``conftest.py``) is picked up.
"""

from __future__ import annotations

import difflib
import itertools
import sys
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

MARKER = "simxval"
OPTION = "--simxval-engines"
INI = "simxval_engines"
_SELECTED = pytest.StashKey[list]()  # engine names chosen by the option or the ini setting (None: not chosen)


# ---------------------------------------------------------------------------------------------------------
# configuration


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("simxval", "simxval: run tests on every simulator")
    group.addoption(
        OPTION,
        metavar="NAMES",
        default=None,
        help="comma-separated engines for the simxval_engine fixtures (default: every registered engine)",
    )
    parser.addini(
        INI, "comma-separated engines for the simxval_engine fixtures (the --simxval-engines default)", default=""
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        f"{MARKER}(engines=None, requires=()): run the simxval_engine fixtures on these engines only, and skip engines "
        "lacking one of these capabilities (harness.engines.CAPABILITIES)",
    )


@pytest.hookimpl(trylast=True)  # after other plugins' pytest_configure, which may register engines
def pytest_sessionstart(session: pytest.Session) -> None:
    config = session.config
    text = config.getoption(OPTION)
    source = OPTION
    if text is None:
        text, source = config.getini(INI), f"ini {INI}"
    if not text or not text.strip():
        config.stash[_SELECTED] = None
        return
    names = [name.strip() for name in text.split(",") if name.strip()]
    try:
        _check_engine_names(names, source)
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None
    config.stash[_SELECTED] = names


def pytest_report_header(config: pytest.Config) -> list[str] | None:
    if "harness" not in sys.modules:  # a run that does not use simxval pays nothing for it
        return None
    from harness.engines import engine_names

    chosen = config.stash.get(_SELECTED, None)
    text = ", ".join(chosen) if chosen else ", ".join(engine_names())
    return [f"simxval engines: {text}" + (f" ({OPTION})" if chosen else " (every registered engine)")]


# ---------------------------------------------------------------------------------------------------------
# which engines a test gets


def _registered() -> list[str]:
    from harness.engines import engine_names

    return engine_names(include_reference=True)


def _check_engine_names(names: list[str], where: str) -> None:
    known = _registered()
    for name in names:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{where}: unknown engine {name!r}{hint}; registered engines: {', '.join(known)}")
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: {', '.join(names)} lists an engine twice")


def _marker_settings(node) -> tuple[list[str] | None, list[str]]:
    """(engines of the closest marker that names some, or None; every required capability of every marker)."""
    from harness.engines import CAPABILITIES

    engines, requires = None, []
    for marker in node.iter_markers(MARKER):
        where = f"@pytest.mark.{MARKER} on {node.nodeid}"
        if marker.args:
            raise ValueError(f"{where}: give keywords, engines=[...] and requires=[...], not {marker.args!r}")
        unknown = set(marker.kwargs) - {"engines", "requires"}
        if unknown:
            raise ValueError(f"{where}: unknown keyword {sorted(unknown)[0]!r}; use engines=[...] and requires=[...]")
        if engines is None and marker.kwargs.get("engines") is not None:
            engines = _names(marker.kwargs["engines"], f"{where}: engines")
            _check_engine_names(engines, where)
        for capability in _names(marker.kwargs.get("requires", ()), f"{where}: requires"):
            if capability not in CAPABILITIES:
                close = difflib.get_close_matches(capability, sorted(CAPABILITIES), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(
                    f"{where}: unknown capability {capability!r}{hint}; engine capabilities: "
                    f"{', '.join(sorted(CAPABILITIES))}"
                )
            if capability not in requires:
                requires.append(capability)
    return engines, requires


def _names(value: Any, where: str) -> list[str]:
    values = [value] if isinstance(value, str) else value
    if not isinstance(values, (list, tuple)) or not all(isinstance(v, str) for v in values):
        raise ValueError(f"{where} = {value!r}; give a list of names")
    return list(values)


def _engines_for(node, config: pytest.Config) -> tuple[list[str], str]:
    """(the engines this test runs on, why there are none when empty)."""
    from harness.engines import engine_names

    marked, _ = _marker_settings(node)
    chosen = config.stash.get(_SELECTED, None)
    if marked is None:
        return (list(chosen) if chosen else engine_names()), "no engine is registered"
    if chosen is None:
        return marked, "the marker names no engine"
    kept = [name for name in marked if name in chosen]
    return kept, f"the test runs on {', '.join(marked)}; {OPTION} selected {', '.join(chosen)}"


def _missing(engine: str, requires: list[str]) -> str | None:
    """Why ``engine`` cannot serve a test that requires ``requires``, or None."""
    from harness.engines import EngineError, get_engine_class

    try:
        cls = get_engine_class(engine)
    except EngineError as exc:
        return f"engine {engine!r} is not available: {exc}"
    lacking = [c for c in requires if c not in cls.capabilities]
    if lacking:
        lacks = ", ".join(map(repr, lacking))
        return f"engine {engine!r} lacks capability {lacks} (the test requires {', '.join(requires)})"
    return None


@pytest.hookimpl(tryfirst=True)  # before the fixture parameters: ids read engine first (test_audit[mujoco-pendulum3])
def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    wants_one = "simxval_engine" in metafunc.fixturenames
    wants_pair = "simxval_engine_pair" in metafunc.fixturenames
    if not (wants_one or wants_pair or "simxval_engines" in metafunc.fixturenames):
        return
    try:
        engines, why_none = _engines_for(metafunc.definition, metafunc.config)
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None
    if wants_one:
        params = [pytest.param(name, id=name) for name in engines] or [
            pytest.param(None, id="no-engine", marks=pytest.mark.skip(reason=f"no engine to run on: {why_none}"))
        ]
        metafunc.parametrize("simxval_engine", params, indirect=True)
    if wants_pair:
        pairs = list(itertools.combinations(engines, 2))
        params = [pytest.param(pair, id=f"{pair[0]}-{pair[1]}") for pair in pairs] or [
            pytest.param(
                None,
                id="no-pair",
                marks=pytest.mark.skip(
                    reason=f"fewer than two engines to pair: {why_none if not engines else ', '.join(engines)}"
                ),
            )
        ]
        metafunc.parametrize("simxval_engine_pair", params, indirect=True)


# ---------------------------------------------------------------------------------------------------------
# fixtures


def _parametrised(request: pytest.FixtureRequest, name: str) -> Any:
    if not hasattr(request, "param"):
        pytest.fail(
            f"{name} is parametrised when tests are collected: ask for it as an argument of the test or of a "
            f"fixture, not through request.getfixturevalue ({request.node.nodeid})",
            pytrace=False,
        )
    return request.param


@pytest.fixture
def simxval_engine(request: pytest.FixtureRequest) -> str:
    """One engine name (``harness.engine_names()``, narrowed by ``--simxval-engines`` and the ``simxval``
    marker); skipped when the engine lacks a capability the test requires."""
    engine = _parametrised(request, "simxval_engine")
    _, requires = _marker_settings(request.node)
    reason = _missing(engine, requires)
    if reason:
        pytest.skip(reason)
    return engine


@pytest.fixture
def simxval_engine_pair(request: pytest.FixtureRequest) -> tuple[str, str]:
    """An unordered pair (a, b) of selected engines; skipped when either lacks a required capability."""
    pair = _parametrised(request, "simxval_engine_pair")
    _, requires = _marker_settings(request.node)
    for engine in pair:
        reason = _missing(engine, requires)
        if reason:
            pytest.skip(reason)
    return tuple(pair)


@pytest.fixture
def simxval_engines(request: pytest.FixtureRequest) -> list[str]:
    """Every selected engine that has the required capabilities (engines lacking one are left out, and the
    test is skipped, with the reasons, when fewer than two remain)."""
    try:
        engines, why_none = _engines_for(request.node, request.config)
        _, requires = _marker_settings(request.node)
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None
    kept, left_out = [], []
    for engine in engines:
        reason = _missing(engine, requires)
        (left_out if reason else kept).append(reason or engine)
    if len(kept) < 2:
        parts = [f"selected: {', '.join(kept) or 'none'}", *left_out] if engines else [why_none]
        pytest.skip(f"fewer than two engines to compare ({'; '.join(parts)})")
    return kept


@pytest.fixture
def simxval_plant() -> Iterator[Callable[..., Any]]:
    """A factory: ``simxval_plant(what, *, register=False, **options) -> plants.Plant``.

    ``what`` is a registered plant name (``"pendulum3"``), a URDF path (``str`` ending in ``.urdf`` or a
    ``Path``) or a :class:`plants.Plant`. ``options`` are :meth:`plants.Plant.from_urdf`'s keywords for a URDF
    (``name``, ``torque_limits``, ``q0``, ``package_dirs``, ``locked_joints``, ``friction``, ...) and fields to
    change (:meth:`plants.Plant.with_`) otherwise. ``register=True`` registers the plant under its name for the
    test (so experiment files and ``plants.get`` find it) and unregisters it afterwards.
    """
    import plants

    registered: list[str] = []

    def make(what: Any, *, register: bool = False, **options: Any):
        if isinstance(what, plants.Plant):
            plant = what.with_(**options) if options else what
        elif isinstance(what, Path) or (isinstance(what, str) and what.endswith(".urdf")):
            plant = plants.Plant.from_urdf(what, **options)
        elif isinstance(what, str):
            plant = plants.get(what)
            plant = plant.with_(**options) if options else plant
        else:
            raise TypeError(f"simxval_plant({what!r}): give a plant name, a URDF path or a plants.Plant")
        if register:
            plants.register(plant)
            registered.append(plant.name)
        return plant

    yield make
    for name in registered:
        plants.unregister(name)
