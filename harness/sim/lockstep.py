"""The closed loop of B cases of one plant, engine, dt and control_dt in lock-step: the tick of
:mod:`harness.sim.tick` for every running case, the logs, and the cases' ends. ``harness.simulate`` runs it with
B = 1 (its own controller and engine), ``harness.simulate_batch`` with B cases.

A case stops alone: at its last tick (status ok), on a non-finite commanded torque (diverged at that tick's time) or
on a ``PhysicsError`` of its engine (diverged at the next tick's time); the others go on. A case's logged rows are
those recorded up to and including the tick it stopped at.

The controller is anything with ``compute(BatchMeasurement) -> (running, n)`` and ``keep(positions)``; the stepper
anything with ``state(cases) -> (q, qd)``, ``step(cases, tau, n_steps) -> (q, qd, {position: PhysicsError})`` on
(running, n) arrays (``harness.engines.BatchStepper`` and its subclasses).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from controllers.base import BatchMeasurement
from harness.sim.inputs import CaseInputs, LoopError
from harness.sim.tick import References, Sensor, TorqueLimits, nonfinite_rows
from harness.sim.trajectory import STATUS_DIVERGED, STATUS_OK, Trajectory

if TYPE_CHECKING:
    from plants import Plant
    from plants.constraints import ConstraintModel


class Logs:
    """Every case's samples, preallocated: q, qd, q_ref, tau_cmd, tau as (slots, B, n) and, for a constrained plant,
    the constraint violation ||phi(q)|| and velocity ||J(q) q'|| as (slots, B); for a plant whose engines report
    contact or limit forces (``EngineBase.contact_report``), each field of their report after the tick's step
    (:attr:`contact`, the trajectories' ``extras``). NaN where nothing was recorded.

    Tick k goes to slot ceil(k / every): ``every`` = 1 keeps every tick; larger keeps every N-th tick in its own
    slot and each later tick provisionally in the next one, so the last tick recorded is always kept.

    Time-major, so that a tick writes one contiguous block per log instead of one row in each case's own stretch
    (B pages apart): at B = 64 those scattered writes pushed the engines' states out of the caches between ticks
    (batched case-step 5-10 % slower on MuJoCo, DART and PyBullet, 14 of 18 alternated pairs). A case's arrays are
    strided views (:meth:`arrays`)."""

    def __init__(self, size: int, max_ticks: int, n: int, every: int, constrained: bool) -> None:
        slots = -(-max_ticks // every) + 1
        self.every = every
        self.q, self.qd, self.q_ref, self.tau_cmd, self.tau = (np.full((slots, size, n), np.nan) for _ in range(5))
        self.violation = np.full((slots, size), np.nan) if constrained else None
        self.velocity_violation = np.full((slots, size), np.nan) if constrained else None
        #: the engines' own contact and limit forces (``EngineBase.contact_report``), by field: (slots, B) or
        #: (slots, B, n); None when the engines report nothing (a contact-free plant)
        self.contact: dict[str, np.ndarray] | None = None

    def start_contact(self, first: dict[str, Any]) -> None:
        """Allocate the contact log of the fields of ``first`` (one engine's report: floats or (n,) arrays)."""
        slots, size = self.q.shape[:2]
        self.contact = {name: np.full((slots, size, *np.shape(v)), np.nan) for name, v in first.items()}

    def contact_tick(self, cases: np.ndarray, slot: int, reports: Sequence[dict[str, Any] | None]) -> None:
        """Log the running ``cases``' engine reports after their step from the tick of ``slot`` (the step's force,
        as ``tau``); a missing report leaves NaN."""
        for case, report in zip(cases, reports):
            for name, values in (report or {}).items():
                self.contact[name][slot, case] = values

    def start_tick(self, at: Any, k: int, q: np.ndarray, qd: np.ndarray) -> int:
        """Log the state (q, qd) of tick ``k`` of the cases ``at`` (an index array, or a slice for all); its slot."""
        slot = -(-k // self.every)
        self.q[slot, at], self.qd[slot, at] = q, qd
        if self.every > 1 and k % self.every:  # a provisional slot: clear what an earlier tick left in it
            self.tau_cmd[slot, at] = np.nan
            self.tau[slot, at] = np.nan
            for values in (self.contact or {}).values():
                values[slot, at] = np.nan
        return slot

    def constraints(self, cases: np.ndarray, slot: int, model: "ConstraintModel", q: np.ndarray, qd: np.ndarray):
        """Log the constraint violations of the running ``cases`` (case indices) at their state (q, qd): one Pinocchio
        pass per case (``ConstraintModel.violations_rows``), which the controller's Jacobian at the same q reuses (one
        case: ``evaluate``, which a batched controller's single row reuses too)."""
        if len(cases) == 1:
            residual, jac = model.evaluate(q[0])
            velocity = jac @ qd[0]
            # sqrt(x . x): numpy.linalg.norm's own formula (ConstraintModel.violation), without its checks
            self.violation[slot, cases[0]] = math.sqrt(residual.dot(residual))
            self.velocity_violation[slot, cases[0]] = math.sqrt(velocity.dot(velocity))
            return
        self.violation[slot, cases], self.velocity_violation[slot, cases] = model.violations_rows(q, qd)

    def kept_ticks(self, recorded: int) -> np.ndarray:
        """The ticks kept of a case that recorded ``recorded`` ticks: every ``every``-th and the last."""
        ticks = np.arange(0, recorded, self.every)
        if (recorded - 1) % self.every:
            ticks = np.append(ticks, recorded - 1)
        return ticks

    def arrays(self, case: int, used: int) -> dict[str, np.ndarray | None]:
        """The :class:`Trajectory` arrays of ``case`` (its first ``used`` slots), views of the logs."""

        def rows(log: np.ndarray | None) -> np.ndarray | None:
            return None if log is None else log[:used, case]

        return {
            "q": rows(self.q),
            "qd": rows(self.qd),
            "q_ref": rows(self.q_ref),
            "tau_cmd": rows(self.tau_cmd),
            "tau": rows(self.tau),
            "constraint_violation": rows(self.violation),
            "constraint_velocity": rows(self.velocity_violation),
            "extras": {name: values[:used, case] for name, values in (self.contact or {}).items()},
        }


class Lockstep:
    """B cases ticking together; construct (reads the start states), :meth:`run`, then :meth:`trajectories`.

    Args:
        inputs: each case's checked inputs; ``controller`` and ``stepper`` as in the module docstring.
        name_of: the controller name of case i (for messages).
        control_dt: control period (s); substeps: physics steps per tick; every: keep every N-th tick.
        constraints: the plant's constraint model, or None.
        measurement: what the controller is given, built from the (running, n) fields of a ``BatchMeasurement``
            (by keyword): a BatchMeasurement, or for a controller of one case its row's ``Measurement``.
    """

    def __init__(
        self,
        inputs: Sequence[CaseInputs],
        controller: Any,
        stepper: Any,
        name_of: Callable[[int], str],
        *,
        control_dt: float,
        substeps: int,
        every: int = 1,
        constraints: "ConstraintModel | None" = None,
        measurement: Callable[..., Any] = BatchMeasurement.of,
    ) -> None:
        self.size = len(inputs)
        self.n = n = len(inputs[0].q_start)
        self.controller, self.stepper, self.name_of = controller, stepper, name_of
        self.control_dt, self.substeps, self.constraints = control_dt, substeps, constraints
        self.measurement = measurement
        self.ticks = np.array([p.ticks for p in inputs])
        self.max_ticks = int(self.ticks.max())
        self.t = np.arange(self.max_ticks + 1) * control_dt
        self.logs = Logs(self.size, self.max_ticks, n, every, constraints is not None)
        self.status = [STATUS_OK] * self.size
        self.status_time: list[float | None] = [None] * self.size
        self.message = [""] * self.size
        self.recorded = np.zeros(self.size, dtype=int)
        # the running cases: their indices, the rules' rows, and the last tick's velocity and applied torque
        self.index = np.arange(self.size)
        self.references, self.sensor, self.limits = (rule(inputs, n) for rule in (References, Sensor, TorqueLimits))
        self.qd_prev = np.array([p.qd_start for p in inputs])
        self.tau_prev = np.zeros((self.size, n))
        self._end_ticks = set(self.ticks.tolist())
        # a constant target is the same every tick: its log is filled once (a case's unused slots are never read)
        self._log_reference = self.references.target is None
        if not self._log_reference:
            self.logs.q_ref[:] = self.references.target
        self._state = stepper.state(self.index)
        self._reporters = _contact_reporters(stepper, self.size)
        if self._reporters is not None:
            self.logs.start_contact(self._reporters[0].contact_report())

    def run(self) -> None:
        """Tick until every case has stopped."""
        q, qd = self._state
        for k in range(self.max_ticks + 1):
            state = self._tick(k, q, qd)
            if state is None:
                break
            q, qd = state

    def _stop(self, positions, k: int, status: str = STATUS_OK, when: float | None = None, text=None):
        """End the running cases at ``positions`` (recorded through tick ``k``); the positions kept, or None when no
        case runs any more."""
        for position in positions:
            case = int(self.index[position])
            self.recorded[case] = k + 1
            if status != STATUS_OK:
                self.status[case], self.status_time[case], self.message[case] = status, float(when), text(position)
        kept = np.setdiff1d(np.arange(len(self.index)), positions)
        self.index, self.ticks = self.index[kept], self.ticks[kept]
        self.qd_prev, self.tau_prev = self.qd_prev[kept], self.tau_prev[kept]
        for rows in (self.references, self.sensor, self.limits):
            rows.keep(kept)
        self.controller.keep(kept)
        return kept if len(kept) else None

    def _tick(self, k: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Tick ``k`` of the running cases from their state (q, qd); their next state, or None when all stopped."""
        at = slice(None) if len(self.index) == self.size else self.index
        slot = self.logs.start_tick(at, k, q, qd)
        if self.constraints is not None:
            self.logs.constraints(self.index, slot, self.constraints, q, qd)
        time_k = self.t[k]
        targets = self.references.at(time_k)
        if self._log_reference:
            self.logs.q_ref[slot, at] = targets[0]
        if k in self._end_ticks and (self.ticks == k).any():
            kept = self._stop(np.flatnonzero(self.ticks == k), k)
            if kept is None:
                return None
            q, qd, targets, at = q[kept], qd[kept], tuple(x[kept] for x in targets), self.index
        tau_cmd = self._command(k, time_k, q, qd, targets)
        self.logs.tau_cmd[slot, at] = tau_cmd
        bad = nonfinite_rows(tau_cmd)
        if len(bad):
            kept = self._stop(bad, k, STATUS_DIVERGED, time_k, self._nonfinite_message(time_k))
            if kept is None:
                return None
            q, qd, tau_cmd, at = q[kept], qd[kept], tau_cmd[kept], self.index
        tau = self.limits.apply(tau_cmd)
        self.logs.tau[slot, at] = tau
        q_next, qd_next, failures = self.stepper.step(self.index, tau, self.substeps)
        if self._reporters is not None:
            reporters = self._reporters
            self.logs.contact_tick(self.index, slot, [reporters[case].contact_report() for case in self.index])
        if failures:
            kept = self._stop(sorted(failures), k, STATUS_DIVERGED, self.t[k + 1], lambda p: str(failures[p]))
            if kept is None:
                return None
            q_next, qd_next, qd, tau = q_next[kept], qd_next[kept], qd[kept], tau[kept]
        self.qd_prev, self.tau_prev = qd, tau
        return q_next, qd_next

    def _command(self, k: int, time_k: float, q: np.ndarray, qd: np.ndarray, targets) -> np.ndarray:
        """The controller's torque (running, n) for the running cases' measurement at tick ``k``."""
        running = len(self.index)
        q_target, qd_target, qdd_target = targets
        measurement = self.measurement(
            t=time_k,
            q=self.sensor.measure(q, k),
            q_ref=q_target,
            qd_ref=qd_target,
            qdd_ref=qdd_target,
            qd_true=qd,
            qdd_true=(qd - self.qd_prev) / self.control_dt if k else np.zeros((running, self.n)),
            tau_applied=self.tau_prev,
        )
        tau_cmd = np.asarray(self.controller.compute(measurement), dtype=float)
        if tau_cmd.shape != (running, self.n):
            raise LoopError(
                f"batched controller {self.name_of(int(self.index[0]))!r} returned shape {tau_cmd.shape}; "
                f"expected ({running}, {self.n})"
            )
        return tau_cmd

    def _nonfinite_message(self, time_k: float) -> Callable[[int], str]:
        def text(position: int) -> str:
            name = self.name_of(int(self.index[position]))
            return f"controller {name!r} returned a non-finite torque at t = {time_k:.6g} s"

        return text

    def trajectories(
        self, plant: "Plant", engine: str, settings_of: Callable[[int], dict[str, Any]]
    ) -> list[Trajectory]:
        """One :class:`Trajectory` per case, in order; ``settings_of(i)`` is case i's ``settings``."""
        from harness.results.provenance import provenance

        out = []
        for case in range(self.size):
            ticks = self.logs.kept_ticks(int(self.recorded[case]))
            out.append(
                Trajectory(
                    plant=plant.name,
                    engine=engine,
                    joints=plant.joints,
                    t=self.t[ticks],
                    **self.logs.arrays(case, len(ticks)),
                    status=self.status[case],
                    status_time=self.status_time[case],
                    message=self.message[case],
                    settings=settings_of(case),
                    provenance=provenance(),
                )
            )
        return out


def _contact_reporters(stepper: Any, size: int) -> list[Any] | None:
    """The B engines of ``stepper`` if they report contacts (``EngineBase.contact_report`` not None), else None.
    A stepper holds its engines as ``engines`` (``harness.engines.BatchStepper``, ``simulate_batch``'s public
    stepper) or, for ``simulate``'s one case, as ``sim``; one without either reports nothing."""
    engines = getattr(stepper, "engines", None)
    if engines is None and hasattr(stepper, "sim"):
        engines = [stepper.sim]
    if engines is None or len(engines) != size:
        return None
    report = getattr(engines[0], "contact_report", None)
    return list(engines) if callable(report) and report() is not None else None


def run_settings(
    engine_record: dict[str, Any], loop: dict[str, Any], controller: Any, plant: "Plant", model_check: dict[str, Any]
) -> dict[str, Any]:
    """A trajectory's ``settings``: the engine's record, the loop's, the controller's and plant's descriptions and
    the model check's record."""
    return {
        "engine": engine_record,
        "loop": loop,
        "controller": controller.describe(),
        "plant": plant.describe(),
        "model_check": model_check,
    }


def checked_model(plant: "Plant", engine: str, gravity: Any, sim: Any) -> dict[str, Any]:
    """The model check of ``sim`` (``harness.checks.model_check``) as ``settings["model_check"]``; raises
    ``ModelMismatchError`` when the engine does not hold the plant's reference model."""
    from harness.checks.model_check import ModelMismatchError, check_model

    verdict = check_model(plant, engine, gravity, sim=sim)
    if verdict.ok is False:
        raise ModelMismatchError(verdict.message)
    return {"checked": True, **verdict.to_dict()}
