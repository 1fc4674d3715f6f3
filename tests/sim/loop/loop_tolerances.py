"""The one table of closed-loop test tolerances. Each value gives what was measured and why the bound sits
where it does.

Measured with mujoco 4.0.1, pybullet 3.2.7, dartpy 6.20.0, pin 4.1.0 on the 2-core test machine;
pendulum3 at dt = control_dt = 1 ms unless stated. Do not widen a value to make a test pass without writing
the new measurement and its reason next to it. Deviations are max |q_a - q_b| over every tick and joint (rad).
"""

# --- loop mechanics -----------------------------------------------------------------------------------
#: One control period of 5 physics steps (control_dt = 5 ms) re-run with Pinocchio's semi-implicit Euler
#: (``plant.reference().step_euler`` 5 times from the recorded state with the recorded torque), max
#: deviation of (q, q') at the next tick (PD kp = 20, kd = 2, 0.2 s). Measured: DART 1.3e-15, MuJoCo
#: 3.6e-15, PyBullet 7.3e-11 (its per-step q'' error of ~1e-11 relative, tests/engines/tolerances.py,
#: over 5 steps). The same check with the torque held for one step only misses by 2 rad/s.
SUBSTEP_REFERENCE = 1e-9
#: One physics step (control_dt = dt) from a recorded state with the recorded, clipped torque, against
#: step_euler (PD kp = 200, kd = 20 under limits (2, 1, 0.5) N m, 0.1 s). Measured: DART 2.2e-16, MuJoCo
#: 1.0e-15, PyBullet 4.0e-12. Stepping with the unclipped command instead misses by 4.8 rad/s.
ONE_STEP_REFERENCE = 1e-9

# --- identical noise ----------------------------------------------------------------------------------
#: Measured q minus true q, recovered from a recording controller, compared across engines while the
#: plant moves (model-free, 0.75 gamma_bound, noise 1e-4 rad): (q + n) - q rounds at the ulp of q
#: (|q| <= 0.6 rad: ulp 1.1e-16), so the recovered sequences agree to 5.6e-17 (measured), not bitwise.
#: Bitwise identity is checked where q itself is bitwise identical (zero gravity, at rest).
NOISE_RECOVERED_ULP = 4.5e-16
#: Pairwise deviation of model-free (finite_difference, 0.75 gamma_bound) under identical 1e-4 rad noise,
#: 5 s. Measured: 1.5e-13 (dart-pybullet and mujoco-pybullet), 6.5e-14 (dart-mujoco): the noise is the
#: same, so only the engines' round-off separates the runs, as without noise (1.5e-13).
NOISY_AGREEMENT = 1e-10

# --- cross-engine agreement of the closed loop -------------------------------------------------------
#: pendulum3, 5 s, 0.5 rad step of joint 1, no noise. Measured pairwise: computed torque 1.1e-12
#: (PyBullet against the others; dart-mujoco 2.5e-16), model-free ideal 1.5e-13, model-free
#: finite_difference 1.5e-13. docs/engines.md: a difference above ~1e-8 rad is a set-up bug.
AGREEMENT_PENDULUM3 = 1e-8
#: Each engine against the engine-free loop (controllers.testing.reference_loop: Pinocchio ABA and
#: semi-implicit Euler) on the same cases. Measured: DART/MuJoCo 1.8e-16 .. 2.3e-16 (computed torque,
#: model-free ideal), 1.2e-14 (model-free finite_difference); PyBullet 1.1e-12 (computed torque), 1.5e-13.
REFERENCE_PENDULUM3 = 1e-8
#: Panda, computed torque (kp = 100, kd = 20), 0.3 rad step of joint 1 from plant.q0, 3 s. Measured
#: pairwise: 2.4e-11 (PyBullet against the others), dart-mujoco 6.3e-17.
AGREEMENT_PANDA = 1e-7

# --- the paper's claims (section VI), pendulum3, kp = 25, kd = 10, 0.5 rad step, 5 s ----------------
#: (a) final |error| (max over joints, last tick) at gamma = 0.75 gamma_bound, finite differences.
#: Measured 9.9e-6 rad on every engine; the brief's threshold.
CONVERGED_FINAL_ERROR = 1e-3
#: (e) mean |error| over the last second (all joints) under noise of std s, minus the noise-free value,
#: at most this many s. Measured (finite_difference, 0.75 gamma_bound, seed 1): 0.23 (1e-5 rad),
#: 0.56 (1e-4), 0.69 (1e-3) on every engine: the loop passes the noise through at gain ~1, it does not
#: amplify it. 1.5 leaves a factor ~2 for other seeds.
NOISE_TAIL_GAIN = 1.5
#: (e) computed torque (kp = 25, kd = 10), 1e-3 rad noise: mean |error| over the last second with
#: finite differences over the same with a smoothing estimator must exceed this. Measured: 0.407 rad
#: (FD; velocity noise 1.4 rad/s rectified by C(q, q') q' pushes the arm off the target) vs 2.1e-4
#: (savgol(31, 2), ratio 1.9e3) and 1.8e-4 (kalman(1e4, noise 1e-3), ratio 2.3e3).
SMOOTHING_GAIN_CT = 100.0
#: (e) model-free at 0.2 gamma_bound, 1e-3 rad noise: RMS of the noise-induced torque (noisy run minus
#: noise-free run, N m) with finite differences over the same with a smoothing estimator must exceed
#: this. Measured: FD 4.51 N m vs savgol(7, 2) 0.92 (ratio 4.9) and kalman(1e7) 1.59 (ratio 2.8).
SMOOTHING_GAIN_MF_TORQUE = 2.0
#: (e) ... while the noise-induced position deviation (mean over the last second of |q_noisy - q_clean|)
#: is not reduced by smoothing: measured FD 2.46e-4, savgol(7, 2) 2.97e-4 (1.21x), kalman(1e7) 2.63e-4
#: (1.07x). The test bounds the ratio by this factor so a regression that makes smoothing hurt shows up.
SMOOTHING_POSITION_RATIO_MAX = 1.5
