"""The one table of test tolerances. Each value gives what was measured and why the bound sits where it does.

Measured with mujoco 4.0.1, pybullet 3.2.7, dartpy 6.20.0, pin 4.1.0 on the 2-core test machine. Do not
widen a value to make a test pass without writing the new measurement and its reason next to it.
Relative errors are ||engine - reference|| / ||reference|| (Frobenius norm for matrices).
"""

# --- model audit (harness.checks.audit, 20 seeded states per plant) ------------------------------------------
#: M(q) vs Pinocchio crba. Measured: MuJoCo <= 2.0e-15, DART <= 6.4e-16 on every built-in plant;
#: PyBullet 1.1e-11 (pendulums), 8.7e-11 (arm4), 1.1e-10 (panda); PyBullet keeps each inertia as
#: principal moments plus a frame quaternion (see getDynamicsInfo), which plausibly costs those digits.
AUDIT_MASS_REL = 1e-9
#: C(q, q') q' + g(q) vs Pinocchio rnea(q, q', 0). Measured: MuJoCo/DART <= 5.6e-15; PyBullet 1.2e-15
#: (pendulums), 2.6e-11 (arm4), 3.2e-11 (panda).
AUDIT_BIAS_REL = 1e-9
#: q'' vs Pinocchio aba. Measured: MuJoCo <= 9.9e-15, DART <= 1.4e-15; PyBullet 2.5e-11 (pendulums),
#: 4.8e-10 (arm4), 2.7e-9 (panda). PyBullet has no forward-dynamics call: its q'' is one step's
#: velocity change divided by dt (PybulletEngine.forward_dynamics), so round-off is amplified by 1/dt.
AUDIT_QDD_REL = 1e-8

# --- one physics step --------------------------------------------------------------------------------
#: (q'+ - q') / dt of one engine step vs Pinocchio forward dynamics, relative. Measured: MuJoCo/DART
#: <= 2e-15 (pendulums), 1.5e-14 (arm4); PyBullet 1.4e-11 (pendulum3 at rest, moving, and with
#: q' = 150 rad/s), 1.3e-11 (pendulum1 at 200 N m), 6.0e-10 (arm4 with q'_pitch = 3 rad/s).
ONE_STEP_QDD_REL = 1e-8
#: A neutralised default switched back on must move that one-step error above this, or the probe that
#: guards the default is blind. Measured effects: PyBullet link damping 0.04 -> 6.1e-3 (pendulum3,
#: q' = (2, -3, 4) rad/s), PyBullet default velocity motors -> 1.0 (from rest), MuJoCo armature 0.01 -> 9.7e-3
#: (M(q) of pendulum3), PyBullet inertia recomputed without URDF_USE_INERTIA_FROM_FILE -> 4.3e-2 (M(q)).
PROBE_MIN_EFFECT = 1e-4

# --- free swing, dt = 1 ms, zero torque, max |q_a - q_b| over the whole trajectory (rad) ----------------
#: pendulum3, 2 s from q0 = (0.5, -0.3, 0.8), q'0 = (0.2, -0.5, 1.0), pairwise and vs Pinocchio
#: semi-implicit Euler. Measured vs reference: DART 2.0e-15, MuJoCo 1.4e-14, PyBullet 1.3e-10 (its
#: per-step q'' error of ~1e-11 accumulated); pairwise the same (PyBullet dominates).
FREE_SWING_PENDULUM3 = 1e-8
#: arm4, 0.5 s from plant.q0 = (0, 0.3, -0.4, 0.2), q'0 = (0.3, -0.2, 0.5, -0.4), harness-applied
#: damping 0.05 N m s/rad on shoulder_pitch. Measured vs reference: DART 7.8e-16, MuJoCo 4.2e-15,
#: PyBullet 7.8e-10, growing about linearly in t (4.7e-11 at 0.1 s, 2.1e-10 at 0.2 s, 4.4e-10 at
#: 0.3 s, 6.3e-10 at 0.4 s): PyBullet's per-step q'' error is 20x larger on arm4 than on the pendulums
#: (audit 4.8e-10 vs 2.5e-11). Past ~1 s the arm is chaotic and every deviation grows exponentially
#: (PyBullet 2.1e-8 at 1 s, 1.4e-4 at 3 s, 0.48 rad at 5 s; MuJoCo 4.0e-13 at 2 s, 1.4e-6 at 5 s), which
#: is why this run stops at 0.5 s. 5e-9 is 6x the worst measurement.
FREE_SWING_ARM4 = 5e-9

# --- the same model written two ways ----------------------------------------------------------------
#: Reference M / bias of two URDFs that must normalise to the same model (axis scaled by 3 vs unit axis;
#: a locked joint vs the full plant at that joint position). Measured: 0 (axis: the normalised files are
#: byte-identical) and 4.1e-16 (locked joint). 1e-14 leaves room for last-bit differences only.
SAME_MODEL_REL = 1e-14
#: Mass properties read back from an engine (PyBullet getDynamicsInfo principal moments, DART body
#: masses) vs the engine URDF, relative. Measured: <= 1.3e-15 (pendulum3, arm4), 1.5e-14 (panda),
#: eigen-decomposition round-off.
READBACK_REL = 1e-12
