"""The engine-free contact runs shared by the per-engine contact tests of the built-in plants (ball_drop,
arm2_press): a ball dropped from rest, semi-implicit Euler free fall, the arm's tip kinematics, and the press with
its stick/slip ramp. Each takes an engine already built by the test file (its own settings) and closes it.

The contact force is the implied generalized constraint torque tau_c = M(q_k) (qd_{k+1} - qd_k) / dt + b(q_k, qd_k)
- tau_k (Pinocchio; exact for the semi-implicit Euler step), mapped to the contact point by J^-T (J the x and z rows
of the Jacobian of the sphere's lowest point, the contact point: the sphere centre's Jacobian would leave out the
-R omega_y the tip's rotation adds to the contact point's x velocity).
"""

from __future__ import annotations

import numpy as np

from harness.verdict.contact import implied_limit_torque

G = 9.81  # m/s^2
BALL_DURATION = 1.5  # s
PRESS_FORCE = 10.0  # N, the normal force the arm commands
PRESS_DURATION, RAMP_RATE = 1.0, 0.5  # s, lateral ratio per s
SLIP_SPEED = 1e-2  # m/s: the tip slips once its tangential speed exceeds this


def drop(engine, plant, dt: float, edit=None) -> tuple[np.ndarray, np.ndarray]:
    """q, q' (K + 1,) of the ball from rest at q0 (the centre's height, m) under zero torque for BALL_DURATION;
    ``edit(engine)`` may change the engine's model first."""
    try:
        if edit is not None:
            edit(engine)
        z0 = float(plant.q0[0])
        engine.set_state(np.array([z0]), np.zeros(1))
        q, qd = [z0], [0.0]
        for _ in range(round(BALL_DURATION / dt)):
            engine.step(np.zeros(1))
            a, b = engine.get_state()
            q.append(float(a[0]))
            qd.append(float(b[0]))
        return np.array(q), np.array(qd)
    finally:
        engine.close()


def free_fall(z0: float, dt: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Semi-implicit Euler free fall from height z0 (m): q, q' (steps + 1,)."""
    z, v = np.zeros(steps + 1), np.zeros(steps + 1)
    z[0] = z0
    for k in range(steps):
        v[k + 1] = v[k] - dt * G
        z[k + 1] = z[k] + dt * v[k + 1]
    return z, v


def tip_kinematics(plant, q) -> tuple[np.ndarray, np.ndarray]:
    """The tip sphere's lowest point (the contact point): world position (3,) m and the x, z rows (2, 2) of its
    Jacobian."""
    ((link, centre, radius),) = plant.collision_spheres
    reference = plant.reference()
    pose = reference.frame_placement(link, q)
    lowest = np.asarray(centre) + pose[:3, :3].T @ np.array([0.0, 0.0, -radius])
    return reference.point_position(link, q, lowest), reference.point_jacobian(link, q, lowest)[[0, 2]]


def press(engine, plant, dt: float, ramp: bool = False, ratio_max: float = 1.0, edit=None):
    """Press the tip with PRESS_FORCE for PRESS_DURATION (tau = g(q) - J^T (r F, F)), then (``ramp``) raise the
    lateral ratio r at RAMP_RATE up to ``ratio_max``; ``edit(engine)`` may change the engine's model first.
    Returns the contact force J^-T tau_c (2,) N at the end of the press, the penetration (m) then, and the ratio r
    at which the tip's tangential speed first exceeds SLIP_SPEED (None: never)."""
    reference = plant.reference()
    try:
        if edit is not None:
            edit(engine)
        q, qd = np.array(plant.q0, dtype=float), np.zeros(2)
        engine.set_state(q, qd)
        n_press, n_ramp = round(PRESS_DURATION / dt), round(ratio_max / RAMP_RATE / dt) if ramp else 0
        force = penetration = slip = None
        for k in range(n_press + n_ramp):
            ratio = 0.0 if k < n_press else RAMP_RATE * (k - n_press) * dt
            point, jac = tip_kinematics(plant, q)
            tau = reference.gravity(q) - jac.T @ np.array([ratio * PRESS_FORCE, PRESS_FORCE])
            engine.step(tau)
            q_next, qd_next = engine.get_state()
            if k == n_press - 1:
                tau_c = implied_limit_torque(reference, np.array([q, q_next]), np.array([qd, qd_next]), [tau, tau], dt)
                force, penetration = np.linalg.solve(jac.T, tau_c[0]), -float(point[2])  # the box's top face: z = 0
            q, qd = q_next, qd_next
            if k >= n_press and abs((tip_kinematics(plant, q)[1] @ qd)[0]) > SLIP_SPEED:
                slip = ratio
                break
        return force, penetration, slip
    finally:
        engine.close()
