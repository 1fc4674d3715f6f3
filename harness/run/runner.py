"""Running an experiment: a model check per (plant, engine), cases through an executor, stored as they
finish, then compared and reported.

The output folder's layout belongs to :mod:`harness.results.store`. A run:

1. claims the folder for its experiment (a folder holding another experiment is refused unless ``force``);
2. checks, once per (plant, engine) pair, that the engine holds the plant's reference model
   (:mod:`harness.checks.model_check`); the cases of a pair that fails are stored with status ``"model_mismatch"``
   and its figures, and never compared;
3. runs every other case (with ``resume``: every case not already finished and whole) and stores it;
4. writes ``cases.parquet`` (also when interrupted), the audit if asked, the verdicts and the report.
"""

from __future__ import annotations

import json
import math
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from harness.checks.model_check import STATUS_MODEL_MISMATCH
from harness.results.store import (
    AUDIT_FILE,
    CASES_TABLE,
    COMPARISONS_TABLE,
    VERDICTS_TABLE,
    RunFolder,
    StoreError,
    holds_case,
)
from harness.spec.cases import CaseSpec
from harness.spec.experiment import Experiment

STATUS_UNSUPPORTED = "unsupported"
STATUS_ERROR = "error"
#: A case whose stored trajectory is missing or damaged (reported by the comparison, never stored).
STATUS_UNREADABLE = "unreadable"
MODEL_CHECK_FILE = "model_check.json"


@dataclass(frozen=True)
class CaseTask:
    """Everything a worker needs for one case (picklable: the Plant is a frozen dataclass)."""

    case: CaseSpec
    plant: Any
    out_dir: str
    #: user modules (``--import``) a worker imports before it runs the case (``harness.plugins.imported``)
    imports: tuple[str, ...] = ()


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


def _record(case: CaseSpec) -> dict[str, Any]:
    return {"case_id": case.case_id, "group_id": case.group_id, "spec": case.to_dict(), "metrics": {}}


#: The largest batch the runner makes by itself (``--batch auto``): past it the per-tick Python cost is already
#: below a tenth of an engine step, while the engines' memory keeps growing (and caches cool: 64 DART worlds step
#: about 20 % slower each than 16 do, on this kind of machine).
MAX_BATCH = 64
#: The smallest group of compatible cases ``--batch auto`` runs as a batch: the batched loop's own cost per tick
#: is about that of two cases alone (pendulum3, MuJoCo: a batch of 2 takes 0.95 of the time of 2 cases alone, a
#: batch of 10 0.52). Constrained plants run alone under auto: their controller's Jacobians are per case either
#: way (fourbar on DART: a batch of 2 took 5.1 s, the 2 cases alone 2.9 s).
AUTO_MIN_BATCH = 4
#: Bytes the logs of one automatic batch may take (``--batch auto`` makes smaller batches of long cases).
BATCH_LOG_BUDGET = 256e6
#: Seconds of work one automatic batch may hold (estimated, ``estimated_case_s``). The cases of a lock-step batch all
#: finish, and are stored, at its end, so an interrupt (Ctrl-C, SIGTERM) loses at most this much work per worker.
#: (Unsized, Ctrl-C 20 s into a sweep of 192 cases kept none of them: all were in running batches, issue 19.)
BATCH_WORK_BUDGET_S = 2.0
#: Estimated wall time (s) of one case's physics step inside a batch: CASE_STEP_S + JOINT_STEP_S x joints.
#: Measured with 16 cases a batch on a 2-core machine (this version): 4-18 us a case-step on pendulum3 (3 joints,
#: MuJoCo fastest, Drake slowest), 7-16 us on pendulum1, 10-42 us on kinova (6 joints, computed torque); the
#: estimate (34, 18 and 58 us) is above each, so a batch rarely holds more than BATCH_WORK_BUDGET_S. Outlier:
#: arm4 on Drake, model-free, 95 us (twice the estimate).
CASE_STEP_S = 10e-6
JOINT_STEP_S = 8e-6
#: settings["loop"]["batch"] of a case run alone, through ``harness.simulate`` (the path before batching).
SINGLE_RUN = {"size": 1, "path": "per-case", "stepping": "Engine.step"}


@dataclass(frozen=True)
class BatchTask:
    """Cases a worker runs together in one ``harness.simulate_batch`` (one case: ``run_case``, as before). All
    share plant, engine, dt, control_dt, engine settings and log_every."""

    tasks: tuple[CaseTask, ...]
    #: for a case rerun alone after its batch's worker died or timed out: what happened to the batch
    rerun_after: str | None = None

    @property
    def size(self) -> int:
        return len(self.tasks)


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
    shared = {
        key: value
        for key, value in first.simulate_kwargs().items()
        if key not in ("q_ref", "q0", "qd0", "torque_limits", "noise_std", "quantization", "seed", "duration")
    }
    cases = []
    for task in tasks:
        kwargs = task.case.simulate_kwargs()
        cases.append(
            BatchCase(
                controller=task.case.controller.build(),
                q_ref=kwargs["q_ref"],
                q0=kwargs["q0"],
                qd0=kwargs["qd0"],
                torque_limits=kwargs["torque_limits"],
                noise_std=kwargs["noise_std"],
                quantization=kwargs["quantization"],
                seed=kwargs["seed"],
                duration=kwargs["duration"],
            )
        )
    return simulate_batch(
        tasks[0].plant, first.engine, cases, check_model=False, log_every=first.scenario.log_every, **shared
    )


def _store(task: CaseTask, trajectory, wall_time_s: float, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Store one case's trajectory (or, with ``trajectory`` None, the failure in ``extra``); its cases.parquet row."""
    from harness.verdict.metrics import case_metrics

    record = _record(task.case)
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
        frame = trajectory.to_frame()
    record.update(extra or {})
    record["wall_time_s"] = wall_time_s
    try:
        RunFolder(task.out_dir).save_case(record, frame)
    except StoreError as exc:  # a full disk or a vanished folder: report it, keep the sweep going
        record.update(status=STATUS_ERROR, message=f"could not store the case: {exc}", metrics={})
    return summary_row(record)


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
        extra = {"status": STATUS_UNSUPPORTED, "message": str(exc), "provenance": provenance()}
    except Exception as exc:  # fault isolation: one failing case never stops the sweep
        extra = {
            "status": STATUS_ERROR,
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


class _Rerun:
    """What ``crashed_batch`` gives for a batch of several cases whose worker died or timed out: rerun its cases."""

    def __init__(self, message: str) -> None:
        self.message = message


def crashed_batch(batch: BatchTask, message: str) -> list[dict[str, Any]] | _Rerun:
    """A batch whose worker died or timed out: one case is stored as crashed (``crashed_case``); the cases of a
    larger batch are rerun one by one afterwards, each with its own crash isolation and timeout."""
    if batch.size == 1:
        return [crashed_case(batch.tasks[0], message)]
    return _Rerun(message)


def _batch_key(task: CaseTask) -> str:
    """What the cases of one batch share: plant, engine, time steps, engine settings, log decimation."""
    s = task.case.scenario
    return json.dumps(
        [s.plant, s.plant_digest, s.urdf, task.case.engine, s.dt, s.control_dt, dict(s.engine_settings), s.log_every],
        sort_keys=True,
        default=str,
    )


def _vectorised(case: CaseSpec) -> bool:
    """Whether the case's controller (and its estimator) have a vectorised form (``controllers.batch``)."""
    import controllers
    from controllers.batch import vectorises

    try:
        cls = controllers.CONTROLLERS[case.controller.type]
        estimator = case.controller.params.get("estimator")
        name = estimator.get("name") if isinstance(estimator, dict) else estimator
        estimator_cls = controllers.ESTIMATORS[name] if isinstance(name, str) else None
    except (KeyError, ImportError, ValueError):
        return False
    return isinstance(cls, type) and vectorises(cls) and (estimator_cls is None or vectorises(estimator_cls))


def estimated_case_s(task: CaseTask) -> float:
    """Estimated wall time (s) of one case inside an automatic batch: its physics steps x the per-step cost."""
    s = task.case.scenario
    steps = s.duration / s.dt
    return steps * (CASE_STEP_S + JOINT_STEP_S * max(1, len(s.q0)))


def _log_bytes(task: CaseTask) -> float:
    s = task.case.scenario
    ticks = int(s.duration / s.control_dt + 1e-9) // s.log_every + 2
    return 7 * ticks * max(1, len(s.q0)) * 8.0


def make_batches(tasks: list[CaseTask], batch: int | str = "auto", workers: int = 1) -> list[BatchTask]:
    """Group ``tasks`` into batches of compatible cases (``_batch_key``).

    ``batch = 1``: one case per batch (today's path: ``harness.simulate``). ``batch = N``: every compatible case
    in batches of at most N (a controller without a vectorised form runs case by case inside its batch).
    ``"auto"``: the cases whose controller and estimator are vectorised, in batches of near-equal size with at most
    min(MAX_BATCH, ceil(cases / workers)) cases, BATCH_LOG_BUDGET bytes of logs and BATCH_WORK_BUDGET_S seconds of
    estimated work (``estimated_case_s``: an interrupt loses at most that per worker); the others alone, and so are
    the cases of a constrained plant and groups of fewer than AUTO_MIN_BATCH cases, which a batch would slow down.
    """
    if batch == 1:
        return [BatchTask((task,)) for task in tasks]
    auto = batch == "auto"
    limit = min(MAX_BATCH, max(1, math.ceil(len(tasks) / max(1, workers)))) if auto else int(batch)
    groups: dict[str, list[CaseTask]] = {}
    out: list[BatchTask] = []
    for task in tasks:
        if auto and (not _vectorised(task.case) or task.plant.constraints):
            out.append(BatchTask((task,)))
            continue
        groups.setdefault(_batch_key(task), []).append(task)
    for members in groups.values():
        if auto and len(members) < AUTO_MIN_BATCH:
            out += [BatchTask((task,)) for task in members]
            continue
        size = limit
        if auto:
            size = max(1, min(size, int(BATCH_LOG_BUDGET // max(_log_bytes(t) for t in members))))
            size = max(1, min(size, int(BATCH_WORK_BUDGET_S // max(estimated_case_s(t) for t in members))))
        count = math.ceil(len(members) / size)
        for i in range(count):  # near-equal parts, in the experiment's order
            part = members[i * len(members) // count : (i + 1) * len(members) // count]
            out.append(BatchTask(tuple(part)))
    # batches start in the order of their first case, so a sweep still runs (and stores) roughly in file order
    order = {id(task): i for i, task in enumerate(tasks)}
    return sorted(out, key=lambda b: order[id(b.tasks[0])])


def crashed_case(task: CaseTask, message: str) -> dict[str, Any]:
    """The record of a case whose worker died or timed out; stored like any other case."""
    from harness.results.provenance import provenance

    record = {
        **_record(task.case),
        "status": STATUS_ERROR,
        "message": message,
        "provenance": provenance(),
        "wall_time_s": math.nan,
    }
    try:
        RunFolder(task.out_dir).save_case(record)
    except StoreError:
        pass  # the row still reaches cases.parquet, whose write reports the disk problem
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
        "status": record.get("status", STATUS_ERROR),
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


@dataclass
class RunSummary:
    out_dir: Path
    cases: int
    ran: int
    skipped: int
    statuses: dict[str, int]
    groups: int
    independent: int
    report: Path | None
    wall_time_s: float
    failures: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    dependent: int = 0
    unknown: int = 0
    #: groups whose outcome differs from what the experiment declared (``harness.verdict.metrics.unexpected_outcomes``)
    unexpected: list[str] = field(default_factory=list)
    #: ids of stored cases an edited experiment no longer has, moved to OUT/retired by --resume
    retired: list[str] = field(default_factory=list)


def run_experiment(
    experiment: Experiment,
    out_dir: str | Path,
    *,
    engines: list[str] | None = None,
    executor: str = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    report: bool = True,
    case_timeout: float | None = None,
    batch: int | str = "auto",
    imports: Sequence[str] = (),
) -> RunSummary:
    """Run every case of ``experiment`` (narrowed to ``engines``), store it, compare and report.

    ``batch``: cases per batch run in lock-step by one worker (:func:`make_batches`): ``"auto"`` (the default),
    a number, or 1 for one case at a time through ``harness.simulate``. Resume, fault isolation, timeouts
    (``case_timeout`` per case; a batch gets the sum of its cases') and atomic writes stay per case.

    ``imports``: the user modules (``--import``) that register what the cases use; a worker that did not fork from
    this process (Dask) imports them before it runs a case.

    ``resume`` keeps every stored case that is finished and whole (see ``RunFolder.finished_record``) and runs
    the rest; on an edited experiment (same name, other cases) it keeps the cases whose ids are unchanged, runs the
    new ones and moves the others to ``OUT/retired`` (``RunSummary.retired``). ``force`` removes every result the
    folder held first. A folder in use by another run is refused (``RunFolder.lock``), and so is one holding a
    different experiment. Raises StoreError (one line) for an output folder that cannot be used.
    """
    batch = check_batch_size(batch)
    folder = RunFolder(out_dir)
    folder.check_usable()
    with folder.lock():
        return _run_experiment(
            experiment,
            folder,
            engines=engines,
            executor=executor,
            workers=workers,
            address=address,
            resume=resume,
            force=force,
            progress=progress,
            report=report,
            case_timeout=case_timeout,
            batch=batch,
            imports=imports,
        )


def _claim(folder: RunFolder, experiment: Experiment, cases: list[CaseSpec], *, force: bool, resume: bool) -> list[str]:
    """Make ``folder`` hold ``experiment`` (``RunFolder.claim``): adopt the cases of a folder written under the id
    scheme of 0.1, and with ``resume`` on an edited experiment retire the stored cases it no longer has. Returns
    the retired case ids."""
    from harness.spec.experiment import legacy_plant_digest

    info = folder.experiment_info()
    old_scheme = isinstance(info, dict) and "id_scheme" not in info
    how = folder.claim(
        experiment.experiment_id(),
        experiment.name,
        force=force,
        extend=resume,
        legacy_id=experiment.legacy_experiment_id() if old_scheme else None,
    )
    if how in ("legacy", "extended") and old_scheme:
        plants = experiment.plants()
        digests = {name: legacy_plant_digest(plant) for name, plant in plants.items()}
        renames = {}
        for case in cases:
            legacy_case, legacy_group = case.legacy_ids(digests[case.scenario.name])
            if legacy_case != case.case_id:
                renames[legacy_case] = {"case_id": case.case_id, "group_id": case.group_id, "spec": case.to_dict()}
        folder.adopt_cases(renames)
    if how == "extended":
        return folder.retire_cases({case.case_id for case in experiment.cases()})
    return []


def _run_experiment(
    experiment: Experiment,
    folder: RunFolder,
    *,
    engines: list[str] | None,
    executor: str,
    workers: int | None,
    address: str | None,
    resume: bool,
    force: bool,
    progress: bool,
    report: bool,
    case_timeout: float | None,
    batch: int | str,
    imports: Sequence[str],
) -> RunSummary:
    from harness.run.executors import ExecutorError, make_executor
    from harness.spec.cases import ID_SCHEME
    from harness.verdict.metrics import unexpected_outcomes

    started = time.perf_counter()
    out = folder.root
    folder.remove_temporaries()
    cases = experiment.cases(engines)
    plants_by_scenario = experiment.plants()
    experiment_id = experiment.experiment_id()
    retired = _claim(folder, experiment, cases, force=force, resume=resume)
    warnings = gamma_warnings(cases, plants_by_scenario, experiment.controllers)
    chosen_engines = list(dict.fromkeys(engines or experiment.engines))
    folder.write_experiment(
        {
            "experiment_id": experiment_id,
            "id_scheme": ID_SCHEME,
            "name": experiment.name,
            "source": experiment.source,
            "description": experiment.description,
            "engines": chosen_engines,
            "scenarios": experiment.scenarios,
            "controllers": experiment.controllers,
            "tolerances": experiment.tolerances,
            "seeds": experiment.seeds,
            "scenario_tolerances": {s["name"]: experiment.tolerances_for(s).to_dict() for s in experiment.scenarios},
        }
    )
    checks = model_checks(cases, plants_by_scenario)
    folder.write_json(MODEL_CHECK_FILE, [check.to_dict() for check in checks.values()])
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    from harness.plugins import portable

    imports = portable(list(imports))
    for case in cases:
        plant = plants_by_scenario[case.scenario.name]
        check = checks.get((plant.name, case.engine))
        if check is not None and check.ok is False:
            rows[case.case_id] = _store_mismatch(folder, case, check)
            continue
        record = folder.finished_record(case) if resume else None
        if record is not None and record["status"] != STATUS_MODEL_MISMATCH:
            rows[case.case_id] = summary_row(record)
        else:
            todo.append(CaseTask(case, plant, str(out), imports))
    from harness.run.executors import DEFAULT_CASE_TIMEOUT_S

    per_case_timeout = DEFAULT_CASE_TIMEOUT_S if case_timeout is None else case_timeout
    batches = make_batches(todo, batch, workers or _default_workers(executor))
    # a batch may take as long as its cases one after another: the executors give it their timeouts summed
    runner = make_executor(executor, workers, address, case_timeout=per_case_timeout)
    if todo:
        preload(sorted({task.case.engine for task in todo}))
    bar = _progress(progress, len(todo))
    try:
        rerun: list[tuple[CaseTask, str]] = []
        for batch_task, result in runner.run(run_batch, batches, crashed_batch):
            if isinstance(result, _Rerun):
                rerun += [(task, result.message) for task in batch_task.tasks]
                continue
            for task, row in zip(batch_task.tasks, result):
                rows[task.case.case_id] = row
                if bar:
                    bar.advance(row)
        # the cases of batches whose worker died or timed out, one by one: only the culprit crashes again
        again = [
            BatchTask((task,), rerun_after=f"its batch: {why}")
            for task, why in rerun
            if folder.finished_record(task.case) is None
        ]
        for task, _ in rerun:
            if folder.finished_record(task.case) is not None:  # stored before its batch's worker died
                rows[task.case.case_id] = summary_row(folder.load_record(task.case.case_id))
                if bar:
                    bar.advance(rows[task.case.case_id])
        if again:
            try:
                singles = make_executor(executor, workers, address, case_timeout=per_case_timeout)
                for batch_task, result in singles.run(run_batch, again, crashed_batch):
                    rows[batch_task.tasks[0].case.case_id] = result[0]
                    if bar:
                        bar.advance(result[0])
            except ExecutorError:  # the executor is gone (a lost Dask scheduler): the batch's crash is theirs
                for task, why in rerun:
                    if task.case.case_id not in rows:
                        rows[task.case.case_id] = crashed_case(task, why)
                        if bar:
                            bar.advance(rows[task.case.case_id])
    finally:
        if bar:
            bar.close()
        # keep whatever finished, even when interrupted: cases whose workers finished while the pool was
        # shutting down are on disk but were never reported back
        for case in cases:
            if case.case_id not in rows:
                record = folder.load_record(case.case_id)
                if record is not None and holds_case(record, case):
                    rows[case.case_id] = summary_row(record)
        _write_cases_table(folder, [rows[c.case_id] for c in cases if c.case_id in rows])
    if experiment.audit:
        write_audit(out, experiment, chosen_engines)
    with _phase(progress, f"comparing {len({c.group_id for c in cases})} case groups"):
        verdicts = compare_results(out)
    report_path = None
    if report:
        from harness.report.render import write_report

        with _phase(progress, "writing the report"):
            report_path = write_report(out)
    statuses: dict[str, int] = {}
    for row in rows.values():
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    failures = [
        f"{r['scenario']}/{r['controller']}/{r['engine']}: {r['message']}"
        for r in rows.values()
        if r["status"] == STATUS_ERROR
    ]
    return RunSummary(
        out_dir=out,
        cases=len(cases),
        ran=len(todo),
        skipped=len(cases) - len(todo),
        statuses=statuses,
        groups=len(verdicts),
        independent=sum(1 for v in verdicts if v["engine_independent"] is True),
        dependent=sum(1 for v in verdicts if v["engine_independent"] is False),
        unknown=sum(1 for v in verdicts if v["engine_independent"] is None),
        report=report_path,
        wall_time_s=time.perf_counter() - started,
        failures=failures,
        warnings=warnings,
        retired=retired,
        unexpected=unexpected_outcomes(verdicts),
    )


def _default_workers(executor: str) -> int:
    from harness.run.executors import default_workers

    return 1 if executor == "serial" else default_workers()


def check_batch_size(batch: Any) -> int | str:
    """``batch`` as run_experiment takes it; ValueError naming what is valid."""
    if batch == "auto":
        return batch
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f'batch = {batch!r}; give a number of cases per batch >= 1, or "auto"')
    return int(batch)


def model_checks(cases: list[CaseSpec], plants_by_scenario: dict[str, Any]) -> dict[tuple[str, str], Any]:
    """(plant name, engine) -> ModelCheck for every pair the cases use. A pair whose engine cannot even be
    built for the plant (whatever it raises: an EngineError, Drake's RuntimeError, ...) is left out: its cases
    run and report their own status (unsupported or error, naming the engine); the other engines go on."""
    from harness.checks.model_check import check_model

    out = {}
    for case in cases:
        plant = plants_by_scenario[case.scenario.name]
        key = (plant.name, case.engine)
        if key in out:
            continue
        gravity = tuple(case.scenario.engine_settings.get("gravity", (0.0, 0.0, -9.81)))
        try:
            out[key] = check_model(plant, case.engine, gravity)
        except Exception:  # fault isolation: one engine's failure stays its own (its cases say what it was)
            out[key] = None
    return {k: v for k, v in out.items() if v is not None}


def _store_mismatch(folder: RunFolder, case: CaseSpec, check) -> dict[str, Any]:
    from harness.results.provenance import provenance

    record = {
        **_record(case),
        "status": STATUS_MODEL_MISMATCH,
        "message": check.message,
        "model_check": check.to_dict(),
        "provenance": provenance(),
        "wall_time_s": 0.0,
    }
    folder.save_case(record)
    return summary_row(record)


def gamma_warnings(
    cases: list[CaseSpec], plants_by_scenario: dict[str, Any], controllers: Sequence[dict[str, Any]] | None = None
) -> list[str]:
    """One line per distinct model-free case (scenario, controller and grid point) whose gain the linearised closed
    loop predicts unstable (the run goes ahead: a diverging case is a finding, reported with status 'diverged').
    Each line starts with the case, e.g. ``"fig1/model_free gamma_fraction=0.1: gamma = ..."``.

    ``controllers``: the experiment's controller tables (``Experiment.controllers``); a case whose ``expect``
    declares it "not_tracking" or "diverged" gets no warning (it is deliberate, and its verdict row says whether it
    came out so). Without them every case is checked.

    The prediction is ``controllers.spectral_radius`` of the whole discrete loop (the controller's own gain in any
    form, kp, kd and estimator, the scenario's control_dt and dt), linearised at the scenario's target: the state
    the gain's window is computed at (``controllers.gamma_window``). A gain above the upper end of its shape's
    window "exceeds the stability bound"; one below the stable range is reported as drifting instead. Where the
    loop cannot be linearised (a nonlinear estimator, a constrained plant) the delay-only check ``ModelFree.load``
    at the target decides.
    """
    import controllers as controllers_pkg
    from harness.verdict.metrics import OUTCOME_DIVERGED, OUTCOME_NOT_TRACKING, expectations, expected_outcome

    declared = expectations(controllers)
    seen, out = set(), []
    for case in cases:
        params = case.controller.params
        if "gamma" not in params:
            continue
        expect = expected_outcome(
            declared.get(case.controller.label), case.scenario.name, dict(case.controller.grid_point)
        )
        if expect in (OUTCOME_NOT_TRACKING, OUTCOME_DIVERGED):
            continue
        key = (
            case.label,
            json.dumps(dict(params), sort_keys=True),
            case.scenario.control_dt,
            case.scenario.dt,
            case.scenario.target,
        )
        if key in seen:
            continue
        seen.add(key)
        try:
            cls = controllers_pkg.CONTROLLERS[case.controller.type]
        except KeyError:
            continue
        if not (isinstance(cls, type) and issubclass(cls, controllers_pkg.ModelFree)):
            continue  # the bound is about the model-free law; another controller's "gamma" means something else
        plant = plants_by_scenario[case.scenario.name]
        line = _gamma_warning(case, plant, params)
        if line:
            out.append(line)
    return sorted(set(out))


def _gamma_warning(case: CaseSpec, plant: Any, params: dict[str, Any]) -> str | None:
    """The warning of one case (None when the loop linearised at the target is stable), named by ``case.label``."""
    import controllers
    from controllers._common import jsonable

    s = case.scenario
    name = case.label
    gamma = params["gamma"]
    scalar = np.ndim(gamma) == 0
    shown = f"{float(gamma):.4g}" if scalar else json.dumps(jsonable(np.asarray(gamma, dtype=float)))
    bound = controllers.gamma_bound(plant, s.control_dt, s.target)
    bound_text = f"gamma_bound = {bound:.4g} = 2 / (control_dt lambda_max(M^-1)) at the target"
    scale = float(gamma) if scalar else 1.0
    try:
        loop = controllers.closed_loop(
            plant,
            s.control_dt,
            kp=params.get("kp", 1.0),
            kd=params.get("kd", 1.0),
            estimator=params.get("estimator", "finite_difference"),
            q=s.target,
            dt=s.dt,
            shape=None if scalar else gamma,
        )
        rho = loop.spectral_radius(scale)
    except (ValueError, TypeError):  # no linear model: the delay-only check at the target
        load = controllers.make_controller(case.controller.type, **params).load(plant, s.control_dt, s.target)
        if load < 1.0:
            return None
        return (
            f"{name}: gamma = {shown} exceeds the stability bound: {load:.3g} x the delay-only bound "
            f"({bound_text}); expect divergence"
        )
    if rho < 1.0:
        return None
    rate = -math.log(rho) / s.control_dt
    try:
        high = loop.upper()
    except ValueError:
        high = None
    if high is None:
        return (
            f"{name}: gamma = {shown} cannot be stable: the closed loop linearised at the target has spectral radius "
            f"{rho:.6g} >= 1 and no gain of this shape is stable there ({bound_text}); expect drift or "
            'divergence (controllers.gamma_window; try gamma_shape = "inertia")'
        )
    if scale < high:
        return (
            f"{name}: gamma = {shown} is below the stable range: the closed loop linearised at the target grows "
            f"by {-rate:.3g}/s (spectral radius {rho:.6g} per tick); expect drift, not tracking "
            "(controllers.gamma_window gives the usable range)"
        )
    extra = f"; {bound_text}" if scalar else ""
    upper = f"; the upper end for this gain's shape is {high / scale:.4g} x it"
    return (
        f"{name}: gamma = {shown} exceeds the stability bound: the closed loop linearised at the target has "
        f"spectral radius {rho:.4g} >= 1{upper}{extra}; expect divergence"
    )


def preload(engines: list[str]) -> None:
    """Import what every case needs before workers are forked, so each worker does not pay for it
    again (python-control alone takes ~1.8 s to import, about twenty 2-second cases' worth)."""
    import control  # noqa: F401  (step_info)
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    from harness.engines import get_engine_class
    from harness.results.provenance import git_revision, package_versions

    for engine in engines:
        get_engine_class(engine)
    git_revision()
    package_versions()


def _write_cases_table(folder: RunFolder, rows: list[dict[str, Any]]) -> None:
    import pandas as pd

    frame = pd.DataFrame(rows)
    if frame.empty:
        return
    frame = frame.sort_values(
        ["scenario", "controller", "grid_point", "torque_limits", "noise_std", "seed", "engine"], kind="stable"
    ).reset_index(drop=True)
    folder.write_table(CASES_TABLE, frame)


def write_audit(out: Path, experiment: Experiment, engines: list[str]) -> None:
    from harness.checks.audit import audit
    from harness.engines import EngineError

    rows = []
    for plant in {p.name: p for p in experiment.plants().values()}.values():
        for engine in engines:
            try:
                rows.append(audit(plant, engine).to_dict())
            except EngineError as exc:
                rows.append({"plant": plant.name, "engine": engine, "error": str(exc)})
    RunFolder(out).write_json(AUDIT_FILE, rows)


@dataclass
class StoredRun:
    """What the comparison reads of a stored case: status, divergence time and positions (K, n) rad."""

    status: str
    status_time: float | None
    t: np.ndarray
    q: np.ndarray
    message: str = ""


def compare_results(out: str | Path) -> list[dict[str, Any]]:
    """Cross-validate every group of stored cases; writes comparisons.parquet and verdicts.parquet.

    A case whose trajectory is missing, altered or unreadable takes part with status ``"unreadable"``, so its
    group's verdict is "unknown" (never a disagreement made of NaN). Each verdict row also says how many time
    samples were compared (``samples``), what the controller did
    (``outcome``: ``harness.verdict.metrics.group_outcome``),
    what the experiment declared for it (``expected``: the controller's ``expect`` in experiment.json, "" for none)
    and whether they match (``as_expected``: True / False, NA without a declaration or an outcome)."""
    import pandas as pd

    from harness.results.store import WITH_TRAJECTORY
    from harness.verdict.metrics import (
        OUTCOME_UNKNOWN,
        VERDICT_METRICS,
        Tolerances,
        compare_group,
        expectations,
        expected_outcome,
    )

    folder = RunFolder(out)
    cases = folder.read_table(CASES_TABLE)
    info = folder.experiment_info() or {}
    tolerances = info.get("scenario_tolerances", {})
    declared = expectations(info.get("controllers"))
    pair_rows, verdict_rows = [], []
    for group_id, group in cases.groupby("group_id", sort=False):
        first = group.iloc[0]
        tol = Tolerances(**tolerances.get(first["scenario"], {}))
        stored, metrics, tracked = {}, {}, {}
        for _, row in group.iterrows():
            status, t, q, message = row["status"], np.zeros(0), np.zeros((0, 1)), row["message"]
            if status in WITH_TRAJECTORY and len(group) > 1:  # a single-engine group has nothing to compare
                try:
                    t, q, _ = folder.load_positions(row["case_id"])
                except StoreError as exc:
                    status, message = STATUS_UNREADABLE, str(exc)
            status_time = row["status_time"] if pd.notna(row["status_time"]) else None
            stored[row["engine"]] = StoredRun(status, status_time, t, q, message)
            metrics[row["engine"]] = {k: float(row[k]) for k in VERDICT_METRICS if k in row and pd.notna(row[k])}
            tracked[row["engine"]] = row["tracking"] if "tracking" in row and pd.notna(row["tracking"]) else None
        comparison = compare_group(str(group_id), stored, metrics, tol, tracked=tracked)
        label = {
            "group_id": group_id,
            "scenario": first["scenario"],
            "plant": first["plant"],
            "controller": first["controller"],
            "grid_point": first["grid_point"],
            "torque_limits": first["torque_limits"],
            "noise_std": first["noise_std"],
            "seed": first["seed"],
        }
        for pair in comparison.pairs:
            pair_rows.append({**label, **pair})
        expected = expected_outcome(
            declared.get(str(first["controller"])), str(first["scenario"]), json.loads(first["grid_point"] or "{}")
        )
        verdict_rows.append(
            {
                **label,
                "engines": ",".join(comparison.engines),
                "statuses": ",".join(f"{e}={s}" for e, s in comparison.statuses.items()),
                "worst_pair": comparison.worst_pair,
                "worst_q_dev": comparison.worst_q_dev,
                "q_tolerance": tol.q_max_dev,
                "samples": comparison.samples,
                "worst_metric_spread": max((v for v in comparison.spreads.values() if math.isfinite(v)), default=0.0),
                "verdict": comparison.verdict,
                "engine_independent": comparison.engine_independent,
                "outcome": comparison.outcome,
                "expected": expected,
                "as_expected": (
                    None if not expected or comparison.outcome == OUTCOME_UNKNOWN else comparison.outcome == expected
                ),
                "reasons": "; ".join(comparison.reasons),
            }
        )
    verdicts = pd.DataFrame(verdict_rows)
    if not verdicts.empty:
        verdicts["engine_independent"] = verdicts["engine_independent"].astype("boolean")
        verdicts["as_expected"] = verdicts["as_expected"].astype("boolean")
        verdicts["samples"] = verdicts["samples"].astype("int64")
    folder.write_table(COMPARISONS_TABLE, pd.DataFrame(pair_rows))
    folder.write_table(VERDICTS_TABLE, verdicts)
    return verdict_rows


@contextmanager
def _phase(enabled: bool, what: str):
    """While the work after the cases runs: a spinner saying ``what`` (on a terminal), then one line with its
    duration, so a long comparison or report is never silence after the progress bar."""
    if not enabled:
        yield
        return
    from rich.console import Console

    console, started = Console(), time.perf_counter()
    with console.status(f"{what}..."):
        yield
    console.print(f"{what}: done in {time.perf_counter() - started:.1f} s", highlight=False)


class _progress:
    """A rich progress bar (or nothing when not asked for / no cases)."""

    def __new__(cls, enabled: bool, total: int):
        if not enabled or total == 0:
            return None
        return super().__new__(cls)

    def __init__(self, enabled: bool, total: int):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(
            TextColumn("[bold]cases"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.description}"),
            transient=False,
        )
        self._bar.start()
        self._task = self._bar.add_task("", total=total)

    def advance(self, row: dict[str, Any]) -> None:
        self._bar.update(
            self._task, advance=1, description=f"{row['scenario']}/{row['controller']}/{row['engine']}: {row['status']}"
        )

    def close(self) -> None:
        self._bar.stop()
