"""docs/howto-contact.md: its experiment file is valid as written and runs on a real arm with a sphere tip."""

from __future__ import annotations

import re
from pathlib import Path

import plants
from harness.spec.experiment import parse

HOWTO = Path(__file__).resolve().parents[2] / "docs" / "howto-contact.md"


def _blocks() -> list[str]:
    return re.findall(r"```toml\n(.*?)```", HOWTO.read_text(), flags=re.S)


def _toml() -> str:
    """The how-to's experiment file (its first TOML block; the second is one line of a scenario)."""
    experiment, _hydroelastic = _blocks()
    return experiment


def test_the_howto_experiment_expands_and_runs(tmp_path):
    from harness.run.experiment import run_experiment

    robots = tmp_path / "robots"
    robots.mkdir()
    arm = Path(plants.__file__).parent / "models" / "arm2.urdf"
    (robots / "my_arm.urdf").write_text(arm.read_text())
    text = (
        _toml()
        .replace("duration = 2.0", "duration = 0.05")
        .replace('engines = ["dart", "drake", "mujoco", "pybullet"]', 'engines = ["mujoco", "dart"]')
    )
    experiment = parse(text, source="my_contact.toml", base_dir=tmp_path)
    plant = experiment.plants()["press"]
    assert plant.collision == "primitives" and plant.limits == "keep" and not plant.environment.empty
    assert plant.environment.friction == 0.5 and [b.name for b in plant.environment.boxes] == ["table"]
    summary = run_experiment(experiment, tmp_path / "out", progress=False, report=False)
    assert summary.statuses == {"ok": 4}, summary.statuses


def test_the_hydroelastic_line_is_a_valid_scenario_key(tmp_path):
    """The how-to's Drake hydroelastic line, put in place of its experiment's engine_settings, parses and reaches
    the engine settings of every case (the other engines ignore drake_ options)."""
    robots = tmp_path / "robots"
    robots.mkdir()
    (robots / "my_arm.urdf").write_text((Path(plants.__file__).parent / "models" / "arm2.urdf").read_text())
    _, line = _blocks()
    rigid = 'engine_settings = { contact_preset = "rigid" }'
    text = "\n".join(line.strip() if part.startswith(rigid) else part for part in _toml().splitlines())
    assert line.strip() in text
    experiment = parse(text, source="my_contact.toml", base_dir=tmp_path)
    for case in experiment.cases():
        assert case.scenario.engine_settings["drake_contact_model"] == "hydroelastic"
