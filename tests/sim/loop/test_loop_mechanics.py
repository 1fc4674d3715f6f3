"""Loop mechanics of ``harness.simulate``: time steps, torque hold, limits, input checks, results.

Fast: pendulum1 / pendulum3 and runs of at most 0.3 s. Each test runs on every registered engine.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import harness
import harness.sim.loop
import plants
from controllers import PD
from harness.sim.loop import LoopError, control_substeps

pytestmark = pytest.mark.engines

ENGINES = harness.engine_names()

#: a step that makes a stiff PD saturate every joint of pendulum3 for the first few ticks (rad)
STEP = (0.3, -0.2, 0.1)
FRAME_COLUMNS = {"plant", "engine", "t", "joint", "q", "qd", "q_ref", "error", "tau_cmd", "tau"}


class _SpyEngine:
    """Wraps a real engine and records every ``step(tau, n_steps)`` call (copies of tau)."""

    def __init__(self, inner, calls: list):
        self._inner = inner
        self._calls = calls

    def step(self, tau, n_steps: int = 1):
        self._calls.append((np.array(tau, dtype=float), int(n_steps)))
        return self._inner.step(tau, n_steps)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def _reference_steps(plant, q, qd, tau, dt, steps):
    ref = plant.reference()
    for _ in range(steps):
        q, qd = ref.step_euler(q, qd, tau, dt)
    return np.asarray(q), np.asarray(qd)


# --- time steps ---------------------------------------------------------------------------------------


def test_control_substeps_whole_multiples():
    assert control_substeps(1e-3, 1e-3) == 1
    assert control_substeps(1e-3, 5e-3) == 5
    assert control_substeps(1e-4, 1e-3) == 10  # 1e-3 / 1e-4 is 9.999999999999998 in floating point


@pytest.mark.parametrize("engine", ENGINES, ids=str)
@pytest.mark.parametrize("control_dt", [2.5e-3, 1.5e-3, 0.5e-3], ids=lambda v: f"control_dt={v:g}")
def test_control_dt_not_a_multiple_of_dt_raises(engine, control_dt):
    with pytest.raises(LoopError) as info:
        harness.simulate(
            "pendulum1", engine, PD(kp=10.0, kd=1.0), q_ref=[0.1], duration=0.01, dt=1e-3, control_dt=control_dt
        )
    message = str(info.value)
    assert "\n" not in message, message
    assert f"control_dt = {control_dt}" in message and "dt = 0.001" in message, message


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_control_period_holds_the_torque_for_its_substeps(engine, monkeypatch, ltol):
    """control_dt = 5 dt: the engine is stepped 5 times per tick with the tick's torque, and the state at
    the next tick is what 5 semi-implicit Euler steps of the reference dynamics give with that torque."""
    plant = plants.get("pendulum3")
    calls: list = []
    real_make_engine = harness.sim.loop.make_engine
    monkeypatch.setattr(harness.sim.loop, "make_engine", lambda *a, **k: _SpyEngine(real_make_engine(*a, **k), calls))
    dt, control_dt = 1e-3, 5e-3
    tr = harness.simulate(plant, engine, PD(kp=20.0, kd=2.0), q_ref=STEP, duration=0.2, dt=dt, control_dt=control_dt)

    ticks = len(tr.t) - 1
    assert ticks == 40 and np.allclose(np.diff(tr.t), control_dt, rtol=0, atol=1e-15)
    assert tr.settings["loop"]["substeps"] == 5
    assert len(calls) == ticks
    for k, (tau, n_steps) in enumerate(calls):
        assert n_steps == 5
        assert np.array_equal(tau, tr.tau[k]), f"tick {k}: the engine got {tau}, the log says {tr.tau[k]}"

    held = one_step = 0.0
    for k in range(ticks):
        q5, qd5 = _reference_steps(plant, tr.q[k], tr.qd[k], tr.tau[k], dt, 5)
        held = max(held, np.abs(q5 - tr.q[k + 1]).max(), np.abs(qd5 - tr.qd[k + 1]).max())
        # the torque applied for one step only, then nothing: what a loop that drops the hold would do
        q1, qd1 = _reference_steps(plant, tr.q[k], tr.qd[k], tr.tau[k], dt, 1)
        q1, qd1 = _reference_steps(plant, q1, qd1, np.zeros(plant.n), dt, 4)
        one_step = max(one_step, np.abs(qd1 - tr.qd[k + 1]).max())
    assert held <= ltol.SUBSTEP_REFERENCE, f"{engine}: 5 held steps vs reference {held:.3g} rad"
    assert one_step > 1e3 * ltol.SUBSTEP_REFERENCE, f"the check cannot tell a held torque from a pulse ({one_step:.3g})"


# --- torque limits ------------------------------------------------------------------------------------


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_torque_limits_clip_tau_but_not_tau_cmd(engine, ltol):
    plant = plants.get("pendulum3")
    limits = np.array([2.0, 1.0, 0.5])  # N m
    tr = harness.simulate(plant, engine, PD(kp=200.0, kd=20.0), q_ref=STEP, duration=0.1, torque_limits=limits)
    cmd, tau = tr.tau_cmd[:-1], tr.tau[:-1]
    assert np.all(np.isnan(tr.tau[-1])) and np.all(np.isnan(tr.tau_cmd[-1]))
    assert np.any(np.abs(cmd) > limits, axis=0).all(), "every joint should saturate at some tick"
    assert np.array_equal(tau, np.clip(cmd, -limits, limits))
    assert np.all(np.abs(tau) <= limits)
    assert tr.settings["loop"]["torque_limits"] == limits.tolist()

    # the engine received the clipped torque, not the command
    ref = plant.reference()
    applied = missed = 0.0
    for k in range(len(tau)):
        _, qd_tau = ref.step_euler(tr.q[k], tr.qd[k], tau[k], 1e-3)
        applied = max(applied, np.abs(qd_tau - tr.qd[k + 1]).max())
        if np.any(np.abs(cmd[k]) > limits):
            _, qd_cmd = ref.step_euler(tr.q[k], tr.qd[k], cmd[k], 1e-3)
            missed = max(missed, np.abs(qd_cmd - tr.qd[k + 1]).max())
    assert applied <= ltol.ONE_STEP_REFERENCE, f"{engine}: one step with the clipped torque vs reference {applied:.3g}"
    assert missed > 1e3 * ltol.ONE_STEP_REFERENCE


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_plant_torque_limits(engine):
    plant = plants.get("pendulum3")
    limits = np.array(plant.torque_limits)
    tr = harness.simulate(plant, engine, PD(kp=400.0, kd=40.0), q_ref=STEP, duration=0.05, torque_limits="plant")
    assert tr.settings["loop"]["torque_limits"] == list(plant.torque_limits) == [8.0, 4.0, 1.5]
    tau, cmd = tr.tau[:-1], tr.tau_cmd[:-1]
    assert np.array_equal(tau, np.clip(cmd, -limits, limits))
    assert np.any(np.abs(cmd) > limits)
    # the saturated joints sit exactly at their limit
    peak = np.abs(tau).max(axis=0)
    saturated = np.abs(cmd).max(axis=0) > limits
    assert np.array_equal(peak[saturated], limits[saturated])


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_plant_torque_limits_without_limits_raise(engine):
    plant = plants.get("pendulum3").with_(torque_limits=None)
    with pytest.raises(LoopError, match="no torque limits"):
        harness.simulate(plant, engine, PD(kp=10.0, kd=1.0), q_ref=STEP, duration=0.01, torque_limits="plant")


# --- input checks -------------------------------------------------------------------------------------

BAD_INPUTS = {
    "q0-nan": ({"q0": [np.nan]}, "q0"),
    "qd0-inf": ({"qd0": [np.inf]}, "qd0"),
    "q0-shape": ({"q0": [0.0, 0.0]}, "q0"),
    "q_ref-shape": ({"q_ref": [0.1, 0.2]}, "q_ref"),
    "q_ref-nan": ({"q_ref": [np.nan]}, "q_ref"),
    "q_ref-callable-shape": ({"q_ref": lambda t: np.zeros(3)}, "q_ref"),
    "noise-negative": ({"noise_std": -1e-4}, "noise_std"),
    "noise-nan": ({"noise_std": np.nan}, "noise_std"),
    "quantization-negative": ({"quantization": -1e-3}, "quantization"),
    "torque_limits-zero": ({"torque_limits": [0.0]}, "torque_limits"),
    "torque_limits-name": ({"torque_limits": "urdf"}, "torque_limits"),
    "duration-zero": ({"duration": 0.0}, "duration"),
    "dt-negative": ({"dt": -1e-3}, "dt"),
}


@pytest.mark.parametrize("engine", ENGINES, ids=str)
@pytest.mark.parametrize("case", sorted(BAD_INPUTS), ids=str)
def test_bad_inputs_raise_loop_error(engine, case):
    changes, named = BAD_INPUTS[case]
    kwargs = {"q_ref": [0.1], "duration": 0.01, **changes}
    with pytest.raises(LoopError) as info:
        harness.simulate("pendulum1", engine, PD(kp=10.0, kd=1.0), **kwargs)
    message = str(info.value)
    assert named in message and "\n" not in message, message


# --- results ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_to_frame_is_long_format(engine):
    plant = plants.get("pendulum3")
    tr = harness.simulate(plant, engine, PD(kp=10.0, kd=1.0), q_ref=STEP, duration=0.02, torque_limits="plant")
    frame = tr.to_frame()
    ticks, n = tr.q.shape
    assert (ticks, n) == (21, 3)
    assert set(frame.columns) == FRAME_COLUMNS
    assert len(frame) == ticks * n
    assert not frame.duplicated(["t", "joint"]).any()
    assert set(frame["plant"]) == {"pendulum3"} and set(frame["engine"]) == {engine}
    for j, joint in enumerate(plant.joints):
        rows = frame[frame["joint"] == joint].sort_values("t")
        assert np.array_equal(rows["t"].to_numpy(), tr.t)
        for column, values in (
            ("q", tr.q),
            ("qd", tr.qd),
            ("q_ref", tr.q_ref),
            ("error", tr.q - tr.q_ref),
            ("tau_cmd", tr.tau_cmd),
            ("tau", tr.tau),
        ):
            np.testing.assert_array_equal(rows[column].to_numpy(), values[:, j], err_msg=f"{column} of {joint}")


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_settings_and_provenance(engine):
    plant = plants.get("pendulum1")
    tr = harness.simulate(
        plant,
        engine,
        PD(kp=10.0, kd=1.0),
        q_ref=[0.1],
        duration=0.01,
        dt=5e-4,
        control_dt=1e-3,
        seed=42,
        noise_std=1e-5,
    )
    record = tr.settings["engine"]
    assert record["engine"] == engine
    assert isinstance(record["version"], str) and record["version"]
    with harness.make_engine(engine, plant) as probe:
        assert record["version"] == probe.version()
    assert isinstance(record["neutralised_defaults"], list) and record["neutralised_defaults"]
    assert all(isinstance(item, str) and item for item in record["neutralised_defaults"])
    assert record["settings"]["dt"] == 5e-4
    loop = tr.settings["loop"]
    assert loop["dt"] == 5e-4 and loop["control_dt"] == 1e-3 and loop["substeps"] == 2
    assert loop["seed"] == 42 and loop["noise_std"] == [1e-5]
    assert tr.settings["controller"] == PD(kp=10.0, kd=1.0).describe()
    assert tr.settings["plant"]["name"] == "pendulum1"
    assert "revision" in tr.provenance["git"] and "dirty" in tr.provenance["git"]
    assert set(tr.provenance["packages"]) >= {"mujoco", "pybullet", "dartpy", "pin", "numpy"}
    json.dumps({"settings": tr.settings, "provenance": tr.provenance})  # JSON-friendly throughout


#: Inputs of the wrong shape that ``simulate`` refuses with a LoopError naming the input (they once
#: raised numpy's broadcast ValueError, which named neither the input nor the plant's joint count).
BAD_SHAPES = {
    "torque_limits-shape": ({"torque_limits": [1.0, 2.0]}, "torque_limits"),
    "noise_std-shape": ({"noise_std": [1e-4, 1e-4]}, "noise_std"),
    "qd_ref-shape": ({"q_ref": lambda t: (np.zeros(3), np.zeros(2), np.zeros(3))}, "q_ref"),
}


@pytest.mark.parametrize("engine", ENGINES[:1], ids=str)
@pytest.mark.parametrize("case", sorted(BAD_SHAPES), ids=str)
def test_wrong_shapes_raise_loop_error(engine, case):
    changes, named = BAD_SHAPES[case]
    kwargs = {"q_ref": [0.1, 0.0, 0.0], "duration": 0.01, **changes}
    with pytest.raises(LoopError, match=named):
        harness.simulate("pendulum3", engine, PD(kp=10.0, kd=1.0), **kwargs)


def test_a_start_away_from_the_plant_q0_primes_the_estimator():
    """simulate(q0=...) gave the controller's estimator plant.q0 as the history before the first sample: a
    finite-difference estimator read the gap as a velocity and the model-free law kicked (-2.2e3 N m measured)."""
    import controllers

    plant = plants.get("pendulum3")
    gamma = 5.0
    trajectory = harness.simulate(
        plant,
        "mujoco",
        controllers.ModelFree(gamma=gamma, kp=25.0, kd=10.0),
        q_ref=[0.2, 0.1, 0.0],
        q0=[0.3, 0.0, 0.0],
        duration=2e-3,
    )
    expected = -1e-3 * gamma * 25.0 * (np.array([0.3, 0.0, 0.0]) - np.array([0.2, 0.1, 0.0]))  # at rest: no kick
    assert np.allclose(trajectory.tau[0], expected, rtol=0, atol=1e-12)
