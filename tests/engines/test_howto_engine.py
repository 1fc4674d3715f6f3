"""The engine in docs/howto-engine.md is real: it is taken from the page, registered, and put through the
whole conformance kit; the how-to's promises about constraints and options hold for it."""

from __future__ import annotations

import re
import types
from pathlib import Path

import numpy as np
import pytest

import plants
from harness.checks.conformance import check_engine
from harness.engines import (
    EngineSettingsError,
    UnsupportedFeatureError,
    make_engine,
    register_engine,
    unregister_engine,
)

HOWTO = Path(__file__).resolve().parents[2] / "docs" / "howto-engine.md"


@pytest.fixture(scope="module")
def howto_engine():
    blocks = re.findall(r"```python\n(.*?)```", HOWTO.read_text(), flags=re.S)
    engine_code = [block for block in blocks if "class PinocchioEuler(EngineBase)" in block]
    assert len(engine_code) == 1, "docs/howto-engine.md should hold one complete engine"
    module = types.ModuleType("howto_engine")
    exec(compile(engine_code[0], str(HOWTO), "exec"), module.__dict__)
    register_engine("pinocchio_euler", module.PinocchioEuler)
    yield "pinocchio_euler"
    unregister_engine("pinocchio_euler")


def test_the_howto_engine_passes_the_kit(howto_engine):
    outcome = check_engine(howto_engine)
    undeclared = {"joint_limits", "contact"}  # the how-to engine declares neither: those checks say so and skip
    assert {name: v for name, v in outcome.items() if name not in undeclared} == {
        name: "passed" for name in outcome if name not in undeclared
    }, outcome
    for name in undeclared:
        assert outcome[name] == f"skipped: engine 'pinocchio_euler' does not declare capability '{name}'", outcome


def test_a_constraint_it_does_not_declare_is_refused_not_ignored(howto_engine):
    with pytest.raises(UnsupportedFeatureError, match="engine 'pinocchio_euler' cannot enforce constraint PinPoint"):
        make_engine(howto_engine, plants.get("fourbar"))


def test_its_coupling_holds_and_its_option_is_checked(howto_engine):
    plant = plants.get("pendulum3_coupled")
    engine = make_engine(howto_engine, plant, pinocchio_euler_baumgarte=10.0)
    engine.step(np.array([0.5, -0.2, 0.1]), 500)
    assert plant.constraint_model().violation(engine.get_state()[0]) <= 1e-12  # measured 0 (constant J)
    assert engine.settings_record()["settings"]["options"] == {"pinocchio_euler_baumgarte": 10.0}
    with pytest.raises(EngineSettingsError, match="pinocchio_euler_baumgarte = -1.0 must be a number in"):
        make_engine(howto_engine, plant, pinocchio_euler_baumgarte=-1.0)
