"""Make ``recorded_pendulum3.csv``: a 500 Hz "robot log" with sensor noise, from a real simulated run.

The case: pendulum3 under computed torque (kp = 100 1/s^2, kd = 20 1/s) tracking a smooth reference for 2 s, run on
MuJoCo at 1 kHz (physics and control). The log keeps every other tick (500 Hz: t = 0, 0.002, ... s) and adds
Gaussian sensor noise as a robot's encoders and torque sensors would: positions +- NOISE_Q rad, velocities +-
NOISE_QD rad/s, applied torques +- NOISE_TAU N m (seeded, so the file is reproducible). Columns: ``t`` (s),
``joint1..3`` (rad), ``joint1_qd..`` (rad/s), ``joint1_tau..`` (N m); the last tick (no torque applied after it) is
left out.

Run it from the repository root: ``.venv/bin/python examples/data/make_recorded_log.py``. The test
tests/sim/test_recorded.py runs the same case (:func:`simulated_run`) on another engine at 1 kHz and compares it
against the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PLANT = "pendulum3"
#: Engine that made the log; the test compares another engine against it.
LOG_ENGINE = "mujoco"
CONTROL_DT = 1e-3  # s: the simulated run's rate (1 kHz)
LOG_EVERY = 2  # ticks per log row: 500 Hz
DURATION = 2.0  # s
NOISE_Q = 1e-4  # rad, standard deviation
NOISE_QD = 5e-3  # rad/s
NOISE_TAU = 1e-2  # N m
SEED = 23
LOG = Path(__file__).with_name("recorded_pendulum3.csv")


def reference(t: float):
    """q_ref(t), q'_ref(t), q''_ref(t), each (3,) in rad, rad/s, rad/s^2: three sines of 0.3..0.5 rad."""
    amplitude = np.array([0.5, 0.3, 0.2])
    omega = np.array([2.0, 3.0, 1.0])
    phase = np.array([0.0, 0.0, np.pi / 2])
    angle = omega * t + phase
    return (
        amplitude * np.sin(angle) - amplitude * np.sin(phase),
        amplitude * omega * np.cos(angle),
        -amplitude * omega**2 * np.sin(angle),
    )


def simulated_run(engine: str):
    """The case of the log on ``engine`` at 1 kHz: a :class:`harness.Trajectory` of 2001 ticks."""
    import controllers
    import harness
    import plants

    return harness.simulate(
        plants.get(PLANT),
        engine,
        controllers.ComputedTorque(kp=100.0, kd=20.0),
        q_ref=reference,
        duration=DURATION,
        control_dt=CONTROL_DT,
    )


def make_log(path: Path = LOG) -> Path:
    """Write the 500 Hz noisy log of the run on :data:`LOG_ENGINE` to ``path``."""
    import pandas as pd

    run = simulated_run(LOG_ENGINE)
    rows = slice(0, len(run.t) - 1, LOG_EVERY)  # the last tick has no applied torque
    rng = np.random.default_rng(SEED)
    columns = {"t": np.round(run.t[rows], 9)}
    for quantity, suffix, noise in (("q", "", NOISE_Q), ("qd", "_qd", NOISE_QD), ("tau", "_tau", NOISE_TAU)):
        values = getattr(run, quantity)[rows]
        noisy = values + rng.normal(0.0, noise, values.shape)
        for j, joint in enumerate(run.joints):
            columns[f"{joint}{suffix}"] = noisy[:, j]
    pd.DataFrame(columns).to_csv(path, index=False, float_format="%.7g")
    return path


if __name__ == "__main__":
    print(f"wrote {make_log()}")
