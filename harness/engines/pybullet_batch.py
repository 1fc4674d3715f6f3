"""PyBullet's batch stepper: B PyBullet engines (``harness.engines.pybullet_engine.PybulletEngine``) stepped in
lock-step. Split out of ``pybullet_engine`` (its length); it calls PyBullet only through the calls that module hands
it (:class:`PybulletCalls`) and imports nothing of PyBullet itself.

Bodies that need no solver (no constraint, kept limit or contact, no joint damping) are stepped in shared physics
clients of up to ``BODIES_PER_CLIENT`` bodies, one ``stepSimulation`` per client a step: each body is a copy of its
engine's own, loaded and configured by the same code and started from the engine's state. Measured on pendulum3
(PyBullet 3.2.7, 3000 random torques a step): every body's state bit-identical to one client per case, with 4, 8
or 16 bodies a client, and with another body of the client stopped, removed or holding NaN. A constrained plant's
bodies keep a client each: PyBullet solves every constraint of a client together, so a shared client would couple
their solver iterations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from harness.engines.stepper import BatchStepper, LeftOutRows

#: Bodies a shared client holds at most. Measured (pendulum3, 2-core machine, per case-step of the three calls):
#: 16 cases in 16 clients 11.9 / 8.5 us, in clients of 4 bodies 10.5 / 7.7 us, of 8 10.9 / 8.1 us, one of 16 10.6 /
#: 8.4 us (two runs); 64 cases: 7.6 us in 64 clients, 6.7 us in clients of 8, 1.5x slower in one client of 64
#: (``stepSimulation`` grows faster than its bodies).
BODIES_PER_CLIENT = 8


@dataclass(frozen=True)
class PybulletCalls:
    """PyBullet's calls as the stepper makes them (``pybullet_engine`` binds them)."""

    set_joint_motors: Callable[..., Any]  # setJointMotorControlArray
    torque_control: int  # TORQUE_CONTROL
    step_simulation: Callable[..., Any]  # stepSimulation
    get_joint_states: Callable[..., Any]  # getJointStates
    reset_joint_states: Callable[..., Any]  # resetJointStatesMultiDof
    shared_world: Callable[[list], tuple[int, list[int]]]  # engines -> (client, bodies): pybullet_engine._shared_world
    disconnect: Callable[..., Any]


def _groups(size: int, most: int) -> list[range]:
    """0..size-1 in consecutive near-equal groups of at most ``most``."""
    count = -(-size // most)
    return [range(i * size // count, (i + 1) * size // count) for i in range(count)]


class PybulletBatchStepper(BatchStepper):
    """B PyBullet engines: the torques sent, ``stepSimulation`` called and the joint states read in one tight loop
    (a body's state read right after its client's step, while the client is still in the caches: a second pass over
    64 clients cost up to 1.5x the read), and the B ``getJointStates`` replies turned into one array. Bodies that need
    no solver share clients (module docstring); a row left out of a call keeps its state, as with one client each.

    Where the time goes (pendulum3, 64 cases, model-free, 2-core machine): the three calls are about 90 % of a
    batched tick (the harness outside them 0.7-1.8 us a case-step), and they cost 2-4x more with 64 clients than with
    8 (6.6 us a case-step for the three at B = 1 or 8, 15-27 us at B = 64 under load: caches), so the bound is
    PyBullet's own (``api_loop``, over the same clients as the run)."""

    api_calls = "setJointMotorControlArray per body, stepSimulation per client, getJointStates per body"

    def __init__(self, engines, threads: int = 1, calls: PybulletCalls | None = None) -> None:
        super().__init__(engines, threads)
        if calls is None:
            raise ValueError("PybulletBatchStepper needs PyBullet's calls (PybulletEngine.batch_stepper passes them)")
        self._calls = calls
        self._joints = self.engines[0].joint_index
        self._replies: dict = {}  # {row: getJointStates reply} read by _hold right after the row's last step
        self._frozen: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # {row: its state} of rows left out of a step
        self._left_out = LeftOutRows(self.size)
        self._plan_key: bytes | None = None
        self._plan: list = []
        self._worlds: list[int] = []  # the shared clients, disconnected by close()
        shares = self.size > 1 and not self._has_damping and all(engine._shareable for engine in self.engines)
        if shares:
            self.method = f"pybullet: shared clients of up to {BODIES_PER_CLIENT} bodies, stepSimulation per client"
            self._targets: list[tuple[int, int]] = [(0, 0)] * self.size  # row -> (client, body)
            self._members: list[tuple[int, list[int]]] = []  # client -> its rows
            try:
                for rows in _groups(self.size, BODIES_PER_CLIENT):
                    client, bodies = calls.shared_world([self.engines[row] for row in rows])
                    self._worlds.append(client)
                    self._members.append((client, list(rows)))
                    for row, body in zip(rows, bodies):
                        self._targets[row] = (client, body)
            except BaseException:
                self._disconnect()
                raise
        else:
            self.method = "pybullet: setJointMotorControlArray + stepSimulation per client"
            self._targets = [(engine.client, engine.body) for engine in self.engines]
            self._members = [(engine.client, [row]) for row, engine in enumerate(self.engines)]

    def state(self, rows) -> tuple[np.ndarray, np.ndarray]:
        self._replies.clear()  # only a step's own _read may use what its _hold read
        return super().state(rows)

    def _step_plan(self, rows) -> list:
        """[(client, [(position in rows, row, body)])] for the clients holding a row of ``rows``; in shared clients a
        row left out is frozen (its state kept, as its client's steps move its body) and a frozen row asked for again
        is put back. Kept while the rows are the same."""
        key = rows.tobytes()
        if key == self._plan_key:
            return self._plan
        if self._worlds:
            leaving, back = self._left_out.changes(rows)
            for row in leaving:
                self._frozen[row] = self._read_body(*self._targets[row])
            for row in back:
                (client, body), (q, qd) = self._targets[row], self._frozen.pop(row)
                self._calls.reset_joint_states(
                    body, self._joints, [[v] for v in q], targetVelocities=[[v] for v in qd], physicsClientId=client
                )
        position_of = {int(row): position for position, row in enumerate(rows)}
        plan = []
        for client, members in self._members:
            stepped = [(position_of[row], row, self._targets[row][1]) for row in members if row in position_of]
            if stepped:
                plan.append((client, stepped))
        self._plan_key, self._plan = key, plan
        return plan

    def _read_body(self, client: int, body: int) -> tuple[np.ndarray, np.ndarray]:
        reply = self._calls.get_joint_states(body, self._joints, physicsClientId=client)
        return np.array([joint[0] for joint in reply]), np.array([joint[1] for joint in reply])

    def _hold(self, rows, tau, n_steps) -> dict:
        calls, joints, replies = self._calls, self._joints, self._replies
        set_motors, torque, step, read = (
            calls.set_joint_motors,
            calls.torque_control,
            calls.step_simulation,
            calls.get_joint_states,
        )
        forces = tau.tolist()
        for client, stepped in self._step_plan(np.asarray(rows)):
            for _ in range(n_steps):  # stepSimulation clears TORQUE_CONTROL forces: send them before every step
                for position, _row, body in stepped:
                    set_motors(body, joints, torque, forces=forces[position], physicsClientId=client)
                step(physicsClientId=client)
            for _position, row, body in stepped:  # read while this client is still in the caches
                replies[row] = read(body, joints, physicsClientId=client)
        return {}

    def api_loop(self, ticks: int) -> float:
        calls, joints, forces = self._calls, self._joints, [0.0] * self.n
        set_motors, torque, step, read = (
            calls.set_joint_motors,
            calls.torque_control,
            calls.step_simulation,
            calls.get_joint_states,
        )
        clients = [(client, [self._targets[row][1] for row in rows]) for client, rows in self._members]
        start = time.perf_counter()
        for _ in range(ticks):
            for client, bodies in clients:
                for body in bodies:
                    set_motors(body, joints, torque, forces=forces, physicsClientId=client)
                step(physicsClientId=client)
                for body in bodies:
                    read(body, joints, physicsClientId=client)
        elapsed = time.perf_counter() - start
        self._write_back()  # the engines stepped, as the base's api_loop leaves them
        return elapsed

    def _read(self, rows) -> tuple[np.ndarray, np.ndarray]:
        targets, fresh, frozen, joints = self._targets, self._replies, self._frozen, self._joints
        read = self._calls.get_joint_states
        replies = []
        for row in rows.tolist():
            reply = frozen.get(row) if frozen else None
            if reply is None:
                client, body = targets[row]
                reply = fresh.pop(row, None) or read(body, joints, physicsClientId=client)
            else:  # a frozen row: its kept (q, q') as the reply's first two fields
                reply = list(zip(*reply))
            replies.append(reply)
        fresh.clear()
        return (
            np.array([[joint[0] for joint in reply] for reply in replies]),
            np.array([[joint[1] for joint in reply] for reply in replies]),
        )

    def close(self) -> None:
        """Leave each engine holding its row's state (a shared client's body's, written back), then disconnect the
        shared clients."""
        try:
            self._write_back()
        finally:
            self._disconnect()

    def _write_back(self) -> None:
        """Each engine's own body set to its row's state in the shared clients (none: nothing to do)."""
        if not self._worlds:
            return
        self._replies.clear()  # read the bodies as they are now
        q, qd = self._read(np.arange(self.size))
        for row, engine in enumerate(self.engines):
            engine._write_state(q[row], qd[row])

    def _disconnect(self) -> None:
        for client in self._worlds:
            self._calls.disconnect(physicsClientId=client)
        self._worlds = []
