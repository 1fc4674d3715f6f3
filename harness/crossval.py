"""Cross-validation of one closed-loop case on several engines, from Python: a test, a script or a notebook.

::

    import controllers, harness

    result = harness.cross_validate("pendulum3", controllers.ComputedTorque(kp=100.0, kd=20.0),
                                    q_ref=[0.5, 0.0, 0.0], duration=2.0)
    result.engine_independent        # True / False / None ("could not compare")
    result.reasons                   # which rule decided, also when it passed
    result.worst_pair, result.worst_q_dev      # ("dart", "pybullet"), 1e-12 (rad)
    result.samples                             # time samples compared (the fewest of any pair)
    result.assert_engine_independent()         # AssertionError with a readable message otherwise
    result.outcome                             # "tracked", "not_tracking", "diverged", "mixed" (or "unknown")
    result.assert_tracks()                     # AssertionError unless every engine that ran tracked

    log = harness.Trajectory.from_csv("robot.csv", joints=["joint1", "joint2", "joint3"])
    result = harness.cross_validate(..., against=log)  # also each engine's run against a recorded log
    result.against["mujoco"].max_abs           # max |q_run - q_log| (rad), linear interpolation onto the log's grid
    result.against["mujoco"].interpolation_error   # what that interpolation adds (rad), measured

Agreement is not success: engines that all diverge at the same tick agree (engine-independent), and
``outcome`` says "diverged"; :meth:`CrossValidation.assert_tracks` fails for it.

The verdict is :func:`harness.verdict.metrics.compare_group`'s: the rules the runner applies to every group of an
experiment (pairwise max |q_a - q_b| within ``Tolerances.q_max_dev``, the verdict metrics within their spread,
statuses and divergence times equal).

Comparing two trajectories by hand trips over two things, which :func:`compare_trajectories`
(``harness.verdict.deviation``, re-exported here) handles:

- the last row of ``tau`` and ``tau_cmd`` is NaN (no torque is applied after the last state), so
  ``max |tau_a - tau_b|`` is NaN: rows where either value is not finite are skipped (and counted);
- a run that diverged stops early (2999 rows against 3000): only the rows both have are compared (and the
  lengths are kept), so numpy never has to broadcast unequal shapes.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from harness.results.status import Status
from harness.sim.trajectory import html_table, shorten
from harness.verdict.deviation import QUANTITIES, CrossValidationError, TrajectoryDeviation, compare_trajectories
from harness.verdict.metrics import COMPARABLE_STATUSES, Comparison, Tolerances, case_metrics, compare_group

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from controllers.base import Controller
    from harness.sim.loop import Trajectory
    from plants import Plant

#: Statuses of an engine that produced no trajectory (besides the loop's "ok" and "diverged").
STATUS_UNSUPPORTED = Status.UNSUPPORTED  # the engine lacks a capability the plant or the settings need
STATUS_MODEL_MISMATCH = Status.MODEL_MISMATCH  # the engine does not hold the plant's reference model
STATUS_ERROR = Status.ERROR  # the engine could not be built or run (a missing simulator, a load failure)
#: How ``cross_validate(..., against=log)`` brings a run and a log on another time grid together.
AGAINST_RESAMPLE = "linear"

# ---------------------------------------------------------------------------------------------------------
# one case on several engines


@dataclass
class CrossValidation:
    """One closed-loop case run on several engines, and the verdict on whether they agree.

    Attributes:
        plant: the plant's name.
        controller: the controller's ``describe()``.
        engines: the engines asked for, in order.
        statuses: engine -> ``"ok"``, ``"diverged"`` (these have a trajectory), ``"unsupported"``,
            ``"model_mismatch"`` or ``"error"`` (with the reason in ``messages``).
        messages: engine -> why it has no trajectory, or the divergence message ("" otherwise).
        trajectories: engine -> :class:`harness.Trajectory`, for the engines that ran.
        metrics: engine -> :func:`harness.verdict.metrics.case_metrics` of its run.
        tolerances: the :class:`harness.verdict.metrics.Tolerances` the verdict used.
        comparison: the :class:`harness.verdict.metrics.Comparison` (pairs, metric spreads, reasons).
        against: engine -> its run's q minus the recorded log's (a :class:`TrajectoryDeviation`, resampled with
            :data:`AGAINST_RESAMPLE`, stating its interpolation error), for every engine that ran; empty unless
            ``cross_validate(..., against=log)``. It takes no part in the verdict.
        recorded: the recorded log itself (``against``), or None; :meth:`plot` draws it.
    """

    plant: str
    controller: dict[str, Any]
    engines: tuple[str, ...]
    statuses: dict[str, str]
    messages: dict[str, str]
    trajectories: dict[str, "Trajectory"]
    metrics: dict[str, dict[str, float]]
    tolerances: Tolerances
    comparison: Comparison
    _deviations: dict[tuple[str, str, str], TrajectoryDeviation] = field(default_factory=dict, repr=False)
    against: dict[str, TrajectoryDeviation] = field(default_factory=dict)
    recorded: "Trajectory | None" = field(default=None, repr=False)

    # -- the verdict
    @property
    def engine_independent(self) -> bool | None:
        """True (every engine that ran agrees within the tolerances), False (evidence of a disagreement) or None
        (could not compare: fewer than two engines ran, or one engine has no result and the others agree)."""
        return self.comparison.engine_independent

    @property
    def verdict(self) -> str:
        """``"engine-independent"``, ``"engine-dependent"`` or ``"unknown"``."""
        return self.comparison.verdict

    @property
    def reasons(self) -> list[str]:
        """The rules that decided, in order (also when the engines agree), ending with the samples compared."""
        return list(self.comparison.reasons)

    @property
    def outcome(self) -> str:
        """What the controller did, whether or not the engines agree: ``"tracked"`` (every engine that ran
        tracked, :func:`harness.verdict.metrics.tracking_metrics`), ``"not_tracking"`` (stable but outside the band at
        the
        deadline), ``"diverged"``, ``"mixed"`` (the engines differ), or ``"unknown"`` (no engine ran). Engines
        without a trajectory take no part (see :func:`harness.verdict.metrics.group_outcome`)."""
        return self.comparison.outcome

    @property
    def samples(self) -> int:
        """How many time samples the verdict compared (the fewest of any engine pair; 0 without a pair)."""
        return int(self.comparison.samples)

    @property
    def pairs(self) -> list[dict[str, Any]]:
        """One row per engine pair that ran: engine_a, engine_b, q_max_dev (rad), q_rms_dev (rad),
        q_max_rel_dev (over max(1 rad, |q|)), samples."""
        return [dict(p) for p in self.comparison.pairs]

    @property
    def worst_pair(self) -> tuple[str, str] | None:
        """The engine pair with the largest max |q_a - q_b| (None with fewer than two trajectories)."""
        worst, best = None, -math.inf
        for pair in self.comparison.pairs:
            if math.isfinite(pair["q_max_dev"]) and pair["q_max_dev"] >= best:
                worst, best = (pair["engine_a"], pair["engine_b"]), pair["q_max_dev"]
        return worst

    @property
    def worst_q_dev(self) -> float:
        """max over engine pairs, time and joints of |q_a - q_b| (rad); 0.0 with fewer than two trajectories."""
        return float(self.comparison.worst_q_dev)

    # -- deviations over time
    def deviation(self, engine_a: str, engine_b: str, quantity: str = "q") -> TrajectoryDeviation:
        """``engine_a``'s ``quantity`` minus ``engine_b``'s over time (see :func:`compare_trajectories`)."""
        for engine in (engine_a, engine_b):
            if engine not in self.trajectories:
                ran = ", ".join(self.trajectories) or "none"
                raise CrossValidationError(
                    f"engine {engine!r} has no trajectory here "
                    f"({self.statuses.get(engine, 'not asked for')}); engines that ran: {ran}"
                )
        key = (engine_a, engine_b, quantity)
        if key not in self._deviations:
            self._deviations[key] = compare_trajectories(
                self.trajectories[engine_a], self.trajectories[engine_b], quantity
            )
        return self._deviations[key]

    def deviations(self, quantity: str = "q") -> dict[tuple[str, str], TrajectoryDeviation]:
        """(engine_a, engine_b) -> deviation over time, for every pair of engines that ran."""
        return {(a, b): self.deviation(a, b, quantity) for a, b in itertools.combinations(self.trajectories, 2)}

    # -- tables
    def to_frame(self) -> "pd.DataFrame":
        """Every engine's trajectory in long format: one row per (engine, tick, joint) with the columns of
        :meth:`harness.Trajectory.to_frame` (plant, engine, t, joint, q, qd, q_ref, error, tau_cmd, tau, ...)."""
        import pandas as pd

        frames = [trajectory.to_frame() for trajectory in self.trajectories.values()]
        return (
            pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["plant", "engine", "t", "joint"])
        )

    def deviation_frame(self, quantity: str = "q") -> "pd.DataFrame":
        """Pairwise deviations in long format: engine_a, engine_b, t (s), joint, deviation (a - b)."""
        import pandas as pd

        frames = []
        for (a, b), dev in self.deviations(quantity).items():
            k, n = dev.difference.shape
            frames.append(
                pd.DataFrame(
                    {
                        "engine_a": a,
                        "engine_b": b,
                        "t": np.repeat(dev.t, n),
                        "joint": np.tile(np.array(dev.joints, dtype=object), k),
                        "deviation": dev.difference.ravel(),
                    }
                )
            )
        return (
            pd.concat(frames, ignore_index=True)
            if frames
            else pd.DataFrame(columns=["engine_a", "engine_b", "t", "joint", "deviation"])
        )

    def metrics_frame(self) -> "pd.DataFrame":
        """Per-engine metrics in long format: engine, status, metric, value."""
        import pandas as pd

        rows = [
            {"engine": e, "status": self.statuses[e], "metric": name, "value": value}
            for e in self.engines
            for name, value in self.metrics.get(e, {}).items()
        ]
        return pd.DataFrame(rows, columns=["engine", "status", "metric", "value"])

    # -- reading it
    def summary(self) -> str:
        """A few lines: the verdict, the reasons, every pair's deviation and every engine's status."""
        head = (
            f"controller {self.controller.get('name', '?')!r} on plant {self.plant!r}: {self.verdict} "
            f"(engines {', '.join(self.engines)}; q_max_dev {self.tolerances.q_max_dev:.3g} rad)"
        )
        lines = [head, *(f"  - {reason}" for reason in self.reasons), f"outcome: {self._outcome_text()}"]
        worst = self.worst_pair
        if worst is not None:
            lines.append(f"worst pair: {self.deviation(*worst).describe()}")
        if self.comparison.pairs:
            width = max(len(f"{p['engine_a']}-{p['engine_b']}") for p in self.comparison.pairs)
            lines.append("pairwise max |q_a - q_b| (rad):")
            lines += [
                f"  {p['engine_a'] + '-' + p['engine_b']:<{width}}  {p['q_max_dev']:.3g}" for p in self.comparison.pairs
            ]
        if self.against:
            lines.append(f"against the log (max |q - q_log| (rad), {AGAINST_RESAMPLE} interpolation):")
            lines += [f"  {deviation.describe()}" for deviation in self.against.values()]
        lines.append(
            "statuses: "
            + ", ".join(
                f"{e}={s}" + (f" ({self.messages[e]})" if self.messages.get(e) else "")
                for e, s in self.statuses.items()
            )
        )
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        worst = "-".join(self.worst_pair) if self.worst_pair else None
        return shorten(
            f"CrossValidation(plant={self.plant!r}, controller={self.controller.get('name', '?')!r}, "
            f"verdict={self.verdict!r}, outcome={self.outcome!r}, worst_pair={worst!r}, "
            f"worst_q_dev={self.worst_q_dev:.3g}, samples={self.samples}, engines={','.join(self.engines)!r})"
        )

    def _repr_html_(self) -> str:
        header = ["engine", "status", "samples", "outcome", "max |q - q_other| (rad)"]
        if self.against:
            header += ["max |q - q_log| (rad)", "interpolation error (rad)"]
        rows = []
        for engine in self.engines:
            trajectory = self.trajectories.get(engine)
            worst = [p["q_max_dev"] for p in self.comparison.pairs if engine in (p["engine_a"], p["engine_b"])]
            row = [
                engine,
                self.statuses[engine],
                len(trajectory.t) if trajectory is not None else 0,
                self.comparison.outcomes.get(engine) or "",
                max(worst) if worst else "",
            ]
            if self.against:
                log = self.against.get(engine)
                row += [log.max_abs, log.interpolation_error] if log is not None else ["", ""]
            rows.append(row)
        worst_pair = " vs ".join(self.worst_pair) if self.worst_pair else "none"
        notes = [
            f"outcome: {self.outcome}; worst pair {worst_pair}: {self.worst_q_dev:.3g} rad "
            f"(q_max_dev {self.tolerances.q_max_dev:.3g} rad); {self.samples} samples compared"
        ]
        title = f"{self.plant}, controller {self.controller.get('name', '?')}: {self.verdict}"
        return html_table(title, header, rows, notes)

    def assert_engine_independent(self) -> None:
        """Raise AssertionError, with :meth:`summary` as the message, unless the engines agree (a verdict of
        "unknown" fails too: independence was not shown). It says nothing about whether the controller works
        (engines that all diverge alike agree): see :meth:`assert_tracks`."""
        if self.engine_independent is not True:
            raise AssertionError(self.summary())

    def assert_tracks(self) -> None:
        """Raise AssertionError, naming the outcome and each engine's, with :meth:`summary` below, unless the
        outcome is "tracked" (every engine that ran tracked the reference; "unknown" fails too)."""
        if self.outcome != "tracked":
            raise AssertionError(f"the controller does not track: outcome {self._outcome_text()}\n{self.summary()}")

    def _outcome_text(self) -> str:
        """``"diverged (dart=diverged, mujoco=diverged)"``: the outcome and each engine's (its status if none)."""
        each = ", ".join(f"{e}={o or self.statuses.get(e, '?')}" for e, o in self.comparison.outcomes.items())
        return f"{self.outcome} ({each})"

    def plot(self, joints: Sequence[str] | None = None) -> "Figure":
        """A matplotlib Figure: top row, each joint's error q - q_ref (rad) on every engine; bottom, max over
        joints of |q_a - q_b| (rad) for every engine pair, on a log scale with the ``q_max_dev`` line.

        With a recorded log (``cross_validate(..., against=log)``) the log is drawn too, as markers labelled
        "recorded": its error q_log - q_ref in the top row (the log's own q_ref where it has one, else the first
        engine's reference interpolated linearly onto the log's times), and each engine's max over joints of
        |q - q_log| in the bottom panel with its interpolation error.

        ``joints`` chooses which joints get a panel (default every joint, up to 6; beyond that the 6 with the
        largest error). Uses no pyplot state (safe in tests; notebooks show the returned figure).
        """
        from harness.crossval_view import plot_cross_validation

        return plot_cross_validation(self, joints)


def cross_validate(
    plant: "Plant | str",
    controller: "Controller",
    *,
    q_ref: Any,
    duration: float,
    engines: Sequence[str] | None = None,
    tolerances: Tolerances | Mapping[str, float] | None = None,
    executor: str | None = None,
    workers: int | None = None,
    against: "Trajectory | None" = None,
    **loop: Any,
) -> CrossValidation:
    """Run the same closed-loop case on each engine and judge whether they agree.

    Args:
        plant: a :class:`plants.Plant` or a registered plant name.
        controller: any controller (``reset`` is called before each engine's run, so one instance serves all).
        q_ref: the reference (rad), as for :func:`harness.simulate`.
        duration: simulated time (s).
        engines: engine names (default ``harness.engine_names()``: every registered simulator).
        tolerances: :class:`harness.verdict.metrics.Tolerances`, or a mapping of its fields (default ``Tolerances()``:
            1e-8 rad, the agreement of engines set up alike on a contact-free plant).
        executor: None runs the engines one after another in this process; ``"serial"``, ``"process"`` or
            ``"dask"`` runs them through :func:`harness.run.executors.make_executor` (``workers`` processes). With
            an executor the controller and ``q_ref`` must be picklable (no lambdas).
        against: a recorded log (a :class:`harness.Trajectory`, e.g. from :meth:`harness.Trajectory.from_csv`)
            with the plant's joints: each engine's run is also compared with it,
            ``compare_trajectories(run, log, resample=AGAINST_RESAMPLE)``, into ``result.against`` (the log may
            have another rate; the deviation states the interpolation error it adds). It leaves the verdict alone.
        **loop: every other keyword of :func:`harness.simulate` (``dt``, ``control_dt``, ``q0``, ``torque_limits``,
            ``noise_std``, ``seed``, engine settings, ...), the same on every engine.

    An engine that cannot run the case is recorded, not raised: ``"unsupported"`` (a capability it lacks),
    ``"model_mismatch"`` (it does not hold the plant's reference model) or ``"error"`` (it cannot be built);
    the verdict is then "unknown" unless the others already disagree. Settings that are wrong on any engine
    (``harness.sim.loop.LoopError``) and exceptions of the controller itself are raised.
    """
    import plants as plants_pkg
    from harness.engines import engine_names
    from harness.engines import engines as engine_registry

    if isinstance(plant, str):
        plant = plants_pkg.get(plant)
    names = _engine_list(engines, engine_names, engine_registry)
    tol = _tolerances(tolerances)
    if against is not None:
        _check_log(against, plant)
    tasks = [_EngineRun(plant, name, controller, q_ref, float(duration), dict(loop)) for name in names]
    if executor is None:
        outcomes = {task.engine: _run_engine(task) for task in tasks}
    else:
        from harness.run.executors import make_executor

        runner = make_executor(executor, workers)
        outcomes = {task.engine: outcome for task, outcome in runner.run(_run_engine_caught, tasks, _crashed)}
        failed = {e: o for e, o in outcomes.items() if o.raised}
        if failed:
            detail = "; ".join(f"{e}: {o.message}" for e, o in failed.items())
            raise RuntimeError(f"cross_validate: the case raised on {', '.join(failed)}: {detail}")
    result = _judge(plant, controller, names, outcomes, tol)
    if against is not None:
        result.recorded = against
        result.against = {
            engine: compare_trajectories(run, against, resample=AGAINST_RESAMPLE)
            for engine, run in result.trajectories.items()
        }
    return result


def _check_log(log: Any, plant: Any) -> None:
    """Refuse, before any engine runs, a log that is not a trajectory of the plant's joints."""
    if not all(hasattr(log, name) for name in ("t", "joints", "q")):
        raise CrossValidationError(
            f"against = {type(log).__name__}; give a harness.Trajectory (e.g. Trajectory.from_csv(path, joints=...))"
        )
    if tuple(log.joints) != tuple(plant.joints):
        raise CrossValidationError(
            f"against: the log's {len(log.joints)} joints {list(log.joints)} are not the {len(plant.joints)} joints "
            f"of plant {plant.name!r}, {list(plant.joints)}; read the log with joints={list(plant.joints)!r} "
            "(its columns in that order) or pass the plant it was recorded on"
        )


@dataclass(frozen=True)
class _EngineRun:
    plant: Any
    engine: str
    controller: Any
    q_ref: Any
    duration: float
    loop: dict[str, Any]


@dataclass
class _Outcome:
    status: str
    trajectory: Any = None
    message: str = ""
    raised: bool = False  # an exception that is not the engine's (the controller's, the settings'): re-raised


def _run_engine(task: _EngineRun) -> _Outcome:
    """One engine's run; engine failures become statuses, anything else propagates."""
    from harness.checks.model_check import ModelMismatchError
    from harness.engines import EngineError, UnsupportedFeatureError
    from harness.sim.loop import simulate

    try:
        trajectory = simulate(
            task.plant, task.engine, task.controller, q_ref=task.q_ref, duration=task.duration, **task.loop
        )
    except UnsupportedFeatureError as exc:
        return _Outcome(STATUS_UNSUPPORTED, message=str(exc))
    except ModelMismatchError as exc:
        return _Outcome(STATUS_MODEL_MISMATCH, message=str(exc))
    except EngineError as exc:
        return _Outcome(STATUS_ERROR, message=f"{type(exc).__name__}: {exc}")
    except Exception as exc:
        exc.add_note(f"(cross_validate: while running engine {task.engine!r})")
        raise
    return _Outcome(trajectory.status, trajectory, trajectory.message)


def _run_engine_caught(task: _EngineRun) -> _Outcome:
    """_run_engine for an executor: an exception comes back as an outcome, re-raised in the caller."""
    try:
        return _run_engine(task)
    except Exception as exc:
        return _Outcome(STATUS_ERROR, message=f"{type(exc).__name__}: {exc}", raised=True)


def _crashed(task: _EngineRun, message: str) -> _Outcome:
    return _Outcome(STATUS_ERROR, message=f"the worker running it died: {message}")


def _engine_list(engines, engine_names, registry) -> list[str]:
    names = list(engine_names() if engines is None else ([engines] if isinstance(engines, str) else engines))
    known = set(registry())
    for name in names:
        if name not in known:
            raise CrossValidationError(f"unknown engine {name!r}; registered engines: {', '.join(sorted(known))}")
    if len(set(names)) != len(names):
        raise CrossValidationError(f"engines = {names} lists an engine twice")
    if not names:
        raise CrossValidationError("engines is empty; give at least two engine names to compare")
    return names


def _tolerances(tolerances) -> Tolerances:
    if tolerances is None:
        return Tolerances()
    if isinstance(tolerances, Tolerances):
        return tolerances
    if isinstance(tolerances, Mapping):
        valid = set(Tolerances.__dataclass_fields__)
        unknown = sorted(set(tolerances) - valid)
        if unknown:
            raise CrossValidationError(f"unknown tolerance {unknown[0]!r}; valid: {', '.join(sorted(valid))}")
        return Tolerances(**tolerances)
    raise CrossValidationError(
        f"tolerances = {tolerances!r}; give a harness.verdict.metrics.Tolerances or a mapping of its fields"
    )


def _judge(plant, controller, names: list[str], outcomes: Mapping[str, _Outcome], tol: Tolerances) -> CrossValidation:
    trajectories = {e: outcomes[e].trajectory for e in names if outcomes[e].status in COMPARABLE_STATUSES}
    metrics = {e: case_metrics(t, t.settings["loop"]["torque_limits"]) for e, t in trajectories.items()}
    stand_ins = {
        e: trajectories.get(e) or SimpleNamespace(status=outcomes[e].status, q=np.zeros((0, plant.n)), status_time=None)
        for e in names
    }
    describe = controller.describe() if hasattr(controller, "describe") else {"name": type(controller).__name__}
    comparison = compare_group(f"{plant.name}/{describe.get('name', '?')}", stand_ins, metrics, tol)
    return CrossValidation(
        plant=plant.name,
        controller=describe,
        engines=tuple(names),
        statuses={e: outcomes[e].status for e in names},
        messages={e: outcomes[e].message for e in names},
        trajectories=trajectories,
        metrics=metrics,
        tolerances=tol,
        comparison=comparison,
    )


__all__ = [
    "CrossValidation",
    "CrossValidationError",
    "QUANTITIES",
    "TrajectoryDeviation",
    "compare_trajectories",
    "cross_validate",
]
