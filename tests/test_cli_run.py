"""`simxval run` and `simxval report` on bad input, through harness.cli.main (the console-script entry point):
exit code 2, one line on stderr that names the mistake and what would be valid, no traceback, nothing run.
A gamma above the stability bound is a warning, not an error.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

import controllers
import harness
import plants

GOOD_URDF = (Path(plants.__file__).parent / "models" / "pendulum1.urdf").read_text()

EXPERIMENT = """
[experiment]
name = "cli"
engines = {engines}

[[scenario]]
name = "s"
{plant}
target = [0.3]
duration = 0.2
dt = 1e-3
{extra}

[[controller]]
label = "mf"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, {gamma} }}
"""


def experiment(plant='plant = "pendulum1"', extra="", gamma="gamma_fraction = 0.5") -> str:
    return EXPERIMENT.format(
        engines=json.dumps(harness.engine_names(builtin_only=True)), plant=plant, extra=extra, gamma=gamma
    )


def assert_user_error(cli, argv, *fragments) -> str:
    code, out, err = cli(argv)
    assert "Traceback" not in out + err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("simxval: error: "), err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert code == 2, (code, err)
    return lines[0]


@pytest.fixture
def write(tmp_path):
    def _write(name: str, text: str) -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return _write


def test_unknown_experiment_name(cli, tmp_path):
    assert_user_error(cli, ["run", "papr", "--out", tmp_path / "out"], "'papr'", "paper, quick", ".toml")
    assert not (tmp_path / "out").exists()


def test_a_folder_named_like_a_builtin_experiment_does_not_hide_it(tmp_path, monkeypatch):
    """Before: `simxval run paper` from a folder holding a folder `paper` (reports/ after a run) said
    "paper: experiment file not found"."""
    from harness.spec.experiment import ExperimentError, load

    (tmp_path / "paper").mkdir()
    (tmp_path / "mine").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load("paper").name == "paper"
    with pytest.raises(ExperimentError, match="mine: a folder, not an experiment file; give a .toml file or one of"):
        load("mine")


def test_missing_experiment_file(cli, tmp_path):
    missing = tmp_path / "nothere.toml"
    assert_user_error(cli, ["run", missing, "--out", tmp_path / "out"], str(missing), "not found")


BAD_FILES = {
    "wrong key": (experiment(extra="speed = 2.0"), ["scenario[0].speed", "valid keys", "duration"]),
    "wrong type": (
        experiment().replace("duration = 0.2", 'duration = "5"'),
        ["scenario[0].duration", "'5'", "integer/float"],
    ),
    "unknown plant": (experiment(plant='plant = "pendulum7"'), ["'pendulum7'", "known plants", "pendulum1"]),
    "control_dt not a multiple of dt": (
        experiment(extra="control_dt = 2.5e-3"),
        ["control_dt = 0.0025", "whole multiple of dt = 0.001"],
    ),
    "nan in q0": (experiment(extra="q0 = [nan]"), ["scenario 's'", "q0 = [nan]", "NaN or infinite"]),
    "invalid TOML": (experiment().replace("target = [0.3]", "target = [0.3"), ["not valid TOML", "line"]),
}


@pytest.mark.parametrize("text, fragments", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_experiment_file(cli, tmp_path, write, text, fragments):
    path = write("exp.toml", text)
    line = assert_user_error(cli, ["run", path, "--out", tmp_path / "out", "--no-progress"], *fragments)
    assert str(path) in line  # names the file
    assert not (tmp_path / "out").exists()


BAD_URDFS = {
    "missing": (None, ["missing.urdf", "not found"]),
    "truncated XML": (GOOD_URDF[: len(GOOD_URDF) // 2], ["bad.urdf", "malformed URDF"]),
    "negative mass": (
        GOOD_URDF.replace('<mass value="1.0"/>', '<mass value="-1.0"/>'),
        ["bad.urdf", "link 'link1'", "negative mass -1.0 kg", ">= 0"],
    ),
}


@pytest.mark.parametrize("urdf, fragments", BAD_URDFS.values(), ids=BAD_URDFS.keys())
def test_bad_urdf(cli, tmp_path, write, urdf, fragments):
    name = "missing.urdf" if urdf is None else "bad.urdf"
    if urdf is not None:
        write(name, urdf)
    path = write("exp.toml", experiment(plant=f'urdf = "{name}"'))
    line = assert_user_error(cli, ["run", path, "--out", tmp_path / "out", "--no-progress"], *fragments)
    assert str(tmp_path / name) in line  # resolved next to the experiment file, not the working directory


def test_unknown_engine(cli, tmp_path):
    assert_user_error(
        cli,
        ["run", "quick", "--engine", "bullet", "--out", tmp_path / "out"],
        "'bullet'",
        "known engines",
        "mujoco",
        "pybullet",
    )


@pytest.mark.parametrize("workers", ["0", "-2"])
def test_workers_below_one(cli, tmp_path, workers):
    assert_user_error(
        cli, ["run", "quick", "--workers", workers, "--out", tmp_path / "out"], f"--workers {workers}", ">= 1"
    )


@pytest.mark.parametrize("folder", ["empty", "absent"])
def test_report_without_results(cli, tmp_path, folder):
    target = tmp_path / folder
    if folder == "empty":
        target.mkdir()
    assert_user_error(cli, ["report", target], str(target), "cases.parquet", "simxval run")


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["run", "quick", "--executor", "threads"], "threads"),
        (["run", "quick", "--workers", "two"], "--workers"),
        (["rn", "quick"], "rn"),
    ],
    ids=["bad executor", "non-integer workers", "unknown command"],
)
def test_usage_errors(cli, argv, fragment):
    code, out, err = cli(argv)
    assert "Traceback" not in out + err and fragment in err
    assert code == 2


@pytest.mark.engines
def test_gamma_above_the_bound_warns_and_runs(cli, tmp_path, write):
    bound = controllers.gamma_bound(plants.get("pendulum1"), 1e-3)
    path = write("exp.toml", experiment(gamma="gamma = 1000.0"))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress"])
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "error" not in err, err
    assert "gamma = 1000" in warnings[0] and f"{bound:.4g}" in warnings[0], (bound, warnings)
    cases = pd.read_parquet(tmp_path / "out" / "cases.parquet")
    assert len(cases) == len(harness.engine_names(builtin_only=True)) and set(cases["status"]) == {"diverged"}


# ---- tracebacks that reached users before issue #11


def test_out_that_is_a_file(cli, tmp_path):
    (tmp_path / "taken").write_text("x")
    assert_user_error(cli, ["run", "quick", "--out", tmp_path / "taken", "--no-progress"], "--out", "is a file")
    assert_user_error(
        cli, ["run", "quick", "--out", tmp_path / "taken" / "below", "--no-progress"], "cannot write there"
    )


@pytest.mark.parametrize(
    "edit, fragments",
    [
        ("", ["experiment.seeds", "[0, 2^63 - 1]"]),
        ("q0 = [[0], [0]]", ["q0 = [[0], [0]]", "1 finite numbers"]),
        ('urdf = "x.urdf"', ["names both plant", "give one"]),
        ("duration = 0.0001", ["shorter than one control period"]),
    ],
    ids=["huge seed", "nested q0", "plant and urdf", "short duration"],
)
def test_values_that_crashed_are_one_line_errors(cli, tmp_path, write, edit, fragments):
    text = (
        experiment(extra=edit)
        if edit
        else experiment().replace('name = "cli"', 'name = "cli"\nseeds = [100000000000000000000000]')
    )
    if edit.startswith("duration"):
        text = experiment().replace("duration = 0.2", edit)
    assert_user_error(cli, ["run", write("exp.toml", text), "--out", tmp_path / "out", "--no-progress"], *fragments)


def test_report_of_a_table_without_its_case_folders(cli, tmp_path):
    out = tmp_path / "out"
    code, _, err = cli(["run", write_quick(tmp_path), "--out", out, "--no-progress", "--executor", "serial"])
    assert code == 0, err
    import shutil

    shutil.rmtree(out / "cases")
    before = (out / "report.md").read_bytes()
    code, stdout, err = cli(["report", out])
    # issue 19: a report is derived from the stored trajectories; without them it refuses, naming a case
    assert code == 1 and "Traceback" not in err and "report:" not in stdout
    assert err.count("\n") == 1 and err.startswith("simxval: error: case ") and "--resume` reruns it" in err
    assert (out / "report.md").read_bytes() == before


def write_quick(tmp_path) -> Path:
    path = tmp_path / "quick.toml"
    path.write_text(experiment())
    return path


def test_second_experiment_into_a_used_out_is_refused(cli, tmp_path):
    out = tmp_path / "out"
    code, _, err = cli(["run", write_quick(tmp_path), "--out", out, "--no-progress", "--executor", "serial"])
    assert code == 0, err
    assert_user_error(cli, ["run", "quick", "--out", out, "--no-progress"], "holds experiment 'cli'", "--force")
    code, _, err = cli(["run", "quick", "--out", out, "--no-progress", "--executor", "serial", "--force"])
    assert code == 0, err
    assert set(pd.read_parquet(out / "cases.parquet")["experiment"]) == {"quick"}


def test_version(cli):
    import harness

    code, out, _ = cli(["--version"])
    assert code == 0 and out.strip() == f"simxval {harness.__version__}" and harness.__version__ != "0+unknown"


LAB_MODULE = """
import controllers
import plants
from controllers.pd import PD


class LabPD(PD):
    name = "lab_pd"


plants.register(lambda: plants.get("pendulum2").with_(name="lab_pendulum"), name="lab_pendulum")
controllers.register_controller("lab_pd", LabPD)
"""

LAB_EXPERIMENT = """
[experiment]
name = "lab"
engines = ["mujoco", "dart"]

[[scenario]]
name = "s"
plant = "lab_pendulum"
target = [0.3, 0.0]
duration = 0.2

[[controller]]
label = "lab"
type = "lab_pd"
params = { kp = 20.0, kd = 5.0 }
"""


@pytest.fixture
def lab(tmp_path, monkeypatch):
    """A user's module (my_lab.py: a plant and a controller) and an experiment using them, in the current folder;
    their registrations and the module are removed afterwards. Yields the experiment file."""
    (tmp_path / "my_lab.py").write_text(LAB_MODULE)
    path = tmp_path / "lab.toml"
    path.write_text(LAB_EXPERIMENT)
    monkeypatch.chdir(tmp_path)  # a module name is looked up in the current folder too, as python -m does
    yield path
    for name, unregister in (("lab_pendulum", plants.unregister), ("lab_pd", controllers.unregister_controller)):
        try:
            unregister(name)
        except KeyError:
            pass
    sys.modules.pop("my_lab", None)


@pytest.mark.engines
@pytest.mark.parametrize("form", ["file", "module"])
def test_import_a_user_module_that_registers_a_plant_and_a_controller(cli, tmp_path, lab, form):
    """Before: plants and controllers registered in Python were invisible to the CLI without an installed package."""
    target = str(tmp_path / "my_lab.py") if form == "file" else "my_lab"
    code, out, err = cli(["run", lab, "--import", target, "--out", tmp_path / "out", "--no-progress", "--no-report"])
    assert code == 0, err
    assert "2 cases (2 run" in out and "report:" not in out
    cases = pd.read_parquet(tmp_path / "out" / "cases.parquet")
    assert set(cases["controller_type"]) == {"lab_pd"} and set(cases["status"]) == {"ok"}
    assert not (tmp_path / "out" / "report.html").exists()
    code, out, _ = cli(["list", "--import", target])
    assert code == 0 and "lab_pendulum" in out and "lab_pd" in out


@pytest.mark.engines
def test_dask_workers_import_the_user_module_themselves(cli, tmp_path, lab):
    """A Dask worker is its own process (not a fork of the CLI): each case carries the --import modules and the
    worker imports them before it runs, so a user's plant and controller are found there too."""
    pytest.importorskip("distributed", reason="the dask executor needs `distributed`")
    argv = ["run", lab, "--import", str(tmp_path / "my_lab.py"), "--out", tmp_path / "out", "--executor", "dask"]
    code, out, err = cli([*argv, "--workers", "1", "--no-progress", "--no-report"])
    assert code == 0, err
    cases = pd.read_parquet(tmp_path / "out" / "cases.parquet")
    assert set(cases["status"]) == {"ok"}, cases["message"].tolist()


def test_import_of_a_missing_module_is_one_line(cli, tmp_path):
    assert_user_error(
        cli,
        ["run", "quick", "--import", "no_such_lab_module", "--out", tmp_path / "out"],
        "--import no_such_lab_module",
        "no module named",
    )
