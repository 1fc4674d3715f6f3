"""The tracking verdict of a case ("tracked" / "not tracking", besides ok / diverged) on synthetic records whose
answer is known: an exponential decay e(t) = 0.1 exp(-t / tau) rad crosses a band b at t = tau ln(0.1 / b)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.run.runner import summary_row
from harness.sim.loop import Trajectory
from harness.spec.cases import CaseSpec, ControllerSpec, ScenarioSpec
from harness.verdict.metrics import Tracking, case_metrics, tracking_label, tracking_metrics, tracking_settling_time

DT = 1e-3


def decay(duration=5.0, tau=0.5, *, status="ok", planned=None, n=2) -> Trajectory:
    t = np.arange(int(round(duration / DT)) + 1) * DT
    error = 0.1 * np.exp(-t / tau)
    q = np.column_stack([error * (j + 1) / n for j in range(n)])
    tau_cols = np.zeros_like(q)
    tau_cols[-1] = np.nan
    settings = {"loop": {"duration": duration if planned is None else planned}}
    return Trajectory(
        plant="synthetic",
        engine="synthetic",
        joints=tuple(f"j{j}" for j in range(n)),
        t=t,
        q=q,
        qd=np.zeros_like(q),
        q_ref=np.zeros_like(q),
        tau_cmd=tau_cols.copy(),
        tau=tau_cols,
        status=status,
        settings=settings,
    )


def test_settling_time_is_when_the_worst_joint_enters_the_band_for_good():
    run = decay(tau=0.5)
    band = 1e-3
    expected = 0.5 * math.log(0.1 / band)  # the worst joint has amplitude 0.1 rad: 2.303 s
    assert tracking_settling_time(run.t, run.q - run.q_ref, band) == pytest.approx(expected, abs=DT)
    assert tracking_settling_time(run.t, run.q - run.q_ref, 1.0) == 0.0  # never outside
    assert math.isnan(tracking_settling_time(run.t, run.q - run.q_ref, 1e-9))  # still outside at the end
    # a 3 Hz oscillation under the same envelope first enters the band at its first zero (1/12 s) and leaves it again
    # at every peak until the envelope crosses the band: it settles within half a period before that crossing
    oscillating = run.q * np.cos(2 * np.pi * 3 * run.t)[:, None]
    assert expected - 1 / 6 <= tracking_settling_time(run.t, oscillating, band) <= expected + DT
    with_nan = run.q.copy()
    with_nan[4000] = np.nan
    assert tracking_settling_time(run.t, with_nan, band) == pytest.approx(4.001, abs=1e-9)


def test_tracked_means_ok_and_settled_by_the_deadline():
    run = decay(tau=0.5)  # settles into 1e-3 rad at 2.30 s
    assert tracking_metrics(run, Tracking(1e-3, 3.0))["tracked"] == 1.0
    assert tracking_metrics(run, Tracking(1e-3, 2.0))["tracked"] == 0.0
    default = tracking_metrics(run)  # 1e-3 rad from 80 % of the 5 s run (4 s) on
    assert default == {
        "tracking_settling_time": pytest.approx(2.303, abs=DT),
        "tracked": 1.0,
        "tracking_band": 1e-3,
        "tracking_deadline": 4.0,
    }
    slow = decay(tau=2.0)  # 9.2 s to settle: a stable run that does not track
    assert tracking_metrics(slow)["tracked"] == 0.0 and math.isnan(tracking_metrics(slow)["tracking_settling_time"])


def test_a_diverged_or_cut_short_run_does_not_track():
    assert tracking_metrics(decay(status="diverged"))["tracked"] == 0.0
    cut = decay(duration=3.0, planned=5.0)  # within the band at its end, but it ran 3 of the planned 5 s
    assert tracking_metrics(cut, Tracking(1e-3, 2.5))["tracked"] == 0.0


def test_bad_tracking_tolerances_are_refused():
    for kwargs in ({"error": 0.0}, {"error": math.inf}, {"error": 1e-3, "time": -1.0}, {"error": True}):
        with pytest.raises(ValueError, match="tracking"):
            Tracking(**kwargs)


def test_case_metrics_are_floats_with_the_verdict():
    metrics = case_metrics(decay(), tracking=Tracking(1e-3, 3.0))
    assert all(isinstance(value, float) for value in metrics.values()), metrics
    assert metrics["tracked"] == 1.0 and metrics["tracking_deadline"] == 3.0


def _record(metrics=None, status="ok"):
    scenario = ScenarioSpec(
        name="s",
        plant="p",
        urdf=None,
        plant_digest="d",
        q0=(0.0,),
        target=(0.1,),
        duration=1.0,
        dt=1e-3,
        control_dt=1e-3,
        tracking_error=1e-4,
    )
    controller = ControllerSpec(
        label="mf",
        type="model_free",
        params={"gamma": [[2.0, 0.1], [0.1, 1.0]]},
        model_knowledge={"u0": "g(q0) from the reference model (Pinocchio)"},
    )
    case = CaseSpec(experiment="e", scenario=scenario, controller=controller, seed=0, engine="mujoco")
    record = {
        "case_id": case.case_id,
        "group_id": case.group_id,
        "spec": case.to_dict(),
        "status": status,
        "message": "",
    }
    if metrics is not None:
        record["metrics"] = metrics
    return record


def test_the_cases_table_says_tracked_or_not_tracking():
    assert summary_row(_record({"tracked": 1.0}))["tracking"] == "tracked"
    assert summary_row(_record({"tracked": 0.0}))["tracking"] == "not tracking"
    crashed = summary_row(_record(status="error"))
    assert crashed["tracking"] == "" and crashed["status"] == "error"
    row = summary_row(_record({"tracked": 1.0}))
    assert row["model_knowledge"] == '{"u0": "g(q0) from the reference model (Pinocchio)"}'
    assert row["params"] == '{"gamma": [[2.0, 0.1], [0.1, 1.0]]}'
    assert [tracking_label(v) for v in (1.0, 0.0, None, math.nan)] == ["tracked", "not tracking", "", ""]
