"""The batch stepper: B engines of one class stepped in lock-step under the rules of ``EngineBase.step``
(the torque check, damping before every physics step, the simulator's own flag, the state check), row by row:
a case whose row fails gets its PhysicsError, the others go on. ``EngineBase.batch_stepper`` returns this
class, or a subclass that uses the simulator's own batch machinery (MuJoCo: ``mujoco.batch.Batch``)."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar, Sequence

import numpy as np

from harness.engines.errors import PhysicsError


class BatchStepper:
    """B engines of one class, stepped in lock-step with the rules of :meth:`EngineBase.step`, case by case.

    Rows are the engines' positions in ``engines``; every call takes ``rows``, an increasing index array of the
    cases still running, and (len(rows), n) arrays in the plant's joint order. The engines must share their
    class, plant dynamics and settings. This base calls each engine's hooks (``_hold_torque``, or
    ``_apply_torque`` and ``_physics_step`` with damping, ``_read_state``...); an engine with batch machinery
    overrides the row hooks below (``_hold``, ``_hold_damped``, ``_instability``, ``_read``), which must not check
    anything (``step`` does). ``close()`` leaves each engine holding its own final state.
    """

    #: how the batch is stepped, for the record
    method: ClassVar[str] = "per-engine hooks"

    def __init__(self, engines: Sequence[Any], threads: int = 1) -> None:  # EngineBase instances
        engines = list(engines)
        if not engines:
            raise ValueError("a batch needs at least one engine")
        first = engines[0]
        for engine in engines[1:]:
            if (
                type(engine) is not type(first)
                or engine.n != first.n
                or engine.settings != first.settings
                or not np.array_equal(engine._damping, first._damping)
            ):
                raise ValueError(f"engine {first.name!r}: a batch needs engines of one class, plant and settings")
        self.engines = engines
        self.name = first.name
        self.n = first.n
        self.size = len(engines)
        self.threads = threads
        self._damping = first._damping
        self._has_damping = first._has_damping
        self._integrates_interval = first._integrates_interval
        self._reports_instability = first._reports_instability
        self._max_q, self._max_qd = first.settings.max_abs_q, first.settings.max_abs_qd
        for engine in engines:  # stepped through the hooks from now on: get_state() must read the simulator
            engine._state_after_step = None

    # -- the template
    def state(self, rows) -> tuple[np.ndarray, np.ndarray]:
        """q, q' of the cases ``rows``, fresh (len(rows), n) arrays."""
        return self._read(np.asarray(rows))

    def step(self, rows, tau, n_steps: int = 1) -> tuple[np.ndarray, np.ndarray, dict[int, "PhysicsError"]]:
        """Advance the cases ``rows`` by ``n_steps`` physics steps holding torques tau (len(rows), n) N m, plus the
        plant's damping recomputed before every physics step, as :meth:`EngineBase.step` does for one engine.

        Returns (q, q') after the call, (len(rows), n) each, and {position in rows: PhysicsError} for the cases
        that failed (a non-finite torque, the simulator's flag, a non-finite or runaway state; the message is the
        one ``step`` raises). Raises ValueError for a wrong shape or n_steps < 1; any other error of a simulator
        propagates (the batch is then in an unknown state).
        """
        rows = np.asarray(rows)
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (len(rows), self.n):
            raise ValueError(f"engine {self.name!r}: tau has shape {tau.shape}; expected ({len(rows)}, {self.n})")
        if not n_steps >= 1:
            raise ValueError(f"engine {self.name!r}: n_steps = {n_steps!r}; it must be a whole number >= 1")
        failures, go = self._torque_failures(tau)
        stepped, held = (rows, tau) if go is None else (rows[go], tau[go])
        try:
            if len(stepped):
                self._advance(stepped, held, n_steps, go, failures)
        except BaseException:
            for row in stepped:  # as step(): never hand out a state from before a failed step
                self.engines[row]._state_after_step = None
            raise
        q, qd = self._read(rows)
        self._check_states(rows, q, qd, failures)
        return q, qd, failures

    def _torque_failures(self, tau: np.ndarray) -> tuple[dict[int, "PhysicsError"], np.ndarray | None]:
        """{position: PhysicsError} for the rows of tau (len(rows), n) N m holding a NaN or inf, and the positions
        to step (None: all of them)."""
        failures: dict[int, PhysicsError] = {}
        if math.isfinite(tau.sum()):  # any NaN or inf makes the sum non-finite (or an overflow: look closer)
            return failures, None
        bad = np.flatnonzero(~np.all(np.isfinite(tau), axis=1))
        for position in bad:
            failures[int(position)] = PhysicsError(f"engine {self.name!r}: non-finite torque {tau[position].tolist()}")
        return failures, (np.setdiff1d(np.arange(len(tau)), bad) if len(bad) else None)

    def _advance(
        self, rows: np.ndarray, tau: np.ndarray, n_steps: int, go: np.ndarray | None, failures: dict[int, Any]
    ) -> None:
        """Hold tau (len(rows), n) N m on the cases ``rows`` for one interval and add each case's PhysicsError
        (raised, or the simulator's flag) to ``failures``, keyed by position in the caller's rows (``go[position]``
        when only the positions ``go`` are stepped)."""

        def caller_position(position) -> int:
            return int(position) if go is None else int(go[position])

        if self._integrates_interval:  # the whole zero-order-hold interval at once (the reference's DOP853)
            raised = self._each(rows, tau, lambda engine, torque: engine._integrate_interval(torque, n_steps))
        elif self._has_damping:
            raised = self._hold_damped(rows, tau, n_steps)
        else:
            raised = self._hold(rows, tau, n_steps)
        for position, exc in raised.items():
            failures[caller_position(position)] = exc
        if self._reports_instability:
            for position, flagged in self._instability(rows).items():
                failures.setdefault(caller_position(position), PhysicsError(f"engine {self.name!r} {flagged}"))

    def _check_states(self, rows: np.ndarray, q: np.ndarray, qd: np.ndarray, failures: dict[int, Any]) -> None:
        """Add a PhysicsError to ``failures`` for each case not failed yet whose state q, q' (len(rows), n) is
        non-finite or beyond the divergence thresholds."""
        # the common case in two reductions (a NaN makes max NaN and the comparison false); else row by row, where
        # the engine's own check gives the verdict and the message
        if np.abs(q).max() <= self._max_q and np.abs(qd).max() <= self._max_qd:
            return
        within = np.all(np.abs(q) <= self._max_q, axis=1) & np.all(np.abs(qd) <= self._max_qd, axis=1)
        for position in np.flatnonzero(~within):
            if int(position) not in failures:
                try:
                    self.engines[rows[position]]._check_state(q[position], qd[position])
                except PhysicsError as exc:
                    failures[int(position)] = exc

    def close(self) -> None:
        """Leave every engine holding its own state (engines stepped through their hooks already do)."""

    #: what :meth:`api_loop` calls per case and tick, for the record
    api_calls: ClassVar[str] = "each engine's hooks: _apply_torque, _physics_step, _read_state"

    def api_loop(self, ticks: int) -> float:
        """Seconds for ``ticks`` lock-step ticks of only the simulator calls a batch tick needs, engine after engine:
        set a (zero) torque, one physics step, read (q, q'); no checks, controller or logs. This bounds what any
        batched loop over these B engines can reach (``simxval bench``'s ``api_bound``). This base calls each
        engine's hooks; a subclass with native calls overrides it. Leaves the engines stepped and this stepper
        unusable for a run (one that keeps its own copy of the states, as MuJoCo's, no longer matches them)."""
        engines = self.engines
        zero = np.zeros(self.n)
        start = time.perf_counter()
        for _ in range(ticks):
            for engine in engines:
                engine._apply_torque(zero)
                engine._physics_step()
                engine._read_state()
        return time.perf_counter() - start

    # -- row hooks (defaults: each engine's own hooks). A PhysicsError of one engine is that row's failure.
    def _each(self, rows: np.ndarray, tau: np.ndarray, call) -> dict[int, "PhysicsError"]:
        """``call(engine, torque)`` for each row; {position: PhysicsError} of the engines that raised one."""
        engines, raised = self.engines, {}
        for position, (row, torque) in enumerate(zip(rows, tau)):
            try:
                call(engines[row], torque)
            except PhysicsError as exc:
                raised[position] = exc
        return raised

    def _hold(self, rows: np.ndarray, tau: np.ndarray, n_steps: int) -> dict[int, "PhysicsError"]:
        """Undamped interval: tau (len(rows), n) held for n_steps physics steps (each engine's ``_hold_torque``)."""
        return self._each(rows, tau, lambda engine, torque: engine._hold_torque(torque, n_steps))

    def _hold_damped(self, rows: np.ndarray, tau: np.ndarray, n_steps: int) -> dict[int, "PhysicsError"]:
        """Damped interval: before each physics step, tau - damping q' (as :meth:`EngineBase.step`)."""
        damping = self._damping

        def hold(engine, torque):
            apply, physics_step, velocities = engine._apply_torque, engine._physics_step, engine._joint_velocities
            for _ in range(n_steps):
                apply(torque - damping * velocities())  # the damping torque, recomputed before every step
                physics_step()

        return self._each(rows, tau, hold)

    def _instability(self, rows: np.ndarray) -> dict[int, str]:
        """{position in rows: the message completing "engine 'name' ..."} for the cases the simulator flagged."""
        engines = self.engines
        out = {}
        for position, row in enumerate(rows):
            flagged = engines[row]._simulator_instability()
            if flagged:
                out[position] = flagged
        return out

    def _read(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        engines = self.engines
        states = [engines[row]._read_state() for row in rows]
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])


class LeftOutRows:
    """The rows a shared simulator (one world, plant or client stepping every case's copy) must set aside: a row
    left out of a step keeps its state, but its copy would move with the others, so it is taken out (its state
    kept) and put back when a step asks for it again. Tracks the rows out across steps."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.out: set[int] = set()
        self._key: bytes | None = None

    def changes(self, rows: np.ndarray) -> tuple[list[int], list[int]]:
        """(the rows leaving, the rows coming back) since the last call, for the increasing rows ``rows``; nothing
        while they are the last call's."""
        key = rows.tobytes()
        if key == self._key:
            return [], []
        self._key = key
        asked = set(rows.tolist())
        leaving = [row for row in range(self.size) if row not in asked and row not in self.out]
        back = [row for row in sorted(self.out) if row in asked]
        self.out.difference_update(back)
        self.out.update(leaving)
        return leaving, back
