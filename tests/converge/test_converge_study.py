"""harness.converge.study: observed orders, Richardson residuals and the result API.

The order and residual tests run the simulators (``engines`` marker); the API tests at the end use the
reference engine only, or a custom runner.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.converge.presentation import converge_figure, converge_table
from harness.converge.study import (
    ConvergeError,
    ConvergenceResult,
    case_from_experiment,
    converge,
    observed_orders,
    order_for_extrapolation,
    parse_engine,
    resolve_case,
    richardson,
    romberg,
)
from harness.engines import UnsupportedFeatureError

# --- tolerances (measured with mujoco 4.0.1, pybullet 3.2.7, dartpy 6.20.0, pin 4.1.0) -------------------
#: Observed order of semi-implicit Euler (MuJoCo, PyBullet, DART, reference:euler), dt = 1e-3 .. 1.25e-4 s.
#: Measured: free swing fit 1.0001 and finest pair 1.0000 (every engine); model-free closed loop 0.9989 /
#: 0.9995; fourbar reference:euler (constrained, 0.3 s, 3 levels) 0.9997.
EULER_ORDER_TOL = 0.15
#: MuJoCo RK4, free swing, dt = 4e-3 .. 5e-4 s (errors 1.8e-7 .. 4.6e-11 rad, well above round-off).
#: Measured: fit 3.98, finest pair 3.99.
RK4_ORDER_TOL = 0.5
#: Two-level Richardson residual of the Euler engines against the continuous reference (rad). Measured
#: 2.5e-7 (free swing), 3.1e-8 (model-free closed loop), 5.1e-7 (fourbar reference:euler, 3 levels): the
#: O(h^2) leftover at the finest h, i.e. still numerical (residual_coarse is 4x larger); no modelling gap
#: is visible at this level.
EULER_RESIDUAL = 1e-6
#: All-level (Romberg) residual of the Euler engines: measured 2.8e-11 .. 4.9e-11 rad (free swing).
EULER_ROMBERG_RESIDUAL = 1e-9
#: Extrapolated gap between any two Euler engines (rad): measured 4.7e-11 (PyBullet vs the others, its
#: per-step q'' error of ~1e-11) and 4e-15 (MuJoCo vs DART); closed loop 3.5e-13 and 1e-15. Above 1e-8
#: would be a set-up difference.
EULER_PAIR_GAP = 1e-8

FREE_SWING = {"plant": "pendulum3", "q0": [0.3, -0.2, 0.4], "duration": 1.0}
MODEL_FREE = {
    "plant": "pendulum3",
    "duration": 1.0,
    "target": [0.5, 0.0, 0.0],
    "controller": {"type": "model_free", "params": {"kp": 25.0, "kd": 10.0, "gamma_fraction": 0.25}},
}
EULER_ENGINES = ["mujoco", "pybullet", "dart", "reference"]


@pytest.fixture(scope="module")
def free_swing() -> ConvergenceResult:
    return converge(FREE_SWING, engines=EULER_ENGINES, dt=1e-3, levels=4)


@pytest.fixture(scope="module")
def closed_loop() -> ConvergenceResult:
    return converge(MODEL_FREE, engines=["mujoco", "pybullet", "dart"], dt=1e-3, levels=4)


@pytest.fixture(scope="module")
def small() -> ConvergenceResult:
    """A cheap study on the reference engine only, for the API tests."""
    return converge({**FREE_SWING, "duration": 0.2}, engines=["reference"], dt=1e-3, levels=3)


# --- orders and residuals -------------------------------------------------------------------------------


@pytest.mark.engines
@pytest.mark.parametrize("engine", EULER_ENGINES)
def test_euler_engines_are_first_order(free_swing, engine):
    row = free_swing.row(engine)
    assert row.status == "ok", row.message
    assert abs(row.order - 1) < EULER_ORDER_TOL, row.summary()
    assert abs(row.orders[-1] - 1) < EULER_ORDER_TOL, row.summary()
    assert row.order_used == 1


@pytest.mark.engines
def test_mujoco_rk4_is_fourth_order():
    result = converge(FREE_SWING, engines=["mujoco:rk4"], dt=4e-3, levels=4)
    row = result.row("mujoco:rk4")
    assert row.integrator == "rk4" and result.control_dt == 4e-3
    assert min(row.errors) > 1e-12, "finest level at round-off: choose coarser time steps"
    assert abs(row.order - 4) < RK4_ORDER_TOL, row.summary()
    assert abs(row.orders[-1] - 4) < RK4_ORDER_TOL, row.summary()
    assert row.order_used == 4


@pytest.mark.engines
@pytest.mark.parametrize("engine", EULER_ENGINES)
def test_euler_residual_to_the_reference(free_swing, engine):
    row = free_swing.row(engine)
    assert row.residual < EULER_RESIDUAL, row.summary()
    assert row.residual < row.residual_coarse / 2  # still shrinking: numerical, not modelling
    assert row.residual_romberg < EULER_ROMBERG_RESIDUAL, row.summary()
    assert row.numerical == pytest.approx(row.errors[0], rel=1e-2)  # at dt = 1 ms the gap is all numerical


@pytest.mark.engines
def test_euler_engines_agree_once_extrapolated(free_swing):
    pairs = free_swing.pairs()
    assert len(pairs) == 6
    for pair in pairs:
        assert pair["extrapolated_gap"] < EULER_PAIR_GAP, pair


@pytest.mark.engines
@pytest.mark.parametrize("engine", ["mujoco", "pybullet", "dart"])
def test_closed_loop_model_free(closed_loop, engine):
    row = closed_loop.row(engine)
    assert closed_loop.control_dt == 1e-3  # fixed at every level
    assert abs(row.order - 1) < EULER_ORDER_TOL, row.summary()
    assert row.residual < EULER_RESIDUAL, row.summary()


# --- the numerics ---------------------------------------------------------------------------------------


def test_orders_and_extrapolation_on_a_known_series():
    h = np.array([1e-2, 5e-3, 2.5e-3, 1.25e-3])
    errors = 3.0 * h**2
    pairs, fit = observed_orders(h, errors)
    assert np.allclose(pairs, 2.0) and fit == pytest.approx(2.0)
    assert order_for_extrapolation(2.2, 1.7) == 2.0
    assert order_for_extrapolation(2.45, 1.7) == 1.7
    truth = np.array([1.0, -2.0])
    qs = [truth + 0.7 * x + 0.2 * x**2 for x in h]  # first order with a second-order term
    assert np.max(np.abs(richardson(qs[-2], qs[-1], 2.0, 1.0) - truth)) == pytest.approx(2 * 0.2 * h[-1] ** 2, rel=1e-6)
    assert np.max(np.abs(romberg(qs, 2.0, 1.0) - truth)) < 1e-15


def test_parse_engine():
    assert parse_engine("mujoco:rk4") == ("mujoco", "rk4")
    assert parse_engine("dart") == ("dart", "euler")
    with pytest.raises(ConvergeError):
        parse_engine(":rk4")


# --- the result API -------------------------------------------------------------------------------------


def test_frame_summary_table(small):
    frame = small.to_frame()
    assert list(frame.columns) == ["engine", "integrator", "dt", "error"]
    assert len(frame) == 3 and sorted(frame["dt"]) == [2.5e-4, 5e-4, 1e-3]
    (row,) = small.summary()
    assert {"engine", "integrator", "order", "residual", "errors", "dts", "error@0.001", "residual_romberg"} <= set(row)
    assert row["engine"] == "reference" and row["integrator"] == "euler"
    table = converge_table(small)
    assert table.loc[0, "engine"] == "reference" and "error@0.00025" in table.columns
    json.dumps(small.to_dict())  # serialisable


def test_figure(small, tmp_path):
    path = converge_figure(small, tmp_path / "figs")
    assert path == tmp_path / "figs" / "converge.png" and path.stat().st_size > 10_000


def test_reference_accuracy_is_reported(small):
    assert 0 <= small.reference_accuracy < 1e-12
    assert small.reference_settings["native"]["integrator"] == "dop853"


def test_cli_json_and_out(tmp_path, cli):
    code, out, err = cli(
        [
            "converge",
            _spec_file(tmp_path),
            "--dt",
            "1e-3",
            "--levels",
            "2",
            "-e",
            "reference",
            "-e",
            "mujoco",
            "--format",
            "json",
            "--out",
            tmp_path / "out",
        ]
    )
    assert code == 0, err
    study = json.loads(out)
    rows = study["engines"]
    assert rows[0]["engine"] == "reference" and {"order", "residual"} <= set(rows[0])
    assert [(p["a"], p["b"]) for p in study["pairs"]] == [("reference", "mujoco")]  # before: no pair table in JSON
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"converge.png", "converge.json", "converge.csv"}


def test_cli_table(tmp_path, cli):
    code, out, err = cli(["converge", _spec_file(tmp_path), "--dt", "1e-3", "--levels", "2", "-e", "reference"])
    assert code == 0, err
    assert "reference" in out and "residual" in out


def test_cli_help_shows_every_target_form(cli):
    from harness.converge.study import TARGET_FORMS

    code, out, _ = cli(["converge", "--help"])
    flat = " ".join(out.split())
    assert code == 0
    for form in TARGET_FORMS:
        assert " ".join(form.split()[:1]) in flat, form


def test_an_experiment_without_a_case_lists_its_cases(cli):
    """Before: `simxval converge paper` silently studied the experiment's first case. Since issue 23 the list is
    the command's normal output (exit 0, one case a line); tests/converge/test_converge_listing.py checks --all."""
    code, out, err = cli(["converge", "paper"])
    assert code == 0 and not err.strip() and len(out.strip().splitlines()) == 13, out
    assert "paper names 12 cases" in out and "paper:fig1:computed_torque:0 (torque_limits=none, seed=0)" in out
    assert "paper:fourbar:constrained_model_free:1 (rho=50.0" in out
    code, out, _ = cli(["converge", "paper:fig1:model_free"])
    assert (
        code == 0
        and "names 8 cases" in out
        and "paper:fig1:model_free:7 (gamma_fraction=0.75, torque_limits=plant" in out
    )


def _spec_file(tmp_path):
    path = tmp_path / "swing.json"
    path.write_text(json.dumps({**FREE_SWING, "duration": 0.1}))
    return path


# --- cases ----------------------------------------------------------------------------------------------


def test_experiment_case():
    case = resolve_case("paper:fig1:model_free:2")
    assert case.plant.name == "pendulum3" and case.controller["type"] == "model_free"
    assert isinstance(case.controller["params"]["gamma"], float)  # gamma_fraction resolved by the experiment
    assert case.control_dt == 1e-3 and case.target == (0.5, 0.0, 0.0)
    assert case.spec.controller.grid_point == {"gamma_fraction": 0.25} and case.spec.scenario.torque_limits == "none"
    assert case.label == "paper:fig1:model_free:2"
    assert resolve_case("paper/fig1/computed_torque/1").spec.scenario.torque_limits == "plant"
    with pytest.raises(ConvergeError, match="no scenario"):
        case_from_experiment("paper", "nope")
    with pytest.raises(ConvergeError, match="no controller"):
        case_from_experiment("paper", "fig1", "nope")
    with pytest.raises(ConvergeError, match="no such case"):
        resolve_case("paper:fig1:computed_torque:2")


def test_noisy_model_free_case_is_not_applicable():
    """Before: reported "ok" with order 0.58 and a 0.56 rad "residual"."""
    # measured (5 s, 1e-4 rad noise, 0.75 gamma_bound): orders 0.44 and 0.70 for dt = 1, 0.5, 0.25 ms on the
    # reference and MuJoCo alike; at 0.5 gamma_bound, or 1 s, the same noise still converges at order 0.98 .. 1.07
    noisy = {
        **MODEL_FREE,
        "noise_std": 1e-4,
        "duration": 5.0,
        "controller": {"type": "model_free", "params": {"kp": 25.0, "kd": 10.0, "gamma_fraction": 0.75}},
    }
    result = converge(noisy, engines=["reference"], dt=1e-3, levels=3, reference_check=False)
    row = result.row("reference")
    assert row.status == "not applicable", row.summary()
    assert "not dominated by the time step" in row.message and "sensor noise (noise_std 0.0001 rad" in row.message


def test_stored_case_folder(tmp_path):
    from harness.spec.experiment import load

    case = load("quick").cases(engines=["mujoco"])[0]
    folder = tmp_path / "cases" / case.case_id
    folder.mkdir(parents=True)
    (folder / "case.json").write_text(json.dumps({"case_id": case.case_id, "spec": case.spec, "status": "ok"}))
    for target in (folder, folder / "case.json", tmp_path / case.case_id):
        resolved = resolve_case(str(target))
        assert resolved.plant.name == "pendulum2" and resolved.controller["type"] == "computed_torque"
        assert resolved.label == case.case_id


def test_constrained_case_starts_on_the_constraint():
    case = resolve_case({"plant": "fourbar", "qd0": [1.0, 0.0, 0.0]})
    import plants

    model = plants.get("fourbar").constraint_model()
    assert model.violation(case.q0) < 1e-12 and model.velocity_violation(case.q0, case.qd0) < 1e-12


def test_bad_requests():
    with pytest.raises(ConvergeError, match="levels"):
        converge(FREE_SWING, engines=["reference"], levels=1)
    with pytest.raises(ConvergeError, match="multiple"):
        converge(FREE_SWING, engines=["reference"], dt=1e-3, control_dt=1.5e-3)
    with pytest.raises(ConvergeError, match="unknown key"):
        resolve_case({**FREE_SWING, "q_zero": [0, 0, 0]})
    with pytest.raises(ConvergeError, match="target"):
        resolve_case({"plant": "pendulum3", "controller": {"type": "pd", "params": {"kp": 1, "kd": 1}}})
    with pytest.raises(ConvergeError, match="neither"):
        resolve_case("no-such-experiment")


def test_custom_runner_and_unsupported_rows():
    from harness.converge.study import _case_runner

    inner = _case_runner(resolve_case({**FREE_SWING, "duration": 0.1}))

    def run(engine, **kw):
        if engine == "lacking":
            raise UnsupportedFeatureError("engine 'lacking' does not support this plant")
        return inner(engine, **kw)

    result = converge(run, engines=["reference", "lacking"], dt=1e-3, levels=2, plant="pendulum3")
    assert result.row("reference").status == "ok"
    lacking = result.row("lacking")
    assert lacking.status == "unsupported" and "lacking" in lacking.message and np.isnan(lacking.errors).all()
    assert result.case.kind == "custom runner" and len(result.pairs()) == 0


def test_constrained_reference_euler_is_first_order():
    # the discrete constrained rule (KKT + semi-implicit Euler, no stabilisation) against DOP853 on the fourbar
    result = converge(
        {"plant": "fourbar", "qd0": [1.0, 0.0, 0.0], "duration": 0.3}, engines=["reference"], dt=1e-3, levels=3
    )
    row = result.row("reference")
    assert abs(row.order - 1) < EULER_ORDER_TOL, row.summary()
    assert row.residual < EULER_RESIDUAL, row.summary()
