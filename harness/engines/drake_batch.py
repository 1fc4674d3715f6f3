"""Drake's batch stepper: B Drake engines (``harness.engines.drake_engine.DrakeEngine``) stepped in lock-step through
Drake's own calls, and the error of a failed step. Split out of ``drake_engine`` (its length); it calls the engines'
bound pydrake methods and imports nothing of Drake itself."""

from __future__ import annotations

import time

import numpy as np

from harness.engines.errors import PhysicsError
from harness.engines.stepper import BatchStepper


def step_error(exc: RuntimeError, context) -> PhysicsError:
    """The PhysicsError of a Drake step that raised ``exc`` (its first sentence, at the context's time)."""
    first_sentence = str(exc).split(". ")[0].strip()
    return PhysicsError(f"engine 'drake' at t = {context.get_time():.6g} s: {first_sentence}")


class DrakeBatchStepper(BatchStepper):
    """B Drake engines: each engine's own hooks for the interval (its step may raise PhysicsError: that case's
    failure), and the B states read into one array. Discrete plants in the plant's joint order without a contact
    scene are stepped through Drake's calls directly (the hooks' own calls, without their Python layers), each
    case's state read right after its step, while its context is still in the caches.

    Where the time goes (pendulum3, 64 cases, model-free, 2-core machine): Drake's own calls are 90-95 % of a
    batched tick (the harness outside them 0.8-2 us a case-step); the discrete update is 2-3x slower a call with
    64 contexts than with one (caches), so the bound is Drake's own (``api_loop``)."""

    method = "drake: each engine's step"
    api_calls = (
        "GetMutableData().get_mutable_value().SetFromVector, SetDiscreteState(EvalUniquePeriodicDiscreteUpdate), "
        "GetPositionsAndVelocities"
    )

    def __init__(self, engines, threads: int = 1) -> None:
        super().__init__(engines, threads)
        self._direct = all(engine._identity for engine in self.engines)
        self._getters = [(engine.mbp.GetPositionsAndVelocities, engine.context) for engine in self.engines]
        # a contact scene's step also records its contacts (DrakeEngine._physics_step): through the hooks only
        self._discrete = self._direct and all(engine.discrete and engine._scene is None for engine in self.engines)
        self._steppers = [
            (engine._applied_data, engine._update, engine._set_discrete_state, engine.context, engine.mbp)
            for engine in self.engines
        ]
        self._states: dict = {}  # {row: (q, q') vector} read by _hold right after the row's last step

    def state(self, rows) -> tuple[np.ndarray, np.ndarray]:
        self._states.clear()  # only a step's own _read may use what its _hold read
        return super().state(rows)

    def _hold(self, rows, tau, n_steps) -> dict:
        if not self._discrete:
            return super()._hold(rows, tau, n_steps)
        steppers, states, raised = self._steppers, self._states, {}
        more = range(n_steps - 1)
        for position, (row, torque) in enumerate(zip(rows.tolist(), tau)):
            torque_data, update, set_state, context, mbp = steppers[row]
            torque_data().get_mutable_value().SetFromVector(torque)  # the port keeps it for the whole interval
            try:
                set_state(update(context))
                for _ in more:
                    set_state(update(context))
            except RuntimeError as exc:
                raised[position] = step_error(exc, context)
                continue
            states[row] = mbp.GetPositionsAndVelocities(context)  # read while this context is still in the caches
        return raised

    def api_loop(self, ticks: int) -> float:
        if not self._discrete:
            return super().api_loop(ticks)
        steppers, zero = self._steppers, np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(ticks):
            for torque_data, update, set_state, context, mbp in steppers:
                torque_data().get_mutable_value().SetFromVector(zero)
                set_state(update(context))
                mbp.GetPositionsAndVelocities(context)
        return time.perf_counter() - start

    def _read(self, rows) -> tuple[np.ndarray, np.ndarray]:
        if not self._direct:
            return super()._read(rows)
        getters, fresh, n = self._getters, self._states, self.n
        states = [fresh.pop(row, None) for row in rows]
        fresh.clear()
        for position, state in enumerate(states):
            if state is None:
                get, context = getters[rows[position]]
                states[position] = get(context)
        states = np.array(states, dtype=float)
        return states[:, :n].copy(), states[:, n:].copy()
