"""The paper's claims for the model-free controller (sections IV and VI), checked on every engine.

Scenario (the paper's Fig. 1, in discrete time): pendulum3 from rest at q = 0, a 0.5 rad step of joint 1,
kp = 25 1/s^2, kd = 10 1/s, 5 s, dt = control_dt = 1 ms, the position-only finite-difference estimator
unless stated. gamma is given as a fraction of ``gamma_bound(pendulum3, 1 ms)`` = 14.63, the discrete-time
stability bound 2 / (dt lambda_max(M^-1)) at q0.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
import plants
from controllers import ComputedTorque, GammaWarning, ModelFree, gamma_bound
from harness.verdict.metrics import case_metrics

pytestmark = pytest.mark.engines

ENGINES = harness.engine_names()

DT = 1e-3  # s
DURATION = 5.0  # s
STEP = (0.5, 0.0, 0.0)  # rad
KP, KD = 25.0, 10.0
FRACTIONS = (0.1, 0.25, 0.5, 0.75)  # of gamma_bound, claim (b)
CONVERGED = 0.75  # fraction for claims (a), (d), (e)
#: a fraction where the torque-limited claim (d) fails: gamma = 5.85, near the brief's "gamma = 6"
UNFAVOURABLE = 0.4
LIMITS = {"unlimited": None, "plant-limits": "plant"}
NOISE_LEVELS = (1e-5, 1e-4, 1e-3)  # rad
NOISE_SEED = 1
TAIL = 1.0  # s: final errors under noise are the mean |error| over the last second


def _bound() -> float:
    return gamma_bound(plants.get("pendulum3"), DT)


def _model_free(fraction: float, estimator="finite_difference") -> ModelFree:
    return ModelFree(gamma=fraction * _bound(), kp=KP, kd=KD, estimator=estimator)


def _run(runs, engine, controller, **kwargs):
    tr = runs(engine, controller, q_ref=STEP, duration=DURATION, dt=DT, **kwargs)
    assert tr.ok, f"{engine}: {tr.message}"
    return tr


def _tail_error(tr) -> float:
    """Mean |q - q_ref| over the last TAIL seconds and all joints, rad."""
    k = int(round(TAIL / DT))
    return float(np.mean(np.abs(tr.error[-k:])))


def test_gamma_bound_of_the_scenario():
    # documented in controllers.model_free.gamma_bound; the fractions below are relative to it
    assert _bound() == pytest.approx(14.629, abs=1e-3)


# --- (a) convergence below the bound -----------------------------------------------------------------


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_a_model_free_converges_below_the_bound(engine, runs, ltol):
    tr = _run(runs, engine, _model_free(CONVERGED))
    final = case_metrics(tr)["final_error"]
    assert final < ltol.CONVERGED_FINAL_ERROR, f"{engine}: final error {final:.3g} rad"


# --- (b) larger gamma, lower error, up to the bound ---------------------------------------------------


@pytest.mark.parametrize("limits", list(LIMITS), ids=str)
@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_b_iae_decreases_as_gamma_grows(engine, limits, runs):
    iae = [case_metrics(_run(runs, engine, _model_free(f), torque_limits=LIMITS[limits]))["iae"] for f in FRACTIONS]
    assert all(a > b for a, b in zip(iae, iae[1:])), f"{engine} {limits}: IAE over {FRACTIONS} of the bound: {iae}"


# --- (c) divergence above the bound, reported not raised ----------------------------------------------


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_c_model_free_diverges_above_the_bound(engine):
    with pytest.warns(GammaWarning, match="stability bound"):
        tr = harness.simulate("pendulum3", engine, _model_free(3.0), q_ref=STEP, duration=DURATION, dt=DT)
    assert tr.status == "diverged"
    assert tr.status_time is not None and 0.0 < tr.status_time < DURATION
    assert tr.message
    # the rows recorded before the divergence are kept and finite
    assert len(tr.t) >= 2 and tr.t[-1] <= tr.status_time
    assert np.all(np.isfinite(tr.q))


# --- (d) torque limits: model-free beats computed torque (at this gamma) -------------------------------


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_d_model_free_beats_computed_torque_under_torque_limits(engine, runs):
    mf = case_metrics(_run(runs, engine, _model_free(CONVERGED), torque_limits="plant"))["iae"]
    ct = case_metrics(_run(runs, engine, ComputedTorque(kp=KP, kd=KD), torque_limits="plant"))["iae"]
    assert mf < ct, f"{engine}: IAE model-free {mf:.4g} vs computed torque {ct:.4g} rad s"


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_d_computed_torque_is_best_without_limits(engine, runs):
    ct = case_metrics(_run(runs, engine, ComputedTorque(kp=KP, kd=KD)))["iae"]
    for f in FRACTIONS:
        mf = case_metrics(_run(runs, engine, _model_free(f)))["iae"]
        assert ct < mf, f"{engine}: unlimited, IAE computed torque {ct:.4g} vs model-free at {f} bound {mf:.4g}"


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_d_does_not_hold_for_every_gamma(engine, runs):
    """Characterisation, not a claim: at 0.4 of the bound the limited model-free loop oscillates (final
    error 9e-2 rad) and loses to computed torque; claim (d) is a statement about a well-chosen gamma."""
    mf = case_metrics(_run(runs, engine, _model_free(UNFAVOURABLE), torque_limits="plant"))["iae"]
    ct = case_metrics(_run(runs, engine, ComputedTorque(kp=KP, kd=KD), torque_limits="plant"))["iae"]
    assert mf > ct, f"{engine}: IAE model-free at {UNFAVOURABLE} bound {mf:.4g} vs computed torque {ct:.4g}"


# --- (e) noise: bounded error that grows with the noise; smoothing helps where it can -------------------


@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_e_error_under_noise_is_bounded_and_grows_with_noise(engine, runs, ltol):
    clean = _tail_error(_run(runs, engine, _model_free(CONVERGED)))
    tails = [
        _tail_error(_run(runs, engine, _model_free(CONVERGED), noise_std=s, seed=NOISE_SEED)) for s in NOISE_LEVELS
    ]
    levels = [clean, *tails]
    assert all(a < b for a, b in zip(levels, levels[1:])), (
        f"{engine}: tail error over noise (0, {NOISE_LEVELS}): {levels}"
    )
    for s, tail in zip(NOISE_LEVELS, tails):
        assert tail - clean <= ltol.NOISE_TAIL_GAIN * s, (
            f"{engine}: noise {s:g} rad raised the tail error by {tail - clean:.3g} rad"
        )


SMOOTHERS_CT = {
    "savgol-31-2": {"name": "savgol", "window": 31, "order": 2},
    "kalman-1e4": {"name": "kalman", "jerk_psd": 1e4, "noise_std": 1e-3},
}
#: Smoothers that keep model-free stable at MF_SMOOTHING_FRACTION: a lagging estimator lowers the usable gamma
#: far below the bound (controllers.model_free; kalman(1e7) and savgol(7, 2) still settle at 0.5 of the bound
#: without noise but not at 0.75; levant(L = 1000) diverges under noise at every fraction tried, 0.1 to 0.75).
SMOOTHERS_MF = {
    "savgol-7-2": {"name": "savgol", "window": 7, "order": 2},
    "kalman-1e7": {"name": "kalman", "jerk_psd": 1e7},
}
MF_SMOOTHING_FRACTION = 0.2
SMOOTHING_NOISE = 1e-3  # rad


@pytest.mark.parametrize("smoother", list(SMOOTHERS_CT), ids=str)
@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_e_smoothing_beats_finite_differences_in_computed_torque(engine, smoother, runs, ltol):
    """Computed torque feeds q'_hat into kd and into C(q, q'_hat) q'_hat: finite-difference velocity noise
    (1.4 rad/s at 1e-3 rad) drives the arm 0.4 rad off the target; a smoother removes nearly all of it."""
    noise = {"noise_std": SMOOTHING_NOISE, "seed": NOISE_SEED}
    raw = _tail_error(_run(runs, engine, ComputedTorque(kp=KP, kd=KD, estimator="finite_difference"), **noise))
    smooth = _tail_error(_run(runs, engine, ComputedTorque(kp=KP, kd=KD, estimator=SMOOTHERS_CT[smoother]), **noise))
    assert raw > ltol.SMOOTHING_GAIN_CT * smooth, f"{engine}: tail error FD {raw:.3g} vs {smoother} {smooth:.3g} rad"


@pytest.mark.parametrize("smoother", list(SMOOTHERS_MF), ids=str)
@pytest.mark.parametrize("engine", ENGINES, ids=str)
def test_e_smoothing_in_model_free_cuts_torque_noise_not_position_noise(engine, smoother, runs, ltol):
    """At 0.2 of the bound, under 1e-3 rad noise: a smoother cuts the noise in the commanded torque several
    times, but the position jitter it causes is about the noise itself (the gamma loop passes q noise at
    gain ~ gamma dt lambda(M^-1)) with any estimator, so smoothing does not lower the position error."""

    def noise_effect(estimator):
        clean = _run(runs, engine, _model_free(MF_SMOOTHING_FRACTION, estimator))
        noisy = _run(
            runs, engine, _model_free(MF_SMOOTHING_FRACTION, estimator), noise_std=SMOOTHING_NOISE, seed=NOISE_SEED
        )
        k = int(round(TAIL / DT))
        torque_rms = float(np.sqrt(np.mean((noisy.tau[:-1] - clean.tau[:-1]) ** 2)))
        position = float(np.mean(np.abs(noisy.q[-k:] - clean.q[-k:])))
        return torque_rms, position

    raw_torque, raw_position = noise_effect("finite_difference")
    smooth_torque, smooth_position = noise_effect(SMOOTHERS_MF[smoother])
    assert raw_torque > ltol.SMOOTHING_GAIN_MF_TORQUE * smooth_torque, (
        f"{engine}: torque noise FD {raw_torque:.3g} vs {smoother} {smooth_torque:.3g} N m"
    )
    assert smooth_position <= ltol.SMOOTHING_POSITION_RATIO_MAX * raw_position, (
        f"{engine}: position noise FD {raw_position:.3g} vs {smoother} {smooth_position:.3g} rad"
    )
