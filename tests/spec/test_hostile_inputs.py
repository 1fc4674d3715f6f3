"""Bad values of this session's experiment-file keys are one-line errors that say what is wrong and what would be
valid, before any case runs; `simxval run` exits 2 on them and writes nothing. The URDF is the shipped
plants/models/arm2.urdf (no meshes: it needs no package_dirs, so each message is about the value alone)."""

from __future__ import annotations

from pathlib import Path

import pytest

import plants
from harness.spec.experiment import ExperimentError, parse

URDF = Path(plants.__file__).parent / "models" / "arm2.urdf"

TEXT = f"""
[experiment]
name = "hostile"
engines = ["mujoco"]
seeds = [0]
audit = false

[[scenario]]
name = "step"
urdf = "{URDF}"
target = [0.3, 0.0]
duration = 0.2
dt = 1e-3
{{extra}}

[[controller]]
label = "pd"
type = "computed_torque"
params = {{{{ kp = 25.0, kd = 10.0 }}}}
"""


def _error(extra: str, tmp_path: Path) -> str:
    with pytest.raises(ExperimentError) as info:
        parse(TEXT.format(extra=extra), source="hostile.toml", base_dir=tmp_path).cases()
    message = str(info.value)
    assert "\n" not in message, message
    return message


def test_the_text_without_a_bad_key_builds_its_case(tmp_path):
    assert len(parse(TEXT.format(extra=""), source="hostile.toml", base_dir=tmp_path).cases()) == 1


def test_an_empty_package_dir_says_it_is_empty(tmp_path):
    # it said "must be a list of folder paths (strings)" of a list that holds a string
    assert _error('package_dirs = [""]', tmp_path) == (
        "hostile.toml: scenario[0].package_dirs[0] = '' is an empty path; give a folder (relative to the experiment "
        'file\'s folder, or "." for that folder itself)'
    )


def test_a_package_dir_that_is_no_string_is_named_by_its_index(tmp_path):
    assert _error('package_dirs = [".", 3]', tmp_path) == (
        "hostile.toml: scenario[0].package_dirs[1] = 3 is not a folder path; give a string"
    )


def test_a_package_dir_that_does_not_exist_says_so(tmp_path):
    assert _error('package_dirs = ["nowhere"]', tmp_path) == (
        f"hostile.toml: scenario 'step': package_dirs: {tmp_path / 'nowhere'} does not exist; give a folder that "
        "holds the URDF's packages (relative paths are read from the experiment file's folder)"
    )


def test_a_package_dir_that_is_a_file_says_so(tmp_path):
    (tmp_path / "robot.urdf").write_text("")
    assert _error('package_dirs = ["robot.urdf"]', tmp_path) == (
        f"hostile.toml: scenario 'step': package_dirs: {tmp_path / 'robot.urdf'} is a file, not a folder; give a "
        "folder that holds the URDF's packages (relative paths are read from the experiment file's folder)"
    )


def test_simxval_run_exits_2_on_an_empty_package_dir_and_writes_nothing(tmp_path, cli):
    path = tmp_path / "hostile.toml"
    path.write_text(TEXT.format(extra='package_dirs = [""]'))
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-progress"])
    assert (code, out) == (2, "")
    assert err == (
        f"simxval: error: {path}: scenario[0].package_dirs[0] = '' is an empty path; give a folder (relative to the "
        'experiment file\'s folder, or "." for that folder itself)\n'
    )
    assert not (tmp_path / "out").exists()
