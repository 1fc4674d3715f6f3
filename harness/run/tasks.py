"""The units of work an executor runs, and what a worker does with them: a case (:class:`CaseTask`) or a batch of
compatible cases run in lock-step (:class:`BatchTask`), simulated, measured and stored, each giving its
``cases.parquet`` row. Nothing here raises for a failing case: its status says what happened.

Flow: ``run_batch`` (or ``run_case``) -> ``harness.simulate_batch`` / ``harness.simulate`` -> ``case_metrics`` ->
``RunFolder.save_case`` -> ``summary_row``. A batch whose worker died or timed out gives :class:`RerunBatch`.
"""

from __future__ import annotations

import math
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, fields
from typing import Any, Callable, Iterator

from harness.results.status import Status
from harness.results.store import RunFolder, StoreError
from harness.run.timing import timed
from harness.spec.cases import CaseSpec

#: settings["loop"]["batch"] of a case run alone, through ``harness.simulate`` (the path before batching).
SINGLE_RUN = {"size": 1, "path": "per-case", "stepping": "Engine.step"}


@dataclass(frozen=True)
class CaseTask:
    """Everything a worker needs for one case (picklable: the Plant is a frozen dataclass)."""

    case: CaseSpec
    plant: Any
    out_dir: str
    #: user modules (``--import``) a worker imports before it runs the case (``harness.plugins.imported``)
    imports: tuple[str, ...] = ()


@dataclass(frozen=True)
class BatchTask:
    """Cases a worker runs together in one ``harness.simulate_batch`` (one case: ``run_case``, as before). All
    share plant, engine and ``batch_arguments`` (dt, control_dt, engine settings, log_every)."""

    tasks: tuple[CaseTask, ...]
    #: for a case rerun alone after its batch's worker died or timed out: what happened to the batch
    rerun_after: str | None = None

    @property
    def size(self) -> int:
        return len(self.tasks)


def per_case_arguments() -> tuple[str, ...]:
    """The ``harness.simulate`` arguments each case of a batch has its own: the fields of
    ``harness.sim.batch.BatchCase`` but its controller (reference, start, limits, noise, seed, duration)."""
    from harness.sim.batch import BatchCase

    return tuple(f.name for f in fields(BatchCase) if f.name != "controller")


def batch_arguments(case: CaseSpec) -> dict[str, Any]:
    """The keyword arguments of ``harness.simulate_batch`` that ``case`` shares with every case of its batch: all of
    ``CaseSpec.simulate_kwargs`` but the per-case ones (``per_case_arguments``: so dt, control_dt and the engine
    settings), and ``log_every``. With the plant and the engine they are the batch key
    (``harness.run.batching.batch_key``)."""
    own = per_case_arguments()
    shared = {key: value for key, value in case.simulate_kwargs().items() if key not in own}
    return {**shared, "log_every": case.scenario.log_every}


def _import_user_modules(task: CaseTask) -> None:
    """In a worker that did not fork from the CLI (Dask): the user's modules, so their registrations exist."""
    if task.imports:
        from harness.plugins import import_user_modules

        import_user_modules(list(task.imports))


def simulate_task(task: CaseTask):
    """The trajectory of one case, run exactly as the runner runs a case alone (``simxval replay`` uses it): the
    per-case loop, or the batched loop for a decimated log; model-free gain warnings stay quiet."""
    import warnings

    import controllers

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", controllers.GammaWarning)
        _import_user_modules(task)
        return _simulate(task)


def case_record(case: CaseSpec) -> dict[str, Any]:
    """The start of a case's ``case.json`` record: its ids, its spec, no metrics yet."""
    return {"case_id": case.case_id, "group_id": case.group_id, "spec": case.to_dict(), "metrics": {}}


def _simulate(task: CaseTask):
    """One case alone: ``CaseSpec.run`` (``harness.simulate``), or the batched loop for a decimated log."""
    if task.case.scenario.log_every != 1:
        return _simulate_batch([task])[0]
    trajectory = task.case.run(task.plant, check_model=False)
    trajectory.settings["loop"]["batch"] = dict(SINGLE_RUN)
    return trajectory


def _simulate_batch(tasks: list[CaseTask]) -> list:
    """The cases of one batch through ``harness.simulate_batch`` (controllers built from their specs)."""
    from harness.sim.batch import BatchCase, simulate_batch

    first = tasks[0].case
    own = per_case_arguments()
    cases = []
    for task in tasks:
        kwargs = task.case.simulate_kwargs()
        cases.append(BatchCase(controller=task.case.controller.build(), **{key: kwargs[key] for key in own}))
    return simulate_batch(tasks[0].plant, first.engine, cases, check_model=False, **batch_arguments(first))


def _store(task: CaseTask, trajectory, wall_time_s: float, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Store one case's trajectory (or, with ``trajectory`` None, the failure in ``extra``); its cases.parquet row."""
    from harness.verdict.metrics import case_metrics

    record = case_record(task.case)
    frame = None
    if trajectory is not None:
        record.update(
            status=trajectory.status,
            status_time=trajectory.status_time,
            message=trajectory.message,
            metrics=case_metrics(trajectory, trajectory.settings["loop"]["torque_limits"], task.case.scenario.tracking),
            settings=trajectory.settings,
            provenance=trajectory.provenance,
        )
        with timed("store"):  # the long-format table is the store's
            frame = trajectory.to_table()
    record.update(extra or {})
    record["wall_time_s"] = wall_time_s
    with timed("store"):
        handed = frame is not None and _files_writer is not None and _files_writer(task.out_dir, record, frame)
    return summary_row(record) if handed else store_here(task.out_dir, record, frame)


def store_here(out_dir: str, record: dict[str, Any], frame: Any) -> dict[str, Any]:
    """Write a case's files in this process (``RunFolder.save_case``: ``frame`` the trajectory's table, or None) and
    return its cases.parquet row; a store that fails makes the case's status an error, saying why."""
    try:
        with timed("store"):
            RunFolder(out_dir).save_case(record, frame)
    except StoreError as exc:  # a full disk or a vanished folder: report it, keep the sweep going
        record.update(status=Status.ERROR, message=f"could not store the case: {exc}", metrics={})
    return summary_row(record)


#: Who writes the cases' files: None, this process (``store_here``); or, while :func:`files_written_by` holds, a
#: function (out dir, record, trajectory table) -> whether it took the case's files to write them itself.
_files_writer: Callable[[str, dict[str, Any], Any], bool] | None = None


@contextmanager
def files_written_by(writer: Callable[[str, dict[str, Any], Any], bool] | None) -> Iterator[None]:
    """While the block runs, ``_store`` hands each case's trajectory and case.json to ``writer`` (the serial run's
    early worker, ``harness.report.early.EarlyFigures.store``), which writes them in its own process; the case's
    cases.parquet row is the same, and the caller stores whatever ``writer`` did not confirm (``store_here``). Only
    for tasks run in this process (the serial executor): a forked worker must not inherit it."""
    global _files_writer
    previous, _files_writer = _files_writer, writer
    try:
        yield
    finally:
        _files_writer = previous


def run_case(task: CaseTask, rerun_after: str | None = None) -> dict[str, Any]:
    """Run one case and store it; never raises for a failing case (the status says what happened).
    ``rerun_after``: the error of the batch this case was rerun from, recorded in its batch settings."""
    import warnings

    import controllers
    from harness.engines import UnsupportedFeatureError
    from harness.results.provenance import provenance

    started = time.perf_counter()
    trajectory, extra = None, None
    try:
        # the parent has already warned once per controller (gamma_warnings) and checked the model; workers stay quiet
        warnings.simplefilter("ignore", controllers.GammaWarning)
        _import_user_modules(task)
        trajectory = _simulate(task)
        if rerun_after is not None:
            trajectory.settings["loop"]["batch"]["rerun_after"] = rerun_after
    except UnsupportedFeatureError as exc:
        extra = {"status": Status.UNSUPPORTED, "message": str(exc), "provenance": provenance()}
    except Exception as exc:  # fault isolation: one failing case never stops the sweep
        extra = {
            "status": Status.ERROR,
            "message": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "provenance": provenance(),
        }
    return _store(task, trajectory, time.perf_counter() - started, extra)


def run_batch(batch: BatchTask) -> list[dict[str, Any]]:
    """Run the cases of ``batch`` in lock-step and store each; their cases.parquet rows, in order. Never raises for
    a failing case: when the batch as a whole fails (a controller or engine raising, a case that cannot be built),
    each of its cases is rerun alone (``run_case``), so only the failing one keeps its error."""
    import warnings

    import controllers

    if batch.size == 1:
        return [run_case(batch.tasks[0], rerun_after=batch.rerun_after)]
    started = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", controllers.GammaWarning)
            _import_user_modules(batch.tasks[0])
            trajectories = _simulate_batch(list(batch.tasks))
    except Exception as exc:  # fault isolation: rerun one by one
        why = f"its batch: {type(exc).__name__}: {exc}"
        return [run_case(task, rerun_after=why) for task in batch.tasks]
    share = (time.perf_counter() - started) / batch.size
    # wall time: the batch's, shared out (case.json keeps the batch's whole time too)
    return [
        _store(task, trajectory, share, {"batch_wall_time_s": share * batch.size})
        for task, trajectory in zip(batch.tasks, trajectories)
    ]


class RerunBatch:
    """What ``crashed_batch`` gives for a batch of several cases whose worker died or timed out: rerun its cases."""

    def __init__(self, message: str) -> None:
        self.message = message


def crashed_batch(batch: BatchTask, message: str) -> list[dict[str, Any]] | RerunBatch:
    """A batch whose worker died or timed out: one case is stored as crashed (``crashed_case``); the cases of a
    larger batch are rerun one by one afterwards, each with its own crash isolation and timeout."""
    if batch.size == 1:
        return [crashed_case(batch.tasks[0], message)]
    return RerunBatch(message)


def crashed_case(task: CaseTask, message: str) -> dict[str, Any]:
    """The record of a case whose worker died or timed out; stored like any other case."""
    from harness.results.provenance import provenance

    record = {
        **case_record(task.case),
        "status": Status.ERROR,
        "message": message,
        "provenance": provenance(),
        "wall_time_s": math.nan,
    }
    try:
        RunFolder(task.out_dir).save_case(record)
    except StoreError:
        pass  # the row still reaches cases.parquet, whose write reports the disk problem
    return summary_row(record)


def mismatched_case(folder: RunFolder, case: CaseSpec, check: Any) -> dict[str, Any]:
    """Store ``case`` as never run because its engine does not hold the plant's model (``check``: the failed
    ``harness.checks.model_check.ModelCheck``); its cases.parquet row."""
    from harness.results.provenance import provenance

    record = {
        **case_record(case),
        "status": Status.MODEL_MISMATCH,
        "message": check.message,
        "model_check": check.to_dict(),
        "provenance": provenance(),
        "wall_time_s": 0.0,
    }
    folder.save_case(record)
    return summary_row(record)


def summary_row(record: dict[str, Any]) -> dict[str, Any]:
    """The ``cases.parquet`` row of a stored case record."""
    import json

    from harness.verdict.metrics import tracking_label

    case = CaseSpec.from_dict(record["spec"])
    scenario, controller = case.scenario, case.controller
    limits = scenario.torque_limits
    row = {
        "case_id": record["case_id"],
        "group_id": record["group_id"],
        "experiment": case.experiment,
        "scenario": scenario.name,
        "plant": scenario.plant,
        "controller": controller.label,
        "controller_type": controller.type,
        "params": json.dumps(dict(controller.params), sort_keys=True),
        "grid_point": json.dumps(dict(controller.grid_point), sort_keys=True),
        "torque_limits": limits if isinstance(limits, str) else json.dumps(list(limits)),
        "noise_std": scenario.noise_std,
        "quantization": scenario.quantization,
        "dt": scenario.dt,
        "control_dt": scenario.control_dt,
        "seed": case.seed,
        "engine": case.engine,
        "status": record.get("status", Status.ERROR),
        "status_time": record.get("status_time"),
        "message": record.get("message", ""),
        # "tracked" / "not tracking" (harness.verdict.metrics.tracking_metrics), "" for a case without a run
        "tracking": tracking_label(record.get("metrics", {}).get("tracked")),
        "model_knowledge": (
            json.dumps(dict(controller.model_knowledge), sort_keys=True) if controller.model_knowledge else ""
        ),
    }  # wall time stays in case.json: cases.parquet is a pure function of the specs and seeds
    for key, value in record.get("metrics", {}).items():
        row[key] = value
    return row
