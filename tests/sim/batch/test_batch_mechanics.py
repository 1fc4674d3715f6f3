"""Mechanics of the batched loop on MuJoCo (the fastest engine; the cross-engine identity is
test_batch_engines.py): a case's noise does not depend on its batch, cases of different lengths, decimated logs,
the engine template's batch rules and the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from batch_helpers import assert_same_run

import controllers
import harness
import plants
from harness.engines import BatchStepper, make_engine
from harness.sim.batch import NOISE_CHUNK_TICKS, BatchCase, simulate_batch
from harness.sim.loop import LoopError

pytestmark = pytest.mark.engines

PLANT = plants.get("pendulum3")
TARGET = np.array([0.5, 0.0, 0.0])


def _model_free(fraction: float = 0.5, **params):
    return controllers.ModelFree(gamma=fraction * controllers.gamma_bound(PLANT, 1e-3), kp=25.0, kd=10.0, **params)


def test_one_draw_of_k_rows_is_k_draws_of_one_row():
    """The fact the batched sensor relies on: numpy's Generator fills a (K, n) normal draw from the same stream,
    in the same order, as K draws of n."""
    one, other = np.random.default_rng(11), np.random.default_rng(11)
    rows = np.array([one.normal(0.0, 1.0, 3) for _ in range(2 * NOISE_CHUNK_TICKS + 5)])
    chunks = np.concatenate([other.normal(0.0, 1.0, (NOISE_CHUNK_TICKS, 3)) for _ in range(3)])
    assert np.array_equal(rows, chunks[: len(rows)])


def test_a_cases_noise_does_not_depend_on_its_batch():
    duration = (NOISE_CHUNK_TICKS + 100) * 1e-3  # past a chunk of pre-drawn noise
    noisy = {"noise_std": 1e-4, "seed": 5, "quantization": 1e-6}
    alone = simulate_batch(
        PLANT, "mujoco", [BatchCase(_model_free(estimator="kalman"), TARGET, **noisy)], duration=duration
    )[0]
    mates = [BatchCase(_model_free(estimator="kalman"), TARGET, noise_std=1e-4, seed=seed) for seed in (1, 2)]
    together = simulate_batch(
        PLANT,
        "mujoco",
        [
            mates[0],
            BatchCase(_model_free(estimator="kalman"), TARGET, **noisy),
            mates[1],
            BatchCase(controllers.ZeroTorque(), TARGET),
        ],
        duration=duration,
    )[1]
    single = harness.simulate(
        PLANT, "mujoco", _model_free(estimator="kalman"), q_ref=TARGET, duration=duration, **noisy
    )
    assert_same_run(single, alone)
    assert_same_run(single, together)


def test_cases_of_different_lengths_stop_alone():
    durations = [0.05, 0.2, 0.12]
    batched = simulate_batch(PLANT, "mujoco", [BatchCase(_model_free(), TARGET, duration=d) for d in durations])
    for duration, trajectory in zip(durations, batched):
        assert_same_run(harness.simulate(PLANT, "mujoco", _model_free(), q_ref=TARGET, duration=duration), trajectory)
        assert trajectory.settings["loop"]["duration"] == pytest.approx(duration)


@pytest.mark.filterwarnings("ignore::controllers.GammaWarning")
def test_decimated_logs_keep_every_nth_tick_and_the_last():
    every = 7
    full = harness.simulate(PLANT, "mujoco", _model_free(), q_ref=TARGET, duration=0.1, torque_limits="plant")
    diverging = harness.simulate(PLANT, "mujoco", _model_free(4.0), q_ref=TARGET, duration=0.1)
    assert diverging.status == "diverged" and (len(diverging.t) - 1) % every  # its last tick is not a 7th
    kept, stopped = simulate_batch(
        PLANT,
        "mujoco",
        [BatchCase(_model_free(), TARGET, torque_limits="plant"), BatchCase(_model_free(4.0), TARGET)],
        duration=0.1,
        log_every=every,
    )
    for whole, decimated in ((full, kept), (diverging, stopped)):
        ticks = list(range(0, len(whole.t), every))
        ticks += [len(whole.t) - 1] if ticks[-1] != len(whole.t) - 1 else []
        for name in ("t", "q", "qd", "q_ref", "tau_cmd", "tau"):
            assert np.array_equal(getattr(decimated, name), getattr(whole, name)[ticks], equal_nan=True), name
        assert (decimated.status, decimated.status_time, decimated.message) == (
            whole.status,
            whole.status_time,
            whole.message,
        )
        assert decimated.settings["loop"]["log_every"] == every
    assert len(kept.t) == 101 // every + 2 and kept.t[-1] == full.t[-1]


def test_bad_batches_are_refused_before_anything_runs():
    controller = _model_free()
    with pytest.raises(LoopError, match="the same controller instance appears in two cases"):
        simulate_batch(PLANT, "mujoco", [BatchCase(controller, TARGET), BatchCase(controller, TARGET)], duration=0.1)
    with pytest.raises(LoopError, match="log_every = 0"):
        simulate_batch(PLANT, "mujoco", [BatchCase(_model_free(), TARGET)], duration=0.1, log_every=0)
    with pytest.raises(LoopError, match="duration"):
        simulate_batch(PLANT, "mujoco", [BatchCase(_model_free(), TARGET)])
    with pytest.raises(LoopError, match=r"q_ref has shape \(2,\); the plant has 3 joints"):
        simulate_batch(
            PLANT, "mujoco", [BatchCase(_model_free(), TARGET), BatchCase(_model_free(), [0.1, 0.2])], duration=0.1
        )
    with pytest.raises(LoopError, match="at least one case"):
        simulate_batch(PLANT, "mujoco", [], duration=0.1)


def test_a_raising_controller_ends_its_batch():
    class Raises(controllers.PD):
        def compute(self, measurement):
            if measurement.t >= 0.01:
                raise RuntimeError("raises on cue")
            return super().compute(measurement)

    with pytest.raises(RuntimeError, match="raises on cue"):
        simulate_batch(
            PLANT, "mujoco", [BatchCase(_model_free(), TARGET), BatchCase(Raises(kp=1.0, kd=1.0), TARGET)], duration=0.1
        )


@pytest.mark.parametrize("stepper", ["engine's own", "hooks"])
def test_batch_steppers_keep_the_rules_of_step(stepper):
    """Row by row the failures step() raises, with its messages; the other rows step on; shapes checked."""
    n = PLANT.n
    engines = [make_engine("mujoco", PLANT) for _ in range(4)]
    alone = [make_engine("mujoco", PLANT) for _ in range(4)]
    batch = type(engines[0]).batch_stepper(engines) if stepper == "engine's own" else BatchStepper(engines)
    tau = np.array([[0.1, 0.0, 0.0], [math.nan, 0.0, 0.0], [1e30, 0.0, 0.0], [0.0, 0.2, 0.0]])
    q, qd, failures = batch.step(np.arange(4), tau, 2)
    for row in range(4):
        try:
            alone[row].step(tau[row], 2)
        except harness.PhysicsError as exc:
            assert str(failures[row]) == str(exc)
        else:
            assert row not in failures
            assert np.array_equal(q[row], alone[row].get_state()[0]) and np.array_equal(qd[row], alone[row].data.qvel)
    assert sorted(failures) == [1, 2]
    q, qd, failures = batch.step(np.array([0, 3]), tau[[0, 3]], 1)  # the rows still running
    alone[0].step(tau[0], 1)
    assert not failures and np.array_equal(q[0], alone[0].get_state()[0])
    with pytest.raises(ValueError, match=r"tau has shape \(2, 3\); expected \(1, 3\)"):
        batch.step(np.array([0]), np.zeros((2, n)), 1)
    with pytest.raises(ValueError, match="n_steps = 0"):
        batch.step(np.array([0]), np.zeros((1, n)), 0)
    batch.close()
    assert np.array_equal(engines[0].get_state()[0], alone[0].get_state()[0])  # each engine holds its state again
    for engine in engines + alone:
        engine.close()
