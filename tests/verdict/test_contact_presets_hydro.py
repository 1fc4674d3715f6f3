"""Two contact verdicts of issue 21: the band across contact presets (harness.verdict.contact_presets: preset siblings
paired, the rebound's band widened to engines and presets, the setting that moves it named) on hand-made rows, and
the hydroelastic tolerance of the engine-reported force (harness.verdict.contact_engine_forces) on a real Drake run,
passing as logged at 1e-2 N and failing on a wrong force or at point contact's 1e-3 N."""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from harness.spec.experiment import load
from harness.verdict.contact_common import GROUP_ENGINE, LimitRun, _recorded_contact_model, contact_row
from harness.verdict.contact_engine_forces import (
    FORCE_ATOL,
    HYDROELASTIC_AGREEMENT_RTOL,
    HYDROELASTIC_FORCE_ATOL,
    environment_force_rows,
)
from harness.verdict.contact_env import sphere_contact
from harness.verdict.contact_presets import PRESET_SETTINGS, preset_band_rows, preset_siblings

DT = 1e-3  # s
HYDRO_MODEL = "kHydroelasticWithFallback"

BALL = {"plant": "ball_drop", "target": [0.05], "duration": 3.0, "dt": DT}
LIMIT = {"plant": "pendulum1_limit", "target": [1.0], "duration": 1.0, "dt": DT}


def _scenarios():
    return [
        {"name": "ball_drop", "description": "rigid", **BALL},
        {"name": "ball_drop_fine", **{**BALL, "dt": DT / 4}},
        {"name": "ball_drop_default", "description": "own", **BALL, "engine_settings": {"contact_preset": "default"}},
        {"name": "limit_strike", **LIMIT},
        {"name": "limit_strike_default", **LIMIT, "engine_settings": {"contact_preset": "default"}},
        {"name": "arm_press", "plant": "arm2_press", "dt": DT},
        {"name": "arm_press_h", "plant": "arm2_press", "dt": DT, "engine_settings": {"drake_contact_model": "h"}},
    ]


def test_preset_siblings_pair_scenarios_alike_but_for_the_preset():
    found = preset_siblings(_scenarios())
    assert found["ball_drop"] == found["ball_drop_default"] == {"rigid": "ball_drop", "default": "ball_drop_default"}
    assert found["limit_strike"] == {"rigid": "limit_strike", "default": "limit_strike_default"}
    # another dt, another engine option, or a single preset: no family
    assert not {"ball_drop_fine", "arm_press", "arm_press_h"} & set(found)


def _rebound_rows(values):
    """Rebound band rows {(scenario, engine): value} as contact_rows gives them."""
    rows = []
    for (scenario, engine), value in values.items():
        row = contact_row("rebound", "band", engine, value, "1", band_low=0.0, band_high=1.0, moved_by="contact_preset")
        rows.append({**row, "scenario": scenario, "controller": "computed_torque", "grid_point": "{}", "dt": DT})
    return rows


def test_preset_band_is_the_range_across_engines_and_presets_and_names_what_moves_it():
    """The measured limit-strike rebounds: the band 3.1e-15 .. 0.160 across both presets, moved on MuJoCo and
    PyBullet (named with their settings), not on DART or Drake."""
    measured = {
        "dart": (7.9e-10, 7.9e-10),
        "drake": (3.1e-15, 3.1e-15),
        "mujoco": (0.050, 0.124),
        "pybullet": (0.160, 0.040),
    }
    values = {("limit_strike", e): v[0] for e, v in measured.items()}
    values |= {("limit_strike_default", e): v[1] for e, v in measured.items()}
    rows = _rebound_rows(values) + _rebound_rows({("ball_drop_fine", "mujoco"): 0.5})
    added = preset_band_rows(rows, _scenarios())
    (family,) = added
    assert family["engine"] == GROUP_ENGINE and family["quantity"] == "rebound_across_presets"
    assert (family["band_low"], family["band_high"]) == (3.1e-15, 0.160)
    assert family["scenario"] == "limit_strike" and family["kind"] == "band" and family["passed"] is None
    assert PRESET_SETTINGS["pybullet"] in family["moved_by"] and PRESET_SETTINGS["mujoco"] in family["moved_by"]
    assert "dart" not in family["moved_by"] and "drake" not in family["moved_by"]
    assert "pybullet 0.16 / 0.04" in family["note"]
    widened = [r for r in rows if r["scenario"].startswith("limit_strike")]
    assert all((r["band_low"], r["band_high"]) == (3.1e-15, 0.160) for r in widened)
    assert all("across engines and presets" in r["note"] for r in widened)
    untouched = next(r for r in rows if r["scenario"] == "ball_drop_fine")
    assert (untouched["band_low"], untouched["band_high"], untouched["moved_by"]) == (0.0, 1.0, "contact_preset")


def test_preset_band_says_when_no_engine_moves():
    rows = _rebound_rows({("ball_drop", "drake"): 3.0e-3, ("ball_drop_default", "drake"): 3.0e-3})
    (family,) = preset_band_rows(rows, _scenarios())
    assert family["value"] == 0.0 and family["moved_by"].startswith("nothing")


def test_the_contact_experiment_declares_preset_siblings_and_the_hydroelastic_press():
    experiment = load("contact")
    found = preset_siblings(experiment.scenarios)
    assert found["ball_drop"] == {"rigid": "ball_drop", "default": "ball_drop_default"}
    assert found["limit_strike"] == {"rigid": "limit_strike", "default": "limit_strike_default"}
    (hydro,) = [s for s in experiment.scenarios if s["name"] == "arm_press_hydroelastic"]
    assert hydro["engine_settings"]["drake_contact_model"] == "hydroelastic"


def test_recorded_contact_model():
    record = {"settings": {"engine": {"contact": {"contact_model": HYDRO_MODEL}}}}
    assert _recorded_contact_model(record) == HYDRO_MODEL
    assert _recorded_contact_model(None) == _recorded_contact_model({"settings": {"engine": {}}}) == ""
    assert LimitRun("drake", *[np.zeros(1)] * 4, DT, contact_model=HYDRO_MODEL).hydroelastic
    assert not LimitRun("drake", *[np.zeros(1)] * 4, DT, contact_model="kPoint").hydroelastic


@pytest.fixture(scope="module")
def hydroelastic_press():
    """arm2_press pressed with 10 N (risen over 0.2 s) for 1 s on Drake with hydroelastic contact: (plant, run)."""
    pytest.importorskip("pydrake")
    from controllers.contact_press import ContactPress

    arm = plants.get("arm2_press")
    run = harness.simulate(
        arm,
        "drake",
        ContactPress(force=10.0, rise=0.2),
        q_ref=[-1.0, 1.3],
        duration=1.0,
        dt=DT,
        drake_contact_model="hydroelastic",
    )
    return arm, LimitRun("drake", run.t, run.q, run.qd, run.tau, DT, dict(run.extras), HYDRO_MODEL)


def _rows(arm, run):
    reference = arm.reference()
    found = sphere_contact(run, arm, reference)
    rows = environment_force_rows({"drake": found}, {"drake": run}, arm.environment.friction, reference, "N m")
    return {row["quantity"]: row for row in rows}


def _with(run, contact_model=None, force_x_offset=0.0):
    reported = dict(run.reported)
    reported["contact_force_x"] = run.reported["contact_force_x"] + force_x_offset
    model = run.contact_model if contact_model is None else contact_model
    return LimitRun(run.engine, run.t, run.q, run.qd, run.tau, run.dt, reported, model)


@pytest.mark.engines
def test_hydroelastic_force_passes_within_1e_2_n(hydroelastic_press):
    """As logged: (0.00696, 9.99567) N against statics (0, 10) N, 6.96e-3 N off, within 1e-2 N; the normal force
    within 1e-2 N; J_P^T f on the central axis within HYDROELASTIC_AGREEMENT_RTOL of the implied tau_c."""
    rows = _rows(*hydroelastic_press)
    error = rows["engine_resting_force_error"]
    assert error["passed"] and error["tolerance"] == HYDROELASTIC_FORCE_ATOL
    assert error["value"] == pytest.approx(6.956e-3, abs=5e-5)
    normal = rows["engine_resting_normal_force"]
    assert normal["passed"] and normal["value"] == pytest.approx(9.995665, abs=1e-5)
    agreement = rows["engine_vs_implied_force"]
    assert agreement["passed"] and agreement["tolerance"] == HYDROELASTIC_AGREEMENT_RTOL


@pytest.mark.engines
def test_hydroelastic_force_row_fails_on_a_wrong_force(hydroelastic_press):
    """The same run with the logged x force 0.01 N too large (1.7e-2 N off statics) fails the 1e-2 N row; judged as
    point contact (the 1e-3 N tolerance), the force as logged fails too."""
    arm, run = hydroelastic_press
    wrong = _rows(arm, _with(run, force_x_offset=0.01))
    assert not wrong["engine_resting_force_error"]["passed"]
    assert not wrong["engine_vs_implied_force"]["passed"]
    as_point = _rows(arm, _with(run, contact_model="kPoint"))
    assert as_point["engine_resting_force_error"]["tolerance"] == FORCE_ATOL
    assert not as_point["engine_resting_force_error"]["passed"]
    assert not as_point["engine_resting_normal_force"]["passed"]  # 4.3e-4 relative against 1e-4
