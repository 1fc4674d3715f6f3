"""Drake's batch stepper: B Drake engines (``harness.engines.drake_engine.DrakeEngine``) stepped in lock-step through
Drake's own calls, and the error of a failed step. Split out of ``drake_engine`` (its length); it calls the engines'
bound pydrake methods and imports nothing of Drake itself."""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from harness.engines.errors import PhysicsError
from harness.engines.stepper import BatchStepper, LeftOutRows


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
    64 contexts than with one (caches), so the bound is Drake's own (``api_loop``).

    A plant whose cases need no solver (discrete, contact-free, no constraint, kept limit or damping, SAP, the
    plant's joint order) is stepped as one plant holding every case's model (``forest``: a
    ``harness.engines.drake_plant.Forest``), one discrete update a step for all of them. Measured (pendulum3, 2000
    random torques a step): every copy's state bit-identical to its own plant, with B = 2, 4 and 10, and with
    another copy's velocity at 1e12 (it goes NaN alone); 6.9 against 18.3 us a case-step at B = 10, 10.6 against
    16.1 at B = 2. A row left out of a step keeps its state (its copy frozen, put back when asked again); if the
    shared update raises, the B engines' own plants take over from the states before it, so the failure is the
    failing case's alone, as with one plant each."""

    method = "drake: each engine's step"
    api_calls = (
        "GetMutableData().get_mutable_value().SetFromVector, SetDiscreteState(EvalUniquePeriodicDiscreteUpdate), "
        "GetPositionsAndVelocities (per engine, or once for one plant holding every case's model)"
    )

    def __init__(self, engines, threads: int = 1, forest: Callable[[list], Any] | None = None) -> None:
        super().__init__(engines, threads)
        self._direct = all(engine._identity for engine in self.engines)
        self._getters = [(engine.mbp.GetPositionsAndVelocities, engine.context) for engine in self.engines]
        # a contact scene's step also records its contacts (DrakeEngine._physics_step): through the hooks only
        self._discrete = self._direct and all(engine.discrete and engine._scene is None for engine in self.engines)
        # the continuous plant has no discrete update: its engines step through their hooks (Simulator.AdvanceTo)
        self._steppers = (
            [
                (engine._applied_data, engine._update, engine._set_discrete_state, engine.context, engine.mbp)
                for engine in self.engines
            ]
            if self._discrete
            else []
        )
        self._states: dict = {}  # {row: (q, q') vector} read by _hold right after the row's last step
        self._forest = None
        if forest is not None and self._discrete and self.size > 1 and not self._has_damping:
            if all(engine._shares_a_plant for engine in self.engines):
                self._start_forest(forest(self.engines))

    def _start_forest(self, forest) -> None:
        """Step ``forest`` (the B cases' models in one plant) from each engine's current state."""
        self._forest = forest
        self.method = "drake: one plant holding every case's model (one discrete update a step)"
        plant, context = forest.plant, forest.context
        self._x_q, self._x_v = forest.q_index, plant.num_positions() + forest.v_index  # rows' slots in x = [q; v]
        self._torque = np.zeros(plant.num_velocities())
        self._forest_state = context.get_mutable_discrete_state_vector()
        self._forest_calls = (
            forest.applied.GetMutableData,
            plant.EvalUniquePeriodicDiscreteUpdate,
            context.SetDiscreteState,
            context,
            plant.GetPositionsAndVelocities,
        )
        x = plant.GetPositionsAndVelocities(context)
        for row, engine in enumerate(self.engines):
            x[self._x_q[row]], x[self._x_v[row]] = engine._read_state()
        self._forest_state.SetFromVector(x)
        self._x: np.ndarray | None = None  # the forest's state after the last step
        self._frozen: dict[int, np.ndarray] = {}  # {row: its [q; q']} of rows left out of a step
        self._left_out = LeftOutRows(self.size)

    def state(self, rows) -> tuple[np.ndarray, np.ndarray]:
        self._states.clear()  # only a step's own _read may use what its _hold read
        if self._forest is not None:
            self._x = None
        return super().state(rows)

    def _hold(self, rows, tau, n_steps) -> dict:
        if self._forest is not None:
            return self._hold_forest(np.asarray(rows), tau, n_steps)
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

    # -- the forest: the B cases' models in one plant
    def _hold_forest(self, rows: np.ndarray, tau: np.ndarray, n_steps: int) -> dict:
        self._keep_rows(rows)
        torque_data, update, set_state, context, read = self._forest_calls
        torque = self._torque
        torque[:] = 0.0  # a row left out holds no torque (its state is kept aside)
        torque[self._forest.v_index[rows]] = tau
        torque_data().get_mutable_value().SetFromVector(torque)  # the port keeps it for the whole interval
        before = read(context) if n_steps > 1 else None  # a raising update leaves the state as it was
        try:
            for _ in range(n_steps):
                set_state(update(context))
        except RuntimeError:
            if before is not None:
                self._forest_state.SetFromVector(before)
            self._end_forest()  # the engines' own plants take over from the states before this interval
            self.method += ", then each engine's step (the shared update raised)"
            return self._hold(rows, tau, n_steps)
        self._x = read(context)
        return {}

    def _keep_rows(self, rows: np.ndarray) -> None:
        """Freeze the rows left out of this step (their [q; q'] kept aside) and put back the frozen rows asked for
        again."""
        leaving, back = self._left_out.changes(rows)
        if not (leaving or back):
            return
        x = self._forest.plant.GetPositionsAndVelocities(self._forest.context)
        for row in leaving:
            self._frozen[row] = x[np.r_[self._x_q[row], self._x_v[row]]]
        for row in back:
            x[np.r_[self._x_q[row], self._x_v[row]]] = self._frozen.pop(row)
        if back:
            self._forest_state.SetFromVector(x)
        self._x = None

    def _row_states(self) -> np.ndarray:
        """(B, 2n): each row's [q; q'] (a frozen row's kept one)."""
        x = self._forest.plant.GetPositionsAndVelocities(self._forest.context)
        states = np.concatenate((x[self._x_q], x[self._x_v]), axis=1)
        for row, kept in self._frozen.items():
            states[row] = kept
        return states

    def _write_back(self) -> None:
        """Each engine's own plant set to its row's state (through its discrete state: a diverged case's NaN too)."""
        for engine, state in zip(self.engines, self._row_states()):
            engine.context.get_mutable_discrete_state_vector().SetFromVector(state)

    def _end_forest(self) -> None:
        """Step the engines' own plants from now on, each from its row's state."""
        self._write_back()
        self._forest = None

    def close(self) -> None:
        """Leave each engine holding its row's state (the forest's, written back)."""
        if self._forest is not None:
            self._end_forest()

    def api_loop(self, ticks: int) -> float:
        if self._forest is not None:
            torque_data, update, set_state, context, read = self._forest_calls
            zero = np.zeros(len(self._torque))
            start = time.perf_counter()
            for _ in range(ticks):
                torque_data().get_mutable_value().SetFromVector(zero)
                set_state(update(context))
                read(context)
            elapsed = time.perf_counter() - start
            self._write_back()  # the engines stepped, as the base's api_loop leaves them
            return elapsed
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
        if self._forest is not None:
            x = self._x if self._x is not None else self._forest.plant.GetPositionsAndVelocities(self._forest.context)
            q, qd = x[self._x_q[rows]], x[self._x_v[rows]]
            for position, row in enumerate(rows.tolist()):
                if row in self._frozen:
                    q[position], qd[position] = self._frozen[row][: self.n], self._frozen[row][self.n :]
            return q, qd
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
