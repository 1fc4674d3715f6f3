"""harness.plugins.import_user_modules: a user's module that registers a plant and a controller, imported by file or
by module name, is usable from an experiment file; a module that cannot be imported is one line naming it."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

import controllers
import plants
from harness.plugins import PluginError, import_user_modules
from harness.spec.experiment import parse

LAB = textwrap.dedent('''
    """A user's lab module: one plant and one controller, registered on import."""
    import controllers
    import plants
    from controllers.pd import PD

    IMPORTS = globals().get("IMPORTS", 0) + 1


    class LabPD(PD):
        name = "{controller}"


    plants.register(lambda: plants.get("pendulum2").with_(name="{plant}", description="a lab arm"), name="{plant}")
    controllers.register_controller("{controller}", LabPD)
''')

EXPERIMENT = """
[experiment]
name = "lab"
engines = ["reference"]

[[scenario]]
name = "step"
plant = "{plant}"
target = [0.2, 0.0]
duration = 0.05

[[controller]]
label = "lab"
type = "{controller}"
params = {{ kp = 20.0, kd = 5.0, gravity_compensation = true }}
"""


@pytest.fixture
def lab(tmp_path, request):
    """Writes lab_<test>.py registering plant/controller names unique to the test; cleans the registries after."""
    stem = f"lab_{request.node.name.split('[')[0][-20:]}"
    names = {"plant": f"{stem}_arm", "controller": f"{stem}_pd"}
    path = tmp_path / f"{stem}.py"
    path.write_text(LAB.format(**names))
    yield path, stem, names
    sys.modules.pop(stem, None)
    if names["plant"] in plants.names():
        plants.unregister(names["plant"])
    if names["controller"] in controllers.controller_names():
        controllers.unregister_controller(names["controller"])


def _registered_and_usable(names):
    assert names["plant"] in plants.names() and names["controller"] in controllers.controller_names()
    experiment = parse(EXPERIMENT.format(**names), source="lab.toml")
    (case,) = experiment.cases()
    trajectory = case.run(experiment.plants()["step"])
    assert trajectory.status == "ok" and np.all(np.isfinite(trajectory.q))


def test_a_file_registers_a_plant_and_a_controller(lab):
    path, stem, names = lab
    import_user_modules([str(path)])
    _registered_and_usable(names)
    assert sys.modules[stem].IMPORTS == 1
    import_user_modules([str(path)])  # importing it again does not run it again (no "already registered")
    assert sys.modules[stem].IMPORTS == 1


def test_a_module_name_is_found_in_the_current_folder(lab, monkeypatch):
    path, stem, names = lab
    monkeypatch.chdir(path.parent)
    before = list(sys.path)
    import_user_modules([stem])
    _registered_and_usable(names)
    assert sys.path == before  # the current folder was searched, not left on the path


def test_modules_are_imported_in_order(tmp_path, lab):
    path, stem, names = lab
    second = tmp_path / "lab_second.py"
    second.write_text(f"import controllers\nassert {names['controller']!r} in controllers.controller_names()\n")
    try:
        import_user_modules([str(path), str(second)])
    finally:
        sys.modules.pop("lab_second", None)


@pytest.mark.parametrize(
    "source, fragments",
    [
        ("def broken(:\n", ["--import {name}", "syntax error at {stem}.py:1"]),
        (
            "raise RuntimeError('no licence for the lab arm')\n",
            ["--import {name}", "RuntimeError: no licence for the lab arm"],
        ),
        ("import simxval_no_such_dependency\n", ["--import {name}", "needs the module 'simxval_no_such_dependency'"]),
        ("import sys\nsys.exit(3)\n", ["--import {name}", "raised SystemExit: 3"]),
    ],
    ids=["syntax", "raises", "dependency", "exit"],
)
def test_a_module_that_cannot_be_imported_is_one_line_naming_it(tmp_path, source, fragments):
    stem = "lab_broken"
    path = tmp_path / f"{stem}.py"
    path.write_text(source)
    with pytest.raises(PluginError) as info:
        import_user_modules([str(path)])
    message = str(info.value)
    assert "\n" not in message and isinstance(info.value, ValueError)
    for fragment in fragments:
        assert fragment.format(name=path, stem=stem) in message, message
    assert stem not in sys.modules  # a failed import leaves nothing half-registered behind


@pytest.mark.parametrize(
    "name, fragment",
    [
        ("simxval_no_such_lab", "no module named 'simxval_no_such_lab' on the Python path or in the current folder"),
        ("./missing_lab.py", "no such file"),
        ("", "an empty module name"),
    ],
)
def test_a_module_that_is_not_there_is_named(tmp_path, monkeypatch, name, fragment):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PluginError, match=f"--import {name}" if name else "--import") as info:
        import_user_modules([name])
    assert fragment in str(info.value)


def test_a_file_that_is_not_python_is_refused(tmp_path):
    path = tmp_path / "lab.txt"
    path.write_text("x = 1\n")
    with pytest.raises(PluginError, match="must end in .py"):
        import_user_modules([str(path)])
