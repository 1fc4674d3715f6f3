"""User modules imported before a command runs, so the plants, controllers, estimators or engines they register
exist for it (``simxval run/audit/converge --import MODULE``, repeatable), without an installed entry-point package.

A module registers what it brings when it is imported::

    # my_lab.py
    import controllers, plants
    plants.register(lambda: plants.Plant.from_urdf("arm.urdf", name="my_arm"), name="my_arm")
    controllers.register_controller("my_pd", MyPD)

Then ``simxval run exp.toml --import my_lab`` (a module on the path or in the current folder) or
``--import ./my_lab.py`` (a file). The process executor forks after the import, so its workers see the same
registries; every case of a run also carries its ``--import`` modules (``run_experiment(imports=...)``), and a
worker that has not imported them (a Dask worker, a spawned process) does so before it runs the case.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path


def portable(names: list[str]) -> tuple[str, ...]:
    """``names`` as another process started in the same folder can import them: files as absolute paths."""
    return tuple(str(Path(n).expanduser().resolve()) if _is_file(str(n)) else str(n) for n in names)


def _is_file(name: str) -> bool:
    return name.endswith(".py") or "/" in name or "\\" in name


class PluginError(ValueError):
    """A user module that cannot be imported (a ValueError: the CLI prints it as one line and exits 2)."""


def import_user_modules(names: list[str]) -> None:
    """Import each of ``names`` in order: a dotted module name, or a path to a ``.py`` file.

    A module name is looked up on ``sys.path`` and then in the current folder (as ``python -m`` would); a file is
    imported under its stem (``./lab/my_lab.py`` as ``my_lab``). Importing a module twice runs it once.

    Raises:
        PluginError: one line naming the module and what went wrong: not found, a syntax error (with the line), or
            any exception raised while it was imported.
    """
    for name in names:
        _import_one(str(name))


def _import_one(name: str) -> None:
    if not name.strip():
        raise PluginError("--import: an empty module name; give a module (my_lab) or a file (./my_lab.py)")
    path = Path(name).expanduser()
    try:
        if _is_file(name):
            _import_file(name, path)
        else:
            _import_module(name)
    except PluginError:
        raise
    except SyntaxError as exc:
        where = f"{Path(exc.filename).name}:{exc.lineno}" if exc.filename else f"line {exc.lineno}"
        raise PluginError(f"--import {name}: syntax error at {where}: {exc.msg}") from None
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == name or name.startswith(exc.name + ".")):
            raise PluginError(
                f"--import {name}: no module named {exc.name!r} on the Python path or in the current "
                f"folder ({Path.cwd()}); give a module name or a path to a .py file"
            ) from None
        raise PluginError(f"--import {name}: it needs the module {exc.name!r}, which is not installed") from None
    except BaseException as exc:  # noqa: BLE001 - any failure inside a user's module (even sys.exit) is one line
        if isinstance(exc, KeyboardInterrupt):
            raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        detail = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
        raise PluginError(f"--import {name}: importing it raised {detail}") from None


def _import_module(name: str) -> None:
    if name in sys.modules:
        return
    try:
        importlib.import_module(name)
        return
    except ModuleNotFoundError as exc:
        top = name.split(".")[0]
        if exc.name != top or str(Path.cwd()) in sys.path:
            raise
    sys.path.insert(0, str(Path.cwd()))  # console scripts do not search the current folder; python -m does
    try:
        importlib.import_module(name)
    finally:
        if sys.path and sys.path[0] == str(Path.cwd()):
            sys.path.pop(0)


def _import_file(name: str, path: Path) -> None:
    if not path.is_file():
        raise PluginError(f"--import {name}: no such file ({path.resolve()})")
    if path.suffix != ".py":
        raise PluginError(f"--import {name}: a module file must end in .py")
    module_name = path.stem
    resolved = str(path.resolve())
    existing = sys.modules.get(module_name)
    if existing is not None and getattr(existing, "__file__", None) == resolved:
        return
    if existing is not None:
        raise PluginError(
            f"--import {name}: a module named {module_name!r} is already imported from "
            f"{getattr(existing, '__file__', 'elsewhere')}; rename the file"
        )
    spec = importlib.util.spec_from_file_location(module_name, resolved)
    if spec is None or spec.loader is None:
        raise PluginError(f"--import {name}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[module_name]
        raise
