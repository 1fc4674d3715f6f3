"""Seeded measurement noise: every engine receives the identical noise sequence for the same seed, other
seeds give other sequences, and under identical noise the engines still agree to round-off."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import harness
import plants
from controllers import ModelFree, gamma_bound

pytestmark = pytest.mark.engines

ENGINES = harness.engine_names()
PAIRS = list(itertools.combinations(ENGINES, 2))

NOISE_STD = 1e-4  # rad
SEED = 3
STEP = (0.5, 0.0, 0.0)  # rad, joint 1
#: pendulum3 at rest away from q = 0 under zero gravity and zero torque: q stays bitwise constant on
#: every engine (checked), so the measured q minus the true q is the noise itself, bit for bit.
STATIC_Q0 = (0.3, -0.2, 0.1)


class Recorder:
    """Wraps a controller and records the measured q (n,) of every tick; the true q is in the Trajectory."""

    def __init__(self, inner=None):
        self.inner = inner
        self.name = "recorder" if inner is None else inner.name
        self.measured: list[np.ndarray] = []

    def reset(self, plant, control_dt):
        self.measured = []
        self._n = plant.n
        if self.inner is not None:
            self.inner.reset(plant, control_dt)

    def compute(self, measurement):
        self.measured.append(np.array(measurement.q, dtype=float))
        return np.zeros(self._n) if self.inner is None else self.inner.compute(measurement)

    def describe(self):
        return {"name": self.name, "inner": None if self.inner is None else self.inner.describe()}

    def noise(self, trajectory) -> np.ndarray:
        """Measured minus true q, (K - 1, n) in rad."""
        return np.array(self.measured) - trajectory.q[: len(self.measured)]


def _model_free():
    return ModelFree(
        gamma=0.75 * gamma_bound(plants.get("pendulum3"), 1e-3), kp=25.0, kd=10.0, estimator="finite_difference"
    )


def _static_noise(engine: str, seed: int) -> np.ndarray:
    recorder = Recorder()
    tr = harness.simulate(
        "pendulum3",
        engine,
        recorder,
        q_ref=STATIC_Q0,
        duration=0.5,
        q0=STATIC_Q0,
        noise_std=NOISE_STD,
        seed=seed,
        gravity=(0.0, 0.0, 0.0),
    )
    assert np.all(tr.q == np.array(STATIC_Q0)), f"{engine}: the plant moved; the bitwise noise check needs a static q"
    return recorder.noise(tr)


@pytest.fixture(scope="module")
def static_noise():
    """engine -> the noise sequence (500, 3) it received with seed SEED, at rest."""
    return {engine: _static_noise(engine, SEED) for engine in ENGINES}


@pytest.fixture(scope="module")
def moving():
    """engine -> (Trajectory, recovered noise) of model-free with noise, 5 s."""
    out = {}
    for engine in ENGINES:
        recorder = Recorder(_model_free())
        tr = harness.simulate("pendulum3", engine, recorder, q_ref=STEP, duration=5.0, noise_std=NOISE_STD, seed=SEED)
        out[engine] = (tr, recorder.noise(tr))
    return out


@pytest.mark.parametrize("pair", PAIRS, ids="-".join)
def test_noise_is_bitwise_identical_across_engines(pair, static_noise):
    a, b = pair
    assert static_noise[a].shape == (500, 3)
    assert np.array_equal(static_noise[a], static_noise[b])
    assert 0.5 * NOISE_STD < static_noise[a].std() < 2 * NOISE_STD


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_noise_depends_on_the_seed(engine, static_noise):
    other = _static_noise(engine, SEED + 1)
    again = _static_noise(engine, SEED)
    assert np.array_equal(again, static_noise[engine]), f"{engine}: the same seed gave another sequence"
    assert not np.any(other == static_noise[engine]), f"{engine}: seeds {SEED} and {SEED + 1} share samples"
    assert abs(np.corrcoef(other.ravel(), static_noise[engine].ravel())[0, 1]) < 0.1


@pytest.mark.parametrize("pair", PAIRS, ids="-".join)
def test_noise_identical_while_moving(pair, moving, ltol):
    """Under motion the recovered noise (q + n) - q rounds at the ulp of q, so identical up to that."""
    (ta, na), (tb, nb) = moving[pair[0]], moving[pair[1]]
    assert ta.ok and tb.ok
    assert na.shape == nb.shape == (5000, 3)
    assert np.abs(na - nb).max() <= ltol.NOISE_RECOVERED_ULP


@pytest.mark.parametrize("pair", PAIRS, ids="-".join)
def test_engines_agree_under_identical_noise(pair, moving, ltol):
    (ta, _), (tb, _) = moving[pair[0]], moving[pair[1]]
    deviation = np.abs(ta.q - tb.q).max()
    assert deviation <= ltol.NOISY_AGREEMENT, f"{pair}: {deviation:.3g} rad under identical noise"


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_same_seed_same_run(engine, moving):
    tr, _ = moving[engine]
    again = harness.simulate(
        "pendulum3", engine, _model_free(), q_ref=STEP, duration=1.0, noise_std=NOISE_STD, seed=SEED
    )
    np.testing.assert_array_equal(again.q, tr.q[: len(again.q)])
    other = harness.simulate(
        "pendulum3", engine, _model_free(), q_ref=STEP, duration=1.0, noise_std=NOISE_STD, seed=SEED + 1
    )
    assert not np.array_equal(other.q, again.q)
