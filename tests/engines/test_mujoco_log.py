"""MuJoCo's warnings go through the harness (the logger ``harness.engines.mujoco_engine``), never into a
MUJOCO_LOG.TXT in the user's working folder; the diverging case is still reported as such."""

from __future__ import annotations

import logging

import pytest

import controllers
import harness
from harness.sim.batch import BatchCase

pytestmark = pytest.mark.engines


def _runaway() -> controllers.ModelFree:
    return controllers.ModelFree(gamma=1e6, kp=25.0, kd=10.0)  # far above the stability bound: NaN within a tick


def test_a_mujoco_warning_leaves_no_log_file_in_the_working_folder(tmp_path, monkeypatch, caplog):
    pytest.importorskip("mujoco")
    monkeypatch.chdir(tmp_path)
    # the runaway gain is on purpose: its GammaWarning (twice, the case alone and in the batch) says so
    with (
        caplog.at_level(logging.WARNING, logger="harness.engines.mujoco_engine"),
        pytest.warns(controllers.GammaWarning),
    ):
        alone = harness.simulate("pendulum3", "mujoco", _runaway(), q_ref=[0.5, 0.0, 0.0], duration=0.1)
        batch = harness.simulate_batch(
            "pendulum3",
            "mujoco",
            [BatchCase(_runaway(), [0.5, 0.0, 0.0]), BatchCase(controllers.PD(kp=5.0, kd=1.0), [0.5, 0.0, 0.0])],
            duration=0.1,
        )
    assert alone.status == "diverged" and "mjWARN_BADQACC" in alone.message
    assert [t.status for t in batch] == ["diverged", "ok"]
    assert list(tmp_path.iterdir()) == []  # MuJoCo's own handler appended to ./MUJOCO_LOG.TXT
    routed = [r.getMessage() for r in caplog.records if r.name == "harness.engines.mujoco_engine"]
    assert len(routed) >= 2 and all(m.startswith("MuJoCo: Nan, Inf or huge value in QACC") for m in routed)
